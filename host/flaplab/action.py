"""The Fourier action space of the report (eq. 5.4-5.5) and the whole-period limit check.

An action defines a whole periodic trajectory. Per axis j (q1 = flapping, q2 = wing pitch):

    q_j(t) = a_j0 + sum_{n=1..m_j} a_jn cos(2 pi n f t) + b_jn sin(2 pi n f t)

with one frequency f shared by both axes. The optimisers work on the normalised action
z in [-1, 1]^dim; this module maps z to coefficients (linearly: coefficient = z * limit, the
report's "tanh output layer times the maximum values" is the actor-critic's own business -- its
tanh lands in [-1, 1] and this module does the scaling), and decides whether the trajectory is
out of bounds with exactly the rule the firmware applies on LOAD_TRAJECTORY (SPEC §6.5).

Layout of z (eq. 5.5 order): [q1: a0?, a1, b1, ..., a_m, b_m] [q2: a0?, a1, b1, ...] [f?]
  - a DC term is in z only if its limit is > 0 (table 5.2 fixes q1's DC at 0: it is not a
    parameter, so no optimiser dimension is wasted on it);
  - f is in z only when the experiment gives frequency bounds (free frequency); it maps
    linearly: f = f_min + (z + 1) / 2 * (f_max - f_min).

Units: limits in degrees (as the report's tables), coefficients on the wire and in Trajectory in
radians, frequency in hertz.

Out of bounds (report 5.3.2, "the number of degrees that a trajectory is out of bounds"): the
decision is the firmware's own. `ActionSpace.check` asks the compiled firmware core
(flaplab.core_validator: validate.cpp's LOAD_TRAJECTORY rules in float32, the very code the device
runs) with the limits the device holds -- the float32 position limits SET_CONFIG sends and the
HELLO frequency range -- so the host never sends what the device would refuse and never
punishes what it would run. Rule 12's whole-period peak bound per axis,

    bound = max_k |q(theta_k)| + h^2/8 * sum_n n^2 sqrt(a_n^2 + b_n^2),  theta_k = 2 pi k / 512,

comes from the core too; degrees_out = sum over the axes whose bound exceeds the limit of
(bound - limit), in degrees (the punishment's measure). Trajectory rounds its coefficients to
float32 when it is made, so the host checks exactly the numbers the rig gets.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import numpy.typing as npt

from .core_validator import DeviceLimits, validate
from .errors import FlaplabError
from .protocol import COEFFS_PER_AXIS, MAX_HARMONICS, NackCode


def _f32(values) -> np.ndarray:
    """float64 array holding exactly the float32 values the wire will carry."""
    return np.asarray(values, dtype=np.float64).astype(np.float32).astype(np.float64)


@dataclass(frozen=True)
class Trajectory:
    """One periodic two-axis trajectory: what LOAD_TRAJECTORY carries.

    q1_coeffs_rad / q2_coeffs_rad: a0, a1, b1, ..., a_m, b_m (length 1 + 2m, m <= 8), radians,
    rounded to float32 on construction. frequency_hz: the shared fundamental frequency.
    """

    frequency_hz: float
    q1_coeffs_rad: np.ndarray
    q2_coeffs_rad: np.ndarray = field(default_factory=lambda: np.zeros(1))

    def __post_init__(self):
        for name in ("q1_coeffs_rad", "q2_coeffs_rad"):
            c = np.atleast_1d(_f32(getattr(self, name)))
            if c.ndim != 1 or len(c) % 2 != 1 or len(c) > COEFFS_PER_AXIS:
                raise FlaplabError(
                    f"{name} must hold a0 then (a_n, b_n) pairs, at most {COEFFS_PER_AXIS} values; "
                    f"got shape {c.shape}"
                )
            c.setflags(write=False)
            object.__setattr__(self, name, c)
        object.__setattr__(self, "frequency_hz", float(np.float32(self.frequency_hz)))

    @property
    def period_s(self) -> float:
        return 1.0 / self.frequency_hz

    def is_finite(self) -> bool:
        return bool(
            math.isfinite(self.frequency_hz)
            and np.all(np.isfinite(self.q1_coeffs_rad))
            and np.all(np.isfinite(self.q2_coeffs_rad))
        )

    def evaluate(self, t_s) -> np.ndarray:
        """q(t) in radians, shape (2, len(t)): row 0 is q1, row 1 is q2."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        return np.stack(
            [fourier_eval(c, 2.0 * math.pi * self.frequency_hz * t) for c in self.coeffs()]
        )

    def coeffs(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q1_coeffs_rad, self.q2_coeffs_rad

    def wire_coeffs(self) -> tuple[list[float], list[float]]:
        """Both axes padded with zeros to the wire's 17 coefficients (a0, a1, b1, ..., a8, b8)."""
        out = []
        for c in self.coeffs():
            padded = np.zeros(COEFFS_PER_AXIS)
            padded[: len(c)] = c
            out.append([float(v) for v in padded])
        return out[0], out[1]

    def to_dict(self) -> dict:
        return {
            "frequency_hz": self.frequency_hz,
            "q1_coeffs_rad": [float(v) for v in self.q1_coeffs_rad],
            "q2_coeffs_rad": [float(v) for v in self.q2_coeffs_rad],
        }

    @classmethod
    def from_dict(cls, d: dict) -> Trajectory:
        return cls(
            d["frequency_hz"], np.asarray(d["q1_coeffs_rad"]), np.asarray(d["q2_coeffs_rad"])
        )


def fourier_eval(coeffs: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """a0 + sum a_n cos(n phase) + b_n sin(n phase) at the given phases (radians)."""
    c = np.asarray(coeffs, dtype=np.float64)
    phase = np.asarray(phase, dtype=np.float64)
    out = np.full(phase.shape, c[0])
    for n in range(1, (len(c) - 1) // 2 + 1):
        out += c[2 * n - 1] * np.cos(n * phase) + c[2 * n] * np.sin(n * phase)
    return out


@dataclass(frozen=True)
class AxisSpec:
    """One axis of the action (eq. 5.5).

    harmonics: m_j, the number of harmonics (0..8).
    coeff_limit_deg: max_j, the bound on |a_n|, |b_n| for n >= 1.
    dc_limit_deg: the bound on |a_0|; 0 fixes a_0 = 0 (it is then not part of z).
    position_limit_deg: the whole-period bound on |q_j| (rule 12); None = not checked (the
        shape-only experiment has no rig to protect).
    """

    harmonics: int
    coeff_limit_deg: float
    dc_limit_deg: float = 0.0
    position_limit_deg: float | None = None

    def __post_init__(self):
        if not 0 <= self.harmonics <= MAX_HARMONICS:
            raise FlaplabError(f"harmonics must be 0..{MAX_HARMONICS}, got {self.harmonics}")
        if self.coeff_limit_deg < 0 or self.dc_limit_deg < 0:
            raise FlaplabError("coefficient limits must be >= 0 degrees")
        if self.position_limit_deg is not None and self.position_limit_deg <= 0:
            raise FlaplabError("a position limit must be > 0 degrees")

    @property
    def has_dc(self) -> bool:
        return self.dc_limit_deg > 0

    @property
    def dim(self) -> int:
        return int(self.has_dc) + 2 * self.harmonics

    @property
    def position_limit_rad32(self) -> float:
        """The position limit as the device holds it (SET_CONFIG carries float32 radians): the
        host compares against exactly this number, as the firmware does."""
        if self.position_limit_deg is None:
            raise FlaplabError("the axis has no position limit")
        return float(np.float32(math.radians(self.position_limit_deg)))

    def limits_deg(self) -> np.ndarray:
        """Per-coefficient bound (a0, a1, b1, ...), degrees."""
        return np.array([self.dc_limit_deg] + [self.coeff_limit_deg] * (2 * self.harmonics))


@dataclass(frozen=True)
class LimitCheck:
    """The out-of-bounds decision for one trajectory (the rule the firmware applies)."""

    out_of_bounds: bool
    degrees_out: float  # sum over axes of max(0, bound - limit), degrees; 0 when in bounds
    q1_bound_rad: float
    q2_bound_rad: float
    reason: NackCode | None  # None when in bounds, else the firmware's NACK (Q1_LIMIT, ...)


@dataclass(frozen=True)
class ActionSpace:
    """The normalised action z in [-1, 1]^dim <-> a Trajectory (report eq. 5.4-5.5).

    Exactly one of frequency_hz (fixed) and frequency_bounds_hz (free, in z) is given.
    """

    q1: AxisSpec
    q2: AxisSpec = AxisSpec(harmonics=0, coeff_limit_deg=0.0)
    frequency_hz: float | None = None
    frequency_bounds_hz: tuple[float, float] | None = None

    def __post_init__(self):
        if (self.frequency_hz is None) == (self.frequency_bounds_hz is None):
            raise FlaplabError(
                "give exactly one of frequency_hz (fixed) and frequency_bounds_hz (free)"
            )
        if self.frequency_hz is not None and not self.frequency_hz > 0:
            raise FlaplabError(f"frequency_hz must be > 0, got {self.frequency_hz}")
        if self.frequency_bounds_hz is not None:
            lo, hi = self.frequency_bounds_hz
            if not 0 < lo < hi:
                raise FlaplabError(f"frequency bounds must satisfy 0 < min < max, got {lo}, {hi}")
        if self.dim == 0:
            raise FlaplabError("the action space has no free parameters")

    # ---- layout
    @property
    def axes(self) -> tuple[AxisSpec, AxisSpec]:
        return (self.q1, self.q2)

    @property
    def free_frequency(self) -> bool:
        return self.frequency_bounds_hz is not None

    @property
    def dim(self) -> int:
        return self.q1.dim + self.q2.dim + int(self.free_frequency)

    def names(self) -> list[str]:
        """One name per z dimension, e.g. q1.a1, q1.b1, q2.a0, f."""
        out = []
        for j, ax in enumerate(self.axes, start=1):
            if ax.has_dc:
                out.append(f"q{j}.a0")
            for n in range(1, ax.harmonics + 1):
                out += [f"q{j}.a{n}", f"q{j}.b{n}"]
        if self.free_frequency:
            out.append("f")
        return out

    def frequency_range_hz(self) -> tuple[float, float]:
        if self.frequency_bounds_hz is not None:
            lo, hi = self.frequency_bounds_hz
            return (lo, hi)
        assert self.frequency_hz is not None  # __post_init__: exactly one of the two is given
        return (self.frequency_hz, self.frequency_hz)

    # ---- z <-> trajectory
    def to_trajectory(self, z: npt.ArrayLike) -> Trajectory:
        """Coefficients = z * limits (deg -> rad). z must be finite and inside [-1, 1]."""
        z = np.asarray(z, dtype=np.float64)
        if z.shape != (self.dim,):
            raise FlaplabError(f"action has shape {z.shape}, the action space needs ({self.dim},)")
        if not np.all(np.isfinite(z)):
            raise FlaplabError("action has a non-finite entry")
        if np.any(np.abs(z) > 1.0):
            raise FlaplabError(f"action leaves [-1, 1] (max |z| = {np.max(np.abs(z)):.6g})")
        i = 0
        coeffs = []
        for ax in self.axes:
            c = np.zeros(1 + 2 * ax.harmonics)
            lim = np.deg2rad(ax.limits_deg())
            if ax.has_dc:
                c[0] = z[i] * lim[0]
                i += 1
            c[1:] = z[i : i + 2 * ax.harmonics] * lim[1:]
            i += 2 * ax.harmonics
            coeffs.append(c)
        if self.frequency_bounds_hz is not None:  # free_frequency
            lo, hi = self.frequency_bounds_hz
            f = lo + (z[i] + 1.0) / 2.0 * (hi - lo)
        else:
            f = self.frequency_hz
        return Trajectory(f, coeffs[0], coeffs[1])

    def to_z(self, traj: Trajectory) -> np.ndarray:
        """Inverse of to_trajectory (up to the float32 rounding of the coefficients)."""
        out = []
        for ax, c in zip(self.axes, traj.coeffs(), strict=False):
            full = np.zeros(1 + 2 * ax.harmonics)
            full[: min(len(c), len(full))] = c[: len(full)]
            lim = np.deg2rad(ax.limits_deg())
            with np.errstate(divide="ignore", invalid="ignore"):
                zz = np.where(lim > 0, full / np.where(lim > 0, lim, 1.0), 0.0)
            out += list(zz if ax.has_dc else zz[1:])
        if self.frequency_bounds_hz is not None:  # free_frequency
            lo, hi = self.frequency_bounds_hz
            out.append(2.0 * (traj.frequency_hz - lo) / (hi - lo) - 1.0)
        return np.asarray(out)

    # ---- the out-of-bounds decision: the firmware core's own (flaplab.core_validator)
    def check(
        self, traj: Trajectory, device_freq_range_hz: tuple[float, float] | None = None
    ) -> LimitCheck:
        """Out of bounds or not, and by how many degrees: the firmware's decision on this
        trajectory (see check_many)."""
        return self.check_many([traj], device_freq_range_hz)[0]

    def check_many(
        self, trajs: Sequence[Trajectory], device_freq_range_hz: tuple[float, float] | None = None
    ) -> list[LimitCheck]:
        """The firmware core's verdict on each trajectory, in one call to the compiled core.

        Limits: each axis' position limit as the device holds it (None: not checked), and the
        device's frequency range when given. The reason is the NACK the device would send
        (None when it would run the trajectory). A non-finite trajectory is not "out of bounds",
        it is an error (never sent, never scored).
        """
        if not trajs:
            return []
        for t in trajs:
            if not t.is_finite():
                raise FlaplabError("trajectory has a non-finite coefficient or frequency")
        q1_limit, q2_limit = (
            None if a.position_limit_deg is None else a.position_limit_rad32 for a in self.axes
        )
        limits = DeviceLimits(
            q1_limit_rad=q1_limit,
            q2_limit_rad=q2_limit,
            freq_range_hz=device_freq_range_hz,
            harmonics_capacity=MAX_HARMONICS,
        )
        wire = np.zeros((2, len(trajs), COEFFS_PER_AXIS), dtype=np.float32)
        for i, t in enumerate(trajs):
            wire[0, i, : len(t.q1_coeffs_rad)] = t.q1_coeffs_rad
            wire[1, i, : len(t.q2_coeffs_rad)] = t.q2_coeffs_rad
        v = validate(limits, [t.frequency_hz for t in trajs], wire[0], wire[1])
        out = []
        for i in range(len(trajs)):
            bounds = (float(v.q1_bound_rad[i]), float(v.q2_bound_rad[i]))
            degrees_out = 0.0
            for ax, b in zip(self.axes, bounds, strict=True):
                if ax.position_limit_deg is not None and b > ax.position_limit_rad32:
                    degrees_out += max(math.degrees(b) - ax.position_limit_deg, 0.0)
            code = int(v.code[i])
            reason = None if code == 0 else NackCode(code)
            out.append(LimitCheck(code != 0, degrees_out, bounds[0], bounds[1], reason))
        return out

    def sample(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform random actions in [-1, 1]^dim (shape (dim,) or (n, dim))."""
        shape = (self.dim,) if n is None else (n, self.dim)
        return rng.uniform(-1.0, 1.0, size=shape)

    def mean_amplitude_deg(self, z: Sequence[float]) -> float:
        """Mean |coefficient| of the action in degrees (the report's figure 5.10 measure)."""
        traj = self.to_trajectory(z)
        vals = []
        for ax, c in zip(self.axes, traj.coeffs(), strict=False):
            vals += list(np.abs(c if ax.has_dc else c[1:]))
        return float(np.degrees(np.mean(vals))) if vals else 0.0

    def to_dict(self) -> dict:

        return asdict(self)
