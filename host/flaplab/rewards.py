"""Rewards and the out-of-bounds punishment of the report's chapter 5.3 (higher is better).

  SquareWave   eq. 5.8: -integral of |S(t) - P(t)|^2 over one or two periods of the square wave,
               no rig; P is the q1 trajectory of the action (fixed or free frequency). The
               integral is exact (closed form), not sampled. The truncated Fourier series of the
               square wave is the exact optimum at the square wave's frequency;
               `optimum_reward(harmonics)` is its reward.
  Energy       5.3.2: -reward_scalar * integral of |i| dt over the recorded period(s) [A * s],
               from the rig's exact episode integrals of |u|.
  Ratio        eq. 5.9: reward_scalar * integral(i dt) / integral(i^2 dt) [1/A].
  Punishment   5.3.2: an out-of-bounds action is never sent to a rig; its reward is
               -(constant + scalar * degrees out of bounds). A faulted episode scores -constant
               (the report's flat punishment) unless the experiment asks for the graded fault
               score, a documented deviation (Punishment.fault_grading = "graded").

Each reward is a frozen dataclass (its settings) with `kind` naming it in configs. Rig rewards
take an `Integrals` (from flaplab.session's Episode); the shape reward takes the Trajectory.

Effort unit (the report's u has "no known unit"; its reward scalars and punishments only make sense
at some scale): the rig rewards convert the Mechaduino effort u [VREF counts] to coil current
i = u * amps_per_count with the driver's 8.6 mA per count (MECHADUINO.md; the stock limit of 115
counts is about 1 A). At that scale the report's numbers fit together: a valid energy-experiment
motion scores a few units (x reward scalar 5 on the SIL), far above the minimum punishment of 70,
so the punishment's constant keeps the out-of-bounds border from becoming an optimum (5.3.2); the
ratio reward lands in the report's "between -1 and 1" range with its scalar of 3.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .action import Trajectory
from .errors import FlaplabError
from .protocol import AMPS_PER_COUNT  # coil current per effort count (the protocol's [units])


@dataclass(frozen=True)
class Integrals:
    """Exact integrals of the q1 effort u over an episode's recorded ticks (from EPISODE_RESULT).

    abs_u: integral |u| dt [counts*s]; u: integral u dt [counts*s]; u2: integral u^2 dt
    [counts^2*s]; duration_s: recorded time (sample_count / loop rate).
    """

    abs_u: float
    u: float
    u2: float
    duration_s: float


# ------------------------------------------------------------------------------------------------
# Square wave (eq. 5.8)


def _int_cos(k: np.ndarray, w: float, t0: float, t1: float) -> np.ndarray:
    """integral_{t0}^{t1} cos(k w t) dt for integer k (any sign, 0 included)."""
    k = np.asarray(k, dtype=np.float64)
    kw = k * w
    safe = np.where(kw == 0.0, 1.0, kw)
    return np.where(kw == 0.0, t1 - t0, (np.sin(kw * t1) - np.sin(kw * t0)) / safe)


def _int_sin(k: np.ndarray, w: float, t0: float, t1: float) -> np.ndarray:
    """integral_{t0}^{t1} sin(k w t) dt for integer k (any sign, 0 included)."""
    k = np.asarray(k, dtype=np.float64)
    kw = k * w
    safe = np.where(kw == 0.0, 1.0, kw)
    return np.where(kw == 0.0, 0.0, (np.cos(kw * t0) - np.cos(kw * t1)) / safe)


def _ab(coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a_n, b_n) for n = 0..m with b_0 = 0."""
    c = np.asarray(coeffs, dtype=np.float64)
    m = (len(c) - 1) // 2
    a = np.concatenate([[c[0]], c[1::2][:m]])
    b = np.concatenate([[0.0], c[2::2][:m]])
    return a, b


def integral_p(coeffs, w: float, t0: float, t1: float) -> float:
    """Exact integral of P(t) = sum a_n cos(n w t) + b_n sin(n w t) over [t0, t1]."""
    a, b = _ab(coeffs)
    n = np.arange(len(a))
    return float(a @ _int_cos(n, w, t0, t1) + b @ _int_sin(n, w, t0, t1))


