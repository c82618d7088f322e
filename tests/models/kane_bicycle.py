"""Independent Kane's-method model of the benchmark Whipple bicycle (Meijaard et al. 2007).

Built with :class:`sympy.physics.mechanics.KanesMethod`, sharing no code with the project's
engine or its bicycle model, and constructed differently:

* the front assembly is rotated about the steer axis with one axis-angle orientation
  (``orient_axis`` about ``sin(lam) x + cos(lam) z`` of the rear frame), and its points are
  placed by their benchmark (upright) coordinates relative to a point of the steer axis, so
  that the front frame's axes coincide with the benchmark axes at zero steer;
* the rear contact point moves with ``x', y'`` from the kinematic differential equations
  (``v_P = rR (omega_B - omega_R) x b_z``, rolling of the rear wheel), and the rear wheel
  centre's velocity is differentiated from its position;
* the front contact lies along ``e_y x (n_z x e_y)`` from the front wheel centre.

Coordinates and speeds as the project's model: roll, steer, yaw, wheel angles, rear contact
x, y, dependent rear-frame pitch; independent speeds roll, steer and rear-wheel rates,
dependent yaw, pitch and front-wheel rates (three front-contact velocity constraints).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import numpy as np
import sympy as sm
import sympy.physics.mechanics as me

__all__ = ["PARAM_NAMES", "KaneBicycle", "build_kane", "derive_kane"]

PARAM_NAMES: tuple[str, ...] = (
    "w c lam g rR mR IRxx IRyy xB zB mB IBxx IByy IBzz IBxz xH zH mH IHxx IHyy IHzz IHxz rF mF IFxx IFyy"
).split()


class KaneBicycle(NamedTuple):
    """``rhs(x, u, params)`` in the project's state order, and the derivation times (s)."""

    rhs: Callable[[Any, Any, Mapping[str, float]], np.ndarray]
    derive_seconds: float
    lambdify_seconds: float


def build_kane() -> tuple[me.KanesMethod, dict[str, Any]]:
    """The bicycle with KanesMethod and ``kanes_equations`` done (symbolic parameters)."""
    p = {n: sm.Symbol(n, real=True) for n in PARAM_NAMES}
    w, c, lam, g, rR, rF = p["w"], p["c"], p["lam"], p["g"], p["rR"], p["rF"]
    phi, delta, psi, thR, thF, x, y, pitch = me.dynamicsymbols("phi delta psi theta_R theta_F x y pitch")
    u1, u2, u3 = me.dynamicsymbols("u_phi u_delta u_thR")
    u4, u5, u6 = me.dynamicsymbols("u_psi u_pitch u_thF")
    t = me.dynamicsymbols._t
    T_phi, T_delta, T_R = sm.symbols("T_phi T_delta T_R")

    N = me.ReferenceFrame("n")
    Y = me.ReferenceFrame("y")
    Rl = me.ReferenceFrame("r")
    Bf = me.ReferenceFrame("b")
    Rw = me.ReferenceFrame("rw")
    Hf = me.ReferenceFrame("h")
    Fw = me.ReferenceFrame("fw")
    Y.orient_axis(N, N.z, psi)
    Rl.orient_axis(Y, Y.x, phi)
    Bf.orient_axis(Rl, Rl.y, pitch)
    Rw.orient_axis(Bf, Bf.y, thR)
    axis = sm.sin(lam) * Bf.x + sm.cos(lam) * Bf.z
    Hf.orient_axis(Bf, axis, delta)
    Fw.orient_axis(Hf, Hf.y, thF)

    O = me.Point("O")
    O.set_vel(N, 0)
    P = O.locatenew("P", x * N.x + y * N.y)
    P.set_vel(N, x.diff(t) * N.x + y.diff(t) * N.y)
    R0 = P.locatenew("R0", -rR * Rl.z)
    R0.set_vel(N, R0.pos_from(O).dt(N))
    # benchmark coordinates (upright, relative to the rear contact) of the front assembly points
    S0 = R0.locatenew("S0", (w + c) * Bf.x + rR * Bf.z)  # steer axis meets the ground (upright)
    S0.v2pt_theory(R0, N, Bf)

    def front(name: str, bx: Any, bz: Any) -> me.Point:
        # relative to S0 in benchmark axes at delta = 0; the front frame carries them with the steer
        pt = S0.locatenew(name, (bx - (w + c)) * Hf.x + bz * Hf.z)
        pt.v2pt_theory(S0, N, Hf)
        return pt

    F0 = front("F0", w, -rF)
    H0 = front("H0", p["xH"], p["zH"])
    B0 = R0.locatenew("B0", p["xB"] * Bf.x + (p["zB"] + rR) * Bf.z)
    B0.v2pt_theory(R0, N, Bf)
    lateral = Hf.y.cross(N.z.cross(Hf.y))
    Q = F0.locatenew("Q", rF * lateral / sm.sqrt(lateral.dot(lateral)))
    Q.v2pt_theory(F0, N, Fw)

    rear_wheel = me.RigidBody("R", R0, Rw, p["mR"], (me.inertia(Bf, p["IRxx"], p["IRyy"], p["IRxx"]), R0))
    rear_body = me.RigidBody(
        "B", B0, Bf, p["mB"], (me.inertia(Bf, p["IBxx"], p["IByy"], p["IBzz"], 0, 0, p["IBxz"]), B0)
    )
    front_frame = me.RigidBody(
        "H", H0, Hf, p["mH"], (me.inertia(Hf, p["IHxx"], p["IHyy"], p["IHzz"], 0, 0, p["IHxz"]), H0)
    )
    front_wheel = me.RigidBody("F", F0, Fw, p["mF"], (me.inertia(Hf, p["IFxx"], p["IFyy"], p["IFxx"]), F0))
    bodies = [rear_wheel, rear_body, front_frame, front_wheel]

    w_B = Bf.ang_vel_in(N)
    w_R = Rw.ang_vel_in(N)
    rates = {
        phi.diff(t): u1,
        delta.diff(t): u2,
        thR.diff(t): u3,
        psi.diff(t): u4,
        pitch.diff(t): u5,
        thF.diff(t): u6,
    }
    v_P = (rR * (Rl.ang_vel_in(N) - w_R).cross(Rl.z)).xreplace(rates)
    kd = [
        phi.diff(t) - u1,
        delta.diff(t) - u2,
        thR.diff(t) - u3,
        psi.diff(t) - u4,
        pitch.diff(t) - u5,
        thF.diff(t) - u6,
        x.diff(t) - v_P.dot(N.x),
        y.diff(t) - v_P.dot(N.y),
    ]
    del w_B
    v_Q = Q.vel(N)
    loads = [(b.masscenter, b.mass * g * N.z) for b in bodies]
    loads += [
        (Bf, T_phi * Y.x - T_delta * axis - T_R * Bf.y),
        (Hf, T_delta * axis),
        (Rw, T_R * Bf.y),
    ]
    kane = me.KanesMethod(
        N,
        q_ind=[phi, delta, psi, thR, thF, x, y],
        u_ind=[u1, u2, u3],
        kd_eqs=kd,
        q_dependent=[pitch],
        configuration_constraints=[Q.pos_from(P).dot(N.z)],
        u_dependent=[u4, u5, u6],
        velocity_constraints=[v_Q.dot(Y.x), v_Q.dot(Y.y), v_Q.dot(Y.z)],
        constraint_solver="CRAMER",
    )
    kane.kanes_equations(bodies, loads)
    return kane, {
        "params": [p[n] for n in PARAM_NAMES],
        "q": [phi, delta, psi, thR, thF, x, y, pitch],
        "u": [u1, u2, u3, u4, u5, u6],
        "inputs": [T_phi, T_delta, T_R],
        "constraints": [v_Q.dot(Y.x), v_Q.dot(Y.y), v_Q.dot(Y.z)],
    }


