"""Identification of `flaplab_sim.rig` from the telemetry a rig sends (q1, q2 command, effort u).

What the signals can tell apart
-------------------------------
The q1 row of the rig model (flaplab_sim.rig, B.1) is, for the measured q1(t) and the q2(t) the
servo makes of its command,

    k_t u = A q1'' + B (sin^2 q2 q1'' + sin 2q2 q1' q2') + mgr sin q1
            + k_drag |cos q2| q1'|q1'| + b1 q1' + f_c tanh(q1'/v_c)                     (*)

with A = M11 at q2 = 0 (servo, rotor and wing about the q1 axis: M11_base + J2x), B = J2y - J2x
(the wing's inertia change with pitch), mgr = g (m1 c1 + m2 d) (gravity), k_drag (wing drag),
b1 (viscous) and f_c (Coulomb friction). (*) is linear in theta = (A, B, mgr, k_drag, b1, f_c)
once q1, q1', q1'' and q2, q2' are known: least squares on the regressor Y(q, q', q'') theta =
k_t u. The effort-to-torque gain k_t multiplies the whole left side: u alone scales every term by
the same 1/k_t, so only theta / k_t (each term in effort counts) is identifiable. k_t is fixed at
the value given (the motor's datasheet, flaplab_sim.rig's default) and every estimate is reported
both in N m units (at that k_t) and as theta / k_t; a twin built on it predicts the effort
exactly as the rig's own theta / k_t does, whatever the true k_t.

Fixed, because the signals do not carry them: q2 is not measured (only its command), so the
servo's loop (bandwidth, damping, stall torque, no-load speed -- the servo "speed limit") and q2's
inertia and damping are taken from the rig model's defaults (the DSS-M15S datasheet) and q2(t) is
reconstructed by running that servo model on the recorded command; q2 enters (*) only through B
and k_drag. The geometry (chord, span, root radius), air density and gravity are measured with a
ruler or known; the sensor's noise is the SIL's option, not the rig's.

Mapping back to RigParams (so rig.toml holds the model's own names and units): with the geometry
fixed, B = m_w W^2 / 12 gives the wing mass; k_drag = rho C_D W (r_tip^4 - r_root^4) / 8 the drag
coefficient; mgr = g (m_s c_s + m_w d) the servo's centre-of-mass radius (servo mass fixed); A =
J_servo,x + J_rotor + m_w d^2 + m_w l^2 / 12 + J_added the added q1 inertia (servo and rotor
fixed: the plate's inertia is 97 % of A, so A minus the plate is the part a real wing's shape
moves); b1 and f_c are fields themselves (an estimate below 0 -- a rig without that term -- is
stored as 0). This mapping is one-to-one, so `params_from_theta(theta)` reproduces theta
exactly (the packed model values, `RigParams.packed()`).

Form of the fit (why not q1'' directly): (*) is integrated over short intervals [t_i, t_i + L]
(`interval_s`): the inertial terms are exactly the change of the momentum M11(q2) q1' (the B
column is d/dt (sin^2 q2 q1')), the viscous term is the change of q1, the others and k_t u are
integrated (trapezoid on the telemetry samples). So only q1' is estimated (a Savitzky-Golay
derivative, order `polyorder`, window `window_s`) and never q1'', whose filtering biased the small
friction and drag terms by 15-20 % on the SIL; the integral averages the effort's noise.
Samples within half a window of an episode's ends are dropped, and an episode is cut where the
device dropped telemetry samples (`Record.segments`). The effort computed at a tick is held over
that tick (zero-order hold), so u acts half a tick after its sample's time: the integral of u is
taken over the interval shifted by `effort_shift_ticks` = 0.5 ticks (without it the viscous
friction came out 1-2.5 % low on noise-free runs: the lag times the gravity torque's slope looks
like damping).

What limits the precision: the effort is sampled (the telemetry every `telemetry_decimation`
ticks) while the loop's answer to its encoder's noise moves it every tick, so the integral of u
carries an aliasing error; a higher telemetry rate is the strongest lever (at 500 Hz the drag
and the viscous friction came out 5-12 % off, at 1625 Hz within 2 %; flaplab.identify's
excitation). The friction and drag terms are a few effort counts beside tens for the inertia and
gravity, so they need speed (drag: q1'|q1'|), a spread of speeds (viscous against Coulomb) and
the pitch's |cos q2| (drag against viscous): flaplab.identify designs for that.
Uncertainty: the covariance sigma^2 (Y^T Y)^-1 from the residual variance, inflated by the
residuals' integrated autocorrelation time (overlapping intervals are not independent), one
standard deviation per parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from . import rig
from .rig import COULOMB_SMOOTHING_RAD_S, RigParams

#: theta's names (N m based units), in the order of the regressor's columns.
THETA_NAMES = (
    "q1_inertia_kg_m2",  # A: M11 at q2 = 0
    "wing_pitch_inertia_kg_m2",  # B: J2y - J2x
    "gravity_torque_nm",  # mgr
    "drag_torque_coefficient_nm_s2",  # k_drag
    "q1_damping_nm_s_per_rad",  # b1
    "q1_coulomb_friction_nm",  # f_c
)


#: RigParams fields the fit keeps at the base rig's values (not carried by q1, q2 command and u).
FIXED_FIELDS = (
    "torque_constant_nm_per_count",
    "servo_mass_kg",
    "servo_inertia_x_kg_m2",
    "wing_chord_m",
    "wing_span_m",
    "wing_root_radius_m",
    "q2_output_inertia_kg_m2",
    "gravity_m_s2",
    "air_density_kg_m3",
    "q2_damping_nm_s_per_rad",
    "effort_saturation_counts",
    "q2_servo_stall_torque_nm",
    "q2_servo_no_load_speed_rad_s",
    "q2_servo_bandwidth_hz",
    "q2_servo_damping_ratio",
)


def theta_of(params: RigParams) -> np.ndarray:
    """The identifiable theta of (*) for a parameter set (N m units, at its own k_t)."""
    p = params.packed()
    return np.array(
        [
            p[rig.P_M11_BASE] + p[rig.P_J2X],
            p[rig.P_J2Y] - p[rig.P_J2X],
            p[rig.P_MGR],
            p[rig.P_KDRAG],
            p[rig.P_B1],
            p[rig.P_FC],
        ]
    )


def theta_counts_of(params: RigParams) -> np.ndarray:
    """theta / k_t: what the effort signal identifies (effort counts per unit of each regressor)."""
    return theta_of(params) / params.torque_constant_nm_per_count


def params_from_theta(theta: np.ndarray, base: RigParams) -> RigParams:
    """RigParams whose theta is `theta` (N m units at base's k_t), the fixed fields from `base`.
    Raises ValueError when theta has no physical parameter set (e.g. a negative wing mass)."""
    a, b, mgr, kdrag, b1, fc = (float(v) for v in theta)
    w, span = base.wing_chord_m, base.wing_span_m
    r0 = base.wing_root_radius_m
    d = r0 + 0.5 * span
    wing_mass = 12.0 * b / (w * w)
    drag_c = 8.0 * kdrag / (base.air_density_kg_m3 * w * ((r0 + span) ** 4 - r0**4))
    cog = (mgr / base.gravity_m_s2 - wing_mass * d) / base.servo_mass_kg
    added = a - (
        base.servo_inertia_x_kg_m2
        + base.q1_rotor_inertia_kg_m2
        + wing_mass * d * d
        + wing_mass * span * span / 12.0
    )
    for name, v in (("wing mass", wing_mass), ("servo centre-of-mass radius", cog), ("A", added)):
        if not math.isfinite(v) or (name == "wing mass" and v <= 0):
            raise ValueError(
                f"the fit gives a {name} of {v:.4g}: no physical rig with the fixed geometry "
                "has these signals (too little excitation?)"
            )
    # dissipation estimates of a rig that has (nearly) none can come out just below 0: none
    drag_c, b1, fc = max(drag_c, 0.0), max(b1, 0.0), max(fc, 0.0)
    return replace(
        base,
        wing_mass_kg=wing_mass,
        drag_coefficient=drag_c,
        servo_cog_radius_m=cog,
        q1_added_inertia_kg_m2=added,
        q1_damping_nm_s_per_rad=b1,
        q1_coulomb_friction_nm=fc,
    )


@dataclass(frozen=True)
class Record:
    """One episode's telemetry, in the units of flaplab.session's Episode.telemetry."""

    t_s: np.ndarray  # sample times (s)
    q1_rad: np.ndarray
    q2_cmd_rad: np.ndarray
    u_counts: np.ndarray
    tick_s: float = 0.0  # the control loop's period: each u sample is held over one tick

    @classmethod
    def from_telemetry(cls, tel: dict[str, np.ndarray], loop_rate_hz: float) -> Record:
        idx = np.asarray(tel["sample_index"], dtype=np.float64)
        if len(idx) < 8:
            raise ValueError(f"an episode with {len(idx)} telemetry samples cannot be fitted")
        return cls(
            t_s=idx / float(loop_rate_hz),
            q1_rad=np.asarray(tel["q1_rad"], dtype=np.float64),
            q2_cmd_rad=np.asarray(tel["q2_cmd_rad"], dtype=np.float64),
            u_counts=np.asarray(tel["u_counts"], dtype=np.float64),
            tick_s=1.0 / float(loop_rate_hz),
        )

    def segments(self) -> list[Record]:
        """The record cut where telemetry samples are missing (a step between sample times
        above 1.5 times the usual one: samples the device dropped, SPEC telemetry_dropped), so
        each piece is evenly sampled; pieces of fewer than 8 samples are left out."""
        dt = np.diff(self.t_s)
        if len(dt) == 0:
            return []
        cuts = np.nonzero(dt > 1.5 * np.median(dt))[0] + 1
        out = []
        for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(self.t_s)], strict=True):
            if hi - lo >= 8:
                out.append(
                    replace(
                        self,
                        t_s=self.t_s[lo:hi],
                        q1_rad=self.q1_rad[lo:hi],
                        q2_cmd_rad=self.q2_cmd_rad[lo:hi],
                        u_counts=self.u_counts[lo:hi],
                    )
                )
        return out


@njit(cache=True)
def _q2_accel(c, x, v, w, p):
    """q2'' of the rig model's q2 row: servo torque, damping, the centrifugal term of q1' = w."""
    hh = (p[rig.P_J2Y] - p[rig.P_J2X]) * math.sin(2.0 * x)
    return (rig.servo_torque(c, x, v, p) - p[rig.P_B2] * v + 0.5 * hh * w * w) / p[rig.P_M22]


@njit(cache=True)
def _servo_run(t_cmd, q2_cmd, q1d, dt, p):
    """q2(t), q2'(t) at the command's sample times: the rig model's servo driving the q2 row of
    B.1, the command and q1' interpolated linearly between samples, RK4 at about `dt`. Starts at
    rest at the first command."""
    n = len(t_cmd)
    q2 = np.empty(n)
    q2d = np.empty(n)
    x, v = q2_cmd[0], 0.0
    q2[0], q2d[0] = x, v
    for k in range(n - 1):
        steps = max(1, int(math.ceil((t_cmd[k + 1] - t_cmd[k]) / dt - 1e-9)))
        h = (t_cmd[k + 1] - t_cmd[k]) / steps
        dc = q2_cmd[k + 1] - q2_cmd[k]
        dw = q1d[k + 1] - q1d[k]
        for s in range(steps):
            f0, fm, f1 = s / steps, (s + 0.5) / steps, (s + 1.0) / steps
            c0, cm, c1 = q2_cmd[k] + f0 * dc, q2_cmd[k] + fm * dc, q2_cmd[k] + f1 * dc
            w0, wm, w1 = q1d[k] + f0 * dw, q1d[k] + fm * dw, q1d[k] + f1 * dw
            a1 = _q2_accel(c0, x, v, w0, p)
            v2 = v + 0.5 * h * a1
            a2 = _q2_accel(cm, x + 0.5 * h * v, v2, wm, p)
            v3 = v + 0.5 * h * a2
            a3 = _q2_accel(cm, x + 0.5 * h * v2, v3, wm, p)
            v4 = v + h * a3
            a4 = _q2_accel(c1, x + h * v3, v4, w1, p)
            x = x + h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            v = v + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        q2[k + 1], q2d[k + 1] = x, v
    return q2, q2d


def planned_regressor(
    t_s: np.ndarray,
    q1_rad: np.ndarray,
    q1d_rad_s: np.ndarray,
    q1dd_rad_s2: np.ndarray,
    q2_cmd_rad: np.ndarray,
    base: RigParams,
    servo_dt_s: float = 5e-4,
) -> np.ndarray:
    """Y of (*) at each sample (not integrated) for a planned motion: q1 and its derivatives
    given (e.g. the analytic reference of a trajectory), q2 reconstructed from the command by
    `base`'s servo. Y @ theta_of(rig) is the torque k_t u that rig needs for that motion: what
    an excitation design weighs its candidates by (information, effort)."""
    q2, q2d = _servo_run(t_s, q2_cmd_rad, q1d_rad_s, servo_dt_s, base.packed())
    s2 = np.sin(q2)
    return np.stack(
        [
            q1dd_rad_s2,
            s2 * s2 * q1dd_rad_s2 + np.sin(2.0 * q2) * q1d_rad_s * q2d,
            np.sin(q1_rad),
            np.abs(np.cos(q2)) * q1d_rad_s * np.abs(q1d_rad_s),
            q1d_rad_s,
            np.tanh(q1d_rad_s / COULOMB_SMOOTHING_RAD_S),
        ],
        axis=1,
    )


@dataclass(frozen=True)
class FitOptions:
    """Settings of the fit. window_s: the Savitzky-Golay window (s); interval_s: the length of
    the intervals (*) is integrated over; servo_dt_s: the step of the q2 reconstruction;
    coulomb: fit f_c (False: fixed at the base rig's value); servo_iterations: refits with q2
    reconstructed on the fitted wing (its inertia M22); effort_shift_ticks: where in its tick
    a u sample acts (0.5: the effort computed at a tick is held over that tick, so it acts on
    average half a tick after the sample's time; 0 biased the viscous friction by -1 to -2.5 %
    on noise-free SIL runs, 0.5 leaves 0.3 %)."""

    window_s: float = 0.02
    polyorder: int = 3
    interval_s: float = 0.05
    servo_dt_s: float = 2e-4
    coulomb: bool = True
    servo_iterations: int = 1
    effort_shift_ticks: float = 0.5


def regressor(
    rec: Record,
    base: RigParams,
    options: FitOptions = FitOptions(),
    servo: RigParams | None = None,
) -> tuple[np.ndarray, np.ndarray, slice]:
    """(Y, k_t u, kept) of (*) for one episode: Y has one column per THETA_NAMES entry; q2 is
    reconstructed with `servo`'s model (default: base)."""
    from scipy.signal import savgol_filter  # noqa: PLC0415 (heavy; loaded only when used)

    t = rec.t_s
    dt = float(np.median(np.diff(t)))
    win = int(round(options.window_s / dt)) | 1
    win = max(win, options.polyorder + 3 | 1)
    if win >= len(t):
        raise ValueError(
            f"an episode of {len(t)} samples is shorter than the fit's window ({win} samples)"
        )
    q1 = rec.q1_rad
    q1d = savgol_filter(q1, win, options.polyorder, deriv=1, delta=dt)
    p = (servo or base).packed()
    q2, _ = _servo_run(t, rec.q2_cmd_rad, q1d, options.servo_dt_s, p)
    s2 = np.sin(q2)
    # (*) integrated over [t_i, t_i + L]: the inertial part is the change of the momentum
    # M11(q2) q1' (its B column is d/dt (sin^2 q2 q1')), the rest are integrals (trapezoid; the
    # viscous column is exactly the change of q1)
    momentum = [q1d, s2 * s2 * q1d]
    rates = [
        np.sin(q1),
        np.abs(np.cos(q2)) * q1d * np.abs(q1d),
        q1d,
        np.tanh(q1d / COULOMB_SMOOTHING_RAD_S),
        base.torque_constant_nm_per_count * rec.u_counts,
    ]
    cum = [np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * np.diff(t))]) for c in rates]
    cum[2] = q1 - q1[0]
    lag = max(1, int(round(options.interval_s / dt)))
    lo = win // 2 + 1
    hi = len(t) - win // 2 - 1 - lag
    if hi <= lo:
        raise ValueError(f"an episode of {len(t)} samples is too short for the fit")
    i = np.arange(lo, hi)
    j = i + lag
    cols = [m[j] - m[i] for m in momentum] + [c[j] - c[i] for c in cum[:4]]
    Y = np.stack(cols, axis=1)
    cu = cum[4]
    shift = options.effort_shift_ticks * rec.tick_s
    if shift:
        cu_j = np.interp(t[j] - shift, t, cu)
        cu_i = np.interp(t[i] - shift, t, cu)
        return Y, cu_j - cu_i, slice(lo, hi)
    return Y, cu[j] - cu[i], slice(lo, hi)


