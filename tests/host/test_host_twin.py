"""Twin-assisted training on the SIL: rig episodes and twin episodes are stored as such, and a
stopped run resumes asking exactly what the uninterrupted run asks."""

from __future__ import annotations

import json
import textwrap

import numpy as np
import pytest

from flaplab import twin as twin_module
from flaplab.cli import main
from flaplab.errors import FlaplabError
from flaplab.experiments import load_experiment
from flaplab.session import RigError, RigSession
from flaplab.train import resume_run, start_run
from flaplab.twin import TwinConfig, TwinRunner
from flaplab_sim.identify import perturbed_rig
from flaplab_sim.rigfile import dump_rig

#: seconds of SIL episodes each (make test-quick skips them; make test runs them)
pytestmark = pytest.mark.slow

SMALL = """
from flaplab.experiments import load_experiment
from flaplab.session import RigSession
from flaplab.twin import TwinConfig, TwinRunner

BASE = load_experiment("energy_sil")
EXPERIMENT = BASE.replace(
    name="small_twin",
    episodes=4,
    checkpoint_every=2,
    optimiser="twin",
    optimiser_config=TwinConfig(twin_init_episodes=8, twin_round_episodes=4, max_rounds=1),
    twin="{twin}",
    sil_options="noise=1&rig={truth}",
)
"""


@pytest.fixture(scope="module")
def small_twin(tmp_path_factory):
    d = tmp_path_factory.mktemp("twin")
    dump_rig(perturbed_rig(21), d / "truth.toml")
    dump_rig(perturbed_rig(22), d / "twin.toml")  # an imperfect twin: another rig
    path = d / "small_twin.py"
    path.write_text(textwrap.dedent(SMALL.format(twin=d / "twin.toml", truth=d / "truth.toml")))
    return d, load_experiment(str(path))


def _lines(path):
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.fixture(scope="module")
def uninterrupted(small_twin):
    d, exp = small_twin
    return start_run(exp, rig="sil", seed=3, run_dir=d / "whole", progress=False)


def test_a_twin_run_stores_its_rig_episodes_and_its_twin_episodes_apart(uninterrupted):
    rig = _lines(uninterrupted / "episodes.jsonl")
    twin = _lines(uninterrupted / "twin" / "episodes" / "episodes.jsonl")
    assert [r["episode"] for r in rig] == [0, 1, 2, 3]
    assert all("fidelity" not in r for r in rig)
    assert len(twin) >= 8 + 3 * 4 and all(t["fidelity"] == "twin" for t in twin)
    # every rig episode ran a twin-evaluated action (the candidate of the corrected objective)
    twin_actions = np.array([t["action"] for t in twin])
    for r in rig:
        assert np.min(np.abs(twin_actions - np.array(r["action"])).max(axis=1)) == 0.0
    assert (uninterrupted / "twin" / "rig.toml").is_file()  # the run's own copy


