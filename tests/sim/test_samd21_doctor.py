"""`flaplab doctor` against the emulated image with a fault injected: each is named by the check
that finds it, with what to do, and the checks before it pass."""

from __future__ import annotations

import pytest
from samd21_image import ideal_calibration_blob, image_path

from flaplab import cli
from flaplab.calibration import import_table
from flaplab.doctor import diagnose
from flaplab.link import Link

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def elf():
    return image_path()


@pytest.mark.parametrize(
    "options, calibrated, failing, advice",
    [
        ("", False, "calibration", "calibrate"),
        ("&encoder_fault=weak", True, "encoder", "magnet"),
        ("&coils=reversed", True, "direction", "coil order"),
    ],
)
def test_the_doctor_names_the_injected_fault(options, calibrated, failing, advice):
    with Link.open("sil://?board=image" + options) as link:
        if calibrated:
            import_table(link, ideal_calibration_blob())
        checks = diagnose(link)
    assert [c.name for c in checks if not c.ok] == [failing]
    assert checks[-1].name == failing and advice in checks[-1].advice
    assert all(c.ok for c in checks[:-1]) and checks[0].name == "hello"


def test_flaplab_doctor_exits_1_and_says_what_failed(capsys):
    assert cli.main(["doctor", "sil://?board=image"]) == 1
    out = capsys.readouterr().out
    assert "PASS  hello" in out and "FAIL  calibration" in out
    assert "doctor: calibration failed" in out
