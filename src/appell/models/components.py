"""Components a model declares: its contact (no-slip or a tyre law) and its motors (issue #23, item 3).

A model lists its components in :attr:`appell.models.base.Model.components`, a tuple of
typed objects. The generic layers (scenario files, sweeps, studies, the CLI) ask a model for
them (:func:`components_of`, :func:`contact_of`, :func:`motors_of`) and use what each one
contributes — never probe a model for attribute names:

* its scenario section (:attr:`Component.section`, e.g. ``[tyre]``) and the numeric keys of
  that section a sweep may set (:meth:`Component.section_fields`);
* its run-summary entry (:meth:`Component.summary`, stored under the section's name) and
  its per-run study columns (:attr:`Component.columns`, :meth:`Component.row`).

A :class:`Contact` also says which model class a scenario's section selects
(:meth:`Contact.select`), how that model is built from the section (:meth:`Contact.make`) and
which model controllers are designed on (:meth:`Contact.design_model`).

Examples
--------
>>> from appell.models.components import contact_of, motors_of
>>> from appell.models.unicycle import Unicycle
>>> contact_of(Unicycle).section, dict(motors_of(Unicycle).flywheels)
('tyre', {'M_b': 'alpha', 'M_s': 'beta'})
>>> from appell.models.tyre_unicycle import MagicFormulaTyreUnicycle
>>> contact_of(MagicFormulaTyreUnicycle).law_class.__name__
'MagicFormulaTyre'
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

from appell.models.parts.contact import (
    LAG_STATE_NAMES,
    ContactTerms,
    WheelGround,
    close_tyre_derivation,
    factored_residual,
    no_slip_terms,
    tyre_contact_source,
    tyre_extras,
    tyre_terms,
)

if TYPE_CHECKING:
    from appell.models.base import Model
    from appell.models.parts.derivation import SymbolicResult
    from appell.models.tyre import TyreLaw

__all__ = [
    "COMPONENT_SECTIONS",
    "FLAG_COLUMNS",
    "TYRE_METRICS",
    "Component",
    "ComponentSectionError",
    "Contact",
    "Motors",
    "NoSlip",
    "SensorMounts",
    "TyreContact",
    "components_of",
    "contact_of",
    "motors_of",
    "sensor_mounts_of",
]

#: Per-run columns of a tyre contact (:meth:`TyreContact.row`, the friction report of
#: :meth:`TyreContact.summary`): peak ``sqrt(F_x^2 + F_y^2) / (mu N)``, whether and when it
#: reached the slip threshold, the share of the run spent there, the smallest normal force (N),
#: the largest slips (-, rad).
TYRE_METRICS = (
    "max_friction_use",
    "slipped",
    "slip_onset_time",
    "slip_fraction",
    "min_normal_force",
    "max_abs_slip_ratio",
    "max_abs_slip_angle",
)


class ComponentSectionError(ValueError):
    """A problem with one key of a component's scenario section (its location is ``loc``).

    The scenario layer turns it into its own one-line section error.
    """

    def __init__(self, loc: str, msg: str) -> None:
        """The error, at ``loc``, with its message.

        Parameters
        ----------
        loc : str
            The scenario key at fault (``tyre.mu``).
        msg : str
            Why it is wrong and how to fix it.
        """
        super().__init__(f"{loc}: {msg}")
        self.loc = loc
        self.msg = msg


@runtime_checkable
class Component(Protocol):
    """What a declared component contributes to the generic layers."""

    @property
    def section(self) -> str | None:
        """The scenario section this component reads (``"tyre"``), or None."""

    @property
    def columns(self) -> tuple[str, ...]:
        """Per-run study columns this component adds to a simulate sweep (none by default)."""

    def section_fields(self) -> tuple[str, ...]:
        """The numeric keys of :attr:`section` on this model class (the sweep axes it opens)."""

    def summary(self, model: Model, sol: Any, threshold: float | None = None) -> dict[str, Any] | None:
        """The run-summary entry of a run (JSON-ready), or None when it reports nothing.

        Parameters
        ----------
        model : Model
            The run's model.
        sol : Solution
            The run (its ``t``, ``x``, ``u``).
        threshold : float, optional
            Friction use at or above which the contact slides (the model's default).
        """

    def row(self, model: Model, t: Any, x: Any, u: Any) -> dict[str, Any]:
        """The study columns (:attr:`columns`) of one run from its samples.

        Parameters
        ----------
        model : Model
            The run's model.
        t : ndarray, shape (K,)
            Saved times (s).
        x : ndarray, shape (K, n)
            States.
        u : ndarray, shape (K, m)
            Inputs (N m).
        """

    def summary_line(self, entry: Mapping[str, Any] | None) -> str | None:
        """The line ``appell simulate`` prints for the :meth:`summary` entry (rich markup), or None."""


class _NoReport:
    """The defaults of a component that adds no run-summary entry, line or study column."""

    def summary(self, model: Model, sol: Any, threshold: float | None = None) -> dict[str, Any] | None:
        """No run-summary entry by default.

        Parameters
        ----------
        model : Model
            The run's model.
        sol : Solution
            The run (its ``t``, ``x``, ``u``).
        threshold : float, optional
            Friction use at or above which the contact slides (the model's default).
        """
        return None

    def row(self, model: Model, t: Any, x: Any, u: Any) -> dict[str, Any]:
        """No study columns by default.

        Parameters
        ----------
        model : Model
            The run's model.
        t : ndarray, shape (K,)
            Saved times (s).
        x : ndarray, shape (K, n)
            States.
        u : ndarray, shape (K, m)
            Inputs (N m).
        """
        return {}

    def summary_line(self, entry: Mapping[str, Any] | None) -> str | None:
        """The line ``appell simulate`` prints for the :meth:`summary` entry (rich markup), or None."""
        return None


class Contact(_NoReport):
    """Base of the contact components: how the wheel meets the ground.

    A model has exactly one (:func:`contact_of`; :class:`NoSlip` when it declares none).
    """

    #: the scenario section a contact reads, when it reads one
    section: str | None = None
    columns: tuple[str, ...] = ()
    #: whether the contact can slide (then :meth:`slip_flags` answers)
    can_slide: bool = False
    #: functions the contact adds to the model's generated code (compiled with it, array code)
    generated: tuple[str, ...] = ()

    def section_fields(self) -> tuple[str, ...]:
        """The numeric keys of the contact's section on this model class."""
        return ()

    # ------------------------------------------------ what the contact gives the derivation
    def terms(self, wheel: WheelGround) -> ContactTerms:
        """The constraints, slip speeds and loads this contact adds to the model's method.

        The model builds its :class:`~appell.mechanics.AppellMethod` with them from its
        mechanics' wheel-ground interface; by default the interface's no-slip constraints.

        Parameters
        ----------
        wheel : WheelGround
            The wheel-ground interface of the model's mechanics.
        """
        return no_slip_terms(wheel)

    def added_states(self) -> tuple[str, ...]:
        """States the contact appends after the method's state (e.g. a tyre's lags); none by default."""
        return ()

    def derivation_extras(self, method: Any, to_plain: Any) -> dict[str, Any]:
        """Symbolic extras the contact stores with the derivation (none by default).

        Parameters
        ----------
        method : AppellMethod
            The derived method, its :class:`ContactTerms` as ``method.contact_terms``.
        to_plain : callable
            Dynamicsymbols to the model's plain symbols.
        """
        return {}

    def close_derivation(self, model_cls: type[Model], sym: SymbolicResult) -> None:
        """The contact's last step of the derivation, in place (nothing by default).

        Parameters
        ----------
        model_cls : type[Model]
            The model derived.
        sym : SymbolicResult
            Its derivation in plain symbols.
        """

    def residual(self, sym: SymbolicResult, sdot: Any) -> Any:
        """``F - M sigma'`` for the Jacobians in a form of the contact's, or None (the model's).

        Parameters
        ----------
        sym : SymbolicResult
            The closed derivation.
        sdot : Matrix
            The ``sigma'`` symbols.
        """
        return None

    def generate(self, sym: SymbolicResult) -> dict[str, str]:
        """Sources of the :attr:`generated` functions, by name.

        Parameters
        ----------
        sym : SymbolicResult
            The closed derivation.
        """
        return {}

    def source_files(self) -> list[Path]:
        """The files whose contents shape what the contact contributes (the derivation's cache key).

        The default hooks change nothing but the no-slip constraints of
        :mod:`appell.models.parts.contact`; a contact that contributes more adds its files.
        """
        return [Path(__file__).resolve().parent / "parts" / "contact.py"]

    def section_default(self, key: str) -> float:
        """The value a sweep axis on ``<section>.<key>`` starts from when the base leaves it unset."""
        raise KeyError(key)

    def select(self, owner: type[Model], values: Mapping[str, Any], model_values: Mapping[str, Any]) -> type[Model]:
        """The model class a scenario of ``owner`` with this contact's section ``values`` runs.

        Raises
        ------
        ComponentSectionError
            The section does not apply to ``owner`` or holds a bad value.

        Parameters
        ----------
        owner : type[Model]
            The model class the scenario names.
        values : mapping
            The component's scenario section (``None``: none given).
        model_values : mapping
            The scenario's ``[model]`` table.
        """
        raise ComponentSectionError(
            str(self.section),
            f"{owner.name} has no {self.section}-contact variant (its contact is {type(self).__name__})",
        )

    def parse(self, values: Mapping[str, Any]) -> Any:
        """The object the section ``values`` describe (a tyre law), passed to :meth:`make`."""
        return None

    def make(self, cls: type[Model], values: Mapping[str, Any] | None, params: Mapping[str, float]) -> Model:
        """The model of class ``cls`` with ``params`` (and what the section ``values`` give).

        Parameters
        ----------
        cls : type[Model]
            The model class to make.
        values : mapping
            The component's scenario section (``None``: none given).
        params : mapping
            Parameter values (SI units).
        """
        return cls(**params)

    def design_model(self, model: Model) -> Model:
        """The model controllers are designed on (the model itself by default)."""
        return model

    def slip_flags(self, model: Model, x: Any, u: Any) -> Any:
        """Whether the contact slides at each state (K,), or None for a contact that cannot slide.

        Parameters
        ----------
        model : Model
            The run's model.
        x : ndarray, shape (K, n)
            States.
        u : ndarray, shape (K, m)
            Inputs (N m).
        """
        return None


@dataclass(frozen=True)
class NoSlip(Contact):
    """Rolling without slipping: the model's own constraints (the default contact).

    Parameters
    ----------
    tyre_models : callable, optional
        ``law -> model class``: the tyre-contact variants a ``[tyre]`` section switches this
        model to (e.g. :func:`appell.models.tyre_unicycle.tyre_model_class` for the
        unicycle). None: the model has none, and a ``[tyre]`` section is refused.
    """

    tyre_models: Callable[[TyreLaw], type[Model]] | None = None

    @property
    def section(self) -> str | None:  # type: ignore[override]
        """``"tyre"`` when the model has tyre-contact variants, else None."""
        return TyreContact.section if self.tyre_models is not None else None

    def select(self, owner: type[Model], values: Mapping[str, Any], model_values: Mapping[str, Any]) -> type[Model]:
        """The tyre-contact variant for the law of the ``[tyre]`` section."""
        if self.tyre_models is None:
            raise ComponentSectionError(
                TyreContact.section,
                f"{owner.name} has no tyre-contact variant (its contact is NoSlip without tyre models); "
                'a [tyre] section needs a model that has one, such as name = "unicycle"',
            )
        law = _parse_law(values)
        variant = _variant_for(self.tyre_models, law)
        _check_no_law_fields(law, model_values)
        return variant


@dataclass(frozen=True)
class TyreContact(Contact):
    """A slipping tyre contact whose forces come from a tyre law (:mod:`appell.models.tyre`).

    Parameters
    ----------
    law_class : type of TyreLaw
        The law family the model is derived for (:class:`~appell.models.tyre.LinearTyre`,
        :class:`~appell.models.tyre.MagicFormulaTyre`); the law's values are run-time
        parameters of the generated code.
    lagged : bool
        Whether the slips reach the law through relaxation-length lags (2 more states).
    tyre_models : callable
        ``law -> model class``: the variant derived for a law (one per family and lag).
    """

    section: ClassVar[str] = "tyre"  # type: ignore[misc]
    columns: ClassVar[tuple[str, ...]] = TYRE_METRICS  # type: ignore[misc]
    can_slide: ClassVar[bool] = True  # type: ignore[misc]
    generated: ClassVar[tuple[str, ...]] = ("contact",)  # type: ignore[misc]
    law_class: type[TyreLaw]
    lagged: bool = False
    tyre_models: Callable[[TyreLaw], type[Model]] | None = field(default=None, compare=False)

    # ------------------------------------------------ the derivation (appell.models.parts.contact)
    def terms(self, wheel: WheelGround) -> ContactTerms:
        """Slip velocities ``v_sx, v_sy`` of the contact point instead of eqs. 10-11, and the tyre loads."""
        return tyre_terms(wheel)

    def added_states(self) -> tuple[str, ...]:
        """The lagged slips ``kappa_lag, s_y_lag`` of a law with relaxation length."""
        return LAG_STATE_NAMES if self.lagged else ()

    def derivation_extras(self, method: Any, to_plain: Any) -> dict[str, Any]:
        """The normal force's momentum balance, the contact centre's speed, the rolling rate."""
        return tyre_extras(method, method.contact_terms.wheel, to_plain)

    def close_derivation(self, model_cls: type[Model], sym: SymbolicResult) -> None:
        """The law inserted (its values parameters), the lag states added, N eliminated."""
        close_tyre_derivation(sym, self.law_class, self.lagged, [p.name for p in model_cls.parameters])

    def residual(self, sym: SymbolicResult, sdot: Any) -> Any:
        """The factored ``F0 - M0 s + pi N(s)`` (shorter to differentiate)."""
        return factored_residual(sym, sdot)

    def generate(self, sym: SymbolicResult) -> dict[str, str]:
        """``contact(x, u, s, p)``: normal force, tyre forces, slips, powers at ``sigma' = s``."""
        return {"contact": tyre_contact_source(sym)}

    def source_files(self) -> list[Path]:
        """The component's own module, its steps' and the tyre laws' module."""
        here = Path(__file__).resolve().parent
        return [*super().source_files(), here / "components.py", here / "tyre.py"]

    def section_fields(self) -> tuple[str, ...]:
        """The fields of the law (``[tyre]`` keys besides ``law``)."""
        return tuple(self.law_class.field_names())

    def section_default(self, key: str) -> float:
        """The law's own default (its stiffnesses scale with the nominal load)."""
        return float(getattr(self.law_class(), key))

    def select(self, owner: type[Model], values: Mapping[str, Any], model_values: Mapping[str, Any]) -> type[Model]:
        """``owner`` itself, when it is the variant derived for the section's law."""
        if self.tyre_models is None:  # pragma: no cover - every shipped tyre model names its family
            return owner
        law = self.parse(values)
        variant = _variant_for(self.tyre_models, law)
        if owner is not variant:
            raise ComponentSectionError(
                "model.name",
                f"{owner.name} is derived for {self.law_class.__name__}"
                f"{' with lag states' if self.lagged else ''}, but [tyre] gives law = {type(law).law!r} with "
                f'relaxation_length = {law.relaxation_length:g}; use {variant.name!r} or name = "unicycle"',
            )
        _check_no_law_fields(law, model_values)
        return variant

    def parse(self, values: Mapping[str, Any]) -> TyreLaw:
        """The :class:`~appell.models.tyre.TyreLaw` of a ``[tyre]`` section."""
        return _parse_law(values)

    def make(self, cls: type[Model], values: Mapping[str, Any] | None, params: Mapping[str, float]) -> Model:
        """``cls(tyre=law, **params)`` (the law's defaults without a section)."""
        if values is None:
            return cls(**params)
        return cls(tyre=self.parse(values), **params)  # type: ignore[call-arg, arg-type]

    def design_model(self, model: Model) -> Model:
        """The no-slip model with the same Table 2 parameters (``model.no_slip_model()``)."""
        return model.no_slip_model()  # type: ignore[attr-defined, no-any-return]

    def summary(self, model: Model, sol: Any, threshold: float | None = None) -> dict[str, Any]:
        """The friction report of a tyre run, JSON-ready (``slip_onset_time`` None when it never slides)."""
        from appell.models.tyre_unicycle import SLIP_THRESHOLD

        rep = model.friction_report(  # type: ignore[attr-defined]
            sol.t, sol.x, sol.u, threshold=SLIP_THRESHOLD if threshold is None else threshold
        )
        onset = rep["slip_onset_time"]
        out: dict[str, Any] = {"law": type(model.tyre).law, "mu": float(model.params["mu"])}  # type: ignore[attr-defined]
        out.update({k: float(v) for k, v in rep.items() if k != "slip_onset_time"})
        out["slip_onset_time"] = None if math.isnan(onset) else float(onset)
        out["slipped"] = not math.isnan(onset)
        return out

    def row(self, model: Model, t: Any, x: Any, u: Any) -> dict[str, Any]:
        """:data:`TYRE_METRICS` of one run: :meth:`summary` with ``slip_onset_time`` NaN without slip."""
        from types import SimpleNamespace

        rep = self.summary(model, SimpleNamespace(t=t, x=x, u=u))
        onset = rep["slip_onset_time"]
        row: dict[str, Any] = {c: rep[c] for c in TYRE_METRICS}
        row["slip_onset_time"] = math.nan if onset is None else float(onset)
        return row

    def summary_line(self, entry: Mapping[str, Any] | None) -> str | None:
        """Friction use of a tyre run (issue #14): peak, slip onset, time sliding, smallest normal force."""
        if not entry:
            return None
        onset = entry["slip_onset_time"]
        slip = (
            f"[red]slips[/red]: first at t = {onset:.3f} s, {100 * entry['slip_fraction']:.1f} % of the time"
            if onset is not None
            else "[green]no slip[/green]"
        )
        return (
            f"tyre ({entry['law']}, mu = {entry['mu']:g}): peak friction use {entry['max_friction_use']:.3f} "
            f"(sqrt(F_x^2 + F_y^2) / (mu N); sliding at >= {entry['threshold']:g}); {slip}; "
            f"min normal force {entry['min_normal_force']:.4g} N"
        )

    def slip_flags(self, model: Model, x: Any, u: Any) -> Any:
        """``model.slip_flags(x, u)``: friction use at or above the slip threshold (the viewer's red trace)."""
        return model.slip_flags(x, u)  # type: ignore[attr-defined]


@dataclass(frozen=True)
class Motors(_NoReport):
    """The motors of a model: its inputs, and the flywheel coordinate each one drives.

    Parameters
    ----------
    inputs : tuple of str
        The model's input names (motor torques).
    flywheels : mapping
        Input name -> coordinate of the flywheel it drives (``motor_coordinates``; its rate
        is limited by ``[limits] flywheel_rate`` and reported as ``peak_<coordinate>_dot``).
    relative_rates : mapping
        Input name -> ``(driven, reference)`` coordinates (``motor_relative_rates``) of a motor
        that drives no flywheel:
        its shaft turns at ``driven' - reference'`` (eq. 19), e.g. a wheel motor between the
        wheel and the body whose pitch is measured from the same axis. A DC motor model
        (:class:`appell.actuators.DCMotor`) takes its back-EMF speed from here or from
        ``flywheels``.
    """

    inputs: tuple[str, ...] = ()
    flywheels: Mapping[str, str] = field(default_factory=dict)
    relative_rates: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    section: ClassVar[None] = None
    columns: ClassVar[tuple[str, ...]] = ()

    def section_fields(self) -> tuple[str, ...]:
        """None: the motor limits live in ``[limits]``."""
        return ()

    def shaft_coordinates(self, name: str) -> tuple[str, str | None] | None:
        """``(driven, reference or None)``: the coordinates whose rates give input ``name``'s shaft speed.

        A flywheel motor turns at its flywheel coordinate's rate (relative to the body by
        construction, eq. 19); a motor declared in :attr:`relative_rates` at the difference
        of two rates; None for an input the model declares neither for.
        """
        if name in self.flywheels:
            return self.flywheels[name], None
        if name in self.relative_rates:
            driven, reference = self.relative_rates[name]
            return driven, reference
        return None


@dataclass(frozen=True)
class SensorMounts(_NoReport):
    """Where sensors can sit on a model (issue #24): the bodies an IMU mounts on, the encoders.

    Parameters
    ----------
    bodies : tuple of str
        Names of the rigid bodies of the model's mechanics (``RigidBody.name`` in
        :meth:`~appell.models.base.Model.build`) that can carry an IMU; the first is the main
        body (the default IMU's).
    encoders : mapping
        Encoder name -> the angle it reads, an expression in the model's state names (a
        motor's encoder reads its rotor relative to the body that carries the motor, e.g.
        ``"phi - gamma"`` for the unicycle's wheel).
    gravity : tuple
        ``(parameter name, (x, y, z))``: the gravitational acceleration's magnitude (a model
        parameter) and its direction in the inertial frame (the accelerometer reads the
        mount point's acceleration minus gravity).
    """

    bodies: tuple[str, ...] = ()
    encoders: Mapping[str, str] = field(default_factory=dict)
    gravity: tuple[str, tuple[float, float, float]] = ("g", (0.0, 0.0, -1.0))
    section: ClassVar[None] = None
    columns: ClassVar[tuple[str, ...]] = ()

    def section_fields(self) -> tuple[str, ...]:
        """None: the sensors' values live in ``[sensors]``, read by :mod:`appell.sensors`."""
        return ()


#: The scenario sections that belong to components (each a ``[section]`` table of a scenario file).
COMPONENT_SECTIONS: tuple[str, ...] = (TyreContact.section,)
#: Boolean study columns among the components' columns (an empty row is False, not NaN).
FLAG_COLUMNS: frozenset[str] = frozenset({"slipped"})


def components_of(model: Model | type[Model]) -> tuple[Any, ...]:
    """The components ``model`` (an instance or a class) declares, its contact and motors first.

    The contact defaults to :class:`NoSlip` and the motors to the model's inputs with its
    ``motor_coordinates`` and ``motor_relative_rates``, so every model has both; its
    :class:`SensorMounts` (third) default to the model's ``sensor_bodies`` and
    ``encoder_angles`` (none: no sensors).
    """
    declared = tuple(getattr(model, "components", ()))
    contact = next((c for c in declared if isinstance(c, Contact)), None)
    motors = next((c for c in declared if isinstance(c, Motors)), None)
    mounts = next((c for c in declared if isinstance(c, SensorMounts)), None)
    rest = tuple(c for c in declared if c is not contact and c is not motors and c is not mounts)
    if contact is None:
        contact = NoSlip()
    if motors is None:
        motors = Motors(
            tuple(model.input_names),
            dict(getattr(model, "motor_coordinates", {}) or {}),
            dict(getattr(model, "motor_relative_rates", {}) or {}),
        )
    if mounts is None:
        mounts = SensorMounts(
            tuple(getattr(model, "sensor_bodies", ()) or ()),
            dict(getattr(model, "encoder_angles", {}) or {}),
            tuple(getattr(model, "gravity_direction", ("g", (0.0, 0.0, -1.0)))),  # type: ignore[arg-type]
        )
    return (contact, motors, mounts, *rest)


def contact_of(model: Model | type[Model]) -> Contact:
    """The contact ``model`` declares (:class:`NoSlip` when it declares none)."""
    contact = components_of(model)[0]
    assert isinstance(contact, Contact)
    return contact


def motors_of(model: Model | type[Model]) -> Motors:
    """The motors ``model`` declares (its inputs and flywheel coordinates)."""
    motors = components_of(model)[1]
    assert isinstance(motors, Motors)
    return motors


def sensor_mounts_of(model: Model | type[Model]) -> SensorMounts:
    """Where sensors can sit on ``model`` (:class:`SensorMounts`; no bodies: no sensors)."""
    mounts = components_of(model)[2]
    assert isinstance(mounts, SensorMounts)
    return mounts


#: The laws of the ``[tyre]`` sections parsed so far, by content (the values with their types):
#: a law is checked once where its section enters, and a scenario asks for it many times (its
#: model class, its checks, the run's model). Laws are frozen, so one is shared safely.
_parsed_laws: dict[tuple[Any, ...], TyreLaw] = {}


def _parse_law(values: Mapping[str, Any]) -> TyreLaw:
    from appell.errors import ScenarioError
    from appell.models.tyre import tyre_from_dict

    try:
        key: tuple[Any, ...] | None = tuple(sorted((k, type(v).__name__, v) for k, v in values.items()))
        known = _parsed_laws.get(key)  # type: ignore[arg-type]
    except TypeError:  # unhashable or unsortable values: parsed (and refused) as they are
        key = known = None
    if known is not None:
        return known
    try:
        law = tyre_from_dict(dict(values))
    except ScenarioError as exc:
        bad = getattr(exc, "key", None)
        raise ComponentSectionError(
            f"tyre.{bad}" if bad else "tyre", str(exc).removeprefix("[tyre] ").rstrip(".")
        ) from None
    if key is not None:
        if len(_parsed_laws) >= 256:
            _parsed_laws.clear()
        _parsed_laws[key] = law
    return law


def _variant_for(tyre_models: Callable[[TyreLaw], type[Model]], law: TyreLaw) -> type[Model]:
    from appell.errors import InvalidParameterError

    try:
        return tyre_models(law)
    except InvalidParameterError as exc:  # pragma: no cover - tyre_from_dict builds supported laws only
        raise ComponentSectionError("tyre", str(exc).rstrip(".")) from None


def _check_no_law_fields(law: TyreLaw, model_values: Mapping[str, Any]) -> None:
    fields = set(law.field_names())
    for key in model_values:
        if key in fields:
            raise ComponentSectionError(f"model.{key}", f"{key} is a tyre field; give it in the [tyre] section")
