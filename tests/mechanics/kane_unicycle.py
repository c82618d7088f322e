"""Independent Kane's-method model of the autonomous unicycle (seed paper, sections 2-3).

Built with :class:`sympy.physics.mechanics.KanesMethod` straight from the paper's
modelling description, sharing no code with the project's Gibbs-Appell engine:

* frames F0-F3 by yaw psi about z0, tilt theta about x1, pitch gamma about y2 (eqs. 1-2);
  wheel, balancing and steering flywheels rotate by phi about y2, alpha about x3 and
  beta about z3;
* generalized coordinates theta, gamma, psi, x_G, y_G, phi, alpha, beta, with
  z_G = R cos(theta) eliminated (eq. 13);
* generalized speeds sigma1..sigma6 of eq. 17 plus the dependent speeds x_G', y_G'
  eliminated by the nonholonomic rolling constraints (eqs. 10-11);
* inertia tensors of eqs. 21, 27, 34; gravity -g z0 on every body and the three internal
  motor torques acting equal and opposite on the body (eqs. 39-47).

The numeric right-hand side uses the paper's state order (eq. 54) and inputs (eq. 55).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np
import sympy as sm
import sympy.physics.mechanics as me

__all__ = ["PARAM_NAMES", "TABLE_2", "KaneUnicycle", "derive_kane"]

#: Parameter names (Table 1 plus gravity).
PARAM_NAMES: tuple[str, ...] = (
    "m_w",
    "R",
    "m",
    "h",
    "J_x",
    "J_y",
    "J_z",
    "m_b",
    "r_b",
    "m_s",
    "r_s",
    "g",
)

#: Table 2 of the paper (SI units), plus g.
TABLE_2: dict[str, float] = {
    "m_w": 2.0,
    "R": 0.15,
    "m": 3.0,
    "h": 0.3,
    "J_x": 0.1,
    "J_y": 0.1,
    "J_z": 0.02,
    "m_b": 1.0,
    "r_b": 0.15,
    "m_s": 1.0,
    "r_s": 0.15,
    "g": 9.81,
}


class KaneUnicycle(NamedTuple):
    """Result of :func:`derive_kane`.

    Attributes
    ----------
    rhs : callable
        ``rhs(x, u, params) -> xdot`` with x in the order of eq. 54, u = (M_w, M_b, M_s)
        (eq. 55) and params a mapping with the keys of :data:`PARAM_NAMES`.
    derive_seconds : float
        Wall time of the symbolic Kane derivation (``kanes_equations``) in seconds.
    lambdify_seconds : float
        Wall time of turning the symbolic equations into numeric functions.
    """

    rhs: Callable[[Any, Any, Mapping[str, float]], np.ndarray]
    derive_seconds: float
    lambdify_seconds: float


def _build() -> tuple[me.KanesMethod, list[Any], list[Any], sm.Matrix, list[Any], list[Any]]:
    """Set up the multibody system and form Kane's equations (symbolic parameters)."""
    theta, gamma, psi, x_g, y_g, phi, alpha, beta = me.dynamicsymbols("theta gamma psi x_G y_G phi alpha beta")
    q = [theta, gamma, psi, x_g, y_g, phi, alpha, beta]
    s = list(me.dynamicsymbols("sigma1:7"))
    u_x, u_y = me.dynamicsymbols("u_x u_y")  # x_G', y_G' (dependent speeds)
    m_w, R, m, h, J_x, J_y, J_z, m_b, r_b, m_s, r_s, g = params = list(sm.symbols(" ".join(PARAM_NAMES), positive=True))
    M_w, M_b, M_s = inputs = list(sm.symbols("M_w M_b M_s"))
    qd = [qi.diff(me.dynamicsymbols._t) for qi in q]
    thd, gad, psd, xd, yd, phd, ald, bed = qd

    # Frames, eqs. 1-2 (sympy's DCM convention matches T_{i,j}).
    F0 = me.ReferenceFrame("F0")
    F1 = me.ReferenceFrame("F1")
    F2 = me.ReferenceFrame("F2")
    F3 = me.ReferenceFrame("F3")
    F1.orient_axis(F0, F0.z, psi)
    F2.orient_axis(F1, F1.x, theta)
    F3.orient_axis(F2, F2.y, gamma)
    Fw = me.ReferenceFrame("Fw")  # rolling wheel, phi about y2
    Fb = me.ReferenceFrame("Fb")  # balancing flywheel, alpha about x3
    Fs = me.ReferenceFrame("Fs")  # steering flywheel, beta about z3
    Fw.orient_axis(F2, F2.y, phi)
    Fb.orient_axis(F3, F3.x, alpha)
    Fs.orient_axis(F3, F3.z, beta)

    # Points: wheel centre G with z_G = R cos(theta) (eq. 13), body centre B (eq. 30).
    O = me.Point("O")
    O.set_vel(F0, 0)
    G = O.locatenew("G", x_g * F0.x + y_g * F0.y + R * sm.cos(theta) * F0.z)
    B = G.locatenew("B", h * F3.z)
    G.set_vel(F0, G.pos_from(O).dt(F0))
    B.set_vel(F0, B.pos_from(O).dt(F0))

    # Kinematic differential equations: definitions of eq. 17 and the dependent speeds.
    kd = [
        s[0] - thd,
        s[1] - (phd + psd * sm.sin(theta)),
        s[2] - psd * sm.cos(theta),
        s[3] - (gad + psd * sm.sin(theta)),
        s[4] - (ald + thd * sm.cos(gamma) - psd * sm.cos(theta) * sm.sin(gamma)),
        s[5] - (bed + thd * sm.sin(gamma) + psd * sm.cos(theta) * sm.cos(gamma)),
        u_x - xd,
        u_y - yd,
    ]
    # Rolling without slipping, eqs. 10-11, with eq. 17 substituted.
    vel_con = [
        u_x - s[1] * R * sm.cos(psi) - s[0] * R * sm.sin(psi) * sm.cos(theta),
        u_y - s[1] * R * sm.sin(psi) + s[0] * R * sm.cos(psi) * sm.cos(theta),
    ]

    # Bodies with the inertia tensors of eqs. 21, 27, 34.
    wheel = me.RigidBody("wheel", G, Fw, m_w, (me.inertia(F2, 1, 2, 1) * m_w * R**2 / 4, G))
    body = me.RigidBody("body", B, F3, m, (me.inertia(F3, J_x, J_y, J_z), B))
    balance = me.RigidBody("balance", B, Fb, m_b, (me.inertia(F3, 2, 1, 1) * m_b * r_b**2 / 4, B))
    steer = me.RigidBody("steer", B, Fs, m_s, (me.inertia(F3, 1, 1, 2) * m_s * r_s**2 / 4, B))

    # Loads: gravity -g z0 on every body, internal torques (eqs. 39-47).
    loads = [
        (G, -m_w * g * F0.z),
        (B, -(m + m_b + m_s) * g * F0.z),
        (Fw, M_w * F2.y),
        (Fb, M_b * F3.x),
        (Fs, M_s * F3.z),
        (F3, -M_w * F2.y - M_b * F3.x - M_s * F3.z),
    ]

    kane = me.KanesMethod(
        F0,
        q_ind=q,
        u_ind=s,
        kd_eqs=kd,
        u_dependent=[u_x, u_y],
        velocity_constraints=vel_con,
    )
    kane.kanes_equations([wheel, body, balance, steer], loads)
    a_mat, b_vec = sm.linear_eq_to_matrix(vel_con, [u_x, u_y])
    dep = a_mat.LUsolve(b_vec)  # (x_G', y_G') in terms of sigma, eqs. 10-11
    return kane, q, s, dep, inputs, params


