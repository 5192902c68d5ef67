"""The 2-DoF placeholder rig of the report (section 3.3, appendix B): the one rig model of flaplab.

Everything that simulates the rig uses these functions: the SIL emulator (`plant_step_cfunc`, a
numba cfunc the firmware's C++ lockstep loop calls once per tick), the scipy peer of the report's
way (`flaplab_sim.peer`, whose right-hand side is built on `rhs`), the benchmarks and the tests.

Axes and geometry
-----------------
q1 (rad): the flapping axis, a rotation about the horizontal x0 axis driven by the Nema 17 through
the Mechaduino. q1 = 0 is the stable equilibrium (wing hanging down); positive q1 is the direction
of positive effort. Not wrapped. q2 (rad): wing pitch, a rotation about the radial arm axis z1,
driven by the DSS-M15S hobby servo. q2 = 0 is midway between open and closed: the wing plate faces
the flapping motion squarely (largest drag); q2 = ±90° turns it edge-on.

The body frames follow appendix B: psi_1 turns with q1 about x0 and carries the servo; psi_2 sits
on the arm at distance d from the q1 axis (p_0^2 = (0, 0, -d), B.14), turns with q2 about z1 and
carries the wing. The wing is a flat plate of chord W (along x2) and span l (along z2, radial),
from the root radius r_root to r_root + l; its centre of mass is the psi_2 origin (B.5), so
d = r_root + l/2. The servo's centre of mass is c1 = 4 mm out along z1 (B.4).

Equations (derived with sympy from the report's method; sim/tools/derive_rig.py reproduces them)
-------------------------------------------------------------------------------------------------
    M(q) q'' + C(q, q') q' + G(q) = tau                                       (B.1)

    M = J^T Ad^T I Ad J summed over both bodies (B.6-B.14):
      M11 = J1x + J_rotor + m2 d^2 + J2x cos^2 q2 + J2y sin^2 q2,
      M12 = M21 = 0,   M22 = J2z + J_q2
    C from the Christoffel symbols of M (B.15-B.16), with h = dM11/dq2 = (J2y - J2x) sin 2q2:
      C11 = h q2'/2,  C12 = h q1'/2,  C21 = -h q1'/2,  C22 = 0
    V = g (m1 c1 + m2 d)(1 - cos q1) (zero at rest hanging),
    G = dV/dq = (g (m1 c1 + m2 d) sin q1, 0)
    tau1 = k_t sat(u) - k_drag |cos q2| q1' |q1'| - b1 q1' - f_c tanh(q1' / v_c)
    tau2 = servo(q2_cmd, q2, q2')  - b2 q2'

Wing drag (eq. 3.1 turned into a torque): a strip dr at radius r moves at r q1' and presents the
area W |cos q2| dr, so dF = rho C_D W |cos q2| (r q1')^2 dr / 2 and the torque about the q1 axis is
    tau_drag = -sign(q1') q1'^2 rho C_D W |cos q2| (r_tip^4 - r_root^4) / 8
(the report's force, eq. 3.1, is the same integral without the lever arm r; its stray factor
"q_2" is a typo). By the plate's symmetry about its span axis the drag puts no torque on q2.

q1 drive: torque = torque constant x effort, the effort saturated at the driver's full scale.
q2: the hobby servo's own position loop (PD) acting on the q2 dynamics, its torque limited by a DC
motor's torque-speed line: tau in [-tau_stall (1 + q2'/w0), tau_stall (1 - q2'/w0)], clipped to
±tau_stall, so it can never push faster than the no-load speed w0. The firmware's own q2 rate
limit acts on the command before it reaches the servo.

Sensor: the AS5047's 14-bit angle (optional quantisation to 2 pi/16384) with optional Gaussian
noise, from a splitmix64 generator whose state lives in the plant context (deterministic for a
seed; no Python or numpy RNG in the loop). The encoder is multi-turn (the board layer unwraps).

Values and the report's ambiguities, resolved (DESIGN.md, "Simulation and SIL")
------------------------------------------------------------------------------
- Wing 220 mm x 200 mm (the report's "cm" is a typo): chord W = 0.22 m (eq. 3.1's width, the
  dimension that |cos q2| foreshortens), span l = 0.20 m (eq. 3.1's length), root at the q1 axis
  (eq. 3.1 integrates r from 0 to l), so d = 0.10 m. Mass 0.1 kg (B.3's lower-right diagonal).
- The 6x6 inertias of B.2-B.3 carry the masses (0.1 kg) on the lower-right diagonal; their stray
  off-diagonal 0.1 is a typo. Their lower-left coupling blocks also have the wrong sign for a
  symmetric inertia (the symmetric form is [[J_o, m p~], [-m p~, m 1]]); we use the symmetric form.
- Servo (B.2, B.4): 0.1 kg, centre of mass 4 mm out along z1, rotational block
  diag(3e-5, 2e-4, 2e-4) kg m^2 at the psi_1 origin (consistent with a homogeneous 143 x 42 x 42 mm
  box, and with B.2's coupling 0.0004 = m c1). Only its x entry enters M (it turns about x only).
- Wing inertia: the homogeneous plate of B.2's own method and the stated size, about its centre:
  J2x = m l^2/12 (chord axis), J2y = m (W^2 + l^2)/12 (plate normal), J2z = m W^2/12 (span axis).
  B.3's printed wing numbers (0.003, 0.002, 0.0005 and a 0.02 coupling) match neither that plate
  nor B.5's centre of mass at the psi_2 origin, so they are not used.
- Gravity: B.19 with z0 pointing up would make q1 = 0 the unstable equilibrium; we take z0 along
  gravity, so V = -m g z0.(H_i^0 P_g^i). g = 9.80665 m/s^2 (standard gravity, as the pendulum).
- Air: rho = 1.204 kg/m^3 (20 °C, sea level); C_D = 1.17 (flat plate normal to the flow, aspect
  ratio about 1). Not in the report.
- q1 motor: a StepperOnline 17HS16-2004S1-class Nema 17 (0.45 N m holding torque at 2.0 A/phase,
  rotor inertia 54 g cm^2): k_t = 0.225 N m/A; one Mechaduino count is 8.6 mA (VREF PWM,
  MECHADUINO.md), so k_t = 1.935e-3 N m/count. The driver's full scale is 255 counts (8-bit PWM,
  ~2.2 A); the firmware limits effort to ±115 counts (~1 A) itself. Bearing/iron-loss damping
  b1 = 1e-4 N m s/rad (a guess: 1 % of the motor's torque at 20 rad/s).
- q1_added_inertia_kg_m2 (signed, 0 by default): what an identified rig's q1 inertia needs beyond
  the servo, the rotor and the homogeneous plate (flaplab_sim.identify); it adds to M11.
- q1 Coulomb (dry) friction f_c (`q1_coulomb_friction_nm`), 0 by default (the placeholder rig
  has none; an identified rig has its own, `flaplab identify`). Smoothed as f_c tanh(q1'/v_c)
  with v_c = COULOMB_SMOOTHING_RAD_S = 0.01 rad/s, so the right-hand side stays continuous for
  RK4 (its slope f_c / v_c is far below 1 / dt at the loop rate).
- Gravity load: m g r = g (m1 c1 + m2 d) = 0.102 N m, i.e. a plant-matched gravity gain of
  52.7 counts (`RigParams.gravity_gain_counts`, passed to sil_create): gravity alone needs at most
  46 % of the ±115-count limit, leaving the rest for the motion.
- q2 servo (DFRobot DSS-M15S, vendor figures): stall torque 15 kg cm = 1.47 N m, no-load speed
  60°/0.16 s = 6.54 rad/s; its inner loop a PD placed at 10 Hz, damping ratio 1, on the wing's
  inertia about its span axis. Gear-train inertia and friction are not modelled (J_q2 = b2 = 0).
- Encoder: 16384 counts/turn; noise 0.01° rms when enabled (of the order of the AS504x transition
  noise). Both off by default: `RigParams(encoder_quantise=True, encoder_noise_rad=...)`.

Tuning note (measured on this model, see `matched_gains`): the stock Mechaduino firmware's gains
(kp 859 counts/rad, ki 74,500 counts/(rad s), kd 2.2 counts s/rad) are tuned for the bare motor;
with this wing on the shaft (M11 ~ 1.4e-3 kg m^2) their integral action needs kd kp > M11 ki / k_t
and the loop limit-cycles at saturation. No Nema 17 torque constant fixes that (it would need
~0.06 N m per count). `matched_gains(params)` gives a PIDF for this rig (triple pole at 6 Hz):
kp ~ 3016 counts/rad, ki ~ 37,900 counts/(rad s), kd ~ 80 counts s/rad, 30 Hz derivative cutoff.
With the derivative on the measurement (as the firmware does it) the loop lags a fast reference
by about kd/kp; at 6 Hz it follows a 1 Hz, 60° flap within ~0.12 rad using < 40 counts, a 0.5 Hz,
30° flap within ~0.01 rad (flaplab_sim.peer, continuous-time).

Numerics and conventions (shared with `flaplab_sim.pendulum`)
-------------------------------------------------------------
Parameters live in the frozen dataclass `RigParams` with units in the field names. The compiled
functions are numba scalar functions (``cache=True``) that take the packed parameter vector
``p = params.packed()`` (a float64 array, indices ``P_*``), because the rig has too many values
for plain float arguments. States are passed as scalars and results returned as tuples: the
per-step path allocates nothing. `rk4_step` is classical fourth-order Runge-Kutta with the inputs
(effort u, servo command) held over the step (zero-order hold), one step per firmware tick.

Plant context (`RigPlant.ctx`, the ``double* ctx`` of firmware/sil/sil_api.h): the packed
parameters (indices ``P_*``, so the context is itself a valid ``p``), then the ``X_*`` state slots
(q1, q2, q1', q2', the RNG state as two 32-bit halves, plant time, last effort applied, last
measurement, the spare normal draw and its flag).
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np
from numba import carray, cfunc, njit, types

# The compiled model: cached, and free of Python's division-by-zero checks (the model never
# divides by a quantity that can be zero: det M > 0, the servo's speed > 0). FMA contraction
# and reciprocal division are allowed; results are deterministic for a build on a machine.
_FASTMATH = {"contract", "arcp"}
_jit = njit(cache=True, error_model="numpy", fastmath=_FASTMATH)
# The per-step path (the model terms, RK4, the sensor and its RNG) is inlined by numba into
# `plant_step`, so the step is one function the optimiser sees whole: no call, status check or
# tuple through memory between its parts (a third faster than calls). `plant_step` itself is not
# inlined: the SIL's cfunc, `RigPlant.step` and the loops below all call that one compiled step,
# so they agree bit for bit (inlined into different callers, FMA contraction could differ).
_jit_inline = njit(cache=True, error_model="numpy", fastmath=_FASTMATH, inline="always")

STANDARD_GRAVITY_M_S2 = 9.80665
COUNT_AMPS = 0.0086  # one Mechaduino VREF count, A (MECHADUINO.md)
AS5047_COUNTS_PER_REV = 16384


#: RigParams fields that may be negative: a servo centre of mass beyond the q1 axis (a counterweight
#: on the arm) lowers the gravity torque; q1_added_inertia_kg_m2 is the identified correction of the
#: q1 inertia to the homogeneous-plate model (a real wing is no plate). Both 0-free in the
#: placeholder.
SIGNED_FIELDS = ("servo_cog_radius_m", "q1_added_inertia_kg_m2")


@dataclass(frozen=True)
class RigParams:
    """Physical parameters of the 2-DoF placeholder rig. See the module docstring for sources."""

    # body 1: the servo on the q1 arm (report B.2, B.4)
    servo_mass_kg: float = 0.1
    servo_cog_radius_m: float = 0.004
    servo_inertia_x_kg_m2: float = 3e-5
    q1_rotor_inertia_kg_m2: float = 54e-7
    q1_added_inertia_kg_m2: float = 0.0
    # body 2: the wing plate (report 3.2, B.3, B.5; 220 mm x 200 mm)
    wing_mass_kg: float = 0.1
    wing_chord_m: float = 0.22
    wing_span_m: float = 0.20
    wing_root_radius_m: float = 0.0
    q2_output_inertia_kg_m2: float = 0.0
    # environment
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    air_density_kg_m3: float = 1.204
    drag_coefficient: float = 1.17
    q1_damping_nm_s_per_rad: float = 1e-4
    q2_damping_nm_s_per_rad: float = 0.0
    q1_coulomb_friction_nm: float = 0.0
    # q1 drive: Nema 17 (0.225 N m/A) on the Mechaduino's A4954 (8.6 mA per count)
    torque_constant_nm_per_count: float = 0.225 * COUNT_AMPS
    effort_saturation_counts: float = 255.0
    # q2 servo: DFRobot DSS-M15S
    q2_servo_stall_torque_nm: float = 1.47
    q2_servo_no_load_speed_rad_s: float = math.radians(60.0) / 0.16
    q2_servo_bandwidth_hz: float = 10.0
    q2_servo_damping_ratio: float = 1.0
    # q1 sensor: AS5047
    encoder_quantise: bool = False
    encoder_counts_per_rev: int = AS5047_COUNTS_PER_REV
    encoder_noise_rad: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "encoder_quantise":
                if not isinstance(value, bool):
                    raise ValueError(f"RigParams.encoder_quantise must be a bool, got {value!r}")
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not math.isfinite(value)
            ):
                raise ValueError(f"RigParams.{f.name} must be a finite number, got {value!r}")
            if value < 0 and f.name not in SIGNED_FIELDS:
                raise ValueError(f"RigParams.{f.name} must be >= 0, got {value!r}")
        for name in (
            "wing_mass_kg",
            "wing_chord_m",
            "wing_span_m",
            "torque_constant_nm_per_count",
            "effort_saturation_counts",
            "q2_servo_no_load_speed_rad_s",
            "q2_servo_bandwidth_hz",
            "encoder_counts_per_rev",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"RigParams.{name} must be > 0, got {getattr(self, name)!r}")

    # ---- derived quantities (SI) ----
    @property
    def wing_cog_radius_m(self) -> float:
        """d: the distance from the q1 axis to the wing's centre of mass (the psi_2 origin)."""
        return self.wing_root_radius_m + 0.5 * self.wing_span_m

    @property
    def wing_inertia_cog_kg_m2(self) -> tuple[float, float, float]:
        """(J2x, J2y, J2z) of the homogeneous plate about its centre, in psi_2."""
        m, w, l = self.wing_mass_kg, self.wing_chord_m, self.wing_span_m
        return (m * l * l / 12.0, m * (w * w + l * l) / 12.0, m * w * w / 12.0)

    @property
    def gravity_torque_nm(self) -> float:
        """m g r: the gravity torque on q1 at 90° (G1 = m g r sin q1)."""
        return self.gravity_m_s2 * (
            self.servo_mass_kg * self.servo_cog_radius_m
            + self.wing_mass_kg * self.wing_cog_radius_m
        )

    @property
    def gravity_gain_counts(self) -> float:
        """The plant-matched gravity compensation gain K_g (u = K_g sin q1 holds any angle)."""
        return self.gravity_torque_nm / self.torque_constant_nm_per_count

    @property
    def drag_torque_coefficient_nm_s2(self) -> float:
        """k_drag of tau_drag = -k_drag |cos q2| q1'|q1'| (eq. 3.1 integrated with the lever
        arm)."""
        r0 = self.wing_root_radius_m
        r1 = r0 + self.wing_span_m
        return (
            self.air_density_kg_m3
            * self.drag_coefficient
            * self.wing_chord_m
            * (r1**4 - r0**4)
            / 8.0
        )

    @property
    def q1_inertia_kg_m2(self) -> tuple[float, float]:
        """M11 at q2 = 0 and at q2 = ±90° (the range of the q1 inertia)."""
        jx, jy, _ = self.wing_inertia_cog_kg_m2
        base = (
            self.servo_inertia_x_kg_m2
            + self.q1_rotor_inertia_kg_m2
            + self.q1_added_inertia_kg_m2
            + self.wing_mass_kg * self.wing_cog_radius_m**2
        )
        return (base + jx, base + jy)

    def packed(self) -> np.ndarray:
        """The parameter vector the compiled functions take (indices P_*)."""
        jx, jy, jz = self.wing_inertia_cog_kg_m2
        m22 = jz + self.q2_output_inertia_kg_m2
        w_s = 2.0 * math.pi * self.q2_servo_bandwidth_hz
        p = np.zeros(N_PARAMS)
        p[P_M11_BASE] = (
            self.servo_inertia_x_kg_m2
            + self.q1_rotor_inertia_kg_m2
            + self.q1_added_inertia_kg_m2
            + self.wing_mass_kg * self.wing_cog_radius_m**2
        )
        p[P_J2X] = jx
        p[P_J2Y] = jy
        p[P_M22] = m22
        p[P_MGR] = self.gravity_torque_nm
        p[P_KDRAG] = self.drag_torque_coefficient_nm_s2
        p[P_B1] = self.q1_damping_nm_s_per_rad
        p[P_B2] = self.q2_damping_nm_s_per_rad
        p[P_KT] = self.torque_constant_nm_per_count
        p[P_USAT] = self.effort_saturation_counts
        p[P_SERVO_KP] = m22 * w_s * w_s
        p[P_SERVO_KD] = 2.0 * self.q2_servo_damping_ratio * m22 * w_s
        p[P_SERVO_TAU] = self.q2_servo_stall_torque_nm
        p[P_SERVO_W0] = self.q2_servo_no_load_speed_rad_s
        p[P_QUANT] = 1.0 if self.encoder_quantise else 0.0
        p[P_LSB] = 2.0 * math.pi / self.encoder_counts_per_rev
        p[P_NOISE] = self.encoder_noise_rad
        p[P_FC] = self.q1_coulomb_friction_nm
        return p

    def with_sensor(self, noise_scale: float) -> RigParams:
        """The AS5047-like sensor: noise_scale 0 = ideal (no quantisation, no noise); s > 0 =
        14-bit quantisation plus s x the default noise (ENCODER_NOISE_RAD)."""
        if not (math.isfinite(noise_scale) and noise_scale >= 0):
            raise ValueError(f"noise scale must be finite and >= 0, got {noise_scale!r}")
        if noise_scale == 0:
            return replace(self, encoder_quantise=False, encoder_noise_rad=0.0)
        return replace(
            self, encoder_quantise=True, encoder_noise_rad=noise_scale * ENCODER_NOISE_RAD
        )

    def as_dict(self) -> dict:
        return asdict(self)


