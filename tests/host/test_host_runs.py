"""Run directories and the run loop: every episode on disk as it ends, exact resume, clear
errors."""

import importlib.metadata
import json
import shutil
import subprocess

import numpy as np
import pytest
from host_helpers import flaplab_cmd, subprocess_env, train_and_kill, tree_digest

from flaplab.errors import FlaplabError
from flaplab.experiments import Experiment, load_experiment
from flaplab.runs import RunDir, lock_differences
from flaplab.train import build_optimiser, resume_run, start_run


def episodes_of(path):
    return [json.loads(l) for l in (path / "episodes.jsonl").read_text().splitlines()]


@pytest.fixture
def reference(small_square, tmp_path):
    """An uninterrupted run of the small square-wave experiment (120 episodes)."""
    exp_file = small_square()
    run = start_run(load_experiment(str(exp_file)), run_dir=tmp_path / "ref", progress=False)
    return exp_file, episodes_of(run)


@pytest.mark.slow
def test_a_run_records_every_episode_with_its_fields_and_the_versions(reference, tmp_path):
    _, eps = reference
    assert [e["episode"] for e in eps] == list(range(120))
    for key in (
        "action",
        "reward",
        "frequency_hz",
        "q1_coeffs_rad",
        "out_of_bounds",
        "punishment",
        "timing",
        "mean_amplitude_deg",
        "degrees_out",
    ):
        assert key in eps[0]
    run, partial = RunDir.open(tmp_path / "ref")
    assert partial == b"" and run.state == {"target_episodes": 120, "completed": True}
    versions = json.loads((tmp_path / "ref" / "versions.json").read_text())
    assert (
        versions["software"]["schema_hash"].startswith("0x")
        and "git_commit" in versions["software"]
    )
    assert versions["sessions"][0]["rig"] == "shape"
    config = json.loads((tmp_path / "ref" / "config.json").read_text())
    assert config["kind"] == "fourier" and config["seed"] == 0 and config["budget"] == 120


