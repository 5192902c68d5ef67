"""Issue 11 §4's defect fixes, shown on the emulated image (the others: serial_write's refusal
in test_samd21_faults, the calibration table checked in loop() in test_samd21_calibration, the
servo pulse in test_samd21_loop)."""

from __future__ import annotations

import pytest
from samd21_image import ideal_calibration_blob, image_path
from test_samd21_faults import coil_current_a
from test_samd21_loop import configure, flap

from flaplab import protocol as P
from flaplab.calibration import import_table
from flaplab.link import Link
from flaplab_sim import rig
from flaplab_sim.rigfile import dump_rig

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def elf():
    return image_path()


def faults(link: Link) -> set[str]:
    f = link.request(P.GetStatus()).faults
    return {b.name for b in P.FaultBit if f & (1 << b)}


def test_a_motor_pushing_the_wrong_way_is_a_runaway_that_cuts_the_current():
    """Coils A and B swapped (or another motor's CRC-valid table): the loop's effort drives q1
    away from the reference. The tracking limit (0.2 rad here) soft-stops, the soft stop
    saturates with a growing error: RUNAWAY, and the coils carry nothing."""
    with Link.open("sil://?board=image&coils=reversed") as link:
        import_table(link, ideal_calibration_blob())
        configure(link, tracking_limit_rad=0.2, blend_s=0.2)
        board = link.port.device.board
        link.request(flap(1))
        link.request(P.Start())
        res = link.wait_for(P.EpisodeResult, timeout_s=5.0)
        assert res.status == P.ResultStatus.FAULTED
        deadline = link.clock() + 5.0
        while "RUNAWAY" not in faults(link) and link.clock() < deadline:
            link.pump(0.1)
        assert "RUNAWAY" in faults(link)
        link.pump(0.05)
        assert coil_current_a(board) == 0.0


def test_q1_zero_stays_the_hanging_rest_when_a_table_arrives_with_the_shaft_elsewhere(tmp_path):
    """The board powers up hanging at rest (q1 = 0); the shaft is then turned by hand to 0.5 rad
    (no table yet: the motor is off) and a table imported. q1 must read 0.5 rad, not 0: with a
    q1 limit of 0.3 rad the image latches POSITION_LIMIT as soon as it controls q1."""
    balanced = tmp_path / "balanced.toml"  # no gravity: the shaft stays where it is turned
    dump_rig(rig.RigParams(gravity_m_s2=0.0), balanced)
    with Link.open(f"sil://?board=image&rig={balanced}") as link:
        configure(link, q1_limit_rad=0.3, gravity_gain_counts=0.0)
        plant = link.port.device.plant
        plant.reset(q1_rad=0.5)
        link.pump(0.05)
        import_table(link, ideal_calibration_blob())
        link.pump(0.05)
        assert "POSITION_LIMIT" in faults(link)
