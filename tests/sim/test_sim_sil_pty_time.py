"""Time on a SIL whose clock is not the wall's (SPEC §8.1): over a pty, `flaplab sil --free` and
`--speed N` give a host the same results as the in-process sil:// port, for the same commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import flaplab  # noqa: F401
from flaplab.action import ActionSpace, AxisSpec
from flaplab.experiments import load_experiment
from flaplab.optim.random_search import RandomSearchConfig
from flaplab.train import resume_run, start_run

ROOT = Path(__file__).resolve().parents[2]
EXP = load_experiment("energy_sil").replace(
    name="pty_time",
    # smaller than table 5.2's limits, so that most actions run
    action=ActionSpace(
        q1=AxisSpec(3, 40.0, 0.0, 180.0), q2=AxisSpec(2, 20.0, 20.0, 90.0), frequency_hz=1.0
    ),
    episodes=4,
    optimiser="random",
    optimiser_config=RandomSearchConfig(),
)


def _records(run_dir: Path) -> list[dict]:
    lines = (run_dir / "episodes.jsonl").read_text().splitlines()
    keep = ("episode", "action", "reward", "integrals", "out_of_bounds", "fault")
    out = []
    for line in lines:
        rec = json.loads(line)
        row = {k: rec.get(k) for k in keep}
        row["result"] = None
        if rec["result"] is not None:  # the device's own numbers (telemetry counts aside)
            row["result"] = {
                k: rec["result"][k]
                for k in ("status", "sample_count", "max_tracking_error_rad", "saturated_ticks")
            }
        out.append(row)
    return out


@pytest.fixture
def pty_sil():
    procs = []

    def start(*args: str) -> str:
        env = dict(os.environ, FLAPLAB_ROOT=str(ROOT))
        cmd = [sys.executable, "-m", "flaplab.cli", "sil", "--seed", "4", "--noise", "1", *args]
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env
        )
        procs.append(proc)
        return proc.stdout.readline().strip()

    yield start
    for proc in procs:
        proc.terminate()
        proc.wait(10)


@pytest.mark.parametrize("pace", [("--free",), ("--speed", "20")])
def test_a_run_over_a_fast_pty_sil_equals_the_same_run_in_process(pty_sil, tmp_path, pace):
    ref = start_run(EXP, rig="sil", seed=4, run_dir=tmp_path / "inproc", progress=False)
    path = pty_sil(*pace)
    assert path.startswith("/dev/")
    run = start_run(EXP, rig=path, seed=4, run_dir=tmp_path / "pty", progress=False)
    a, b = _records(ref), _records(run)
    assert sum(r["result"] is not None for r in a) >= 2, "the test needs executed episodes"
    assert b == a
    assert all(
        json.loads(line)["recovery"] == {"retries": 0, "reruns": 0}
        for line in (run / "episodes.jsonl").read_text().splitlines()
        if json.loads(line)["result"] is not None
    )


def test_a_run_over_a_batch_delivering_sil_equals_the_same_run_over_one_that_delivers_at_once(
    tmp_path,
):
    runs = [
        start_run(
            EXP,
            rig=f"sil://?seed=4&noise=1&deliver={deliver}",
            seed=4,
            run_dir=tmp_path / deliver,
            progress=False,
        )
        for deliver in ("first", "batch")
    ]
    a, b = (_records(r) for r in runs)
    assert sum(r["result"] is not None for r in a) >= 2, "the test needs executed episodes"
    assert b == a
    tel = [sorted((r / "telemetry").iterdir()) for r in runs]
    assert len(tel[0]) >= 2 and [p.name for p in tel[0]] == [p.name for p in tel[1]]
    assert all(x.read_bytes() == y.read_bytes() for x, y in zip(*tel, strict=True))


def test_a_run_over_the_pty_and_its_resume_on_a_new_pty_sil_equal_the_run_in_process(
    pty_sil, tmp_path
):
    # SIL_RESTART keys every episode by (seed, episode) over the pty as in-process (SPEC 8.3):
    # the pty SIL's episodes after the first, and a resume on another pty SIL (a new process,
    # its device already past other episodes), are the in-process run's.
    exp = EXP.replace(episodes=5)
    ref = start_run(exp, rig="sil", seed=4, run_dir=tmp_path / "inproc", progress=False)
    first = pty_sil("--free")
    run = start_run(exp, rig=first, episodes=3, seed=4, run_dir=tmp_path / "pty", progress=False)
    other = pty_sil("--free")
    resume_run(run, episodes=5, rig=other, progress=False, log=lambda m: None)
    a, b = _records(ref), _records(run)
    assert sum(r["result"] is not None for r in a[3:]) >= 1, "the resume needs executed episodes"
    assert b == a
