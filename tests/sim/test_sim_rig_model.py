"""The 2-DoF rig model (flaplab_sim.rig): physics invariants, the report's method, solve_ivp."""

from __future__ import annotations

import ctypes
import importlib.util
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from flaplab_sim import rig

DT = 1.0 / 6500.0
P = rig.RigParams()
p = P.packed()
RNG = np.random.default_rng(20261214)
RANDOM_Q = RNG.uniform(-2 * math.pi, 2 * math.pi, size=(200, 2))
RANDOM_QD = RNG.uniform(-20.0, 20.0, size=(200, 2))


def m_of(q2, params=p):
    m11, m12, m21, m22 = rig.mass_matrix(q2, params)
    return np.array([[m11, m12], [m21, m22]])


def c_of(q2, q1d, q2d, params=p):
    c11, c12, c21, c22 = rig.coriolis_matrix(q2, q1d, q2d, params)
    return np.array([[c11, c12], [c21, c22]])


# ---- the report's method, in numpy, as an independent reference ----------------------------
def _skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def _adjoint(R, o):
    ad = np.zeros((6, 6))
    ad[:3, :3] = R
    ad[3:, :3] = _skew(o) @ R
    ad[3:, 3:] = R
    return ad


def _inertia6(m, pc, jo):
    i6 = np.zeros((6, 6))
    i6[:3, :3] = jo
    i6[:3, 3:] = m * _skew(pc)
    i6[3:, :3] = -m * _skew(pc)
    i6[3:, 3:] = m * np.eye(3)
    return i6


def reference_mass_matrix(q1, q2, params: rig.RigParams):
    """M = sum_i J_i^T Ad_{H_0^i}^T I_i Ad_{H_0^i} J_i (report B.6-B.14) with the symmetric 6x6
    inertias of B.2 (servo) and of the 220 x 200 mm plate (wing)."""
    c, s = math.cos(q1), math.sin(q1)
    r10 = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    r21 = np.array([[math.cos(q2), -math.sin(q2), 0], [math.sin(q2), math.cos(q2), 0], [0, 0, 1]])
    z1 = r10 @ np.array([0, 0, 1.0])
    jac = np.zeros((6, 2))
    jac[0, 0] = 1.0
    jac[:3, 1] = z1
    jac1 = jac.copy()
    jac1[:, 1] = 0.0
    ad01 = _adjoint(r10.T, np.zeros(3))
    r20 = r10 @ r21
    o2 = r10 @ np.array([0, 0, params.wing_cog_radius_m])
    ad02 = _adjoint(r20.T, -r20.T @ o2)
    servo_j = np.diag([params.servo_inertia_x_kg_m2 + params.q1_rotor_inertia_kg_m2, 2e-4, 2e-4])
    i1 = _inertia6(params.servo_mass_kg, np.array([0, 0, params.servo_cog_radius_m]), servo_j)
    i2 = _inertia6(params.wing_mass_kg, np.zeros(3), np.diag(params.wing_inertia_cog_kg_m2))
    return jac1.T @ ad01.T @ i1 @ ad01 @ jac1 + jac.T @ ad02.T @ i2 @ ad02 @ jac


def test_mass_matrix_is_the_reports_jacobian_adjoint_inertia_product():
    for q1, q2 in RANDOM_Q[:50]:
        np.testing.assert_allclose(
            m_of(q2), reference_mass_matrix(q1, q2, P), rtol=1e-12, atol=1e-15
        )


