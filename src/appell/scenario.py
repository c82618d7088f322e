"""Scenario files: one simulation described in TOML and validated by a typed model.

Example (the paper's Table 3, set 2)::

    [model]
    name = "unicycle"    # a registered model (appell.models.registry); the default
    m_w = 2.0            # any subset of the model's parameters (SI units)

    [operating_point]
    speed = 5.0          # v* (m/s)
    omega_b = 0.0        # flywheel rates (rad/s)
    omega_s = 0.0

    [initial]            # eq. 73; states by name in radians, angles also as <name>_deg
    theta_deg = 8.0
    gamma_deg = 8.0
    psi_deg = 8.0

    [controller]
    type = "pd"          # the model's PD law (eqs. 67-68), "default" or "none"
    gains = [15.0, 15.0, 30.0, 15.0, 15.0, 15.0]   # (p_w, d_w, p_b, d_b, p_s, d_s), eq. 72

    [solver]
    method = "rk4"
    dt = 1e-3
    t_final = 20.0

    [limits]
    fall_angle_deg = 80.0  # the model's fall condition (default: the model's limit)
    torque_Nm = 5.0        # torque saturation of every motor (or {M_w = 5.0, ...} per motor)
    flywheel_rate = 300.0  # top flywheel speed (rad/s) of the motors the model declares flywheels for

Path following (issue #13): a ``[path]`` section — a shipped route by name
(``route = "iso_lane_change"``) or an inline path table (``start``, ``heading_deg``,
``segments`` or ``waypoints``, and a ``[path.speed]`` sub-table; see
:func:`appell.motion.paths.path_from_dict`) — with ``[controller] type = "path"``
(:class:`appell.control.PathFollower`). The run starts in the steady motion at the path's
start (``[operating_point]`` does not apply; ``[initial]`` values replace states of it).

A tyre contact (issue #14): a ``[tyre]`` section runs the unicycle on a slipping tyre
(:class:`appell.models.tyre_unicycle.TyreUnicycle`, 16 states) instead of rolling without
slipping. Its keys are the fields of the law (:func:`appell.models.tyre.tyre_from_dict`)::

    [tyre]
    law = "magic_formula"     # or "linear"
    mu = 0.1                  # friction coefficient (ice)
    longitudinal_stiffness = 1030.05   # N, at the nominal load
    cornering_stiffness = 686.7        # N/rad
    rolling_resistance = 0.015
    relaxation_length = 0.0   # m; > 0 adds the two lag states

``[model] name`` stays ``"unicycle"`` (the law picks the variant) or names the matching
``tyre_unicycle*`` variant. The PD law (72) runs unchanged (the tyre model keeps eq. 54's
states first); the path follower is designed on the no-slip model with the same parameters
and acts on the 14 states the two models share
(:class:`appell.control.no_slip_design.NoSlipDesign`). The run's ``meta["tyre"]`` (and
``Scenario.summary(solution)["tyre"]``) holds the friction report: peak friction use, slip
onset, time fraction sliding, smallest normal force (:func:`tyre_summary`).

Every section whose keys belong to a model (``[model]``, ``[operating_point]``,
``[initial]``, the number of PD gains) is validated against the protocol the model
declares (:class:`appell.models.base.Model`): an unknown key or an out-of-range value
gives one line naming the key.

    [output]
    name = "table3-set2"

An empty file (nothing but whitespace and comments) is refused rather than run with all
defaults; so are a path that is not a regular file (a folder, a FIFO), non-UTF-8 text, lax
types (``t_final = true``, ``csv = "yes"``), a ``t_final`` that is not a whole number of steps
``dt``, more than 1e10 steps, and a solution larger than the memory budget
(``$APPELL_MEMORY_LIMIT``, 4 GB by default). The newer sections are as strict (issue #22):
``closed = "false"``, ``torque_Nm = true``, ``preview = true``, ``stops = 5.0`` and ``inf``/``nan``
in any gain, weight, preview, limit or tolerance are refused, as are physically impossible values
(a radius below 1 mm, tyre ``mu`` outside (0, 5], ``rtol``/``atol >= 1``, ...) and options the
chosen sections would silently ignore (``gains`` under a path controller, ``[limits]`` with no
controller, ``[operating_point]`` in a path run, ``rtol`` with ``rk4``). See
``docs/failure-modes.md``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    field_validator,
    model_validator,
)

from appell._validate import check_memory
from appell.errors import InvalidInputError, ScenarioError
from appell.models.base import Model
from appell.models.registry import DEFAULT_MODEL
from appell.simulate.solvers.base import check_tolerance

__all__ = [
    "FiniteFloat",
    "NonNegativeFloat",
    "PositiveFloat",
    "SBool",
    "SFloat",
    "SInt",
    "Scenario",
    "format_validation_error",
    "load_scenario",
    "shipped_scenarios",
    "tyre_summary",
]


#: Upper bound of ``[solver] save_every`` (an int64 in the compiled loops).
MAX_SAVE_EVERY = 1_000_000_000
#: Upper bound of the number of steps ``t_final / dt`` of one run.
MAX_STEPS = 1e10


#: Types without lax coercion: ``true`` is not 1.0, ``"yes"`` is not a bool, ``1.5`` is not an int
#: (an int is a float: ``5`` reads as ``5.0``).
SFloat = Annotated[float, Strict()]
SInt = Annotated[int, Strict()]
SBool = Annotated[bool, Strict()]
#: A strict float that is also finite (``inf``/``nan`` refused): weights, gains, limits, tolerances.
FiniteFloat = Annotated[float, Strict(), AllowInfNan(False)]
#: A finite float > 0 (a limit, a weight).
PositiveFloat = Annotated[float, Strict(), AllowInfNan(False), Field(gt=0)]
#: A finite float >= 0 (a preview time, a gain).
NonNegativeFloat = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0)]
#: Methods that take the fixed step ``dt`` (no ``rtol``/``atol``).
FIXED_STEP_METHODS = ("rk4", "rk4-python")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


class _Open(BaseModel):
    """A section whose keys the model declares (validated by :class:`Scenario` once the model is known)."""

    model_config = ConfigDict(extra="allow", frozen=True)

    def values(self) -> dict[str, float]:
        """The keys that were given, with their values."""
        return {k: v for k, v in (self.model_extra or {}).items() if v is not None}

    def __getattr__(self, item: str) -> Any:
        # a key the file did not give reads as None (the model's default applies)
        try:
            return super().__getattr__(item)  # type: ignore[misc]
        except AttributeError:
            if item.startswith("_"):
                raise
            return None


class ModelSection(_Open):
    """Which model (``name``, from the registry) and any subset of its parameters (SI units)."""

    name: str = Field(DEFAULT_MODEL, description="registry name of the model")

    def params(self) -> dict[str, float]:
        """The parameters that were given."""
        return self.values()


class OperatingPoint(_Open):
    """The steady motion the run starts from: the model's operating-point keywords."""


