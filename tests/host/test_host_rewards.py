"""Rewards of the report's chapter 5.3 against hand-computed cases."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from flaplab import protocol as P
from flaplab.action import Trajectory
from flaplab.errors import FlaplabError
from flaplab.rewards import AMPS_PER_COUNT, Energy, Integrals, Punishment, Ratio, SquareWave
from flaplab_sim import rig

A = 1.0  # rad
SW = SquareWave(amplitude_deg=math.degrees(A), period_s=2 * math.pi)
F0 = 1 / (2 * math.pi)


def traj(c, f=F0):
    # exact float32 frequency: build through Trajectory (what the rig would receive)
    return Trajectory(f, np.asarray(c, dtype=float))


@pytest.mark.parametrize(
    "coeffs, expected",
    [
        ([0.0], -2 * math.pi),  # P = 0: -A² T
        ([0.5], -2 * math.pi * (1 + 0.25)),  # P = c: ∫S = 0, so -(A² + c²) T
        (
            [0.0, 0.0, 4 / math.pi],
            -(2 * math.pi - 16 / math.pi),
        ),  # the fundamental: -(A² T - T/2 b1²)
        (
            [0.0, 0.3, 0.0],
            -(2 * math.pi + math.pi * 0.09),
        ),  # a cosine is orthogonal to S: adds T/2 a1²
    ],
)
def test_square_wave_reward_over_one_period_matches_hand_computation(coeffs, expected):
    assert SW.reward(traj(coeffs)) == pytest.approx(expected, rel=2e-6)


def test_two_periods_doubles_the_error_at_the_square_waves_frequency():
    two = SquareWave(amplitude_deg=math.degrees(A), period_s=2 * math.pi, periods=2)
    assert two.window_s == (-2 * math.pi, 2 * math.pi)
    c = [0.1, 0.2, 0.9, -0.1, 0.05]
    assert two.reward(traj(c)) == pytest.approx(2 * SW.reward(traj(c)), rel=1e-6)  # f is float32


def test_exact_integral_agrees_with_quadrature_at_a_free_frequency():
    rng = np.random.default_rng(1)
    for periods in (1, 2):
        sw = SquareWave(amplitude_deg=60, period_s=2 * math.pi, periods=periods)
        for _ in range(4):
            t = traj(rng.uniform(-1, 1, 11), f=rng.uniform(0.05, 0.4))
            t0, t1 = sw.window_s

            def g(x, sw=sw, t=t):
                return (sw.square(x) - t.evaluate([x])[0, 0]) ** 2

            pts = list(np.arange(t0, t1, sw.period_s / 2)[1:])
            num = quad(g, t0, t1, points=pts, limit=400, epsabs=1e-12)[0]
            assert sw.error_energy(t) == pytest.approx(num, rel=1e-9)


def test_the_truncated_fourier_series_is_the_optimum_at_fixed_frequency():
    sw = SquareWave()
    best = sw.reward(traj(sw.series_coeffs_rad(5)))
    assert best == pytest.approx(sw.optimum_reward(5), rel=1e-5)
    # by hand: -(A² T - T/2 * 16A²/π² (1 + 1/9 + 1/25))
    a = math.radians(60)
    assert sw.optimum_reward(5) == pytest.approx(
        -(a * a * 2 * math.pi - math.pi * 16 * a * a / math.pi**2 * (1 + 1 / 9 + 1 / 25))
    )
    rng = np.random.default_rng(2)
    for _ in range(50):
        c = sw.series_coeffs_rad(5) + rng.normal(0, 0.02, 11)
        assert sw.reward(traj(c)) < best


def test_square_wave_settings_are_checked():
    with pytest.raises(FlaplabError):
        SquareWave(periods=3)


def test_energy_reward_is_minus_scalar_times_integral_of_abs_current():
    i = Integrals(abs_u=100.0, u=20.0, u2=4000.0, duration_s=2.0)
    assert Energy(reward_scalar=5).reward(i) == pytest.approx(-5 * 100 * AMPS_PER_COUNT)
    assert Energy(reward_scalar=1, amps_per_count=1.0).reward(i) == -100.0


def test_ratio_reward_is_eq_5_9_in_amperes():
    i = Integrals(abs_u=100.0, u=20.0, u2=4000.0, duration_s=2.0)
    # ∫i/∫i² = (k 20) / (k² 4000) = 0.005 / k
    assert Ratio(reward_scalar=3).reward(i) == pytest.approx(3 * 0.005 / AMPS_PER_COUNT)
    neg = Integrals(abs_u=100.0, u=-20.0, u2=4000.0, duration_s=2.0)
    assert Ratio(reward_scalar=1, amps_per_count=1).reward(neg) == pytest.approx(-0.005)
    assert Ratio().reward(Integrals(0.0, 0.0, 0.0, 2.0)) == 0.0


@pytest.mark.parametrize(
    "constant, scalar, degrees, expected",
    [(70, 4, 0.0, -70), (70, 4, 12.5, -120), (70, 10, 3.0, -100), (1, 0.0025, 400, -2)],
)
def test_punishment_is_constant_plus_scalar_times_degrees_out(constant, scalar, degrees, expected):
    assert Punishment(constant, scalar).reward(degrees) == pytest.approx(expected)


def test_punishment_refuses_negative_or_non_finite_degrees():
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(FlaplabError):
            Punishment().reward(bad)


@pytest.mark.parametrize(
    "progress, past, flat, graded",
    [
        (0.0, 0.0, -70.0, -70.0),  # a fault at the start: the whole constant either way
        (1.0, 0.0, -70.0, -35.0),  # at the very end: half of it when graded
        (0.5, 0.0, -70.0, -52.5),
        (0.5, 2.0, -70.0, -60.5),  # 2 degrees past a limit cost 2 x 4
        (1.7, 0.0, -70.0, -35.0),  # progress is clipped to [0, 1]
    ],
)
def test_a_faulted_episode_scores_flat_as_the_report_unless_graded_is_asked_for(
    progress, past, flat, graded
):
    assert Punishment().fault_reward(progress, past) == pytest.approx(flat)
    assert Punishment(fault_grading="graded").fault_reward(progress, past) == pytest.approx(graded)


def test_an_unknown_fault_grading_is_a_clear_error():
    with pytest.raises(FlaplabError, match="fault_grading must be one of"):
        Punishment(fault_grading="gentle")


def test_the_plant_model_uses_the_protocols_amps_per_count():
    # flaplab_sim sits below the host and cannot import the schema: its copy is checked here
    assert rig.COUNT_AMPS == P.AMPS_PER_COUNT == AMPS_PER_COUNT
