"""`flaplab/FlapPendulum-v0`: the chapter 4 pendulum as a Gymnasium environment."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from flaplab_sim.pendulum import PendulumParams, advance_zoh

from .reward import EpisodeScorer

GuidingPunishment = Literal["end", "step"]  # the guiding punishment design (report 4.3)
PUNISHMENTS: tuple[str, ...] = ("end", "step")


@dataclass(frozen=True)
class FlapPendulumConfig:
    """Every setting of the environment (defaults: report section 4.3 and table 4.1)."""

    punishment: GuidingPunishment = "end"
    pendulum: PendulumParams = field(default_factory=PendulumParams)
    control_hz: float = 50.0
    substeps: int = 20  # RK4 steps per control period: 1 ms at 50 Hz
    episode_min_s: float = 1.0
    episode_max_s: float = 10.0
    amplitude_threshold_rad: float = 0.1
    out_of_bounds_rad: float = math.pi  # half a rotation from the equilibrium
    out_of_bounds_reward: float = -10.0
    step_punishment_per_rad: float = 0.01
    energy_floor_j: float = 1e-3

    def __post_init__(self) -> None:
        if self.punishment not in PUNISHMENTS:
            raise ValueError(f"punishment must be one of {PUNISHMENTS}, got {self.punishment!r}")
        if isinstance(self.pendulum, dict):  # from config.json
            object.__setattr__(self, "pendulum", PendulumParams(**self.pendulum))
        positive = (
            "control_hz",
            "episode_min_s",
            "episode_max_s",
            "amplitude_threshold_rad",
            "out_of_bounds_rad",
            "energy_floor_j",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"FlapPendulumConfig.{name} must be finite and > 0, got {value!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(
                f"FlapPendulumConfig.substeps must be an int >= 1, got {self.substeps!r}"
            )
        if self.episode_steps_min > self.episode_steps_max or self.episode_steps_min < 1:
            raise ValueError(
                f"episode length {self.episode_min_s}-{self.episode_max_s} s is not a range of at "
                f"least one {1 / self.control_hz} s step"
            )
        for name in ("out_of_bounds_reward", "step_punishment_per_rad"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"FlapPendulumConfig.{name} must be finite")

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_hz

    @property
    def episode_steps_min(self) -> int:
        return round(self.episode_min_s * self.control_hz)

    @property
    def episode_steps_max(self) -> int:
        return round(self.episode_max_s * self.control_hz)


def observation_bound(config: FlapPendulumConfig) -> np.ndarray:
    """Bounds on |q| and |q'| that no episode can exceed: from rest, with the largest possible
    acceleration held for the longest episode, plus a 1 % margin."""
    p = config.pendulum
    accel = (p.torque_limit_nm + p.mass_kg * p.gravity_m_s2 * p.arm_m) / p.inertia_kg_m2
    t = config.episode_steps_max * config.period_s
    return (1.01 * np.array([0.5 * accel * t * t, accel * t])).astype(np.float32)


class FlapPendulumEnv(gym.Env[np.ndarray, np.ndarray]):
    """The 1-DoF pendulum of the report's chapter 4, controlled by torque at 50 Hz, rewarded for
    efficient flaps (``flaplab/FlapPendulum-v0``; registered on ``import flaplab.rl``).

    ``gymnasium.make("flaplab/FlapPendulum-v0", punishment="step")`` or
    ``FlapPendulumEnv(FlapPendulumConfig(...))``; every setting is in `FlapPendulumConfig`.

    Dynamics
        `flaplab_sim.pendulum`: point mass 1 kg on a 1 m massless arm, no friction, g = 9.80665
        m/s^2, ``q = 0`` the stable equilibrium (hanging), angle not wrapped. Each step holds the
        torque for 1/50 s and integrates it with 20 RK4 substeps of 1 ms (``substeps``).
    Observation
        ``Box(-b, b, (2,), float32)``: ``[q, q']`` — the angle in rad from the equilibrium
        (unwrapped: a full turn reads 2*pi) and the angular velocity in rad/s. The bounds are what
        the model can reach in the longest episode (`observation_bound`: |q''| <= (20 N·m + m g l)
        / (m l^2) = 29.8 rad/s^2 for 10 s gives b = [1490 rad, 298 rad/s], plus 1 %).
    Action
        ``Box(-20, 20, (1,), float32)``: the motor torque in N·m. Values outside the bounds are
        saturated at the 20 N·m motor limit; a non-finite action raises ValueError and changes
        nothing.
    Start
        At rest in the equilibrium, ``q = q' = 0`` (table 4.1: initial q1 = 0). The episode length
        is drawn at reset, uniformly from 50 to 500 steps (1 to 10 s), from the env's seeded
        ``np_random``.
    Reward (per step; `flaplab.rl.reward` holds the one implementation)
        * Flap reward. A flap is the motion between two consecutive *positive crossings* of the
          equilibrium (``q`` going from < 0 to >= 0; crossing instants interpolated within a 1 ms
          substep): one full period. The first crossing of an episode only opens the first flap.
          A flap *counts* if its amplitude, measured from the equilibrium on both sides,
          ``min(max q, -min q)``, is at least 0.1 rad. In the step where a counting flap
          completes, the reward includes its ratio
              H / max(E, 1e-3 J),   H = integral of sign(q')|q'|^3 dt,  E = integral of max(0, q'
                                    tau) dt
          over that flap (the floor keeps a flap with no input energy finite). Otherwise 0.
        * Out of bounds: -10 for every step that ends with ``|q| > pi``.
        * Guiding punishment, ``punishment`` = ``"end"`` or ``"step"``, thresholds +0.1 and -0.1
        rad:
          ``end`` — at the last step of an episode in which no flap counted,
          ``-(max(0, 0.1 - max q) + max(0, 0.1 + min q))`` (max/min over the episode);
          ``step`` — at every step, ``-0.01 * (distance of the current q to each threshold the
          episode has not yet reached)``.
    Termination and truncation
        Never terminated (the pendulum has no terminal state; out of bounds is punished, not
        ended). Truncated at the drawn episode length. Calling step after that without reset
        raises RuntimeError.
    Info
        Every step: ``torque_nm`` (applied), ``flap_reward``, ``flaps`` (counting flaps completed
        this step), ``out_of_bounds``, ``guiding``. The last step adds ``flap_episode`` with the
        episode's ``reward``, ``length``, ``flaps``, ``flaps_completed``, ``out_of_bounds_steps``,
        ``guiding``, ``flap_reward``, ``q_max_rad``, ``q_min_rad``, ``punishment``.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        config: FlapPendulumConfig | None = None,
        *,
        punishment: GuidingPunishment | None = None,
        render_mode: str | None = None,
    ) -> None:
        config = config or FlapPendulumConfig()
        if punishment is not None:
            config = dataclasses.replace(config, punishment=punishment)
        if render_mode is not None:
            raise ValueError(f"FlapPendulumEnv does not render (render_mode={render_mode!r})")
        self.config = config
        self.render_mode = None
        limit = np.float32(config.pendulum.torque_limit_nm)
        self.action_space = spaces.Box(-limit, limit, shape=(1,), dtype=np.float32)
        bound = observation_bound(config)
        self.observation_space = spaces.Box(-bound, bound, shape=(2,), dtype=np.float32)
        self._model_args = (*config.pendulum.args, float(config.pendulum.torque_limit_nm))
        self._q_buf = np.empty(config.substeps + 1)
        self._qd_buf = np.empty(config.substeps + 1)
        self._scorer = EpisodeScorer(config)
        self._q = 0.0
        self._qd = 0.0
        self._steps = 0
        self._episode_steps = 0
        self._done = True

    def _obs(self) -> np.ndarray:
        return np.array([self._q, self._qd], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        c = self.config
        self._episode_steps = int(
            self.np_random.integers(c.episode_steps_min, c.episode_steps_max + 1)
        )
        self._q = 0.0
        self._qd = 0.0
        self._steps = 0
        self._done = False
        self._scorer.reset(0.0, 0.0)
        return self._obs(), {"episode_steps": self._episode_steps}

    def step(self, action):
        if self._done:
            raise RuntimeError("FlapPendulumEnv.step called after the episode ended; call reset()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (1,):
            raise ValueError(f"action must hold one torque (N·m), got shape {np.shape(action)}")
        if not math.isfinite(a[0]):
            raise ValueError(f"action must be finite, got {a[0]}")
        c = self.config
        tau = advance_zoh(
            self._q,
            self._qd,
            a[0],
            c.period_s,
            c.substeps,
            *self._model_args,
            self._q_buf,
            self._qd_buf,
        )
        self._steps += 1
        truncated = self._steps >= self._episode_steps
        r = self._scorer.score_step(
            self._q_buf[1:], self._qd_buf[1:], tau, c.period_s / c.substeps, last=truncated
        )
        self._q = float(self._q_buf[-1])
        self._qd = float(self._qd_buf[-1])
        info: dict[str, Any] = {
            "torque_nm": float(tau),
            "flap_reward": r.flap_reward,
            "flaps": r.flaps,
            "out_of_bounds": r.out_of_bounds,
            "guiding": r.guiding,
        }
        if truncated:
            self._done = True
            info["flap_episode"] = self._scorer.summary()
        return self._obs(), float(r.total), False, truncated, info
