"""`flaplab doctor` against the emulated image with a fault injected: each is named by the check
that finds it, with what to do, and the checks before it pass (hello, the loop rate the board
measures, ...). The whole run that passes is on the SIL (tests/host/test_host_doctor.py) and,
slow, on the image."""

from __future__ import annotations

import pytest
from samd21_image import ideal_calibration_blob, image_path

from flaplab import cli
from flaplab import protocol as P
from flaplab.calibration import import_table
from flaplab.doctor import diagnose
from flaplab.link import Link
from flaplab_sim import rig


@pytest.fixture(scope="module", autouse=True)
def elf():
    return image_path()


@pytest.mark.parametrize(
    "options, calibrated, failing, says, advice",
    [
        ("", False, "calibration", "NO_CALIBRATION", "calibrate"),
        ("&encoder_fault=weak", True, "encoder", "MagL: magnet too weak", "magnet"),
        ("&encoder_fault=strong", True, "encoder", "MagH: magnet too strong", "magnet"),
        ("&coils=reversed", True, "direction", "turns q1 the wrong way", "coil"),
    ],
)
def test_the_doctor_names_the_injected_fault(options, calibrated, failing, says, advice):
    with Link.open("sil://?board=image" + options) as link:
        if calibrated:
            import_table(link, ideal_calibration_blob())
        checks = diagnose(link)
    assert [c.name for c in checks if not c.ok] == [failing]
    assert checks[-1].name == failing and says in checks[-1].detail
    assert advice in checks[-1].advice
    assert [c.name for c in checks[:2]] == ["hello", "loop"]
    assert "measured 6" in checks[1].detail  # the board's own clock against its tick count


@pytest.mark.slow
def test_the_doctor_passes_a_calibrated_image_and_restores_its_config():
    with Link.open("sil://?board=image") as link:
        import_table(link, ideal_calibration_blob())
        fields = P.SetConfig.__dataclass_fields__
        # a board boots with no gravity gain (the doctor would say to set one): set the rig's
        cfg = link.request(P.GetConfig())
        values = {k: getattr(cfg, k) for k in fields}
        values["gravity_gain_counts"] = rig.matched_gains()["gravity_gain_counts"]
        link.request(P.SetConfig(**values))
        before = link.request(P.GetConfig())
        checks = diagnose(link)
        after = link.request(P.GetConfig())
    assert [c.name for c in checks] == [
        "hello", "loop", "encoder", "calibration", "direction", "gravity", "servo", "overruns"
    ]  # fmt: skip
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]
    assert {k: getattr(after, k) for k in fields} == {k: getattr(before, k) for k in fields}


def test_flaplab_doctor_exits_1_and_says_what_failed(capsys):
    assert cli.main(["doctor", "sil://?board=image"]) == 1
    out = capsys.readouterr().out
    assert "PASS  hello" in out and "PASS  loop" in out and "FAIL  calibration" in out
    assert "doctor: calibration failed" in out