ENCODER_NOISE_RAD = math.radians(0.01)
#: v_c of the smoothed Coulomb friction f_c tanh(q1' / v_c) (rad/s).
COULOMB_SMOOTHING_RAD_S = 0.01

# packed parameter indices
(
    P_M11_BASE,
    P_J2X,
    P_J2Y,
    P_M22,
    P_MGR,
    P_KDRAG,
    P_B1,
    P_B2,
    P_KT,
    P_USAT,
    P_SERVO_KP,
    P_SERVO_KD,
    P_SERVO_TAU,
    P_SERVO_W0,
    P_QUANT,
    P_LSB,
    P_NOISE,
    P_FC,
) = range(18)
N_PARAMS = 18

# plant context: the packed parameters first (so the context itself is the `p` the model
# functions take: no slice, no view on the per-tick path), then the state slots
CTX_PARAMS = 0
(X_Q1, X_Q2, X_Q1D, X_Q2D, X_RNG_HI, X_RNG_LO, X_TIME, X_U, X_MEAS, X_SPARE, X_HAVE_SPARE) = range(
    N_PARAMS, N_PARAMS + 11
)
# sin q1, cos q1, sin q2, cos q2 of the current state, carried from step to step, and the steps
# left before they are taken from libm again (0: at the next step; RigPlant.reset sets 0)
(X_S1, X_C1, X_S2, X_C2, X_TRIG_LEFT) = range(N_PARAMS + 11, N_PARAMS + 16)
CTX_LEN = N_PARAMS + 16
#: plant_step takes sin/cos of the state from libm every this many steps; in between it turns
#: the previous ones by the step's angle increments (angle addition, as inside a step), so a step
#: calls no trigonometric function. The carried values stay within ~1e-14 of libm's.
TRIG_RESYNC_STEPS = 64


