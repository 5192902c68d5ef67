"""Helpers of the host tests (imported as a plain module: tests have no packages)."""

import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def tree_digest(path: Path) -> dict[str, str]:
    """sha256 of every file under path (to prove an operation changed nothing)."""
    out = {}
    for p in sorted(Path(path).rglob("*")):
        if p.is_file():
            out[str(p.relative_to(path))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def flaplab_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "flaplab.cli", *map(str, args)]


def subprocess_env() -> dict[str, str]:
    env = dict(os.environ)
    env["FLAPLAB_ROOT"] = str(ROOT)
    env.setdefault("MPLBACKEND", "Agg")
    return env


def train_and_kill(run_dir: Path, *train_args, after_episodes: int, timeout_s: float = 90.0) -> int:
    """Start `flaplab train *train_args --run run_dir`, SIGKILL it once episodes.jsonl holds
    after_episodes lines, and return how many lines it holds then."""
    proc = subprocess.Popen(
        flaplab_cmd("train", *train_args, "--run", run_dir, "--no-progress"),
        env=subprocess_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    jsonl = Path(run_dir) / "episodes.jsonl"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if jsonl.exists() and jsonl.read_bytes().count(b"\n") >= after_episodes:
            break
        if proc.poll() is not None:
            pytest.fail(f"train ended before it was killed: {proc.stderr.read().decode()}")
        time.sleep(0.002)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return jsonl.read_bytes().count(b"\n")
