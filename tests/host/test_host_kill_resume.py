"""SIGKILL a SIL run at 10 random moments, resume it each time: the final episodes.jsonl is the
uninterrupted run's, field for field (timing and the device's own episode ids aside), for every
optimiser.

The run is an energy experiment on the in-process SIL with sensor noise (a small action space,
so that most actions run on the SIL and its noise matters), checkpointing every 7 episodes, so
the kills land before, at and after checkpoints and in the middle of episodes. Each killed
process is a fork of this (already warm) test process, so ten kills cost ten forks, not ten
interpreter starts; for random search and CMA-ES the last resume runs the real `flaplab resume`
in a fresh interpreter with another hash seed, as a user's would.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import textwrap
import time
import traceback
from pathlib import Path

import numpy as np
import pytest
from host_helpers import flaplab_cmd, subprocess_env

from flaplab.core_validator import load_library as load_validator
from flaplab.experiments import load_experiment
from flaplab.train import resume_run, start_run
from flaplab_sim import rig as plant
from flaplab_sim.sil.native import load_library as load_sil

EXPERIMENT = """
from flaplab.action import ActionSpace, AxisSpec
from flaplab.experiments import load_experiment
from flaplab.optim import REGISTRY

NAME, SETTINGS = {optimiser!r}, {settings!r}
config_cls, _ = REGISTRY[NAME]
EXPERIMENT = load_experiment("energy_sil").with_optimiser(NAME, config_cls(**SETTINGS)).replace(
    name="kill_" + NAME,
    action=ActionSpace(
        q1=AxisSpec(harmonics=2, coeff_limit_deg=60.0, position_limit_deg=180.0),
        q2=AxisSpec(harmonics=1, coeff_limit_deg=20.0, dc_limit_deg=20.0, position_limit_deg=90.0),
        frequency_hz=1.0,
    ),
    episodes={episodes},
    checkpoint_every=7,
)
"""

# (optimiser, small settings, episodes): each long enough that its adaptive part takes over
CASES = [
    ("random", {}, 40),
    ("cmaes", {}, 40),
    (
        "ac",
        {"critic_layers": (16, 16), "batch_size": 8, "buffer_size": 64, "warmup_episodes": 8},
        30,
    ),
    (
        "bo",
        {"n_init": 4, "num_restarts": 1, "raw_samples": 8, "acq_maxiter": 5, "fit_maxiter": 5},
        14,
    ),
]
KILLS = 10


@pytest.fixture(scope="module", autouse=True)
def warm():
    """Build and load the native libraries (the SIL, the core's validator) and compile the plant
    here once, so the forked children inherit them instead of each checking them again."""
    load_validator()
    load_sil()
    assert plant.plant_step_cfunc.address


def lines(path: Path) -> int:
    p = path / "episodes.jsonl"
    return p.read_bytes().count(b"\n") if p.exists() else 0


def in_child(fn, err: Path) -> int:
    """fork; the child runs fn and exits (0, or 1 with its traceback in `err`)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 0
        try:
            fn()
        except BaseException:
            err.write_text(traceback.format_exc())
            code = 1
        os._exit(code)
    return pid


def episodes_without_timing(path: Path) -> list[dict]:
    """The records without timing, and without the device's own episode id (a resumed run's SIL
    is a new device: its ids start again; flaplab.runs.CIRCUMSTANCE_RESULT_KEYS)."""
    out = []
    for line in (path / "episodes.jsonl").read_text().splitlines():
        rec = json.loads(line)
        rec.pop("timing")
        if rec.get("result"):
            rec["result"].pop("device_episode_id")
        out.append(rec)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("optimiser, settings, episodes", CASES, ids=[c[0] for c in CASES])
def test_sigkill_at_ten_random_moments_then_resume_gives_the_uninterrupted_run(
    optimiser, settings, episodes, tmp_path
):
    exp_file = tmp_path / f"kill_{optimiser}.py"
    exp_file.write_text(
        textwrap.dedent(
            EXPERIMENT.format(optimiser=optimiser, settings=settings, episodes=episodes)
        )
    )
    experiment = load_experiment(str(exp_file))
    err = tmp_path / "child-error.txt"
    quiet = dict(progress=False, log=lambda m: None)

    # the uninterrupted run (in a child too: this process stays free of torch's threads)
    ref = tmp_path / "uninterrupted"
    pid = in_child(lambda: start_run(experiment, run_dir=ref, **quiet), err)
    assert os.waitpid(pid, 0)[1] == 0, err.read_text() if err.exists() else "child failed"

    rng = np.random.default_rng([20261215, sum(map(ord, optimiser))])  # seeded moments
    moments = sorted(rng.choice(np.arange(1, episodes - 1), size=KILLS, replace=False))
    run = tmp_path / "killed"
    killed = []
    for i, at in enumerate(moments):
        if i == 0:
            pid = in_child(lambda: start_run(experiment, run_dir=run, **quiet), err)
        else:
            pid = in_child(lambda: resume_run(run, **quiet), err)
        deadline = time.monotonic() + 120.0
        while lines(run) < at and time.monotonic() < deadline:
            if os.waitpid(pid, os.WNOHANG) != (0, 0):
                pytest.fail(f"the run ended before its kill at {at}: {err.read_text()}")
            time.sleep(0.001)
        time.sleep(float(rng.uniform(0.0, 0.02)))  # somewhere inside the next episode
        os.kill(pid, signal.SIGKILL)
        _, status = os.waitpid(pid, 0)
        if os.WIFEXITED(status):  # it finished (or failed) before the signal landed
            assert os.WEXITSTATUS(status) == 0, err.read_text()
            break
        assert os.WTERMSIG(status) == signal.SIGKILL
        killed.append(lines(run))
    # on a fast machine the last kill may land after the last record (the run had finished
    # writing): the kills that landed mid-run are what this test is about
    assert len(killed) >= KILLS - 1 and sum(k < episodes for k in killed) >= KILLS - 2

    if optimiser in ("random", "cmaes"):  # a fresh interpreter, another hash seed (cheap here)
        env = {**subprocess_env(), "PYTHONHASHSEED": "12345"}
        res = subprocess.run(
            flaplab_cmd("resume", run, "--no-progress"),
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr
    else:  # torch's import would cost more than the rest of the test
        pid = in_child(lambda: resume_run(run, **quiet), err)
        assert os.waitpid(pid, 0)[1] == 0, err.read_text() if err.exists() else "child failed"
    got, want = episodes_without_timing(run), episodes_without_timing(ref)
    assert [e["episode"] for e in got] == list(range(episodes))
    assert sum(e["integrals"] is not None for e in want) > episodes // 2  # the SIL ran most
    for g, w in zip(got, want, strict=True):
        assert g == w, f"episode {w['episode']} differs (kills after {killed})"