def test_a_stopped_twin_run_resumes_with_the_same_rig_actions(small_twin, uninterrupted):
    d, exp = small_twin
    part = start_run(exp, rig="sil", seed=3, episodes=3, run_dir=d / "part", progress=False)
    # as if killed before any checkpoint: the resume replays every rig episode's ask, serving
    # the recorded twin episodes back instead of running them again
    (part / "checkpoint.pt").unlink()
    twin_before = len(_lines(part / "twin" / "episodes" / "episodes.jsonl"))
    resume_run(part, episodes=4, progress=False, log=lambda m: None)
    a = [r["action"] for r in _lines(uninterrupted / "episodes.jsonl")]
    b = [r["action"] for r in _lines(part / "episodes.jsonl")]
    assert np.allclose(a, b, rtol=0.0, atol=1e-12)
    tw = _lines(part / "twin" / "episodes" / "episodes.jsonl")
    assert [t["episode"] for t in tw] == list(range(len(tw)))  # none lost, none twice
    whole = _lines(uninterrupted / "twin" / "episodes" / "episodes.jsonl")
    assert len(tw) == len(whole) and twin_before < len(tw)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--twin", "/no/such/rig.toml"], "does not exist"),
        (["--refit-every", "3"], "--refit-every needs a twin"),
    ],
)
def test_bad_twin_input_is_one_clear_line_and_creates_no_run(args, message, tmp_path, capsys):
    run = tmp_path / "run"
    code = main(["train", "energy_sil", "--rig", "sil", "--run", str(run), *args, "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not run.exists()


def test_the_twin_optimiser_needs_a_twin_file():
    exp = load_experiment("energy_sil")
    with pytest.raises(FlaplabError, match="go together"):
        exp.replace(optimiser="twin", optimiser_config=TwinConfig())


def test_refit_every_refits_the_twin_from_the_recorded_rig_episodes(small_twin, tmp_path):
    d, exp = small_twin
    # a twin with its identification episodes beside it, as flaplab identify writes it
    truth = d / "truth.toml"
    ident = tmp_path / "identified.toml"
    rig = f"sil://?seed=4&noise=1&rig={truth}"
    assert main(["identify", rig, "--out", str(ident), "--episodes", "2", "--seed", "4"]) == 0
    run = start_run(
        exp,
        rig="sil",
        seed=3,
        episodes=3,
        run_dir=tmp_path / "run",
        progress=False,
        twin=ident,
        refit_every=2,
        log=lambda m: None,
    )
    assert (run / "twin" / "rig-2.toml").is_file()
    twin = _lines(run / "twin" / "episodes" / "episodes.jsonl")
    refits = [t for t in twin if t["purpose"] == "refit"]
    assert len(refits) == 2  # the twin's value at each rig point so far, on the refitted twin
    assert all(t["twin"].endswith("rig-2.toml") for t in refits)
    # a new twin gets a whole search (twin_init_episodes, 8), not only a round (4)
    after = [t for t in twin if t["twin"].endswith("rig-2.toml") and t["purpose"] == "search"]
    assert len(after) >= 8 + 4
    config = json.loads((run / "config.json").read_text())["experiment"]
    assert config["optimiser_config"]["refit_every"] == 2
    assert config["controller"]["telemetry_decimation"] == 13


def test_the_rig_never_runs_an_action_it_already_ran(uninterrupted):
    actions = np.array([r["action"] for r in _lines(uninterrupted / "episodes.jsonl")])
    for i in range(len(actions)):
        for j in range(i):
            assert np.abs(actions[i] - actions[j]).max() > 0.0, (i, j)


def test_a_twin_episode_depends_only_on_its_action_and_index(small_twin, tmp_path):
    d, exp = small_twin
    rig = RigSession.open(f"sil://?rig={d / 'truth.toml'}", exp)
    config = rig.config
    rig.close()
    z = np.full(exp.action.dim, 0.05)
    rewards = []
    for name in ("a", "b"):
        runner = TwinRunner(tmp_path / name, exp, lambda: config, d / "twin.toml", seed=3)
        rewards.append([runner(i, z, "search") for i in range(2)])
        runner.finish()
    assert rewards[0] == rewards[1]  # fresh twins keyed by the index: bit for bit
    assert rewards[0][0] != rewards[0][1]  # another index, another draw of the sensor noise


def test_a_twin_fault_the_twin_cannot_clear_scores_the_flat_punishment(
    small_twin, tmp_path, monkeypatch
):
    d, exp = small_twin
    rig = RigSession.open(f"sil://?rig={d / 'truth.toml'}", exp)
    config = rig.config
    rig.close()

    def stuck(self, z):
        raise RigError("the device still reports TRACKING_LIMIT after CLEAR_FAULTS")

    monkeypatch.setattr(twin_module.RigEvaluator, "__call__", stuck)
    runner = TwinRunner(tmp_path / "run", exp, lambda: config, d / "twin.toml")
    z = np.zeros(exp.action.dim)
    assert runner(0, z, "search") == -exp.punishment.constant
    runner.finish()
    (record,) = _lines(tmp_path / "run" / "twin" / "episodes" / "episodes.jsonl")
    assert "TRACKING_LIMIT" in record["twin_error"] and record["action"] == list(z)
