"""A chapter 4 run killed with SIGKILL resumes from its resume point and ends as the uninterrupted
run, episode for episode (wall time aside): agent, replay buffer, noise and environment state
and the generators all come back."""

from __future__ import annotations

import os
import signal
import time
import traceback

import pytest

from flaplab.cli import main
from flaplab.rl.ddpg import DDPGConfig
from flaplab.rl.run import read_episodes
from flaplab.rl.train import train

CONFIG = DDPGConfig(
    seed=2,
    total_steps=900,
    actor_layers=(16, 16),
    critic_layers=(16, 16),
    buffer_size=2_000,
    learning_starts=32,
    checkpoint_every_steps=300,
)


def without_wall(episodes):
    return [{k: v for k, v in e.items() if k != "wall_s"} for e in episodes]


@pytest.mark.slow
def test_a_killed_rl_run_resumes_into_the_uninterrupted_run(tmp_path, capsys):
    run = tmp_path / "killed"
    err = tmp_path / "child-error.txt"
    pid = os.fork()  # before this process runs torch (a fork after torch's threads is unsafe)
    if pid == 0:  # pragma: no cover - the child
        code = 0
        try:
            train(CONFIG, run)
        except BaseException:
            err.write_text(traceback.format_exc())
            code = 1
        os._exit(code)
    deadline = time.monotonic() + 300.0
    while not (run / "resume.pkl").exists() and time.monotonic() < deadline:
        if os.waitpid(pid, os.WNOHANG) != (0, 0):
            pytest.fail(f"the run ended before it was killed: {err.read_text()}")
        time.sleep(0.005)
    time.sleep(0.3)  # somewhere after the first resume point
    os.kill(pid, signal.SIGKILL)
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status), "the run finished before the kill"

    assert main(["resume", str(run), "--no-progress"]) == 0
    assert "resuming at step " in capsys.readouterr().err
    ref = train(CONFIG, tmp_path / "uninterrupted")
    got, _ = read_episodes(run)
    want, _ = read_episodes(ref.run_dir)
    assert len(want) >= 3 and without_wall(got) == without_wall(want)
    # and a complete run resumes to nothing
    assert main(["resume", str(run), "--no-progress"]) == 0
    assert without_wall(read_episodes(run)[0]) == without_wall(want)