class Initial(_Open):
    """Initial values of states: radians for angles, or degrees with the ``_deg`` suffix."""

    def radians(self, name: str) -> float | None:
        """The state ``name`` as given (degrees converted), or ``None`` when not given."""
        return _radians(self.values(), name)

    def all_radians(self, names: Sequence[str]) -> dict[str, float]:
        """The given states among ``names``, in radians (one pass over the section)."""
        values = self.values()
        out = {n: _radians(values, n) for n in names}
        return {n: v for n, v in out.items() if v is not None}


def _radians(values: dict[str, Any], name: str) -> float | None:
    if name in values:
        return float(values[name])
    if f"{name}_deg" in values:
        return math.radians(float(values[f"{name}_deg"]))
    return None


class ControllerSection(_Strict):
    """The feedback law: the model's PD law, its default controller, or none."""

    type: str = Field("pd", description='"pd", "default", "none", "path" or a registered controller')
    gains: tuple[SFloat, ...] | None = Field(None, description="PD gains (p_1, d_1, p_2, d_2, ...); model default")
    preview: NonNegativeFloat | None = Field(None, description="path follower: curvature preview time (s)")
    speed_gain: NonNegativeFloat | None = Field(None, description="path follower: along-track gain (1/s)")
    input_weight: PositiveFloat | None = Field(None, description="path follower: LQR input weight")
    hold_input: SBool | None = Field(
        None, description="path follower: hold the input over each RK4 step (1/dt sampling; default false)"
    )

    @field_validator("type")
    @classmethod
    def _known_type(cls, v: str) -> str:
        from appell.control.registry import available_controllers

        names = available_controllers()  # the built-in types, then registered ones (appell.controllers plug-ins)
        if v not in names:
            raise ValueError(f"unknown controller type {v!r}; choose one of {', '.join(names)}")
        return v

    @field_validator("gains")
    @classmethod
    def _finite_gains(cls, v: tuple[float, ...] | None) -> tuple[float, ...] | None:
        for i, g in enumerate(v or ()):
            if not math.isfinite(g):
                raise ValueError(f"gains[{i}] = {g} must be a finite number")
        return v