# ------------------------------------------------------------------------------------------------
# model terms. Each is written once on precomputed sines/cosines (the `_..._sc` functions, what
# `rhs` calls: three trigonometric calls per evaluation) and exposed on angles for everyone else.
@_jit_inline
def _mass_matrix_sc(s2, p):
    m11 = p[P_M11_BASE] + p[P_J2X] + (p[P_J2Y] - p[P_J2X]) * s2 * s2
    return m11, 0.0, 0.0, p[P_M22]


@_jit_inline
def _coriolis_matrix_sc(s2, c2, q1d, q2d, p):
    h = (p[P_J2Y] - p[P_J2X]) * 2.0 * s2 * c2  # dM11/dq2 = (J2y - J2x) sin 2q2
    return 0.5 * h * q2d, 0.5 * h * q1d, -0.5 * h * q1d, 0.0


@_jit_inline
def _gravity_vector_sc(s1, p):
    return p[P_MGR] * s1, 0.0


@_jit_inline
def _drag_torque_sc(c2, q1d, p):
    return -p[P_KDRAG] * abs(c2) * q1d * abs(q1d)


@_jit
def mass_matrix(q2, p):
    """M(q) (kg m^2) as (M11, M12, M21, M22). Depends on q2 only."""
    return _mass_matrix_sc(math.sin(q2), p)


