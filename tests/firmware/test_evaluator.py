"""The tick's fixed-point Fourier evaluator against a double-precision numpy reference."""

from __future__ import annotations

import ctypes as C

import numpy as np
import pytest
from fwlib import RATE_HZ, core_lib

Q16 = 65536.0


def reference(coeffs: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """q(theta) = a0 + sum_n a_n cos(n theta) + b_n sin(n theta), float64."""
    c = coeffs.astype(np.float64)
    q = np.full_like(theta, c[0])
    for n in range(1, 9):
        q += c[2 * n - 1] * np.cos(n * theta) + c[2 * n] * np.sin(n * theta)
    return q


def random_axis(rng: np.random.Generator, harmonics: int, limit: float) -> np.ndarray:
    """Random coefficients whose sum of magnitudes stays within `limit` (a valid trajectory)."""
    c = np.zeros(17, np.float32)
    raw = rng.normal(size=1 + 2 * harmonics)
    raw *= limit * rng.uniform(0.2, 1.0) / np.abs(raw).sum()
    c[: raw.size] = raw
    return c


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
def test_the_evaluator_matches_double_precision_within_1e_3_rad(seed):
    lib = core_lib()
    rng = np.random.default_rng(seed)
    for _ in range(25):
        harmonics = int(rng.integers(0, 9))
        coeffs = random_axis(rng, harmonics, np.pi)
        phases = rng.integers(0, 2**32, size=2000, dtype=np.uint64).astype(np.uint32)
        out = np.zeros(phases.size, np.int32)
        lib.fl_eval_axis(coeffs, phases, phases.size, out)
        theta = phases.astype(np.float64) * (2 * np.pi / 2**32)
        err = np.abs(out / Q16 - reference(coeffs, theta))
        assert err.max() <= 1e-3
        # It is in fact far better than the requirement (table interpolation + q24 products).
        assert err.max() <= 2e-4


@pytest.mark.parametrize("freq_hz", [0.1, 0.37, 1.0, 2.5, 4.99, 5.0])
def test_the_phase_accumulator_follows_the_frequency_over_a_whole_period(freq_hz):
    lib = core_lib()
    rng = np.random.default_rng(int(freq_hz * 1000))
    q1 = random_axis(rng, 7, np.pi)
    q2 = random_axis(rng, 7, np.pi / 2)
    period = int(round(RATE_HZ / freq_hz))
    n = period + 5
    o1 = np.zeros(n, np.int32)
    o2 = np.zeros(n, np.int32)
    inc = C.c_uint32()
    got_period = lib.fl_eval_timeline(RATE_HZ, freq_hz, q1, q2, n, o1, o2, C.byref(inc))
    assert got_period == period
    assert inc.value == round(2**32 / period)
    # The device's phase at tick k is k * inc (mod 2^32): the wire rule, not k / period.
    theta = (np.arange(n, dtype=np.uint64) * inc.value % 2**32) * (2 * np.pi / 2**32)
    assert np.abs(o1 / Q16 - reference(q1, theta)).max() <= 1e-3
    assert np.abs(o2 / Q16 - reference(q2, theta)).max() <= 1e-3
    # ... and within 1e-3 rad of the continuous-time trajectory at the realised frequency
    # rate / period_ticks (rule 10 rounds the period to whole ticks).
    ideal = 2 * np.pi * np.arange(n) / period
    assert np.abs(o1[:period] / Q16 - reference(q1, ideal[:period])).max() <= 1e-3


def test_the_sine_table_is_within_two_lsb_of_sin():
    lib = core_lib()
    bam = np.linspace(0, 2**32 - 1, 20001).astype(np.uint64)
    got = np.array([lib.fl_sin_q15(int(b)) for b in bam])
    want = 32767 * np.sin(bam * (2 * np.pi / 2**32))
    assert np.abs(got - want).max() <= 2.0


def test_the_quintic_blend_weight_is_monotone_and_ends_exactly_at_one():
    lib = core_lib()
    s = np.arange(0, 2**20 + 1, 7)
    s[-1] = 2**20
    w = np.array([lib.fl_smoothstep5_q16(int(x)) for x in s])
    assert w[0] == 0 and w[-1] == 65536
    assert np.all(np.diff(w) >= 0)
    x = s / 2**20
    want = (10 * x**3 - 15 * x**4 + 6 * x**5) * 65536
    assert np.abs(w - want).max() <= 2.0  # table rounding + interpolation floor
