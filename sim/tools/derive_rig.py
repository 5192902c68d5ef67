"""Offline derivation of the 2-DoF rig's M, C, G (report appendix B) with sympy.

Run:  .venv/bin/python sim/tools/derive_rig.py
It prints the closed forms that sim/flaplab_sim/rig.py implements by hand as plain code (sympy is
not a runtime dependency of flaplab_sim). The method is the report's: M_i = J^T Ad^T I_i Ad J
(B.6) with the geometric Jacobian of B.8, the adjoint of B.10 and the 6x6 inertias of B.2-B.3;
C from the Christoffel symbols (B.15-B.16); G = dV/dq (B.17-B.20).

Conventions (Stramigioli's, as the report): twist T = (omega, v), Ad_H = [[R, 0], [p~ R, R]] for
H = [[R, p], [0, 1]] mapping psi_i coordinates to psi_j; 6x6 inertia at a frame origin
I = [[J_o, m p_c~], [-m p_c~, m 1]] for a body with mass m, centre of mass p_c and rotational
inertia J_o about the frame origin. z0 points along gravity (down), so V = -m g (0 0 1 0) H_i^0
P_g^i
and q1 = 0 (wing hanging) is the stable equilibrium.
"""

from __future__ import annotations

import sympy as sp


def skew(v):
    return sp.Matrix([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def adjoint(R, p):
    Z = sp.zeros(3, 3)
    top = R.row_join(Z)
    bottom = (skew(p) * R).row_join(R)
    return top.col_join(bottom)


def inertia6(m, pc, Jo):
    top = Jo.row_join(m * skew(pc))
    bottom = (-m * skew(pc)).row_join(m * sp.eye(3))
    return top.col_join(bottom)


def derive():
    q1, q2, q1d, q2d = sp.symbols("q1 q2 q1d q2d", real=True)
    m1, c1, J1x, J1y, J1z = sp.symbols("m1 c1 J1x J1y J1z", positive=True)
    m2, d, J2x, J2y, J2z, g = sp.symbols("m2 d J2x J2y J2z g", positive=True)
    c, s = sp.cos(q1), sp.sin(q1)
    # psi_1 in psi_0: rotation q1 about x0. R_1^0 maps psi_1 coordinates to psi_0.
    R10 = sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]])
    # psi_2 in psi_1: rotation q2 about z1, origin at d along z1 (the arm).
    R21 = sp.Matrix([[sp.cos(q2), -sp.sin(q2), 0], [sp.sin(q2), sp.cos(q2), 0], [0, 0, 1]])
    o2_1 = sp.Matrix([0, 0, d])
    # Geometric Jacobian in psi_0 (twists of the joint axes, v at the psi_0 origin), report B.8:
    # column 1: omega = x0; column 2: omega = z1 expressed in psi_0, through the origin (v = 0).
    z1 = R10 * sp.Matrix([0, 0, 1])
    J = sp.Matrix([[1, z1[0]], [0, z1[1]], [0, z1[2]], [0, 0], [0, 0], [0, 0]])
    J1 = J[:, 0].row_join(sp.zeros(6, 1))
    # H_0^1 and H_0^2: psi_0 coordinates -> psi_i coordinates.
    R01 = R10.T
    Ad01 = adjoint(R01, sp.zeros(3, 1))
    R20 = R10 * R21
    o2_0 = R10 * o2_1
    R02 = R20.T
    p02 = sp.simplify(-R02 * o2_0)  # the psi_0 origin in psi_2 coordinates: (0, 0, -d), report B.14
    Ad02 = adjoint(R02, p02)
    I1 = inertia6(m1, sp.Matrix([0, 0, c1]), sp.diag(J1x, J1y, J1z))
    I2 = inertia6(m2, sp.Matrix([0, 0, 0]), sp.diag(J2x, J2y, J2z))
    M = sp.simplify(J1.T * Ad01.T * I1 * Ad01 * J1 + J.T * Ad02.T * I2 * Ad02 * J)
    q = [q1, q2]
    qd = [q1d, q2d]
    C = sp.zeros(2, 2)
    for i in range(2):
        for j in range(2):
            C[i, j] = sp.simplify(
                sum(
                    sp.Rational(1, 2)
                    * (sp.diff(M[i, j], q[k]) + sp.diff(M[i, k], q[j]) - sp.diff(M[k, j], q[i]))
                    * qd[k]
                    for k in range(2)
                )
            )
    # Potential: z0 along gravity, so V_i = -m_i g z0 . (H_i^0 P_g^i).
    pg1_0 = R10 * sp.Matrix([0, 0, c1])
    pg2_0 = o2_0 + R20 * sp.Matrix([0, 0, 0])
    V = sp.simplify(-m1 * g * pg1_0[2] - m2 * g * pg2_0[2])
    G = sp.simplify(sp.Matrix([sp.diff(V, q1), sp.diff(V, q2)]))
    return M, C, G, V, p02


if __name__ == "__main__":
    M, C, G, V, p02 = derive()
    print("p_0^2 =", list(p02))
    for name, X in (("M", M), ("C", C), ("G", G)):
        for i in range(X.rows):
            for j in range(X.cols):
                print(f"{name}[{i}{j}] =", sp.trigsimp(X[i, j]))
    print("V =", V)
