"""SPEC §6.3 rounding: period_ticks = lroundf(f32 loop rate / f32 frequency), half away from zero
in float32; a float64 division gives one tick less at these frequencies (vectors)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flaplab.action import Trajectory
from flaplab.session import RigSession


def period_ticks_f32(rate_hz: float, f_hz: float) -> int:
    """The SPEC's rule: one f32 division, then round half away from zero."""
    q = float(np.float32(rate_hz) / np.float32(f_hz))
    return int(math.copysign(math.floor(abs(q) + 0.5), q))


@pytest.fixture(scope="module")
def session():
    s = RigSession.open("sil://?seed=1")
    yield s
    s.close()


@pytest.mark.parametrize(
    "f_hz, f32_ticks, f64_ticks",
    [
        (2.50819993019104, 2592, 2591),  # 6500 / f = 2591.5 in f32, 2591.49995 in f64
        (3.6506600379943848, 1781, 1780),
        (3.835939884185791, 1695, 1694),
        (3.0, 2167, 2167),  # 2166.67: no tie, both agree
    ],
)
def test_the_device_counts_a_period_in_float32_rounding_half_away_from_zero(
    session, f_hz, f32_ticks, f64_ticks
):
    assert period_ticks_f32(6500.0, f_hz) == f32_ticks
    assert round(6500.0 / f_hz) == f64_ticks
    ep = session.run_episode(Trajectory(f_hz, [0.0, 0.0, 0.1]))
    assert ep.sample_count == f32_ticks  # one recorded period