@dataclass(frozen=True)
class Fit:
    """The identified rig: theta (N m units at base's k_t), its standard deviations, the rig."""

    theta: np.ndarray
    theta_std: np.ndarray
    params: RigParams
    residual_rms_counts: float  # of the interval-integrated equation, counts s
    effort_rms_counts: float
    samples: int
    fixed: tuple[str, ...]

    def table(self) -> dict[str, dict[str, float]]:
        """{name: {"value", "std", "value_counts", "std_counts"}}: the estimates and 1-sigma."""
        kt = self.params.torque_constant_nm_per_count
        return {
            name: {
                "value": float(v),
                "std": float(s),
                "value_counts": float(v / kt),
                "std_counts": float(s / kt),
            }
            for name, v, s in zip(THETA_NAMES, self.theta, self.theta_std, strict=False)
        }


def _autocorrelation_time(r: np.ndarray) -> float:
    """1 + 2 sum of the residuals' autocorrelation up to its first zero crossing (>= 1)."""
    r = r - r.mean()
    n = len(r)
    f = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    if ac[0] <= 0:
        return 1.0
    ac = ac / ac[0]
    neg = np.nonzero(ac <= 0)[0]
    end = int(neg[0]) if len(neg) else n
    return max(1.0, 1.0 + 2.0 * float(ac[1:end].sum()))


