"""`flaplab rl train` end to end, the run directory it stores, and the figure 4.5 plots."""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flaplab.cli import main
from flaplab.errors import FlaplabError
from flaplab.rl.plots import plot_run
from flaplab.rl.run import read_episodes

ROOT = Path(__file__).resolve().parents[2]
EPISODE_KEYS = {
    "episode",
    "reward",
    "length",
    "flaps",
    "punishment",
    "flaps_completed",
    "out_of_bounds_steps",
    "guiding",
    "flap_reward",
    "q_max_rad",
    "q_min_rad",
    "step",
    "wall_s",
}


@pytest.mark.slow
def test_a_short_training_run_through_the_cli_stores_a_complete_run(tmp_path):
    run_dir = tmp_path / "run"
    env = {**os.environ, "FLAPLAB_ROOT": str(ROOT)}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "flaplab.cli",
            "rl",
            "train",
            "--punishment",
            "step",
            "--steps",
            "120",
            "--seed",
            "871",
            "--run",
            str(run_dir),
            "--checkpoint-every",
            "60",
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert str(run_dir) in proc.stdout

    meta = json.loads((run_dir / "config.json").read_text())
    assert meta["kind"] == "rl"
    assert meta["seeds"]["seed"] == 871
    assert meta["config"]["seed"] == 871 and meta["config"]["total_steps"] == 120
    assert meta["config"]["env"]["punishment"] == "step"
    assert meta["config"]["actor_learning_rate"] == 1e-4
    assert meta["config"]["critic_learning_rate"] == 1e-3
    assert {"torch", "stable_baselines3", "gymnasium", "numpy", "flaplab", "git_commit"} <= set(
        meta["versions"]
    )
    assert meta["name"] == "ddpg-step-seed871-120steps"

    lines = (run_dir / "episodes.jsonl").read_text().splitlines()
    episodes = [json.loads(line) for line in lines]
    assert len(episodes) == 2  # seed 871 draws episodes of 54 and 58 steps
    assert [e["episode"] for e in episodes] == list(range(len(episodes)))
    for e in episodes:
        assert set(e) == EPISODE_KEYS
        assert e["punishment"] == "step" and 50 <= e["length"] <= 500
    assert sum(e["length"] for e in episodes) == episodes[-1]["step"] == 112

    assert (run_dir / "model.zip").stat().st_size > 0
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == [
        "step_120.zip",
        "step_60.zip",
    ]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["status"] == "completed" and summary["steps"] == 120
    assert summary["episodes"] == len(episodes)
    for name in ("reward_per_episode.png", "reward_per_episode_zoom.png"):
        assert (run_dir / "plots" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_training_into_an_existing_run_is_refused_and_changes_nothing(tmp_path, capsys):
    run_dir = tmp_path / "taken"
    run_dir.mkdir()
    (run_dir / "episodes.jsonl").write_text('{"episode": 0, "reward": 1.0}\n')
    before = (run_dir / "episodes.jsonl").read_bytes()
    code = main(
        [
            "rl",
            "train",
            "--punishment",
            "end",
            "--steps",
            "10",
            "--run",
            str(run_dir),
            "--no-progress",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "already exists" in err and len(err.strip().splitlines()) == 1
    assert (run_dir / "episodes.jsonl").read_bytes() == before
    assert sorted(p.name for p in run_dir.iterdir()) == ["episodes.jsonl"]


@pytest.mark.parametrize(
    "argv",
    [
        ["rl", "train", "--punishment", "sometimes"],
        ["rl", "train", "--punishment", "end", "--steps", "0"],
        ["rl", "train", "--punishment", "end", "--seed", "-4"],
        ["rl", "train"],
    ],
)
def test_bad_arguments_are_refused(argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def fake_run(tmp_path, rewards, tail=""):
    run_dir = tmp_path / "fake"
    run_dir.mkdir()
    (run_dir / "config.json").write_text(
        json.dumps({"kind": "rl", "name": "fake", "config": {"env": {"punishment": "end"}}})
    )
    lines = [
        json.dumps(
            {
                "episode": i,
                "reward": r,
                "length": 100,
                "flaps": int(r > 0),
                "out_of_bounds_steps": 5 if r < -100 else 0,
                "step": 100 * (i + 1),
            }
        )
        for i, r in enumerate(rewards)
    ]
    (run_dir / "episodes.jsonl").write_text("".join(line + "\n" for line in lines) + tail)
    return run_dir


def digest(run_dir):
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in run_dir.iterdir() if p.is_file()
    }


def test_plot_run_draws_the_raw_and_zoomed_reward_per_episode(tmp_path):
    run_dir = fake_run(tmp_path, [-0.2, -3000.0, 0.5, -0.1, 2.0, -800.0] * 10)
    before = digest(run_dir)
    paths = plot_run(run_dir)
    assert [p.name for p in paths] == ["reward_per_episode.png", "reward_per_episode_zoom.png"]
    for p in paths:
        assert p.parent == run_dir / "plots" and p.read_bytes()[:4] == b"\x89PNG"
    assert digest(run_dir) == before  # it only reads the run


def test_plot_run_skips_a_truncated_last_line_with_a_warning(tmp_path, capsys):
    run_dir = fake_run(tmp_path, [-0.2, 0.4, -0.1], tail='{"episode": 3, "rew')
    episodes, warning = read_episodes(run_dir)
    assert len(episodes) == 3 and "killed" in warning
    assert len(plot_run(run_dir)) == 2
    assert "last line" in capsys.readouterr().err


@pytest.mark.parametrize(
    "damage,message",
    [
        (
            lambda d: (d / "episodes.jsonl").write_text(
                '{"episode": 0, "reward": 1}\nnot json\n{"episode": 2, "reward": 1}\n'
            ),
            "episodes.jsonl:2",
        ),
        (
            lambda d: (d / "episodes.jsonl").write_text(
                '{"episode": 0, "reward": 1}\n{"episode": 5, "reward": 1}\n'
            ),
            "not episode 1",
        ),
        (lambda d: (d / "config.json").write_text('{"kind": "optim"}'), "not a chapter 4 run"),
        (lambda d: (d / "config.json").write_text('{"kind": '), "corrupt"),
        (lambda d: (d / "config.json").unlink(), "not a run directory"),
        (lambda d: (d / "episodes.jsonl").write_text(""), "no finished episode"),
    ],
)
def test_plot_run_names_what_is_wrong_with_a_damaged_run(tmp_path, damage, message):
    run_dir = fake_run(tmp_path, [-0.2, 0.4])
    damage(run_dir)
    with pytest.raises(FlaplabError, match=message):
        plot_run(run_dir)


def test_plot_run_writes_where_it_is_told(tmp_path):
    run_dir = fake_run(tmp_path, [-0.2, 0.4, -0.1])
    paths = plot_run(run_dir, tmp_path / "elsewhere" / "figs")
    assert all(p.parent == tmp_path / "elsewhere" / "figs" and p.is_file() for p in paths)
    assert not (run_dir / "plots").exists()
