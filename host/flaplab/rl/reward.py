"""The chapter 4 reward: flap detection, the heuristic-over-energy ratio, and the punishments.

One implementation, used by `flaplab.rl.env.FlapPendulumEnv` and by anything that scores a
recorded or hand-built pendulum trajectory. The definitions (the environment's docstring repeats
them as its spec):

Flap
    A *positive crossing* is the instant the angle passes the equilibrium going up: ``q < 0``
    before, ``q >= 0`` after. A flap is the motion between two consecutive positive crossings, one
    full period (a positive and a negative half-swing). The first positive crossing of an episode
    only opens the first flap. The crossing instant is located inside its sample interval by linear
    interpolation of ``q`` and the interval's integrals are split there, so flap integrals do not
    depend on how finely the trajectory is sampled beyond the integration accuracy.
Amplitude
    Measured from the equilibrium on both sides: a flap's amplitude is
    ``min(max q, -min q)`` over the flap, so a flap *counts* only if it reached both
    ``+threshold`` and ``-threshold`` (0.1 rad in table 4.1).
Flap reward
    For a counting flap, H / max(E, energy_floor_j) where over the flap
        H = integral of sign(q') * |q'|^3 dt   (= integral of q'^3 dt; rad^3/s^2)
        E = integral of max(0, q' * tau) dt    (input energy, J; no recuperation)
    The heuristic keeps the sign of the velocity (report 4.3.1: it rewards a fast positive stroke
    and a slow negative one, and the report notes that negative numerators occur); the literal
    product sign(q')*q'^3 would equal |q'|^3 and could never be negative, which contradicts both.
    Zero energy: the denominator is floored at ``energy_floor_j`` (default 1e-3 J, about 2 % of
    the potential energy of a 0.1 rad swing), so a flap made with (almost) no input energy gets a
    finite reward of at most |H| / energy_floor_j instead of a division by zero.
    Flaps that do not count give 0 and their integrals are discarded.
Out of bounds
    ``out_of_bounds_reward`` (-10) for every step that ends more than half a rotation from the
    equilibrium, ``|q| > pi`` (the angle is not wrapped).
Guiding punishments (report 4.3.2), two thresholds +threshold and -threshold:
    ``end``  at the last step of an episode in which no flap counted:
             -(max(0, threshold - max q) + max(0, threshold + min q)), max/min over the episode —
             the distance by which the swing missed each threshold.
    ``step`` at every step, for each threshold not yet reached in the episode (reached = the
             episode's max q >= threshold, resp. min q <= -threshold, including this step):
             -gain * (current distance of q to that threshold), gain = 0.01 per rad.

Samples are fed as the states at the ends of consecutive intervals of length ``dt_s`` with the
torque over each interval; integrals use the trapezoidal rule on the interval's end points.

`EpisodeScorer` turns one control step's substep samples into that step's reward (flap reward +
out of bounds + guiding punishment); the environment calls it, and so can a test or a script on a
hand-built or recorded trajectory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

# Layout of the tracker's state vector (float64), kept in one array so compiled code can own it.
PREV_Q = 0
PREV_QD = 1
FLAP_OPEN = 2
FLAP_H = 3
FLAP_E = 4
FLAP_QMAX = 5
FLAP_QMIN = 6
EP_QMAX = 7
EP_QMIN = 8
FLAPS_COUNTED = 9
FLAPS_COMPLETED = 10
STATE_SIZE = 11


@njit(cache=True)
def _heuristic(qd):
    return qd * qd * qd  # sign(qd) * |qd|^3


@njit(cache=True)
def _power(qd, tau):
    p = qd * tau
    return p if p > 0.0 else 0.0


@njit(cache=True)
def track_flaps(state, q, qd, tau, dt_s, threshold_rad, energy_floor_j):
    """Feed samples ``q[i], qd[i]`` reached after intervals of ``dt_s`` with torque ``tau[i]``.

    Updates ``state`` in place. Returns (sum of the rewards of flaps that counted, how many
    counted, how many flaps completed in all).
    """
    reward = 0.0
    counted = 0
    completed = 0
    q0 = state[PREV_Q]
    v0 = state[PREV_QD]
    for i in range(q.shape[0]):
        q1 = q[i]
        v1 = qd[i]
        t = tau[i]
        h0 = _heuristic(v0)
        h1 = _heuristic(v1)
        p0 = _power(v0, t)
        p1 = _power(v1, t)
        if q0 < 0.0 and q1 >= 0.0:
            f = q0 / (q0 - q1)  # fraction of the interval before the crossing, in (0, 1]
            vc = v0 + f * (v1 - v0)
            hc = _heuristic(vc)
            pc = _power(vc, t)
            if state[FLAP_OPEN] != 0.0:
                big_h = state[FLAP_H] + 0.5 * f * dt_s * (h0 + hc)
                big_e = state[FLAP_E] + 0.5 * f * dt_s * (p0 + pc)
                completed += 1
                state[FLAPS_COMPLETED] += 1.0
                amplitude = min(state[FLAP_QMAX], -state[FLAP_QMIN])
                if amplitude >= threshold_rad:
                    reward += big_h / max(big_e, energy_floor_j)
                    counted += 1
                    state[FLAPS_COUNTED] += 1.0
            state[FLAP_OPEN] = 1.0
            state[FLAP_H] = 0.5 * (1.0 - f) * dt_s * (hc + h1)
            state[FLAP_E] = 0.5 * (1.0 - f) * dt_s * (pc + p1)
            state[FLAP_QMAX] = q1
            state[FLAP_QMIN] = 0.0
        elif state[FLAP_OPEN] != 0.0:
            state[FLAP_H] += 0.5 * dt_s * (h0 + h1)
            state[FLAP_E] += 0.5 * dt_s * (p0 + p1)
            if q1 > state[FLAP_QMAX]:
                state[FLAP_QMAX] = q1
            if q1 < state[FLAP_QMIN]:
                state[FLAP_QMIN] = q1
        if q1 > state[EP_QMAX]:
            state[EP_QMAX] = q1
        if q1 < state[EP_QMIN]:
            state[EP_QMIN] = q1
        q0 = q1
        v0 = v1
    state[PREV_Q] = q0
    state[PREV_QD] = v0
    return reward, counted, completed


def step_punishment(
    q_rad: float,
    episode_max_rad: float,
    episode_min_rad: float,
    threshold_rad: float,
    gain_per_rad: float,
) -> float:
    """The ``step`` guiding punishment for the current angle (<= 0)."""
    distance = 0.0
    if episode_max_rad < threshold_rad:
        distance += threshold_rad - q_rad
    if episode_min_rad > -threshold_rad:
        distance += q_rad + threshold_rad
    return -gain_per_rad * distance


def end_punishment(
    episode_max_rad: float, episode_min_rad: float, threshold_rad: float, flaps_counted: int
) -> float:
    """The ``end`` guiding punishment, given once at the last step of an episode (<= 0)."""
    if flaps_counted > 0:
        return 0.0
    return -(max(0.0, threshold_rad - episode_max_rad) + max(0.0, threshold_rad + episode_min_rad))


@dataclass(frozen=True)
class FlapStep:
    """What feeding one stretch of samples produced."""

    reward: float  # sum of the rewards of the flaps that counted
    counted: int  # flaps that completed with amplitude >= threshold
    completed: int  # all flaps that completed


class FlapTracker:
    """Flap detection and the flap reward over a trajectory fed piece by piece.

    >>> tracker = FlapTracker(threshold_rad=0.1, energy_floor_j=1e-3)
    >>> tracker.feed(q, qd, tau, dt_s)        # any chunking gives the same result
    """

    def __init__(
        self,
        threshold_rad: float = 0.1,
        energy_floor_j: float = 1e-3,
        q0_rad: float = 0.0,
        qd0_rad_s: float = 0.0,
    ) -> None:
        if not (math.isfinite(threshold_rad) and threshold_rad > 0):
            raise ValueError(f"threshold_rad must be finite and > 0, got {threshold_rad}")
        if not (math.isfinite(energy_floor_j) and energy_floor_j > 0):
            raise ValueError(f"energy_floor_j must be finite and > 0, got {energy_floor_j}")
        self.threshold_rad = float(threshold_rad)
        self.energy_floor_j = float(energy_floor_j)
        self.state = np.zeros(STATE_SIZE)
        self.reset(q0_rad, qd0_rad_s)

    def reset(self, q0_rad: float = 0.0, qd0_rad_s: float = 0.0) -> None:
        self.state[:] = 0.0
        self.state[PREV_Q] = q0_rad
        self.state[PREV_QD] = qd0_rad_s
        self.state[EP_QMAX] = q0_rad
        self.state[EP_QMIN] = q0_rad

    def feed(self, q_rad, qd_rad_s, tau_nm, dt_s: float) -> FlapStep:
        """Samples after consecutive intervals of dt_s; tau_nm is the torque over each interval
        (a scalar for all of them, or one value per sample)."""
        q = np.ascontiguousarray(q_rad, dtype=np.float64).reshape(-1)
        qd = np.ascontiguousarray(qd_rad_s, dtype=np.float64).reshape(-1)
        tau = np.broadcast_to(np.asarray(tau_nm, dtype=np.float64), q.shape).copy()
        if qd.shape != q.shape:
            raise ValueError(f"q and qd must have the same length, got {q.shape} and {qd.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd)) and np.all(np.isfinite(tau))):
            raise ValueError("trajectory samples must be finite")
        reward, counted, completed = track_flaps(
            self.state, q, qd, tau, float(dt_s), self.threshold_rad, self.energy_floor_j
        )
        return FlapStep(float(reward), int(counted), int(completed))

    @property
    def episode_max_rad(self) -> float:
        return float(self.state[EP_QMAX])

    @property
    def episode_min_rad(self) -> float:
        return float(self.state[EP_QMIN])

    @property
    def flaps_counted(self) -> int:
        return int(self.state[FLAPS_COUNTED])

    @property
    def flaps_completed(self) -> int:
        return int(self.state[FLAPS_COMPLETED])


@dataclass(frozen=True)
class StepReward:
    """The reward of one control step and its parts: total = flap_reward + out_of_bounds +
    guiding."""

    total: float
    flap_reward: float
    flaps: int  # flaps that counted, completed in this step
    out_of_bounds: bool
    guiding: float


class EpisodeScorer:
    """The per-step reward of an episode, from the substep samples of each step.

    ``config`` is any object with the fields of `flaplab.rl.env.FlapPendulumConfig` that concern
    the reward: punishment, amplitude_threshold_rad, energy_floor_j, out_of_bounds_rad,
    out_of_bounds_reward, step_punishment_per_rad.
    """

    def __init__(self, config) -> None:
        self.punishment = config.punishment
        if self.punishment not in ("end", "step"):
            raise ValueError(f"punishment must be 'end' or 'step', got {self.punishment!r}")
        self.threshold_rad = float(config.amplitude_threshold_rad)
        self.out_of_bounds_rad = float(config.out_of_bounds_rad)
        self.out_of_bounds_reward = float(config.out_of_bounds_reward)
        self.step_punishment_per_rad = float(config.step_punishment_per_rad)
        self.tracker = FlapTracker(self.threshold_rad, float(config.energy_floor_j))
        self.reset()

    def reset(self, q0_rad: float = 0.0, qd0_rad_s: float = 0.0) -> None:
        self.tracker.reset(q0_rad, qd0_rad_s)
        self.steps = 0
        self.total = 0.0
        self.guiding_total = 0.0
        self.flap_reward_total = 0.0
        self.out_of_bounds_steps = 0

    def score_step(self, q_rad, qd_rad_s, tau_nm, dt_s: float, last: bool) -> StepReward:
        """Score one control step: ``q_rad``/``qd_rad_s`` are its substep samples after the step's
        start (the last one is the step's end state), ``tau_nm`` the torque over each substep (or
        one value), ``dt_s`` the substep length; ``last`` marks the episode's final step."""
        flap = self.tracker.feed(q_rad, qd_rad_s, tau_nm, dt_s)
        q_end = float(np.asarray(q_rad, dtype=float).reshape(-1)[-1])
        out_of_bounds = abs(q_end) > self.out_of_bounds_rad
        guiding = 0.0
        if self.punishment == "step":
            guiding = step_punishment(
                q_end,
                self.tracker.episode_max_rad,
                self.tracker.episode_min_rad,
                self.threshold_rad,
                self.step_punishment_per_rad,
            )
        elif last:
            guiding = end_punishment(
                self.tracker.episode_max_rad,
                self.tracker.episode_min_rad,
                self.threshold_rad,
                self.tracker.flaps_counted,
            )
        total = flap.reward + (self.out_of_bounds_reward if out_of_bounds else 0.0) + guiding
        self.steps += 1
        self.total += total
        self.guiding_total += guiding
        self.flap_reward_total += flap.reward
        self.out_of_bounds_steps += int(out_of_bounds)
        return StepReward(total, flap.reward, flap.counted, out_of_bounds, guiding)

    def summary(self) -> dict:
        """The episode so far: what episodes.jsonl records."""
        return {
            "reward": self.total,
            "length": self.steps,
            "flaps": self.tracker.flaps_counted,
            "flaps_completed": self.tracker.flaps_completed,
            "out_of_bounds_steps": self.out_of_bounds_steps,
            "guiding": self.guiding_total,
            "flap_reward": self.flap_reward_total,
            "q_max_rad": self.tracker.episode_max_rad,
            "q_min_rad": self.tracker.episode_min_rad,
            "punishment": self.punishment,
        }
