"""`flaplab compare`: runs stored like any other, recommendations judged on the noise-free
objective, medians over seeds, and a comparison that continues where it stopped."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from flaplab import cli
from flaplab.compare import (
    exact_optimum,
    experiment_for,
    grid_for,
    noise_free_sil_options,
    run_in_segments,
)
from flaplab.errors import FlaplabError
from flaplab.experiments import load_experiment
from flaplab.optim import REGISTRY
from flaplab.runs import RunDir
from flaplab.train import ShapeEvaluator, start_run

SMALL_SQUARE = """
import dataclasses
from flaplab.experiments import load_experiment

BASE = load_experiment("square_fixed")
EXPERIMENT = BASE.replace(
    name="small_square",
    episodes=40,
    checkpoint_every=7,
    optimiser_config=dataclasses.replace(
        BASE.optimiser_config,
        critic_layers=(16, 16),
        batch_size=16,
        buffer_size=100,
        warmup_episodes=10,
    ),
)
"""


@pytest.fixture
def small_square(tmp_path) -> Path:
    p = tmp_path / "small_square.py"
    p.write_text(textwrap.dedent(SMALL_SQUARE))
    return p


def _digest(paths) -> str:
    h = hashlib.sha256()
    for p in sorted(paths):
        h.update(Path(p).read_bytes())
    return h.hexdigest()


@pytest.mark.slow
def test_compare_stores_runs_judges_recommendations_noise_free_and_reuses_finished_runs(
    small_square, tmp_path, capsys
):
    out = tmp_path / "cmp"
    argv = [
        "compare",
        str(small_square),
        "--optimisers",
        "random,cmaes,ac",
        "--seeds",
        "2",
        "--episodes",
        "30",
        "--episodes-for",
        "ac=40",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "median noise-free reward of the recommendation" in printed and "gap closed" in printed
    summary = json.loads((out / "compare.json").read_text())
    assert (out / "compare.png").stat().st_size > 0
    exp = load_experiment(str(small_square))
    assert summary["optimum"] == pytest.approx(exp.reward.optimum_reward(5))
    assert summary["seeds"] == 2 and set(summary["optimisers"]) == {"random", "cmaes", "ac"}
    ev = ShapeEvaluator(exp)
    all_values = []
    for name, budget in (("random", 30), ("cmaes", 30), ("ac", 40)):
        per_seed = []
        for seed in (0, 1):
            run_dir = out / f"{name}-s{seed}"
            run, partial = RunDir.open(run_dir)  # a run like any other
            assert not partial and len(run.episodes) == budget and run.state["completed"]
            assert [r["episode"] for r in run.episodes] == list(range(budget))
            assert run.config["budget"] == budget and run.config["experiment"]["optimiser"] == name
            result = json.loads((out / f"{name}-s{seed}.eval.json").read_text())
            assert result["grid"] == grid_for(budget)
            for z, value in zip(
                result["recommendation"], result["noise_free_reward"], strict=False
            ):
                assert value == pytest.approx(
                    ev(np.asarray(z)).reward, rel=1e-12
                )  # re-evaluated, not recalled
            if name == "random":  # the recommendation at each budget, replayed from the run
                cfg_cls, opt_cls = REGISTRY["random"]
                replay = opt_cls(
                    cfg_cls(), dim=exp.action.dim, seed=run.config["seed"], budget=budget
                )
                recs = []
                for k, ep in enumerate(run.episodes, start=1):
                    assert replay.ask().tolist() == ep["action"]
                    replay.tell(np.asarray(ep["action"]), ep["reward"])
                    if k in result["grid"]:
                        recs.append(replay.recommend().tolist())
                assert recs == result["recommendation"]
            per_seed.append(result["noise_free_reward"][-1])
            all_values += result["noise_free_reward"]
        assert summary["optimisers"][name]["curve"][str(budget)]["noise_free"][
            "median"
        ] == pytest.approx(np.median(per_seed))
    assert summary["best_known"] == pytest.approx(max(all_values + [summary["optimum"]]))
    fresh = []  # the random actions themselves, not random search's re-evaluations of its incumbent
    for s in (0, 1):
        seen = set()
        for ep in RunDir.open(out / f"random-s{s}")[0].episodes:
            if tuple(ep["action"]) not in seen:
                seen.add(tuple(ep["action"]))
                fresh.append(ep["reward"])
    assert len(fresh) == 2 * (30 - 3)
    assert summary["random_median"] == pytest.approx(np.median(fresh))
    # the bench's keys are all there
    assert set(summary) >= {"seeds", "optimum", "best_known", "random_median", "optimisers"}
    assert "300" not in summary["optimisers"]["random"]["median_best"]  # the runs were shorter

    before = _digest(out.glob("*/episodes.jsonl"))
    assert cli.main(argv) == 0  # a second call reuses every finished run
    assert _digest(out.glob("*/episodes.jsonl")) == before
    again = json.loads((out / "compare.json").read_text())
    assert (
        again["optimisers"] == summary["optimisers"]
        and again["best_known"] == summary["best_known"]
    )


def test_a_comparison_stopped_between_budgets_continues_exactly(small_square, tmp_path):
    exp = experiment_for(load_experiment(str(small_square)), "cmaes", on_sil=False)
    whole = run_in_segments(exp, None, 40, 3, tmp_path / "whole", [10, 20, 40], lambda m: None)
    # the same run stopped after its 20-episode segment (as a killed comparison leaves it) ...
    first = run_in_segments(exp, None, 40, 3, tmp_path / "cut", [10, 20], lambda m: None)
    cut, _ = RunDir.open(tmp_path / "cut")
    assert (
        len(cut.episodes) == 20
        and not cut.state["completed"]
        and cut.state["target_episodes"] == 40
    )
    # ... and continued
    rest = run_in_segments(exp, None, 40, 3, tmp_path / "cut", [10, 20, 40], lambda m: None)
    assert sorted(rest) == [10, 20, 40] and set(first) == {10, 20}
    for b in (10, 20, 40):
        np.testing.assert_array_equal(rest[b], whole[b])
    a = [(r["action"], r["reward"]) for r in RunDir.open(tmp_path / "whole")[0].episodes]
    b = [(r["action"], r["reward"]) for r in RunDir.open(tmp_path / "cut")[0].episodes]
    assert a == b and RunDir.open(tmp_path / "cut")[0].state["completed"]


def test_a_run_made_elsewhere_is_replayed_for_the_recommendations_it_did_not_stop_at(
    small_square, tmp_path
):

    exp = experiment_for(load_experiment(str(small_square)), "cmaes", on_sil=False)
    start_run(exp, episodes=30, seed=4, run_dir=tmp_path / "plain", progress=False)
    replayed = run_in_segments(exp, None, 30, 4, tmp_path / "plain", [10, 30], lambda m: None)
    stopped = run_in_segments(exp, None, 30, 4, tmp_path / "stopped", [10, 30], lambda m: None)
    for b in (10, 30):
        np.testing.assert_array_equal(replayed[b], stopped[b])


def test_a_run_directory_of_another_run_is_refused(small_square, tmp_path):

    exp = experiment_for(load_experiment(str(small_square)), "random", on_sil=False)
    run_in_segments(exp, None, 12, 0, tmp_path / "r", [12], lambda m: None)
    with pytest.raises(FlaplabError, match="another run"):
        run_in_segments(exp, None, 20, 0, tmp_path / "r", [20], lambda m: None)
    # the same optimiser with other settings is another run too
    cmaes = experiment_for(load_experiment(str(small_square)), "cmaes", on_sil=False)
    retuned = cmaes.with_optimiser("cmaes", dataclasses.replace(cmaes.optimiser_config, sigma0=0.2))
    run_in_segments(cmaes, None, 12, 0, tmp_path / "c", [12], lambda m: None)
    with pytest.raises(FlaplabError, match="another experiment or optimiser config"):
        run_in_segments(retuned, None, 12, 0, tmp_path / "c", [12], lambda m: None)


@pytest.mark.parametrize(
    "options,expected",
    [
        ("noise=1", "noise=0"),
        ("", "noise=0"),
        ("noise=2&drop=0.01&corrupt=0.01&q1=0.1", "q1=0.1&noise=0"),
        ("seed=5&noise=1&gravity_gain=3", "gravity_gain=3&noise=0"),
    ],
)
def test_the_noise_free_sil_has_no_sensor_noise_and_no_link_faults(options, expected):
    assert noise_free_sil_options(options) == expected


def test_only_the_fixed_frequency_square_wave_has_an_exact_optimum():
    sq = load_experiment("square_fixed")
    assert exact_optimum(sq) == pytest.approx(sq.reward.optimum_reward(5))
    assert exact_optimum(load_experiment("square_free_1p")) is None
    assert exact_optimum(load_experiment("energy_sil")) is None
    assert exact_optimum(load_experiment("ratio_2")) is None


@pytest.mark.slow
def test_on_the_sil_runs_are_noisy_and_recommendations_are_judged_without_noise(tmp_path):
    out = tmp_path / "ratio"
    argv = [
        "compare",
        "ratio_2",
        "--optimisers",
        "random",
        "--seeds",
        "1",
        "--episodes",
        "12",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert cli.main(argv) == 0
    run, _ = RunDir.open(out / "random-s0")
    assert "noise=1" in run.config["rig"] and run.config["experiment"]["on_fault"] == "punish"
    result = json.loads((out / "random-s0.eval.json").read_text())
    assert "noise=0" in result["evaluated_with"] and "noise=1" not in result["evaluated_with"]
    assert len(result["noise_free_reward"]) == len(grid_for(12))
    assert all(np.isfinite(result["noise_free_reward"]))
