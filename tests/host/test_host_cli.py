"""The small commands: info, calibrate (run / export / import over the protocol); flash is in
test_host_flash.py."""

import subprocess

import pytest
from host_fake_device import FakeCalibLink
from host_helpers import flaplab_cmd, subprocess_env

from flaplab.calibration import export_table, import_table, run_calibration
from flaplab.errors import FlaplabError
from flaplab.protocol import calib as C


def table(shift=0):
    pts = tuple((shift + round(i * 65536 / 200)) % 65536 for i in range(200))
    return C.CalibTable(steps_per_rev=200, direction=1, points=pts)


def test_export_reads_every_chunk_and_returns_the_validated_blob():
    blob = C.pack_blob(table(100))
    assert export_table(FakeCalibLink(blob)) == blob


def test_import_sends_a_valid_table_in_order_and_the_device_stores_it():
    link = FakeCalibLink(C.pack_blob(table(0)))
    new = C.pack_blob(table(777))
    import_table(link, new)
    assert link.blob == new and link.commands.count("CALIB_WRITE") == 13


def test_an_invalid_table_is_refused_before_anything_is_sent():
    link = FakeCalibLink(None)
    bad = bytearray(C.pack_blob(table(5)))
    bad[20] ^= 0xFF  # breaks the CRC
    with pytest.raises(FlaplabError, match="not sending .*rule 4"):
        import_table(link, bytes(bad))
    assert "CALIB_WRITE" not in link.commands and link.blob is None


def test_a_table_the_device_refuses_is_a_clear_error_naming_its_rule():
    link = FakeCalibLink(None)
    with pytest.raises(FlaplabError, match="steps per revolution.*nothing was stored"):
        import_table(
            link,
            C.pack_blob(C.CalibTable(400, 1, tuple(round(i * 65536 / 400) for i in range(400)))),
        )


def test_calibration_run_waits_for_calib_done_and_reports_failures():
    link = FakeCalibLink(None, calib_s=26.0)
    done = run_calibration(link, timeout_s=60)
    assert done.steps == 200 and link.t == pytest.approx(26.0)
    with pytest.raises(FlaplabError, match="DIRECTION.*wiring"):
        run_calibration(FakeCalibLink(None, calib_result="DIRECTION"), timeout_s=60)
    with pytest.raises(FlaplabError, match="no CALIB_DONE"):
        run_calibration(FakeCalibLink(None, calib_s=200.0), timeout_s=60)


def run_cli(*args, env=None):
    return subprocess.run(
        flaplab_cmd(*args), env=env or subprocess_env(), capture_output=True, text=True, timeout=120
    )


@pytest.mark.slow
def test_info_prints_hello_config_and_status_of_the_sil():
    res = run_cli("info", "sil://?seed=1")
    assert res.returncode == 0, res.stderr
    for text in (
        "HELLO",
        "device_kind              SIL",
        "schema_hash",
        "CONFIG",
        "watchdog_ms",
        "STATUS",
        "IDLE",
    ):
        assert text in res.stdout


@pytest.mark.slow
def test_calibrate_on_the_sil_is_one_clear_line_saying_it_cannot():
    res = run_cli("calibrate", "sil://", "run")
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "UNSUPPORTED" in res.stderr and "no stepper" in res.stderr