@_jit
def coriolis_matrix(q2, q1d, q2d, p):
    """C(q, q') from the Christoffel symbols of M, as (C11, C12, C21, C22) (kg m^2/s)."""
    return _coriolis_matrix_sc(math.sin(q2), math.cos(q2), q1d, q2d, p)


@_jit
def gravity_vector(q1, p):
    """G(q) = dV/dq (N m) as (G1, G2)."""
    return _gravity_vector_sc(math.sin(q1), p)


@_jit
def potential_energy(q1, p):
    """V(q) (J), zero at rest hanging (q1 = 0)."""
    return p[P_MGR] * (1.0 - math.cos(q1))


@_jit
def kinetic_energy(q2, q1d, q2d, p):
    """1/2 q'^T M q' (J)."""
    m11, m12, m21, m22 = mass_matrix(q2, p)
    return 0.5 * (m11 * q1d * q1d + (m12 + m21) * q1d * q2d + m22 * q2d * q2d)


@_jit
def energy(q1, q2, q1d, q2d, p):
    """Mechanical energy (J)."""
    return kinetic_energy(q2, q1d, q2d, p) + potential_energy(q1, p)


@_jit
def drag_torque(q2, q1d, p):
    """Wing drag torque on q1 (N m), eq. 3.1 integrated over r dF: opposes q1'."""
    return _drag_torque_sc(math.cos(q2), q1d, p)


