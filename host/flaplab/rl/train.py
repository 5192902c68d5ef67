"""The chapter 4 experiment, top to bottom: DDPG on `flaplab/FlapPendulum-v0`, stored as a run.

    config = DDPGConfig(env=FlapPendulumConfig(punishment="step"), seed=1)
    result = train(config, Path("runs/ddpg-step"))

Every finished episode is appended to the run's episodes.jsonl as it ends; the model is saved
every ``checkpoint_every_steps`` steps and at the end (see `flaplab.rl.run` for the layout). An
episode still running when the step budget is spent is not recorded (it has no total reward).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from ..runs import atomic_write_json
from .ddpg import DDPGConfig, make_agent
from .env import FlapPendulumEnv
from .run import SUMMARY, RunWriter, read_episodes

EPISODE_FIELDS = (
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
)


@dataclass(frozen=True)
class TrainResult:
    run_dir: Path
    steps: int
    episodes: int
    wall_s: float
    status: str  # "completed" or "interrupted"


class _Recorder(BaseCallback):
    """Writes each finished episode and the checkpoints; drives the progress bar."""

    def __init__(self, run: RunWriter, config: DDPGConfig, progress: bool) -> None:
        super().__init__()
        self.run = run
        self.config = config
        self.t0 = time.perf_counter()
        self.best = -np.inf
        self.bar = None
        if progress:
            self.bar = tqdm(
                total=config.total_steps,
                unit="step",
                mininterval=1.0,
                desc=config.run_name,
                dynamic_ncols=True,
            )

    def _on_step(self) -> bool:
        for info, done in zip(self.locals["infos"], self.locals["dones"], strict=False):
            if done and "flap_episode" in info:
                ep = info["flap_episode"]
                record = {k: ep[k] for k in EPISODE_FIELDS}
                record["step"] = int(self.num_timesteps)
                record["wall_s"] = round(time.perf_counter() - self.t0, 3)
                self.run.append_episode(record)
                self.best = max(self.best, ep["reward"])
                if self.bar is not None:
                    self.bar.set_postfix(
                        episode=self.run.episodes_written - 1,
                        reward=f"{ep['reward']:.3g}",
                        best=f"{self.best:.3g}",
                        refresh=False,
                    )
        if self.num_timesteps % self.config.checkpoint_every_steps == 0:
            self.model.save(self.run.dir / "checkpoints" / f"step_{self.num_timesteps}.zip")
        if self.bar is not None:
            self.bar.update(1)
        return True

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train(config: DDPGConfig, run_dir: Path, *, progress: bool = False) -> TrainResult:
    """Train DDPG for ``config.total_steps`` steps and store the run in ``run_dir`` (new or
    empty)."""
    run = RunWriter(run_dir, config)
    env = FlapPendulumEnv(config.env)
    agent = make_agent(config, env)
    recorder = _Recorder(run, config, progress)
    status = "interrupted"
    t0 = time.perf_counter()
    try:
        agent.learn(total_timesteps=config.total_steps, callback=recorder, log_interval=10**9)
        status = "completed"
    finally:
        wall_s = time.perf_counter() - t0
        recorder.close()
        agent.save(run.dir / "model.zip")
        run.close()
        _write_summary(run, config, agent.num_timesteps, wall_s, status)
    return TrainResult(run.dir, int(agent.num_timesteps), run.episodes_written, wall_s, status)


def _write_summary(
    run: RunWriter, config: DDPGConfig, steps: int, wall_s: float, status: str
) -> None:
    episodes, _ = read_episodes(run.dir)
    rewards = np.array([e["reward"] for e in episodes], dtype=float)
    tail = rewards[-max(1, len(rewards) // 10) :] if len(rewards) else rewards
    summary: dict[str, Any] = {
        "status": status,
        "steps": int(steps),
        "episodes": len(episodes),
        "wall_s": round(wall_s, 1),
        "steps_per_s": round(steps / wall_s, 1) if wall_s > 0 else None,
        "reward_mean": float(rewards.mean()) if len(rewards) else None,
        "reward_last10pct_mean": float(tail.mean()) if len(tail) else None,
        "reward_max": float(rewards.max()) if len(rewards) else None,
        "episodes_with_flaps": int(sum(1 for e in episodes if e["flaps"] > 0)),
        "episodes_positive": int((rewards > 0).sum()),
        "punishment": config.env.punishment,
    }
    atomic_write_json(run.dir / SUMMARY, summary)
