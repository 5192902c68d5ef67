"""Bring-up checks of a new board (`flaplab doctor PORT`), in order, each pass/fail with what to do.

    hello        HELLO, versions and schema (the link's handshake refuses a mismatch)
    loop         the loop rate the board measures: its tick count against its own clock
                 (DIAG, two readings LOOP_WINDOW_S apart; the Mechaduino's SysTick, not TC5)
    encoder      the AS5047's DIAAGC (magnet too weak / too strong, CORDIC overflow, the AGC),
                 no bad frames, and the noise of q1 at rest (the motor off)
    calibration  a table on the board, valid by the import rules
    direction    a small open-loop step (OPEN_LOOP_STEP: STEP_EFFORT_COUNTS for STEP_MS, the
                 PIDF off) moves q1 positive
    gravity      the gravity gain from the effort that holds q1 at +/- HOLD_RAD (closed loop)
    servo        a slow q2 sweep runs without a fault (watch the wing: the board cannot see it)
    overruns     no control tick overran during all of the above

The first failing check stops the run (later checks need it). The checks up to the direction
run with the loop's gains and the gravity gain at zero (the motor holds nothing at rest, so a
motor that pushes the wrong way cannot run away before the direction check names it); the
gravity and servo checks restore the board's gains, with a short blend (0.2 s). The board's
config is restored afterwards.

A noisy rest: the noise is what is left of q1 after a cubic through the samples (NOISE_SAMPLES
over a few tens of milliseconds), so a wing still swinging slowly after a runaway does not count
as encoder noise; the direction step waits (up to STILL_WAIT_S) for the wing to hang still.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

import numpy as np

from . import protocol as P
from .calibration import export_table
from .errors import FlaplabError
from .link import NackError
from .protocol import calib as C

LOOP_WINDOW_S = 0.2
LOOP_RATE_TOLERANCE = 0.005  # relative, against HELLO's nominal loop_rate_hz
NOISE_LIMIT_RAD = math.radians(0.1)  # rms of q1 at rest
NOISE_SAMPLES = 40
STEP_EFFORT_COUNTS = 10.0  # ~86 mA: moves a hanging wing a few degrees in STEP_MS
STEP_MS = 100
STEP_MIN_RAD = 0.005  # a step that moves q1 less than this did not move it
STILL_RAD = 0.003  # q1 "still": travels less than this over STILL_WINDOW_S
STILL_WINDOW_S = 0.1
STILL_WAIT_S = 5.0
HOLD_RAD = 0.3
DIAAGC_MAGL, DIAAGC_MAGH, DIAAGC_COF, DIAAGC_LF = 1 << 11, 1 << 10, 1 << 9, 1 << 8
DIAG_HAS_CLOCK, DIAG_HAS_ENCODER = 0x01, 0x02
ENCODER_ADVICE = (
    "check the magnet: centred on the shaft, 0.5-3 mm from the AS5047 (a too weak or too strong "
    "field makes the angle noisy or bad), and the encoder's SPI wiring"
)
QUIET = {"kp_counts_per_rad": 0.0, "ki_counts_per_rad_s": 0.0, "kd_counts_s_per_rad": 0.0}


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str
    advice: str = ""


def _faults(link) -> list[str]:
    f = link.request(P.GetStatus()).faults
    return [b.name for b in P.FaultBit if f & (1 << b)]


def describe_diaagc(diag: int) -> tuple[bool, str]:
    """(fine, text) of an AS5047 DIAAGC value: MAGL / MAGH / COF are faults, LF must be set."""
    agc = diag & 0xFF
    problems = []
    if diag & DIAAGC_MAGL:
        problems.append("MagL: magnet too weak (or too far)")
    if diag & DIAAGC_MAGH:
        problems.append("MagH: magnet too strong (or too close)")
    if diag & DIAAGC_COF:
        problems.append("COF: CORDIC overflow")
    if not diag & DIAAGC_LF:
        problems.append("LF clear: the offset loop has not settled")
    text = f"DIAAGC 0x{diag:04X} (AGC {agc}/255: 0 strong .. 255 weak field)"
    if problems:
        return False, f"{text}: {', '.join(problems)}"
    return True, text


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


def _set_config(link, values: dict) -> None:
    """SET_CONFIG, retried while the device is BUSY (a soft stop still blending to rest)."""
    for _ in range(100):
        try:
            link.request(P.SetConfig(**values))
            return
        except NackError as exc:
            if exc.code != P.NackCode.BUSY:
                raise
            link.pump(0.05)
    link.request(P.SetConfig(**values))


def _settle_idle(link) -> None:
    for _ in range(50):
        if link.request(P.GetStatus()).state in (P.State.IDLE, P.State.FAULT):
            return
        link.pump(0.05)


def info_kind(link) -> int:
    return int(link.info.device_kind)


def _loop_check(link) -> Check:
    nominal = link.info.loop_rate_hz
    d1 = link.request(P.GetDiag())
    link.pump(LOOP_WINDOW_S)
    d2 = link.request(P.GetDiag())
    if not d1.flags & DIAG_HAS_CLOCK:
        return Check(
            "loop",
            False,
            "the device reports no clock of its own: the loop rate cannot be measured",
            "flash a firmware whose protocol has DIAG's clock (`flaplab flash`)",
        )
    ticks = (d2.tick_count - d1.tick_count) % (1 << 32)
    us = (d2.clock_us - d1.clock_us) % (1 << 32)
    if ticks == 0 and info_kind(link) == P.DeviceKind.SIL:
        return Check(
            "loop",
            True,
            "not measured: the SIL's clock stands still at rest (sil://?rest=run ticks it)",
        )
    if us == 0 or ticks == 0:
        return Check(
            "loop",
            False,
            f"{ticks} ticks in {us} us of the board's clock: the control loop does not run",
            "report this board (its timer interrupt never fires)",
        )
    rate = ticks / us * 1e6
    off = rate / nominal - 1.0
    overruns = link.request(P.GetStatus()).loop_overruns
    ok = abs(off) <= LOOP_RATE_TOLERANCE and overruns == 0
    return Check(
        "loop",
        ok,
        f"measured {rate:.1f} Hz ({ticks} ticks in {us} us of the board's own clock), nominal "
        f"{nominal:.2f} Hz ({100 * off:+.2f} %), {overruns} overrun ticks",
        "" if ok else "the control timer does not run at its rate: report this board",
    )


def _q1_samples(link, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n readings of q1 from DIAG: (tick counts, q1 rad)."""
    t, q = [], []
    for _ in range(n):
        d = link.request(P.GetDiag())
        t.append(d.tick_count)
        q.append(d.q1_rad)
    return np.asarray(t, dtype=float), np.asarray(q, dtype=float)