@_jit_inline
def coulomb_friction_torque(q1d, p):
    """The q1 dry friction (N m, opposing q1'): f_c tanh(q1' / v_c),
    v_c = COULOMB_SMOOTHING_RAD_S."""
    return p[P_FC] * math.tanh(q1d * (1.0 / COULOMB_SMOOTHING_RAD_S))


@_jit_inline
def motor_torque(u_counts, p):
    """q1 motor torque (N m) for effort u: torque constant x effort, saturated at the driver."""
    u = u_counts
    lim = p[P_USAT]
    if u > lim:
        u = lim
    elif u < -lim:
        u = -lim
    return p[P_KT] * u


@_jit_inline
def servo_torque(q2_cmd, q2, q2d, p):
    """The q2 hobby servo (N m): PD position loop, torque within the motor's torque-speed line."""
    tau = p[P_SERVO_KP] * (q2_cmd - q2) - p[P_SERVO_KD] * q2d
    ts = p[P_SERVO_TAU]
    r = q2d / p[P_SERVO_W0]
    hi = ts * (1.0 - r)
    lo = -ts * (1.0 + r)
    if hi > ts:
        hi = ts
    if lo < -ts:
        lo = -ts
    if tau > hi:
        tau = hi
    if tau < lo:
        tau = lo
    return tau


