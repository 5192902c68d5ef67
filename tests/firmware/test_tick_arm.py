"""The cross-compiled tick on an emulated Cortex-M0+ (bench/tick.py's machine): an episode's
every tick — blend, settle, record — runs without any soft-float, double, division or heap
routine, and the phase and timeline behave as on the PC."""

from __future__ import annotations

import importlib.util
import subprocess

import pytest
from fwlib import ROOT


def load_bench():
    subprocess.run(["make", "-s", "-C", str(ROOT), "firmware-arm"], check=True, capture_output=True)
    spec = importlib.util.spec_from_file_location("bench_tick", ROOT / "bench" / "tick.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_no_float_division_or_heap_routine_runs_in_any_tick_of_an_episode():
    bench = load_bench()
    r = bench.measure(5.0)
    assert r["tick_forbidden_calls"] == {}
    assert r["tick_bench_record_ticks"] == 1300  # round(6500 / 5) ticks recorded
    assert r["tick_instructions_min"] > 0
