"""The autonomous unicycle on a slipping tyre contact (issue #14).

Same bodies, frames and loads as :class:`appell.models.unicycle.Unicycle` (seed paper,
sections 2–3), derived with the same :class:`~appell.mechanics.AppellMethod`, but the two
no-slip constraints (eqs. 10–11) are dropped: the longitudinal and lateral velocities of
the wheel's material contact point P along ``x1`` and ``y1``,

    v_sx = v_P . x1,      v_sy = v_P . y1,

become pseudo-velocities (eq. 17 gets two rows), so the state has 16 entries

    (sigma1..sigma6, theta, gamma, psi, x_G, y_G, phi, alpha, beta, v_sx, v_sy)

(the paper's eq. 54 with the slip velocities appended, so that index-based laws such as
the PD law of eq. 68 keep working). The contact force ``F_x x1 + F_y y1`` at P and the
rolling-resistance moment about ``y1`` on the wheel are applied loads from a tyre law
(:mod:`appell.models.tyre`).

Normal force
------------
The vertical constraint ``z_G = R cos(theta)`` (eq. 13) is kept, so the normal force N is a
constraint force that does no virtual work. It is reconstructed from the vertical momentum
balance of the whole system,

    N = (m_w + m + m_b + m_s) g + sum_i m_i a_i . z0,

which is linear in sigma' (``N = n0(x) + n(x) . sigma'``). All tyre laws give forces
proportional to N (``F = N f(slip)``), so the pseudo-forces are ``Pi = Pi0 + N pi(x)`` and the
Appell equations (eq. 51) with the normal force eliminated in closed form are

    (M - pi n^T) sigma' = F0 + pi n0,

a linear system of the same size, solved per step by the generic numeric layer. The
``mass_matrix`` of this model is that (non-symmetric) matrix.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from appell.codegen.emit import emit_rhs_dense
from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.base import Model, SymbolicResult
from appell.models.components import TyreContact
from appell.models.geometry import Scene
from appell.models.protocol import FallCondition
from appell.models.tyre import LinearTyre, MagicFormulaTyre, TyreLaw
from appell.models.unicycle import (
    _OPERATING_POINT,
    _PARAMETERS,
    INPUT_NAMES,
    STATE_NAMES,
    WHEEL_MOTOR_RATES,
    mass_centre_velocity,
    straight_running,
)

__all__ = [
    "SLIP_THRESHOLD",
    "TYRE_STATE_NAMES",
    "LaggedMagicFormulaTyreUnicycle",
    "LaggedTyreUnicycle",
    "MagicFormulaTyreUnicycle",
    "TyreUnicycle",
    "tyre_model_class",
]

#: Friction use ``sqrt(F_x^2 + F_y^2) / (mu N)`` from which the contact counts as sliding.
SLIP_THRESHOLD = 0.99

#: State order: eq. 54, then the slip velocities of the contact point.
TYRE_STATE_NAMES = (*STATE_NAMES, "v_sx", "v_sy")
_SIGMA_NAMES = (*TYRE_STATE_NAMES[:6], "v_sx", "v_sy")
#: the lag states of a tyre with relaxation length (Pacejka 2012, ch. 7)
LAG_STATE_NAMES = ("kappa_lag", "s_y_lag")
#: rows of the base layer's [sigma'; q'; lag'] in this model's state order
_PERM = np.array([0, 1, 2, 3, 4, 5, 8, 9, 10, 11, 12, 13, 14, 15, 6, 7, 16, 17])
_CONTACT_OUTPUTS = ("N", "F_x", "F_y", "kappa", "s_y", "V_cx", "M_roll", "P_slip", "P_roll")


def _tyre_models(tyre: TyreLaw) -> type[Model]:
    """The variant derived for the law ``tyre`` (:func:`tyre_model_class`, defined below)."""
    return tyre_model_class(tyre)


class TyreUnicycle(Model):
    """The unicycle with a slipping tyre contact (16 states), linear tyre law by default.

    Parameters
    ----------
    tyre : TyreLaw, optional
        :class:`~appell.models.tyre.LinearTyre` (default) or
        :class:`~appell.models.tyre.MagicFormulaTyre`; its fields become run-time
        parameters of the generated code (a new law value needs no re-derivation).
    **params : float
        Any of the unicycle's parameters (Table 2) or of the tyre law's fields (these
        override the values of ``tyre``).

    Examples
    --------
    >>> from appell.models.tyre import LinearTyre
    >>> model = TyreUnicycle(tyre=LinearTyre(mu=0.8))
    >>> model.rhs(model.operating_point(speed=5.0), [0.0, 0.0, 0.0]).shape
    (16,)
    """

    name = "tyre_unicycle"
    tyre_class: ClassVar[type[TyreLaw]] = LinearTyre
    #: whether the slips reach the force law through relaxation-length lags (2 more states)
    lagged: ClassVar[bool] = False
    #: the tyre contact: the law family (and lag) this class is derived for, and the family's variants
    #: the no-slip unicycle's sensor bodies and encoders (the same mechanics)
    sensor_bodies = ("body", "balance", "steer", "wheel")
    encoder_angles: ClassVar[dict[str, str]] = {"wheel": "phi - gamma", "balance": "alpha", "steer": "beta"}
    components: ClassVar[tuple[Any, ...]] = (TyreContact(LinearTyre, lagged=False, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + LinearTyre.default_parameters()
    state_names: ClassVar[tuple[str, ...]] = TYRE_STATE_NAMES
    input_names = INPUT_NAMES
    sigma_names = _SIGMA_NAMES
    state_units: ClassVar[tuple[str, ...]] = ("rad/s",) * 6 + (
        "rad",
        "rad",
        "rad",
        "m",
        "m",
        "rad",
        "rad",
        "rad",
        "m/s",
        "m/s",
    )
    input_units = ("N m", "N m", "N m")
    angle_states = ("theta", "gamma", "psi", "phi", "alpha", "beta")
    cyclic_coordinates = ("psi", "x_G", "y_G", "phi", "alpha", "beta")
    #: the flywheel each motor drives (for the flywheel-speed limit), as in the no-slip model
    motor_coordinates: ClassVar[dict[str, str]] = {"M_b": "alpha", "M_s": "beta"}
    #: the wheel motor turns at phi' - gamma', as in the no-slip model
    motor_relative_rates: ClassVar[dict[str, tuple[str, str]]] = WHEEL_MOTOR_RATES
    fall = FallCondition(("theta", "gamma"), math.radians(80.0), "the body fell over")
    monitored_states = ("theta", "gamma", "psi")
    operating_point_parameters = _OPERATING_POINT
    derived_units: ClassVar[dict[str, str]] = {
        "speed": "m/s",
        "V_cx": "m/s",
        "slip_velocity_x": "m/s",
        "slip_velocity_y": "m/s",
        "slip_ratio": "",
        "slip_angle": "rad",
        "F_x": "N",
        "F_y": "N",
        "N": "N",
        "friction_use": "",
        "M_roll": "N m",
        "P_slip": "W",
        "P_roll": "W",
    }
    final_outputs: ClassVar[dict[str, str]] = {"final_speed": "speed"}
    pd_channels = (("w", "M_w", "gamma"), ("b", "M_b", "theta"), ("s", "M_s", "psi"))
    pd_default_gains = (15.0, 15.0, 30.0, 15.0, 15.0, 15.0)
    #: the paper's PD law (eqs. 67-68) with the gains (72); it reads states 0–8 only
    default_controller_name = "pd"
    citation = (
        "X. Cao, D. C. Bui, D. Takács, G. Orosz, Autonomous Unicycle (Appellian approach), with the "
        "tyre contact of H. B. Pacejka, Tire and Vehicle Dynamics, 3rd ed., 2012."
    )

    def __new__(cls, tyre: TyreLaw | None = None, **params: float) -> TyreUnicycle:
        """Pick the variant derived for ``type(tyre)`` (one derivation per law family)."""
        if tyre is None or (type(tyre) is cls.tyre_class and (tyre.relaxation_length > 0) == cls.lagged):
            return super().__new__(cls)
        for variant in _VARIANTS:
            if type(tyre) is variant.tyre_class and (tyre.relaxation_length > 0) == variant.lagged:
                if not issubclass(variant, cls):
                    raise InvalidParameterError(
                        f"{cls.__name__} is derived for {cls.tyre_class.__name__}, not "
                        f"{type(tyre).__name__}; use TyreUnicycle(tyre=...)."
                    )
                return super().__new__(variant)
        raise InvalidParameterError(
            f"tyre={tyre!r} is not a supported tyre law; give a LinearTyre or a MagicFormulaTyre (appell.models.tyre)."
        )

    def __init__(self, tyre: TyreLaw | None = None, **params: float) -> None:
        law = self.tyre_class() if tyre is None else tyre
        if tyre is None and self.lagged:
            # the relaxation length the lagged model declares (a default law has none)
            law = dataclasses.replace(law, relaxation_length=self._default("relaxation_length"))
        tyre_fields = set(law.field_names())
        overrides = {k: v for k, v in params.items() if k in tyre_fields}
        if overrides:
            law = dataclasses.replace(law, **overrides)
        if (law.relaxation_length > 0) != self.lagged:
            raise InvalidParameterError(
                f"relaxation_length={law.relaxation_length} m does not fit {type(self).__name__}, "
                f"which is derived {'with' if self.lagged else 'without'} lag states; create the model "
                "as TyreUnicycle(tyre=...), which picks the variant."
            )
        rest = {k: v for k, v in params.items() if k not in tyre_fields}
        super().__init__(**{**law.values(self.lagged), **rest})
        self.tyre = law

    def __reduce__(self) -> Any:
        return (_rebuild, (type(self), self.tyre, {p.name: self.params[p.name] for p in _PARAMETERS}))

    # ----------------------------------------------------------- derivation
    @classmethod
    def _source_files(cls) -> list[Path]:
        here = Path(__file__).resolve().parent
        return [*super()._source_files(), here / "tyre.py", here / "unicycle.py"]

    @classmethod
    def build(cls) -> tuple[Any, dict[str, Any]]:
        """The unicycle of eqs. 1–49 without eqs. 10–11, slip velocities as pseudo-velocities.

        Returns
        -------
        tuple
            ``(AppellMethod, {parameter name: symbol})``; the contact loads carry the
            plain symbols ``F_x_c``, ``F_y_c`` (N, along x1, y1 at P) and ``M_roll_c``
            (N m about y1 on the wheel), replaced by the tyre law in :meth:`derive`.
        """
        import sympy as sm
        import sympy.physics.mechanics as me

        from appell.mechanics import AppellMethod
        from appell.models.unicycle import unicycle_mechanics

        psyms = {p.name: sm.Symbol(p.name, positive=True) if p.positive else sm.Symbol(p.name) for p in cls.parameters}
        R = psyms["R"]
        u = unicycle_mechanics(psyms)  # the same bodies, frames and motor loads as the no-slip model
        F0, F1, F2, origin, G, P = u.F0, u.F1, u.F2, u.origin, u.G, u.P
        v_sx, v_sy = me.dynamicsymbols("v_sx v_sy")
        F_x, F_y, M_roll = sm.symbols("F_x_c F_y_c M_roll_c")
        v_P = P.vel(F0)
        w_wheel = u.wheel_frame.ang_vel_in(F0)
        # slip velocities replace the constraints of eqs. 10-11
        definitions = [*u.definitions, v_P.dot(F1.x), v_P.dot(F1.y)]
        loads = [
            *u.loads,
            (P, F_x * F1.x + F_y * F1.y),  # tyre force at the material contact point
            (u.wheel_frame, M_roll * F1.y),  # rolling resistance (normal force ahead of P)
        ]
        method = AppellMethod(
            F0,
            u.q,
            [*u.sigma, v_sx, v_sy],
            definitions,
            u.bodies,
            loads,
            q_dependent=[u.z_G],
            holonomic=[u.z_G - R * sm.cos(u.theta)],
            inputs=u.inputs,
            state=[*u.sigma, *u.q, v_sx, v_sy],
        )
        # quantities the tyre law and the energy balance need, in sigma form
        C = G.locatenew("C", -R * F2.z)  # geometric contact point (moves with the frame F2)
        v_C = C.pos_from(origin).dt(F0)
        method.tyre_extras = {
            "V_cx": method._trig_linear(method._to_sigma(v_C.dot(F1.x))),
            "omega_roll": method._trig_linear(method._to_sigma(w_wheel.dot(F1.y))),
        }
        return method, psyms

    @classmethod
    def _extras(cls, method: Any, to_plain: Any) -> dict[str, Any]:
        import sympy as sm

        z0 = method.frame.z
        vertical = sm.S.Zero
        for bg, body in zip(method.body_gibbs, method.bodies):
            z_ef = sm.Matrix([z0.dot(bg.frame.x), z0.dot(bg.frame.y), z0.dot(bg.frame.z)])
            vertical += body.mass * (bg.acceleration.T * z_ef)[0]
        return {
            "vertical_momentum_rate": to_plain(vertical),
            "sigmadot_symbols": list(method._sd),
            "V_cx": to_plain(method.tyre_extras["V_cx"]),
            "omega_roll": to_plain(method.tyre_extras["omega_roll"]),
            "input_power_matrix": to_plain(method.pseudo_forces.jacobian(method.inputs)),
            "qdot_order": [str(s.func) for s in method.q],
        }

    @classmethod
    def derive(cls) -> SymbolicResult:
        """Derive once with generic contact loads, then insert the tyre law and eliminate N.

        The law's coefficients are the model parameters (symbols), so changing a law value
        changes only the parameter vector of the generated code.
        """
        import sympy as sm

        sym = super().derive()
        ex = sym.extras
        P = {p.name: sym.params[i] for i, p in enumerate(cls.parameters)}
        st = {s.name: s for s in sym.state}
        F_x, F_y, M_roll = sm.symbols("F_x_c F_y_c M_roll_c")
        N = sm.Symbol("N_c")
        sd = ex.pop("sigmadot_symbols")

        V_cx = ex["V_cx"]
        V_ref = sm.sqrt(V_cx**2 + P["low_speed"] ** 2)
        kappa = -st["v_sx"] / V_ref
        s_y = -st["v_sy"] / V_ref
        camber = -st["theta"]
        if cls.lagged:
            # first-order lags sigma s_lag' + V_ref s_lag = V_ref s (Pacejka 2012, ch. 7)
            lag = [sm.Symbol(n) for n in LAG_STATE_NAMES]
            sym.state = [*sym.state, *lag]
            sigma_r = P["relaxation_length"]
            rates = [(-st["v_sx"] - V_ref * lag[0]) / sigma_r, (-st["v_sy"] - V_ref * lag[1]) / sigma_r]
            sym.qdot = sm.Matrix([*sym.qdot, *rates])
            fx, fy = cls.tyre_class.coefficients(lag[0], lag[1], camber, P, lib=sm)
        else:
            fx, fy = cls.tyre_class.coefficients(kappa, s_y, camber, P, lib=sm)
        m_roll = -P["rolling_resistance"] * P["R"] * sm.tanh(P["R"] * st["sigma2"] / P["low_speed"])
        load = {F_x: N * fx, F_y: N * fy, M_roll: N * m_roll}
        forcing = sym.forcing.xreplace(load)
        pi = forcing.diff(N)
        f0 = forcing.xreplace({N: 0})
        m_tot = P["m_w"] + P["m"] + P["m_b"] + P["m_s"]
        vert = ex.pop("vertical_momentum_rate")
        n_row = sm.Matrix([[vert.diff(d) for d in sd]])
        n0 = m_tot * P["g"] + vert.xreplace({d: 0 for d in sd})
        # kept factored for the Jacobian: F - M s = F0 - M0 s + pi N(s)
        ex["factored"] = {"M0": sym.mass_matrix, "F0": f0, "pi": pi, "n_row": n_row, "n0": n0}
        sym.mass_matrix = sym.mass_matrix - pi * n_row
        sym.forcing = f0 + pi * n0
        sym.pseudo_forces = sym.pseudo_forces.xreplace(load)
        s = sm.Matrix(sm.symbols(f"_sd0:{len(sd)}"))
        N_expr = n0 + (n_row * s)[0]
        F_x_e, F_y_e, M_roll_e = N_expr * fx, N_expr * fy, N_expr * m_roll
        ex["contact"] = {
            "N": N_expr,
            "F_x": F_x_e,
            "F_y": F_y_e,
            "kappa": kappa,
            "s_y": s_y,
            "V_cx": V_cx,
            "M_roll": M_roll_e,
            "P_slip": F_x_e * st["v_sx"] + F_y_e * st["v_sy"],
            "P_roll": M_roll_e * ex["omega_roll"],
        }
        ex["contact_args"] = list(s)
        return sym

    @classmethod
    def _generate(cls) -> dict[str, Any]:
        import sympy as sm

        from appell.mechanics.codegen import generate_source

        sym = cls.symbolic()
        code = super()._generate()
        c = sym.extras["contact"]
        gen = generate_source(
            "contact",
            {k: sm.Matrix([c[k]]) for k in _CONTACT_OUTPUTS},
            {"x": sym.state, "u": sym.inputs, "s": sym.extras["contact_args"], "p": sym.params},
        )
        code["contact"] = gen.source
        return code

    @classmethod
    def _residual(cls, sym: SymbolicResult, sdot: Any) -> Any:
        """``F - M s`` in factored form, shorter to differentiate than with the eliminated ``M - pi n^T``.

        ``F0 - M0 s + pi (n0 + n.s)`` equals ``F - M s`` (the normal force eliminated).
        """
        fac = sym.extras["factored"]
        normal = fac["n0"] + (fac["n_row"] * sdot)[0]
        return fac["F0"] - fac["M0"] * sdot + fac["pi"] * normal

    @classmethod
    def numeric_code(cls) -> dict[str, Any]:
        """Generated numeric source (cached on disk), with the contact-force function."""
        code = super().numeric_code()
        if "contact" not in code["functions"]:
            from appell.mechanics._runtime import compile_source

            code["functions"]["contact"] = compile_source(code["contact"], "contact")
        return code

    @classmethod
    def rhs_kernel_source(cls) -> str:
        """Numba ``rhs(x, u, p, out)`` in this model's state order, for the compiled solvers.

        ``M - pi n^T`` is not symmetric, so the unrolled LDL^T of the explicit models does
        not apply: the generated ``M``, ``F``, ``q'`` are solved by the dense elimination with
        partial pivoting of :func:`appell.codegen.emit.emit_rhs_dense` (8 x 8), written
        in the base layer's order ``[sigma'; q'; lag']``, and permuted into this model's
        order (:data:`_PERM`, the same map as :meth:`_assemble`).
        """
        return cls._tyre_kernel()[0]

    @classmethod
    def rhs_kernel_variant(cls) -> str:
        """``"dense"``: the pivoting solve of the non-symmetric ``M - pi n^T``."""
        return cls._tyre_kernel()[1]

    @classmethod
    def _tyre_kernel(cls) -> tuple[str, str]:
        key = cls.cache_key() + ".tyre_kernel"
        memo = cls._loaded.get(key)
        if memo is not None:
            return memo
        n = len(cls.state_names)
        n_sigma = len(cls.sigma_names)
        natural = emit_rhs_dense(cls.numeric_code()["core_scalar"], n_sigma, n - n_sigma)
        natural = natural.replace("def rhs(x, u, p, out):", "def _rhs_base_order(x, u, p, out):", 1)
        perm = _PERM[:n]
        moves = "".join(f"    out[{k}] = buf[{int(j)}]\n" for k, j in enumerate(perm))
        source = (
            f"{natural}\n\n@njit(**_JIT)\ndef rhs(x, u, p, out):\n"
            f"    buf = np.empty({n})\n    _rhs_base_order(x, u, p, buf)\n{moves}"
        )
        out = (source, "dense")
        cls._loaded[key] = out
        return out

    # ----------------------------------------------------------- numerics in this state order
    def _assemble(self, sigma_dot: np.ndarray, qd: np.ndarray) -> np.ndarray:
        # qd holds the 8 coordinate rates, then the lag rates of a lagged model
        return np.concatenate([sigma_dot[..., :6], qd[..., :8], sigma_dot[..., 6:], qd[..., 8:]], axis=-1)

    def jacobian(self, x: Any, u: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact Jacobians ``(df/dx, df/du)`` (n x n, n x 3) in this model's state order."""
        A, B = super().jacobian(x, u)
        perm = _PERM[: self.n_states]
        return A[perm], B[perm]

    def jacobian_batch(self, X: Any, U: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact Jacobians at many states, ``(N, n, n)`` and ``(N, n, 3)``."""
        A, B = super().jacobian_batch(X, U)
        perm = _PERM[: self.n_states]
        return A[:, perm], B[:, perm]

    def contact(self, x: Any, u: Any = None) -> dict[str, np.ndarray]:
        """Contact quantities at states ``x`` (n,) or (N, n) and inputs ``u``.

        Returns
        -------
        dict
            ``N`` (normal force, N), ``F_x``, ``F_y`` (tyre force along x1, y1, N),
            ``kappa``, ``s_y`` (slip ratio and tan of the slip angle), ``V_cx`` (forward
            speed of the contact centre), ``M_roll`` (rolling-resistance moment, N m),
            ``P_slip`` and ``P_roll`` (power of the tyre force on the sliding contact point
            and of the rolling resistance, W; both <= 0).
        """
        xs = self._check_state(x)
        us = self._check_input(u, xs)
        x2 = np.atleast_2d(xs)
        u2 = np.broadcast_to(us, x2.shape[:-1] + (self.n_inputs,)) if us.ndim == 1 else us
        f = self._functions()
        with np.errstate(all="ignore"):
            M, F, _ = f["core"](x2, u2, self.p)
            s = np.linalg.solve(M, F[..., None])[..., 0]
            out = f["contact"](x2, u2, s, self.p)
        res = {k: np.asarray(v)[..., 0] for k, v in zip(_CONTACT_OUTPUTS, out)}
        if xs.ndim == 1:
            res = {k: v[0] for k, v in res.items()}
        return res

    def power_balance(self, x: Any, u: Any = None) -> dict[str, np.ndarray]:
        """Terms of ``dE/dt = P_motor + P_slip + P_roll`` (W) at states ``x``."""
        c = self.contact(x, u)
        return {"P_motor": np.asarray(self.input_power(x, u)), "P_slip": c["P_slip"], "P_roll": c["P_roll"]}

    # ----------------------------------------------------------- protocol helpers
    def operating_point(
        self, speed: float = 0.0, omega_b: float = 0.0, omega_s: float = 0.0, t: float = 0.0
    ) -> np.ndarray:
        """Straight running upright along x0 without slip (eq. 57 with ``v_sx = v_sy = 0``).

        With rolling resistance this is not an equilibrium (the wheel slows down); the
        linearization there is still exact (see :meth:`Model.jacobian`).
        """
        return straight_running(self, speed, omega_b, omega_s, t)

    def initial_state(
        self,
        speed: float = 0.0,
        theta: float = 0.0,
        gamma: float = 0.0,
        psi: float = 0.0,
        omega_b: float = 0.0,
        omega_s: float = 0.0,
    ) -> np.ndarray:
        """Initial condition of eq. 73 (no slip at t = 0); angles in radians."""
        return super().initial_state(speed=speed, omega_b=omega_b, omega_s=omega_s, theta=theta, gamma=gamma, psi=psi)

    def _check_initial_value(self, name: str, value: Any) -> float:
        from appell._validate import finite

        v = finite(name, value)
        if name in ("theta", "gamma") and abs(v) >= np.pi / 2:
            raise InvalidInputError(
                f"{name}={v} rad is at or beyond the singularity |angle| = pi/2 of eq. 18; "
                "give an angle of magnitude below pi/2."
            )
        return v

    def linearize(
        self, speed: float = 0.0, omega_b: float = 0.0, omega_s: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Linearization ``(A, B)`` (16 x 16, 16 x 3) about straight running (eq. 57, no slip)."""
        return super().linearize(speed=speed, omega_b=omega_b, omega_s=omega_s)

    @classmethod
    def from_no_slip(cls, x: Any) -> np.ndarray:
        """A state of :class:`~appell.models.unicycle.Unicycle` (14) with zero slip (and lags)."""
        x = np.asarray(x, dtype=float)
        return np.concatenate([x, np.zeros(x.shape[:-1] + (len(cls.state_names) - 14,))], axis=-1)

    @staticmethod
    def to_no_slip(x: Any) -> np.ndarray:
        """The 14 states shared with :class:`~appell.models.unicycle.Unicycle`."""
        return np.asarray(x, dtype=float)[..., :14]

    def mass_centre_velocity(self, x: np.ndarray, xdot: np.ndarray) -> np.ndarray | None:
        """Horizontal velocity of the mass centre: the no-slip unicycle's bodies, eqs. 30 and 65.

        Parameters
        ----------
        x : ndarray, shape (K, n)
            States.
        xdot : ndarray, shape (K, n)
            The states' rates ``model.rhs(x, u)``.
        """
        return mass_centre_velocity(self, x, xdot)

    def derived_columns(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """Coordinate rates (eq. 19), speed ``R phi'``, slips, contact forces and friction use.

        ``friction_use = sqrt(F_x^2 + F_y^2) / (mu N)`` (1: the tyre is at its friction limit).
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        names = self.state_names[6:14]
        if not len(x):
            keys = [f"{n}_dot" for n in names] + list(self.derived_units)
            return {k: np.zeros(0) for k in keys}
        with np.errstate(all="ignore"):
            xdot = self._rhs_unchecked(x, u)
            c = self.contact(x, u)
        out = {f"{n}_dot": xdot[:, 6 + i] for i, n in enumerate(names)}
        out["speed"] = self.params["R"] * out["phi_dot"]
        out["V_cx"] = c["V_cx"]
        out["slip_velocity_x"] = x[:, 14]
        out["slip_velocity_y"] = x[:, 15]
        out["slip_ratio"] = c["kappa"]
        out["slip_angle"] = np.arctan(c["s_y"])
        for k in ("F_x", "F_y", "N", "M_roll", "P_slip", "P_roll"):
            out[k] = c[k]
        with np.errstate(all="ignore"):
            out["friction_use"] = np.hypot(c["F_x"], c["F_y"]) / (self.params["mu"] * c["N"])
        return out

    def friction_report(self, t: Any, x: Any, u: Any, threshold: float = SLIP_THRESHOLD) -> dict[str, float]:
        """Friction use along a run: its peak, the slip onset, the time spent sliding, the largest slips.

        Parameters
        ----------
        t : array_like, shape (K,)
            Saved times (s).
        x, u : array_like, shapes (K, n), (K, 3)
            States and inputs of the run (e.g. ``solution.x``, ``solution.u``).
        threshold : float
            Friction use ``sqrt(F_x^2 + F_y^2) / (mu N)`` taken as the onset of sliding.

        Returns
        -------
        dict
            ``max_friction_use``, ``slip_onset_time`` (s; NaN when never reached),
            ``slip_fraction`` (share of the run's duration with friction use at or above
            ``threshold``, each sample weighted by its time step), ``max_abs_slip_ratio``,
            ``max_abs_slip_angle`` (rad), ``min_normal_force`` (N) and ``threshold``.
        """
        threshold = _check_threshold(threshold)
        t = np.asarray(t, dtype=float)
        d = self.derived_columns(np.asarray(x, dtype=float), np.asarray(u, dtype=float))
        if len(t) != len(d["friction_use"]):
            raise InvalidInputError(
                f"t has {len(t)} samples but x has {len(d['friction_use'])}; give one time per state."
            )
        if not len(t):
            raise InvalidInputError("the run has no samples; a friction report needs at least one state.")
        use = d["friction_use"]
        sliding = use >= threshold
        hit = np.nonzero(sliding)[0]
        return {
            "max_friction_use": float(np.max(use)),
            "slip_onset_time": float(t[hit[0]]) if len(hit) else math.nan,
            "slip_fraction": _time_fraction(t, sliding),
            "max_abs_slip_ratio": float(np.max(np.abs(d["slip_ratio"]))),
            "max_abs_slip_angle": float(np.max(np.abs(d["slip_angle"]))),
            "min_normal_force": float(np.min(d["N"])),
            "threshold": threshold,
        }

    def friction_use(self, x: Any, u: Any) -> np.ndarray:
        """``sqrt(F_x^2 + F_y^2) / (mu N)`` at states ``x`` (K, n) and inputs ``u`` (K, 3)."""
        x2 = np.atleast_2d(np.asarray(x, dtype=float))
        u2 = np.atleast_2d(np.asarray(u, dtype=float))
        if not len(x2):
            return np.zeros(0)
        c = self.contact(x2, u2)
        with np.errstate(all="ignore"):
            return np.asarray(np.hypot(c["F_x"], c["F_y"]) / (self.params["mu"] * c["N"]), dtype=float)

    def slip_flags(self, x: Any, u: Any, threshold: float = SLIP_THRESHOLD) -> np.ndarray:
        """Whether the contact slides (friction use at or above ``threshold``) at each state.

        The viewer (:func:`appell.viz.animation.write_html`) colours the contact trace with
        these flags.
        """
        threshold = _check_threshold(threshold)
        return np.asarray(self.friction_use(x, u) >= threshold, dtype=bool)

    def no_slip_model(self) -> Any:
        """The :class:`~appell.models.unicycle.Unicycle` with this model's Table 2 parameters.

        Controllers designed on it (the PD law (72), the path follower) act on the first
        14 states, which the two models share (:meth:`to_no_slip`).
        """
        from appell.models.unicycle import Unicycle

        return Unicycle(**{p.name: self.params[p.name] for p in _PARAMETERS})

    def geometry(self) -> Scene:
        """The unicycle's scene (states are looked up by name)."""
        from appell.models.unicycle_geometry import unicycle_scene

        return unicycle_scene(self.params)


class MagicFormulaTyreUnicycle(TyreUnicycle):
    """:class:`TyreUnicycle` derived for :class:`~appell.models.tyre.MagicFormulaTyre`."""

    name = "tyre_unicycle_mf"
    tyre_class: ClassVar[type[TyreLaw]] = MagicFormulaTyre
    components: ClassVar[tuple[Any, ...]] = (TyreContact(MagicFormulaTyre, lagged=False, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + MagicFormulaTyre.default_parameters()


class LaggedTyreUnicycle(TyreUnicycle):
    """:class:`TyreUnicycle` with relaxation-length lags of the slips (18 states).

    The force law sees the lagged slips ``kappa_lag``, ``s_y_lag`` with
    ``relaxation_length * s_lag' = -v_s - V_ref s_lag``, i.e. time constant
    ``relaxation_length / V_ref`` (Pacejka 2012, ch. 7, single contact point model).
    """

    name = "tyre_unicycle_lag"
    lagged: ClassVar[bool] = True
    components: ClassVar[tuple[Any, ...]] = (TyreContact(LinearTyre, lagged=True, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + LinearTyre.default_parameters(lagged=True)
    state_names = TYRE_STATE_NAMES + LAG_STATE_NAMES
    state_units = TyreUnicycle.state_units + ("", "")


class LaggedMagicFormulaTyreUnicycle(MagicFormulaTyreUnicycle):
    """:class:`MagicFormulaTyreUnicycle` with relaxation-length lags of the slips (18 states)."""

    name = "tyre_unicycle_mf_lag"
    lagged: ClassVar[bool] = True
    components: ClassVar[tuple[Any, ...]] = (TyreContact(MagicFormulaTyre, lagged=True, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + MagicFormulaTyre.default_parameters(lagged=True)
    state_names = TYRE_STATE_NAMES + LAG_STATE_NAMES
    state_units = TyreUnicycle.state_units + ("", "")


_VARIANTS: tuple[type[TyreUnicycle], ...] = (
    TyreUnicycle,
    MagicFormulaTyreUnicycle,
    LaggedTyreUnicycle,
    LaggedMagicFormulaTyreUnicycle,
)


def _rebuild(cls: type[TyreUnicycle], tyre: TyreLaw, params: dict[str, float]) -> TyreUnicycle:
    return cls(tyre=tyre, **params)


def tyre_model_class(tyre: TyreLaw) -> type[TyreUnicycle]:
    """The variant of :class:`TyreUnicycle` derived for ``tyre`` (law family, with or without lag).

    Raises
    ------
    InvalidParameterError
        For an object that is not a supported tyre law.
    """
    for variant in _VARIANTS:
        if type(tyre) is variant.tyre_class and (tyre.relaxation_length > 0) == variant.lagged:
            return variant
    raise InvalidParameterError(
        f"tyre={tyre!r} is not a supported tyre law; give a LinearTyre or a MagicFormulaTyre (appell.models.tyre)."
    )


def _check_threshold(threshold: Any) -> float:
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not 0 < threshold <= 1:
        raise InvalidInputError(f"threshold={threshold!r} must be a number in (0, 1]; {SLIP_THRESHOLD} marks sliding.")
    return float(threshold)


def _time_fraction(t: np.ndarray, flags: np.ndarray) -> float:
    """Share of ``[t_0, t_end]`` during which ``flags`` hold (sample k stands for ``[t_k, t_k+1)``)."""
    if len(t) < 2 or t[-1] <= t[0]:
        return float(np.mean(flags)) if len(flags) else 0.0
    dt = np.diff(t)
    return float(np.sum(dt * flags[:-1]) / (t[-1] - t[0]))