class SolverSection(_Strict):
    """Integration method, step and duration."""

    method: str = Field("rk4", description="a registered solver (appell.simulate.METHODS, appell.solvers plug-ins)")
    dt: SFloat = Field(1e-3, gt=0, description="step / sample spacing (s)")
    t_final: SFloat = Field(20.0, gt=0, description="duration (s)")
    rtol: FiniteFloat | None = Field(None, gt=0)
    atol: FiniteFloat | None = Field(None, gt=0)
    save_every: SInt = Field(1, ge=1, le=MAX_SAVE_EVERY)

    @field_validator("method")
    @classmethod
    def _known_method(cls, v: str) -> str:
        from appell.simulate.solvers import method_names

        names = method_names()  # the registered solvers, plug-ins (entry points appell.solvers) included
        if v not in names:
            raise ValueError(f"unknown method {v!r}; choose one of {', '.join(names)}")
        return v

    @model_validator(mode="after")
    def _dt_fits(self) -> SolverSection:
        _finite(self.dt)
        _finite(self.t_final)
        if self.dt > self.t_final:
            raise ValueError(f"dt = {self.dt} is larger than t_final = {self.t_final}")
        steps = self.t_final / self.dt
        if not math.isfinite(steps) or steps > MAX_STEPS:
            raise ValueError(
                f"t_final / dt = {self.t_final:g} / {self.dt:g} = {steps:.3g} steps, more than {MAX_STEPS:.0e}; "
                "use a larger dt or a shorter t_final"
            )
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ValueError(
                f"t_final = {self.t_final:g} s is not a whole number of steps dt = {self.dt:g} s; choose t_final "
                "as a multiple of dt (every solver, single runs and sweeps alike, ends exactly at t_final)"
            )
        for name in ("rtol", "atol"):  # the library's bounds, checked once where the value enters
            value = getattr(self, name)
            if value is not None:
                try:
                    check_tolerance(name, value)
                except InvalidInputError as exc:
                    raise _SectionError(f"solver.{name}", str(exc).rstrip(".")) from None
        for name in ("rtol", "atol"):
            if getattr(self, name) is not None and self.method in FIXED_STEP_METHODS:
                raise _SectionError(
                    f"solver.{name}",
                    f"{name} does not apply to method = {self.method!r}, which takes the fixed step dt; remove "
                    f'{name}, or choose an adaptive method ("dop853" or "radau")',
                )
        return self

    @property
    def n_saved(self) -> int:
        """Number of saved samples of a run (the initial state included)."""
        return int(self.t_final / self.dt) // self.save_every + 1


class Limits(_Strict):
    """The fall limit (degrees; the model's default when omitted) and the actuator limits.

    ``torque_Nm``: torque saturation (N m) of every motor, or per motor by input name;
    ``flywheel_rate``: top flywheel speed (rad/s) of every motor with a flywheel (the model's
    ``motor_coordinates``), or per motor.
    """

    fall_angle_deg: FiniteFloat | None = Field(None, gt=0, lt=90)
    torque_Nm: float | dict[str, float] | None = None
    flywheel_rate: float | dict[str, float] | None = None

    @field_validator("torque_Nm", "flywheel_rate", mode="before")
    @classmethod
    def _limit(cls, v: Any, info: Any) -> Any:
        # a number or a table of numbers by motor, strictly: true is not 1 N m, and a limit is finite
        unit = "N m" if info.field_name == "torque_Nm" else "rad/s"
        items = v.items() if isinstance(v, dict) else [(None, v)] if v is not None else []
        for motor, value in items:
            key = f"{motor}: " if motor is not None else ""
            # a scalar's value is shown by format_validation_error ("(got ...)"); a table entry's here
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(
                    f"{key}must be a number: give a limit in {unit}, or a table {{M_w = 5.0, ...}} by motor"
                    + (f" (got {value!r})" if motor is not None else "")
                )
            if not (math.isfinite(value) and value > 0):
                raise ValueError(
                    f"{key}must be a finite positive limit in {unit}; leave the key out for no limit"
                    + (f" (got {value!r})" if motor is not None else "")
                )
        return v

    def actuator_limits(self) -> dict[str, Any]:
        """Keywords ``torque_limit``/``flywheel_rate_limit`` of the given actuator limits."""
        return {"torque_limit": self.torque_Nm, "flywheel_rate_limit": self.flywheel_rate}

    def has_actuator_limits(self) -> bool:
        """Whether a torque or flywheel speed limit is given."""
        return self.torque_Nm is not None or self.flywheel_rate is not None