def cut_run(ref_dir, n, dest):
    """dest = ref_dir as a kill after n episodes would have left it: n lines, the checkpoint of
    the last multiple of checkpoint_every <= n, state not completed."""

    shutil.copytree(ref_dir, dest)
    run, _ = RunDir.open(dest)
    lines = (dest / "episodes.jsonl").read_text().splitlines(keepends=True)
    (dest / "episodes.jsonl").write_text("".join(lines[:n]))
    exp = Experiment.from_dict(run.config["experiment"])
    opt = build_optimiser(exp, run.config["seed"], run.config["budget"])
    covered = (n // exp.checkpoint_every) * exp.checkpoint_every
    for line in lines[:covered]:
        e = json.loads(line)
        opt.ask()
        opt.tell(np.asarray(e["action"]), e["reward"])
    run.save_checkpoint(covered, opt.state_dict())
    run.set_state(completed=False)
    return lines


@pytest.mark.slow
def test_stopping_anywhere_and_resuming_gives_exactly_the_uninterrupted_run(reference, tmp_path):
    _, ref = reference
    for stop in (1, 9, 40, 77):  # before/at/after checkpoints, in and after the warm-up
        d = tmp_path / f"stop{stop}"
        cut_run(tmp_path / "ref", stop, d)
        resume_run(d, progress=False, log=lambda m: None)
        got = episodes_of(d)
        assert [e["episode"] for e in got] == list(range(120))
        assert [e["action"] for e in got] == [e["action"] for e in ref]
        assert [e["reward"] for e in got] == [e["reward"] for e in ref]


def test_a_cut_off_last_line_is_dropped_with_a_message_and_that_episode_runs_again(
    reference, tmp_path
):
    _, ref = reference
    d = tmp_path / "cut"
    lines = cut_run(tmp_path / "ref", 49, d)
    with open(d / "episodes.jsonl", "a") as f:  # killed while writing episode 49's line
        f.write(lines[49][:40])
    messages = []
    resume_run(d, progress=False, log=messages.append)
    assert any("cut off" in m and "episode 49" in m for m in messages)
    got = episodes_of(d)
    assert [e["episode"] for e in got] == list(range(120))
    assert [e["action"] for e in got] == [e["action"] for e in ref]


@pytest.mark.slow
def test_plotting_a_run_with_a_cut_off_line_reads_it_and_changes_nothing(
    reference, tmp_path, capsys
):
    from flaplab.plots import plot_run  # noqa: PLC0415 (heavy; loaded only when used)

    exp_file, ref = reference
    d = tmp_path / "cutplot"
    start_run(load_experiment(str(exp_file)), run_dir=d, progress=False, episodes=40)
    with open(d / "episodes.jsonl", "a") as f:
        f.write(json.dumps(ref[40])[:25])
    before = tree_digest(d)
    paths = plot_run(d, tmp_path / "plots")
    assert [p.name for p in paths] == ["rewards.png", "trajectories.png", "amplitude.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)
    assert "cut-off line" in capsys.readouterr().err
    assert tree_digest(d) == before


@pytest.mark.slow
def test_resuming_a_complete_run_changes_nothing_and_extending_it_continues(reference, tmp_path):
    exp_file, _ = reference
    d = tmp_path / "ext"
    start_run(load_experiment(str(exp_file)), run_dir=d, progress=False, episodes=30)
    before = tree_digest(d)
    resume_run(d, progress=False, log=lambda m: None)
    assert tree_digest(d) == before
    resume_run(d, episodes=45, progress=False, log=lambda m: None)
    assert [e["episode"] for e in episodes_of(d)] == list(range(45))
    assert json.loads((d / "state.json").read_text()) == {"target_episodes": 45, "completed": True}


def _corrupt_middle_line(d):
    lines = (d / "episodes.jsonl").read_text().splitlines(keepends=True)
    lines[5] = lines[5][:20] + "\n"
    (d / "episodes.jsonl").write_text("".join(lines))


def _skip_an_episode(d):
    lines = (d / "episodes.jsonl").read_text().splitlines(keepends=True)
    del lines[7]
    (d / "episodes.jsonl").write_text("".join(lines))


def _tamper_recorded_action(d):
    lines = (d / "episodes.jsonl").read_text().splitlines(keepends=True)
    rec = json.loads(lines[-2])
    rec["action"][0] = 0.123456
    lines[-2] = json.dumps(rec) + "\n"
    (d / "episodes.jsonl").write_text("".join(lines))
    (d / "checkpoint.pt").unlink()  # so resume replays from episode 0 and meets the changed line


def _checkpoint_ahead_of_the_record(d):
    lines = (d / "episodes.jsonl").read_text().splitlines(keepends=True)
    (d / "episodes.jsonl").write_text("".join(lines[:10]))  # the final checkpoint covers 30


@pytest.mark.parametrize(
    "damage, message",
    [
        (_corrupt_middle_line, "line 6 is not valid JSON"),
        (_skip_an_episode, "holds episode 8, expected 7"),
        (_tamper_recorded_action, "asks a different action"),
        (_checkpoint_ahead_of_the_record, "covers 30 episodes"),
        (lambda d: (d / "config.json").unlink(), "config.json is missing"),
        (lambda d: (d / "config.json").write_text("{not json"), "config.json is not valid JSON"),
        (lambda d: (d / "state.json").write_text("[]"), "state.json does not hold"),
        (lambda d: (d / "checkpoint.pt").write_bytes(b"garbage"), "checkpoint.pt is unreadable"),
    ],
)
def test_a_corrupt_run_directory_is_a_clear_error_that_changes_nothing(
    small_square, tmp_path, damage, message
):
    exp_file = small_square()
    d = tmp_path / "bad"
    start_run(load_experiment(str(exp_file)), run_dir=d, progress=False, episodes=30)
    RunDir.open(d)[0].set_state(completed=False, target_episodes=60)
    damage(d)
    before = tree_digest(d)
    with pytest.raises(FlaplabError, match=message):
        resume_run(d, progress=False, log=lambda m: None)
    assert tree_digest(d) == before


def test_a_new_run_refuses_a_directory_that_holds_something(small_square, tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep me")
    with pytest.raises(FlaplabError, match="already exists"):
        start_run(load_experiment(str(small_square())), run_dir=tmp_path / "full", progress=False)
    assert (tmp_path / "full" / "x").read_text() == "keep me"


@pytest.mark.slow
def test_sigkill_mid_run_then_resume_finds_every_episode_exactly_once(small_square, tmp_path):
    exp_file = small_square(name="kill_me", episodes=160, checkpoint_every=9, warmup=40)
    d = tmp_path / "killed"
    killed_at = train_and_kill(d, exp_file, after_episodes=50)
    assert killed_at < 160, "the run finished before the kill"
    resume_run(d, progress=False, log=lambda m: None)
    got = episodes_of(d)
    assert [e["episode"] for e in got] == list(range(160))
    assert json.loads((d / "state.json").read_text())["completed"] is True
    # and it is the run an uninterrupted process would have made
    ref = start_run(load_experiment(str(exp_file)), run_dir=tmp_path / "unkilled", progress=False)
    assert [e["action"] for e in got] == [e["action"] for e in episodes_of(ref)]


@pytest.mark.slow
def test_cli_errors_are_one_line(tmp_path):
    res = subprocess.run(
        flaplab_cmd("resume", tmp_path / "nothing-here"),
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2
    assert res.stderr.strip().count("\n") == 0 and "no run directory" in res.stderr
    res = subprocess.run(
        flaplab_cmd("train", "no_such_experiment"),
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and "no experiment 'no_such_experiment'" in res.stderr
    assert res.stderr.strip().count("\n") == 0


def test_plot_hands_chapter_4_runs_to_the_rl_plotting(tmp_path, monkeypatch):
    import flaplab.rl.plots as rl_plots  # noqa: PLC0415 (heavy; loaded only when used)
    from flaplab.plots import plot_run  # noqa: PLC0415 (heavy; loaded only when used)

    (tmp_path / "config.json").write_text(json.dumps({"kind": "rl"}))
    calls = []
    monkeypatch.setattr(
        rl_plots, "plot_run", lambda run, out=None: calls.append((run, out)) or [tmp_path / "x.png"]
    )
    assert plot_run(tmp_path, tmp_path / "o") == [tmp_path / "x.png"]
    assert calls == [(tmp_path, tmp_path / "o")]


def test_a_run_records_every_library_its_results_depend_on_and_the_lock_of_its_environment(
    tmp_path,
):
    run = RunDir.create(tmp_path / "r", {"kind": "fourier"}, target_episodes=1)
    run.add_session({"rig": "shape"})
    versions = json.loads((run.path / "versions.json").read_text())
    libs = versions["software"]["libraries"]
    for name in ("cma", "botorch", "gpytorch", "scipy", "numba", "stable-baselines3",
                 "gymnasium", "torch", "numpy"):  # fmt: skip
        assert libs[name] == importlib.metadata.version(name)
    assert versions["sessions"][0]["libraries"] == libs
    lock = (run.path / "requirements.lock").read_text()
    assert f"cma=={libs['cma']}" in lock.splitlines()
    assert lock_differences(lock) == []
    older = lock.replace(f"cma=={libs['cma']}", "cma==0.0.1")
    assert lock_differences(older) == [f"cma 0.0.1 -> {libs['cma']}"]
