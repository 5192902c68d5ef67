"""The loop closed on the emulated Mechaduino: the real image's control interrupt drives the coils
(A4954 + stepper model) and the one rig plant, the AS5047 model reads it back, all over the
emulated USB, exactly as the host drives a board."""

from __future__ import annotations

import math

import pytest
from samd21_image import ideal_calibration_blob, image_path
from sim_plain_client import matched_config, trajectory

from flaplab import protocol as P
from flaplab.calibration import import_table
from flaplab.link import Link, NackError

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def elf():
    return image_path()


def configure(link: Link, **extra) -> None:
    cfg = link.request(P.GetConfig())
    values = {k: getattr(cfg, k) for k in P.SetConfig.__dataclass_fields__}
    values.update(matched_config(**extra))
    link.request(P.SetConfig(**values))


def calibrated_image(url: str = "sil://?board=image", **config) -> Link:
    link = Link.open(url)
    import_table(link, ideal_calibration_blob())
    configure(link, **config)
    return link


Q2_HELD_RAD = 0.2  # the episodes hold q2 here while q1 flaps: the servo pulse is constant


def flap(episode_id: int, frequency_hz: float = 1.0) -> P.LoadTrajectory:
    """q1 flapping (sim_plain_client.trajectory), q2 held at Q2_HELD_RAD."""
    t = trajectory(episode_id, frequency_hz=frequency_hz)
    q2 = (Q2_HELD_RAD,) + (0.0,) * 16
    return P.LoadTrajectory(**{**t.__dict__, "q2_coeffs_rad": q2})


def episode(link: Link, episode_id: int = 1, **traj) -> P.Message:
    link.request(flap(episode_id, **traj))
    link.request(P.Start())
    return link.wait_for(P.EpisodeResult, timeout_s=20.0)


@pytest.fixture(scope="module")
def image_episode():
    """One episode on the calibrated image: its result and what the emulator measured during it
    (normal running: after boot, import and configuration)."""
    with calibrated_image() as link:
        status = link.request(P.GetStatus())
        board = link.port.device.board
        st = board.m.cycles.state
        st.off_max = 0
        res = episode(link, frequency_hz=1.0)
        frames = [h for start, h in board.servo_pulses() if start > board.cycles - 48_000_000]
        return {
            "servo_frames_last_s": frames,
            "faults_before": status.faults,
            "result": res,
            "off_max_cycles": int(st.off_max),
            "off_max_at": board.m.symbolize(int(st.off_max_pc)),
            "off_sections": int(st.off_count),
        }


def test_an_episode_on_the_image_agrees_with_the_sil_within_the_drives_quantisation(
    image_episode,
):
    """Same action, same gains, same plant. Not exact, by design: the image reads q1 through the
    AS5047's 14 bits and the calibration table's interpolation (the SIL here: the plant's exact
    angle), and makes its torque through the sine-table commutation with each coil's VREF in
    whole 8-bit counts (amplitudes truncated: a little less torque than asked, so a little more
    effort), and the plant sees the torque of those coil currents at the true rotor angle.
    Measured: |u| integral +6.7 %, u^2 integral +14 %, max tracking error within 0.2 %; against
    a SIL with the 14-bit quantisation too (noise ~0), |u| +6 % and u^2 +10 %."""
    assert image_episode["faults_before"] == 0  # the import cleared NO_CALIBRATION
    img = image_episode["result"]
    with Link.open("sil://") as link:
        configure(link)
        sil = episode(link, frequency_hz=1.0)
    for res in (img, sil):
        assert res.status == P.ResultStatus.COMPLETE and res.fault_bits == 0
        assert res.sample_count == 6500 and res.telemetry_dropped == 0
    assert img.sum_abs_u_q8 == pytest.approx(sil.sum_abs_u_q8, rel=0.10)
    assert img.sum_u2_q16 == pytest.approx(sil.sum_u2_q16, rel=0.20)
    assert abs(img.sum_u_q8 - sil.sum_u_q8) < 0.02 * sil.sum_abs_u_q8
    assert img.max_tracking_error_rad == pytest.approx(sil.max_tracking_error_rad, rel=0.05)
    assert img.saturated_ticks == sil.saturated_ticks == 0


