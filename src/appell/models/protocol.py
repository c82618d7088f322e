"""What a model declares so that every layer after the engine can use it.

A :class:`~appell.models.base.Model` subclass states its physics once (``build``) and
declares, with the small value types of this module, everything the generic layers
(simulation, control, sweeps, scenario files, the CLI, the viewer, the report) need:

* its parameters (:class:`Parameter`: name, default, unit, bounds, description) — the
  single source from which scenario files, sweep axes, the CLI's ``--param`` and the
  report's parameter table are generated;
* state and input names with units (:attr:`Model.state_units`, :attr:`Model.input_units`),
  which states are angles and which coordinates are cyclic;
* the fall condition of a run (:class:`FallCondition`);
* the keywords of its steady motions (:attr:`Model.operating_point_parameters`, each a
  :class:`Parameter`), taken by ``model.operating_point(**keywords)``;
* derived output columns, the states a run summary monitors, viewer geometry and a
  default controller.

:func:`coordinate_rate` is the one way a generic layer finds the rate of a named
coordinate in the symbolic equations: by name, through the model's coordinates ``q`` and
its kinematic equations ``q' = W(q) sigma`` (eq. 19), never by an offset into the state
(a model may append states after eq. 54's, as the tyre unicycle appends its slip speeds).
Numerically, the rate of coordinate ``c`` is ``model.rhs(x)[model.state_index(c)]``.

Nothing here knows any model by name.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._validate import is_checked
from appell.errors import InvalidInputError, InvalidParameterError, InvalidStateError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "MIN_RADIUS",
    "FallCondition",
    "Parameter",
    "check_value",
    "checked_operating_point",
    "checked_parameters",
    "coordinate_rate",
    "coordinates",
    "operating_point_checked",
    "parameters_checked",
]

#: The parameter values a caller checked where they entered, while it builds its models
#: (:func:`parameters_checked`); None otherwise.
_CHECKED: ContextVar[Mapping[str, Any] | None] = ContextVar("appell_parameters_checked", default=None)


@contextmanager
def parameters_checked(values: Mapping[str, Any]) -> Iterator[None]:
    """Models built inside take these parameter values (and the declared defaults) as checked.

    Validate once, at the boundary: a scenario file's ``[model]`` table is checked key by
    key (:meth:`Parameter.check`) and as a set (``Model._check_parameters``) when the file
    is validated, so the models the scenario builds from it afterwards skip both checks
    for these values. A value not among them (one a component derives, such as a tyre
    law's) is checked as always, and so is every value of a model built from Python
    (``Unicycle(m_w=...)``) outside this context.

    Parameters
    ----------
    values : mapping
        Parameter name -> the value that was checked.
    """
    token = _CHECKED.set(values)
    try:
        yield
    finally:
        _CHECKED.reset(token)


def checked_parameters() -> Mapping[str, Any] | None:
    """The values of :func:`parameters_checked` in force, or None (every value is checked)."""
    return _CHECKED.get()


_CHECKED_OPERATING_POINT: ContextVar[Mapping[str, Any] | None] = ContextVar(
    "appell_operating_point_checked", default=None
)


@contextmanager
def operating_point_checked(values: Mapping[str, Any]) -> Iterator[None]:
    """``model.operating_point_values`` inside takes these keywords as checked (as :func:`parameters_checked`).

    Parameters
    ----------
    values : mapping
        Operating-point keyword -> the value that was checked (a scenario's ``[operating_point]``).
    """
    token = _CHECKED_OPERATING_POINT.set(values)
    try:
        yield
    finally:
        _CHECKED_OPERATING_POINT.reset(token)


def checked_operating_point() -> Mapping[str, Any] | None:
    """The keywords of :func:`operating_point_checked` in force, or None (every keyword is checked)."""
    return _CHECKED_OPERATING_POINT.get()


def check_value(p: Parameter, given: Mapping[str, Any], checked: Mapping[str, Any] | None, **options: Any) -> float:
    """``given[p.name]`` (or the declared default) checked by ``p``, unless it is among ``checked``.

    Parameters
    ----------
    p : Parameter
        The declared parameter (or operating-point keyword).
    given : mapping
        The values given, by name (a missing one takes ``p.default``).
    checked : mapping or None
        The values checked where they entered (:func:`checked_parameters`,
        :func:`checked_operating_point`); with None every value is checked, and otherwise
        a default is taken as declared.
    **options
        Passed to :meth:`Parameter.check` (``error=``).
    """
    if p.name in given and is_checked(p.name, given[p.name]):
        return float(given[p.name])  # a component's value its own constructor checked (a tyre law's)
    if checked is not None:
        if p.name not in given:
            return float(p.default)  # declared by the model
        if p.name in checked and checked[p.name] == given[p.name]:
            return float(given[p.name])
    return p.check(given.get(p.name, p.default), **options)


#: Smallest wheel or flywheel radius (m) a model accepts: below 1 mm the time scale
#: ``sqrt(R / g)`` of the rolling motion (10 ms at 1 mm) falls below any usable step and the
#: inertias ``m R^2`` underflow against the other terms; no vehicle this toolkit models has one.
MIN_RADIUS = 1e-3
#: Why a radius has :data:`MIN_RADIUS` as its lower bound (for error messages).
RADIUS_REASON = "a radius below 1 mm makes the rolling time scale sqrt(R/g) shorter than any usable step"


@dataclass(frozen=True)
class Parameter:
    """A named scalar with its default, unit, bounds and description.

    Used for the physical parameters of a model (the paper's Table 1/2) and for the
    keywords of its operating points (speed, spin rates, ...).

    Parameters
    ----------
    name : str
        Identifier (also the keyword, the scenario key and the sweep axis name).
    default : float
        Default value (SI units), e.g. from the paper's parameter table.
    unit : str
        SI unit, e.g. ``"kg m^2"``; ``""`` for dimensionless values.
    description : str
        One line of text for tables and error messages.
    positive : bool
        Whether the value must be strictly positive (masses, lengths).
    lower, upper : float, optional
        Bounds (in addition to ``positive``); inclusive unless ``lower_open`` / ``upper_open``.
    lower_open, upper_open : bool
        Whether ``lower`` / ``upper`` itself is outside the range (an open end).
    reason : str
        Why the bounds are what they are (physics, not taste); quoted by the error a value
        outside them raises.
    """

    name: str
    default: float
    unit: str
    description: str
    positive: bool = True
    lower: float | None = None
    upper: float | None = None
    lower_open: bool = False
    upper_open: bool = False
    reason: str = ""

    def check(self, value: Any, *, error: type[ValueError] = InvalidParameterError) -> float:
        """``value`` as a float inside this parameter's range, else ``error`` naming it.

        Parameters
        ----------
        value : float-like
            The candidate value.
        error : exception type
            Raised on a bad value (``InvalidParameterError`` for model parameters,
            ``InvalidInputError`` for operating-point keywords).

        Returns
        -------
        float
        """
        unit = f" {self.unit}" if self.unit else ""
        if isinstance(value, bool):
            raise error(f"{self.name}={value!r} is not a number; give a value in{unit or ' SI units'}.")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise error(f"{self.name}={value!r} is not a number; give a value in{unit or ' SI units'}.") from None
        if not math.isfinite(v):
            raise error(f"{self.name}={v} is not finite; give a finite value ({self.description}).")
        if self.positive and v <= 0:
            raise error(f"{self.name}={v} must be positive ({self.description}); give a value > 0{unit}.")
        why = f": {self.reason}" if self.reason else ""
        if self.lower is not None and (v < self.lower or (self.lower_open and v == self.lower)):
            bound = f"above {self.lower:g}" if self.lower_open else f"at least {self.lower:g}"
            raise error(
                f"{self.name}={v:g} is below its lower bound {self.lower:g}{unit} ({self.description}{why}); "
                f"give a value {bound}{unit}."
            )
        if self.upper is not None and (v > self.upper or (self.upper_open and v == self.upper)):
            bound = f"below {self.upper:g}" if self.upper_open else f"at most {self.upper:g}"
            raise error(
                f"{self.name}={v:g} is above its upper bound {self.upper:g}{unit} ({self.description}{why}); "
                f"give a value {bound}{unit}."
            )
        return v

    def bounds_text(self) -> str:
        """Human-readable admissible range, e.g. ``"> 0"``, ``"[-1e+04, 1e+04]"``."""
        lo = f"{self.lower:g}" if self.lower is not None else ("0" if self.positive else "")
        hi = f"{self.upper:g}" if self.upper is not None else ""
        close = ")" if self.upper_open else "]"
        if self.positive and self.lower is None:
            return "> 0" if not hi else f"(0, {hi}{close}"
        if lo and hi:
            return f"{'(' if self.lower_open else '['}{lo}, {hi}{close}"
        if lo:
            return f"> {lo}" if self.lower_open else f">= {lo}"
        if hi:
            return f"< {hi}" if self.upper_open else f"<= {hi}"
        return "any finite value"


@dataclass(frozen=True)
class FallCondition:
    """When a run counts as fallen: ``|x_i| >= limit`` for one of ``states``.

    The compiled solvers check exactly this form inside their loops (as an event).
    ``function``, when given, is an additional Python predicate ``fell(x) -> bool``
    evaluated by the Python reference solvers only.

    Parameters
    ----------
    states : tuple of str
        State names whose magnitude is limited (e.g. the lean angles).
    limit : float
        Default limit (rad for angles); a run may override it (``fall_angle``).
    description : str
        Text used in run summaries ("|theta| or |gamma| reached 80 deg").
    function : callable, optional
        ``fell(x) -> bool`` for conditions not of the form above.
    """

    states: tuple[str, ...]
    limit: float
    description: str = ""
    function: Callable[[np.ndarray], bool] | None = None

    def indices(self, state_names: Sequence[str]) -> list[int]:
        """Positions of :attr:`states` in ``state_names`` (all must be present)."""
        missing = [s for s in self.states if s not in state_names]
        if missing:
            raise InvalidInputError(
                f"fall condition names {missing[0]!r}, which is not a state ({', '.join(state_names)})."
            )
        return [list(state_names).index(s) for s in self.states]

    def text(self, limit: float | None = None) -> str:
        """``"|theta| or |gamma| reached 80 deg"`` for the limit in force."""
        lim = self.limit if limit is None else limit
        names = " or ".join(f"|{s}|" for s in self.states)
        return f"{names} reached {math.degrees(lim):.4g} deg"


def coordinates(model_cls: type[Model]) -> tuple[str, ...]:
    """Names of the coordinates ``q`` of ``model_cls``, in the order of its kinematic equations (eq. 19)."""
    return tuple(q.name for q in model_cls.symbolic().q)


def coordinate_rate(model_cls: type[Model], name: str) -> Any:
    """The rate ``q_name'`` of coordinate ``name`` from the kinematic equations (eq. 19).

    A sympy expression in the model's plain state and parameter symbols, found by the
    coordinate's name among the model's coordinates ``q`` (the rows of ``q' = W(q) sigma``
    are in the order of ``q``), whatever the model's state layout.

    Parameters
    ----------
    model_cls : type of Model
    name : str
        A coordinate of the model (e.g. the unicycle's flywheel angle ``"alpha"``).

    Raises
    ------
    InvalidStateError
        ``name`` is not one of the model's coordinates (a pseudo-velocity, an appended
        state such as a slip speed, or an unknown name).
    """
    names = coordinates(model_cls)
    if name not in names:
        raise InvalidStateError(
            f"{name!r} is not a coordinate of {model_cls.__name__}; its coordinates are {', '.join(names)}."
        )
    return model_cls.symbolic().qdot[names.index(name)]
