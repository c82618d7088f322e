"""Common numeric layer of the models: parameters, cached derivation, compiled rhs.

A model subclass describes its mechanics once (:meth:`Model.build`) with every
parameter kept as a sympy symbol. The derivation by :class:`~appell.mechanics.AppellMethod`
is cached on disk together with the generated numeric code, keyed by the source of
the model and the engine, so a later process loads it without deriving (and without
importing sympy until something symbolic is asked for).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from appell.codegen.emit import rhs_source
from appell.errors import (
    InvalidInputError,
    InvalidParameterError,
    InvalidStateError,
    ModelDefinitionError,
    SingularKinematicsError,
)
from appell.mechanics import cache
from appell.models.protocol import FallCondition, Parameter
from appell.registry import controller

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.geometry import Scene

__all__ = ["FallCondition", "Model", "Parameter", "SymbolicResult"]

_CACHE_FORMAT = "3"
_GENERATED = ("core", "core_scalar", "energy", "jacobians")
_IMPLICIT_GENERATED = ("constraint", "constraint_scalar", "pieces", "pieces_scalar", "config", "layout")


@dataclass
class SymbolicResult:
    """The symbolic equations of motion in plain sympy symbols.

    Attributes
    ----------
    state, inputs, params : list of Symbol
        Plain symbols for the state (model order), the inputs and the parameters.
    sigma, q : list of Symbol
        Pseudo-velocities and independent coordinates (plain symbols).
    mass_matrix, forcing : Matrix
        Appell equations ``mass_matrix @ sigma' = forcing`` (eq. 51).
    qdot : Matrix
        Kinematic equations ``q' = W(q) sigma`` (eq. 19).
    kinematic_matrix : Matrix
        ``W(q)``.
    kinematic_determinant : Expr
        Determinant of the kinematic system of eq. 18.
    pseudo_forces : Matrix
        ``Pi`` (eq. 49).
    energy, input_power : Expr
        Total mechanical energy and the power of the inputs.
    extras : dict
        Model-specific expressions (e.g. reduced Gibbs functions for display).
    form : str
        ``"explicit"`` (the fields above are formed) or ``"implicit"`` (``mass_matrix``,
        ``forcing``, ``kinematic_matrix``, ``pseudo_forces``, ``input_power`` are ``None``;
        :attr:`implicit` holds the per-body pieces, see :mod:`appell.mechanics.implicit`).
    implicit : ImplicitPieces or None
        The implicit form's pieces in plain symbols.
    """

    state: list[Any]
    inputs: list[Any]
    params: list[Any]
    sigma: list[Any]
    q: list[Any]
    mass_matrix: Any
    forcing: Any
    qdot: Any
    kinematic_matrix: Any
    kinematic_determinant: Any
    pseudo_forces: Any
    energy: Any
    input_power: Any
    extras: dict[str, Any]
    form: str = "explicit"
    implicit: Any = None

    def symbol(self, name: str) -> Any:
        """The plain symbol (state, input or parameter) called ``name``."""
        for s in [*self.state, *self.inputs, *self.params]:
            if s.name == name:
                return s
        raise KeyError(name)


def _source_fingerprint(paths: Sequence[Path]) -> str:
    parts = []
    for path in paths:
        try:
            parts.append(path.read_bytes())
        except OSError:
            parts.append(b"")
    return cache.digest(*parts)


def _check_finite_jacobian(A: np.ndarray, B: np.ndarray, where: str) -> None:
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise InvalidStateError(
            f"the linearization is not finite at {where}: the speed, rates or angles are too large "
            "for double precision; use physically sized values."
        )


class Model:
    """Base class of the numeric models, and the protocol every layer relies on.

    A subclass describes its mechanics once and declares what the generic layers need.

    Required
    --------
    name : str
        Registry name (``[model] name = "..."`` in scenario files, ``--model`` in the CLI).
    parameters : tuple of Parameter
        Physical parameters with defaults, units, bounds and descriptions: the single
        source of scenario ``[model]`` keys, sweep axes ``model.<name>``, the CLI's
        ``--param NAME=VALUE`` and the report's parameter table.
    state_names, input_names, sigma_names : tuple of str
        State order (pseudo-velocities first unless :meth:`_assemble` is overridden),
        inputs, and the pseudo-velocities among the states.
    build() : classmethod
        Returns ``(AppellMethod, {parameter name: symbol})``.
    operating_point(**keywords) : method
        A steady motion as a full state vector at ``t = 0`` (or at ``t=``); its
        keywords are declared by :attr:`operating_point_parameters`.

    Declared (with defaults)
    ------------------------
    state_units, input_units : tuple of str
        SI unit of each state and input (default: ``rad`` for :attr:`angle_states`,
        ``rad/s`` for pseudo-velocities, ``m`` otherwise; ``N m`` for inputs).
    angle_states : tuple of str
        States that are angles (radians in the API, ``<name>_deg`` in scenario files).
    cyclic_coordinates : tuple of str
        Ignorable coordinates: the right-hand side does not depend on them, so the
        other states form an exact reduced system (steady motions are its equilibria).
    fall : FallCondition or None
        When a run counts as fallen; ``None`` for a model that cannot fall.
    monitored_states : tuple of str
        States whose peak magnitudes a run summary or sweep reports (default: the
        non-cyclic angle states).
    operating_point_parameters : tuple of Parameter
        Keywords of :meth:`operating_point` with defaults, units and bounds.
    derived_units : dict
        Units of the columns returned by :meth:`derived_columns`.
    final_outputs : dict
        Summary columns of a run or sweep taken from the final value of a derived
        column (``{"final_speed": "speed"}``).
    pd_channels : tuple of (suffix, input, state)
        Channels of a decentralised PD law ``input = p_<suffix> state + d_<suffix> state'``
        (the state's rate from the kinematic equations); empty when the model has none.
    pd_default_gains : tuple of float
        Default gains ``(p_1, d_1, p_2, d_2, ...)`` of that law.
    mode_metric_names : tuple of str
        Columns :meth:`mode_metrics` adds to linear sweeps (e.g. the unicycle's pitch and
        tilt modes).
    metric_groups : dict
        Model-specific names of groups of sweep columns (``metrics = ["..."]``).
    citation : str
        Where the model comes from.

    Hooks (override as needed)
    --------------------------
    derived_columns(x, u)
        Extra named output columns of a run (e.g. the unicycle's speed ``R phi'``).
    default_controller()
        A controller that stabilises the model's operating point, or ``None``; by default
        the controller named by :attr:`default_controller_name`.
    geometry()
        Bodies as primitives placed from the state, for the 3D viewer (``None``:
        the model cannot be drawn).
    singular(x), singular_reason()
        States where the equations are undefined, refused by ``rhs``, the Jacobians and
        the simulators with :class:`~appell.errors.SingularKinematicsError`.
    describe_configuration_residual(residual)
        What the holonomic constraint residuals mean, for the message of
        :meth:`check_constraints` (with which the simulators refuse initial states off
        the configuration manifold).

    Notes
    -----
    The state order is taken from the method and checked: :attr:`state_names` must name
    the method's ``state`` in order and :attr:`sigma_names` its pseudo-velocities, and an
    explicit method must have ``state = [*sigma, *q]`` (eq. 54); otherwise the derivation
    raises :class:`~appell.errors.ModelDefinitionError` instead of silently misordering.

    Explicit models evaluate the generated ``M``, ``F``, ``q'`` (eqs. 51, 19) and their
    symbolic Jacobians. Implicit models (``AppellMethod.from_speeds(..., form="implicit")``)
    evaluate the generated per-body pieces and assemble the Appell equations numerically
    (:mod:`appell.mechanics._implicit_runtime`); their Jacobians are exact by the complex
    step, and :meth:`complete_configuration` solves the holonomic constraints by Newton's
    method. :meth:`rhs_kernel_source` gives the numba kernel the compiled solvers use.
    """

    name: ClassVar[str] = "model"
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    state_names: ClassVar[tuple[str, ...]] = ()
    input_names: ClassVar[tuple[str, ...]] = ()
    sigma_names: ClassVar[tuple[str, ...]] = ()
    state_units: ClassVar[tuple[str, ...]] = ()
    input_units: ClassVar[tuple[str, ...]] = ()
    angle_states: ClassVar[tuple[str, ...]] = ()
    cyclic_coordinates: ClassVar[tuple[str, ...]] = ()
    fall: ClassVar[FallCondition | None] = None
    monitored_states: ClassVar[tuple[str, ...]] = ()
    operating_point_parameters: ClassVar[tuple[Parameter, ...]] = ()
    derived_units: ClassVar[dict[str, str]] = {}
    final_outputs: ClassVar[dict[str, str]] = {}
    pd_channels: ClassVar[tuple[tuple[str, str, str], ...]] = ()
    pd_default_gains: ClassVar[tuple[float, ...]] = ()
    mode_metric_names: ClassVar[tuple[str, ...]] = ()
    metric_groups: ClassVar[dict[str, tuple[str, ...]]] = {}
    citation: ClassVar[str] = ""
    #: The name (:data:`appell.registry.CONTROLLERS`) of the default controller, or ``None``;
    #: a name, so that a model declares its controller without importing appell.control.
    default_controller_name: ClassVar[str | None] = None
    #: The components the model declares (:mod:`appell.models.components`): its contact
    #: (:class:`~appell.models.components.NoSlip` when none is given, or a tyre law) and any
    #: other; the generic layers read sections, sweep axes and study columns from them.
    components: ClassVar[tuple[Any, ...]] = ()

    _loaded: ClassVar[dict[str, Any]] = {}

    def __init__(self, **params: float) -> None:
        names = [p.name for p in self.parameters]
        unknown = [k for k in params if k not in names]
        if unknown:
            raise InvalidParameterError(
                f"unknown parameter {unknown[0]!r} for {type(self).__name__}; valid names are {', '.join(names)}."
            )
        values = {p.name: p.check(params.get(p.name, p.default)) for p in self.parameters}
        self._check_parameters(values)
        self.params: dict[str, float] = values
        self.p = np.array([values[n] for n in names], dtype=float)
        self.n_states = len(self.state_names)
        self.n_inputs = len(self.input_names)

    # ----------------------------------------------------------- subclass hooks
    def _check_parameters(self, values: Mapping[str, float]) -> None:
        """Extra consistency checks of a parameter set (override)."""

    def singular(self, x: np.ndarray) -> np.ndarray | bool:
        """Whether state(s) lie at a singular configuration of the kinematics (override).

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            Checked states (finite, in :attr:`state_names` order).

        Returns
        -------
        bool or ndarray of bool
            One flag per state; the default model has no singular configuration.
        """
        return False

    def singular_reason(self) -> str:
        """What makes a configuration singular, for the error message (override)."""
        return "the kinematics are singular there"

    def check_configuration(self, x: np.ndarray, name: str = "x") -> None:
        """Refuse states at a singular configuration (:meth:`singular`).

        Raises
        ------
        SingularKinematicsError
            Naming the first singular state and why it is singular.
        """
        flags = np.asarray(self.singular(x), dtype=bool)
        if not flags.any():
            return
        first = int(np.flatnonzero(flags.reshape(-1))[0])
        row = x if x.ndim == 1 else x.reshape(-1, x.shape[-1])[first]
        where = f"{name}" if x.ndim == 1 else f"{name}[{first}]"
        shown = ", ".join(f"{n}={v:.6g}" for n, v in zip(self.state_names, row) if n in self.angle_states)
        raise SingularKinematicsError(
            f"{where} ({shown}) is a singular configuration of {self.name}: {self.singular_reason()}; "
            "the equations of motion are not defined there, move the state away from it."
        )

    @classmethod
    def build(cls) -> tuple[Any, dict[str, Any]]:  # pragma: no cover - abstract
        """Return ``(AppellMethod, {parameter name: symbol})``."""
        raise NotImplementedError

    @classmethod
    def _extras(cls, method: Any, to_plain: Any) -> dict[str, Any]:
        """Model-specific symbolic extras stored with the derivation (override)."""
        return {}

    @classmethod
    def _source_files(cls) -> list[Path]:
        import inspect

        here = Path(__file__).resolve().parent
        mech = here.parent / "mechanics"
        try:
            own = [Path(inspect.getfile(cls))]
        except (TypeError, OSError):  # a class defined interactively: no source file to key on
            own = []
        files = [
            *own,
            here / "base.py",
            mech / "appell.py",
            mech / "codegen.py",
            mech / "implicit.py",
            mech / "_implicit_runtime.py",
        ]
        return files

    # ----------------------------------------------------------- derivation cache
    @classmethod
    def cache_key(cls) -> str:
        """Key of the cached derivation: model name, sources and library versions."""
        memo = cls._loaded.get(f"key:{cls.__module__}.{cls.__qualname__}")
        if memo is not None:
            return memo
        import numpy

        try:
            from importlib.metadata import version

            sympy_version = version("sympy")
        except Exception:  # pragma: no cover
            sympy_version = "unknown"
        key = cache.digest(
            _CACHE_FORMAT,
            cls.__name__,
            sympy_version,
            numpy.__version__,
            _source_fingerprint(cls._source_files()),
        )
        cls._loaded[f"key:{cls.__module__}.{cls.__qualname__}"] = key
        return key

    @classmethod
    def derive(cls) -> SymbolicResult:
        """Derive the equations of motion symbolically (no cache)."""
        import sympy as sm

        method, psyms = cls.build()
        dyn = list(method.state)
        cls._check_state_order(method)
        plain = {s: sm.Symbol(cls.state_names[i]) for i, s in enumerate(dyn)}
        to_plain_map = dict(plain)

        def to_plain(expr: Any) -> Any:
            # xreplace: exact replacement of the dynamicsymbols, much faster than subs
            return sm.sympify(expr).xreplace(to_plain_map) if expr is not None else None

        for s, name in zip(method.inputs, cls.input_names):
            if not isinstance(s, sm.Symbol):  # dynamicsymbol input
                to_plain_map[s] = sm.Symbol(name)
        inputs = [to_plain_map.get(s, s) for s in method.inputs]
        if getattr(method, "form", "explicit") == "implicit":
            for s in method.u_all:
                to_plain_map.setdefault(s, sm.Symbol(str(s.func)))
            pieces = method.implicit.xreplace(to_plain_map)
            # input power w . (df/du_in) u_in; kept when it needs only the state (the compiled
            # solvers' motor-energy metrics), e.g. T_phi phi' + T_delta delta' + T_R theta_R'
            power = None
            if inputs:
                u_in = sm.Matrix(inputs)
                power = (sm.Matrix(pieces.u).T * pieces.active_forces.jacobian(u_in) * u_in)[0]
                if power.free_symbols & (set(pieces.u) - set(plain.values())):
                    power = None
            result = SymbolicResult(
                state=[plain[s] for s in dyn],
                inputs=list(inputs),
                params=[psyms[p.name] for p in cls.parameters],
                sigma=[plain[s] for s in method.u],
                q=[plain[s] for s in method.q_all],
                mass_matrix=None,
                forcing=None,
                qdot=pieces.qdot,
                kinematic_matrix=None,
                kinematic_determinant=None,
                pseudo_forces=None,
                energy=None,
                input_power=power,
                extras=cls._extras(method, to_plain),
                form="implicit",
                implicit=pieces,
            )
            result.extras.setdefault("timings", dict(method.timings))
            return result
        result = SymbolicResult(
            state=[plain[s] for s in dyn],
            inputs=list(inputs),
            params=[psyms[p.name] for p in cls.parameters],
            sigma=[plain[s] for s in method.u],
            q=[plain[s] for s in method.q],
            mass_matrix=to_plain(method.mass_matrix),
            forcing=to_plain(method.forcing),
            qdot=to_plain(method.qdot),
            kinematic_matrix=to_plain(method.kinematic_matrix),
            kinematic_determinant=to_plain(method.kinematic_determinant),
            pseudo_forces=to_plain(method.pseudo_forces),
            energy=to_plain(method.energy),
            input_power=to_plain(method.input_power()),
            extras=cls._extras(method, to_plain),
        )
        result.extras.setdefault("timings", dict(method.timings))
        return result

    @classmethod
    def _check_state_order(cls, method: Any) -> None:
        """The model's :attr:`state_names` must be the method's state, in its order (note item 7).

        The explicit numeric layer puts the pseudo-velocities first (eq. 54), so an explicit
        method must have ``state = [*sigma, *q]``; an implicit one may use any order.
        """
        names = [str(getattr(s, "func", s)) for s in method.state]
        # a model that overrides _assemble lays out its own state (e.g. the tyre unicycle's lags)
        custom_layout = cls._assemble is not Model._assemble
        if names != list(cls.state_names) and not custom_layout:
            raise ModelDefinitionError(
                f"{cls.__name__}.state_names = {list(cls.state_names)} does not match the state of the method "
                f"{names}; pass state=[...] to the method in the order of state_names (or fix state_names)."
            )
        sigma = [str(s.func) for s in method.u]
        if sigma != list(cls.sigma_names):
            raise ModelDefinitionError(
                f"{cls.__name__}.sigma_names = {list(cls.sigma_names)} does not match the method's pseudo-velocities "
                f"{sigma}; list them in the same order."
            )
        explicit = getattr(method, "form", "explicit") != "implicit"
        if explicit and not custom_layout and list(method.state) != [*method.u, *method.q]:
            raise ModelDefinitionError(
                f"{cls.__name__}: the explicit form needs the state [*sigma, *q] = "
                f"{[str(s.func) for s in [*method.u, *method.q]]} (eq. 54), got {names}; pass that order as state=."
            )

    @classmethod
    def symbolic(cls) -> SymbolicResult:
        """The symbolic equations, loaded from the disk cache or derived and stored."""
        key = cls.cache_key()
        memo = cls._loaded.get(key + ".sym")
        if memo is not None:
            return memo
        result = cache.load_pickle(key, "sym")
        if not isinstance(result, SymbolicResult):
            result = cls.derive()
            try:
                cache.store_pickle(key, "sym", result)
            except OSError:  # a read-only cache directory must not stop the work
                pass
        cls._loaded[key + ".sym"] = result
        return result

    @classmethod
    def _residual(cls, sym: SymbolicResult, sdot: Any) -> Any:
        """``F - M sigma'`` (eq. 51), differentiated for the exact Jacobians (override for a shorter form)."""
        return sym.forcing - sym.mass_matrix * sdot

    @classmethod
    def _generate(cls) -> dict[str, Any]:
        import sympy as sm

        from appell.mechanics.codegen import generate_source

        sym = cls.symbolic()
        x, u, p = sym.state, sym.inputs, sym.params
        if sym.form == "implicit":
            from appell.mechanics.implicit import generate_implicit

            code = generate_implicit(sym.implicit, x, u, p)
            code["form"] = "implicit"
            return code
        args = {"x": x, "u": u, "p": p}
        n_s = len(sym.sigma)
        sdot = sm.Matrix(sm.symbols(f"_sd0:{n_s}"))
        core_outputs = {"M": sym.mass_matrix, "F": sym.forcing, "qd": sym.qdot}
        core = generate_source("core", core_outputs, args)
        core_scalar = generate_source("core_scalar", core_outputs, args, scalar=True)
        energy = generate_source("energy", {"E": sm.Matrix([sym.energy]), "P": sm.Matrix([sym.input_power])}, args)
        residual = cls._residual(sym, sdot)
        xs = sm.Matrix(x)
        jac = generate_source(
            "jacobians",
            {
                "M": sym.mass_matrix,
                "dr_dx": residual.jacobian(xs),
                "dF_du": sym.forcing.jacobian(sm.Matrix(u)) if u else sm.zeros(n_s, 0),
                "dqd_dx": sym.qdot.jacobian(xs),
            },
            {"x": x, "u": u, "s": list(sdot), "p": p},
        )
        return {
            "core": core.source,
            "core_scalar": core_scalar.source,
            "energy": energy.source,
            "jacobians": jac.source,
            "ops": {
                "core": [core.ops_before_cse, core.ops_after_cse],
                "energy": [energy.ops_before_cse, energy.ops_after_cse],
                "jacobians": [jac.ops_before_cse, jac.ops_after_cse],
            },
        }

    @classmethod
    def numeric_code(cls) -> dict[str, Any]:
        """Generated numeric source (cached on disk)."""
        key = cls.cache_key()
        memo = cls._loaded.get(key + ".num")
        if memo is not None:
            return memo
        code = cache.load_pickle(key, "num")
        needed = _IMPLICIT_GENERATED if isinstance(code, dict) and code.get("form") == "implicit" else _GENERATED
        if not (isinstance(code, dict) and set(needed) | {"ops"} <= set(code)):
            code = cls._generate()
            try:
                cache.store_pickle(key, "num", code)
            except OSError:
                pass
        from appell.mechanics._runtime import compile_source

        code = dict(code)
        if code.get("form") == "implicit":
            from appell.mechanics._implicit_runtime import ImplicitFunctions

            code["functions"] = {"implicit": ImplicitFunctions(code)}
        else:
            code["functions"] = {
                name: compile_source(code[name], name, scalar=name.endswith("_scalar")) for name in _GENERATED
            }
        cls._loaded[key + ".num"] = code
        return code

    # ----------------------------------------------------------- array checking
    def _check_state(self, x: Any, name: str = "x") -> np.ndarray:
        arr = np.asarray(x, dtype=float)
        if arr.ndim not in (1, 2) or arr.shape[-1] != self.n_states:
            raise InvalidStateError(
                f"{name} has shape {arr.shape}; expected ({self.n_states},) or "
                f"(N, {self.n_states}) in the state order {self.state_names}."
            )
        if not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise InvalidStateError(
                f"{name} contains a non-finite value at index {tuple(int(i) for i in bad)} "
                f"({self.state_names[int(bad[-1])]}); states must be finite numbers."
            )
        return arr

    def _check_input(self, u: Any, x: np.ndarray) -> np.ndarray:
        if u is None:
            return np.zeros(x.shape[:-1] + (self.n_inputs,))
        arr = np.asarray(u, dtype=float)
        if arr.ndim not in (1, 2) or arr.shape[-1] != self.n_inputs:
            raise InvalidInputError(
                f"u has shape {arr.shape}; expected ({self.n_inputs},) or (N, {self.n_inputs}) "
                f"in the input order {self.input_names}."
            )
        if arr.ndim == 2 and x.ndim == 2 and arr.shape[0] != x.shape[0]:
            raise InvalidInputError(f"u has {arr.shape[0]} rows but x has {x.shape[0]}; give one input row per state.")
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError("u contains a non-finite value; inputs must be finite numbers.")
        return arr

    def _functions(self) -> dict[str, Any]:
        funcs = self.__dict__.get("_funcs")
        if funcs is None:
            funcs = self.numeric_code()["functions"]
            self.__dict__["_funcs"] = funcs
        return funcs

    # ----------------------------------------------------------- public numerics
    def rhs(self, x: Any, u: Any = None) -> np.ndarray:
        """Time derivative of the state, ``x' = f(x, u)`` (eqs. 51 and 19).

        Parameters
        ----------
        x : array_like, shape (n,) or (N, n)
            State in :attr:`state_names` order.
        u : array_like, shape (m,) or (N, m), optional
            Inputs in :attr:`input_names` order; zero when omitted.

        Returns
        -------
        ndarray
            Same shape as ``x`` (broadcast with ``u``).
        """
        xs = self._check_state(x)
        us = self._check_input(u, xs)
        self.check_configuration(xs)
        return self._rhs_unchecked(xs, us)

    def _implicit(self) -> Any:
        """The implicit form's numeric functions, or ``None`` for an explicit model."""
        return self._functions().get("implicit")

    @property
    def form(self) -> str:
        """``"explicit"`` or ``"implicit"`` (see :class:`~appell.mechanics.AppellMethod`)."""
        return "implicit" if self._implicit() is not None else "explicit"

    def _rhs_unchecked(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        fn = self._implicit()
        if fn is not None:
            from appell.mechanics._implicit_runtime import implicit_rhs

            return implicit_rhs(fn, x, u, self.p)
        if x.ndim == 1 and u.ndim == 1:
            M, F, qd = self._functions()["core_scalar"](x, u, self.p)
            return self._assemble(np.linalg.solve(M, F), qd)
        if x.ndim == 1 and u.ndim == 2:
            x = np.broadcast_to(x, u.shape[:-1] + x.shape)
        M, F, qd = self._functions()["core"](x, u, self.p)
        sigma_dot = np.linalg.solve(M, F[..., None])[..., 0]
        return self._assemble(sigma_dot, qd)

    def _assemble(self, sigma_dot: np.ndarray, qd: np.ndarray) -> np.ndarray:
        n_s = sigma_dot.shape[-1]
        # the model's state lists sigma first (eq. 54); subclasses with another order override
        return np.concatenate([sigma_dot, qd], axis=-1) if n_s else qd

    def energy(self, x: Any) -> np.ndarray | float:
        """Total mechanical energy ``T + V`` of the state(s) (J)."""
        xs = self._check_state(x)
        fn = self._implicit()
        if fn is not None:
            from appell.mechanics._implicit_runtime import implicit_energy

            out = implicit_energy(fn, xs, np.zeros(xs.shape[:-1] + (self.n_inputs,)), self.p)[0]
            return float(out) if out.ndim == 0 else out
        E, _ = self._functions()["energy"](xs, np.zeros(xs.shape[:-1] + (self.n_inputs,)), self.p)
        out = E[..., 0]
        return float(out) if out.ndim == 0 else out

    def input_power(self, x: Any, u: Any) -> np.ndarray | float:
        """Power delivered by the inputs (W); equals dE/dt for ideal rolling."""
        xs = self._check_state(x)
        us = self._check_input(u, xs)
        fn = self._implicit()
        if fn is not None:
            from appell.mechanics._implicit_runtime import implicit_energy

            out = implicit_energy(fn, xs, us, self.p)[1]
            return float(out) if out.ndim == 0 else out
        _, P = self._functions()["energy"](xs, us, self.p)
        out = P[..., 0]
        return float(out) if out.ndim == 0 else out

    def mass_matrix(self, x: Any) -> np.ndarray:
        """Numeric mass matrix ``M(q)`` of the Appell equations."""
        xs = self._check_state(x)
        fn = self._implicit()
        if fn is not None:
            from appell.mechanics._implicit_runtime import implicit_mass_matrix

            return implicit_mass_matrix(fn, xs, self.p)
        M, _, _ = self._functions()["core"](xs, np.zeros(xs.shape[:-1] + (self.n_inputs,)), self.p)
        return M

    def state_index(self, name: str) -> int:
        """Index of a state variable by name."""
        try:
            return self.state_names.index(name)
        except ValueError:
            raise InvalidStateError(
                f"unknown state variable {name!r}; valid names are {', '.join(self.state_names)}."
            ) from None

    def jacobian(self, x: Any, u: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact Jacobians ``(df/dx, df/du)`` of the nonlinear rhs at one state.

        Uses the generated derivatives of the Appell equations:
        ``dsigma'/dx = M^-1 d(F - M s)/dx`` at ``s = sigma'(x, u)``, which is
        correct at operating points with nonzero pseudo-velocities and at states
        that are not equilibria.
        """
        xs = self._check_state(x)
        if xs.ndim != 1:
            raise InvalidStateError("jacobian takes one state of shape (n,).")
        us = self._check_input(u, xs)
        self.check_configuration(xs)
        if self._implicit() is not None:
            A, B = self._complex_step(xs, us)
            _check_finite_jacobian(A, B, "this state")
            return A, B
        f = self._functions()
        try:
            with np.errstate(all="ignore"):
                M, F, _qd = f["core"](xs, us, self.p)
                s = np.linalg.solve(M, F)
                M2, dr_dx, dF_du, dqd_dx = f["jacobians"](xs, us, s, self.p)
                A_s = np.linalg.solve(M2, dr_dx)
                B_s = np.linalg.solve(M2, dF_du)
        except np.linalg.LinAlgError:
            _check_finite_jacobian(np.array([np.nan]), np.zeros(0), "this state")
            raise
        n_s = len(s)
        A = np.zeros((self.n_states, self.n_states))
        B = np.zeros((self.n_states, self.n_inputs))
        A[:n_s] = A_s
        A[n_s:] = dqd_dx
        B[:n_s] = B_s
        _check_finite_jacobian(A, B, "this state")
        return A, B

    def jacobian_batch(self, X: Any, U: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact Jacobians at many states at once: arrays ``(N, n, n)`` and ``(N, n, m)``."""
        xs = self._check_state(X, "X")
        if xs.ndim != 2:
            raise InvalidStateError("jacobian_batch takes states of shape (N, n).")
        us = self._check_input(U, xs)
        self.check_configuration(xs, "X")
        if us.ndim == 1:
            us = np.broadcast_to(us, xs.shape[:-1] + us.shape)
        if self._implicit() is not None:
            pairs = [self._complex_step(xi, ui) for xi, ui in zip(xs, us)]
            A = np.array([a for a, _ in pairs]).reshape(len(xs), self.n_states, self.n_states)
            B = np.array([b for _, b in pairs]).reshape(len(xs), self.n_states, self.n_inputs)
            _check_finite_jacobian(A, B, "one of these states")
            return A, B
        f = self._functions()
        try:
            with np.errstate(all="ignore"):
                M, F, _qd = f["core"](xs, us, self.p)
                s = np.linalg.solve(M, F[..., None])[..., 0]
                M2, dr_dx, dF_du, dqd_dx = f["jacobians"](xs, us, s, self.p)
                n_s = s.shape[-1]
                A = np.zeros((len(xs), self.n_states, self.n_states))
                B = np.zeros((len(xs), self.n_states, self.n_inputs))
                A[:, :n_s] = np.linalg.solve(M2, dr_dx)
                A[:, n_s:] = dqd_dx
                B[:, :n_s] = np.linalg.solve(M2, dF_du)
        except np.linalg.LinAlgError:
            _check_finite_jacobian(np.array([np.nan]), np.zeros(0), "one of these states")
            raise
        _check_finite_jacobian(A, B, "one of these states")
        return A, B

    # ----------------------------------------------------------- the protocol
    @classmethod
    def unit(cls, name: str) -> str:
        """SI unit of a state, an input or a derived column called ``name``."""
        if name in cls.state_names:
            i = cls.state_names.index(name)
            if cls.state_units:
                return cls.state_units[i]
            if name in cls.angle_states:
                return "rad"
            return "rad/s" if name in cls.sigma_names else "m"
        if name in cls.input_names:
            return cls.input_units[cls.input_names.index(name)] if cls.input_units else "N m"
        if name in cls.derived_units:
            return cls.derived_units[name]
        if name.endswith("_dot"):
            base = name[: -len("_dot")]
            if base in cls.state_names:
                return f"{cls.unit(base)}/s"
        return ""

    @classmethod
    def unit_of_keyword(cls, name: str) -> str:
        """SI unit of an operating-point keyword (``""`` when unknown)."""
        return next((p.unit for p in cls.operating_point_parameters if p.name == name), "")

    @classmethod
    def parameter(cls, name: str) -> Parameter:
        """The declared :class:`Parameter` called ``name`` (error naming the valid ones)."""
        for p in cls.parameters:
            if p.name == name:
                return p
        raise InvalidParameterError(
            f"unknown parameter {name!r} for {cls.__name__}; valid names are "
            f"{', '.join(p.name for p in cls.parameters)}."
        )

    @classmethod
    def reported_states(cls) -> tuple[str, ...]:
        """States whose peak magnitudes a run summary reports (see :attr:`monitored_states`)."""
        if cls.monitored_states:
            return cls.monitored_states
        return tuple(s for s in cls.angle_states if s not in cls.cyclic_coordinates)

    @classmethod
    def gain_names(cls) -> tuple[str, ...]:
        """Names ``p_<suffix>, d_<suffix>`` of the PD gains, in :attr:`pd_channels` order."""
        return tuple(f"{k}_{suffix}" for suffix, _, _ in cls.pd_channels for k in ("p", "d"))

    def linear_metrics(
        self, speeds: Any, controllers: Sequence[Any] | None = None, **operating_point: float
    ) -> dict[str, np.ndarray]:
        """Linear-stability columns of a ``kind = "linear"`` sweep over ``speeds``.

        The generic columns are ``open_max_re`` and ``n_unstable`` (eigenvalues of the
        linearization at ``operating_point(speed=v, **operating_point)`` that are not
        structural zeros) and, for each given controller, ``closed_max_re`` of
        ``A + B dk/dx``. A model adds :attr:`mode_metric_names` columns by overriding.

        Parameters
        ----------
        speeds : array_like, shape (K,)
        controllers : sequence, optional
            One controller (with ``jacobian(x)``) or ``None`` per speed.
        **operating_point : float
            The other operating-point keywords.
        """
        v = np.atleast_1d(np.asarray(speeds, dtype=float))
        out = {k: np.full(len(v), np.nan) for k in ("open_max_re", "n_unstable", "closed_max_re")}
        cyclic = [self.state_names.index(c) for c in type(self).cyclic_coordinates if c in self.state_names]
        for k, speed in enumerate(v):
            x = self.operating_point(speed=float(speed), **operating_point)
            A, B = self.jacobian(x, np.zeros(self.n_inputs))
            ctrl = controllers[k] if controllers is not None else None
            K = None
            if ctrl is not None:
                # a law such as PD reads the model it is bound to (Controller.bind; the protocol
                # lives in appell.simulate, above the models, so it is recognised by its method)
                if callable(getattr(ctrl, "bind", None)):
                    ctrl = ctrl.bind(self)
                K = np.asarray(ctrl.jacobian(x), dtype=float)
            keep, zero_tol = _reduced_rows(A, None if K is None else B @ K, cyclic)
            w = _nonzero_roots(A[np.ix_(keep, keep)], zero_tol)
            scale = max(1.0, float(np.max(np.abs(w)))) if len(w) else 1.0
            out["open_max_re"][k] = float(np.max(w.real)) if len(w) else 0.0
            out["n_unstable"][k] = float(np.sum(w.real > 1e-9 * scale))
            if K is not None:
                Acl = A + B @ K
                wc = _nonzero_roots(Acl[np.ix_(keep, keep)], zero_tol)
                out["closed_max_re"][k] = float(np.max(wc.real)) if len(wc) else 0.0
        return out

    def operating_point_values(self, **keywords: Any) -> dict[str, float]:
        """Validated operating-point keywords (defaults filled in).

        Raises
        ------
        InvalidInputError
            For an unknown keyword (naming the valid ones) or a value out of bounds.
        """
        declared = {p.name: p for p in self.operating_point_parameters}
        unknown = [k for k in keywords if k not in declared and k != "t"]
        if unknown:
            valid = ", ".join(declared) or "none"
            raise InvalidInputError(
                f"unknown operating-point keyword {unknown[0]!r} for {type(self).__name__}; valid keywords: {valid}."
            )
        return {n: p.check(keywords.get(n, p.default), error=InvalidInputError) for n, p in declared.items()}

    def operating_point(self, *args: Any, **keywords: Any) -> np.ndarray:  # pragma: no cover - abstract
        """A steady motion of the model as a full state vector (override).

        Parameters
        ----------
        **keywords : float
            The model's :attr:`operating_point_parameters` (and ``t``, the time at which
            cyclic coordinates are evaluated).
        """
        raise NotImplementedError(f"{type(self).__name__} declares no operating point.")

    def initial_state(self, *args: Any, **keywords: Any) -> np.ndarray:
        """The operating point with some states set to given values.

        Keywords that are operating-point parameters select the steady motion; keywords
        that are state names set that state (radians for angles), e.g.
        ``model.initial_state(speed=5.0, theta=0.14)``.
        """
        op = {k: v for k, v in keywords.items() if k not in self.state_names}
        x = self.operating_point(*args, **op)
        for name, value in keywords.items():
            if name in self.state_names:
                x[self.state_names.index(name)] = self._check_initial_value(name, value)
        return x

    def _check_initial_value(self, name: str, value: Any) -> float:
        """Validate one initial state value (override for model limits)."""
        from appell._validate import finite

        return finite(name, value)

    def linearize(self, *args: Any, **keywords: Any) -> tuple[np.ndarray, np.ndarray]:
        """Exact linearization ``(A, B)`` at ``operating_point(*args, **keywords)`` with zero input."""
        x = self.operating_point(*args, **keywords)
        return self.jacobian(x, np.zeros(self.n_inputs))

    def state_space(self, **keywords: Any) -> Any:
        """The linearization as a python-control ``StateSpace`` (outputs: the full state)."""
        import control

        A, B = self.linearize(**keywords)
        return control.ss(
            A,
            B,
            np.eye(self.n_states),
            np.zeros((self.n_states, self.n_inputs)),
            inputs=list(self.input_names),
            outputs=list(self.state_names),
            states=list(self.state_names),
        )

    def derived_columns(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """Extra output columns of a run at saved states ``x`` (N, n) and inputs ``u`` (N, m).

        The default gives the rate ``<name>_dot`` of every coordinate (from the kinematic
        equations, eq. 19); models add their own (override and extend).
        """
        coords = [i for i, name in enumerate(self.state_names) if name not in self.sigma_names]
        if not len(x):
            return {f"{self.state_names[i]}_dot": np.zeros(0) for i in coords}
        with np.errstate(all="ignore"):  # a run that ended non-finite may hold huge states
            xdot = self._rhs_unchecked(np.asarray(x, float), np.asarray(u, float))
        return {f"{self.state_names[i]}_dot": xdot[:, i] for i in coords}

    def mass_centre_velocity(self, x: np.ndarray, xdot: np.ndarray) -> np.ndarray | None:
        """Horizontal velocity (N, 2) in ``F0`` of the whole vehicle's mass centre, or ``None``.

        ``x`` (N, n) are states and ``xdot`` their rates. Newton's second law for the whole
        system makes the time derivative of this velocity, times the total mass, the
        horizontal ground force (:func:`appell.maneuver.lateral_acceleration`). ``None``
        (the default) where a model does not declare its mass centre.

        Parameters
        ----------
        x, xdot : ndarray, shape (N, n)
            States and their rates ``model.rhs(x, u)``.
        """
        return None

    def default_controller(self) -> Any:
        """A controller that stabilises the model's operating point, or ``None``.

        A new instance of the controller registered as :attr:`default_controller_name`
        (:func:`appell.registry.controller`), ``None`` without one.
        """
        name = type(self).default_controller_name
        return None if name is None else controller(name)

    def geometry(self) -> Scene | None:
        """Viewer geometry (bodies as primitives placed from the state), or ``None``.

        Returns
        -------
        appell.models.geometry.Scene or None
            ``None`` (the default): the model cannot be drawn, and animating its runs is an
            error that says so. See ``docs/viewer.md``.
        """
        return None

    def _complex_step(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from appell.mechanics._implicit_runtime import complex_step_jacobian, implicit_rhs

        fn = self._implicit()
        with np.errstate(all="ignore"):
            try:
                return complex_step_jacobian(lambda X, U: implicit_rhs(fn, X, U, self.p), x, u)
            except np.linalg.LinAlgError:
                _check_finite_jacobian(np.array([np.nan]), np.zeros(0), "this state")
                raise

    # ----------------------------------------------------------- holonomic constraints
    def complete_configuration(self, x: Any) -> np.ndarray:
        """The state(s) with the dependent coordinates solved from the holonomic constraints.

        Newton's method on ``f_h(q) = 0`` (the model's configuration constraints) for the
        dependent coordinates, starting from their values in ``x``; the independent
        coordinates and the speeds are kept. Explicit models (no configuration
        constraints) return a copy of ``x``.

        Raises
        ------
        InvalidStateError
            When Newton's method does not converge from this starting point.
        """
        xs = self._check_state(x)
        fn = self._implicit()
        if fn is None:
            return np.array(xs, copy=True)
        from appell.mechanics._implicit_runtime import complete_configuration

        return complete_configuration(fn, xs, self.p)

    def configuration_residual(self, x: Any) -> np.ndarray:
        """Residuals ``f_h(q)`` of the holonomic constraints, shape ``(..., n_h)`` (empty if none)."""
        xs = self._check_state(x)
        fn = self._implicit()
        if fn is None:
            return np.zeros(xs.shape[:-1] + (0,))
        from appell.mechanics._implicit_runtime import configuration_residual

        return configuration_residual(fn, xs, self.p)

    #: Largest |f_h(q)| an initial state may have (units of the constraint, e.g. m):
    #: :meth:`complete_configuration` reaches 1e-13, a hand-set state misses by far more.
    configuration_tolerance: ClassVar[float] = 1e-9

    def describe_configuration_residual(self, residual: np.ndarray) -> str:
        """What the residuals ``f_h(q)`` of one state mean, for the error message (override)."""
        return "the holonomic constraint residuals f_h(q) are " + ", ".join(f"{r:.3g}" for r in residual)

    def check_constraints(self, x: np.ndarray, name: str = "x0", params: np.ndarray | None = None) -> None:
        """Refuse states off the configuration manifold (holonomic constraints not satisfied).

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            Checked states.
        name : str
            The states' argument name for the message.
        params : ndarray, shape (N, n_params) or (1, n_params), optional
            Each state's parameter values (a batch over parameters); the model's by default.

        Raises
        ------
        InvalidStateError
            Naming the first state whose residual exceeds :attr:`configuration_tolerance`,
            the residual, and how to complete the state.
        """
        fn = self._implicit()
        if fn is None or fn.layout["n_h"] == 0:
            return
        from appell.mechanics._implicit_runtime import configuration_residual

        if params is None or np.all(params == self.p):
            residual = configuration_residual(fn, x, self.p)
        else:  # one evaluation per distinct parameter set (a sweep over e.g. rF)
            rows = np.atleast_2d(x)
            P = np.broadcast_to(params, (max(len(rows), len(params)), params.shape[-1]))
            rows = np.broadcast_to(rows, (len(P), rows.shape[-1]))
            residual = np.zeros((len(P), fn.layout["n_h"]))
            unique, which = np.unique(P, axis=0, return_inverse=True)
            for k, p in enumerate(unique):
                members = np.flatnonzero(which.reshape(-1) == k)
                residual[members] = configuration_residual(fn, rows[members], np.ascontiguousarray(p))
        bad = ~(np.abs(residual) <= self.configuration_tolerance).all(axis=-1)
        if not bad.any():
            return
        first = int(np.flatnonzero(bad.reshape(-1))[0])
        row = residual if residual.ndim == 1 else residual.reshape(-1, residual.shape[-1])[first]
        where = name if residual.ndim == 1 else f"{name}[{first}]"
        dependent = ", ".join(self.state_names[i] for i in np.atleast_1d(fn.layout["q_dep_idx"]))
        raise InvalidStateError(
            f"{where} does not satisfy the configuration constraints of {self.name}: "
            f"{self.describe_configuration_residual(row)}, beyond the tolerance {self.configuration_tolerance:g}; "
            f"solve the dependent coordinate(s) {dependent} with model.complete_configuration({name}), "
            "or build the state with model.initial_state(...), which does."
        )

    def dependent_speeds(self, x: Any) -> np.ndarray:
        """All speeds, independent then dependent (``u_dep = -A_d^-1 A_i sigma``), at ``x``."""
        xs = self._check_state(x)
        fn = self._implicit()
        if fn is None:
            return np.array(xs[..., : len(self.sigma_names)], copy=True)
        from appell.mechanics._implicit_runtime import dependent_speeds

        return dependent_speeds(fn, xs, self.p)

    def constrained_jacobian(self, x: Any, u: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`jacobian` on the constraint manifold (dependent coordinates folded in).

        ``A[:, ind] += A[:, dep] dq_dep/dq_ind`` with ``dq_dep/dq_ind = -(df/dq_dep)^-1 df/dq_ind``,
        then the dependent columns are zero; the same as :meth:`jacobian` without holonomic
        constraints.
        """
        A, B = self.jacobian(x, u)
        fn = self._implicit()
        if fn is None:
            return A, B
        from appell.mechanics._implicit_runtime import fold_dependent

        return fold_dependent(fn, A, self._check_state(x), self.p), B

    # ----------------------------------------------------------- compiled kernel hook
    @classmethod
    def rhs_kernel_source(cls) -> str:
        """Numba source of ``rhs(x, u, p, out)`` for :mod:`appell.simulate.compiled`.

        Explicit models: the generated ``M``, ``F``, ``q'`` with the unrolled sparse LDL^T
        solve (symmetric ``M``) or a dense pivoting elimination, written by
        :func:`appell.codegen.emit.rhs_source`. Implicit models: the numeric
        assembly of :func:`appell.mechanics._implicit_runtime.implicit_kernel_source`.
        The source uses ``np``, ``njit`` and ``_JIT`` of the module it is pasted into.
        """
        return cls._rhs_kernel()[0]

    @classmethod
    def rhs_kernel_variant(cls) -> str:
        """How :meth:`rhs_kernel_source` solves for ``sigma'``: ``"ldlt"``, ``"dense"`` or ``"implicit"``."""
        return cls._rhs_kernel()[1]

    @classmethod
    def _rhs_kernel(cls) -> tuple[str, str]:
        memo = cls._loaded.get(cls.cache_key() + ".kernel")
        if memo is not None:
            return memo
        code = cls.numeric_code()
        if code.get("form") == "implicit":
            from appell.mechanics._implicit_runtime import implicit_kernel_source

            out = (implicit_kernel_source(code), "implicit")
        else:
            out = rhs_source(cls)
        cls._loaded[cls.cache_key() + ".kernel"] = out
        return out

    def describe_parameters(self) -> list[tuple[str, float, str, str]]:
        """Rows (name, value, unit, description) of the parameter table."""
        return [(p.name, self.params[p.name], p.unit, p.description) for p in self.parameters]

    def __repr__(self) -> str:
        changed = {k: v for k, v in self.params.items() if v != self._default(k)}
        inner = ", ".join(f"{k}={v:g}" for k, v in changed.items())
        return f"{type(self).__name__}({inner})"

    def _default(self, name: str) -> float:
        return next(p.default for p in self.parameters if p.name == name)


def _reduced_rows(A: np.ndarray, BK: np.ndarray | None, cyclic: list[int]) -> tuple[list[int], float]:
    """States of the reduced system and the tolerance of its structural zero roots.

    A cyclic coordinate whose column of ``A`` (and of ``B K``) is zero contributes a zero root
    and nothing else, so it is left out before the eigenvalues are taken: its Jordan chains
    (a wheel angle integrating a neutral speed) would otherwise scatter roots by
    ~sqrt(eps) ||A||, which for a stiff model (tyre forces) reaches slow physical roots. The
    reduced system's remaining zeros are simple (to ~eps ||A||); without declared cyclic
    coordinates the former relative tolerance 1e-6 stays.
    """
    n = A.shape[0]
    scale = max(1.0, float(np.max(np.abs(A))))
    cols = [i for i in cyclic if np.max(np.abs(A[:, i])) <= 1e-12 * scale]
    if BK is not None:
        cols = [i for i in cols if np.max(np.abs(BK[:, i])) <= 1e-12 * scale]
    if not cols:
        return list(range(n)), 1e-6
    return [i for i in range(n) if i not in cols], 1e-9


def _nonzero_roots(A: np.ndarray, tol: float) -> np.ndarray:
    w = np.linalg.eigvals(A)
    if not len(w):
        return w
    scale = max(1.0, float(np.max(np.abs(w))))
    return w[np.abs(w) > tol * scale]