def rest_noise_rad(ticks: np.ndarray, q1: np.ndarray) -> float:
    """rms of q1 about a cubic in time through the samples (the wing's slow motion removed)."""
    if len(q1) < 6 or np.ptp(ticks) == 0:
        return float(np.std(q1))
    x = (ticks - ticks.mean()) / np.ptp(ticks)
    fit = np.polyval(np.polyfit(x, q1, 3), x)
    return float(np.sqrt(np.mean((q1 - fit) ** 2)))


def _encoder_check(link) -> Check:
    d = link.request(P.GetDiag())
    has_diag = bool(d.flags & DIAG_HAS_ENCODER)
    fine, diag_text = describe_diaagc(d.encoder_diag) if has_diag else (True, "")
    faults = _faults(link)
    if "ENCODER" in faults:
        link.request(P.ClearFaults(mask=1 << P.FaultBit.ENCODER))
        link.pump(0.05)  # a fault that comes back at once is the board's, not history
        d = link.request(P.GetDiag())
        if has_diag:
            fine, diag_text = describe_diaagc(d.encoder_diag)
    status = link.request(P.GetStatus())
    errors0 = status.encoder_errors
    if status.faults & (1 << P.FaultBit.ENCODER) or not fine:
        return Check(
            "encoder",
            False,
            f"{'ENCODER latched again at once' if 'ENCODER' in _faults(link) else 'bad'} "
            f"({errors0} bad frames); {diag_text or 'the device reports no diagnostics'}",
            ENCODER_ADVICE,
        )
    ticks, q1 = _q1_samples(link, NOISE_SAMPLES)
    noise = rest_noise_rad(ticks, q1)
    errors = link.request(P.GetStatus()).encoder_errors - errors0
    ok = errors == 0 and noise <= NOISE_LIMIT_RAD
    detail = (
        f"{errors} bad frames, q1 noise at rest {math.degrees(noise):.4f} deg rms (limit "
        f"{math.degrees(NOISE_LIMIT_RAD):.2f})" + (f"; {diag_text}" if diag_text else "")
    )
    return Check("encoder", ok, detail, "" if ok else ENCODER_ADVICE)