class OutputSection(_Strict):
    """What to write."""

    name: str = Field("run", pattern=r"^[A-Za-z0-9_.-]+$")
    csv: SBool = True
    npz: SBool = True
    figures: SBool = True
    animate: SBool = False


class Scenario(_Strict):
    """A complete simulation scenario."""

    model: ModelSection = ModelSection()
    operating_point: OperatingPoint = OperatingPoint()
    initial: Initial = Initial()
    controller: ControllerSection = ControllerSection()
    solver: SolverSection = SolverSection()
    limits: Limits = Limits()
    output: OutputSection = OutputSection()
    path: dict[str, Any] | None = None
    tyre: dict[str, Any] | None = None
    description: str = ""

    @model_validator(mode="after")
    def _check_against_model(self) -> Scenario:
        _check_sections(self)
        return self

    def model_class(self) -> type[Model]:
        """The model class named by ``[model] name``, or the one its contact's section selects.

        A ``[tyre]`` section on a model whose contact (:func:`~appell.models.components.contact_of`)
        has tyre-contact variants selects the variant derived for the law.
        """
        return _select_model_class(self)

    def component_sections(self) -> dict[str, dict[str, Any]]:
        """The components' sections this scenario gives (e.g. its ``[tyre]`` table), by section name."""
        from appell.models.components import COMPONENT_SECTIONS

        found = {name: getattr(self, name) for name in COMPONENT_SECTIONS}
        return {name: dict(values) for name, values in found.items() if values is not None}

    def tyre_law(self) -> Any:
        """The :class:`~appell.models.tyre.TyreLaw` of the ``[tyre]`` section, or None."""
        if self.tyre is None:
            return None
        from appell.models.components import contact_of

        return contact_of(self.model_class()).parse(self.tyre)

    def make_model(self) -> Model:
        """The model with the ``[model]`` parameters (and what its contact's section gives)."""
        from appell.models.components import contact_of

        cls = self.model_class()
        contact = contact_of(cls)
        values = self.component_sections().get(contact.section) if contact.section is not None else None
        return contact.make(cls, values, self.model.params())

    def design_model(self, model: Model) -> Model:
        """The model controllers are designed on: its contact's (the no-slip model of a tyre run), else ``model``."""
        from appell.models.components import contact_of

        return contact_of(model).design_model(model) if self.component_sections() else model

    def fall_angle(self) -> float | None:
        """The fall limit in radians (the model's default when not given; None if it cannot fall)."""
        cls = self.model_class()
        if self.limits.fall_angle_deg is not None:
            return math.radians(self.limits.fall_angle_deg)
        return cls.fall.limit if cls.fall is not None else None

    def reference(self) -> tuple[Any, Any, Any]:
        """``(path, speed profile, route or None)`` of the ``[path]`` section."""
        from appell.maneuver.routes import route
        from appell.motion.paths import path_from_dict, speed_profile_from_dict

        table = dict(self.path or {})
        if "route" in table:
            name = table.pop("route")
            cruise = table.pop("cruise", None)
            if table:
                raise _SectionError(
                    f"path.{next(iter(table))}",
                    "a route takes only cruise (m/s) besides its name; give route or a path",
                )
            rt = route(name, cruise)  # route() checks the name is one (3 is not "3")
            return rt.path, rt.speed, rt
        speed = table.pop("speed", None)
        if speed is None:
            raise _SectionError("path.speed", "missing (give a [path.speed] table with cruise, accel, decel)")
        path = path_from_dict(table)
        return path, speed_profile_from_dict(speed, path), None

    def build(self, model: Model | None = None) -> tuple[Model, Any, Any]:
        """``(model, x0, controller)`` of the scenario.

        ``model`` is this scenario's :meth:`make_model` when the caller has made it already
        (a sweep shares one model among the runs of a parameter set); by default it is made here.
        """
        import numpy as np

        cls = self.model_class()
        model = self.make_model() if model is None else model
        initial = self.initial.all_radians(cls.state_names)
        if self.controller.type == "path":
            from appell.control.pathfollow import start_state

            path, speed, _ = self.reference()
            design = self.design_model(model)
            x0 = start_state(design, path, speed.v_start)
            if design is not model:
                x0 = np.asarray(model.from_no_slip(x0), dtype=float)  # type: ignore[attr-defined]
            for name, value in initial.items():
                x0[cls.state_names.index(name)] = value
        else:
            x0 = model.initial_state(**self.operating_point.values(), **initial)
        return model, x0, self.controller_for(model)

    def controller_for(self, model: Model) -> Any:
        """The controller of the ``[controller]`` section for ``model`` (None for ``"none"``).

        With actuator limits in ``[limits]`` the PD and default laws are wrapped in
        :class:`appell.control.limits.Saturated`; the path follower applies them itself.
        With a ``[tyre]`` section the path follower is designed on the no-slip model and
        applied to the shared states (:class:`~appell.control.no_slip_design.NoSlipDesign`);
        the PD law reads the states of eq. 54 by name, which the tyre model keeps.
        """
        design = self.design_model(model) if self.controller.type == "path" else model
        law = self._controller_for(design)
        if design is model or law is None:
            return law
        from appell.control.no_slip_design import NoSlipDesign

        return NoSlipDesign(law, tuple(design.state_names))

    def _controller_for(self, model: Model) -> Any:
        kind = self.controller.type
        limits = self.limits.actuator_limits()
        if kind == "path":
            from appell.control.pathfollow import PathFollower

            path, speed, _ = self.reference()
            c = self.controller
            options: dict[str, Any] = {
                k: v
                for k, v in (
                    ("preview", c.preview),
                    ("speed_gain", c.speed_gain),
                    ("input_weight", c.input_weight),
                    ("hold_input", c.hold_input),
                )
                if v is not None
            }
            return PathFollower(path, speed, **limits, **options).bind(model)
        if kind == "none":
            return None
        if kind == "default":
            law = model.default_controller()
        elif kind != "pd":  # a registered controller: its factory(model, gains)
            from appell.control.registry import controller_factory

            law = controller_factory(kind)(model, self.controller.gains)
        else:
            from appell.control import PD

            gains = self.controller.gains
            law = PD(*(gains if gains is not None else type(model).pd_default_gains))
        if self.limits.has_actuator_limits():
            from appell.control.limits import Saturated

            return Saturated(law, **limits).bind(model)
        return law

    def run(self) -> Any:
        """Simulate the scenario and return the :class:`~appell.simulate.Solution`."""
        from appell.simulate import simulate

        model, x0, controller = self.build()
        s = self.solver
        extra: dict[str, Any] = {}
        fall = self.fall_angle()
        if fall is not None:
            extra["fall_angle"] = fall
        sol = simulate(
            model,
            x0,
            s.t_final,
            s.dt,
            controller=controller,
            method=s.method,
            save_every=s.save_every,
            rtol=s.rtol,
            atol=s.atol,
            **extra,
        )
        sol.meta["scenario"] = self.output.name
        self._report(model, controller, sol)
        return sol

    def summary(self, sol: Any) -> dict[str, Any]:
        """The run summary: :meth:`Solution.summary` plus what this scenario measured.

        Adds ``actuators`` (saturation fractions, peak flywheel speeds), ``path_metrics``
        (a path run) and ``tyre`` (a run with a ``[tyre]`` section: peak friction use,
        ``slipped``, ``slip_onset_time`` (None without slip), ``slip_fraction``,
        ``min_normal_force``; see :func:`tyre_summary`) where :meth:`run` recorded them.
        """
        from appell.models.components import COMPONENT_SECTIONS

        out: dict[str, Any] = dict(sol.summary())
        for key in ("actuators", "path_metrics", *COMPONENT_SECTIONS):
            if key in sol.meta:
                out[key] = sol.meta[key]
        return out

    def _report(self, model: Model, controller: Any, sol: Any) -> None:
        """Actuator use (saturation fractions, peak flywheel speeds) and, with a path, its metrics."""
        import numpy as np

        from appell.control.limits import limits_arrays
        from appell.maneuver.metrics import actuator_metrics, path_metrics
        from appell.models.components import components_of

        torque, _, _ = limits_arrays(model, self.limits.torque_Nm, self.limits.flywheel_rate)
        if len(sol.t):
            sol.meta["actuators"] = {
                "torque_limit": {n: float(v) for n, v in zip(model.input_names, torque)},
                **actuator_metrics(model, np.asarray(sol.x), np.asarray(sol.u), torque),
            }
            if self.controller.type == "path":
                path, speed, rt = self.reference()
                sol.meta["path_metrics"] = path_metrics(model, sol, path, speed, route=rt, torque_limits=torque)
            given = self.component_sections()
            for component in components_of(model):  # each declared component's own report
                if component.section in given:
                    entry = component.summary(model, sol)
                    if entry is not None:
                        sol.meta[component.section] = entry


