"""PIDF + gravity compensation in fixed point against a float64 implementation of the same
difference equations (firmware/lib/flaplab_core/src/pidf.h):

    e = r - y;  P = kp e;  I = clamp(I + ki dt e, +-I_lim);
    D = D + alpha (clamp(-kd (y - y_prev) / dt, +-16384) - D),  alpha = 1 - exp(-2 pi fc dt);
    G = kg sin(y);  u = clamp(P + I + D + G, +-u_lim)
"""

from __future__ import annotations

import numpy as np
import pytest
from fwlib import RATE_HZ, core_lib

from flaplab_sim.rig import RigParams, RigPlant, matched_gains

Q16 = 65536.0
STOCK = dict(kp=859.4367, ki=74484.51, kd=2.203684, fc=30.0, ilim=150.0, kg=0.0, ulim=115.0)


class ReferencePidf:
    """The difference equations above in float64, one tick at a time."""

    def __init__(self, kp, ki, kd, fc, ilim, kg, ulim, rate=RATE_HZ):
        self.kp, self.ki, self.kd, self.kg, self.ilim, self.ulim = kp, ki, kd, kg, ilim, ulim
        self.dt = 1.0 / rate
        self.alpha = 1.0 - np.exp(-2 * np.pi * fc * self.dt)
        self.integ = self.d = 0.0
        self.y_prev = None

    def step(self, r, y):
        """Returns (u, saturated)."""
        if self.y_prev is None:
            self.y_prev = y
        e = r - y
        self.integ = np.clip(self.integ + self.ki * self.dt * e, -self.ilim, self.ilim)
        x = np.clip(-self.kd * (y - self.y_prev) / self.dt, -16384, 16384)
        self.y_prev = y
        self.d += self.alpha * (x - self.d)
        v = self.kp * e + self.integ + self.d + self.kg * np.sin(y)
        return float(np.clip(v, -self.ulim, self.ulim)), abs(v) > self.ulim


def reference(ref, meas, **gains):
    pid = ReferencePidf(**gains)
    out = [pid.step(r, y) for r, y in zip(ref, meas, strict=False)]
    return np.array([u for u, _ in out]), np.array([s for _, s in out], bool)


def run_fixed(ref, meas, kp, ki, kd, fc, ilim, kg, ulim, rate=RATE_HZ):
    lib = core_lib()
    f = np.array([kp, ki, kd, fc, ilim, kg, ulim], np.float32)
    r = np.round(np.asarray(ref) * Q16).astype(np.int32)
    y = np.round(np.asarray(meas) * Q16).astype(np.int32)
    u = np.zeros(len(r), np.int32)
    sat = np.zeros(len(r), np.uint8)
    lib.fl_pidf_run(f, rate, r, y, len(r), u, sat)
    # The reference sees the same quantised inputs the fixed-point code saw.
    return u / 256.0, sat.astype(bool), r / Q16, y / Q16


def closed_loop(ref, gains):
    """The reference controller closing the loop on the rig plant (flaplab_sim.rig, q2 held at 0):
    the measurement a real step response produces, to replay through both implementations."""

    plant, pid = RigPlant(), ReferencePidf(**gains)
    meas = np.zeros(len(ref))
    y = plant.q1_meas_rad
    for k, r in enumerate(ref):
        meas[k] = y
        y = plant.step(pid.step(r, y)[0], 0.0, 1.0 / RATE_HZ)
    return meas


CASES = {
    "step 0.2 rad, measurement at rest": (np.full(3000, 0.2), np.zeros(3000)),
    "step with a settling measurement": (
        np.full(3000, 0.2),
        0.2 * (1 - np.exp(-np.arange(3000) / 400.0)),
    ),
    "ramp 2 rad/s": (np.arange(4000) * 2.0 / RATE_HZ, np.arange(4000) * 2.0 / RATE_HZ - 0.01),
    "ramp with the measurement lagging": (
        np.arange(4000) * 1.0 / RATE_HZ,
        np.maximum(0, (np.arange(4000) - 100) * 1.0 / RATE_HZ),
    ),
}


