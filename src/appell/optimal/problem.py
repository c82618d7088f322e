"""An optimal maneuver stated: its start, its end, its limits and its objective (issue #25, item 2).

A :class:`Problem` is a strict pydantic model (a number is a number: ``true`` is not 1,
``"5"`` is not 5, ``inf``/``nan`` are refused, unknown keys are refused), so the same object
is built from Python keywords and from the ``[plan]`` and ``[limits]`` sections of a plan file
(``appell plan FILE.toml``). :meth:`Problem.resolve` checks it against one model and turns it
into numbers: the start state, the end conditions and the bounds of the nonlinear program.

The end state. ``[plan.end]`` takes the model's operating-point keywords (``speed`` for the
unicycle; those not given keep the start's values) and states by name (radians and metres,
or degrees with ``_deg``). The end is the straight running of those keywords on every state
that is not a cyclic coordinate, and on the monitored angles (the unicycle's ``psi``: the run
ends heading as it started), so it ends upright and at speed; the other cyclic coordinates
(distance run, wheel and flywheel angles) are free unless named.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import AllowInfNan, BaseModel, ConfigDict, Field, Strict, field_validator

from appell.errors import AppellError, InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["PlanGate", "PlanLimits", "PlanSection", "Problem", "ResolvedProblem"]

#: Strict, finite numbers (the scenario file's types; :mod:`appell.scenario` sits above this layer).
_Finite = Annotated[float, Strict(), AllowInfNan(False)]
_Positive = Annotated[float, Strict(), AllowInfNan(False), Field(gt=0)]
_NonNegative = Annotated[float, Strict(), AllowInfNan(False), Field(ge=0)]
_Int = Annotated[int, Strict()]

#: Default regularisation of the minimum-time objective: a little effort (per N^2 m^2 s)
#: keeps the bang-bang torques of a time-optimal maneuver from chattering between intervals.
TIME_EFFORT_WEIGHT = 1e-3


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_limit(v: Any, unit: str) -> Any:
    """A positive finite number, or a table of them by input name."""
    items = v.items() if isinstance(v, dict) else [(None, v)] if v is not None else []
    for name, value in items:
        key = f"{name}: " if name is not None else ""
        shown = f" (got {value!r})" if name is not None else ""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{key}must be a number: give a limit in {unit}, or a table {{M_w = 5.0, ...}}{shown}")
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{key}must be a finite positive limit in {unit}; leave the key out for no limit{shown}")
    return v


class PlanLimits(_Strict):
    """The limits of a plan (the ``[limits]`` section of a plan file).

    Attributes
    ----------
    torque_Nm : float or dict, optional
        ``|u_i| <= limit`` (N m) for every input, or per input by name.
    flywheel_rate : float or dict, optional
        ``|rate| <= limit`` (rad/s) of each flywheel coordinate (the model's motor
        coordinates, relative to the body), or per motor by input name.
    lean_deg : float, optional
        ``|lean| <= limit`` (degrees, below 90): the first angle of the model's fall
        condition (the unicycle's tilt ``theta``).
    friction_use : float, optional
        ``sqrt(F_x^2 + F_y^2) / (mu N) <= limit`` of a tyre model's contact (the
        ``tyre_unicycle`` family) at every node and substep: the share of the friction the
        tyre may use (1: at the friction limit).
    states : dict, optional
        ``lower <= state <= upper`` along the whole plan, by state name (metres and radians,
        or degrees with ``_deg``): a corridor such as ``{"y_G": [-0.5, 4.0]}``.
    """

    torque_Nm: float | dict[str, float] | None = None
    flywheel_rate: float | dict[str, float] | None = None
    lean_deg: _Positive | None = Field(None, lt=90)
    friction_use: _Positive | None = Field(None, le=10)
    states: dict[str, tuple[_Finite, _Finite]] = Field(default_factory=dict)

    @field_validator("states")
    @classmethod
    def _ordered(cls, v: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
        for name, (lower, upper) in v.items():
            if not lower < upper:
                raise ValueError(f"{name}: the lower bound {lower:g} must be below the upper bound {upper:g}")
        return v

    @field_validator("torque_Nm", "flywheel_rate", mode="before")
    @classmethod
    def _limit(cls, v: Any, info: Any) -> Any:
        return _check_limit(v, "N m" if info.field_name == "torque_Nm" else "rad/s")


class PlanGate(_Strict):
    """A gate of a plan (``[[plan.gates]]``): the contact point passes ``x`` with ``y_min <= y <= y_max``.

    Attributes
    ----------
    x : float
        The gate's position along ``x`` in the ground frame (m).
    y_min, y_max : float
        The lateral window the contact point must pass through (m), ``y_min < y_max``; a
        vehicle of width ``b`` between cones at ``y_r < y_l`` has the window
        ``[y_r + b/2, y_l - b/2]``.
    """

    x: _Finite
    y_min: _Finite
    y_max: _Finite

    @field_validator("y_max")
    @classmethod
    def _window(cls, v: float, info: Any) -> float:
        lower = info.data.get("y_min")
        if lower is not None and not lower < v:
            raise ValueError(f"the window [y_min, y_max] = [{lower:g}, {v:g}] m is empty; give y_min < y_max")
        return v


class PlanSection(_Strict):
    """The ``[plan]`` section: objective, horizon, discretisation, start and end.

    Attributes
    ----------
    objective : {"effort", "time", "weighted"}
        ``effort``: minimise ``integral |u|^2 dt`` over the fixed horizon ``t_final``;
        ``time``: minimise the duration (``t_final`` is its upper bound), regularised by
        ``effort_weight`` (default 1e-3) times the effort; ``weighted``:
        ``time_weight * T + effort_weight * integral |u|^2 dt`` with the duration free.
    t_final : float
        The horizon (s): fixed for ``effort``, the upper bound of the duration otherwise.
    intervals : int
        Shooting intervals (inputs are constant over each), 4 to 2000.
    substeps : int
        RK4 steps inside each interval, 1 to 50.
    start, end : dict
        Operating-point keywords and states by name (see the module's docstring).
    time_weight, effort_weight : float, optional
        Weights of the ``weighted`` objective (1/s and 1/(N^2 m^2 s)).
    gates : list of PlanGate
        Gates the contact point passes through: each is a constraint at the shooting node
        whose initial-guess position is nearest the gate's ``x`` (the contact point's ``x``
        equals the gate's there, its ``y`` lies in the window).
    tolerance : float
        IPOPT's convergence tolerance.
    max_iterations : int
        IPOPT's iteration limit.
    """

    objective: Literal["effort", "time", "weighted"] = "effort"
    t_final: _Positive
    intervals: _Int = Field(60, ge=4, le=2000)
    substeps: _Int = Field(4, ge=1, le=50)
    start: dict[str, _Finite] = Field(default_factory=dict)
    end: dict[str, _Finite] = Field(default_factory=dict)
    time_weight: _NonNegative | None = None
    effort_weight: _NonNegative | None = None
    gates: list[PlanGate] = Field(default_factory=list, max_length=1000)
    tolerance: _Positive = Field(1e-8, lt=1.0)
    max_iterations: _Int = Field(1000, ge=1, le=100000)


class Problem(PlanSection):
    """An optimal maneuver of one model: :class:`PlanSection` and its :class:`PlanLimits`.

    Examples
    --------
    >>> p = Problem(t_final=6.0, start={"speed": 5.0}, end={"y_G": 3.5, "speed": 5.0}, limits={"torque_Nm": 5.0})
    >>> p.objective
    'effort'
    """

    limits: PlanLimits = Field(default_factory=PlanLimits)

    def weights(self) -> tuple[float, float]:
        """``(time_weight, effort_weight)`` of the objective ``w_T T + w_E integral |u|^2 dt``."""
        if self.objective == "effort":
            return 0.0, 1.0 if self.effort_weight is None else self.effort_weight
        if self.objective == "time":
            return 1.0, TIME_EFFORT_WEIGHT if self.effort_weight is None else self.effort_weight
        w_t = 1.0 if self.time_weight is None else self.time_weight
        w_e = 1.0 if self.effort_weight is None else self.effort_weight
        if w_t == 0.0 and w_e == 0.0:
            raise InvalidInputError(
                "objective 'weighted' with time_weight = 0 and effort_weight = 0 has nothing to minimise; "
                "give a positive weight to one of them."
            )
        return w_t, w_e

    @property
    def free_time(self) -> bool:
        """Whether the duration is a decision variable (``time`` and ``weighted``)."""
        return self.objective != "effort"

    def resolve(self, model: Model) -> ResolvedProblem:
        """This problem for ``model``: start state, end conditions and bounds, checked.

        Parameters
        ----------
        model : Model
            An explicit model (its right-hand side solved for the rates).

        Raises
        ------
        InvalidInputError
            A key of ``start``/``end`` that is neither an operating-point keyword nor a state
            of the model, a limit naming an input the model lacks, or an out-of-range value.
        """
        return _resolve(self, model)


@dataclass
class ResolvedProblem:
    """A :class:`Problem` in numbers for one model (the nonlinear program's data).

    Attributes
    ----------
    x_start : ndarray, shape (n,)
        The start state.
    end : dict
        State index -> value fixed at the end.
    x_end_guess : ndarray, shape (n,)
        The end's operating point (the initial guess's end).
    torque : ndarray, shape (m,)
        Torque limits (inf: none).
    state_lower, state_upper : ndarray, shape (n,)
        Bounds of every state along the plan (lean and fall angles; inf: none).
    flywheel : list of (int, int, float)
        ``(input index, state index of its coordinate, rate limit)``.
    speed : float or None
        The end's ``speed`` keyword when the model has one (the guess's pace).
    friction_use : float or None
        The tyre's friction-use limit (None: none).
    """

    x_start: np.ndarray
    end: dict[int, float]
    x_end_guess: np.ndarray
    torque: np.ndarray
    state_lower: np.ndarray
    state_upper: np.ndarray
    flywheel: list[tuple[int, int, float]] = field(default_factory=list)
    speed: float | None = None
    friction_use: float | None = None


def _split(model: Model, values: dict[str, float], where: str) -> tuple[dict[str, float], dict[int, float]]:
    """Operating-point keywords and states (by index, degrees converted) of ``start``/``end``."""
    keywords = {p.name for p in model.operating_point_parameters}
    ops: dict[str, float] = {}
    states: dict[int, float] = {}
    for key, value in values.items():
        name, degrees = (key[:-4], True) if key.endswith("_deg") else (key, False)
        if key in keywords:
            ops[key] = float(value)
        elif name in model.state_names and (not degrees or model.unit(name) == "rad"):
            states[model.state_index(name)] = math.radians(value) if degrees else float(value)
        else:
            known = ", ".join(sorted(keywords)) or "none"
            raise InvalidInputError(
                f"plan.{where}: {key!r} is neither an operating-point keyword ({known}) "
                f"nor a state of {model.name!r} ({', '.join(model.state_names)}; angles also with _deg); "
                "fix the key's name."
            )
    return ops, states


def _per_input(model: Model, value: float | dict[str, float] | None, what: str, names: tuple[str, ...]) -> np.ndarray:
    out = np.full(len(names), np.inf)
    if value is None:
        return out
    if not isinstance(value, dict):
        out[:] = float(value)
        return out
    for name, v in value.items():
        if name not in names:
            raise InvalidInputError(
                f"limits.{what}: {name!r} is not one of the inputs it can limit ({', '.join(names) or 'none'}); "
                "name an input of the model."
            )
        out[names.index(name)] = float(v)
    return out


def _resolve(problem: Problem, model: Model) -> ResolvedProblem:
    if getattr(model, "form", "explicit") != "explicit":
        raise InvalidInputError(
            f"model {model.name!r} has implicit equations of motion; plan() needs an explicit model "
            "(the unicycle and its kin)."
        )
    problem.weights()  # refuses a weighted objective with nothing to minimise
    ops_start, states_start = _split(model, problem.start, "start")
    ops_end, states_end = _split(model, problem.end, "end")
    try:
        x_start = np.asarray(model.operating_point(**ops_start), dtype=float)
        x_end = np.asarray(model.operating_point(**{**ops_start, **ops_end}), dtype=float)
    except AppellError as exc:
        raise InvalidInputError(f"plan.start/end: {exc}") from None
    for i, v in states_start.items():
        x_start[i] = v
    cyclic = set(getattr(model, "cyclic_coordinates", ()))
    monitored = set(getattr(model, "monitored_states", ()))
    end = {i: float(x_end[i]) for i, s in enumerate(model.state_names) if s not in cyclic or s in monitored}
    end.update(states_end)
    model.check_configuration(x_start, name="plan.start")
    inputs = tuple(model.input_names)
    torque = _per_input(model, problem.limits.torque_Nm, "torque_Nm", inputs)
    lower, upper = np.full(model.n_states, -np.inf), np.full(model.n_states, np.inf)
    fall = getattr(model, "fall", None)
    if fall is not None:  # the plan must not pass the model's fall condition on the way
        for s in fall.states:
            lower[model.state_index(s)], upper[model.state_index(s)] = -fall.limit, fall.limit
    if problem.limits.lean_deg is not None:
        if fall is None or not fall.states:
            raise InvalidInputError(
                f"limits.lean_deg: {model.name!r} declares no fall condition, so it has no lean angle to limit; "
                "leave lean_deg out."
            )
        i = model.state_index(fall.states[0])
        lean = math.radians(problem.limits.lean_deg)
        lower[i], upper[i] = max(lower[i], -lean), min(upper[i], lean)
    for key, (lo, hi) in problem.limits.states.items():  # corridors: bounds along the whole plan
        name, degrees = (key[:-4], True) if key.endswith("_deg") else (key, False)
        if name not in model.state_names or (degrees and model.unit(name) != "rad"):
            raise InvalidInputError(
                f"limits.states: {key!r} is not a state of {model.name!r} ({', '.join(model.state_names)}; "
                "angles also with _deg); fix the name."
            )
        i = model.state_index(name)
        lo, hi = (math.radians(lo), math.radians(hi)) if degrees else (lo, hi)
        lower[i], upper[i] = max(lower[i], lo), min(upper[i], hi)
        if not lower[i] < upper[i]:
            raise InvalidInputError(
                f"limits.states: {key!r} leaves no room beside the lean or fall limit; widen its bounds."
            )
    flywheel = _flywheel_limits(model, problem.limits.flywheel_rate)
    _check_inside(model, x_start, lower, upper, "start")
    _check_inside(model, np.array([end.get(i, np.nan) for i in range(model.n_states)]), lower, upper, "end")
    speed = ops_end.get("speed", ops_start.get("speed"))
    use = problem.limits.friction_use
    if use is not None:
        _check_friction_use(model)
    return ResolvedProblem(x_start, end, x_end, torque, lower, upper, flywheel, speed, use)


def _check_friction_use(model: Model) -> None:
    """A friction-use limit needs a tyre: the contact expressions of the model's derivation."""
    from appell.optimal.bridge import casadi_friction_use

    try:
        casadi_friction_use(model)
    except InvalidInputError as exc:
        raise InvalidInputError(f"limits.friction_use: {exc}") from None