def tyre_summary(model: Model, sol: Any, threshold: float | None = None) -> dict[str, Any]:
    """The friction report of a tyre run, JSON-ready (``slip_onset_time`` None when it never slides).

    Parameters
    ----------
    model : TyreUnicycle
        The run's model.
    sol : Solution
        The run.
    threshold : float, optional
        Friction use taken as sliding (default
        :data:`appell.models.tyre_unicycle.SLIP_THRESHOLD`).

    Returns
    -------
    dict
        ``law``, ``mu``, ``threshold``, ``max_friction_use``, ``slip_onset_time`` (s or
        None), ``slip_fraction``, ``slipped`` (bool), ``min_normal_force`` (N),
        ``max_abs_slip_ratio``, ``max_abs_slip_angle`` (rad).
    """
    from appell.models.components import contact_of

    entry = contact_of(model).summary(model, sol, threshold)
    if entry is None:
        from appell.errors import InvalidInputError

        raise InvalidInputError(
            f"{model.name} has no tyre contact (its contact is {type(contact_of(model)).__name__}); "
            "a friction report needs a tyre model, e.g. a scenario with a [tyre] section."
        )
    return entry


def initial_states(cls: type[Model]) -> tuple[str, ...]:
    """The states an ``[initial]`` section (and a sweep's ``initial.`` axes) may set.

    Those :meth:`Model.initial_state` accepts: every state when it takes ``**keywords``
    (the base class), else the states among its named parameters.
    """
    known = _initial_states.get(cls)
    if known is not None:
        return known
    import inspect

    params = inspect.signature(cls.initial_state).parameters.values()
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        names = tuple(cls.state_names)
    else:
        named = {p.name for p in params}
        names = tuple(n for n in cls.state_names if n in named)
    _initial_states[cls] = names  # a sweep asks once per run
    return names


