"""The host's out-of-bounds decision is the firmware's: 10,000 random actions of the energy
experiment, 5,000 more near its limit, a wider space that exercises every rule and the ratio
space, each judged by flaplab.action and by the compiled firmware core's own validator (SIL)."""

import numpy as np
import pytest

from flaplab.action import ActionSpace, AxisSpec
from flaplab.experiments import load_experiment
from flaplab.validator import validate_trajectory as validate

DEVICE_FREQ_HZ = (0.1, 5.0)  # the core's HELLO range
#: float32 (firmware) and float64 (host) bounds may land on either side of a limit only when the
#: bound is this close to it (rule 12: ~1e-7 relative rounding of a sum of <= 17 terms)
EDGE_RAD = 2e-5


def spaces():
    # (name, action space, actions, z scale): table 5.2's random actions are nearly all far out of
    # bounds, so a second set draws z in [-0.55, 0.55]^29, where about half are in bounds and the
    # bounds sit close to the 180 deg limit: the decision that matters, at its edge
    yield "energy_sil", load_experiment("energy_sil").action, 10_000, 1.0
    yield "energy_sil_edge", load_experiment("energy_sil").action, 5_000, 0.55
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
        10_000,
        1.0,
    )
    yield "ratio_2", load_experiment("ratio_2").action, 2_000, 1.0


@pytest.mark.slow
@pytest.mark.parametrize("name, space, n, scale", list(spaces()), ids=[s[0] for s in spaces()])
def test_host_and_firmware_agree_on_random_actions(name, space, n, scale):
    rng = np.random.default_rng(20240611)
    config = {
        "q1_limit_rad": space.q1.position_limit_rad32,
        "q2_limit_rad": space.q2.position_limit_rad32,
    }
    agree = near_edge = 0
    verdicts = {}
    for z in scale * space.sample(rng, n):
        traj = space.to_trajectory(z)
        host = space.check(traj, DEVICE_FREQ_HZ)
        q1, q2 = traj.wire_coeffs()
        fw = validate(traj.frequency_hz, q1, q2, config=config)
        fw_reason = "" if fw.ok else fw.code.name
        verdicts[host.reason] = verdicts.get(host.reason, 0) + 1
        if fw_reason == host.reason:
            agree += 1
            if fw_reason in (
                "Q1_LIMIT",
                "Q2_LIMIT",
            ):  # the firmware's bound is the host's, in float32
                b = host.q1_bound_rad if fw_reason == "Q1_LIMIT" else host.q2_bound_rad
                assert fw.detail_value == pytest.approx(b, abs=EDGE_RAD)
            continue
        bounds = [
            (host.q1_bound_rad, config["q1_limit_rad"]),
            (host.q2_bound_rad, config["q2_limit_rad"]),
        ]
        assert min(abs(b - lim) for b, lim in bounds) < EDGE_RAD, (
            f"host says {host.reason or 'ok'}, firmware says {fw_reason or 'ok'} for {traj}"
        )
        near_edge += 1
    assert agree + near_edge == n and near_edge <= 2
    if name == "wide":  # every rule was exercised
        assert {"", "COEFF_BOUND", "FREQ_RANGE", "Q1_LIMIT", "Q2_LIMIT"} <= set(verdicts)
        assert min(verdicts.values()) >= 100
    if name == "energy_sil_edge":
        assert 0.3 < verdicts.get("", 0) / n < 0.7