def _calibration_check(link) -> Check:
    if "NO_CALIBRATION" in _faults(link):
        return Check(
            "calibration",
            False,
            "no calibration table on the board (NO_CALIBRATION)",
            f"take the wing off, then `flaplab calibrate {link.name} run`, or import a saved "
            f"table: `flaplab calibrate {link.name} import FILE`",
        )
    try:
        table = C.unpack_blob(export_table(link))
        worst = C.validate(table)
    except (FlaplabError, C.CalibError) as exc:
        return Check("calibration", False, str(exc), "calibrate again (wing off)")
    return Check(
        "calibration", True, f"{table.steps_per_rev} steps, worst step {100 * worst:.1f} %"
    )


def _wait_still(link) -> float:
    """Waits (up to STILL_WAIT_S) until q1 travels less than STILL_RAD over STILL_WINDOW_S;
    returns the last window's travel."""
    travel = math.inf
    waited = 0.0
    last = link.request(P.GetDiag()).q1_rad
    while waited < STILL_WAIT_S:
        link.pump(STILL_WINDOW_S)
        waited += STILL_WINDOW_S
        now = link.request(P.GetDiag()).q1_rad
        travel, last = abs(now - last), now
        if travel < STILL_RAD:
            break
    return travel


def _direction_check(link) -> Check:
    travel = _wait_still(link)
    if travel >= STILL_RAD:
        return Check(
            "direction",
            False,
            f"q1 does not come to rest (it moved {travel:.3f} rad in {STILL_WINDOW_S:g} s "
            f"after {STILL_WAIT_S:g} s with the motor off)",
            "let the wing hang still (nothing touching it), then run the doctor again",
        )
    link.request(P.OpenLoopStep(effort_counts=STEP_EFFORT_COUNTS, duration_ms=STEP_MS))
    d = link.request(P.GetDiag())
    for _ in range(100):
        if d.step_ticks and link.request(P.GetStatus()).state != P.State.STEPPING:
            break
        link.pump(STEP_MS / 1000.0)
        d = link.request(P.GetDiag())
    moved = d.step_q1_end_rad - d.step_q1_start_rad
    what = (
        f"an open-loop step of {STEP_EFFORT_COUNTS:+g} counts for {STEP_MS} ms moved q1 "
        f"{moved:+.4f} rad"
    )
    if d.step_status != P.ResultStatus.COMPLETE:
        faults = ", ".join(_faults(link)) or "none"
        return Check(
            "direction",
            False,
            f"{what}, then was cut ({d.step_status.name}; faults {faults})",
            "a fault stopped the step: clear it (`flaplab info` shows it) and run again",
        )
    if moved >= STEP_MIN_RAD:
        return Check("direction", True, f"{what}: the motor turns q1 positive")
    if moved <= -STEP_MIN_RAD:
        return Check(
            "direction",
            False,
            f"{what}: the motor turns q1 the wrong way",
            "the coil order is reversed for this table: swap the two wires of one coil "
            "(A+/A-), then calibrate again (wing off)",
        )
    return Check(
        "direction",
        False,
        f"{what}: the motor does not move q1",
        "check the motor's supply (the board's V+), the coil wiring and that the shaft turns "
        "freely",
    )