_initial_states: dict[type, tuple[str, ...]] = {}


def _model_class(name: str) -> type[Model]:
    from appell.errors import InvalidInputError
    from appell.models.registry import model_class

    try:
        return model_class(name)
    except InvalidInputError as exc:
        raise _SectionError("model.name", str(exc).rstrip(".")) from None


class _SectionError(ValueError):
    """A problem with one key of a model-declared section (its location is ``loc``)."""

    def __init__(self, loc: str, msg: str) -> None:
        super().__init__(f"{loc}: {msg}")
        self.loc = loc
        self.msg = msg


def _check_sections(sc: Scenario) -> None:
    """Validate the model-declared sections against the model's protocol."""
    from appell.errors import InvalidInputError, InvalidParameterError

    cls = _select_model_class(sc)
    for section, values in (("model", sc.model.values()), ("operating_point", sc.operating_point.values())):
        for key, value in values.items():
            if key != "name" and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise _SectionError(f"{section}.{key}", f"must be a number (got {value!r})")
    for key, value in sc.model.values().items():
        try:
            cls.parameter(key).check(value)
        except InvalidParameterError as exc:
            if key not in {p.name for p in cls.parameters}:
                names = ", ".join(p.name for p in cls.parameters)
                raise _SectionError(f"model.{key}", f"unknown key (parameters of {cls.name}: {names})") from None
            raise _SectionError(f"model.{key}", str(exc).rstrip(".")) from None
    try:  # the parameter set as a whole (e.g. a bicycle's trail against its wheel base)
        _checking_model(sc)
    except InvalidParameterError as exc:
        raise _SectionError("model", str(exc).rstrip(".")) from None
    declared = {p.name: p for p in cls.operating_point_parameters}
    for key, value in sc.operating_point.values().items():
        if key not in declared:
            names = ", ".join(declared) or "none"
            raise _SectionError(f"operating_point.{key}", f"unknown key (keywords of {cls.name}: {names})")
        try:
            declared[key].check(value, error=InvalidInputError)
        except InvalidInputError as exc:
            raise _SectionError(f"operating_point.{key}", str(exc).rstrip(".")) from None
    given = sc.initial.values()
    for key, value in given.items():
        name = key.removesuffix("_deg") if key.endswith("_deg") else key
        settable = initial_states(cls)
        if name not in settable or (key.endswith("_deg") and name not in cls.angle_states):
            angles = ", ".join(f"{a}_deg" for a in settable if a in cls.angle_states)
            raise _SectionError(
                f"initial.{key}",
                f"unknown key (initial states of {cls.name}: {', '.join(settable)}; in degrees: {angles})",
            )
        if name != key and name in given:
            raise _SectionError(f"initial.{key}", f"give either {name} (rad) or {key} (deg), not both")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise _SectionError(f"initial.{key}", f"must be a finite number (got {value!r})")
    if sc.controller.type == "pd":
        gain_names = cls.gain_names()
        if not gain_names:
            raise _SectionError("controller.type", f'{cls.name} declares no PD law; use type = "none" or "default"')
        if sc.controller.gains is not None and len(sc.controller.gains) != len(gain_names):
            raise _SectionError(
                "controller.gains",
                f"{cls.name}'s PD law has {len(gain_names)} gains ({', '.join(gain_names)}); "
                f"got {len(sc.controller.gains)}",
            )
    _check_ignored(sc)
    if sc.controller.type == "path" and sc.path is None:
        raise _SectionError("controller.type", 'type = "path" needs a [path] section (a route or a path table)')
    if sc.path is not None and sc.controller.type != "path":
        raise _SectionError("path", f'a [path] needs [controller] type = "path" (got {sc.controller.type!r})')
    if sc.path is not None:
        from appell.errors import ScenarioError as _ScenarioError

        try:
            sc.reference()
        except _ScenarioError as exc:
            raise _SectionError("path", str(exc).rstrip(".")) from None
    if sc.limits.has_actuator_limits():
        from appell.control.limits import limits_arrays

        try:
            limits_arrays(_checking_model(sc), sc.limits.torque_Nm, sc.limits.flywheel_rate)
        except (InvalidInputError, TypeError, ValueError) as exc:
            raise _SectionError("limits", str(exc).rstrip(".")) from None
    if sc.limits.fall_angle_deg is not None and cls.fall is None:
        raise _SectionError("limits.fall_angle_deg", f"{cls.name} declares no fall condition")
    need = sc.solver.n_saved * (len(cls.state_names) + len(cls.input_names) + 1) * 8.0 * 2
    try:
        fix = "use a larger dt or save_every, or a shorter t_final"
        check_memory(f"the solution ({sc.solver.n_saved:.3g} samples)", need, fix)
    except InvalidInputError as exc:
        raise _SectionError("solver", str(exc).rstrip(".")) from None
    # the model's own checks of the initial state (e.g. the singularity of eq. 18)
    try:
        model = _checking_model(sc)
        model.initial_state(**sc.operating_point.values(), **sc.initial.all_radians(cls.state_names))
    except (InvalidInputError, InvalidParameterError) as exc:
        raise _SectionError("initial", str(exc).rstrip(".")) from None