def fit(
    records: list[Record], base: RigParams | None = None, options: FitOptions = FitOptions()
) -> Fit:
    """Least squares of (*) over the episodes; `base` holds the fixed fields (k_t, geometry,
    servo). Raises ValueError when the data cannot determine theta."""
    base = base or RigParams()
    if not records:
        raise ValueError("no episodes to fit")
    result = _fit_once(records, base, base, options)
    for _ in range(options.servo_iterations):
        # q2 was reconstructed with the fixed rig's wing; again with the fitted one
        result = _fit_once(records, base, result.params, options)
    return result


def _fit_once(records: list[Record], base: RigParams, servo: RigParams, options: FitOptions) -> Fit:
    Ys, bs, us = [], [], []
    short = None
    for rec in records:
        for seg in rec.segments():
            try:
                Y, b, kept = regressor(seg, base, options, servo)
            except ValueError as exc:  # a piece between dropped samples too short to use
                short = exc
                continue
            Ys.append(Y)
            bs.append(b)
            us.append(seg.u_counts[kept])
    if not Ys:
        raise short or ValueError("no evenly sampled telemetry to fit")
    Y = np.concatenate(Ys)
    b = np.concatenate(bs)
    free = list(range(len(THETA_NAMES)))
    fixed: tuple[str, ...] = ()
    theta_fixed = theta_of(base)
    if not options.coulomb:
        free.remove(5)
        fixed = ("q1_coulomb_friction_nm",)
        b = b - Y[:, 5] * theta_fixed[5]
    Yf = Y[:, free]
    scale = np.sqrt((Yf * Yf).mean(axis=0))
    if np.any(scale == 0):
        raise ValueError("the excitation leaves a column of the regressor at zero")
    Ys_ = Yf / scale
    sol, *_ = np.linalg.lstsq(Ys_, b, rcond=None)
    resid = b - Ys_ @ sol
    dof = max(1, len(b) - len(free))
    sigma2 = float(resid @ resid) / dof
    tau = _autocorrelation_time(resid)
    try:
        cov = np.linalg.inv(Ys_.T @ Ys_) * sigma2 * tau
    except np.linalg.LinAlgError:
        raise ValueError("the excitation does not determine the parameters (singular)") from None
    theta = theta_fixed.copy()
    std = np.zeros(len(THETA_NAMES))
    theta[free] = sol / scale
    std[free] = np.sqrt(np.diag(cov)) / scale
    params = params_from_theta(theta, base)
    kt = base.torque_constant_nm_per_count
    return Fit(
        theta=theta,
        theta_std=std,
        params=params,
        residual_rms_counts=float(np.sqrt(np.mean(resid**2))) / kt,
        effort_rms_counts=float(np.sqrt(np.mean(np.concatenate(us) ** 2))),
        samples=len(b),
        fixed=fixed,
    )


