"""The 1-DoF pendulum of the report's chapter 4 (section 4.3.1, figure 4.3, table 4.1).

The only pendulum model of flaplab: the chapter 4 Gymnasium environment (`flaplab.rl.env`) and
anything else that simulates the pendulum use these functions.

Model
-----
A point mass ``mass_kg`` at the end of a massless arm ``arm_m``, on a frictionless joint driven by
a torque source. The angle ``q`` (rad) is measured from the stable equilibrium: ``q = 0`` hangs
straight down, ``q = ±pi`` is upright; positive ``q`` is the direction of positive torque. The
angle is *not* wrapped: a full turn reaches ``q = 2*pi``, so "more than half a rotation from the
equilibrium" is simply ``|q| > pi``.

    m l^2 q'' = tau - m g l sin(q)

    energy  E = 1/2 m l^2 q'^2 + m g l (1 - cos q)      (zero at rest in the equilibrium)
    power in  = q' * tau                                 (dE/dt)

The torque is saturated at ``±torque_limit_nm`` (the motor limit of table 4.1) by
`saturate_torque`; `advance_zoh` applies it, the lower-level `rk4_step` does not.

Values (table 4.1): mass 1.0 kg, arm 1.0 m, torque limit 20 N·m. The report does not state g; we
use standard gravity 9.80665 m/s^2. No damping: the report's model has none (aerodynamics removed,
section 4.3.1), and the energy-conservation check below depends on it.

Integration
-----------
Classical fourth-order Runge-Kutta with a fixed step, torque held constant over the step
(zero-order hold, as a 50 Hz controller commands it). `advance_zoh` splits one control period into
``substeps`` RK4 steps and writes every substep state, so a caller can look inside the period (the
chapter 4 reward detects flaps at substep resolution). At the step the environment uses
(1 ms: 20 substeps of a 20 ms control period) the model agrees with
``scipy.integrate.solve_ivp`` (rtol 1e-10) to better than 1e-6 rad over 3 s, and conserves energy
without input to a relative drift below 1e-6 over 10 s (tests/rl/test_pendulum_model.py).

Conventions (shared with `flaplab_sim.rig`): parameters in one frozen dataclass with units in the
field names; the numerics are numba-compiled scalar functions (``cache=True``) that take the
parameters as plain floats, so they can be called from other compiled code. `PendulumParams.args`
gives the floats in the order the functions take them.
"""

from __future__ import annotations

import math
from dataclasses import astuple, dataclass

import numpy as np
from numba import njit

STANDARD_GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class PendulumParams:
    """Physical parameters of the chapter 4 pendulum (defaults: table 4.1)."""

    mass_kg: float = 1.0
    arm_m: float = 1.0
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    torque_limit_nm: float = 20.0

    def __post_init__(self) -> None:
        for name, value in (
            ("mass_kg", self.mass_kg),
            ("arm_m", self.arm_m),
            ("torque_limit_nm", self.torque_limit_nm),
        ):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(
                    f"PendulumParams.{name} must be a finite number > 0, got {value!r}"
                )
        if not (
            isinstance(self.gravity_m_s2, (int, float))
            and math.isfinite(self.gravity_m_s2)
            and self.gravity_m_s2 >= 0
        ):
            raise ValueError(
                "PendulumParams.gravity_m_s2 must be a finite number >= 0, got "
                f"{self.gravity_m_s2!r}"
            )

    @property
    def inertia_kg_m2(self) -> float:
        """Moment of inertia about the joint, m l^2."""
        return self.mass_kg * self.arm_m**2

    @property
    def args(self) -> tuple[float, float, float]:
        """(mass_kg, arm_m, gravity_m_s2): the model arguments of the compiled functions."""
        return (float(self.mass_kg), float(self.arm_m), float(self.gravity_m_s2))

    def as_dict(self) -> dict[str, float]:
        return dict(
            zip(
                ("mass_kg", "arm_m", "gravity_m_s2", "torque_limit_nm"), astuple(self), strict=False
            )
        )


@njit(cache=True)
def acceleration_rad_s2(q_rad, torque_nm, mass_kg, arm_m, gravity_m_s2):
    """q'' for the angle q and the applied torque (no saturation)."""
    return (torque_nm - mass_kg * gravity_m_s2 * arm_m * math.sin(q_rad)) / (
        mass_kg * arm_m * arm_m
    )


