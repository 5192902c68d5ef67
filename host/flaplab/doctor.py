"""Bring-up checks of a new board (`flaplab doctor PORT`), in order, each pass/fail with what to do.

    hello        HELLO, versions and schema (the link's handshake refuses a mismatch)
    calibration  a table on the board, valid by the import rules
    encoder      no bad frames, and the noise of q1 at rest (a short episode that holds rest)
    direction    a small positive step of q1 is followed (closed loop: see below)
    gravity      the gravity gain from the effort that holds q1 at +/- 0.3 rad
    servo        a slow q2 sweep runs without a fault (watch the wing: the board cannot see it)
    loop         no control tick overran during all of the above

The first failing check stops the run (later checks need it). The doctor's episodes use a short
blend (0.2 s) and restore the board's config afterwards.

What the protocol does not carry, and what the doctor does instead: the loop rate the board
measures (HELLO's loop_rate_hz is the nominal rate; the doctor checks loop_overruns), an
open-loop drive (the direction check is a closed-loop step: a motor pushing the wrong way shows
as the step not followed, a tracking limit or a RUNAWAY), and the AS5047's DIAAGC (the image
turns a magnet too weak or too strong into bad reads and ENCODER, which the doctor names; the
field strength itself is not reported).
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

from . import protocol as P
from .calibration import export_table
from .errors import FlaplabError
from .protocol import calib as C

NOISE_LIMIT_RAD = math.radians(0.1)  # rms of q1 at rest
STEP_RAD = 0.1
HOLD_RAD = 0.3
ENCODER_ADVICE = (
    "check the magnet: centred on the shaft, 0.5-3 mm from the AS5047 (a too weak or too strong "
    "field makes the angle noisy or bad), and the encoder's SPI wiring"
)


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str
    advice: str = ""


def _faults(link) -> list[str]:
    f = link.request(P.GetStatus()).faults
    return [b.name for b in P.FaultBit if f & (1 << b)]


def _episode(link, episode_id: int, q1_dc: float = 0.0, q2_amp: float = 0.0, freq: float = 5.0):
    """A short episode (q1 held at q1_dc, q2 sweeping q2_amp): its result and telemetry."""
    q1 = (q1_dc,) + (0.0,) * 16
    q2 = (0.0, q2_amp) + (0.0,) * 15
    link.request(
        P.LoadTrajectory(
            episode_id=episode_id,
            frequency_hz=freq,
            unrecorded_half_periods=1,
            recorded_periods=1,
            reserved=0,
            q1_coeffs_rad=q1,
            q2_coeffs_rad=q2,
        )
    )
    link.request(P.Start())
    tel: list[P.Message] = []
    while True:
        m = link.wait_for(P.Telemetry, P.EpisodeResult, timeout_s=10.0)
        if isinstance(m, P.EpisodeResult):
            link.request(P.Stop())
            return m, tel
        tel.append(m)


def _settle_idle(link) -> None:
    for _ in range(50):
        if link.request(P.GetStatus()).state in (P.State.IDLE, P.State.FAULT):
            return
        link.pump(0.05)


def diagnose(link) -> list[Check]:
    """Run the checks on an open link; returns them in order, stopping at the first failure."""
    out: list[Check] = []
    info = link.info
    out.append(
        Check(
            "hello",
            True,
            f"{getattr(info.device_kind, 'name', info.device_kind)} firmware "
            f"{info.fw_major}.{info.fw_minor}.{info.fw_patch}, protocol {info.protocol_version}, "
            f"schema 0x{info.schema_hash:08X}, nominal loop rate {info.loop_rate_hz:.2f} Hz",
        )
    )
    status = link.request(P.GetStatus())
    faults = [b.name for b in P.FaultBit if status.faults & (1 << b)]
    if "NO_CALIBRATION" in faults:
        out.append(
            Check(
                "calibration",
                False,
                "no calibration table on the board (NO_CALIBRATION)",
                f"take the wing off, then `flaplab calibrate {link.name} run`, or import a saved "
                f"table: `flaplab calibrate {link.name} import FILE`",
            )
        )
        return out
    try:
        table = C.unpack_blob(export_table(link))
        worst = C.validate(table)
    except (FlaplabError, C.CalibError) as exc:
        out.append(Check("calibration", False, str(exc), "calibrate again (wing off)"))
        return out
    out.append(
        Check("calibration", True, f"{table.steps_per_rev} steps, worst step {100 * worst:.1f} %")
    )
    if faults:
        link.request(P.ClearFaults(mask=0xFFFFFFFF))
    link.pump(0.05)  # a fault that comes back at once is the board's, not history
    again = _faults(link)
    if "ENCODER" in again:
        errors = link.request(P.GetStatus()).encoder_errors
        out.append(
            Check(
                "encoder",
                False,
                f"ENCODER latched again at once ({errors} bad frames: parity, error flag or the "
                "AS5047's DIAAGC: magnet too weak or too strong)",
                ENCODER_ADVICE,
            )
        )
        return out
    if again:
        out.append(
            Check(
                "faults",
                False,
                f"faults latched again at once: {', '.join(again)}",
                f"see `flaplab info {link.name}`; fix the cause, then run the doctor again",
            )
        )
        return out
    cfg = link.request(P.GetConfig())
    saved = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
    link.request(P.SetConfig(**{**saved, "blend_s": 0.2}))
    try:
        out += _motion_checks(link)
    finally:
        _settle_idle(link)
        link.request(P.SetConfig(**saved))
    return out


def _motion_checks(link) -> list[Check]:
    out: list[Check] = []
    errors0 = link.request(P.GetStatus()).encoder_errors
    res, tel = _episode(link, 9001)
    q1 = [m.q1_rad for m in tel]
    noise = statistics.pstdev(q1) if len(q1) > 1 else 0.0
    errors = link.request(P.GetStatus()).encoder_errors - errors0
    if res.status != P.ResultStatus.COMPLETE or errors or noise > NOISE_LIMIT_RAD:
        out.append(
            Check(
                "encoder",
                False,
                f"{errors} bad frames, q1 noise at rest {math.degrees(noise):.3f} deg rms "
                f"(limit {math.degrees(NOISE_LIMIT_RAD):.2f}); episode {res.status.name}",
                ENCODER_ADVICE,
            )
        )
        return out
    out.append(Check("encoder", True, f"q1 noise at rest {math.degrees(noise):.4f} deg rms"))
    _settle_idle(link)
    res, tel = _episode(link, 9002, q1_dc=STEP_RAD)
    reached = statistics.fmean(m.q1_rad for m in tel) if tel else float("nan")
    faults = _faults(link)
    if res.status != P.ResultStatus.COMPLETE or not abs(reached - STEP_RAD) < 0.3 * STEP_RAD:
        out.append(
            Check(
                "direction",
                False,
                f"a {STEP_RAD:g} rad step of q1 reached {reached:.3g} rad (episode "
                f"{res.status.name}, faults {', '.join(faults) or 'none'})",
                "the motor does not push q1 the way the encoder counts: check the coil order "
                "(A/B, and each coil's polarity), then calibrate again",
            )
        )
        return out
    out.append(Check("direction", True, f"a {STEP_RAD:g} rad step reached {reached:.3g} rad"))
    efforts = []
    for k, q in enumerate((HOLD_RAD, -HOLD_RAD)):
        _settle_idle(link)
        res, tel = _episode(link, 9003 + k, q1_dc=q)
        if res.status != P.ResultStatus.COMPLETE or not tel:
            out.append(
                Check("gravity", False, f"holding {q:+g} rad: episode {res.status.name}", "")
            )
            return out
        efforts.append(statistics.fmean(m.u_counts for m in tel))
    gain = (efforts[0] - efforts[1]) / (math.sin(HOLD_RAD) - math.sin(-HOLD_RAD))
    out.append(
        Check(
            "gravity",
            True,
            f"holding +/-{HOLD_RAD:g} rad takes {efforts[0]:+.1f} / {efforts[1]:+.1f} counts: "
            f"gravity gain ~{gain:.1f} counts",
            f"set gravity_gain_counts={gain:.1f} in your experiment's ControllerSettings",
        )
    )
    _settle_idle(link)
    res, _ = _episode(link, 9005, q2_amp=0.5, freq=0.5)
    out.append(
        Check(
            "servo",
            res.status == P.ResultStatus.COMPLETE,
            f"a 0.5 Hz q2 sweep of +/-0.5 rad: {res.status.name}",
            "watch the wing pitch sweep +/-29 degrees twice: the board cannot see the servo",
        )
    )
    if not out[-1].ok:
        return out
    overruns = link.request(P.GetStatus()).loop_overruns
    out.append(
        Check(
            "loop",
            overruns == 0,
            f"{overruns} overrun ticks (the protocol carries no measured loop rate)",
            "" if overruns == 0 else "the control tick ran late: report this board",
        )
    )
    return out
