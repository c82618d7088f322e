"""The implicit (scalable) form of the Gibbs–Appell equations.

For systems beyond a few bodies the explicit form of :class:`~appell.mechanics.AppellMethod`
(``q' = W(q) sigma`` solved symbolically, eq. 19, and ``M sigma' = F`` formed from the
expanded Gibbs function, eq. 51) swells beyond use. The implicit form keeps every symbolic
object small and leaves the eliminations to numbers:

* the speeds ``u = (u_ind, u_dep)`` are kept as symbols; the pseudo-velocities are the
  independent speeds, ``sigma = u_ind`` (eq. 17 with the identity);
* the velocity constraints (nonholonomic, eqs. 10–11, and the velocity form of the
  holonomic ones, eq. 13 differentiated) are ``A_c(q) u = 0``;
* per body, resolved in a frame in which its inertia is simple: the partial velocities
  ``V_b = dv_b/du``, ``Omega_b = domega_b/du``, the acceleration remainders
  ``a_b|_{u'=0}`` and ``alpha_b|_{u'=0}`` (eqs. 25, 36 with ``u' = 0``), the inertia ``J_b``;
* the generalized active forces ``f = sum F . dv/du`` (the virtual power, eqs. 41–49) and
  ``A_c' u`` (the velocity-independent part of the constraint acceleration).

Only these pieces are generated (with common-subexpression elimination). Numbers then do

    u_dep = -A_d^-1 A_i sigma,      T = du/dsigma = [I; -A_d^-1 A_i],
    u' = T sigma' + t0,             t0 = [0; -A_d^-1 (A_c' u)],
    M = sum_b m_b (V_b T)^T (V_b T) + (Omega_b T)^T J_b (Omega_b T),
    F = T^T f - sum_b [m_b (V_b T)^T a_b^0 + (Omega_b T)^T (J_b alpha_b^0 + omega_b x J_b omega_b)],

with ``a_b^0 = V_b t0 + a_b|_{u'=0}`` (likewise ``alpha_b^0``), and ``sigma' = M^-1 F``.
This is the Appell equation ``dS/dsigma'_i = Pi_i`` (eq. 50) with the partial accelerations
``da_b/dsigma' = V_b T`` (the partial velocities of the independent speeds), never a symbolic
inverse. The numeric half lives in :mod:`appell.mechanics._implicit_runtime` (no sympy).
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import sympy as sm
import sympy.physics.mechanics as me

from appell.errors import ModelDefinitionError

__all__ = ["BodyPieces", "ImplicitPieces", "derive_implicit"]

_t = me.dynamicsymbols._t

#: ``sympy.cse`` optimizations for the implicit pieces (see ``codegen.generate_source``).
CSE_OPTIMIZATIONS: str | None = None


@dataclass
class BodyPieces:
    """Symbolic pieces of one body (components in :attr:`frame`).

    Attributes
    ----------
    name : str
    frame : str
        Name of the frame the components are resolved in.
    mass : Expr
    inertia : Matrix
        Central inertia ``J_b`` (3x3) in ``frame``.
    partial_velocity, partial_angular_velocity : Matrix
        ``V_b = dv_b/du`` and ``Omega_b = domega_b/du`` (3 x n_u).
    acceleration_rest, angular_acceleration_rest : Matrix
        ``a_b`` and ``alpha_b`` at ``u' = 0`` (3x1), quadratic in the speeds.
    """

    name: str
    frame: str
    mass: Any
    inertia: Any
    partial_velocity: Any
    partial_angular_velocity: Any
    acceleration_rest: Any
    angular_acceleration_rest: Any


@dataclass
class ImplicitPieces:
    """Everything the implicit form generates code for (in dynamicsymbols).

    Attributes
    ----------
    q : list
        Coordinates, independent first then dependent.
    u : list
        Speeds, independent (``sigma``) first then dependent.
    n_ind_q, n_ind_u : int
        Numbers of independent coordinates and speeds.
    qdot : Matrix
        ``q'`` in terms of ``q`` and ``u`` (the kinematic differential equations).
    constraint_matrix : Matrix
        ``A_c(q)`` (n_dep x n_u) of the velocity constraints ``A_c u = 0``.
    constraint_rest : Matrix
        ``A_c' u`` (n_dep x 1): the constraints' time derivative at ``u' = 0``.
    active_forces : Matrix
        ``f = sum F . dv/du`` over the loads (n_u x 1), linear in the inputs.
    configuration_constraints : Matrix
        ``f_h(q) = 0`` kept for the Newton completion of the configuration.
    configuration_jacobian : Matrix
        ``df_h/dq`` (n_h x n_q).
    potential_energy : Expr
    bodies : list of BodyPieces
    """

    q: list[Any]
    u: list[Any]
    n_ind_q: int
    n_ind_u: int
    qdot: Any
    constraint_matrix: Any
    constraint_rest: Any
    active_forces: Any
    configuration_constraints: Any
    configuration_jacobian: Any
    potential_energy: Any
    bodies: list[BodyPieces] = field(default_factory=list)

    def xreplace(self, mapping: dict[Any, Any]) -> ImplicitPieces:
        """A copy with ``mapping`` applied to every expression (e.g. to plain symbols)."""

        def rep(e: Any) -> Any:
            return sm.sympify(e).xreplace(mapping)

        return ImplicitPieces(
            q=[mapping.get(s, s) for s in self.q],
            u=[mapping.get(s, s) for s in self.u],
            n_ind_q=self.n_ind_q,
            n_ind_u=self.n_ind_u,
            qdot=rep(self.qdot),
            constraint_matrix=rep(self.constraint_matrix),
            constraint_rest=rep(self.constraint_rest),
            active_forces=rep(self.active_forces),
            configuration_constraints=rep(self.configuration_constraints),
            configuration_jacobian=rep(self.configuration_jacobian),
            potential_energy=rep(self.potential_energy),
            bodies=[
                BodyPieces(
                    b.name,
                    b.frame,
                    rep(b.mass),
                    rep(b.inertia),
                    rep(b.partial_velocity),
                    rep(b.partial_angular_velocity),
                    rep(b.acceleration_rest),
                    rep(b.angular_acceleration_rest),
                )
                for b in self.bodies
            ],
        )


def _rates_rest(mat: sm.Matrix, q: Sequence[Any], qdot: sm.Matrix) -> sm.Matrix:
    """``sum_k d(mat)/dq_k q_k'``: the time derivative of ``mat(q, u)`` at ``u' = 0``.

    Each entry is differentiated only by the coordinates it contains (one ``free_symbols``
    pass instead of a traversal per coordinate).
    """
    out = sm.zeros(*mat.shape)
    for idx in range(len(mat)):
        e = mat[idx]
        present = e.free_symbols
        acc = sm.S.Zero
        for k, qk in enumerate(q):
            if qk in present and qdot[k] != 0:
                acc += e.diff(qk) * qdot[k]
        out[idx] = acc
    return out


def _solve_kd(kd_eqs: Sequence[sm.Expr], q: Sequence[Any]) -> dict[Any, sm.Expr]:
    """``q'`` from kinematic differential equations that give each rate on its own row.

    Each row must hold exactly one coordinate rate, linearly (``c(q) q_k' + g(q, u) = 0``
    as in ``q' - u = 0``); then ``q_k' = -g / c`` without any matrix inverse.
    """
    qd = [s.diff(_t) for s in q]
    if len(kd_eqs) != len(q):
        raise ModelDefinitionError(
            f"{len(kd_eqs)} kinematic differential equations for {len(q)} coordinates; give one "
            "equation q_k' = ... per coordinate (independent and dependent)."
        )
    out: dict[Any, sm.Expr] = {}
    for i, eq in enumerate(kd_eqs):
        expr = sm.sympify(eq.lhs - eq.rhs if isinstance(eq, sm.Eq) else eq)
        present = [r for r in qd if expr.has(r)]
        if len(present) != 1:
            raise ModelDefinitionError(
                f"kd_eqs[{i}] = {expr} involves the rates {present}; the implicit form needs one coordinate "
                "rate per equation (e.g. q1' - u1), so that q' follows without a symbolic inverse."
            )
        r = present[0]
        c = expr.diff(r)
        if c.has(r):
            raise ModelDefinitionError(f"kd_eqs[{i}] = {expr} is not linear in {r}.")
        rest = expr.xreplace({r: 0})
        if r in out:
            raise ModelDefinitionError(f"kd_eqs give {r} twice; give one equation per coordinate.")
        out[r] = -rest / c if c != 1 else -rest
    return out


def _numeric_zero(expr: sm.Expr, trials: int = 3) -> bool:
    """Whether ``expr`` vanishes identically (checked at random values, no simplification)."""
    free = sorted(expr.free_symbols - {_t}, key=str)
    dyn = sorted(me.find_dynamicsymbols(expr), key=str)
    rng = random.Random(2024)
    for _ in range(trials):
        point = {s: sm.Float(rng.uniform(0.3, 1.3)) for s in free}
        point.update({d: sm.Float(rng.uniform(-1.0, 1.0)) for d in dyn})
        value = complex(expr.xreplace(point).evalf())
        if abs(value) > 1e-9:
            return False
    return True


def derive_implicit(
    method: Any,
    *,
    kd_eqs: Sequence[sm.Expr],
    velocity_constraints: Sequence[sm.Expr],
    configuration_constraints: Sequence[sm.Expr],
    potential_energy: sm.Expr | None,
) -> ImplicitPieces:
    """Form the small symbolic pieces of the implicit form (see the module docstring).

    Parameters
    ----------
    method : AppellMethod
        Provides ``frame``, ``q`` (independent + dependent coordinates), ``u`` (independent
        + dependent speeds), ``bodies``, ``loads`` and the expression-frame choice.
    kd_eqs : sequence of Expr
        Kinematic differential equations, one coordinate rate per row.
    velocity_constraints : sequence of Expr
        ``= 0``, linear (homogeneous) in the speeds once ``q'`` is replaced.
    configuration_constraints : sequence of Expr
        Holonomic constraints ``f(q) = 0`` (only for the Newton completion).
    potential_energy : Expr, optional
        ``V(q)``; by default the sum of the bodies' ``potential_energy``.

    Returns
    -------
    ImplicitPieces
    """
    N = method.frame
    q = list(method.q_all)
    u = list(method.u_all)
    kin = _solve_kd(kd_eqs, q)
    qdot = sm.Matrix([kin[s.diff(_t)] for s in q])
    bad = [e for e in qdot if me.find_dynamicsymbols(e) - set(q) - set(u)]
    if bad:
        raise ModelDefinitionError(
            f"the kinematic differential equations give q' = {bad[0]}, which involves symbols other than "
            f"the coordinates {q} and speeds {u}."
        )
    # differentiate with respect to plain symbols: much faster than with respect to q(t)
    q_s = [sm.Symbol(f"_q{i}", real=True) for i in range(len(q))]
    u_s = [sm.Symbol(f"_u{i}", real=True) for i in range(len(u))]
    to_sym = dict(zip(q, q_s)) | dict(zip(u, u_s))
    back = dict(zip(q_s, q)) | dict(zip(u_s, u))
    qdot = qdot.xreplace(to_sym)
    q, u = q_s, u_s
    u_m = sm.Matrix(u)

    def speeds_form(expr: Any) -> Any:
        return expr.xreplace(kin).xreplace(to_sym)

    # velocity constraints A_c(q) u = 0 and their derivative remainder
    cons = sm.Matrix([speeds_form(sm.sympify(e)) for e in velocity_constraints])
    n_dep = len(u) - method.n_ind_u
    if len(cons) != n_dep:
        raise ModelDefinitionError(
            f"{len(cons)} velocity constraints for {n_dep} dependent speeds; give one constraint per "
            "dependent speed (nonholonomic ones and the velocity form of each holonomic one)."
        )
    if len(cons):
        Ac = cons.jacobian(u_m)
        for i in range(len(cons)):
            rest = cons[i].xreplace(dict.fromkeys(u, 0))
            if rest != 0 and not _numeric_zero(rest):
                raise ModelDefinitionError(
                    f"velocity_constraints[{i}] has a part free of the speeds ({rest}); the constraints must "
                    "be homogeneous in the speeds (A_c(q) u = 0)."
                )
            if any(a.has(*u) for a in Ac[i, :]):
                raise ModelDefinitionError(
                    f"velocity_constraints[{i}] is not linear in the speeds {u}; write it as A_c(q) u = 0."
                )
        Ac_rest = _rates_rest(cons, q, qdot)  # cons = A_c u (homogeneous, checked above)
    else:
        Ac = sm.zeros(0, len(u))
        Ac_rest = sm.zeros(0, 1)

    bodies: list[BodyPieces] = []
    for body in method.bodies:
        ef = method._expression_frame(body)
        try:
            vel = body.masscenter.vel(N)
        except ValueError as exc:
            raise ModelDefinitionError(
                f"the velocity of {body.masscenter.name} in {N.name} is unknown: {exc}. Set the velocity "
                "of a point of the kinematic chain."
            ) from exc
        v = speeds_form(vel.to_matrix(ef))
        w_ef = speeds_form(ef.ang_vel_in(N).to_matrix(ef))
        V = v.jacobian(u_m)
        a_rest = _rates_rest(v, q, qdot) + w_ef.cross(v)
        if isinstance(body, me.RigidBody):
            w = speeds_form(body.frame.ang_vel_in(N).to_matrix(ef))
            W = w.jacobian(u_m)
            al_rest = _rates_rest(w, q, qdot) + w_ef.cross(w)
            J = body.central_inertia.to_matrix(ef)
        else:
            W = sm.zeros(3, len(u))
            al_rest = sm.zeros(3, 1)
            J = sm.zeros(3, 3)
        for name, mat in (("velocity", V), ("angular velocity", W)):
            extra = me.find_dynamicsymbols(mat) | {s for s in u if mat.has(s)}
            if extra:
                raise ModelDefinitionError(
                    f"the {name} of {body.name} is not linear in the speeds: its partial velocities contain "
                    f"{sorted(str(back.get(e, e)) for e in extra)}."
                )
        bodies.append(BodyPieces(body.name, ef.name, body.mass, J, V, W, a_rest, al_rest))

    power = sm.S.Zero
    for where, vec in method.loads:
        vel = where.vel(N) if isinstance(where, me.Point) else where.ang_vel_in(N)
        power += vec.dot(vel)
    power = speeds_form(power)
    forces = sm.Matrix([power]).jacobian(u_m).T if power != 0 else sm.zeros(len(u), 1)

    fh = sm.Matrix([sm.sympify(e).xreplace(to_sym) for e in configuration_constraints])
    fh_jac = fh.jacobian(sm.Matrix(q)) if len(fh) else sm.zeros(0, len(q))
    if potential_energy is not None:
        pe = sm.sympify(potential_energy)
    else:
        pe = sum((getattr(b, "potential_energy", 0) for b in method.bodies), sm.S.Zero)
    pe = sm.sympify(pe).xreplace(to_sym)
    for name, expr in (("configuration constraints", fh), ("potential energy", sm.Matrix([pe]))):
        if me.find_dynamicsymbols(expr) or any(expr.has(s) for s in u):
            raise ModelDefinitionError(
                f"the {name} must depend on the coordinates only; found "
                f"{sorted(map(str, me.find_dynamicsymbols(expr.xreplace(back))))}."
            )
    pieces = ImplicitPieces(
        q=q,
        u=u,
        n_ind_q=method.n_ind_q,
        n_ind_u=method.n_ind_u,
        qdot=qdot,
        constraint_matrix=Ac,
        constraint_rest=Ac_rest,
        active_forces=forces,
        configuration_constraints=fh,
        configuration_jacobian=fh_jac,
        potential_energy=pe,
        bodies=bodies,
    )
    return pieces.xreplace(back)


def _scalar_form(source: str, name: str, lead: str) -> str:
    """The one-state (numba) form of a batched generated function, by rewriting its text.

    ``generate_source`` prints the same expressions in both forms; they differ only in the
    argument and output indexing (``[..., i]`` / ``[i]``), the output allocation and the dtype
    line, so the common-subexpression elimination is not done twice.
    """
    lines = []
    for line in source.split("\n"):
        if line.startswith("    _dtype = result_type("):
            continue
        line = line.replace(f"zeros({lead}.shape[:-1] + ", "zeros(() + ").replace(", dtype=_dtype)", ")")
        lines.append(line.replace("[..., ", "["))
    text = "\n".join(lines)
    return text.replace(f"def {name}(", f"def {name}_scalar(", 1)


def generate_implicit(
    pieces: ImplicitPieces,
    state: Sequence[Any],
    inputs: Sequence[Any],
    params: Sequence[Any],
) -> dict[str, Any]:
    """Generated sources (numpy and scalar) of the implicit pieces, with their layout.

    Parameters
    ----------
    pieces : ImplicitPieces
        In plain symbols (states, speeds, inputs, parameters).
    state, inputs, params : sequence of Symbol
        The plain symbols of the model's state, inputs and parameters, in order.

    Returns
    -------
    dict
        ``constraint`` / ``pieces`` / ``config`` sources (numpy, dtype-following so that complex
        states pass through), their ``*_scalar`` forms (numba), ``layout`` and ``ops``.
    """
    from appell.mechanics.codegen import generate_source

    state = list(state)
    n_u = len(pieces.u)
    w_syms = list(sm.symbols(f"_w0:{n_u}"))
    to_w = dict(zip(pieces.u, w_syms))
    nb = len(pieces.bodies)

    def stack(attr: str, rows: int) -> sm.Matrix:
        mats = [sm.Matrix(getattr(b, attr)) for b in pieces.bodies]
        return sm.Matrix.vstack(*mats) if mats else sm.zeros(0, rows)

    stage2 = {
        "qd": pieces.qdot,
        "bc": pieces.constraint_rest if len(pieces.constraint_rest) else sm.zeros(0, 1),
        "fu": pieces.active_forces,
        "V": stack("partial_velocity", n_u),
        "W": stack("partial_angular_velocity", n_u),
        "a0": stack("acceleration_rest", 1),
        "al0": stack("angular_acceleration_rest", 1),
        "J": stack("inertia", 3),
        "m": sm.Matrix([b.mass for b in pieces.bodies]),
    }
    stage2 = {k: sm.Matrix(v).xreplace(to_w) for k, v in stage2.items()}
    stage1 = {"Ac": sm.Matrix(pieces.constraint_matrix)}
    config = {
        "fh": pieces.configuration_constraints if len(pieces.configuration_constraints) else sm.zeros(0, 1),
        "dfh": pieces.configuration_jacobian,
        "V": sm.Matrix([pieces.potential_energy]),
    }
    # a 0-row output cannot be written by the generator: keep a dummy row and slice it off
    shapes = {}
    for group in (stage1, stage2, config):
        for k, v in list(group.items()):
            shapes[k] = v.shape
            if v.shape[0] == 0:
                group[k] = sm.zeros(1, max(v.shape[1], 1))
            elif v.shape[1] == 0:
                group[k] = sm.zeros(v.shape[0], 1)
    args1 = {"x": state, "p": list(params)}
    args2 = {"x": state, "w": w_syms, "u": list(inputs), "p": list(params)}
    out: dict[str, Any] = {"ops": {}}
    for name, outputs, args in (
        ("constraint", stage1, args1),
        ("pieces", stage2, args2),
        ("config", config, args1),
    ):
        gen = generate_source(name, outputs, args, dtype_of=tuple(args), optimizations=CSE_OPTIMIZATIONS)
        out[name] = gen.source
        out[f"{name}_scalar"] = _scalar_form(gen.source, name, next(iter(args)))
        out["ops"][name] = [gen.ops_before_cse, gen.ops_after_cse]
    index = {s: i for i, s in enumerate(state)}
    q_idx = [index[s] for s in pieces.q]
    s_idx = [index[s] for s in pieces.u[: pieces.n_ind_u]]
    out["layout"] = {
        "n_states": len(state),
        "n_q": len(pieces.q),
        "n_u": n_u,
        "n_sigma": pieces.n_ind_u,
        "n_dep": n_u - pieces.n_ind_u,
        "n_bodies": nb,
        "n_inputs": len(inputs),
        "n_h": int(shapes["fh"][0]),
        "q_idx": q_idx,
        "sigma_idx": s_idx,
        "q_dep_idx": q_idx[pieces.n_ind_q :],
        "q_dep_cols": list(range(pieces.n_ind_q, len(pieces.q))),
        "q_ind_idx": q_idx[: pieces.n_ind_q],
        "body_names": [b.name for b in pieces.bodies],
    }
    return out