def _flywheel_limits(model: Model, value: float | dict[str, float] | None) -> list[tuple[int, int, float]]:
    if value is None:
        return []
    from appell.models.components import motors_of  # the declared motors (below this layer)

    coords = {m: c for m, c in motors_of(model).flywheels.items() if c in model.state_names}
    motors = tuple(coords)
    if not motors:
        raise InvalidInputError(
            f"limits.flywheel_rate: {model.name!r} has no motor that drives a flywheel; leave flywheel_rate out."
        )
    rates = _per_input(model, value, "flywheel_rate", motors)
    names = tuple(model.input_names)
    return [
        (names.index(m), model.state_index(coords[m]), float(r))
        for m, r in zip(motors, rates, strict=True)
        if r < np.inf
    ]


def _check_inside(model: Model, x: np.ndarray, lower: np.ndarray, upper: np.ndarray, where: str) -> None:
    """A start or end state outside the plan's own bounds can never be met: say which."""
    for i, v in enumerate(x):
        if np.isfinite(v) and not lower[i] <= v <= upper[i]:
            name = model.state_names[i]
            if model.unit(name) == "rad":
                shown = f"{math.degrees(v):.4g} deg"
                bounds = f"[{math.degrees(lower[i]):.4g}, {math.degrees(upper[i]):.4g}] deg"
            else:
                unit = model.unit(name)
                shown, bounds = f"{v:.4g} {unit}", f"[{lower[i]:.4g}, {upper[i]:.4g}] {unit}"
            raise InvalidInputError(
                f"plan.{where}: {name} = {shown} lies outside its bounds {bounds} (limits.lean_deg, "
                "limits.states or the fall angle); start and end inside the limits."
            )
