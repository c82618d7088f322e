"""The Gibbs–Appell method on sympy.physics.mechanics objects.

Given generalized coordinates ``q``, pseudo-velocities ``sigma`` defined linearly in
``q'`` (seed paper eq. 17), nonholonomic velocity constraints (eqs. 10–11) and
holonomic ones (eq. 13), bodies and loads, :class:`AppellMethod` derives

* the kinematic equations ``q' = W(q) sigma`` by solving the linear system of eq. 18,
* the acceleration energy (Gibbs function) ``S = sum_i S_i`` with
  ``S_i = 1/2 m a^2 + 1/2 alpha.J alpha + alpha.(omega x J omega)`` (eqs. 20, 26, 33, 37, 38),
* the pseudo-forces ``Pi`` from the virtual power of the active loads (eqs. 41–49),
* the Appell equations ``dS/dsigma'_i = Pi_i`` (eq. 50) arranged as
  ``mass_matrix @ sigma' = forcing`` (eq. 51),

with the member names of :class:`sympy.physics.mechanics.KanesMethod`.
The derivation works from ``S`` and the virtual power only; it never calls Kane's or
Lagrange's method.

Beyond a few bodies the symbolic eliminations of this *explicit* form do not scale (the
Whipple bicycle: hours). :meth:`AppellMethod.from_speeds` takes the speeds as KanesMethod does
(kinematic differential equations, dependent speeds with velocity constraints, dependent
coordinates with configuration constraints) and, with ``form="implicit"`` (chosen by
``form="auto"`` beyond :data:`AUTO_EXPLICIT_MAX_BODIES` bodies or with dependent speeds), forms
only small per-body pieces (partial velocities, acceleration remainders; see
:mod:`appell.mechanics.implicit`) and leaves the eliminations and ``M sigma' = F`` (eq. 51) to
generated numeric code. :meth:`AppellMethod.linearize` gives the exact numeric ``(A, B)`` in
either form (complex step on the generated code).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import sympy as sm
import sympy.physics.mechanics as me
from sympy.physics.vector import Vector

from appell.errors import ModelDefinitionError, SingularKinematicsError
from appell.mechanics._gibbs import BodyGibbs, _constant_rotated, _tan_form
from appell.mechanics._speeds import _FORMS, AUTO_EXPLICIT_MAX_BODIES  # noqa: F401 - documented here

__all__ = ["AppellMethod", "BodyGibbs"]

_t = me.dynamicsymbols._t


class AppellMethod:
    r"""Gibbs–Appell equations of motion of a nonholonomic multibody system.

    Parameters
    ----------
    frame : ReferenceFrame
        The inertial frame (F0 of the paper).
    q_ind : sequence of dynamicsymbols
        Independent generalized coordinates.
    sigma : sequence of dynamicsymbols
        Pseudo-velocities.
    sigma_definitions : sequence of Expr
        ``sigma[i] = sigma_definitions[i]``, each linear in the coordinate rates
        (eq. 17).
    bodies : sequence of RigidBody or Particle
        Bodies whose mass centres' velocities (and frames' angular velocities) are
        known to sympy in ``frame``.
    loads : sequence of (Point, Vector) or (ReferenceFrame, Vector)
        Active forces on points and torques on frames; an internal torque is given as
        an equal and opposite pair (eqs. 40, 43, 47). sympy ``Force`` / ``Torque``
        objects are accepted too.
    q_dependent : sequence of dynamicsymbols, optional
        Coordinates eliminated by the holonomic constraints (``z_G`` of eq. 13).
    holonomic : sequence of Expr, optional
        Holonomic constraints ``f(q) = 0`` (eq. 13), one per dependent coordinate.
    nonholonomic : sequence of Expr, optional
        Velocity constraints ``g(q, q') = 0``, linear in ``q'`` (eqs. 10–11).
    inputs : sequence of Symbol or dynamicsymbols, optional
        Input symbols that appear in the loads (the motor torques, eq. 55).
    state : sequence of dynamicsymbols, optional
        Order of the first-order state used by ``mass_matrix_full``,
        ``forcing_full`` and the numeric code; defaults to ``[*q_ind, *sigma]``
        (KanesMethod's order). The paper's order (eq. 54) puts sigma first.
    potential_energy : Expr, optional
        Potential energy ``V(q)`` used by :attr:`energy`; by default the sum of the
        bodies' ``potential_energy`` attributes.
    expression_frames : mapping, optional
        Body -> frame in which its vectors are resolved. By default a neighbour of
        the body's frame in which its inertia stays constant is chosen (F2 for the
        wheel, F3 for the flywheels), which keeps expressions short.
    simplify : bool, optional
        Simplify the mass matrix, the kinematic matrix and the pseudo-forces with
        ``trigsimp`` (default True). The forcing is left unsimplified and is
        shortened by common-subexpression elimination when compiled.
    form : {"auto", "explicit"}, optional
        This constructor always forms the explicit equations (eqs. 19, 51); the implicit
        form, for systems beyond a few bodies, is built by :meth:`from_speeds`.

    Notes
    -----
    Since S is quadratic in the pseudo-accelerations the Appell equations are linear
    in them: ``mass_matrix[i, j] = d^2 S / dsigma'_i dsigma'_j`` and
    ``forcing[i] = Pi_i - dS/dsigma'_i |_{sigma'=0}``.
    """

    #: dependent speeds and the implicit pieces (set by :meth:`from_speeds`)
    u_dependent: sm.Matrix
    implicit: Any

    def __init__(
        self,
        frame: me.ReferenceFrame,
        q_ind: Sequence[sm.Function],
        sigma: Sequence[sm.Function],
        sigma_definitions: Sequence[sm.Expr],
        bodies: Sequence[me.RigidBody | me.Particle],
        loads: Sequence[Any] = (),
        *,
        q_dependent: Sequence[sm.Function] = (),
        holonomic: Sequence[sm.Expr] = (),
        nonholonomic: Sequence[sm.Expr] = (),
        inputs: Sequence[sm.Basic] = (),
        state: Sequence[sm.Function] | None = None,
        potential_energy: sm.Expr | None = None,
        expression_frames: Mapping[Any, me.ReferenceFrame] | None = None,
        simplify: bool = True,
        form: str = "auto",
    ) -> None:
        if form not in _FORMS:
            raise ModelDefinitionError(f"form={form!r} is not one of {', '.join(map(repr, _FORMS))}.")
        if form == "implicit":
            raise ModelDefinitionError(
                "form='implicit' needs the speeds given as in KanesMethod (kd_eqs, u_dependent, "
                "velocity_constraints); build the system with AppellMethod.from_speeds(...), or use "
                "form='explicit' with this constructor."
            )
        self.form = "explicit"
        if not isinstance(frame, me.ReferenceFrame):
            raise ModelDefinitionError(
                f"frame={frame!r} is not a sympy ReferenceFrame; pass the inertial frame of the system (F0)."
            )
        self.frame = frame
        self.q = sm.Matrix(list(q_ind))
        self.u = sm.Matrix(list(sigma))  # KanesMethod's name for the speeds
        self.sigma = self.u
        self.q_dependent = sm.Matrix(list(q_dependent))
        self.inputs = sm.Matrix(list(inputs))
        self.bodies = list(bodies)
        self.loads = [self._check_load(load) for load in loads]
        self._simplify = simplify
        self._expression_frames = dict(expression_frames or {})
        self._validate_symbols()
        self._sigma_definitions = [sm.sympify(e) for e in sigma_definitions]
        self._holonomic = [sm.sympify(e) for e in holonomic]
        self._nonholonomic = [sm.sympify(e) for e in nonholonomic]
        self._validate_counts()
        self.state = sm.Matrix(list(state)) if state is not None else sm.Matrix([*self.q, *self.u])
        if set(self.state) != set(self.q) | set(self.u) or len(self.state) != len(self.q) + len(self.u):
            raise ModelDefinitionError(
                f"state={list(self.state)} must list every independent coordinate and pseudo-velocity exactly once."
            )
        self._potential_energy = potential_energy
        self.q_all = sm.Matrix([*self.q, *self.q_dependent])
        self.u_all = self.u
        self.n_ind_q = len(self.q)
        self.n_ind_u = len(self.u)
        self.timings: dict[str, float] = {}
        self._derive()

    # ------------------------------------------------------------------ speeds form
    @classmethod
    def from_speeds(
        cls,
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
    ) -> AppellMethod:
        r"""Gibbs–Appell equations from speeds given as in :class:`~sympy.physics.mechanics.KanesMethod`.

        The pseudo-velocities are the independent speeds (``sigma = u_ind``, eq. 17 with the
        identity); the dependent speeds are eliminated through the velocity constraints, and
        the dependent coordinates are kept as coordinates, their holonomic constraints used
        only to complete a configuration by Newton's method (never solved symbolically).

        Parameters
        ----------
        frame : ReferenceFrame
            The inertial frame.
        q_ind, q_dependent : sequence of dynamicsymbols
            Independent and dependent coordinates (as KanesMethod's ``q_ind``,
            ``q_dependent``).
        u_ind, u_dependent : sequence of dynamicsymbols
            Independent speeds (the pseudo-velocities ``sigma``) and dependent speeds.
            A speed needs no coordinate behind it (e.g. a wheel's spin rate when its angle
            is ignorable).
        kd_eqs : sequence of Expr
            Kinematic differential equations ``= 0``, one per coordinate and each holding
            that coordinate's rate linearly on its own (``q1' - u1``, ``x' - f(q, u)``).
        velocity_constraints : sequence of Expr
            ``A_c(q) u = 0`` once ``q'`` is replaced: the nonholonomic constraints (eqs. 10–11)
            and the velocity form of every holonomic constraint; one per dependent speed.
        configuration_constraints : sequence of Expr
            Holonomic constraints ``f(q) = 0`` (eq. 13), one per dependent coordinate.
        bodies, loads, inputs, potential_energy, expression_frames
            As for :class:`AppellMethod`.
        state : sequence of dynamicsymbols, optional
            First-order state order; default ``[*q_ind, *q_dependent, *u_ind]``.
        form : {"auto", "explicit", "implicit"}
            ``"explicit"`` forms ``M`` and ``F`` (eq. 51) symbolically as the classic
            constructor does; it needs no dependent speeds or coordinates. ``"implicit"``
            forms only the per-body pieces of :mod:`appell.mechanics.implicit` and leaves the
            eliminations to the generated numeric code. ``"auto"`` is explicit for systems
            with at most :data:`AUTO_EXPLICIT_MAX_BODIES` bodies and no dependent speeds,
            implicit otherwise.

        Returns
        -------
        AppellMethod
            With ``form`` set. Implicit: :attr:`implicit` holds the pieces, :attr:`qdot` the
            kinematic equations; ``mass_matrix``/``forcing`` are not formed.
        """
        from appell.mechanics._speeds import init_from_speeds

        self = cls.__new__(cls)
        init_from_speeds(
            self,
            frame,
            q_ind,
            u_ind,
            kd_eqs,
            bodies,
            loads,
            q_dependent=q_dependent,
            configuration_constraints=configuration_constraints,
            u_dependent=u_dependent,
            velocity_constraints=velocity_constraints,
            inputs=inputs,
            state=state,
            potential_energy=potential_energy,
            expression_frames=expression_frames,
            form=form,
        )
        return self

    # ------------------------------------------------------------------ linearization
    def _numeric(self) -> dict[str, Any]:
        """The :func:`~appell.mechanics.codegen.method_numerics` of this system (memoized)."""
        cached = getattr(self, "_numeric_memo", None)
        if cached is not None:
            return cached
        from appell.mechanics.codegen import method_numerics

        self._numeric_memo = method_numerics(self)
        return self._numeric_memo

    def numeric_rhs(self, x: Any, params: Mapping[Any, float], inputs: Any = None) -> np.ndarray:
        """``x' = f(x, u)`` evaluated by the generated numeric code (either form).

        Parameters
        ----------
        x : array_like, shape (n,) or (N, n)
            States in the order of :attr:`state` (real or complex).
        params : mapping
            Value of every parameter symbol.
        inputs : array_like, optional
            Inputs in the order of :attr:`inputs` (zero by default).
        """
        num = self._numeric()
        missing = [s for s in num["params"] if s not in params]
        if missing:
            raise ModelDefinitionError(f"numeric_rhs needs a value for every parameter; missing {missing}.")
        p = np.array([float(params[s]) for s in num["params"]], dtype=float)
        X = np.asarray(x)
        U = np.zeros(X.shape[:-1] + (len(self.inputs),)) if inputs is None else np.asarray(inputs)
        if self.form != "implicit":
            U = np.broadcast_to(U, X.shape[:-1] + U.shape[-1:])
        return num["equations"].rhs(X, U, p)  # type: ignore[no-any-return]

    def linearize(
        self,
        op_point: Mapping[Any, float],
        params: Mapping[Any, float] | None = None,
        inputs: Mapping[Any, float] | None = None,
        *,
        constrained: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        r"""Numeric linearization ``(A, B)`` of ``x' = f(x, u)`` at an operating point.

        The derivatives are exact to round-off: the generated numeric code is evaluated at
        complex states (complex step, ``df/dx_j = Im f(x + i h e_j) / h``); nothing is
        differentiated symbolically (in either form).

        Parameters
        ----------
        op_point : mapping
            Value of every state symbol (:attr:`state`; coordinates and independent speeds).
            Dependent coordinates are completed by Newton's method on the configuration
            constraints (the given value is the starting guess, 0 when omitted).
        params : mapping, optional
            Value of every parameter symbol of the equations.
        inputs : mapping, optional
            Input values (zero by default).
        constrained : bool
            Fold the dependent coordinates into the independent ones along the constraint
            manifold, ``A[:, ind] += A[:, dep] dq_dep/dq_ind`` with
            ``dq_dep/dq_ind = -(df/dq_dep)^-1 df/dq_ind``, and zero the dependent columns
            (the linearization on the constraint manifold, as KanesMethod's linearizer).

        Returns
        -------
        A : ndarray, shape (n, n)
        B : ndarray, shape (n, m)
            In the order of :attr:`state` and :attr:`inputs`.
        """
        num = self._numeric()
        params = dict(params or {})
        missing = [s for s in num["params"] if s not in params]
        if missing:
            raise ModelDefinitionError(
                f"linearize needs a value for every parameter; missing {missing}. Pass params={{symbol: value}}."
            )
        p = np.array([float(params[s]) for s in num["params"]], dtype=float)
        dep = set(self.q_dependent)
        absent = [s for s in self.state if s not in op_point and s not in dep]
        if absent:
            raise ModelDefinitionError(
                f"op_point has no value for {absent}; give every coordinate and independent speed."
            )
        x = np.array([float(op_point.get(s, 0.0)) for s in self.state])
        u = np.array([float((inputs or {}).get(s, 0.0)) for s in self.inputs])
        eq = num["equations"]
        x = eq.complete_configuration(x, p)  # the dependent coordinates (none in the explicit form)
        A, B = eq.jacobian(x, u, p)  # the complex step on the generated code, in either form
        if constrained and eq.n_holonomic:
            A = eq.fold_dependent(A, x, p)
        return A, B

    # ------------------------------------------------------------------ validation
    _EXPLICIT_ONLY = frozenset(
        {
            "mass_matrix",
            "forcing",
            "kinematic_matrix",
            "kinematic_system",
            "kinematic_determinant",
            "pseudo_forces",
            "virtual_power",
            "body_gibbs",
            "kinetic_energy",
            "energy",
            "potential_energy",
        }
    )

    def __getattr__(self, name: str) -> Any:
        # only reached when the attribute is missing: say why for the implicit form
        if name in AppellMethod._EXPLICIT_ONLY and self.__dict__.get("form") == "implicit":
            raise AttributeError(
                f"{name} is not formed in the implicit form (it would need the symbolic eliminations that do "
                "not scale); use the per-body pieces in .implicit, .linearize(...) or .numeric_rhs(...), or "
                "form='explicit' for a small system."
            )
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _validate_symbols(self) -> None:
        for name, group in (
            ("q_ind", self.q),
            ("sigma", self.u),
            ("q_dependent", self.q_dependent),
        ):
            for s in group:
                if not (isinstance(s, sm.core.function.AppliedUndef) and s.args == (_t,)):
                    raise ModelDefinitionError(
                        f"{name} entry {s!r} is not a dynamicsymbol of time; create it with "
                        "sympy.physics.mechanics.dynamicsymbols."
                    )
        seen = list(self.q) + list(self.u) + list(self.q_dependent)
        if len(set(seen)) != len(seen):
            raise ModelDefinitionError(
                "a symbol appears twice among q_ind, sigma and q_dependent: "
                f"{seen}; each coordinate and pseudo-velocity must be distinct."
            )
        for body in self.bodies:
            if not isinstance(body, (me.RigidBody, me.Particle)):
                raise ModelDefinitionError(f"body {body!r} is not a sympy RigidBody or Particle.")

    def _validate_counts(self) -> None:
        n_q, n_s = len(self.q), len(self.u)
        if len(self._sigma_definitions) != n_s:
            raise ModelDefinitionError(
                f"{len(self._sigma_definitions)} sigma_definitions for {n_s} pseudo-velocities; "
                "give one definition (eq. 17) per pseudo-velocity."
            )
        if len(self._holonomic) != len(self.q_dependent):
            raise ModelDefinitionError(
                f"{len(self._holonomic)} holonomic constraints for {len(self.q_dependent)} "
                "dependent coordinates; give one constraint per dependent coordinate."
            )
        if n_s + len(self._nonholonomic) != n_q:
            raise ModelDefinitionError(
                f"{n_s} pseudo-velocities + {len(self._nonholonomic)} nonholonomic constraints "
                f"!= {n_q} independent coordinates: the kinematic system (eq. 18) must be square."
            )
        qd_all = [s.diff(_t) for s in [*self.q, *self.q_dependent]]
        qd_m = sm.Matrix(qd_all)
        for i, expr in enumerate(self._sigma_definitions + self._nonholonomic):
            what = f"sigma_definitions[{i}]" if i < n_s else f"nonholonomic[{i - n_s}]"
            if any(expr.has(s) for s in self.u):
                raise ModelDefinitionError(f"{what} = {expr} contains a pseudo-velocity.")
            # linear in the rates: the coefficients of the rates contain no rate
            coeffs = sm.Matrix([expr]).jacobian(qd_m)
            bad = [qd for qd in qd_all if coeffs.has(qd)]
            if bad:
                raise ModelDefinitionError(
                    f"{what} = {expr} is not linear in {bad[0]}; pseudo-velocities and "
                    "velocity constraints must be linear in the coordinate rates."
                )

    def _check_load(self, load: Any) -> tuple[Any, Vector]:
        if isinstance(load, (me.Force, me.Torque)) or (isinstance(load, tuple) and len(load) == 2):
            where, vec = load[0], load[1]
        else:
            raise ModelDefinitionError(f"load {load!r} is not a (Point, Vector) or (ReferenceFrame, Vector) pair.")
        if not isinstance(where, (me.Point, me.ReferenceFrame)):
            raise ModelDefinitionError(
                f"load {load!r}: the first element must be a Point (force) or a ReferenceFrame (torque)."
            )
        if vec == 0:
            vec = Vector(0)
        if not isinstance(vec, Vector):
            raise ModelDefinitionError(f"load {load!r}: the second element must be a Vector.")
        return where, vec

    # ------------------------------------------------------------------ derivation
    def _trig(self, expr: sm.Expr) -> sm.Expr:
        return sm.trigsimp(expr) if self._simplify else expr

    def _trig_poly(self, expr: sm.Expr) -> sm.Expr:
        """Cheap canonical form of a polynomial in sines and cosines.

        Expands and rewrites ``sin(a)**2`` as ``1 - cos(a)**2`` so that Pythagorean
        identities cancel exactly; much faster than ``trigsimp`` on large sums.
        """
        if not self._simplify:
            return expr
        tans = {t: sm.sin(t.args[0]) / sm.cos(t.args[0]) for t in expr.atoms(sm.tan)}
        expr = sm.expand(expr.xreplace(tans) if tans else expr)

        def rewrite(e: sm.Basic) -> sm.Basic:
            if e.is_Pow and isinstance(e.base, sm.sin) and e.exp.is_Integer and e.exp >= 2:
                k = int(e.exp)
                return (1 - sm.cos(e.base.args[0]) ** 2) ** (k // 2) * e.base ** (k % 2)
            return e

        pows = {p: rewrite(p) for p in expr.atoms(sm.Pow)}
        pows = {k: v for k, v in pows.items() if k != v}
        return sm.expand(expr.xreplace(pows)) if pows else expr

    def _trig_linear(self, expr: sm.Expr) -> sm.Expr:
        """Simplify an expression linear in sigma coefficient by coefficient.

        Velocities are linear in the pseudo-velocities; simplifying each (small)
        trigonometric coefficient is far cheaper than simplifying the whole sum.
        """
        if not self._simplify:
            return expr
        expr = sm.expand(expr)
        out = sm.S.Zero
        rest = expr
        for s in self.u:
            c = expr.coeff(s)
            if c != 0:
                out += sm.factor_terms(self._trig_poly(c)) * s
                rest -= c * s
        rest = sm.expand(rest)
        return out + (self._trig_poly(rest) if rest != 0 else 0)

    def _derive(self) -> None:
        t0 = time.perf_counter()
        self._solve_holonomic()
        self._solve_kinematics()
        self.timings["kinematics"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._gibbs_functions()
        self.timings["gibbs"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._pseudo_forces()
        self.timings["pseudo_forces"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        self._appell_equations()
        self.timings["appell"] = time.perf_counter() - t0

    def _solve_holonomic(self) -> None:
        self._dep_subs: dict[sm.Basic, sm.Expr] = {}
        if not self._holonomic:
            return
        sol = sm.solve(self._holonomic, list(self.q_dependent), dict=True)
        if len(sol) != 1:
            raise ModelDefinitionError(
                f"the holonomic constraints {self._holonomic} do not give one explicit "
                f"solution for {list(self.q_dependent)} (found {len(sol)})."
            )
        for qdep in self.q_dependent:
            expr = sol[0][qdep]
            self._dep_subs[qdep] = expr
            self._dep_subs[qdep.diff(_t)] = expr.diff(_t)

    def _solve_kinematics(self) -> None:
        """Solve eq. 18 for q' in terms of sigma (eq. 19)."""
        qd = sm.Matrix([s.diff(_t) for s in self.q])
        rows = [e.subs(self._dep_subs) for e in self._sigma_definitions + self._nonholonomic]
        rows_m = sm.Matrix(rows)
        coeff = rows_m.jacobian(qd)
        rest = (rows_m - coeff * qd).applyfunc(sm.expand)
        target = sm.Matrix([*self.u, *([0] * len(self._nonholonomic))]) - rest
        self.kinematic_system = coeff  # the square matrix of eq. 18
        det = self._trig(coeff.det(method="berkowitz"))
        det = sm.factor(det) if self._simplify else det
        self.kinematic_determinant = det
        if det == 0:
            raise SingularKinematicsError(
                "the kinematic system (eq. 18) is singular everywhere: the chosen "
                "pseudo-velocities and constraints do not determine the coordinate rates."
            )
        sol = coeff.LUsolve(target)
        # linear in sigma: canonicalize coefficient by coefficient (cheaper than trigsimp),
        # then write sin/cos back as tan for the display of eq. 19
        sol = sol.applyfunc(lambda e: _tan_form(self._trig_linear(sm.cancel(e))))
        self.qdot = sol  # q' as functions of q and sigma (eq. 19)
        self.kinematic_matrix = sol.jacobian(self.u)  # W(q); entries already canonical
        self.kdes = qd - sol  # kinematic differential equations, = 0
        self._kin_subs = dict(zip(qd, sol))
        for qdep in self.q_dependent:
            dep_rate = self._dep_subs[qdep.diff(_t)].subs(self._kin_subs)
            self._kin_subs[qdep.diff(_t)] = dep_rate
            self._kin_subs[qdep] = self._dep_subs[qdep]

    def _to_sigma(self, expr: Any) -> Any:
        """Replace coordinate rates (and dependent coordinates) by their sigma forms."""
        # substitute rates first so that derivatives of dependent coordinates resolve
        # xreplace: exact atom replacement, much faster than subs on large expressions
        rates = {k: v for k, v in self._kin_subs.items() if isinstance(k, sm.Derivative)}
        coords = {k: v for k, v in self._kin_subs.items() if not isinstance(k, sm.Derivative)}
        out = expr.xreplace(rates)
        return out.xreplace(coords) if coords else out

    @staticmethod
    def _frames_related(a: me.ReferenceFrame, b: me.ReferenceFrame) -> bool:
        try:
            a.dcm(b)
        except ValueError:
            return False
        return True

    def _expression_frame(self, body: Any) -> me.ReferenceFrame:
        if body in self._expression_frames:
            return self._expression_frames[body]
        if isinstance(body, me.Particle):
            return self.frame
        inertia = body.central_inertia
        # the frame the inertia was written in (eqs. 21, 27, 34 use F2 and F3) is the
        # natural choice: there its components are the constants the user gave
        own = {v.args[0][1] for _, v1, v2 in inertia.args for v in (v1, v2) if v.args}
        if len(own) == 1:
            frame = own.pop()
            if frame is body.frame or frame in body.frame._dcm_dict or self._frames_related(frame, body.frame):
                return frame
            if not self._frames_related(body.frame, self.frame):
                # a body frame known by its angular velocity only (a spin with no angle
                # coordinate): the inertia's own frame is the one its orientation is known in
                return frame
        current = body.frame
        visited = {current}
        J_cur = inertia.to_matrix(current)
        # walk to neighbouring frames while the inertia stays constant in them
        while True:
            best = None
            best_cost = None
            for nb in list(current._dcm_dict.keys()):
                if nb in visited:
                    continue
                visited.add(nb)
                D = nb.dcm(current)  # a direct neighbour: one elementary rotation
                if not _constant_rotated(D, J_cur):
                    continue
                cost = len(me.find_dynamicsymbols(nb.dcm(self.frame)))
                if best_cost is None or cost < best_cost:
                    best, best_cost = nb, cost
            if best is None:
                return current
            J_cur = inertia.to_matrix(best)
            current = best

    def _gibbs_functions(self) -> None:
        n = len(self.u)
        self._sd = sm.Matrix(sm.symbols(f"_sigmadot1:{n + 1}"))
        self._sd_subs = {s.diff(_t): d for s, d in zip(self.u, self._sd)}
        self.body_gibbs: list[BodyGibbs] = []
        self._terms: list[tuple[Any, sm.Matrix, sm.Matrix, sm.Matrix, sm.Matrix]] = []
        total = sm.S.Zero
        kinetic = sm.S.Zero
        for body in self.bodies:
            ef = self._expression_frame(body)
            try:
                vel = body.masscenter.vel(self.frame)
            except ValueError as exc:
                raise ModelDefinitionError(
                    f"the velocity of {body.masscenter.name} in {self.frame.name} is unknown: "
                    f"{exc}. Set the velocity of a point of the kinematic chain."
                ) from exc
            v = vel.to_matrix(ef).applyfunc(lambda e: self._trig_linear(self._to_sigma(e)))
            if isinstance(body, me.RigidBody):
                w_body = body.frame.ang_vel_in(self.frame).to_matrix(ef)
                w_body = w_body.applyfunc(lambda e: self._trig_linear(self._to_sigma(e)))
                J = body.central_inertia.to_matrix(ef).applyfunc(self._trig_poly)
            else:
                w_body = sm.zeros(3, 1)
                J = sm.zeros(3, 3)
            w_frame = ef.ang_vel_in(self.frame).to_matrix(ef)
            w_frame = w_frame.applyfunc(lambda e: self._trig_linear(self._to_sigma(e)))
            # time derivatives in the inertial frame via frame derivatives (eq. 25)
            acc = (self._to_sigma(v.diff(_t)) + w_frame.cross(v)).xreplace(self._sd_subs)
            alpha = (self._to_sigma(w_body.diff(_t)) + w_frame.cross(w_body)).xreplace(self._sd_subs)
            m = body.mass
            gibbs = m * (acc.T * acc)[0] / 2 + (alpha.T * J * alpha)[0] / 2 + (alpha.T * w_body.cross(J * w_body))[0]
            ke = m * (v.T * v)[0] / 2 + (w_body.T * J * w_body)[0] / 2
            self.body_gibbs.append(BodyGibbs(body.name, ef, v, w_body, acc, alpha, gibbs, ke))
            self._terms.append((m, J, w_body, acc, alpha))
            total += gibbs
            kinetic += ke
        self._gibbs_sd = total  # in terms of the plain symbols _sigmadot
        self.kinetic_energy = kinetic
        if self._potential_energy is not None:
            pe = sm.sympify(self._potential_energy)
        else:
            pe = sum((b.potential_energy for b in self.bodies), sm.S.Zero)
        self.potential_energy = self._to_sigma(pe)
        self.energy = self.kinetic_energy + self.potential_energy

    @property
    def gibbs_function(self) -> sm.Expr:
        """The total acceleration energy S (eq. 20), in terms of q, sigma and sigma'."""
        back = {d: s.diff(_t) for s, d in zip(self.u, self._sd)}
        return self._gibbs_sd.xreplace(back)

    def reduced_gibbs(self, body: int | str | None = None) -> sm.Expr:
        """S (or one body's S_i) without the terms free of sigma' (eqs. 26, 33, 37, 38).

        Parameters
        ----------
        body : int or str, optional
            Index or name of a body; the total when omitted.
        """
        if body is None:
            expr = self._gibbs_sd
        else:
            bodies = self.body_gibbs
            match = [b for i, b in enumerate(bodies) if body in (i, b.name)]
            if not match:
                raise ModelDefinitionError(f"body={body!r} is not one of {[b.name for b in bodies]}.")
            expr = match[0].gibbs
        zero = {d: sm.S.Zero for d in self._sd}
        reduced = sm.expand(expr - expr.xreplace(zero))
        back = {d: s.diff(_t) for s, d in zip(self.u, self._sd)}
        return reduced.xreplace(back)

    def _pseudo_forces(self) -> None:
        """Pi_i: coefficients of delta sigma_i in the virtual power (eqs. 41–49)."""
        n = len(self.u)
        pis = [sm.S.Zero] * n
        for where, vec in self.loads:
            if isinstance(where, me.Point):
                vel = where.vel(self.frame)
            else:
                vel = where.ang_vel_in(self.frame)
            vel = Vector([(self._to_sigma(m), f) for m, f in vel.args])
            partials = me.partial_velocity([vel], list(self.u), self.frame)[0]
            for i, p in enumerate(partials):
                pis[i] += vec.dot(p)
        self.pseudo_forces = sm.Matrix(pis).applyfunc(lambda e: sm.factor_terms(self._trig_poly(self._to_sigma(e))))
        delta = sm.Matrix(sm.symbols(f"delta_sigma1:{n + 1}"))
        self.virtual_power = (self.pseudo_forces.T * delta)[0]

    def _appell_equations(self) -> None:
        """dS/dsigma'_i = Pi_i (eq. 50), arranged as M sigma' = F (eq. 51).

        S is quadratic in sigma', so with the partial accelerations
        ``P_a = da/dsigma'`` and ``P_alpha = dalpha/dsigma'`` of each body

            dS/dsigma' = sum m P_a^T a + P_alpha^T (J alpha + omega x J omega),

        which gives ``M = sum m P_a^T P_a + P_alpha^T J P_alpha`` and the sigma'-free
        part at sigma' = 0, without differentiating the (large) expanded S.
        """
        n = len(self.u)
        zero = {d: sm.S.Zero for d in self._sd}
        mass = sm.zeros(n, n)
        inertial = sm.zeros(n, 1)
        for m, J, w, acc, alpha in self._terms:
            Pa = acc.jacobian(self._sd)
            Pw = alpha.jacobian(self._sd)
            a0 = acc.xreplace(zero)
            alpha0 = alpha.xreplace(zero)
            mass += m * (Pa.T * Pa) + Pw.T * J * Pw
            inertial += m * (Pa.T * a0) + Pw.T * (J * alpha0 + w.cross(J * w))
        self.mass_matrix = mass.applyfunc(lambda e: sm.factor_terms(self._trig_poly(e)))
        self.forcing = self.pseudo_forces - inertial
        self._inertial_forces = inertial

    @property
    def appell_equations(self) -> list[sm.Eq]:
        """The Appell equations dS/dsigma'_i = Pi_i (eq. 50), differentiated from S itself."""
        back = {d: s.diff(_t) for s, d in zip(self.u, self._sd)}
        grad = [sm.diff(self._gibbs_sd, d) for d in self._sd]
        return [sm.Eq(g.xreplace(back), p) for g, p in zip(grad, self.pseudo_forces)]

    # ------------------------------------------------------------------ full state
    @property
    def mass_matrix_full(self) -> sm.Matrix:
        """Mass matrix of the whole first-order state (order :attr:`state`)."""
        nq, n = len(self.q), len(self.state)
        full = sm.zeros(n, n)
        index = {s: i for i, s in enumerate(self.state)}
        iq = [index[s] for s in self.q]
        iu = [index[s] for s in self.u]
        for i in iq:
            full[i, i] = 1
        for a, i in enumerate(iu):
            for b, j in enumerate(iu):
                full[i, j] = self.mass_matrix[a, b]
        del nq
        return full

    @property
    def forcing_full(self) -> sm.Matrix:
        """Right-hand side of the whole first-order state (order :attr:`state`)."""
        index = {s: i for i, s in enumerate(self.state)}
        full = sm.zeros(len(self.state), 1)
        for k, s in enumerate(self.q):
            full[index[s]] = self.qdot[k]
        for k, s in enumerate(self.u):
            full[index[s]] = self.forcing[k]
        return full

    def rhs(self) -> sm.Matrix:
        """Explicit symbolic right-hand side ``x' = f(x, u)`` (order :attr:`state`).

        Solves the small mass matrix symbolically with LU; meant for inspection. The
        numeric code never inverts a symbolic matrix.
        """
        sigma_dot = self.mass_matrix.LUsolve(self.forcing)
        index = {s: i for i, s in enumerate(self.state)}
        full = sm.zeros(len(self.state), 1)
        for k, s in enumerate(self.q):
            full[index[s]] = self.qdot[k]
        for k, s in enumerate(self.u):
            full[index[s]] = sigma_dot[k]
        return full

    def input_power(self) -> sm.Expr:
        """Power of the input loads: ``sum_i sigma_i dPi_i/du . u``.

        With ideal rolling constraints the energy changes only through this power.
        """
        if not len(self.inputs):
            return sm.S.Zero
        if self.form == "implicit":  # over all speeds: sum_i u_i df_i/du_in . u_in
            jac = self.implicit.active_forces.jacobian(self.inputs)
            return sm.expand((self.u_all.T * jac * self.inputs)[0])
        jac = self.pseudo_forces.jacobian(self.inputs)
        return sm.expand((self.u.T * jac * self.inputs)[0])

    def free_symbols(self) -> set[sm.Symbol]:
        """Constant symbols (parameters and inputs) of the equations."""
        if self.form == "implicit":
            pc = self.implicit
            exprs: Iterable[sm.Basic] = [pc.qdot, pc.constraint_matrix, pc.active_forces, pc.potential_energy]
            exprs = [*exprs, *(b.partial_velocity for b in pc.bodies), *(b.inertia for b in pc.bodies)]
            exprs = [*exprs, *(b.mass for b in pc.bodies), *(b.acceleration_rest for b in pc.bodies)]
            exprs = [*exprs, pc.configuration_constraints]
        else:
            exprs = [self.mass_matrix, self.forcing, self.qdot, self.energy]
        out: set[sm.Symbol] = set()
        for e in exprs:
            out |= {s for s in e.free_symbols if s != _t}
        return out
