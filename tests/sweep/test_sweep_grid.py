"""The sweep's grid: experiments x optimisers x seeds x overridden fields, each trial an ordinary
run directory; bad input is one clear error before anything runs; a killed sweep run again
finishes only what is missing."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flaplab import cli
from flaplab.errors import FlaplabError
from flaplab.execute import Backend, Task, run_tasks
from flaplab.experiments import load_experiment
from flaplab.runs import RunDir
from flaplab.sweep import SweepSpec, parse_override, parse_seeds, resolve_field, trials

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "text,expected",
    [
        ("episodes=30", ("episodes", (30,))),
        ("noise_scalar=0.1,0.8", ("noise_scalar", (0.1, 0.8))),
        ("critic_layers=(16, 16),(32,32)", ("critic_layers", ((16, 16), (32, 32)))),
        ("sil_options=noise=0.5", ("sil_options", ("noise=0.5",))),
        ("optimiser_config.sigma0=0.2", ("optimiser_config.sigma0", (0.2,))),
        ("tracking_limit_rad=None", ("tracking_limit_rad", (None,))),
    ],
)
def test_an_override_is_a_field_and_its_values(text, expected):
    assert parse_override(text) == expected


@pytest.mark.parametrize("text", ["episodes", "=3", "episodes=", "episodes=1,,2"])
def test_a_malformed_override_is_a_one_line_error(text):
    with pytest.raises(FlaplabError, match="--set"):
        parse_override(text)


@pytest.mark.parametrize(
    "text,expected",
    [("3", (0, 1, 2)), ("2-4", (2, 3, 4)), ("7,1", (7, 1)), ("0", None), ("a", None)],
)
def test_seeds_are_a_count_a_range_or_a_list(text, expected):
    if expected is None:
        with pytest.raises(FlaplabError, match="--seeds"):
            parse_seeds(text)
    else:
        assert parse_seeds(text) == expected


def test_a_bare_field_name_is_found_once_and_an_ambiguous_one_is_refused():
    config = load_experiment("energy_sil").to_dict()
    assert resolve_field(config, "warmup_episodes") == ("optimiser_config", "warmup_episodes")
    assert resolve_field(config, "action.q1.harmonics") == ("action", "q1", "harmonics")
    assert resolve_field(config, "episodes") == ("episodes",)  # the top level wins
    assert resolve_field(config, "no_such_field") is None
    with pytest.raises(FlaplabError, match="ambiguous.*action.q1.harmonics"):
        resolve_field(config, "harmonics")


def test_the_grid_has_one_named_run_directory_per_trial_with_its_overrides_applied(tmp_path):
    spec = SweepSpec(
        experiments=("energy_sil", "square_fixed"),
        seeds=(0, 3),
        out_dir=tmp_path,
        optimisers=("ac", "cmaes"),
        overrides=(("warmup_episodes", (5, 10)), ("action.q2.coeff_limit_deg", (10.0,))),
        episodes=20,
    )
    grid = trials(spec)
    assert len(grid) == 2 * 2 * 2 * 2  # experiments x optimisers x warm-up values x seeds
    names = {t.name for t in grid}
    assert "energy_sil/ac-s3-warmup_episodes=10-action.q2.coeff_limit_deg=10.0" in names
    # warmup_episodes is the actor-critic's: the CMA-ES trials have only the other override
    assert "square_fixed/cmaes-s0-action.q2.coeff_limit_deg=10.0" in names
    for t in grid:
        exp = t.experiment_config
        assert exp["action"]["q2"]["coeff_limit_deg"] == 10.0 and t.budget == 20
        if t.optimiser == "ac":
            assert exp["optimiser_config"]["warmup_episodes"] == t.overrides["warmup_episodes"]
        assert t.url == (
            "shape"
            if t.experiment == "square_fixed"
            else f"sil://?seed={t.seed}&deliver=batch&noise=1"
        )
        assert not t.needs_board


@pytest.mark.parametrize(
    "overrides,message",
    [
        ((("no_such_field", (1,)),), "no experiment of the sweep has a field 'no_such_field'"),
        ((("episodes", (0,)),), "episodes and checkpoint_every must be >= 1"),
        ((("optimiser", ("cmaes",)),), "choose optimisers with --optimisers"),
        ((("harmonics", (3,)),), "ambiguous"),
    ],
)
def test_a_bad_override_fails_before_anything_runs(tmp_path, overrides, message):
    spec = SweepSpec(("energy_sil",), (0,), tmp_path / "out", overrides=overrides)
    with pytest.raises(FlaplabError, match=message):
        trials(spec)
    assert not (tmp_path / "out").exists()


def test_a_board_experiment_in_a_sweep_needs_the_boards_port(tmp_path):
    with pytest.raises(FlaplabError, match="--board PORT"):
        trials(SweepSpec(("energy_board",), (0,), tmp_path))
    grid = trials(SweepSpec(("energy_board", "energy_sil"), (0,), tmp_path, board="/dev/ttyACM7"))
    assert [(t.experiment, t.url, t.needs_board) for t in grid] == [
        ("energy_board", "/dev/ttyACM7", True),
        ("energy_sil", "sil://?seed=0&deliver=batch&noise=1", False),
    ]


def _digest(path: Path) -> str:
    return hashlib.sha256((path / "episodes.jsonl").read_bytes()).hexdigest()


@pytest.mark.slow
def test_a_killed_sweep_run_again_finishes_only_what_is_missing(tmp_path):
    out = tmp_path / "sweep"
    argv = ["sweep", "square_fixed", "--optimisers", "random", "--seeds", "3"]
    argv += ["--episodes", "200", "--set", "checkpoint_every=20", "--out", str(out), "--serial"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "flaplab.cli", *argv, "--no-progress"],
        env=dict(os.environ, FLAPLAB_ROOT=str(ROOT)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    second = out / "square_fixed" / "random-s1-checkpoint_every=20" / "episodes.jsonl"
    deadline = time.monotonic() + 90
    while not (second.exists() and second.read_bytes().count(b"\n") >= 30):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    runs = [out / "square_fixed" / f"random-s{s}-checkpoint_every=20" for s in range(3)]
    first_digest = _digest(runs[0])
    assert RunDir.open(runs[0])[0].state["completed"]
    cut = len(RunDir.open(runs[1])[0].episodes)
    assert 30 <= cut < 200 and not (runs[2] / "config.json").exists()

    assert cli.main([*argv, "--no-progress"]) == 0
    assert _digest(runs[0]) == first_digest  # the complete trial was left alone
    whole = tmp_path / "whole"
    assert cli.main([*argv[:-3], "--out", str(whole), "--serial", "--no-progress"]) == 0
    for run in runs:
        again, _ = RunDir.open(run)
        ref, _ = RunDir.open(whole / "square_fixed" / run.name)
        assert again.state["completed"] and len(again.episodes) == 200
        assert [(e["action"], e["reward"]) for e in again.episodes] == [
            (e["action"], e["reward"]) for e in ref.episodes
        ]
    sessions = json.loads((runs[1] / "versions.json").read_text())["sessions"]
    assert [s["first_episode"] for s in sessions] == [0, cut]  # resumed, nothing run twice


def test_a_sweep_directory_holding_another_run_is_refused(tmp_path):
    out = tmp_path / "sweep"
    base = ["sweep", "square_fixed", "--optimisers", "random", "--out", str(out), "--serial"]
    assert cli.main([*base, "--episodes", "5", "--no-progress"]) == 0
    before = _digest(out / "square_fixed" / "random-s0")
    assert cli.main([*base, "--episodes", "6", "--no-progress"]) == 2
    assert _digest(out / "square_fixed" / "random-s0") == before


def _square(x: int) -> int:
    if x < 0:
        raise FlaplabError(f"negative {x}")
    return x * x


def test_run_tasks_reports_each_finished_task_as_it_finishes_and_not_a_failed_one():
    seen: list[tuple[int, int]] = []
    tasks = [Task(f"t{x}", _square, (x,)) for x in (2, -1, 3)]
    with pytest.raises(FlaplabError, match="1 of 3 trials failed"):
        run_tasks(
            tasks,
            Backend("serial"),
            progress=False,
            on_done=lambda i, r: seen.append((i, r)),
        )
    assert seen == [(0, 4), (2, 9)]
