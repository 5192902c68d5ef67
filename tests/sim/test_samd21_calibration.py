"""A calibration run on the emulated image (the firmware steps the stepper model through its 200
full steps, reads the AS5047 model, validates the table in loop() and stores it through
NVMCTRL), then export, a new upload (which erases the table) and import."""

from __future__ import annotations

import pytest
from samd21_image import image_path
from test_samd21_loop import configure

from flaplab import protocol as P
from flaplab.calibration import export_table, import_table, run_calibration
from flaplab.link import Link
from flaplab.protocol import calib as C
from flaplab_sim import rig
from flaplab_sim.rigfile import dump_rig
from flaplab_sim.samd21.board import BoardOptions, ideal_calibration_points

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def elf():
    return image_path()


def rest_q1(link: Link, episode_id: int) -> list[float]:
    """q1 as the image measures it at rest: the telemetry of an episode that does not move."""
    zero = (0.0,) * 17
    link.request(
        P.LoadTrajectory(
            episode_id=episode_id,
            frequency_hz=5.0,
            unrecorded_half_periods=1,
            recorded_periods=1,
            reserved=0,
            q1_coeffs_rad=zero,
            q2_coeffs_rad=zero,
        )
    )
    link.request(P.Start())
    tel = []
    while True:
        m = link.wait_for(P.Telemetry, P.EpisodeResult, timeout_s=5.0)
        if isinstance(m, P.EpisodeResult):
            assert m.status == P.ResultStatus.COMPLETE
            return tel
        tel.append(m.q1_rad)


def test_a_calibration_run_completes_valid_and_survives_export_upload_import(tmp_path):
    # the wing off (as the README asks before calibrating): the servo's arm alone on the shaft,
    # no gravity load, and the bare motor's losses (a damping at which the rotor rings down
    # within the firmware's 50 ms per step, as a real one does; the wing's plant has a tenth)
    bare = rig.RigParams(
        gravity_m_s2=0.0, wing_mass_kg=1e-3, drag_coefficient=0.0, q1_damping_nm_s_per_rad=5e-3
    )
    balanced = tmp_path / "bare_motor.toml"
    dump_rig(bare, balanced)
    with Link.open(f"sil://?board=image&rig={balanced}") as link:
        done = run_calibration(link, timeout_s=60.0)
        assert done.steps == 200
        status = link.request(P.GetStatus())
        assert status.faults == 0 and status.loop_overruns == 0  # no fault latched after
        blob = export_table(link)
        table = C.unpack_blob(blob, 200)
        assert C.validate(table) < C.STEP_TOLERANCE  # the import rules hold
        # and it is the motor's: each point within 1/10 step of where the model's rotor rests
        # (measured: ~0.15 degree behind, all in the stepping direction: the rotor is still
        # ringing down when the firmware averages its 10 readings, 50 ms after each step)
        ideal = ideal_calibration_points(BoardOptions())
        err = [
            abs(((a - b + 32768) % 65536) - 32768) for a, b in zip(table.points, ideal, strict=True)
        ]
        assert max(err) < 65536 / 200 / 10
        configure(link, gravity_gain_counts=0.0, blend_s=0.2)
        before = rest_q1(link, 1)
        device = link.port.device
        device.upload()  # a new upload erases the table
        link.handshake()
        assert link.request(P.GetStatus()).faults & (1 << P.FaultBit.NO_CALIBRATION)
        import_table(link, blob)
        assert link.request(P.GetStatus()).faults == 0
        assert export_table(link) == blob  # the table comes back
        configure(link, gravity_gain_counts=0.0, blend_s=0.2)
        after = rest_q1(link, 2)
    assert before and after
    assert max(abs(a - b) for a, b in zip(before, after, strict=False)) < 1e-3  # same angle
