"""The model class: declarations, with the derivation, the numerics and the kernel as parts.

A model subclass describes its mechanics once (:meth:`Model.build`) with every
parameter kept as a sympy symbol. The derivation by :class:`~appell.mechanics.AppellMethod`
is cached on disk together with the generated numeric code, keyed by the source of
the model and the engine, so a later process loads it without deriving (and without
importing sympy until something symbolic is asked for).

:class:`Model` holds the declarations and checks its arguments; it delegates the rest:

* the derivation and its cache to :mod:`appell.models.parts.derivation`;
* the numeric equations (rhs, Jacobians, energy, constraint solves) to
  :attr:`Model.equations`, a :class:`~appell.mechanics.numeric.NumericEquations` of the
  explicit or the implicit form;
* the kernel source to :func:`appell.codegen.kernel.model_kernel`;
* the linear-sweep metrics to :mod:`appell.models.parts.linear`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from appell._validate import finite
from appell.codegen.kernel import model_kernel
from appell.errors import InvalidInputError, InvalidParameterError, InvalidStateError, SingularKinematicsError
from appell.mechanics.numeric import NumericEquations, numeric_equations, state_layout
from appell.models.components import contact_of
from appell.models.parts import derivation, linear
from appell.models.parts.constraints import check_constraints
from appell.models.parts.derivation import SymbolicResult
from appell.models.protocol import FallCondition, Parameter, check_value, checked_operating_point, checked_parameters
from appell.registry import controller

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.geometry import Scene

__all__ = ["FallCondition", "Model", "Parameter", "SymbolicResult"]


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
        State order (pseudo-velocities first, or anywhere among coordinates kept in the
        method's order: :func:`~appell.mechanics.numeric.state_layout`), inputs, and the
        pseudo-velocities among the states.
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
    #: Bodies (``RigidBody.name`` in :meth:`build`) that can carry an IMU, the main body first,
    #: and the angle each encoder reads (a state expression); they make the model's
    #: :class:`~appell.models.components.SensorMounts` (:mod:`appell.sensors`).
    sensor_bodies: ClassVar[tuple[str, ...]] = ()
    encoder_angles: ClassVar[dict[str, str]] = {}
    #: ``(parameter, direction)`` of gravity in the inertial frame (what an accelerometer subtracts).
    gravity_direction: ClassVar[tuple[str, tuple[float, float, float]]] = ("g", (0.0, 0.0, -1.0))

    _loaded: ClassVar[dict[str, Any]] = {}

    def __init__(self, **params: float) -> None:
        names = [p.name for p in self.parameters]
        unknown = [k for k in params if k not in names]
        if unknown:
            raise InvalidParameterError(
                f"unknown parameter {unknown[0]!r} for {type(self).__name__}; valid names are {', '.join(names)}."
            )
        checked = checked_parameters()  # None, or the values checked where they entered (a scenario file)
        values = {p.name: check_value(p, params, checked) for p in self.parameters}
        if checked is None:  # else the set was checked with those values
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

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in :attr:`state_names` order.
        name : str
            The argument's name, for the message.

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
        own = []
        # the model's module and those of the models it extends (a tyre variant's build is the unicycle's)
        for klass in cls.__mro__:
            if not (isinstance(klass, type) and issubclass(klass, Model)) or klass is Model:
                continue
            try:
                path = Path(inspect.getfile(klass))
            except (TypeError, OSError):  # a class defined interactively: no source file to key on
                continue
            if path not in own:
                own.append(path)
        files = [
            *own,
            *contact_of(cls).source_files(),
            here / "base.py",
            here / "parts" / "derivation.py",
            mech / "appell.py",
            mech / "_gibbs.py",
            mech / "_speeds.py",
            mech / "codegen.py",
            mech / "implicit.py",
            mech / "_implicit_runtime.py",
        ]
        return files

    # ----------------------------------------------------------- derivation (appell.models.parts.derivation)
    @classmethod
    def cache_key(cls) -> str:
        """Key of the cached derivation: model name, sources and library versions."""
        return derivation.cache_key(cls)

    @classmethod
    def derive(cls) -> SymbolicResult:
        """Derive the equations of motion symbolically (no cache)."""
        return derivation.derive(cls)

    @classmethod
    def _check_state_order(cls, method: Any) -> None:
        """The model's :attr:`state_names` must be the method's state, in its order (note item 7)."""
        # a model that overrides _assemble lays out its own state
        derivation.check_state_order(cls, method, custom_layout=cls._assemble is not Model._assemble)

    @classmethod
    def symbolic(cls) -> SymbolicResult:
        """The symbolic equations, loaded from the disk cache or derived and stored."""
        return derivation.symbolic(cls)

    @classmethod
    def _residual(cls, sym: SymbolicResult, sdot: Any) -> Any:
        """``F - M sigma'`` (eq. 51), differentiated for the exact Jacobians (override for a shorter form)."""
        return sym.forcing - sym.mass_matrix * sdot

    @classmethod
    def _generate(cls) -> dict[str, Any]:
        return derivation.generate(cls)

    @classmethod
    def numeric_code(cls) -> dict[str, Any]:
        """Generated numeric source (cached on disk)."""
        return derivation.numeric_code(cls)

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

    @property
    def equations(self) -> NumericEquations:
        """The numeric equations of motion (:mod:`appell.mechanics.numeric`), explicit or implicit.

        Built once per model from the generated functions; the explicit form lays out
        ``x'`` with :meth:`_assemble` in the model's state order
        (:func:`~appell.mechanics.numeric.state_layout`: pseudo-velocities a contact appends
        after the coordinates, such as the tyre's slip speeds, are moved there).
        """
        eq = self.__dict__.get("_equations")
        if eq is None:
            layout = state_layout(self.state_names, self.sigma_names)
            eq = numeric_equations(self._functions(), self._assemble, len(self.sigma_names), self.n_inputs, layout)
            self.__dict__["_equations"] = eq
        return eq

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
        return self.equations.form

    def _rhs_unchecked(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.equations.rhs(x, u, self.p)

    def _assemble(self, sigma_dot: np.ndarray, qd: np.ndarray) -> np.ndarray:
        n_s = sigma_dot.shape[-1]
        # the model's state lists sigma first (eq. 54); subclasses with another order override
        return np.concatenate([sigma_dot, qd], axis=-1) if n_s else qd

    def energy(self, x: Any) -> np.ndarray | float:
        """Total mechanical energy ``T + V`` of the state(s) (J)."""
        xs = self._check_state(x)
        out = self.equations.energy(xs, np.zeros(xs.shape[:-1] + (self.n_inputs,)), self.p)[0]
        return float(out) if out.ndim == 0 else out

    def input_power(self, x: Any, u: Any) -> np.ndarray | float:
        """Power delivered by the inputs (W); equals dE/dt for ideal rolling.

        Parameters
        ----------
        x, u : array_like
            State(s) ``(n,)`` or ``(N, n)`` and input(s) ``(m,)`` or ``(N, m)`` (N m).
        """
        xs = self._check_state(x)
        us = self._check_input(u, xs)
        out = self.equations.energy(xs, us, self.p)[1]
        return float(out) if out.ndim == 0 else out

    def mass_matrix(self, x: Any) -> np.ndarray:
        """Numeric mass matrix ``M(q)`` of the Appell equations."""
        return self.equations.mass_matrix(self._check_state(x), self.p)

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

        Explicit models use the generated derivatives of the Appell equations:
        ``dsigma'/dx = M^-1 d(F - M s)/dx`` at ``s = sigma'(x, u)``, which is
        correct at operating points with nonzero pseudo-velocities and at states
        that are not equilibria; implicit models the complex step on the assembly.

        Parameters
        ----------
        x, u : array_like
            One state ``(n,)`` and input ``(m,)`` (N m); ``u=None`` is zero input.
        """
        xs = self._check_state(x)
        if xs.ndim != 1:
            raise InvalidStateError("jacobian takes one state of shape (n,).")
        us = self._check_input(u, xs)
        self.check_configuration(xs)
        return self._checked_jacobian(self.equations.jacobian, xs, us, "this state")

    def jacobian_batch(self, X: Any, U: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact Jacobians at many states at once: arrays ``(N, n, n)`` and ``(N, n, m)``.

        Parameters
        ----------
        X, U : array_like
            States ``(N, n)`` and inputs ``(N, m)`` or one ``(m,)`` for all (``None``: zero input).
        """
        xs = self._check_state(X, "X")
        if xs.ndim != 2:
            raise InvalidStateError("jacobian_batch takes states of shape (N, n).")
        us = self._check_input(U, xs)
        self.check_configuration(xs, "X")
        if us.ndim == 1:
            us = np.broadcast_to(us, xs.shape[:-1] + us.shape)
        return self._checked_jacobian(self.equations.jacobian_batch, xs, us, "one of these states")

    def _checked_jacobian(self, jac: Any, xs: np.ndarray, us: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
        # a singular solve or an overflow means the state is beyond double precision: say so
        try:
            with np.errstate(all="ignore"):
                A, B = jac(xs, us, self.p)
        except np.linalg.LinAlgError:
            _check_finite_jacobian(np.array([np.nan]), np.zeros(0), where)
            raise
        _check_finite_jacobian(A, B, where)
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
        return linear.linear_metrics(self, speeds, controllers, **operating_point)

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
        checked = checked_operating_point()  # None, or the keywords checked where they entered (a scenario)
        return {n: check_value(p, keywords, checked, error=InvalidInputError) for n, p in declared.items()}

    def operating_point(self, *args: Any, **keywords: Any) -> np.ndarray:  # pragma: no cover - abstract
        """A steady motion of the model as a full state vector (override).

        Parameters
        ----------
        *args, **keywords : float
            The model's :attr:`operating_point_parameters` (and ``t``, the time at which
            cyclic coordinates are evaluated), by name or in the order the model declares.
        """
        raise NotImplementedError(f"{type(self).__name__} declares no operating point.")

    def initial_state(self, *args: Any, **keywords: Any) -> np.ndarray:
        """The operating point with some states set to given values.

        Keywords that are operating-point parameters select the steady motion; keywords
        that are state names set that state (radians for angles), e.g.
        ``model.initial_state(speed=5.0, theta=0.14)``.

        Parameters
        ----------
        *args, **keywords : float
            Operating-point keywords (as :meth:`operating_point` takes them) and states by name.
        """
        op = {k: v for k, v in keywords.items() if k not in self.state_names}
        x = self.operating_point(*args, **op)
        for name, value in keywords.items():
            if name in self.state_names:
                x[self.state_names.index(name)] = self._check_initial_value(name, value)
        return x

    def _check_initial_value(self, name: str, value: Any) -> float:
        """Validate one initial state value (override for model limits)."""
        return finite(name, value)

    def linearize(self, *args: Any, **keywords: Any) -> tuple[np.ndarray, np.ndarray]:
        """Exact linearization ``(A, B)`` at ``operating_point(*args, **keywords)`` with zero input.

        Parameters
        ----------
        *args, **keywords : float
            The operating point's keywords (:meth:`operating_point`).
        """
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
        """Extra output columns of a run (the default: ``<name>_dot`` of each coordinate, eq. 19).

        Not of the states a contact adds; models add their own (override and extend).

        Parameters
        ----------
        x, u : ndarray
            Saved states (N, n) and inputs (N, m).
        """
        # the coordinates: neither pseudo-velocities nor states a contact adds (a tyre's lags)
        added = contact_of(self).added_states()
        coords = [i for i, n in enumerate(self.state_names) if n not in self.sigma_names and n not in added]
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
        (:func:`appell.registry.controller`), made by its factory ``factory(self, None)`` (the
        law's own default gains), ``None`` without one.
        """
        name = type(self).default_controller_name
        return None if name is None else controller(name, self, None)

    def geometry(self) -> Scene | None:
        """Viewer geometry (bodies as primitives placed from the state), or ``None``.

        Returns
        -------
        appell.models.geometry.Scene or None
            ``None`` (the default): the model cannot be drawn, and animating its runs is an
            error that says so. See ``docs/viewer.md``.
        """
        return None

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
        return self.equations.complete_configuration(self._check_state(x), self.p)

    def configuration_residual(self, x: Any) -> np.ndarray:
        """Residuals ``f_h(q)`` of the holonomic constraints, shape ``(..., n_h)`` (empty if none)."""
        return self.equations.configuration_residual(self._check_state(x), self.p)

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
        check_constraints(self, x, name, params)

    def dependent_speeds(self, x: Any) -> np.ndarray:
        """All speeds, independent then dependent (``u_dep = -A_d^-1 A_i sigma``), at ``x``."""
        return self.equations.dependent_speeds(self._check_state(x), self.p)

    def constrained_jacobian(self, x: Any, u: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`jacobian` on the constraint manifold (dependent coordinates folded in).

        ``A[:, ind] += A[:, dep] dq_dep/dq_ind`` with ``dq_dep/dq_ind = -(df/dq_dep)^-1 df/dq_ind``,
        then the dependent columns are zero; the same as :meth:`jacobian` without holonomic
        constraints.

        Parameters
        ----------
        x, u : array_like
            One state ``(n,)`` and input ``(m,)`` (N m); ``u=None`` is zero input.
        """
        A, B = self.jacobian(x, u)
        if self.equations.form == "explicit":
            return A, B
        return self.equations.fold_dependent(A, self._check_state(x), self.p), B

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
        kernel = model_kernel(cls)
        return kernel.source, kernel.variant

    def describe_parameters(self) -> list[tuple[str, float, str, str]]:
        """Rows (name, value, unit, description) of the parameter table."""
        return [(p.name, self.params[p.name], p.unit, p.description) for p in self.parameters]

    def __repr__(self) -> str:
        changed = {k: v for k, v in self.params.items() if v != self._default(k)}
        inner = ", ".join(f"{k}={v:g}" for k, v in changed.items())
        return f"{type(self).__name__}({inner})"

    def _default(self, name: str) -> float:
        return next(p.default for p in self.parameters if p.name == name)
