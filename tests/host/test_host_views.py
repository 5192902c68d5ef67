"""The views of stored runs: `flaplab summary` (a table and a CSV), `flaplab export` (Parquet /
CSV of the episodes) and `flaplab plot` of several runs or a sweep (overlaid, labelled by what
differs). All read only."""

from __future__ import annotations

import csv

import numpy as np
import pyarrow.csv as pa_csv
import pyarrow.parquet as pq
import pytest
from host_helpers import tree_digest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from flaplab import cli
from flaplab.experiments import load_experiment
from flaplab.live import TensorBoardFollower
from flaplab.plots import off_scale_note, run_labels, zoom_on
from flaplab.runs import RunDir
from flaplab.summary import episodes_to_fraction, find_runs, summarise_run
from flaplab.train import run_config

#: (reward, out of bounds, faults, wall_s, device_s) per episode of a crafted run
EPISODES = [
    (-300.0, True, None, 0.001, None),
    (-12.5, False, None, 0.6234567, 1.5),
    (-10.0 / 3.0, False, None, 0.5, 1.5),
    (-70.0, False, ["POSITION_LIMIT"], 0.25, 0.75),
    (-2.0, False, None, 0.5, 1.5),
    (-400.0, True, None, 0.001, None),
    (-70.0, False, ["POSITION_LIMIT", "TRACKING_LIMIT"], 0.25, 0.75),
    (-1.9, False, None, 0.5, 1.5),
]


def crafted_run(path, seed=0, optimiser="random", overrides=None):
    exp = load_experiment("energy_sil").with_optimiser(optimiser)
    meta = {"experiment": "energy_sil", "optimiser": optimiser, "seed": seed}
    config = run_config(
        exp, seed, 10, f"sil://?seed={seed}", sweep={**meta, "overrides": overrides or {}}
    )
    run = RunDir.create(path, config, target_episodes=10)
    dim = exp.action.dim
    for e, (reward, oob, fault, wall, device) in enumerate(EPISODES):
        record = {
            "episode": e,
            "action": [0.01 * e] * dim,
            "reward": reward,
            "out_of_bounds": oob,
            "oob_reason": "Q1_LIMIT" if oob else None,
            "fault": fault,
            "mean_amplitude_deg": 10.0 + e,
            "frequency_hz": 0.5,
            "q1_coeffs_rad": [0.0, 0.1 * e, 0.05],
            "q2_coeffs_rad": [0.0, -0.1 * e, 0.02],
            "integrals": None
            if oob
            else {"abs_u": 1.0 + e, "u": 0.5, "u2": 2.0, "duration_s": 2.0},
            "result": None if oob else {"status": "DONE", "sample_count": 100 + e},
            "timing": {"started_unix": 1000.0 + e, "wall_s": wall}
            | ({"device_s": device} if device is not None else {}),
        }
        run.append_episode(record)
    run.close()
    return path


@pytest.mark.parametrize(
    "rewards,fraction,expected",
    [
        ([-10.0, -5.0, -2.2, -2.0], 0.9, 3),  # -2.2 >= -2/0.9 = -2.222
        ([-10.0, -5.0, -2.2, -2.0], 0.99, 4),
        ([1.0, 9.0, 10.0], 0.9, 2),
        ([1.0, 9.0, 10.0], 0.99, 3),
        ([-3.0], 0.9, 1),
        ([0.0, -1.0], 0.9, None),
        ([], 0.9, None),
    ],
)
def test_episodes_to_a_fraction_of_the_best_follow_the_bench_convention(
    rewards, fraction, expected
):
    assert episodes_to_fraction(np.array(rewards), fraction) == expected


def test_a_runs_summary_row_counts_what_it_did(tmp_path):
    row = summarise_run(RunDir.open(crafted_run(tmp_path / "r"))[0])
    assert (row.best_reward, row.best_episode) == (-1.9, 7)
    assert (row.episodes_to_90, row.episodes_to_99) == (
        5,
        8,
    )  # -2.0 >= -1.9/0.9; only -1.9 >= -1.9/0.99
    assert (row.episodes, row.budget, row.out_of_bounds) == (8, 10, 2)
    assert row.faults == "POSITION_LIMIT=2 TRACKING_LIMIT=1"
    assert row.wall_s == pytest.approx(sum(e[3] for e in EPISODES))
    assert row.rig_s == pytest.approx(1.5 * 4 + 0.75 * 2)
    assert (row.experiment, row.optimiser, row.seed) == ("energy_sil", "random", 0)