def diagnose(link) -> list[Check]:
    """Run the checks on an open link; returns them in order, stopping at the first failure."""
    info = link.info
    out = [
        Check(
            "hello",
            True,
            f"{getattr(info.device_kind, 'name', info.device_kind)} firmware "
            f"{info.fw_major}.{info.fw_minor}.{info.fw_patch}, protocol {info.protocol_version}, "
            f"schema 0x{info.schema_hash:08X}, nominal loop rate {info.loop_rate_hz:.2f} Hz",
        )
    ]
    _settle_idle(link)
    cfg = link.request(P.GetConfig())
    saved = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
    quiet = {**saved, **QUIET, "gravity_gain_counts": 0.0, "blend_s": 0.2}
    _set_config(link, quiet)
    try:
        out += _checks(link, saved)
    finally:
        _settle_idle(link)
        _set_config(link, saved)
    return out


def _checks(link, saved: dict) -> list[Check]:
    out: list[Check] = []
    for check in (_loop_check, _encoder_check, _calibration_check):
        out.append(check(link))
        if not out[-1].ok:
            return out
    faults = _faults(link)
    if faults:
        link.request(P.ClearFaults(mask=0xFFFFFFFF))
        link.pump(0.05)
        again = _faults(link)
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
    out.append(_direction_check(link))
    if not out[-1].ok:
        return out
    _settle_idle(link)
    _set_config(link, {**saved, "blend_s": 0.2})
    out += _motion_checks(link, saved["gravity_gain_counts"])
    return out


#: the gravity check fails when the configured gain is further than this (relative) from the
#: estimate: the hold's effort also carries what the wing's pitch and the friction leave, so the
#: estimate is good to a few percent (55.9 against the SIL's 52.7), not exactly
GRAVITY_GAIN_TOLERANCE = 0.25


def _motion_checks(link, gravity_gain_counts: float) -> list[Check]:
    out: list[Check] = []
    efforts = []
    for k, q in enumerate((HOLD_RAD, -HOLD_RAD)):
        _settle_idle(link)
        res, tel = _episode(link, 9003 + k, q1_dc=q)
        if res.status != P.ResultStatus.COMPLETE or not tel:
            faults = ", ".join(_faults(link)) or "none"
            out.append(
                Check(
                    "gravity",
                    False,
                    f"holding {q:+g} rad: episode {res.status.name} (faults {faults})",
                    "the loop cannot hold the wing: check the gains (ControllerSettings)",
                )
            )
            return out
        efforts.append(statistics.fmean(m.u_counts for m in tel))
    gain = (efforts[0] - efforts[1]) / (math.sin(HOLD_RAD) - math.sin(-HOLD_RAD))
    ok = abs(gain - gravity_gain_counts) <= GRAVITY_GAIN_TOLERANCE * max(abs(gain), 1.0)
    out.append(
        Check(
            "gravity",
            ok,
            f"holding +/-{HOLD_RAD:g} rad takes {efforts[0]:+.1f} / {efforts[1]:+.1f} counts: "
            f"gravity gain ~{gain:.1f} counts (configured {gravity_gain_counts:.1f})",
            ""
            if ok
            else f"set gravity_gain_counts={gain:.1f} in your experiment's ControllerSettings "
            f"(the configured gain is more than {GRAVITY_GAIN_TOLERANCE:.0%} off)",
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
            "overruns",
            overruns == 0,
            f"{overruns} overrun ticks during the checks",
            "" if overruns == 0 else "the control tick ran late: report this board",
        )
    )
    return out