@_jit_inline
def _accelerations_sc(s1, s2, c2, q1d, q2d, tau1, tau2, p):
    m11, m12, m21, m22 = _mass_matrix_sc(s2, p)
    c11, c12, c21, c22 = _coriolis_matrix_sc(s2, c2, q1d, q2d, p)
    g1, g2 = _gravity_vector_sc(s1, p)
    f1 = tau1 + _drag_torque_sc(c2, q1d, p) - p[P_B1] * q1d
    if p[P_FC] != 0.0:  # the placeholder rig has none: no tanh on its per-tick path
        f1 -= coulomb_friction_torque(q1d, p)
    f1 = f1 - (c11 * q1d + c12 * q2d) - g1
    f2 = tau2 - p[P_B2] * q2d - (c21 * q1d + c22 * q2d) - g2
    det = m11 * m22 - m12 * m21
    return (m22 * f1 - m12 * f2) / det, (m11 * f2 - m21 * f1) / det


@_jit
def accelerations(q1, q2, q1d, q2d, tau1, tau2, p):
    """q'' from M q'' = tau + drag + friction - C q' - G for actuator torques (tau1, tau2)."""
    return _accelerations_sc(math.sin(q1), math.sin(q2), math.cos(q2), q1d, q2d, tau1, tau2, p)


@_jit_inline
def _rhs_sc(s1, s2, c2, q2, q1d, q2d, u_counts, q2_cmd, p):
    tau1 = motor_torque(u_counts, p)
    tau2 = servo_torque(q2_cmd, q2, q2d, p)
    return _accelerations_sc(s1, s2, c2, q1d, q2d, tau1, tau2, p)


@_jit
def rhs(q1, q2, q1d, q2d, u_counts, q2_cmd, p):
    """State derivative (q1', q2', q1'', q2'') under effort u (counts) and servo command (rad)."""
    a1, a2 = _rhs_sc(math.sin(q1), math.sin(q2), math.cos(q2), q2, q1d, q2d, u_counts, q2_cmd, p)
    return q1d, q2d, a1, a2


_SMALL_ANGLE_RAD = 0.02


@_jit_inline
def _sincos_shift(x, s, c, d):
    """(sin(x + d), cos(x + d)) from s = sin x, c = cos x by the angle-addition formulas, with
    sin d and cos d from their Taylor series when |d| < 0.02 rad (truncation below 1e-18), else
    from libm. The RK4 stages of one tick move the angles by far less than that, so a step costs
    four libm calls instead of twelve; the values are those of sin/cos to rounding."""
    if abs(d) >= _SMALL_ANGLE_RAD:
        return math.sin(x + d), math.cos(x + d)
    d2 = d * d
    sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
    cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)))
    return s * cd + c * sd, c * cd - s * sd


@_jit
def rk4_step(q1, q2, q1d, q2d, u_counts, q2_cmd, dt, p):
    """One classical RK4 step of length dt (s), inputs held. Returns the new (q1, q2, q1', q2')."""
    return _rk4_step_sc(
        q1,
        q2,
        q1d,
        q2d,
        math.sin(q1),
        math.cos(q1),
        math.sin(q2),
        math.cos(q2),
        u_counts,
        q2_cmd,
        dt,
        p,
    )


@_jit_inline
def _rk4_step_sc(q1, q2, q1d, q2d, s1, c1, s2, c2, u_counts, q2_cmd, dt, p):
    """rk4_step on the state's sines and cosines, given."""
    h = 0.5 * dt
    k1c, k1d = _rhs_sc(s1, s2, c2, q2, q1d, q2d, u_counts, q2_cmd, p)
    k1a, k1b = q1d, q2d
    a, _ = _sincos_shift(q1, s1, c1, h * k1a)
    b, bc = _sincos_shift(q2, s2, c2, h * k1b)
    k2a, k2b = q1d + h * k1c, q2d + h * k1d
    k2c, k2d = _rhs_sc(a, b, bc, q2 + h * k1b, k2a, k2b, u_counts, q2_cmd, p)
    a, _ = _sincos_shift(q1, s1, c1, h * k2a)
    b, bc = _sincos_shift(q2, s2, c2, h * k2b)
    k3a, k3b = q1d + h * k2c, q2d + h * k2d
    k3c, k3d = _rhs_sc(a, b, bc, q2 + h * k2b, k3a, k3b, u_counts, q2_cmd, p)
    a, _ = _sincos_shift(q1, s1, c1, dt * k3a)
    b, bc = _sincos_shift(q2, s2, c2, dt * k3b)
    k4a, k4b = q1d + dt * k3c, q2d + dt * k3d
    k4c, k4d = _rhs_sc(a, b, bc, q2 + dt * k3b, k4a, k4b, u_counts, q2_cmd, p)
    w = dt / 6.0
    return (
        q1 + w * (k1a + 2.0 * k2a + 2.0 * k3a + k4a),
        q2 + w * (k1b + 2.0 * k2b + 2.0 * k3b + k4b),
        q1d + w * (k1c + 2.0 * k2c + 2.0 * k3c + k4c),
        q2d + w * (k1d + 2.0 * k2d + 2.0 * k3d + k4d),
    )