@functools.lru_cache(maxsize=1)
def derive_kane() -> KaneUnicycle:
    """Derive the unicycle with Kane's method once and return its numeric rhs (eqs. 19, 51)."""
    t0 = time.perf_counter()
    kane, q, s, dep, inputs, params = _build()
    mass = kane.mass_matrix  # dynamic rows plus differentiated velocity constraints
    forcing = kane.forcing
    kin = kane.kindiffdict()
    qdot = sm.Matrix([kin[qi.diff(me.dynamicsymbols._t)] for qi in q])
    t1 = time.perf_counter()

    speeds = [*s, *kane.u[len(s) :]]
    f_dep = sm.lambdify((q, s, params), dep, modules="numpy", cse=True)
    f_mass = sm.lambdify((q, speeds, params), mass, modules="numpy", cse=True)
    f_forcing = sm.lambdify((q, speeds, inputs, params), forcing, modules="numpy", cse=True)
    f_qdot = sm.lambdify((q, speeds, params), qdot, modules="numpy", cse=True)
    t2 = time.perf_counter()

    def rhs(x: Any, u: Any, p: Mapping[str, float]) -> np.ndarray:
        """State derivative in the order of eq. 54 for inputs u = (M_w, M_b, M_s)."""
        xs = np.asarray(x, dtype=float).reshape(14)
        us = np.asarray(u, dtype=float).reshape(3)
        pv = [float(p[name]) for name in PARAM_NAMES]
        qv = list(xs[6:14])  # theta, gamma, psi, x_G, y_G, phi, alpha, beta
        sv = list(xs[0:6])
        uv = np.asarray(f_dep(qv, sv, pv), dtype=float).reshape(2)
        speeds_v = [*sv, *uv]
        mm = np.asarray(f_mass(qv, speeds_v, pv), dtype=float)
        ff = np.asarray(f_forcing(qv, speeds_v, list(us), pv), dtype=float).reshape(-1)
        udot = np.linalg.solve(mm, ff)
        qd = np.asarray(f_qdot(qv, speeds_v, pv), dtype=float).reshape(8)
        return np.concatenate([udot[:6], qd])

    return KaneUnicycle(rhs=rhs, derive_seconds=t1 - t0, lambdify_seconds=t2 - t1)