def integral_p2(coeffs, w: float, t0: float, t1: float) -> float:
    """Exact integral of P(t)^2 over [t0, t1] by product-to-sum identities."""
    a, b = _ab(coeffs)
    n = np.arange(len(a))
    N, M = np.meshgrid(n, n, indexing="ij")
    c_diff, c_sum = _int_cos(N - M, w, t0, t1), _int_cos(N + M, w, t0, t1)
    s_diff, s_sum = _int_sin(N - M, w, t0, t1), _int_sin(N + M, w, t0, t1)
    aa = np.outer(a, a) * 0.5 * (c_diff + c_sum)
    bb = np.outer(b, b) * 0.5 * (c_diff - c_sum)
    ab = np.outer(a, b) * (
        s_sum - s_diff
    )  # 2 * a_n b_m * cos(n) sin(m) = a_n b_m (sin(n+m) - sin(n-m))
    return float(aa.sum() + bb.sum() + ab.sum())


@dataclass(frozen=True)
class SquareWave:
    """Eq. 5.8. S(t) = +A on [0, T/2), -A on [T/2, T), periodic (the report's odd square wave,
    figure 5.4). The integral runs over [0, T] (periods = 1) or [-T, T] (periods = 2, the
    report's fix for a free frequency, figure 5.8). Units: amplitude in degrees (the tables'
    unit), the integrand in rad^2, so the reward is in rad^2 * s."""

    kind: ClassVar[str] = "square_wave"
    amplitude_deg: float = 60.0
    period_s: float = 2.0 * math.pi
    periods: int = 1
    reward_scalar: float = 1.0

    def __post_init__(self):
        if self.periods not in (1, 2):
            raise FlaplabError(f"the square-wave reward covers 1 or 2 periods, got {self.periods}")
        if not (self.amplitude_deg > 0 and self.period_s > 0):
            raise FlaplabError("square-wave amplitude and period must be > 0")

    @property
    def window_s(self) -> tuple[float, float]:
        return (0.0, self.period_s) if self.periods == 1 else (-self.period_s, self.period_s)

    def square(self, t_s) -> np.ndarray:
        """S(t) in radians."""
        t = np.asarray(t_s, dtype=np.float64)
        phase = np.mod(t, self.period_s)
        return np.where(phase < self.period_s / 2.0, 1.0, -1.0) * math.radians(self.amplitude_deg)

    def error_energy(self, traj: Trajectory) -> float:
        """integral over the window of |S(t) - P(t)|^2 dt, exact, P = the q1 axis [rad^2 s]."""
        c = traj.q1_coeffs_rad
        w = 2.0 * math.pi * traj.frequency_hz
        A = math.radians(self.amplitude_deg)
        t0, t1 = self.window_s
        half = self.period_s / 2.0
        edges = np.arange(t0, t1 + half / 2.0, half)
        cross = 0.0
        for lo, hi in zip(edges[:-1], edges[1:], strict=False):
            sign = 1.0 if math.floor(round(lo / half)) % 2 == 0 else -1.0
            cross += sign * A * integral_p(c, w, lo, hi)
        s2 = A * A * (t1 - t0)
        return max(s2 - 2.0 * cross + integral_p2(c, w, t0, t1), 0.0)

    def reward(self, traj: Trajectory) -> float:
        return -self.reward_scalar * self.error_energy(traj)

    def series_coeffs_rad(self, harmonics: int) -> np.ndarray:
        """The square wave's Fourier series truncated at `harmonics`: b_n = 4A/(n pi), odd n."""
        A = math.radians(self.amplitude_deg)
        c = np.zeros(1 + 2 * harmonics)
        for n in range(1, harmonics + 1, 2):
            c[2 * n] = 4.0 * A / (n * math.pi)
        return c

    def optimum_reward(self, harmonics: int) -> float:
        """Reward of the truncated series at the square wave's own frequency: the exact optimum
        of the fixed-frequency experiment (orthogonality: any other coefficients add error
        energy). With a free frequency another frequency fits the finite window better (over one
        period by far, over two periods slightly), so there it is a reference value, not a bound."""
        A = math.radians(self.amplitude_deg)
        L = self.window_s[1] - self.window_s[0]
        kept = sum((4.0 * A / (n * math.pi)) ** 2 for n in range(1, harmonics + 1, 2))
        return -self.reward_scalar * max(A * A * L - L / 2.0 * kept, 0.0)