#: The fields `perturbed_rig` changes, and the nominal values it perturbs where the placeholder's
#: are 0 or below what the effort resolves (friction: the placeholder has no Coulomb friction and
#: a guessed 1e-4 N m s/rad of damping, a quarter of an effort count at the rig's speeds).
PERTURBED_NOMINAL = {
    "servo_mass_kg": None,
    "servo_cog_radius_m": None,
    "servo_inertia_x_kg_m2": None,
    "q1_rotor_inertia_kg_m2": None,
    "wing_mass_kg": None,
    "drag_coefficient": None,
    "q1_damping_nm_s_per_rad": 1e-3,
    "q1_coulomb_friction_nm": 5e-3,
    "torque_constant_nm_per_count": None,
}


def perturbed_rig(seed: int, low: float = 0.3, high: float = 0.5) -> RigParams:
    """A rig the fit has never seen: each PERTURBED_NOMINAL field of the placeholder (or the
    nominal given there) times 1 +- U(low, high), the sign and size drawn per field from `seed`.
    Some draws are heavier than the motor can hold at 90 deg (gravity_gain_counts above the
    firmware's effort limit): callers that need a workable rig check that."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x7E57])
    base = RigParams()
    changes = {}
    for name, nominal in PERTURBED_NOMINAL.items():
        v = getattr(base, name) if nominal is None else nominal
        changes[name] = v * (1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(low, high))
    return replace(base, **changes)


def design_theta(base: RigParams) -> np.ndarray:
    """The theta an excitation is designed for: base's, with the friction of PERTURBED_NOMINAL
    where base has less (the placeholder has no Coulomb friction: a design weighing its
    precision relative to 0 would be undefined)."""
    floor = {k: v for k, v in PERTURBED_NOMINAL.items() if v is not None}
    return theta_of(replace(base, **{k: max(getattr(base, k), v) for k, v in floor.items()}))


def relative_errors(fit_theta: np.ndarray, fixed_kt: float, truth: RigParams) -> np.ndarray:
    """|theta / k_t - truth's theta / k_t| / |truth's|, per THETA_NAMES entry (what the effort
    identifies: the comparison is in effort counts, independent of the unidentifiable k_t)."""
    t = theta_counts_of(truth)
    return np.abs(fit_theta / fixed_kt - t) / np.abs(t)
