"""The chapter 4 reward on hand-built trajectories: flaps, their ratio, punishments, out of
bounds."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from flaplab.rl.env import FlapPendulumConfig
from flaplab.rl.reward import EpisodeScorer, FlapTracker, end_punishment, step_punishment

DT = 0.001  # substep of the environment
SUB = 20  # substeps per 50 Hz control step
W = 2 * math.pi  # 1 Hz flapping
G = 9.80665


LEAD_S = 0.0095  # the periodic shapes start this far into their period, so crossings fall
# mid-substep (at t = 0.9905, 1.9905, 2.9905 s): in steps 49, 99 and 149


def shape(a, b, lead_s=LEAD_S):
    """q = a sin(wt') + b sin(2wt'), t' = t + lead_s: one positive crossing per period, at
    t' = 1, 2, 3 s; with b > 0 the positive stroke is the fast one. Returns q, q', and the torque
    that makes the pendulum (1 kg, 1 m) follow it (inverse dynamics)."""
    q = lambda t: a * math.sin(W * (t + lead_s)) + b * math.sin(2 * W * (t + lead_s))
    qd = lambda t: W * (a * math.cos(W * (t + lead_s)) + 2 * b * math.cos(2 * W * (t + lead_s)))
    qdd = lambda t: (
        -W * W * (a * math.sin(W * (t + lead_s)) + 4 * b * math.sin(2 * W * (t + lead_s)))
    )
    tau = lambda t: qdd(t) + G * math.sin(q(t))
    return q, qd, tau


def sampled(fns, seconds):
    q, qd, tau = fns
    t = np.arange(1, round(seconds / DT) + 1) * DT  # sample i ends the interval (t - DT, t]
    return (
        np.array([q(x) for x in t]),
        np.array([qd(x) for x in t]),
        np.array([tau(x - DT / 2) for x in t]),
    )  # torque over each interval: its midpoint


def tracker_for(fns, **kwargs):
    q, qd, _ = fns
    return FlapTracker(q0_rad=q(0.0), qd0_rad_s=qd(0.0), **kwargs)


def expected_ratio(fns, t0, t1):
    _, qd, tau = fns
    pts = np.linspace(t0, t1, 41)
    h = quad(lambda t: qd(t) ** 3, t0, t1, limit=400, points=pts[1:-1])[0]
    e = quad(lambda t: max(0.0, qd(t) * tau(t)), t0, t1, limit=400, points=pts[1:-1])[0]
    return h, e


def score(fns, seconds, punishment="end", **overrides):
    """Feed a hand-built trajectory through the scorer in 50 Hz steps, as the environment does."""
    scorer = EpisodeScorer(FlapPendulumConfig(punishment=punishment, **overrides))
    scorer.reset(fns[0](0.0), fns[1](0.0))
    q, qd, tau = sampled(fns, seconds)
    steps = [
        scorer.score_step(
            q[i : i + SUB], qd[i : i + SUB], tau[i : i + SUB], DT, last=i + SUB >= len(q)
        )
        for i in range(0, len(q), SUB)
    ]
    return scorer, steps


def test_a_clean_flap_is_rewarded_with_its_heuristic_over_input_energy():
    fns = shape(0.5, 0.15)
    scorer, steps = score(fns, 3.0)
    h, e = expected_ratio(fns, 1.0 - LEAD_S, 2.0 - LEAD_S)
    assert h > 0 and e > 0
    rewarded = [i for i, s in enumerate(steps) if s.flaps]
    # the crossing at 0.9905 s only opens the first flap; flaps end at 1.9905 s and 2.9905 s
    assert rewarded == [99, 149]
    assert steps[99].flap_reward == pytest.approx(h / e, rel=1e-4)
    assert steps[149].flap_reward == pytest.approx(h / e, rel=1e-4)
    assert sum(s.total for s in steps) == pytest.approx(2 * h / e, rel=1e-4)  # nothing else
    assert scorer.summary()["flaps"] == 2 and scorer.summary()["out_of_bounds_steps"] == 0


def test_a_flap_with_the_slow_stroke_positive_has_a_negative_reward():
    fns = shape(0.5, -0.15)
    _, steps = score(fns, 3.0)
    h, e = expected_ratio(fns, 1.0 - LEAD_S, 2.0 - LEAD_S)
    assert h < 0
    assert steps[99].flap_reward == pytest.approx(h / e, rel=1e-4)


@pytest.mark.parametrize(
    "a,b,case",
    [
        (0.05, 0.015, "both half-swings below 0.1 rad"),
        (0.09, 0.0, "a symmetric swing of 0.09 rad"),
    ],
)
def test_a_too_small_swing_completes_flaps_but_earns_nothing(a, b, case):
    scorer, steps = score(shape(a, b), 3.0, punishment="end")
    assert scorer.tracker.flaps_completed == 2
    assert all(s.flap_reward == 0.0 and s.flaps == 0 for s in steps)
    # no flap counted: the end punishment is the distance by which each threshold was missed
    missed = (0.1 - scorer.tracker.episode_max_rad) + (0.1 + scorer.tracker.episode_min_rad)
    assert steps[-1].guiding == pytest.approx(-missed) and missed > 0
    assert sum(s.total for s in steps) == pytest.approx(-missed)


def test_a_lopsided_swing_does_not_count_because_amplitude_is_measured_on_both_sides():
    # q = 0.2 sin + 0.18 (1 - cos): out to +0.45 rad but back only to -0.09 rad, once per period
    q = lambda t: 0.2 * math.sin(W * (t + LEAD_S)) + 0.18 * (1 - math.cos(W * (t + LEAD_S)))
    qd = lambda t: 0.2 * W * math.cos(W * (t + LEAD_S)) + 0.18 * W * math.sin(W * (t + LEAD_S))
    scorer, steps = score((q, qd, lambda t: 0.0), 3.0)
    assert scorer.tracker.episode_max_rad > 0.4 and -0.1 < scorer.tracker.episode_min_rad < -0.08
    assert scorer.tracker.flaps_completed == 2
    assert all(s.flaps == 0 and s.flap_reward == 0.0 for s in steps)


def test_an_out_of_bounds_swing_costs_ten_for_every_step_beyond_half_a_rotation():
    # a swing out to 3.5 rad and back: beyond pi for a stretch of steps
    q = lambda t: 3.5 * math.sin(math.pi * t / 2)  # up to 3.5 rad at t = 1 s, back at t = 2 s
    qd = lambda t: 3.5 * math.pi / 2 * math.cos(math.pi * t / 2)
    scorer, steps = score((q, qd, lambda t: 0.0), 2.0, punishment="end")
    ends = np.array([q((i + 1) * SUB * DT) for i in range(len(steps))])
    beyond = np.abs(ends) > math.pi
    assert beyond.sum() > 0
    assert [s.out_of_bounds for s in steps] == list(beyond)
    for s, out in zip(steps[:-1], beyond[:-1], strict=False):
        assert s.total == (-10.0 if out else 0.0)
    assert scorer.summary()["out_of_bounds_steps"] == beyond.sum()


def test_the_step_punishment_is_paid_until_each_threshold_is_reached():
    # a ramp that reaches +0.1 at t = 0.5 s and -0.1 never: q = 0.2 t
    q = lambda t: 0.2 * t
    scorer, steps = score((q, lambda t: 0.2, lambda t: 0.0), 1.0, punishment="step")
    for i, s in enumerate(steps):
        qe = q((i + 1) * SUB * DT)
        upper = (0.1 - qe) if qe < 0.1 else 0.0  # +0.1 not yet reached
        lower = qe + 0.1  # -0.1 never reached
        assert s.guiding == pytest.approx(-0.01 * (upper + lower))
        assert s.total == pytest.approx(s.guiding)


def test_the_step_punishment_stops_once_both_thresholds_are_reached():
    _, steps = score(shape(0.5, 0.15), 3.0, punishment="step")
    # +0.1 is passed in the first steps, -0.1 after the half period (t = 0.5 s): no punishment later
    assert steps[0].guiding < 0
    assert all(s.guiding == 0.0 for s in steps[30:])


def test_the_end_punishment_is_not_given_when_a_flap_counted():
    _, steps = score(shape(0.5, 0.15), 3.0, punishment="end")
    assert all(s.guiding == 0.0 for s in steps)


@pytest.mark.parametrize(
    "q,qmax,qmin,expected",
    [
        (0.0, 0.0, 0.0, -0.01 * 0.2),  # at rest: distance 0.1 to each threshold
        (0.05, 0.05, 0.0, -0.01 * (0.05 + 0.15)),
        (0.0, 0.12, -0.03, -0.01 * 0.1),  # +0.1 reached, 0.1 left to -0.1
        (-0.2, 0.12, -0.2, 0.0),  # both reached
    ],
)
def test_step_punishment_cases(q, qmax, qmin, expected):
    assert step_punishment(q, qmax, qmin, 0.1, 0.01) == pytest.approx(expected)


@pytest.mark.parametrize(
    "qmax,qmin,flaps,expected",
    [
        (0.0, 0.0, 0, -0.2),
        (0.04, -0.07, 0, -(0.06 + 0.03)),
        (0.5, -0.5, 0, 0.0),  # both thresholds reached, no flap: nothing missed
        (0.04, -0.07, 1, 0.0),  # a flap counted: no punishment
    ],
)
def test_end_punishment_cases(qmax, qmin, flaps, expected):
    assert end_punishment(qmax, qmin, 0.1, flaps) == pytest.approx(expected)


def test_a_flap_without_input_energy_is_divided_by_the_energy_floor():
    fns = shape(0.5, 0.15)
    q, qd, _ = sampled(fns, 3.0)
    tracker = tracker_for(fns, energy_floor_j=1e-3)
    step = tracker.feed(q, qd, 0.0, DT)  # zero torque: E = 0
    h, _ = expected_ratio(fns, 1.0 - LEAD_S, 2.0 - LEAD_S)
    assert step.counted == 2
    assert step.reward == pytest.approx(2 * h / 1e-3, rel=1e-4)
    assert math.isfinite(step.reward)


def test_flap_detection_does_not_depend_on_how_the_trajectory_is_chunked():
    fns = shape(0.5, 0.15)
    q, qd, tau = sampled(fns, 3.0)
    whole = tracker_for(fns).feed(q, qd, tau, DT)
    tracker = tracker_for(fns)
    rng = np.random.default_rng(0)
    cuts = np.sort(rng.choice(np.arange(1, len(q)), 40, replace=False))
    parts = [
        tracker.feed(q[a:b], qd[a:b], tau[a:b], DT)
        for a, b in zip([0, *cuts], [*cuts, len(q)], strict=False)
    ]
    assert sum(p.reward for p in parts) == pytest.approx(whole.reward, rel=1e-12)
    assert sum(p.counted for p in parts) == whole.counted == 2


@pytest.mark.parametrize("dt_s", [0.004, 0.01])
def test_flap_reward_converges_with_coarser_sampling(dt_s):
    fns = shape(0.5, 0.15)
    h, e = expected_ratio(fns, 1.0 - LEAD_S, 2.0 - LEAD_S)
    q, qd, tau = fns
    t = np.arange(1, round(3.0 / dt_s) + 1) * dt_s
    step = tracker_for(fns).feed(
        [q(x) for x in t], [qd(x) for x in t], [tau(x - dt_s / 2) for x in t], dt_s
    )
    assert step.counted == 2
    assert step.reward == pytest.approx(2 * h / e, rel=1e-2 if dt_s > 0.005 else 2e-3)


def test_non_finite_samples_are_refused_and_change_nothing():
    tracker = FlapTracker()
    before = tracker.state.copy()
    with pytest.raises(ValueError, match="finite"):
        tracker.feed([0.1, float("nan")], [0.0, 0.0], 0.0, DT)
    assert np.array_equal(tracker.state, before)
