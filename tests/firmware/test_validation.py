"""Trajectory validation on arrival (SPEC §6.2 "LOAD_TRAJECTORY validation" and §6.5): each rule
with its NACK code, the
order of the rules, and the whole-period peak bound against float64 (the host's computation)."""

from __future__ import annotations

import ctypes as C

import numpy as np
import pytest
from fwlib import SilDevice, core_lib

from flaplab import protocol as P

N = P.NackCode
PI = np.float32(np.pi)
HALF_PI = np.float32(np.pi / 2)


def axes(q1=None, q2=None):
    a = np.zeros(17, np.float32)
    b = np.zeros(17, np.float32)
    for arr, vals in ((a, q1), (b, q2)):
        for i, v in (vals or {}).items():
            arr[i] = v
    return a, b


def validate(freq=1.0, uhp=1, rp=1, q1=None, q2=None, q1_limit=PI, q2_limit=HALF_PI, capacity=8):
    a, b = axes(q1, q2)
    idx = C.c_int16()
    val = C.c_float()
    code = core_lib().fl_validate(
        1, freq, uhp, rp, a, b, q1_limit, q2_limit, capacity, C.byref(idx), C.byref(val)
    )
    return code, idx.value, val.value


# (description, kwargs, expected code, expected detail_index or None)
CASES = [
    ("valid", dict(q1={0: 0.2, 1: 0.5}, q2={2: 0.4}), 0, -1),
    ("unrecorded half periods above 8", dict(uhp=9), N.BAD_PERIODS, 0),
    ("zero recorded periods", dict(rp=0), N.BAD_PERIODS, 1),
    ("nine recorded periods", dict(rp=9), N.BAD_PERIODS, 1),
    ("NaN frequency", dict(freq=float("nan")), N.NOT_FINITE, -1),
    ("infinite q1 coefficient", dict(q1={3: float("inf")}), N.NOT_FINITE, 3),
    ("NaN q2 coefficient", dict(q2={16: float("nan")}), N.NOT_FINITE, 33),
    ("harmonic beyond capacity", dict(q1={15: 0.01}, capacity=7), N.HARMONIC_CAPACITY, 15),
    ("q1 coefficient above its limit", dict(q1={2: 3.2}), N.COEFF_BOUND, 2),
    ("q2 coefficient above its limit", dict(q2={0: -1.6}), N.COEFF_BOUND, 17),
    ("frequency below the range", dict(freq=0.09), N.FREQ_RANGE, -1),
    ("frequency above the range", dict(freq=5.01), N.FREQ_RANGE, -1),
    ("q1 whole-period peak above pi", dict(q1={0: 2.0, 1: 1.2}), N.Q1_LIMIT, 0),
    ("q2 whole-period peak above pi/2", dict(q2={1: 0.9, 4: 0.9}), N.Q2_LIMIT, 1),
    ("tighter configured q1 limit", dict(q1={1: 1.0}, q1_limit=np.float32(0.9)), N.COEFF_BOUND, 1),
    (
        "tighter configured q1 limit, peak",
        dict(q1={1: 0.6, 2: 0.6}, q1_limit=np.float32(0.8)),
        N.Q1_LIMIT,
        0,
    ),
]


@pytest.mark.parametrize("name,kwargs,code,index", CASES, ids=[c[0] for c in CASES])
def test_each_rule_answers_with_its_nack_code(name, kwargs, code, index):
    got, idx, _ = validate(**kwargs)
    assert got == code
    assert idx == index


def test_the_first_failing_rule_in_rule_8_order_is_the_answer():
    # Everything wrong at once, then fixed one rule at a time in rule order.
    bad = dict(uhp=9, freq=float("inf"), q1={0: 5.0, 16: 0.1}, capacity=7)
    order = [N.BAD_PERIODS, N.NOT_FINITE, N.HARMONIC_CAPACITY, N.COEFF_BOUND, N.FREQ_RANGE]
    fixes = [
        dict(uhp=1),
        dict(freq=7.0),
        dict(capacity=8),
        dict(q1={0: 2.0, 16: 0.1}),
        dict(freq=1.0),
    ]
    kw = dict(bad)
    for want, fix in zip(order, fixes, strict=False):
        assert validate(**kw)[0] == want
        kw.update(fix)
    kw["q1"] = {0: 2.0, 1: 1.5}
    kw["q2"] = {1: 1.2, 2: 1.2}  # peak 1.70 > pi/2
    assert validate(**kw)[0] == N.Q1_LIMIT  # q1 before q2
    kw["q1"] = {0: 0.1}
    assert validate(**kw)[0] == N.Q2_LIMIT