@functools.lru_cache(maxsize=1)
def derive_kane() -> KaneBicycle:
    """Derive once and return the numeric rhs in the project's state order."""
    t0 = time.perf_counter()
    kane, info = build_kane()
    t1 = time.perf_counter()
    q, u, inputs, params = info["q"], info["u"], info["inputs"], info["params"]
    kin = kane.kindiffdict()
    qdot = sm.Matrix([kin[qi.diff(me.dynamicsymbols._t)] for qi in q])
    cons = sm.Matrix(info["constraints"]).xreplace(kin)
    A_c = cons.jacobian(sm.Matrix(u))
    f_ac = sm.lambdify((q, params), A_c, modules="numpy", cse=True)
    f_mass = sm.lambdify((q, u, params), kane.mass_matrix, modules="numpy", cse=True)
    f_forcing = sm.lambdify((q, u, inputs, params), kane.forcing, modules="numpy", cse=True)
    f_qdot = sm.lambdify((q, u, params), qdot, modules="numpy", cse=True)
    t2 = time.perf_counter()

    def rhs(xs: Any, us: Any, par: Mapping[str, float]) -> np.ndarray:
        xv = np.asarray(xs, dtype=float).reshape(11)
        uv = list(np.asarray(us, dtype=float).reshape(3))
        pv = [float(par[n]) for n in PARAM_NAMES]
        qv = list(xv[:8])  # phi, delta, psi, theta_R, theta_F, x, y, pitch
        s = xv[8:11]
        Ac = np.asarray(f_ac(qv, pv), dtype=float)
        dep = -np.linalg.solve(Ac[:, 3:], Ac[:, :3] @ s)
        speeds = [*s, *dep]
        mm = np.asarray(f_mass(qv, speeds, pv), dtype=float)
        ff = np.asarray(f_forcing(qv, speeds, uv, pv), dtype=float).reshape(-1)
        udot = np.linalg.solve(mm, ff)
        qd = np.asarray(f_qdot(qv, speeds, pv), dtype=float).reshape(8)
        return np.concatenate([qd, udot[:3]])

    return KaneBicycle(rhs=rhs, derive_seconds=t1 - t0, lambdify_seconds=t2 - t1)