#: The ``[controller]`` keys of the path follower (``type = "path"``).
_PATH_CONTROLLER_KEYS = ("preview", "speed_gain", "input_weight", "hold_input")


def _check_ignored(sc: Scenario) -> None:
    """Refuse keys the chosen combination of sections would silently ignore."""
    kind = sc.controller.type
    # the PD law and plug-in controllers (factory(model, gains)) take gains; the other built-ins ignore them
    if sc.controller.gains is not None and kind in ("default", "none", "path"):
        raise _SectionError(
            "controller.gains",
            f"gains are the PD law's (type = \"pd\") or a plug-in's; type = {kind!r} ignores them: remove gains, "
            'or set type = "pd"',
        )
    if kind != "path":
        for key in _PATH_CONTROLLER_KEYS:
            if getattr(sc.controller, key) is not None:
                raise _SectionError(
                    f"controller.{key}",
                    f'{key} is an option of the path follower (type = "path"); type = {kind!r} ignores it: '
                    'remove it, or set type = "path" with a [path] section',
                )
    if sc.limits.has_actuator_limits() and (
        kind == "none" or (kind == "default" and _checking_model(sc).default_controller() is None)
    ):
        key = "torque_Nm" if sc.limits.torque_Nm is not None else "flywheel_rate"
        what = "applies none" if kind == "none" else f"is none for {sc.model_class().name}"
        raise _SectionError(
            f"limits.{key}",
            f"actuator limits bound the controller's torques, but type = {kind!r} {what}: remove {key}, or "
            "choose a controller",
        )
    if kind == "path" and sc.operating_point.values():
        key = next(iter(sc.operating_point.values()))
        raise _SectionError(
            f"operating_point.{key}",
            "a path run starts in the steady motion at the path's start (its speed profile sets the speed), "
            "so [operating_point] does not apply: remove it ([initial] may still set states)",
        )


