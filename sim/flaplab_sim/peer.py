"""The report's way of simulating an episode (section 3.3): scipy's ODE integrator with the q1
PIDF and the gravity compensation inside the right-hand side, built on the one rig model.

This is the peer the SIL is measured against (`make bench`: peer_scipy_realtime_factor) and a
cross-check of the SIL's episode integrals. It is continuous-time: the controller is the
continuous equivalent of the firmware's (PID on the q1 error, derivative on the measurement
through a first-order low-pass at d_cutoff_hz, integral clamped at +-integral_limit_counts,
u = sat(kp e + I + D + K_g sin q1) at +-effort_limit_counts), q2 is commanded its reference
directly, and the measurement is the true q1 (no sensor model, no firmware tick, no float32).
The episode follows the firmware's timeline (SPEC rule 10): a quintic blend from rest over
blend_s, unrecorded_half_periods half periods, then recorded_periods recorded periods with the
trajectory's phase 0 at the start of recording; the integrals of |u|, u and u^2 cover the
recorded window only.

    result = run_episode_scipy(q1_coeffs, q2_coeffs, frequency_hz, gains=PidfGains.matched())

The right-hand side (`closed_loop_deriv`) calls `flaplab_sim.rig.rhs`: the model is not copied.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from . import rig

# closed-loop state slots: the rig's four, the PID's two, the three integrals
S_Q1, S_Q2, S_Q1D, S_Q2D, S_INTEG, S_DFILT, S_ABS_U, S_U, S_U2 = range(9)
N_STATE = 9
# gains vector slots
G_KP, G_KI, G_KD, G_WC, G_ILIM, G_KG, G_ULIM = range(7)


@dataclass(frozen=True)
class PidfGains:
    """The q1 controller's settings, in the firmware's config units (SET_CONFIG field names)."""

    kp_counts_per_rad: float
    ki_counts_per_rad_s: float
    kd_counts_s_per_rad: float
    d_cutoff_hz: float = 30.0
    integral_limit_counts: float = 115.0  # the device default (messages.toml)
    gravity_gain_counts: float = 0.0
    effort_limit_counts: float = 115.0

    @classmethod
    def matched(cls, params: rig.RigParams | None = None, **overrides) -> PidfGains:
        """Gains that track the rig (rig.matched_gains) with its plant-matched gravity gain."""
        g = rig.matched_gains(params)
        g.update(overrides)
        return cls(**g)

    def packed(self) -> np.ndarray:
        return np.array(
            [
                self.kp_counts_per_rad,
                self.ki_counts_per_rad_s,
                self.kd_counts_s_per_rad,
                2.0 * math.pi * self.d_cutoff_hz,
                self.integral_limit_counts,
                self.gravity_gain_counts,
                self.effort_limit_counts,
            ]
        )


@njit(cache=True)
def fourier(coeffs, theta):
    """a0 + sum_n a_n cos(n theta) + b_n sin(n theta) for coeffs = (a0, a1, b1, a2, b2, ...)."""
    q = coeffs[0]
    for n in range(1, (coeffs.shape[0] - 1) // 2 + 1):
        q += coeffs[2 * n - 1] * math.cos(n * theta) + coeffs[2 * n] * math.sin(n * theta)
    return q


@njit(cache=True)
def blend_weight(t, blend_s):
    """The quintic smoothstep 10 s^3 - 15 s^4 + 6 s^5 of s = t / blend_s, clipped to [0, 1]."""
    if blend_s <= 0.0 or t >= blend_s:
        return 1.0
    if t <= 0.0:
        return 0.0
    s = t / blend_s
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@njit(cache=True)
def closed_loop_deriv(
    t, x, dx, q1_coeffs, q2_coeffs, frequency_hz, blend_s, t_record_s, recording, gains, p
):
    """dx/dt of the closed loop at time t (s from the blend start); writes dx. Returns u."""
    theta = 2.0 * math.pi * frequency_hz * (t - t_record_s)
    w = blend_weight(t, blend_s)
    r1 = w * fourier(q1_coeffs, theta)
    r2 = w * fourier(q2_coeffs, theta)
    q1 = x[S_Q1]
    e = r1 - q1
    integ = x[S_INTEG]
    d = -gains[G_KD] * gains[G_WC] * (q1 - x[S_DFILT])
    u = gains[G_KP] * e + integ + d + gains[G_KG] * math.sin(q1)
    lim = gains[G_ULIM]
    if u > lim:
        u = lim
    elif u < -lim:
        u = -lim
    di = gains[G_KI] * e
    if (integ >= gains[G_ILIM] and di > 0.0) or (integ <= -gains[G_ILIM] and di < 0.0):
        di = 0.0
    a, b, c, dd = rig.rhs(q1, x[S_Q2], x[S_Q1D], x[S_Q2D], u, r2, p)
    dx[S_Q1] = a
    dx[S_Q2] = b
    dx[S_Q1D] = c
    dx[S_Q2D] = dd
    dx[S_INTEG] = di
    dx[S_DFILT] = gains[G_WC] * (q1 - x[S_DFILT])
    if recording:
        dx[S_ABS_U] = abs(u)
        dx[S_U] = u
        dx[S_U2] = u * u
    else:
        dx[S_ABS_U] = 0.0
        dx[S_U] = 0.0
        dx[S_U2] = 0.0
    return u


@dataclass(frozen=True)
class PeerEpisode:
    """What the peer computed for one episode (SI and count units, like EPISODE_RESULT)."""

    integral_abs_u: float  # count s over the recorded window
    integral_u: float  # count s
    integral_u2: float  # count^2 s
    recorded_s: float
    episode_s: float  # blend start to end of recording (simulated)
    wall_s: float
    rhs_evaluations: int
    final_state: tuple[float, ...]

    @property
    def realtime_factor(self) -> float:
        return self.episode_s / self.wall_s


def _axis(coeffs) -> np.ndarray:
    c = np.asarray(coeffs, dtype=np.float64).reshape(-1)
    if c.size % 2 != 1 or not np.all(np.isfinite(c)):
        raise ValueError("coefficients must be finite (a0, a1, b1, ..., an, bn)")
    return c


def run_episode_scipy(
    q1_coeffs,
    q2_coeffs,
    frequency_hz: float,
    *,
    gains: PidfGains,
    params: rig.RigParams | None = None,
    blend_s: float = 1.0,
    unrecorded_half_periods: int = 1,
    recorded_periods: int = 1,
    method: str = "RK45",
    rtol: float = 1e-6,
    atol: float = 1e-9,
) -> PeerEpisode:
    """One episode from rest with scipy's integrator (the report's way). Raises ValueError on
    bad input (nothing is simulated)."""
    params = params or rig.RigParams()
    c1, c2 = _axis(q1_coeffs), _axis(q2_coeffs)
    if not (math.isfinite(frequency_hz) and frequency_hz > 0):
        raise ValueError(f"frequency_hz must be finite and > 0, got {frequency_hz!r}")
    period = 1.0 / frequency_hz
    t_record = blend_s + 0.5 * unrecorded_half_periods * period
    t_end = t_record + recorded_periods * period
    p = params.packed()
    g = gains.packed()
    dx = np.empty(N_STATE)
    count = [0]

    def f(t, x, recording):
        count[0] += 1
        closed_loop_deriv(t, x, dx, c1, c2, frequency_hz, blend_s, t_record, recording, g, p)
        return dx.copy()

    x = np.zeros(N_STATE)
    start = time.perf_counter()
    for t0, t1, rec in ((0.0, blend_s, False), (blend_s, t_record, False), (t_record, t_end, True)):
        if t1 <= t0:
            continue
        sol = solve_ivp(f, (t0, t1), x, method=method, rtol=rtol, atol=atol, args=(rec,))
        if not sol.success:
            raise RuntimeError(f"scipy integration failed: {sol.message}")
        x = sol.y[:, -1]
    wall = time.perf_counter() - start
    return PeerEpisode(
        float(x[S_ABS_U]),
        float(x[S_U]),
        float(x[S_U2]),
        recorded_periods * period,
        t_end,
        wall,
        count[0],
        tuple(float(v) for v in x[:6]),
    )