# ------------------------------------------------------------------------------------------------
# sensor and the RNG in the context
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)


@_jit_inline
def _splitmix64(state):
    """(new_state, output) of splitmix64."""
    s = state + _GOLDEN
    z = s
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return s, z ^ (z >> np.uint64(31))


@_jit_inline
def _normal(ctx):
    """One standard normal draw from the context's RNG (Box-Muller; the pair's second value is
    kept in the context for the next draw)."""
    if ctx[X_HAVE_SPARE] != 0.0:
        ctx[X_HAVE_SPARE] = 0.0
        return ctx[X_SPARE]
    state = (np.uint64(ctx[X_RNG_HI]) << np.uint64(32)) | np.uint64(ctx[X_RNG_LO])
    s, a = _splitmix64(state)
    s, b = _splitmix64(s)
    ctx[X_RNG_HI] = float(s >> np.uint64(32))  # two exact 32-bit halves in doubles
    ctx[X_RNG_LO] = float(s & np.uint64(0xFFFFFFFF))
    u1 = ((a >> np.uint64(11)) + np.uint64(1)) * (1.0 / 9007199254740992.0)  # (0, 1]
    u2 = (b >> np.uint64(11)) * (1.0 / 9007199254740992.0)
    r = math.sqrt(-2.0 * math.log(u1))
    t = 2.0 * math.pi * u2
    ctx[X_SPARE] = r * math.sin(t)
    ctx[X_HAVE_SPARE] = 1.0
    return r * math.cos(t)


@_jit_inline
def measure_q1(ctx):
    """The encoder reading of the context's current q1 (rad), with its noise and quantisation."""
    q = ctx[X_Q1]
    sigma = ctx[P_NOISE]
    if sigma > 0.0:
        q += sigma * _normal(ctx)
    if ctx[P_QUANT] != 0.0:
        lsb = ctx[P_LSB]
        q = math.floor(q / lsb + 0.5) * lsb
    return q


@_jit
def plant_step(ctx, u_counts, q2_cmd_rad, dt_s):
    """Advance the plant in ctx one step (RK4, inputs held) and return the new q1 measurement."""
    q1, q2 = ctx[X_Q1], ctx[X_Q2]
    if ctx[X_TRIG_LEFT] <= 0.0:
        s1, c1, s2, c2 = math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
        ctx[X_TRIG_LEFT] = TRIG_RESYNC_STEPS
    else:
        s1, c1, s2, c2 = ctx[X_S1], ctx[X_C1], ctx[X_S2], ctx[X_C2]
    q1n, q2n, q1d, q2d = _rk4_step_sc(
        q1, q2, ctx[X_Q1D], ctx[X_Q2D], s1, c1, s2, c2, u_counts, q2_cmd_rad, dt_s, ctx
    )
    ctx[X_S1], ctx[X_C1] = _sincos_shift(q1, s1, c1, q1n - q1)
    ctx[X_S2], ctx[X_C2] = _sincos_shift(q2, s2, c2, q2n - q2)
    ctx[X_TRIG_LEFT] -= 1.0
    ctx[X_Q1] = q1n
    ctx[X_Q2] = q2n
    ctx[X_Q1D] = q1d
    ctx[X_Q2D] = q2d
    ctx[X_TIME] += dt_s
    ctx[X_U] = u_counts
    m = measure_q1(ctx)
    ctx[X_MEAS] = m
    return m


_PLANT_SIG = types.void(
    types.CPointer(types.float64),
    types.float64,
    types.float64,
    types.float64,
    types.CPointer(types.float64),
)


# numba's stubs leave nopython out of the options cfunc takes (its own docstring passes it)
@cfunc(_PLANT_SIG, cache=True, nopython=True, error_model="numpy", fastmath=_FASTMATH)  # type: ignore[call-arg]
def plant_step_cfunc(ctx_ptr, u_counts, q2_cmd_rad, dt_s, q1_meas_ptr):
    """The sil_plant_step_fn of firmware/sil/sil_api.h: `plant_step` on a raw context pointer."""
    ctx = carray(ctx_ptr, (CTX_LEN,))
    q1_meas_ptr[0] = plant_step(ctx, u_counts, q2_cmd_rad, dt_s)


@_jit
def run_open_loop(ctx, u_counts, q2_cmd_rad, dt_s, q1_meas_out):
    """Apply the input sequences one plant step each (for tests and scripts); write measurements."""
    for k in range(u_counts.shape[0]):
        q1_meas_out[k] = plant_step(ctx, u_counts[k], q2_cmd_rad[k], dt_s)