@pytest.mark.slow
def test_closed_forms_match_the_sympy_derivation():
    sp = pytest.importorskip("sympy")  # dev tool; sympy is not a runtime dependency

    path = Path(__file__).resolve().parents[2] / "sim" / "tools" / "derive_rig.py"
    spec = importlib.util.spec_from_file_location("derive_rig", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    M, C, G, V, _ = mod.derive()
    syms = {s.name: s for s in (M.free_symbols | C.free_symbols | G.free_symbols | V.free_symbols)}
    jx, jy, jz = P.wing_inertia_cog_kg_m2
    values = {
        "m1": P.servo_mass_kg,
        "c1": P.servo_cog_radius_m,
        "J1x": P.servo_inertia_x_kg_m2 + P.q1_rotor_inertia_kg_m2,
        "J1y": 2e-4,
        "J1z": 2e-4,
        "m2": P.wing_mass_kg,
        "d": P.wing_cog_radius_m,
        "J2x": jx,
        "J2y": jy,
        "J2z": jz,
        "g": P.gravity_m_s2,
    }
    subs = {syms[k]: v for k, v in values.items() if k in syms}
    args = [syms[n] for n in ("q1", "q2", "q1d", "q2d")]
    fM, fC, fG, fV = (sp.lambdify(args, X.subs(subs), "numpy") for X in (M, C, G, V))
    for (q1, q2), (q1d, q2d) in zip(RANDOM_Q[:40], RANDOM_QD[:40], strict=False):
        np.testing.assert_allclose(
            m_of(q2), np.array(fM(q1, q2, q1d, q2d), float), rtol=1e-12, atol=1e-15
        )
        np.testing.assert_allclose(
            c_of(q2, q1d, q2d), np.array(fC(q1, q2, q1d, q2d), float), rtol=1e-12, atol=1e-14
        )
        np.testing.assert_allclose(
            rig.gravity_vector(q1, p),
            np.array(fG(q1, q2, q1d, q2d), float).ravel(),
            rtol=1e-12,
            atol=1e-14,
        )
        # V up to its constant: the model's is zero at rest hanging
        assert rig.potential_energy(q1, p) == pytest.approx(
            float(fV(q1, q2, q1d, q2d)) - float(fV(0, 0, 0, 0)), rel=1e-12, abs=1e-14
        )


@pytest.mark.parametrize(
    "params",
    [
        P,
        replace(P, wing_root_radius_m=0.05, wing_mass_kg=0.3),
        replace(P, q2_output_inertia_kg_m2=1e-3),
    ],
)
def test_mass_matrix_is_symmetric_positive_definite_over_random_q(params):
    pk = params.packed()
    for _, q2 in RANDOM_Q:
        m = m_of(q2, pk)
        assert np.array_equal(m, m.T)
        assert np.all(np.linalg.eigvalsh(m) > 0)


def test_mdot_minus_2c_is_skew_symmetric():
    eps = 1e-6
    for (_q1, q2), (q1d, q2d) in zip(RANDOM_Q, RANDOM_QD, strict=True):
        mdot = (m_of(q2 + eps * q2d) - m_of(q2 - eps * q2d)) / (2 * eps)  # dM/dt = dM/dq2 q2'
        n = mdot - 2 * c_of(q2, q1d, q2d)
        assert np.max(np.abs(n + n.T)) < 1e-9 * max(1.0, np.max(np.abs(mdot)))


def test_gravity_is_the_gradient_of_the_potential():
    eps = 1e-6
    for q1, _q2 in RANDOM_Q[:50]:
        g1, g2 = rig.gravity_vector(q1, p)
        dv = (rig.potential_energy(q1 + eps, p) - rig.potential_energy(q1 - eps, p)) / (2 * eps)
        assert g1 == pytest.approx(dv, rel=1e-7, abs=1e-12)
        assert g2 == 0.0  # the wing's centre of mass is on the q2 axis


def test_energy_is_conserved_without_damping_and_input():
    free = replace(
        P,
        drag_coefficient=0.0,
        q1_damping_nm_s_per_rad=0.0,
        q2_damping_nm_s_per_rad=0.0,
        q2_servo_stall_torque_nm=0.0,
    )
    pf = free.packed()
    for q1, q2, q1d, q2d in [(0.3, 0.2, 4.0, 3.0), (2.5, -1.0, -6.0, 8.0), (0.0, 0.7, 12.0, -2.0)]:
        state = (q1, q2, q1d, q2d)
        e0 = rig.energy(*state, pf)
        plant = rig.RigPlant(free, q1_rad=q1, q2_rad=q2, q1d_rad_s=q1d, q2d_rad_s=q2d)
        n = int(round(10.0 / DT))
        meas = np.empty(n)
        rig.run_open_loop(plant.ctx, np.zeros(n), np.zeros(n), DT, meas)
        drift = abs(plant.energy_j() - e0) / e0
        assert drift < 1e-6, drift
        assert plant.state[3] != q2d  # q2 and q1 exchanged energy: the coupling was exercised


def _piecewise_inputs(duration_s, segment_s):
    t = np.arange(0.0, duration_s, segment_s)
    u = 70.0 * np.sin(2 * math.pi * 1.3 * t) + 20.0 * np.cos(2 * math.pi * 3.1 * t)
    q2c = 0.8 * np.sin(2 * math.pi * 0.7 * t)
    return u, q2c


def test_plant_steps_agree_with_solve_ivp_over_3_s():
    segment_s = 0.01
    ticks = int(round(segment_s / DT))
    dt = segment_s / ticks
    u, q2c = _piecewise_inputs(3.0, segment_s)
    plant = rig.RigPlant(P, q1_rad=0.2)
    y = np.array(plant.state)
    worst = 0.0
    for uk, qk in zip(u, q2c, strict=False):
        sol = solve_ivp(
            lambda t, x, uk=uk, qk=qk: rig.rhs(x[0], x[1], x[2], x[3], uk, qk, p),
            (0.0, segment_s),
            y,
            method="DOP853",
            rtol=1e-10,
            atol=1e-12,
        )
        y = sol.y[:, -1]
        n = np.empty(ticks)
        rig.run_open_loop(plant.ctx, np.full(ticks, uk), np.full(ticks, qk), dt, n)
        worst = max(worst, abs(plant.state[0] - y[0]), abs(plant.state[1] - y[1]))
    assert worst < 1e-6, worst
    assert abs(y[0] - 0.2) > 0.1  # it moved


@pytest.mark.parametrize("q1_0", [-math.pi / 2, math.pi / 2, 0.0, 0.4, -1.2, 2.0, -2.9, 3.1])
@pytest.mark.parametrize("q2_cmd", [0.0, 0.9])
def test_gravity_compensation_alone_holds_any_angle(q1_0, q2_cmd):
    plant = rig.RigPlant(P, q1_rad=q1_0, q2_rad=q2_cmd)
    n = 6500
    out = np.empty(n)
    rig.run_gravity_compensation(plant.ctx, P.gravity_gain_counts, q2_cmd, DT, n, out)
    assert np.max(np.abs(out - q1_0)) < 1e-9
    assert abs(P.gravity_gain_counts * math.sin(q1_0)) <= 115.0


def test_gravity_needs_well_under_the_stock_effort_limit():
    assert 30.0 < P.gravity_gain_counts < 0.6 * 115.0


def test_without_compensation_the_wing_falls_back_to_hanging():
    plant = rig.RigPlant(P, q1_rad=math.pi / 2)
    n = 6500 * 20
    meas = np.empty(n)
    rig.run_open_loop(plant.ctx, np.zeros(n), np.zeros(n), DT, meas)
    assert abs(plant.state[0]) < 0.2 and abs(meas).max() > 1.5


def test_drag_torque_is_the_integral_of_r_dF_opposing_q1_velocity():
    q1d = 7.0
    for q2 in (0.0, 0.5, -1.2, math.pi / 2):
        area_per_r = P.wing_chord_m * abs(math.cos(q2))
        expect, _ = quad(
            lambda r, area_per_r=area_per_r: (
                r * 0.5 * P.air_density_kg_m3 * P.drag_coefficient * area_per_r * (r * q1d) ** 2
            ),
            P.wing_root_radius_m,
            P.wing_root_radius_m + P.wing_span_m,
        )
        assert rig.drag_torque(q2, q1d, p) == pytest.approx(-expect, rel=1e-12, abs=1e-15)
        assert rig.drag_torque(q2, -q1d, p) == pytest.approx(expect, rel=1e-12, abs=1e-15)
    assert rig.drag_torque(0.3, 0.0, p) == 0.0


def test_motor_torque_is_torque_constant_times_saturated_effort():
    kt = P.torque_constant_nm_per_count
    assert rig.motor_torque(100.0, p) == pytest.approx(100.0 * kt)
    assert rig.motor_torque(-40.0, p) == pytest.approx(-40.0 * kt)
    assert rig.motor_torque(1e4, p) == pytest.approx(P.effort_saturation_counts * kt)
    assert rig.motor_torque(-1e4, p) == pytest.approx(-P.effort_saturation_counts * kt)


def test_servo_follows_a_step_within_its_speed_and_torque_limits():
    plant = rig.RigPlant(P)
    n = 6500
    q2 = np.empty(n)
    q2d = np.empty(n)
    for k in range(n):
        plant.step(0.0, math.pi / 2, DT)
        q2[k], q2d[k] = plant.state[1], plant.state[3]
    assert np.max(np.abs(q2d)) <= P.q2_servo_no_load_speed_rad_s + 1e-9
    assert np.max(np.abs(q2d)) > 0.8 * P.q2_servo_no_load_speed_rad_s  # speed-limited move
    assert abs(q2[-1] - math.pi / 2) < 1e-3
    t90 = np.argmax(q2 > 0.9 * math.pi / 2) * DT
    assert 0.9 * (0.9 * math.pi / 2) / P.q2_servo_no_load_speed_rad_s < t90 < 0.5
    for q2c, q, qd in [(1.0, 0.0, 0.0), (-1.0, 0.0, 3.0), (1.0, 0.0, 6.0), (0.0, 1.0, -6.5)]:
        tau = rig.servo_torque(q2c, q, qd, p)
        assert abs(tau) <= P.q2_servo_stall_torque_nm
        assert tau <= P.q2_servo_stall_torque_nm * (1 - qd / P.q2_servo_no_load_speed_rad_s) + 1e-12


def test_quantised_sensor_reads_multiples_of_the_14_bit_lsb():
    lsb = 2 * math.pi / 16384
    plant = rig.RigPlant(replace(P, encoder_quantise=True), q1_rad=0.123456)
    m = plant.step(0.0, 0.0, DT)
    assert m / lsb == pytest.approx(round(m / lsb), abs=1e-9)
    assert abs(m - plant.state[0]) <= lsb / 2 + 1e-15


def test_sensor_noise_is_deterministic_for_a_seed_and_has_its_stated_spread():
    noisy = P.with_sensor(1.0)
    assert noisy.encoder_quantise and noisy.encoder_noise_rad == rig.ENCODER_NOISE_RAD

    def readings(seed):
        plant = rig.RigPlant(replace(noisy, encoder_quantise=False), seed=seed, q1_rad=0.5)
        return np.array([plant.step(0.0, 0.0, 0.0) for _ in range(20000)])  # dt 0: plant frozen

    a, b, c = readings(7), readings(7), readings(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.std(a - 0.5) == pytest.approx(rig.ENCODER_NOISE_RAD, rel=0.05)
    assert abs(np.mean(a - 0.5)) < 4 * rig.ENCODER_NOISE_RAD / math.sqrt(a.size)
    ideal = P.with_sensor(0.0)
    assert not ideal.encoder_quantise and ideal.encoder_noise_rad == 0.0


def test_the_cfunc_plant_step_is_the_same_step_through_a_c_pointer():
    proto = ctypes.CFUNCTYPE(
        None,
        ctypes.POINTER(ctypes.c_double),
        ctypes.c_double,
        ctypes.c_double,
        ctypes.c_double,
        ctypes.POINTER(ctypes.c_double),
    )
    fn = proto(rig.plant_step_cfunc.address)
    a = rig.RigPlant(P.with_sensor(1.0), seed=3, q1_rad=0.2)
    b = rig.RigPlant(P.with_sensor(1.0), seed=3, q1_rad=0.2)
    out = ctypes.c_double()
    for k in range(200):
        u, q2c = 50.0 * math.sin(k / 30), 0.5 * math.cos(k / 50)
        fn(a.ctx_pointer, u, q2c, DT, ctypes.byref(out))
        m = b.step(u, q2c, DT)
        assert out.value == m
    assert np.array_equal(a.ctx, b.ctx)


@pytest.mark.parametrize(
    "field, value",
    [
        ("wing_mass_kg", 0.0),
        ("wing_span_m", -0.1),
        ("drag_coefficient", float("nan")),
        ("encoder_quantise", 1),
        ("torque_constant_nm_per_count", float("inf")),
    ],
)
def test_bad_parameters_are_refused_with_the_field_named(field, value):
    with pytest.raises(ValueError, match=field):
        replace(P, **{field: value})


def test_matched_gains_place_a_stable_loop_and_stock_gains_do_not():
    def poles(kp, ki, kd, j):
        wc = 2 * math.pi * 30.0
        kt = P.torque_constant_nm_per_count
        # J s^2 (s (s + wc)) + kt (kp s (s + wc) + ki (s + wc) + kd wc s^2)
        ch = np.polyadd(
            np.polymul([j, 0, 0], [1, wc, 0]),
            kt
            * (
                np.polyadd(
                    np.polyadd(kp * np.array([1, wc, 0]), ki * np.array([1, wc])),
                    kd * wc * np.array([1, 0, 0]),
                )
            ),
        )
        return np.roots(ch)

    g = rig.matched_gains(P)
    for j in P.q1_inertia_kg_m2:
        assert np.all(
            poles(
                g["kp_counts_per_rad"], g["ki_counts_per_rad_s"], g["kd_counts_s_per_rad"], j
            ).real
            < 0
        )
        assert np.any(poles(859.0, 74485.0, 2.2, j).real > 0)
    assert g["gravity_gain_counts"] == P.gravity_gain_counts
