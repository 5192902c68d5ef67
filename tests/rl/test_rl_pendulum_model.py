"""The chapter 4 pendulum model against scipy's solve_ivp and the physics it must keep."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flaplab_sim.pendulum import (
    PendulumParams,
    advance_zoh,
    energy_j,
    saturate_torque,
    simulate,
)

PARAMS = PendulumParams()
PERIOD_S = 0.02  # the 50 Hz control period of the environment
SUBSTEPS = 20  # 1 ms RK4 steps, as the environment integrates


def reference(params, q0, qd0, torques, period_s):
    """The same ODE written out here from its parameters, integrated by solve_ivp period by period
    (the torque is piecewise constant, so each period is integrated on its own)."""
    m, l, g = params.mass_kg, params.arm_m, params.gravity_m_s2
    y = np.array([q0, qd0], dtype=float)
    out = [y.copy()]
    for tau in torques:
        tau = min(max(tau, -params.torque_limit_nm), params.torque_limit_nm)
        sol = solve_ivp(
            lambda t, s, tau=tau: [s[1], (tau - m * g * l * math.sin(s[0])) / (m * l * l)],
            (0.0, period_s),
            y,
            method="DOP853",
            rtol=1e-10,
            atol=1e-12,
        )
        y = sol.y[:, -1]
        out.append(y.copy())
    return np.array(out)


CASES = [
    # name, q0, qd0, torque sequence over 3 s (150 control periods)
    ("free swing from 1 rad", 1.0, 0.0, np.zeros(150)),
    ("free swing near upright", 3.0, 0.0, np.zeros(150)),
    ("random torques within the limit", 0.0, 0.0, np.random.default_rng(7).uniform(-20, 20, 150)),
    (
        "torques beyond the limit are saturated",
        0.2,
        -1.0,
        np.random.default_rng(8).uniform(-60, 60, 150),
    ),
    ("over the top under full torque", 0.0, 0.0, np.full(150, 20.0)),
]


@pytest.mark.parametrize("name,q0,qd0,torques", CASES, ids=[c[0] for c in CASES])
def test_model_agrees_with_solve_ivp_to_1e_6_rad_over_3_s(name, q0, qd0, torques):
    ours = simulate(PARAMS, q0, qd0, torques, PERIOD_S, SUBSTEPS)
    ref = reference(PARAMS, q0, qd0, torques, PERIOD_S)
    assert np.max(np.abs(ours[:, 0] - ref[:, 0])) < 1e-6
    assert np.max(np.abs(ours[:, 1] - ref[:, 1])) < 1e-5


@pytest.mark.parametrize("q0", [0.1, 1.5, 3.0])
def test_energy_is_conserved_without_input_over_10_s(q0):
    states = simulate(PARAMS, q0, 0.0, np.zeros(500), PERIOD_S, SUBSTEPS)
    e = np.array([energy_j(q, qd, *PARAMS.args) for q, qd in states])
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-6


def test_energy_gained_in_a_period_equals_the_work_of_the_torque():
    q_out, qd_out = np.empty(SUBSTEPS + 1), np.empty(SUBSTEPS + 1)
    tau = advance_zoh(
        0.3, 2.0, 7.5, PERIOD_S, SUBSTEPS, *PARAMS.args, PARAMS.torque_limit_nm, q_out, qd_out
    )
    work = tau * (q_out[-1] - q_out[0])  # constant torque: W = tau * delta q
    gained = energy_j(q_out[-1], qd_out[-1], *PARAMS.args) - energy_j(0.3, 2.0, *PARAMS.args)
    assert gained == pytest.approx(work, rel=1e-9)


def test_equilibrium_at_zero_angle_is_kept_without_input():
    states = simulate(PARAMS, 0.0, 0.0, np.zeros(100), PERIOD_S, SUBSTEPS)
    assert np.all(states == 0.0)


def test_small_swings_have_the_period_of_a_simple_pendulum():
    # q'' = -(g/l) q for small q: zero crossings every pi*sqrt(l/g)
    dt = 0.01
    q = simulate(PARAMS, 0.0, 0.01, np.zeros(600), dt, 10)[:, 0]
    k = np.flatnonzero(np.sign(q[1:-1]) != np.sign(q[2:])) + 1  # q[k] and q[k+1] straddle 0
    t_cross = (k + q[k] / (q[k] - q[k + 1])) * dt
    assert len(t_cross) >= 5
    half_period = np.mean(np.diff(t_cross))
    assert half_period == pytest.approx(math.pi * math.sqrt(1.0 / PARAMS.gravity_m_s2), rel=1e-4)


@pytest.mark.parametrize("tau,expected", [(25.0, 20.0), (-25.0, -20.0), (3.0, 3.0), (-20.0, -20.0)])
def test_torque_saturates_at_the_motor_limit(tau, expected):
    assert saturate_torque(tau, PARAMS.torque_limit_nm) == expected


@pytest.mark.parametrize(
    "field,value",
    [
        ("mass_kg", 0.0),
        ("arm_m", -1.0),
        ("torque_limit_nm", float("nan")),
        ("gravity_m_s2", -9.8),
    ],
)
def test_invalid_parameters_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        PendulumParams(**{field: value})


def test_simulate_refuses_non_finite_torques():
    with pytest.raises(ValueError, match="finite"):
        simulate(PARAMS, 0.0, 0.0, np.array([0.0, float("inf")]), PERIOD_S, SUBSTEPS)
