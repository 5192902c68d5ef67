"""Run directories of chapter 4 training runs.

    <run>/config.json        {"kind": "rl", "name", "config" (DDPGConfig as JSON), "seeds",
                              "versions", "created", "command"}
    <run>/episodes.jsonl     one JSON object per finished episode, appended, flushed and fsynced
                             as each episode ends: "episode" (from 0), "reward", "length", "flaps",
                             "punishment", "flaps_completed", "out_of_bounds_steps", "guiding",
                             "flap_reward", "q_max_rad", "q_min_rad", "step" (agent steps so far),
                             "wall_s" (since the run started)
    <run>/checkpoints/step_<N>.zip   the SB3 model every checkpoint_every_steps steps
    <run>/model.zip          the model at the end (also written when the run is interrupted)
    <run>/resume.pkl         the resume point (every checkpoint_every_steps steps, atomic): the
                             agent with its replay buffer, noise and environment state, and the
                             generators; `flaplab resume RUN` continues from it exactly
    <run>/summary.json       written last: steps, episodes, wall time, reward statistics, status
    <run>/plots/             `flaplab.rl.plots.plot_run`

A run directory is never overwritten: creating a run where one already lies is an error.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import sys
from pathlib import Path
from typing import Any

from ..errors import FlaplabError
from ..runs import atomic_write_json, software_versions
from .ddpg import DDPGConfig

KIND = "rl"
CONFIG = "config.json"
EPISODES = "episodes.jsonl"
SUMMARY = "summary.json"
RESUME = "resume.pkl"


def versions() -> dict[str, Any]:
    """Versions of everything that decides the numbers of a run: the host's record
    (`flaplab.runs.software_versions`: flaplab, python, numpy, git commit and dirty flag, ...)
    plus the libraries of chapter 4."""
    import gymnasium  # noqa: PLC0415 (heavy; loaded only when used)
    import numba  # noqa: PLC0415 (heavy; loaded only when used)
    import scipy  # noqa: PLC0415 (heavy; loaded only when used)
    import stable_baselines3  # noqa: PLC0415 (heavy; loaded only when used)
    import torch  # noqa: PLC0415 (heavy; loaded only when used)

    out = software_versions()
    out.update(
        {
            "scipy": scipy.__version__,
            "numba": numba.__version__,
            "torch": torch.__version__,
            "gymnasium": gymnasium.__version__,
            "stable_baselines3": stable_baselines3.__version__,
        }
    )
    return out


def config_to_json(config: DDPGConfig) -> dict[str, Any]:
    return dataclasses.asdict(config)


def config_from_json(data: dict[str, Any]) -> DDPGConfig:
    return DDPGConfig(**data)


class RunWriter:
    """Creates a run directory and appends its episodes."""

    def __init__(self, run_dir: Path, config: DDPGConfig) -> None:
        self.dir = Path(run_dir)
        if self.dir.exists() and (not self.dir.is_dir() or any(self.dir.iterdir())):
            raise FlaplabError(
                f"{self.dir} already exists and is not an empty directory; a run is never "
                "overwritten — choose another --run"
            )
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / "checkpoints").mkdir()
        meta = {
            "kind": KIND,
            "name": config.run_name,
            "config": config_to_json(config),
            "seeds": {
                "seed": config.seed,
                "note": "one seed for python, numpy, torch, the action space and the env "
                "(Stable-Baselines3 set_random_seed)",
            },
            "versions": versions(),
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "command": sys.argv,
        }
        atomic_write_json(self.dir / CONFIG, meta)
        self._episodes = open(self.dir / EPISODES, "a", encoding="utf-8")
        self.episodes_written = 0

    @classmethod
    def reopen(cls, run_dir: Path, keep_episodes: int) -> RunWriter:
        """An existing run, its episodes.jsonl cut to its first `keep_episodes` lines (a cut-off
        last line and the episodes after a resume point go), for appending again."""
        self = cls.__new__(cls)
        self.dir = Path(run_dir)
        path = self.dir / EPISODES
        data = path.read_bytes()
        end = 0
        for _ in range(keep_episodes):
            end = data.index(b"\n", end) + 1
        with open(path, "r+b") as f:
            f.truncate(end)
            f.flush()
            os.fsync(f.fileno())
        self._episodes = open(path, "a", encoding="utf-8")
        self.episodes_written = keep_episodes
        return self

    def append_episode(self, record: dict[str, Any]) -> None:
        record = {"episode": self.episodes_written, **record}
        self._episodes.write(json.dumps(record, allow_nan=False) + "\n")
        self._episodes.flush()
        os.fsync(self._episodes.fileno())
        self.episodes_written += 1

    def close(self) -> None:
        self._episodes.close()


def read_config(run_dir: Path) -> dict[str, Any]:
    """config.json of a chapter 4 run; a clear error if it is missing, corrupt or not "kind":
    "rl"."""
    path = Path(run_dir) / CONFIG
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FlaplabError(f"{run_dir} is not a run directory (no {CONFIG})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FlaplabError(f"{path} is corrupt: {exc}") from None
    if not isinstance(meta, dict) or meta.get("kind") != KIND:
        raise FlaplabError(
            f"{path} is not a chapter 4 run (kind {meta.get('kind')!r}, expected 'rl')"
            if isinstance(meta, dict)
            else f"{path} is corrupt: not a JSON object"
        )
    return meta


def read_episodes(run_dir: Path) -> tuple[list[dict[str, Any]], str | None]:
    """The episodes of a run, in order, and a warning if the last line was cut short (a run killed
    while writing it: that line is skipped). Any other bad line is an error naming it."""
    path = Path(run_dir) / EPISODES
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FlaplabError(f"{run_dir} has no {EPISODES}") from None
    lines = text.split("\n")
    warning = None
    if lines and lines[-1] != "":
        warning = (
            f"{path}: the last line has no newline (the run was killed while writing it); skipped"
        )
    lines = lines[:-1]
    episodes: list[dict[str, Any]] = []
    for number, line in enumerate(lines, start=1):
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            raise FlaplabError(f"{path}:{number} is corrupt: {exc}") from None
        if (
            not isinstance(record, dict)
            or record.get("episode") != len(episodes)
            or not isinstance(record.get("reward"), (int, float))
        ):
            raise FlaplabError(
                f"{path}:{number} is not episode {len(episodes)} with a numeric reward: "
                f"{line[:80]!r}"
            )
        episodes.append(record)
    return episodes, warning