def bound64(c: np.ndarray) -> float:
    """Rule 12 in float64, as the host computes it."""
    c = c.astype(np.float64)
    k = np.arange(512)
    q = np.full(512, c[0])
    curv = 0.0
    for n in range(1, 9):
        idx = (n * k) % 512
        q += c[2 * n - 1] * np.cos(2 * np.pi * idx / 512) + c[2 * n] * np.sin(2 * np.pi * idx / 512)
        curv += n * n * np.hypot(c[2 * n - 1], c[2 * n])
    h = 2 * np.pi / 512
    return float(np.abs(q).max() + h * h / 8 * curv)


def test_the_peak_bound_agrees_with_float64_and_bounds_the_true_peak():
    lib = core_lib()
    rng = np.random.default_rng(5)
    theta = np.linspace(0, 2 * np.pi, 20001)  # dense: its own sampling error is ~1e-8 rad
    n = np.arange(1, 9)[:, None]
    cos_n, sin_n = np.cos(n * theta), np.sin(n * theta)
    for _ in range(300):
        m = int(rng.integers(1, 9))  # harmonics
        c = np.zeros(17, np.float32)
        c[: 1 + 2 * m] = rng.normal(size=1 + 2 * m) * rng.uniform(0.05, 0.6)
        b32 = lib.fl_whole_period_bound(c)
        assert abs(b32 - bound64(c)) <= 2e-5 * max(1.0, bound64(c))
        c64 = c.astype(np.float64)
        true = c64[0] + c64[1::2] @ cos_n + c64[2::2] @ sin_n
        assert np.abs(true).max() <= b32 + 1e-6


def fp(x: np.ndarray):
    """A float32 array as the float* of the C ABI."""
    return x.ctypes.data_as(C.POINTER(C.c_float))


def test_the_sil_exports_the_same_validation_with_its_config_limits():
    with SilDevice() as dev:
        a, b = axes({0: 2.0, 1: 1.2}, {})
        idx = C.c_int16()
        val = C.c_float()
        code = dev.lib.sil_validate_trajectory(
            dev.dev, 1.0, fp(a), fp(b), 17, C.byref(idx), C.byref(val)
        )
        assert code == N.Q1_LIMIT
        assert abs(val.value - bound64(a)) < 1e-4
        a, b = axes({0: 0.1}, {1: 0.3})
        assert dev.lib.sil_validate_trajectory(dev.dev, 1.0, fp(a), fp(b), 17, None, None) == 0
        # Fewer coefficients are zero-padded; more than the capacity, nonzero, are refused.
        assert (
            dev.lib.sil_validate_trajectory(
                dev.dev, 1.0, fp(a[:3].copy()), fp(b[:3].copy()), 3, None, None
            )
            == 0
        )
        a19 = np.zeros(19, np.float32)
        b19 = np.zeros(19, np.float32)
        a19[18] = 0.01
        code = dev.lib.sil_validate_trajectory(
            dev.dev, 1.0, fp(a19), fp(b19), 19, C.byref(idx), None
        )
        assert code == N.HARMONIC_CAPACITY and idx.value == 18


def test_an_invalid_load_is_nacked_over_the_wire_and_nothing_runs():
    with SilDevice() as dev:
        dev.run(2)
        dev.take()
        q1 = [0.0] * 17
        q1[0], q1[1] = 2.0, 1.2
        rep = dev.request(
            P.LoadTrajectory(
                episode_id=1,
                frequency_hz=1.0,
                unrecorded_half_periods=1,
                recorded_periods=1,
                reserved=0,
                q1_coeffs_rad=q1,
                q2_coeffs_rad=[0.0] * 17,
            )
        )
        assert isinstance(rep, P.Nack) and rep.code == N.Q1_LIMIT
        assert rep.detail_value > np.pi
        rep = dev.request(P.Start())
        assert isinstance(rep, P.Nack) and rep.code == N.NOTHING_LOADED
        recs = dev.run(1000, trace=True)
        assert all(r.q1_ref_rad == 0.0 and r.state == P.State.IDLE for r in recs)
