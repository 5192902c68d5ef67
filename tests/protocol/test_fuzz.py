"""A short run of the protocol fuzzing (`make fuzz` runs the long one): the sanitizer build of the
C++ decoder and the Python decoder take mutated and random frames without a crash, accept no frame
whose CRC is wrong, are back in sync after every delimiter, and agree event for event."""

from __future__ import annotations

import json
import sys

import pytest

from flaplab import protocol as P
from flaplab.paths import repo_root

ROOT = repo_root()
sys.path.insert(0, str(ROOT / "protocol/fuzz"))

import fuzz_py  # noqa: E402
import run as fuzz_run  # noqa: E402


@pytest.mark.slow
def test_a_short_fuzz_run_of_both_decoders_finds_nothing(fuzz_decoder, vector_driver, tmp_path):
    out = tmp_path / "fuzz.json"
    status = fuzz_run.main(
        [
            "--seed",
            "7",
            "--frames-cpp",
            "30000",
            "--frames-py",
            "4000",
            "--frames-diff",
            "2000",
            "--out",
            str(out),
        ]
    )
    res = json.loads(out.read_text())
    assert status == 0 and res["ok"]
    assert res["frames_cpp"] == 30000 and res["frames_py"] == 4000
    for key in (
        "crashes_cpp",
        "corrupt_accepted_cpp",
        "desyncs_cpp",
        "crashes_py",
        "corrupt_accepted_py",
        "desyncs_py",
        "diff_mismatches",
    ):
        assert res[key] == 0, key
    assert res["counters_agree_cpp"] and res["diff_events"] > 2000


def test_the_fuzz_is_deterministic_for_a_seed():
    a, b = fuzz_py.run(5, 300), fuzz_py.run(5, 300)
    assert a == b and fuzz_py.run(6, 300)["bytes"] != a["bytes"]


def test_the_fuzz_check_catches_a_decoder_that_skips_the_crc(monkeypatch):
    def no_crc_check(self, encoded):
        try:
            raw = P.cobs_decode(encoded)
        except P.FrameError as exc:
            return exc.status
        if len(raw) < 8:
            return P.FrameStatus.LENGTH_ERROR
        return raw

    monkeypatch.setattr(P.Framer, "check_raw", no_crc_check)  # the one check of a frame
    assert fuzz_py.run(1, 500)["corrupt_accepted"] > 0


def test_the_reference_crc_and_cobs_of_the_fuzz_are_right():
    assert fuzz_py.ref_crc32(b"123456789") == 0xCBF43926
    for data in (b"", b"\x00", b"\x11\x22\x00\x33", bytes(range(1, 255)) + b"\x00\x01"):
        assert fuzz_py.ref_cobs(data) == P.cobs_encode(data)
        assert fuzz_py.ref_decode_cobs(fuzz_py.ref_cobs(data)) == data