def test_no_interrupts_off_section_is_longer_than_5_us_in_normal_running(image_episode):
    """Every lock of an episode (load, start, status, telemetry, the result) within 240 cycles.
    Measured: 210 (START). Before: LOAD_TRAJECTORY ~493 (its copy into the slot under the lock),
    then START ~315 (the accumulator zeroed under the lock, now before it when IDLE), the load's
    second check ~250 and the result copies ~250-270 (now copied outside, checked whole)."""
    assert image_episode["off_sections"] > 100  # the loop's locks were seen
    assert image_episode["off_max_cycles"] <= 240, image_episode["off_max_at"]


@pytest.mark.parametrize("command", [P.Stop(), P.Estop()], ids=["STOP", "ESTOP"])
def test_stop_and_estop_ending_an_episode_keep_interrupts_off_under_5_us(command):
    """The episode's result is copied with interrupts on (Controller::result_deferred), only its
    end and its publication are locked. Measured: STOP 181, ESTOP 221 cycles (bench/image.py
    reports both); before: 413 and 469 (the 64-byte copy, a memset and the calls under it)."""
    with calibrated_image(blend_s=0.2) as link:
        board = link.port.device.board
        st = board.m.cycles.state
        link.request(flap(1, frequency_hz=2.0))
        link.request(P.Start())
        while link.request(P.GetStatus()).state != P.State.RECORD:
            link.pump(0.05)
        st.off_max = 0
        link.request(command)
        off = int(st.off_max)
        res = link.wait_for(P.EpisodeResult, timeout_s=5.0)
    assert res.status == P.ResultStatus.ABORTED and res.sample_count > 0
    assert off <= 240, (off, board.m.symbolize(int(st.off_max_pc)))


def test_the_doctors_commands_keep_interrupts_off_under_5_us():
    """GET_DIAG (the tick count and micros() read together) and OPEN_LOOP_STEP, refused and
    accepted. Measured: 171 and 117 cycles (OPEN_LOOP_STEP was 378 with its float conversions
    and a memset under the lock)."""
    with calibrated_image(blend_s=0.2) as link:
        st = link.port.device.board.m.cycles.state
        worst = {}
        for name, cmd in [
            ("GET_DIAG", P.GetDiag()),
            ("OPEN_LOOP_STEP", P.OpenLoopStep(effort_counts=5.0, duration_ms=100)),
            ("OPEN_LOOP_STEP refused", P.OpenLoopStep(effort_counts=5.0, duration_ms=100)),
        ]:
            st.off_max = 0
            try:
                link.request(cmd)
                assert name != "OPEN_LOOP_STEP refused"
            except NackError as exc:  # BUSY: the first one is still stepping
                assert name == "OPEN_LOOP_STEP refused" and exc.code == P.NackCode.BUSY
            worst[name] = int(st.off_max)
    assert max(worst.values()) <= 240, worst


def test_the_servo_pulse_is_exact_under_the_control_interrupts_load(image_episode):
    """The q2 pulse of every servo frame in the episode's last second (q1 flapping: TC5 at its
    heaviest) against the width the command asks, 1500 us + q2 x 2000 us / 270 degrees, in
    degrees of q2. Goal < 0.5 degree. Measured: 0.000 degree (TC3's hardware PWM, to its 1/3 us
    count); the image before the servo fix (the Servo library's software pulse in TC4's
    interrupt) showed 3.4 degrees at rest (pulses 1498.5 .. 1525.0 us for 1500)."""
    frames = image_episode["servo_frames_last_s"]
    assert len(frames) >= 40  # 45.8 frames a second
    want_us = 1500.0 + Q2_HELD_RAD * 2000.0 / math.radians(270.0)
    err_deg = max(abs(h / 48.0 - want_us) for h in frames) * 270.0 / 2000.0
    assert err_deg < 0.5
