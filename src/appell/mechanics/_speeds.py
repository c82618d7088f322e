"""The speeds form of :class:`~appell.mechanics.AppellMethod` (``AppellMethod.from_speeds``).

The speeds are given as :class:`~sympy.physics.mechanics.KanesMethod` takes them (kinematic
differential equations, dependent speeds with velocity constraints, dependent coordinates with
configuration constraints); this module checks them, picks the form and derives either the
explicit equations or the implicit form's per-body pieces (:mod:`appell.mechanics.implicit`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import sympy as sm
import sympy.physics.mechanics as me

from appell.errors import ModelDefinitionError

__all__ = ["AUTO_EXPLICIT_MAX_BODIES", "init_from_speeds"]

_t = me.dynamicsymbols._t

_FORMS = ("auto", "explicit", "implicit")

#: ``form="auto"`` chooses the explicit form up to this many bodies (without dependent speeds).
AUTO_EXPLICIT_MAX_BODIES = 4


def init_from_speeds(
    self: Any,
    frame: me.ReferenceFrame,
    q_ind: Sequence[sm.Function],
    u_ind: Sequence[sm.Function],
    kd_eqs: Sequence[sm.Expr],
    bodies: Sequence[me.RigidBody | me.Particle],
    loads: Sequence[Any] = (),
    *,
    q_dependent: Sequence[sm.Function] = (),
    configuration_constraints: Sequence[sm.Expr] = (),
    u_dependent: Sequence[sm.Function] = (),
    velocity_constraints: Sequence[sm.Expr] = (),
    inputs: Sequence[sm.Basic] = (),
    state: Sequence[sm.Function] | None = None,
    potential_energy: sm.Expr | None = None,
    expression_frames: Mapping[Any, me.ReferenceFrame] | None = None,
    form: str = "auto",
) -> None:
    """Fill a new ``AppellMethod`` (``self``) from speeds; see ``AppellMethod.from_speeds``."""
    if form not in _FORMS:
        raise ModelDefinitionError(f"form={form!r} is not one of {', '.join(map(repr, _FORMS))}.")
    if not isinstance(frame, me.ReferenceFrame):
        raise ModelDefinitionError(
            f"frame={frame!r} is not a sympy ReferenceFrame; pass the inertial frame of the system."
        )
    self.frame = frame
    self.q = sm.Matrix(list(q_ind))
    self.q_dependent = sm.Matrix(list(q_dependent))
    self.u = sm.Matrix(list(u_ind))
    self.sigma = self.u
    self.u_dependent = sm.Matrix(list(u_dependent))
    self.q_all = sm.Matrix([*self.q, *self.q_dependent])
    self.u_all = sm.Matrix([*self.u, *self.u_dependent])
    self.n_ind_q = len(self.q)
    self.n_ind_u = len(self.u)
    self.inputs = sm.Matrix(list(inputs))
    self.bodies = list(bodies)
    self.loads = [self._check_load(load) for load in loads]
    self._simplify = False
    self._expression_frames = dict(expression_frames or {})
    self._potential_energy = potential_energy
    self.timings = {}
    for name, group in (
        ("q_ind", self.q),
        ("q_dependent", self.q_dependent),
        ("u_ind", self.u),
        ("u_dependent", self.u_dependent),
    ):
        for sym in group:
            if not (isinstance(sym, sm.core.function.AppliedUndef) and sym.args == (_t,)):
                raise ModelDefinitionError(
                    f"{name} entry {sym!r} is not a dynamicsymbol of time; create it with "
                    "sympy.physics.mechanics.dynamicsymbols."
                )
    seen = [*self.q_all, *self.u_all]
    if len(set(seen)) != len(seen):
        raise ModelDefinitionError(f"a symbol appears twice among the coordinates and speeds: {seen}.")
    for body in self.bodies:
        if not isinstance(body, (me.RigidBody, me.Particle)):
            raise ModelDefinitionError(f"body {body!r} is not a sympy RigidBody or Particle.")
    if len(configuration_constraints) != len(self.q_dependent):
        raise ModelDefinitionError(
            f"{len(configuration_constraints)} configuration constraints for {len(self.q_dependent)} "
            "dependent coordinates; give one holonomic constraint per dependent coordinate."
        )
    if len(velocity_constraints) != len(self.u_dependent):
        raise ModelDefinitionError(
            f"{len(velocity_constraints)} velocity constraints for {len(self.u_dependent)} dependent "
            "speeds; give one per dependent speed (including the velocity form of each holonomic one)."
        )
    small = not len(self.u_dependent) and not len(self.q_dependent)
    if form == "auto":
        form = "explicit" if small and len(self.bodies) <= AUTO_EXPLICIT_MAX_BODIES else "implicit"
    if form == "explicit" and not small:
        raise ModelDefinitionError(
            "form='explicit' cannot eliminate dependent speeds or coordinates without the symbolic "
            "solves that do not scale; use form='implicit' (or 'auto')."
        )
    self.form = form
    default_state = [*self.q_all, *self.u]
    self.state = sm.Matrix(list(state)) if state is not None else sm.Matrix(default_state)
    if set(self.state) != set(default_state) or len(self.state) != len(default_state):
        raise ModelDefinitionError(
            f"state={list(self.state)} must list every coordinate (independent and dependent) and "
            "every independent speed exactly once."
        )
    from appell.mechanics.implicit import _solve_kd

    t0 = time.perf_counter()
    kin = _solve_kd(kd_eqs, list(self.q_all))
    self.qdot = sm.Matrix([kin[s.diff(_t)] for s in self.q_all])
    self.kdes = sm.Matrix([s.diff(_t) for s in self.q_all]) - self.qdot
    self.timings["kinematics"] = time.perf_counter() - t0
    if form == "explicit":
        self._dep_subs = {}
        self._kin_subs = dict(kin)
        self.kinematic_matrix = self.qdot.jacobian(self.u)
        self.kinematic_system = sm.eye(len(self.q))
        self.kinematic_determinant = sm.S.One
        t0 = time.perf_counter()
        self._gibbs_functions()
        self.timings["gibbs"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._pseudo_forces()
        self.timings["pseudo_forces"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._appell_equations()
        self.timings["appell"] = time.perf_counter() - t0
        return
    from appell.mechanics.implicit import derive_implicit

    t0 = time.perf_counter()
    self.implicit = derive_implicit(
        self,
        kd_eqs=kd_eqs,
        velocity_constraints=velocity_constraints,
        configuration_constraints=configuration_constraints,
        potential_energy=potential_energy,
    )
    self.timings["pieces"] = time.perf_counter() - t0