@pytest.mark.parametrize("name", list(CASES))
def test_pidf_matches_the_reference_difference_equations(name):
    ref, meas = CASES[name]
    u_fx, sat_fx, r_q, y_q = run_fixed(ref, meas, **STOCK)
    u_ref, sat_ref = reference(r_q, y_q, **STOCK)
    # Gains quantised to q16/q8, terms to q16 counts, u floored to q8: within 0.05 counts.
    assert np.abs(u_fx - u_ref).max() <= 0.05
    near_limit = np.abs(np.abs(u_ref) - STOCK["ulim"]) < 0.05
    assert np.array_equal(sat_fx[~near_limit], sat_ref[~near_limit])


def test_a_step_response_in_closed_loop_agrees_on_the_real_measurement():

    g = matched_gains()
    ref = np.where(np.arange(6500) > 100, 0.1, 0.0)
    gains = dict(
        kp=g["kp_counts_per_rad"],
        ki=g["ki_counts_per_rad_s"],
        kd=g["kd_counts_s_per_rad"],
        fc=g["d_cutoff_hz"],
        ilim=150.0,
        kg=RigParams().gravity_gain_counts,
        ulim=115.0,
    )
    meas = closed_loop(ref, gains)
    u_fx, _, r_q, y_q = run_fixed(ref, meas, **gains)
    u_ref, _ = reference(r_q, y_q, **gains)
    assert np.abs(u_fx - u_ref).max() <= 0.05
    assert abs(meas[-1] - 0.1) < 0.001  # and the loop does settle on the step


def test_the_integral_is_clamped_and_the_effort_saturates():
    n = 20000
    ref = np.full(n, 0.05)
    meas = np.zeros(n)
    gains = dict(STOCK, kp=100.0, ilim=20.0, ulim=25.0)
    u_fx, sat_fx, r_q, y_q = run_fixed(ref, meas, **gains)
    u_ref, _ = reference(r_q, y_q, **gains)
    assert np.abs(u_fx - u_ref).max() <= 0.05
    assert abs(u_fx[-1] - 25.0) < 1e-9  # 5 (P) + 20 (clamped I) = 25 = the limit exactly
    big = dict(gains, ilim=150.0)
    u2, sat2, _, _ = run_fixed(ref, meas, **big)
    assert u2.max() == 25.0 and sat2[-1]


def test_gravity_compensation_is_kg_sin_q1():
    q = np.linspace(-3.1, 3.1, 41)
    for qi in q:
        ref = np.full(3, qi)
        meas = np.full(3, qi)
        gains = dict(STOCK, kg=37.5, ulim=200.0)
        u, _, _, y_q = run_fixed(ref, meas, **gains)
        assert abs(u[-1] - 37.5 * np.sin(y_q[-1])) <= 0.01


@pytest.mark.parametrize("cutoff_hz", [5.0, 30.0, 300.0])
def test_the_derivative_low_pass_has_its_cutoff(cutoff_hz):
    # A measured ramp of exactly 13 q16 steps per tick (~1.29 rad/s, no quantisation noise): the
    # derivative term is a first-order response to -kd * v with time constant 1 / (2 pi fc).
    n = 3000
    v = 13 / 65536 * RATE_HZ
    meas = np.arange(n) * 13 / 65536
    gains = dict(STOCK, kp=0.0, ki=0.0, kd=2.0, fc=cutoff_hz, ulim=200.0)
    u, _, _, _ = run_fixed(meas, meas, **gains)
    # The derivative input steps at tick 1 (tick 0 primes y_prev): after k more ticks
    # D = -kd v (1 - exp(-2 pi fc k / rate)), the continuous law sampled.
    for k in (1, 2, 5, 20, 100):
        want = -2.0 * v * (1 - np.exp(-2 * np.pi * cutoff_hz * k / RATE_HZ))
        assert abs(u[k] - want) < 0.02  # alpha in q16, D floored
    assert abs(u[-1] + 2.0 * v) < 0.01
