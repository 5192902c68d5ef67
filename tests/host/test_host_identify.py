"""flaplab identify on the SIL of rigs the fit has never seen: the parameters the signals carry
come back, the twin predicts held-out effort, bad input changes nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flaplab.cli import main
from flaplab.identify import twin_url
from flaplab_sim.identify import THETA_NAMES, perturbed_rig, relative_errors
from flaplab_sim.rig import RigParams
from flaplab_sim.rigfile import dump_rig, load_rig

#: seconds of SIL episodes each (make test-quick skips them; make test runs them)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    d = tmp_path_factory.mktemp("identify")
    truth = perturbed_rig(11)
    dump_rig(truth, d / "truth.toml")
    rig = twin_url(d / "truth.toml", seed=5, noise=1.0)
    out = d / "rig.toml"
    assert main(["identify", rig, "--out", str(out), "--episodes", "3", "--seed", "2"]) == 0
    return d, truth, rig, out


@pytest.mark.slow
def test_identification_recovers_the_inertia_and_gravity_of_a_perturbed_noisy_rig(identified):
    d, truth, _, out = identified
    fitted = load_rig(out)
    doc = __import__("tomllib").loads(out.read_text())
    est = doc["identification"]["estimates"]
    theta = np.array([est[n]["value"] for n in THETA_NAMES])
    err = dict(
        zip(
            THETA_NAMES,
            relative_errors(theta, fitted.torque_constant_nm_per_count, truth),
            strict=False,
        )
    )
    # the inertia and gravity terms: well inside 5 % (sensor noise and 14-bit quantisation on)
    for name in ("q1_inertia_kg_m2", "wing_pitch_inertia_kg_m2", "gravity_torque_nm"):
        assert err[name] < 0.02, (name, err[name])
    # the dissipation terms are small beside them: each within a few of its standard deviations
    for name in (
        "drag_torque_coefficient_nm_s2",
        "q1_damping_nm_s_per_rad",
        "q1_coulomb_friction_nm",
    ):
        std = est[name]["std"]
        assert std > 0
        t = err[name] * est[name]["value"]  # |error| in N m units, roughly
        assert t < 4 * std + 0.05 * est[name]["value"], (name, err[name])
    # the fixed parameters are the placeholder's, and the file says which
    assert fitted.torque_constant_nm_per_count == RigParams().torque_constant_nm_per_count
    assert "torque_constant_nm_per_count" in doc["identification"]["fixed"]
    assert (d / "rig.episodes.npz").is_file()


@pytest.mark.slow
def test_identification_is_deterministic_for_a_seed(identified, tmp_path):
    _, _, rig, out = identified
    again = tmp_path / "again.toml"
    assert main(["identify", rig, "--out", str(again), "--episodes", "3", "--seed", "2"]) == 0
    assert load_rig(again) == load_rig(out)


@pytest.mark.slow
def test_the_twin_predicts_the_held_out_effort_of_the_rig(identified, capsys):
    d, _, _, out = identified
    rig = twin_url(d / "truth.toml", seed=9, noise=1.0)
    plot = d / "validate.png"
    assert main(["identify", rig, "--validate", str(out), "--plot", str(plot), "--json"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    figures = json.loads(last)
    assert figures["episodes"] == 2
    assert figures["effort_nrmse"] <= 0.06
    assert plot.is_file()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--validate", "/no/such/rig.toml"], "does not exist"),
        (["--out", "/no/such/dir/rig.toml"], "does not exist"),
    ],
)
def test_bad_identify_input_is_one_clear_line_and_writes_nothing(args, message, capsys, tmp_path):
    assert main(["identify", "sil://?seed=1", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x.toml").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--rig", "/no/such/rig.toml"], "does not exist"),
    ],
)
def test_flaplab_sil_with_a_bad_rig_file_is_one_clear_line(args, message, capsys):
    assert main(["sil", *args, "--duration", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_identify_refuses_zero_episodes_before_touching_the_rig(capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_:
        main(["identify", "sil://?seed=1", "--out", str(tmp_path / "x.toml"), "--episodes", "0"])
    assert exit_.value.code == 2
    assert "must be >= 1" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


@pytest.mark.parametrize(
    "extra",
    [["--episodes", "2", "--max-episodes", "3"], ["--max-episodes", "0"]],
)
def test_identify_refuses_a_bad_episode_limit_before_touching_the_rig(extra, capsys, tmp_path):
    out = tmp_path / "x.toml"
    try:
        code = main(["identify", "sil://?seed=1", "--out", str(out), *extra])
    except SystemExit as exit_:  # argparse's own refusal
        code = exit_.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "--max-episodes" in err or "must be >= 1" in err
    assert not out.exists() and not (tmp_path / "x.episodes.npz").exists()


def test_identify_says_when_it_stopped_at_max_episodes_short_of_the_target(capsys, tmp_path):
    truth = perturbed_rig(11)
    dump_rig(truth, tmp_path / "truth.toml")
    rig = twin_url(tmp_path / "truth.toml", seed=5, noise=1.0)
    out = tmp_path / "rig.toml"
    assert main(["identify", rig, "--out", str(out), "--max-episodes", "1", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "stopped at max_episodes (1)" in lines[0]
    assert any("above the 1.5 % the stop rule aims at" in line for line in lines)
    summary = json.loads(lines[-1])
    assert summary["episodes"] == 1 and summary["stop"] == "max_episodes (1)"
    assert len(summary["worst_rel_std_per_episode"]) == 1
    assert __import__("tomllib").loads(out.read_text())["identification"]["episodes"] == 1
