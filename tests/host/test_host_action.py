"""The Fourier action space (report eq. 5.4-5.5) and the whole-period limit rule (SPEC §6.5)."""

import math

import numpy as np
import pytest

from flaplab import protocol as P
from flaplab.action import ActionSpace, AxisSpec, Trajectory, fourier_eval
from flaplab.errors import FlaplabError

H = 2 * math.pi / 512  # rule 12's sample spacing

#: An axis that can hold any coefficient: the bound of its check is the core's, unlimited.
UNLIMITED = ActionSpace(q1=AxisSpec(8, 360.0, 360.0, 1e6), frequency_hz=1.0)


def peak_bound_rad(coeffs) -> float:
    """The firmware core's rule-12 bound of one axis (float32), through ActionSpace.check."""
    return UNLIMITED.check(Trajectory(1.0, coeffs)).q1_bound_rad


ENERGY = ActionSpace(
    q1=AxisSpec(7, 90.0, 0.0, 180.0), q2=AxisSpec(7, 20.0, 20.0, 90.0), frequency_hz=0.5
)
RATIO = ActionSpace(
    q1=AxisSpec(4, 90.0, 0.0, 180.0),
    q2=AxisSpec(4, 20.0, 20.0, 90.0),
    frequency_bounds_hz=(0.25, 1.0),
)


@pytest.mark.parametrize(
    "space, dim, first, last",
    [
        (ActionSpace(q1=AxisSpec(5, 85, 85), frequency_hz=0.2), 11, "q1.a0", "q1.b5"),
        (ActionSpace(q1=AxisSpec(5, 85, 85), frequency_bounds_hz=(0.1, 0.3)), 12, "q1.a0", "f"),
        (ENERGY, 14 + 15, "q1.a1", "q2.b7"),
        (RATIO, 8 + 9 + 1, "q1.a1", "f"),
    ],
)
def test_dimension_and_layout_follow_eq_5_5_with_fixed_dc_terms_left_out(space, dim, first, last):
    names = space.names()
    assert space.dim == dim == len(names)
    assert (names[0], names[-1]) == (first, last)


def test_the_corners_of_the_box_are_exactly_the_coefficient_limits():
    traj = ENERGY.to_trajectory(np.ones(ENERGY.dim))
    assert traj.q1_coeffs_rad[0] == 0.0  # q1 DC fixed at 0 (table 5.2)
    assert np.allclose(traj.q1_coeffs_rad[1:], math.radians(90.0), rtol=1e-7)
    assert np.allclose(traj.q2_coeffs_rad, math.radians(20.0), rtol=1e-7)
    low = ENERGY.to_trajectory(-np.ones(ENERGY.dim))
    assert np.allclose(low.q1_coeffs_rad[1:], -math.radians(90.0), rtol=1e-7)


def test_free_frequency_maps_the_last_entry_linearly_onto_its_bounds():
    z = np.zeros(RATIO.dim)
    for zf, f in [(-1.0, 0.25), (1.0, 1.0), (0.0, 0.625)]:
        z[-1] = zf
        assert RATIO.to_trajectory(z).frequency_hz == pytest.approx(f, rel=1e-7)


def test_z_round_trips_through_coefficients():
    rng = np.random.default_rng(3)
    for space in (ENERGY, RATIO):
        z = space.sample(rng)
        assert np.allclose(space.to_z(space.to_trajectory(z)), z, atol=1e-6)


@pytest.mark.parametrize("bad", [np.full(29, 1.0001), np.r_[np.zeros(28), np.nan], np.zeros(28)])
def test_actions_outside_the_box_non_finite_or_misshapen_are_refused(bad):
    with pytest.raises(FlaplabError):
        ENERGY.to_trajectory(bad)


def test_trajectory_holds_exactly_the_float32_values_the_wire_carries():
    traj = Trajectory(0.3, [0.1, 1 / 3, 2 / 3])
    assert traj.q1_coeffs_rad[1] == float(np.float32(1 / 3))
    assert traj.frequency_hz == float(np.float32(0.3))
    q1, q2 = traj.wire_coeffs()
    assert len(q1) == len(q2) == 17 and q1[3:] == [0.0] * 14


