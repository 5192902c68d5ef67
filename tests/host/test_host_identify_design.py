"""flaplab identify's excitation and fit, cheaply: a short noise-free identification on the SIL
of a rig the fit has never seen gives every identifiable parameter back; the designed
excitation is what the device accepts and within the effort it plans; dropped telemetry cuts an
episode instead of corrupting the fit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flaplab.errors import FlaplabError
from flaplab.identify import (
    ExcitationOptions,
    StopRule,
    identify,
    planned_regressor_of,
    twin_url,
)
from flaplab_sim import identify as sid
from flaplab_sim.rig import RigParams
from flaplab_sim.rigfile import dump_rig

#: a rig the board can hold (gravity 24 counts), every perturbed field off by 30-50 %
RIG_SEED = 9203


@pytest.fixture(scope="module")
def noise_free(tmp_path_factory):
    d = tmp_path_factory.mktemp("identify-design")
    truth = sid.perturbed_rig(RIG_SEED)
    dump_rig(truth, d / "truth.toml")
    res = identify(twin_url(d / "truth.toml", seed=1, noise=0.0), d / "rig.toml", episodes=2)
    return truth, res


def test_a_short_noise_free_identification_recovers_every_identifiable_parameter(noise_free):
    truth, res = noise_free
    kt = res.fit.params.torque_constant_nm_per_count
    err = dict(zip(sid.THETA_NAMES, sid.relative_errors(res.fit.theta, kt, truth), strict=True))
    # noise-free, two episodes: what is left is the fit's own bias (the half-tick hold of u
    # accounted for: without it the viscous friction came out 1-2.5 % low)
    for name, tol in [
        ("q1_inertia_kg_m2", 0.002),
        ("wing_pitch_inertia_kg_m2", 0.005),
        ("gravity_torque_nm", 0.002),
        ("drag_torque_coefficient_nm_s2", 0.015),
        ("q1_damping_nm_s_per_rad", 0.015),
        ("q1_coulomb_friction_nm", 0.01),
    ]:
        assert err[name] < tol, (name, err[name])
    assert res.episodes == 2
    assert res.rig_device_s > 2 * 8 * 2.0  # 8 recorded periods of 2 s each, and more


def test_an_episode_with_dropped_telemetry_is_cut_and_still_fits(noise_free):
    truth, res = noise_free
    records = _records_of(res)
    holed = []
    for r in records:
        keep = np.ones(len(r.t_s), dtype=bool)
        keep[len(keep) // 3 : len(keep) // 3 + 40] = False  # 40 samples the device dropped
        holed.append(
            dataclasses.replace(
                r,
                t_s=r.t_s[keep],
                q1_rad=r.q1_rad[keep],
                q2_cmd_rad=r.q2_cmd_rad[keep],
                u_counts=r.u_counts[keep],
            )
        )
    assert [len(h.segments()) for h in holed] == [2] * len(holed)
    fit = sid.fit(holed)
    kt = fit.params.torque_constant_nm_per_count
    assert np.max(sid.relative_errors(fit.theta, kt, truth)) < 0.02


def _records_of(res):
    z = np.load(res.out.with_name(res.out.stem + ".episodes.npz"))
    keys = sorted({k.split("/")[0] for k in z.files})
    out = []
    for k in keys:
        tel = {n.split("/")[1]: z[n] for n in z.files if n.startswith(k + "/")}
        out.append(sid.Record.from_telemetry(tel, float(tel.pop("loop_rate_hz"))))
    return out


def test_the_designed_excitation_passes_the_devices_validator_within_the_planned_effort():
    options = ExcitationOptions(candidates=4)
    base = RigParams()
    trajs = options.design(seed=3, episodes=3, base=base)
    checks = options.experiment().action.check_many(trajs)
    assert not any(c.out_of_bounds for c in checks)
    first, later = options.effort_caps_counts(115.0)
    theta = sid.design_theta(base)
    for k, traj in enumerate(trajs):
        u = planned_regressor_of(traj, base) @ theta / base.torque_constant_nm_per_count
        assert np.max(np.abs(u)) <= (first if k == 0 else later) + 1e-9
    # a pure function of its arguments
    again = options.design(seed=3, episodes=3, base=base)
    assert all(
        np.array_equal(a.q1_coeffs_rad, b.q1_coeffs_rad)
        and np.array_equal(a.q2_coeffs_rad, b.q2_coeffs_rad)
        for a, b in zip(trajs, again, strict=True)
    )


def test_an_effort_cap_no_candidate_can_meet_is_one_clear_error():
    options = ExcitationOptions(candidates=2)
    with pytest.raises(FlaplabError, match="lower the peaks"):
        options.choose(0, 0, np.zeros((6, 6)), RigParams(), cap_counts=1.0)


@pytest.mark.parametrize(
    "field, value",
    [
        ("q2_harmonics", 0),
        ("candidates", 0),
        ("effort_cap_fraction", 1.5),
        ("min_harmonics", 0),
        ("min_harmonics", 9),
    ],
)
def test_bad_excitation_options_are_refused(field, value):
    with pytest.raises(FlaplabError):
        ExcitationOptions(**{field: value})


def _fit_with_rel_std(rel_std, fixed=()):
    theta = sid.design_theta(RigParams())
    return sid.Fit(
        theta=theta,
        theta_std=np.abs(theta) * np.asarray(rel_std, dtype=np.float64),
        params=RigParams(),
        residual_rms_counts=1.0,
        effort_rms_counts=10.0,
        samples=1000,
        fixed=tuple(fixed),
    )


def test_the_stop_rule_stops_once_every_identifiable_estimate_is_precise_enough():
    rule = StopRule(min_episodes=3, max_episodes=6, target_rel_std=0.02)
    precise = _fit_with_rel_std([0.001, 0.002, 0.001, 0.019, 0.01, 0.01])
    drag_loose = _fit_with_rel_std([0.001, 0.002, 0.001, 0.03, 0.01, 0.01])
    assert StopRule.worst_rel_std(drag_loose) == pytest.approx(
        ("drag_torque_coefficient_nm_s2", 0.03)
    )
    assert not rule.done(2, precise)  # never before min_episodes
    assert rule.done(3, precise)
    assert not rule.done(5, drag_loose)  # the drag's std is still above the target
    assert rule.done(6, drag_loose)  # max_episodes is the end whatever the std
    assert not rule.done(4, None)  # the episodes so far could not be fitted
    # a fixed entry (std 0 by construction) does not count; an estimate of 0 never meets it
    coulomb_fixed = _fit_with_rel_std(
        [0.001, 0.002, 0.001, 0.01, 0.01, 0.0], ["q1_coulomb_friction_nm"]
    )
    assert rule.done(3, coulomb_fixed)
    zero = dataclasses.replace(precise, theta=np.r_[precise.theta[:5], 0.0])
    assert StopRule.worst_rel_std(zero)[1] == float("inf") and not rule.done(5, zero)


@pytest.mark.parametrize(
    "kwargs", [{"min_episodes": 0}, {"min_episodes": 9, "max_episodes": 8}, {"target_rel_std": 0}]
)
def test_a_bad_stop_rule_is_refused(kwargs):
    with pytest.raises(FlaplabError):
        StopRule(**kwargs)


@pytest.mark.parametrize(
    "rule, episodes, why",
    [
        (StopRule(min_episodes=1, max_episodes=3, target_rel_std=10.0), 1, "every std within"),
        (StopRule(min_episodes=1, max_episodes=2, target_rel_std=1e-9), 2, "max_episodes"),
    ],
)
def test_identify_without_an_episode_count_runs_what_the_stop_rule_asks(
    rule, episodes, why, tmp_path
):
    truth = sid.perturbed_rig(RIG_SEED)
    dump_rig(truth, tmp_path / "truth.toml")
    url = twin_url(tmp_path / "truth.toml", seed=1, noise=0.0)
    res = identify(url, tmp_path / "rig.toml", stop=rule)
    assert res.episodes == episodes and why in res.stop
    assert len(res.history) == episodes and res.history[-1] is not None
    doc = __import__("tomllib").loads((tmp_path / "rig.toml").read_text())
    assert doc["identification"]["episodes"] == episodes
    assert why in doc["identification"]["stop"]
    saved = np.load(tmp_path / "rig.episodes.npz")
    assert {k.split("/")[0] for k in saved.files} == {f"{k:04d}" for k in range(episodes)}


def test_the_candidates_take_turns_at_fewer_q1_harmonics():
    options = ExcitationOptions(harmonics=8, min_harmonics=6)
    for c, used in enumerate([8, 7, 6, 8, 7, 6]):
        q1 = np.asarray(options.trajectory(3, 1, candidate=c).q1_coeffs_rad)
        amp = np.hypot(q1[1::2], q1[2::2])
        assert np.all(amp[:used] > 0) and np.all(amp[used:] == 0), (c, amp)
    # min_harmonics = harmonics: every candidate on all of them, as before
    q1 = np.asarray(ExcitationOptions(min_harmonics=8).trajectory(3, 1, candidate=1).q1_coeffs_rad)
    assert np.all(np.hypot(q1[1::2], q1[2::2]) > 0)
