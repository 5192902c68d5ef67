"""The host's out-of-bounds decision is the firmware's, by construction: flaplab.action asks the
compiled core's own validator. Judged here against a SIL device configured over the wire (the
limits as SET_CONFIG leaves them on the device): random actions of the energy, ratio and a wider
space that exercises every rule, and trajectories scaled to within a few float32 steps of a limit,
where a float64 re-implementation of rule 12 decides differently from the device."""

import math

import numpy as np
import pytest

from device_verdict import validate_trajectory as device_verdict
from flaplab import protocol as P
from flaplab.action import ActionSpace, AxisSpec, Trajectory
from flaplab.experiments import load_experiment

DEVICE_FREQ_HZ = (0.1, 5.0)  # the core's HELLO range


N = P.NackCode


def spaces():
    # (name, action space, actions, z scale): table 5.2's random actions are nearly all far out of
    # bounds, so a second set draws z in [-0.55, 0.55]^29, where about half are in bounds
    yield "energy_sil", load_experiment("energy_sil").action, 3_000, 1.0
    yield "energy_sil_mid", load_experiment("energy_sil").action, 2_000, 0.55
    # wider than any experiment, so every rule decides some actions: coefficient bound (q2 up to
    # 95 deg > its 90 deg limit), frequency range (0.05-5.5 Hz vs the device's 0.1-5), q1 and q2
    # peaks
    yield (
        "wide",
        ActionSpace(
            q1=AxisSpec(3, 120.0, 30.0, 180.0),
            q2=AxisSpec(2, 95.0, 20.0, 90.0),
            frequency_bounds_hz=(0.05, 5.5),
        ),
        3_000,
        1.0,
    )
    yield "ratio_2", load_experiment("ratio_2").action, 1_000, 1.0


def device_config(space):
    return {
        "q1_limit_rad": space.q1.position_limit_rad32,
        "q2_limit_rad": space.q2.position_limit_rad32,
    }


def agree(space, trajs):
    """Host and device verdicts side by side; asserts the host's bound is the device's."""
    config = device_config(space)
    verdicts = {}
    for traj, host in zip(trajs, space.check_many(trajs, DEVICE_FREQ_HZ), strict=True):
        q1, q2 = traj.wire_coeffs()
        fw = device_verdict(traj.frequency_hz, q1, q2, config=config)
        fw_reason = None if fw.ok else fw.code
        assert host.reason is fw_reason, f"host {host.reason or 'ok'}, device {fw_reason or 'ok'}"
        if fw_reason in (N.Q1_LIMIT, N.Q2_LIMIT):  # the device's bound is the host's, bit for bit
            b = host.q1_bound_rad if fw_reason is N.Q1_LIMIT else host.q2_bound_rad
            assert np.float32(fw.detail_value) == np.float32(b)
        verdicts[fw_reason] = verdicts.get(fw_reason, 0) + 1
    return verdicts


@pytest.mark.slow
@pytest.mark.parametrize("name, space, n, scale", list(spaces()), ids=[s[0] for s in spaces()])
def test_host_and_device_agree_on_every_random_action(name, space, n, scale):
    rng = np.random.default_rng(20240611)
    verdicts = agree(space, [space.to_trajectory(z) for z in scale * space.sample(rng, n)])
    if name == "wide":  # every rule was exercised
        assert {None, N.COEFF_BOUND, N.FREQ_RANGE, N.Q1_LIMIT, N.Q2_LIMIT} <= set(verdicts)
        assert min(verdicts.values()) >= 20
    if name == "energy_sil_mid":
        assert 0.3 < verdicts.get(None, 0) / n < 0.7


def float64_bound(c) -> float:
    """Rule 12 in float64 (the host's old, separate implementation), for the edge cases only."""
    c = np.asarray(c, dtype=np.float64)
    m = (len(c) - 1) // 2
    k = np.arange(512)
    q = np.full(512, c[0])
    for n in range(1, m + 1):
        phase = 2 * np.pi * ((n * k) % 512) / 512
        q += c[2 * n - 1] * np.cos(phase) + c[2 * n] * np.sin(phase)
    curvature = sum(n * n * math.hypot(c[2 * n - 1], c[2 * n]) for n in range(1, m + 1))
    return float(np.max(np.abs(q)) + (2 * np.pi / 512) ** 2 / 8 * curvature)


@pytest.mark.slow
def test_host_and_device_agree_within_float32_steps_of_the_limit_where_float64_would_not():
    # in-bounds energy shapes scaled so that their q1 bound lands within +-1e-6 relative of the
    # 180 deg limit (a few float32 steps): the decision that matters, at its very edge
    space = load_experiment("energy_sil").action
    rng = np.random.default_rng(7)
    limit = space.q1.position_limit_rad32
    trajs = []
    for z in 0.4 * space.sample(rng, 1500):
        t = space.to_trajectory(z)
        s = limit / float64_bound(t.q1_coeffs_rad) * (1.0 + rng.uniform(-1e-6, 1e-6))
        trajs.append(Trajectory(t.frequency_hz, t.q1_coeffs_rad * s, t.q2_coeffs_rad))
    verdicts = agree(space, trajs)
    assert verdicts.get(None, 0) > 300 and verdicts.get(N.Q1_LIMIT, 0) > 300
    # the edge is real: a float64 decision disagrees with the device on some of these
    float64_differs = sum(
        (float64_bound(t.q1_coeffs_rad) > limit) != c.out_of_bounds
        for t, c in zip(trajs, space.check_many(trajs, DEVICE_FREQ_HZ), strict=True)
    )
    assert float64_differs >= 10