@njit(cache=True)
def energy_j(q_rad, qd_rad_s, mass_kg, arm_m, gravity_m_s2):
    """Mechanical energy, zero at rest in the stable equilibrium."""
    return 0.5 * mass_kg * arm_m * arm_m * qd_rad_s * qd_rad_s + mass_kg * gravity_m_s2 * arm_m * (
        1.0 - math.cos(q_rad)
    )


@njit(cache=True)
def saturate_torque(torque_nm, torque_limit_nm):
    """The motor limit: torque clipped to [-torque_limit_nm, torque_limit_nm]."""
    if torque_nm > torque_limit_nm:
        return torque_limit_nm
    if torque_nm < -torque_limit_nm:
        return -torque_limit_nm
    return torque_nm


@njit(cache=True)
def rk4_step(q_rad, qd_rad_s, torque_nm, dt_s, mass_kg, arm_m, gravity_m_s2):
    """One RK4 step of length dt_s with constant torque. Returns (q_rad, qd_rad_s)."""
    k1q = qd_rad_s
    k1v = acceleration_rad_s2(q_rad, torque_nm, mass_kg, arm_m, gravity_m_s2)
    k2q = qd_rad_s + 0.5 * dt_s * k1v
    k2v = acceleration_rad_s2(q_rad + 0.5 * dt_s * k1q, torque_nm, mass_kg, arm_m, gravity_m_s2)
    k3q = qd_rad_s + 0.5 * dt_s * k2v
    k3v = acceleration_rad_s2(q_rad + 0.5 * dt_s * k2q, torque_nm, mass_kg, arm_m, gravity_m_s2)
    k4q = qd_rad_s + dt_s * k3v
    k4v = acceleration_rad_s2(q_rad + dt_s * k3q, torque_nm, mass_kg, arm_m, gravity_m_s2)
    q_new = q_rad + dt_s / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
    qd_new = qd_rad_s + dt_s / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    return q_new, qd_new


@njit(cache=True)
def advance_zoh(
    q_rad,
    qd_rad_s,
    torque_nm,
    period_s,
    substeps,
    mass_kg,
    arm_m,
    gravity_m_s2,
    torque_limit_nm,
    q_out,
    qd_out,
):
    """Advance one control period with the torque held (after saturation).

    Splits ``period_s`` into ``substeps`` RK4 steps and writes the states at the substep
    boundaries into ``q_out`` / ``qd_out`` (length ``substeps + 1``; index 0 is the start state).
    Returns the torque actually applied (N·m).
    """
    tau = saturate_torque(torque_nm, torque_limit_nm)
    h = period_s / substeps
    q_out[0] = q_rad
    qd_out[0] = qd_rad_s
    q = q_rad
    qd = qd_rad_s
    for k in range(substeps):
        q, qd = rk4_step(q, qd, tau, h, mass_kg, arm_m, gravity_m_s2)
        q_out[k + 1] = q
        qd_out[k + 1] = qd
    return tau


def simulate(
    params: PendulumParams,
    q0_rad: float,
    qd0_rad_s: float,
    torques_nm: np.ndarray,
    period_s: float,
    substeps: int,
) -> np.ndarray:
    """Run a torque sequence (one value per control period, zero-order hold) from (q0, qd0).

    Returns an array of shape (len(torques_nm) + 1, 2): the state (q_rad, qd_rad_s) at the start
    and at the end of every control period. A convenience for tests and scripts; the environment
    calls `advance_zoh` directly.
    """
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    if not (math.isfinite(period_s) and period_s > 0):
        raise ValueError(f"period_s must be finite and > 0, got {period_s}")
    torques = np.asarray(torques_nm, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(torques)):
        raise ValueError("torques_nm must be finite")
    out = np.empty((torques.size + 1, 2))
    out[0] = (q0_rad, qd0_rad_s)
    qs = np.empty(substeps + 1)
    qds = np.empty(substeps + 1)
    q, qd = float(q0_rad), float(qd0_rad_s)
    for i, tau in enumerate(torques):
        advance_zoh(q, qd, tau, period_s, substeps, *params.args, params.torque_limit_nm, qs, qds)
        q, qd = qs[-1], qds[-1]
        out[i + 1] = (q, qd)
    return out