@_jit
def run_gravity_compensation(ctx, gravity_gain_counts, q2_cmd_rad, dt_s, steps, q1_out):
    """Gravity compensation alone (u = K_g sin q1_meas, no PID) for `steps` plant steps."""
    m = ctx[X_MEAS]
    for k in range(steps):
        m = plant_step(ctx, gravity_gain_counts * math.sin(m), q2_cmd_rad, dt_s)
        q1_out[k] = ctx[X_Q1]


def seed_bits(seed: int) -> np.uint64:
    """The RNG state for a seed (any int; scrambled by one splitmix64 round)."""
    s = np.uint64(int(seed) & 0xFFFFFFFFFFFFFFFF)
    return np.uint64(_splitmix64(s)[1])


class RigPlant:
    """One simulated rig: the context array (state, RNG, parameters) the compiled step works on.

    `ctx_pointer` is what sil_create takes as its plant_ctx; keep this object alive as long as a
    device uses it. `step` is the same compiled `plant_step` from Python (for tests and scripts).
    """

    def __init__(
        self,
        params: RigParams | None = None,
        *,
        seed: int = 0,
        q1_rad: float = 0.0,
        q2_rad: float = 0.0,
        q1d_rad_s: float = 0.0,
        q2d_rad_s: float = 0.0,
    ) -> None:
        self.params = params or RigParams()
        self.seed = int(seed)
        self.ctx = np.zeros(CTX_LEN)
        self.ctx[:N_PARAMS] = self.params.packed()
        self.reset(q1_rad, q2_rad, q1d_rad_s, q2d_rad_s)

    def reset(
        self,
        q1_rad: float = 0.0,
        q2_rad: float = 0.0,
        q1d_rad_s: float = 0.0,
        q2d_rad_s: float = 0.0,
    ) -> None:
        """Set the physical state, reseed the sensor RNG and clear the plant clock."""
        for v in (q1_rad, q2_rad, q1d_rad_s, q2d_rad_s):
            if not math.isfinite(v):
                raise ValueError(f"plant state must be finite, got {v!r}")
        self.ctx[X_Q1], self.ctx[X_Q2] = q1_rad, q2_rad
        self.ctx[X_Q1D], self.ctx[X_Q2D] = q1d_rad_s, q2d_rad_s
        bits = int(seed_bits(self.seed))
        self.ctx[X_RNG_HI], self.ctx[X_RNG_LO] = float(bits >> 32), float(bits & 0xFFFFFFFF)
        self.ctx[X_TIME] = 0.0
        self.ctx[X_U] = 0.0
        self.ctx[X_SPARE] = 0.0
        self.ctx[X_HAVE_SPARE] = 0.0
        self.ctx[X_TRIG_LEFT] = 0.0  # sin/cos of the new state from libm at the next step
        self.ctx[X_MEAS] = measure_q1(self.ctx)

    @property
    def p(self) -> np.ndarray:
        return self.ctx[:N_PARAMS]

    @property
    def state(self) -> tuple[float, float, float, float]:
        """(q1_rad, q2_rad, q1d_rad_s, q2d_rad_s)."""
        c = self.ctx
        return float(c[X_Q1]), float(c[X_Q2]), float(c[X_Q1D]), float(c[X_Q2D])

    @property
    def q1_meas_rad(self) -> float:
        return float(self.ctx[X_MEAS])

    @property
    def time_s(self) -> float:
        return float(self.ctx[X_TIME])

    @property
    def ctx_pointer(self):
        return self.ctx.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def step(self, u_counts: float, q2_cmd_rad: float, dt_s: float) -> float:
        return float(plant_step(self.ctx, float(u_counts), float(q2_cmd_rad), float(dt_s)))

    def energy_j(self) -> float:
        return float(energy(*self.state, self.p))


def matched_gains(
    params: RigParams | None = None, bandwidth_hz: float = 6.0, d_cutoff_hz: float = 30.0
) -> dict[str, float]:
    """PIDF gains (the firmware's config units) that track this rig: a triple closed-loop pole at
    2 pi bandwidth_hz on the q1 inertia at q2 = 0 (J s^3 + k_t (kd s^2 + kp s + ki) = J (s + w)^3),
    plus the plant-matched gravity gain. Keys are the SET_CONFIG field names."""
    params = params or RigParams()
    j = params.q1_inertia_kg_m2[0]
    kt = params.torque_constant_nm_per_count
    w = 2.0 * math.pi * bandwidth_hz
    return {
        "kp_counts_per_rad": 3.0 * j * w * w / kt,
        "ki_counts_per_rad_s": j * w**3 / kt,
        "kd_counts_s_per_rad": 3.0 * j * w / kt,
        "d_cutoff_hz": float(d_cutoff_hz),
        "gravity_gain_counts": params.gravity_gain_counts,
    }