@pytest.mark.parametrize(
    "coeffs, expected",
    [
        ([0.5], 0.5),  # DC only: no curvature term
        ([-0.7], 0.7),
        ([0.0, 1.0, 0.0], 1.0 + H * H / 8 * 1.0),  # cos: sampled peak 1 at k = 0
        ([0.0, 0.0, 0.0, 0.0, 2.0], 2.0 + H * H / 8 * 4 * 2.0),  # sin 2θ: peak at k = 64, n² = 4
        (
            [0.2, 0.3, 0.4],
            0.2
            + max(
                abs(
                    0.3 * np.cos(2 * np.pi * np.arange(512) / 512)
                    + 0.4 * np.sin(2 * np.pi * np.arange(512) / 512)
                    + 0.2
                )
            )
            - 0.2
            + H * H / 8 * 0.5,
        ),
    ],
)
def test_the_cores_peak_bound_matches_hand_computed_cases_to_float32_rounding(coeffs, expected):
    assert peak_bound_rad(coeffs) == pytest.approx(expected, rel=1e-6)


@pytest.mark.slow
def test_the_cores_peak_bound_is_never_below_the_true_peak():
    rng = np.random.default_rng(7)
    theta = np.linspace(0, 2 * np.pi, 40_001)
    trajs = [Trajectory(1.0, rng.uniform(-1, 1, 15) * rng.uniform(0.1, 2)) for _ in range(200)]
    for t, check in zip(trajs, UNLIMITED.check_many(trajs), strict=True):
        assert np.max(np.abs(fourier_eval(t.q1_coeffs_rad, theta))) <= check.q1_bound_rad + 1e-6


def test_out_of_bounds_decision_and_degrees_at_the_limit():
    space = ActionSpace(
        q1=AxisSpec(1, 180.0, 0.0, 180.0), q2=AxisSpec(1, 90.0, 0.0, 90.0), frequency_hz=1.0
    )
    inside = space.check(Trajectory(1.0, [0.0, math.radians(179.0), 0.0]))
    assert not inside.out_of_bounds and inside.degrees_out == 0.0 and inside.reason is None
    # a1 = 180 deg: sampled peak is the limit, the curvature margin pushes the bound over it
    edge = space.check(Trajectory(1.0, [0.0, math.radians(180.0), 0.0]))
    assert edge.out_of_bounds and edge.reason is P.NackCode.Q1_LIMIT
    a1 = float(np.float32(math.pi))  # the float32 coefficient the wire carries
    assert edge.degrees_out == pytest.approx(math.degrees(a1 + H * H / 8 * a1) - 180.0, abs=5e-5)
    # both axes over: degrees add up; the NACK reason is the first rule that fails (q1)
    both = space.check(
        Trajectory(
            1.0,
            [0.0, math.radians(140.0), math.radians(140.0)],
            [0.0, math.radians(70.0), math.radians(70.0)],
        )
    )
    b1 = math.degrees(peak_bound_rad([0.0, math.radians(140.0), math.radians(140.0)])) - 180.0
    b2 = math.degrees(peak_bound_rad([0.0, math.radians(70.0), math.radians(70.0)])) - 90.0
    assert both.reason is P.NackCode.Q1_LIMIT and both.degrees_out == pytest.approx(
        b1 + b2, rel=1e-6
    )


def test_coefficient_and_frequency_rules_come_before_the_peak_rules():
    space = ActionSpace(q1=AxisSpec(1, 180.0, 0.0, 180.0), frequency_hz=1.0)
    assert (
        space.check(Trajectory(1.0, [0.0, 0.0, math.radians(181.0)])).reason
        is P.NackCode.COEFF_BOUND
    )
    assert (
        space.check(Trajectory(6.0, [0.0, 0.1, 0.0]), device_freq_range_hz=(0.1, 5.0)).reason
        is P.NackCode.FREQ_RANGE
    )
    with pytest.raises(FlaplabError):
        space.check(Trajectory(1.0, [0.0, np.inf, 0.0]))


def test_axes_without_a_position_limit_are_never_out_of_bounds():
    space = ActionSpace(q1=AxisSpec(5, 85, 85), frequency_hz=0.2)
    assert not space.check(space.to_trajectory(np.ones(11))).out_of_bounds


def test_most_random_energy_actions_are_out_of_bounds_as_in_the_reports_warm_up():
    rng = np.random.default_rng(0)
    oob = [ENERGY.check(ENERGY.to_trajectory(z)).out_of_bounds for z in ENERGY.sample(rng, 300)]
    assert 0.5 < np.mean(oob) < 1.0