def test_summary_of_a_sweep_prints_short_numbers_and_writes_the_full_csv(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    for seed in (0, 1):
        crafted_run(sweep / "energy_sil" / f"random-s{seed}", seed=seed)
    before = tree_digest(sweep)
    assert cli.main(["summary", str(sweep), "--csv", str(tmp_path / "s.csv")]) == 0
    out = capsys.readouterr().out
    assert "energy_sil/random-s1" in out and "2.625" in out and "2.6254567" not in out
    assert "POSITION_LIMIT=2" in out
    with open(tmp_path / "s.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["seed"] for r in rows] == ["0", "1"]
    assert float(rows[0]["best_reward"]) == -1.9 and rows[0]["episodes_to_99"] == "8"
    assert float(rows[0]["wall_s"]) == pytest.approx(2.6254567, abs=1e-12)
    assert tree_digest(sweep) == before  # read only


@pytest.mark.parametrize("fmt", ["parquet", "csv"])
def test_export_writes_every_episode_with_action_and_result_columns(tmp_path, fmt):
    run_dir = crafted_run(tmp_path / "r")
    out = tmp_path / f"episodes.{fmt}"
    assert cli.main(["export", str(run_dir), "--out", str(out)]) == 0
    table = pq.read_table(out) if fmt == "parquet" else pa_csv.read_csv(out)
    d = table.to_pydict()
    run = RunDir.open(run_dir)[0]
    assert d["episode"] == list(range(len(EPISODES)))
    assert d["reward"] == [e["reward"] for e in run.episodes]
    dim = len(run.episodes[0]["action"])
    for i in range(dim):
        assert d[f"action_{i}"] == [e["action"][i] for e in run.episodes]
    assert d["result_sample_count"] == [None if e[1] else 100 + k for k, e in enumerate(EPISODES)]
    assert d["integral_abs_u"][1] == 2.0 and d["integral_abs_u"][0] is None
    assert d["fault"][6] == "POSITION_LIMIT+TRACKING_LIMIT" and d["out_of_bounds"][5] is True
    assert d["timing_device_s"][0] is None and d["timing_device_s"][1] == 1.5


def test_export_of_an_empty_run_or_an_unknown_format_is_a_one_line_error(tmp_path, capsys):
    exp = load_experiment("energy_sil")
    RunDir.create(tmp_path / "empty", run_config(exp, 0, 5, "sil://"), 5).close()
    assert cli.main(["export", str(tmp_path / "empty")]) == 2
    assert "no recorded episode" in capsys.readouterr().err
    crafted_run(tmp_path / "r")
    assert cli.main(["export", str(tmp_path / "r"), "--out", str(tmp_path / "x.xlsx")]) == 2
    assert "unknown format 'xlsx'" in capsys.readouterr().err


def test_overlaid_runs_are_labelled_by_what_differs(tmp_path):
    runs = [
        RunDir.open(crafted_run(tmp_path / name, seed=s, optimiser=o, overrides=ov))[0]
        for name, s, o, ov in (
            ("a", 0, "random", {"noise_scalar": 0.1}),
            ("b", 1, "random", {"noise_scalar": 0.1}),
            ("c", 0, "cmaes", {"noise_scalar": 0.8}),
        )
    ]
    assert run_labels(runs) == [
        "random seed 0 noise_scalar=0.1",
        "random seed 1 noise_scalar=0.1",
        "cmaes seed 0 noise_scalar=0.8",
    ]
    assert run_labels(runs[:1]) == ["a"]


def test_a_zoomed_axis_says_how_many_out_of_bounds_points_it_hides():
    r = np.array([-300.0, -12.5, -10.0, -2.0, -400.0, -1.0])
    ran = np.array([False, True, True, True, False, True])
    limits = zoom_on(r, ran)
    assert limits is not None and limits[0] > -300.0 and limits[1] > -1.0
    assert off_scale_note(r[~ran], limits, "out-of-bounds episodes") == (
        "2 out-of-bounds episodes below the axis (down to -400)"
    )
    assert zoom_on(r, np.ones(6, bool)) is None and off_scale_note(r, None, "x") == ""


def test_plot_of_a_sweep_overlays_its_runs_and_of_one_run_draws_its_figures(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    for seed in (0, 1, 2):
        crafted_run(sweep / "energy_sil" / f"random-s{seed}", seed=seed)
    before = tree_digest(sweep / "energy_sil")
    assert cli.main(["plot", str(sweep)]) == 0
    overlay = sweep / "plots" / "rewards_overlay.png"
    assert capsys.readouterr().out.strip() == str(overlay) and overlay.stat().st_size > 10_000
    assert tree_digest(sweep / "energy_sil") == before  # the runs are read, never changed
    one = sweep / "energy_sil" / "random-s0"
    assert cli.main(["plot", str(one), "--out", str(tmp_path / "one")]) == 0
    assert {p.name for p in (tmp_path / "one").iterdir()} == {
        "rewards.png",
        "trajectories.png",
        "amplitude.png",
    }
    assert find_runs([sweep]) == [sweep / "energy_sil" / f"random-s{s}" for s in range(3)]


def _events(run_dir):
    acc = EventAccumulator(str(run_dir / "tensorboard"), size_guidance={"images": 0, "scalars": 0})
    acc.Reload()
    return acc


def test_a_run_followed_into_tensorboard_logs_every_recorded_episode(tmp_path):
    run_dir = crafted_run(tmp_path / "r")
    with TensorBoardFollower(tmp_path / "fresh", image_every=3) as follower:
        pass  # a run not created yet: nothing to follow, nothing created
    assert follower.logged == 0 and not (tmp_path / "fresh").exists()
    follower = TensorBoardFollower(run_dir, image_every=3)
    assert follower.poll() == len(EPISODES) and follower.poll() == 0
    follower.writer.close()
    acc = _events(run_dir)
    rewards = [(s.step, s.value) for s in acc.Scalars("episode/reward")]
    assert rewards == [(e, pytest.approx(r[0])) for e, r in enumerate(EPISODES)]
    best = [s.value for s in acc.Scalars("episode/best_so_far")]
    assert best == pytest.approx(np.maximum.accumulate([e[0] for e in EPISODES]).tolist())
    assert [s.value for s in acc.Scalars("episode/out_of_bounds")] == [
        float(e[1]) for e in EPISODES
    ]
    assert [(s.step, s.value) for s in acc.Scalars("faults/POSITION_LIMIT")] == [(3, 1), (6, 2)]
    assert [(s.step, s.value) for s in acc.Scalars("faults/TRACKING_LIMIT")] == [(6, 1)]
    # the trajectory every 3 episodes and at each new best after the first
    assert [i.step for i in acc.Images("trajectory")] == [1, 2, 4, 5, 7]


def test_train_with_tensorboard_logs_the_run_as_it_happens(tmp_path):
    run_dir = tmp_path / "run"
    argv = ["train", "square_fixed", "--episodes", "12", "--run", str(run_dir), "--no-progress"]
    assert cli.main([*argv, "--tensorboard", "--tensorboard-every", "5"]) == 0
    acc = _events(run_dir)
    steps = [s.step for s in acc.Scalars("episode/reward")]
    assert steps == list(range(12))
    values = [s.value for s in acc.Scalars("episode/reward")]
    assert values == pytest.approx(RunDir.open(run_dir)[0].rewards().tolist(), rel=1e-6)
    assert 4 in [i.step for i in acc.Images("trajectory")]
    assert (
        cli.main(["resume", str(run_dir), "--episodes", "15", "--tensorboard", "--no-progress"])
        == 0
    )
    steps = [s.step for s in _events(run_dir).Scalars("episode/reward")]
    assert steps == list(range(15))  # the resumed episodes added, none logged twice