# ------------------------------------------------------------------------------------------------
# Rig rewards


@dataclass(frozen=True)
class Energy:
    """5.3.2: minus the energy estimate of the recorded period, integral |i| dt [A s], times the
    reward scalar (i = u * amps_per_count)."""

    kind: ClassVar[str] = "energy"
    reward_scalar: float = 1.0
    amps_per_count: float = AMPS_PER_COUNT

    def reward(self, integrals: Integrals) -> float:
        return -self.reward_scalar * self.amps_per_count * integrals.abs_u


@dataclass(frozen=True)
class Ratio:
    """Eq. 5.9: reward_scalar * integral(i dt) / integral(i^2 dt) [1/A], i = u * amps_per_count.

    The ratio is undefined when u is identically zero; when integral(u^2 dt) <= `min_u2_counts`
    [counts^2 s] the reward is 0 (no effort, no heuristic: a neutral value rather than a division
    blow-up). The ratio is scale-degenerate: u -> c u divides it by c, so small-effort motions
    score high."""

    kind: ClassVar[str] = "ratio"
    reward_scalar: float = 3.0
    amps_per_count: float = AMPS_PER_COUNT
    min_u2_counts: float = 1e-6

    def reward(self, integrals: Integrals) -> float:
        if integrals.u2 <= self.min_u2_counts:
            return 0.0
        return self.reward_scalar * integrals.u / (self.amps_per_count * integrals.u2)


#: How a faulted episode is scored (Punishment.fault_grading).
FAULT_GRADINGS = ("flat", "graded")


@dataclass(frozen=True)
class Punishment:
    """5.3.2: reward of an out-of-bounds action = -(constant + scalar * degrees out of bounds).

    A faulted episode (a limit or the watchdog ended it on the rig; experiments with
    on_fault="punish") scores by `fault_grading`:
      "flat"    (the report's way, the default): -constant, whatever happened -- a plateau that
                hides from every method how close a motion came to working;
      "graded"  (a DEVIATION from the report, issue 13; an experiment must ask for it):
                -(constant * (1 - progress / 2) + scalar_per_deg * degrees past the limit), with
                progress in [0, 1] the fraction of the recorded period(s) run before the fault
                and degrees past = how far the tracking error or |q1| went beyond its limit. A
                fault at the very end scores half the constant, one at the start the whole, and
                going far past a limit costs as much as being that far out of bounds.
    """

    constant: float = 70.0
    scalar_per_deg: float = 4.0
    fault_grading: str = "flat"

    def __post_init__(self):
        if self.fault_grading not in FAULT_GRADINGS:
            raise FlaplabError(
                f"fault_grading must be one of {FAULT_GRADINGS}, got {self.fault_grading!r}"
            )

    def reward(self, degrees_out: float) -> float:
        if degrees_out < 0 or not math.isfinite(degrees_out):
            raise FlaplabError(f"degrees out of bounds must be finite and >= 0, got {degrees_out}")
        return -(self.constant + self.scalar_per_deg * degrees_out)

    def fault_reward(self, progress: float, degrees_past: float) -> float:
        """The reward of a faulted episode (see the class docstring)."""
        if self.fault_grading == "flat":
            return self.reward(0.0)
        if not (math.isfinite(progress) and math.isfinite(degrees_past) and degrees_past >= 0):
            raise FlaplabError(f"fault progress {progress!r} / degrees past {degrees_past!r}")
        p = min(max(progress, 0.0), 1.0)
        return -(self.constant * (1.0 - 0.5 * p) + self.scalar_per_deg * degrees_past)


RIG_REWARDS = {Energy.kind: Energy, Ratio.kind: Ratio}
SHAPE_REWARDS = {SquareWave.kind: SquareWave}
