"""The chapter 4 experiment, top to bottom: DDPG on `flaplab/FlapPendulum-v0`, stored as a run.

    config = DDPGConfig(env=FlapPendulumConfig(punishment="step"), seed=1)
    result = train(config, Path("runs/ddpg-step"))

Every finished episode is appended to the run's episodes.jsonl as it ends; the model is saved
every ``checkpoint_every_steps`` steps and at the end (see `flaplab.rl.run` for the layout). An
episode still running when the step budget is spent is not recorded (it has no total reward).
"""

from __future__ import annotations

import json
import pickle
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from ..errors import FlaplabError
from ..runs import atomic_write_bytes, atomic_write_json
from .ddpg import DDPGConfig, make_agent
from .env import FlapPendulumEnv
from .run import EPISODES, RESUME, SUMMARY, RunWriter, config_from_json, read_config, read_episodes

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
    """Writes each finished episode and the checkpoints (the model, and the resume point);
    drives the progress bar."""

    def __init__(
        self, run: RunWriter, config: DDPGConfig, progress: bool, start_step: int = 0
    ) -> None:
        super().__init__()
        self.run = run
        self.config = config
        self.t0 = time.perf_counter()
        self.best = -np.inf
        self.bar = None
        self._resume_saved_at = start_step
        self.held_noise = None  # set by resume(): the noise whose reset learn() must skip
        if progress:
            self.bar = tqdm(
                total=config.total_steps,
                initial=start_step,
                unit="step",
                mininterval=1.0,
                desc=config.run_name,
                dynamic_ncols=True,
            )

    def _on_training_start(self) -> None:
        # learn() has set itself up (and "reset" the held noise): the noise resets again from
        # here on at episode ends, as in the uninterrupted run
        if self.held_noise is not None:
            del self.held_noise.reset
            self.held_noise = None

    def _on_rollout_start(self) -> None:
        # between two steps, after the last one's training: the agent's whole state is at rest
        n = int(self.num_timesteps)
        if n and n % self.config.checkpoint_every_steps == 0 and n != self._resume_saved_at:
            save_resume_point(self.run.dir, self.model, n, self.run.episodes_written)
            self._resume_saved_at = n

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
    return _learn(agent, run, config, recorder, steps=0)


def _learn(agent, run: RunWriter, config: DDPGConfig, recorder, steps: int) -> TrainResult:
    """Learn from step `steps` to config.total_steps; whatever ends it, the model, the run's
    files and its summary are written."""
    status = "interrupted"
    t0 = time.perf_counter()
    try:
        agent.learn(
            total_timesteps=config.total_steps - steps,
            callback=recorder,
            log_interval=10**9,
            reset_num_timesteps=steps == 0,
        )
        status = "completed"
    finally:
        wall_s = time.perf_counter() - t0
        recorder.close()
        agent.save(run.dir / "model.zip")
        run.close()
        _write_summary(run, config, agent.num_timesteps, wall_s, status)
    return TrainResult(run.dir, int(agent.num_timesteps), run.episodes_written, wall_s, status)


def save_resume_point(run_dir: Path, agent, steps: int, episodes: int) -> None:
    """RESUME (atomic): everything the run needs to continue exactly -- the agent (policy,
    target networks, optimisers, replay buffer, Ornstein-Uhlenbeck noise state, the environment
    with its episode in progress and its generators, step and episode counters) and the python,
    numpy and torch generators -- after `steps` steps and `episodes` recorded episodes."""
    logger = agent._logger
    agent._logger = None  # file handles: not part of the state
    try:
        blob = pickle.dumps(
            {
                "format": 1,
                "steps": int(steps),
                "episodes": int(episodes),
                "agent": agent,
                "rng": (random.getstate(), np.random.get_state(), th.get_rng_state()),
            },
            protocol=pickle.HIGHEST_PROTOCOL,
        )
    finally:
        agent._logger = logger
    atomic_write_bytes(Path(run_dir) / RESUME, blob)


def resume(run_dir: Path, *, progress: bool = False, say=print) -> TrainResult:
    """Continue a chapter 4 run from its last resume point (every checkpoint_every_steps steps)
    exactly as the uninterrupted run went on: the episodes recorded after that point are dropped
    and run again (with the same agent, noise and generators they come out the same). A run
    stopped before its first resume point starts again from step 0 in place."""
    from stable_baselines3.common.logger import configure  # noqa: PLC0415 (SB3 internals)

    run_dir = Path(run_dir)
    meta = read_config(run_dir)
    config = config_from_json(meta["config"])
    episodes, warning = read_episodes(run_dir)
    summary = run_dir / SUMMARY
    if summary.is_file() and json.loads(summary.read_text()).get("status") == "completed":
        say(f"{run_dir}: complete ({len(episodes)} episodes, {config.total_steps} steps)")
        return TrainResult(run_dir, config.total_steps, len(episodes), 0.0, "completed")
    point = run_dir / RESUME
    if point.is_file():
        try:
            with open(point, "rb") as f:
                state = pickle.load(f)
            agent, steps, keep = state["agent"], int(state["steps"]), int(state["episodes"])
        except Exception as exc:
            raise FlaplabError(
                f"{point} is unreadable ({type(exc).__name__}): the run directory is corrupt"
            ) from None
        if keep > len(episodes):
            raise FlaplabError(
                f"{point} covers {keep} episodes but {run_dir / EPISODES} holds {len(episodes)}: "
                "the run directory is corrupt"
            )
        r, n, t = state["rng"]
        random.setstate(r)
        np.random.set_state(n)
        th.set_rng_state(t)
        th.set_num_threads(config.torch_threads)
        agent.set_logger(configure(None, [""]))
    else:
        agent, steps, keep = None, 0, 0
    if warning:
        say(warning)
    run = RunWriter.reopen(run_dir, keep)
    say(
        f"{run_dir}: resuming at step {steps} of {config.total_steps} (episode {keep}; "
        f"{len(episodes) - keep} episodes after that point run again)"
    )
    if agent is None:
        agent = make_agent(config, FlapPendulumEnv(config.env))
    recorder = _Recorder(run, config, progress, start_step=steps)
    if steps and agent.action_noise is not None:
        # SB3's learn() resets the action noise when it starts; the run's Ornstein-Uhlenbeck
        # process is mid-episode, so that one reset is skipped (see _Recorder._on_training_start)
        agent.action_noise.reset = lambda: None
        recorder.held_noise = agent.action_noise
    return _learn(agent, run, config, recorder, steps=steps)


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