#: Models the checks of :func:`_check_sections` use, by (name, parameters, tyre): a sweep
#: validates thousands of scenarios that share one parameter set. Never handed out.
_checking_models: dict[tuple[Any, ...], Model] = {}


def _checking_model(sc: Scenario) -> Model:
    key = (sc.model_class(), tuple(sorted(sc.model.values().items())), sections_key(sc))
    try:
        model = _checking_models.get(key)
    except TypeError:  # an unhashable value: no memo
        return sc.make_model()
    if model is None:
        model = sc.make_model()
        if len(_checking_models) >= 64:
            _checking_models.clear()
        _checking_models[key] = model
    return model


def sections_key(sc: Scenario) -> str | None:
    """A hashable key of the components' sections of ``sc`` (None without any), to share models by."""
    given = sc.component_sections()
    return repr(sorted((name, sorted(values.items())) for name, values in given.items())) if given else None


def _select_model_class(sc: Scenario) -> type[Model]:
    """The model class of the scenario: ``[model] name``, or what its contact's section selects."""
    from appell.models.components import ComponentSectionError, contact_of

    cls = _model_class(sc.model.name)
    for name, values in sc.component_sections().items():
        contact = contact_of(cls)
        try:
            if contact.section != name:
                raise ComponentSectionError(
                    name,
                    f"{cls.name} has no {name}-contact variant (its contact is {type(contact).__name__}); "
                    f'a [{name}] section needs a model that has one, such as name = "unicycle"',
                )
            cls = contact.select(cls, values, sc.model.values())
        except ComponentSectionError as exc:
            raise _SectionError(exc.loc, exc.msg) from None
    return cls


def format_validation_error(exc: ValidationError, source: str) -> str:
    """One line naming the first offending key and the problem."""
    err = exc.errors()[0]
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, _SectionError):
        more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
        return f"{source}: {inner.loc}: {inner.msg}{more}"
    loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
    msg = str(err["msg"]).removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif "input" in err and err["type"] not in ("missing",) and not isinstance(err["input"], dict):
        shown = repr(err["input"])
        msg = f"{msg} (got {shown if len(shown) <= 80 else shown[:77] + '...'})"
    more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{source}: {loc}: {msg}{more}"


def shipped_scenarios() -> dict[str, Path]:
    """Scenario files shipped with the package, by name.

    Those of ``appell/scenarios/`` and of every paper package's ``scenarios/`` folder
    (:func:`appell.registry.shipped_files`), e.g. ``table3-set2`` of
    :mod:`appell.papers.cao2024`.
    """
    from appell.registry import shipped_files

    return shipped_files("scenarios")


def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except OSError:  # e.g. a name longer than 255 characters
        return False


def resolve_input_file(path: str | Path, shipped: Mapping[str, Path], what: str) -> Path:
    """The regular file ``path`` names, or the shipped file of that name.

    Raises
    ------
    ScenarioError
        If there is neither, the name is too long, or the path is not a regular file
        (a folder, a FIFO, a device: reading one could block forever).
    """
    p = Path(path)
    if not _exists(p):
        if str(path) in shipped:
            return shipped[str(path)]
        too_long = any(len(part.encode()) > 255 for part in p.parts)
        if too_long:
            raise ScenarioError(f"{str(path)[:60]}...: file name longer than 255 bytes; give a shorter path")
        names = ", ".join(sorted(shipped)) or "none"
        raise ScenarioError(f"{path}: no such {what} file (shipped {what}s: {names})")
    if not p.is_file():
        kind = "a folder" if p.is_dir() else "not a regular file (a FIFO, socket or device)"
        raise ScenarioError(f"{p}: is {kind}; give a {what} TOML file")
    return p


def read_toml(p: Path) -> dict[str, Any]:
    """Parse a TOML file, every failure as one-line :class:`ScenarioError`."""
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: invalid TOML: {str(exc).splitlines()[0]}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not a text file (not UTF-8); give a TOML file") from None
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except RecursionError:
        raise ScenarioError(f"{p}: invalid TOML: nested too deeply") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (or a shipped name such as ``table3-set2``).

    Raises
    ------
    ScenarioError
        One-line message naming the file, the key and the problem.
    """
    p = resolve_input_file(path, shipped_scenarios(), "scenario")
    data = read_toml(p)
    if not data:
        raise ScenarioError(
            f"{p}: the scenario file is empty; write at least one section, e.g. [solver] t_final = 5.0 "
            "(an empty file is refused rather than run with all defaults)"
        )
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(format_validation_error(exc, str(p))) from None
