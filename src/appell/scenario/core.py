"""The :class:`Scenario`: a whole file's sections, and the model, controller and run they make."""

from __future__ import annotations

import math
import weakref
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Any

from pydantic import (
    PrivateAttr,
    model_serializer,
    model_validator,
)

from appell._validate import CheckedValues, values_checked
from appell.models.base import Model
from appell.registry import controller_factory
from appell.scenario.checks import _check_sections, _select_model_class
from appell.scenario.estimation import EstimatorSection, SensorsSection, check_estimation, estimator_for
from appell.scenario.sections import (
    ControllerSection,
    Initial,
    Limits,
    ModelSection,
    MotorSection,
    OperatingPoint,
    OutputSection,
    SamplingSection,
    SolverSection,
    _SectionError,
    _Strict,
)

__all__ = ["Scenario", "tyre_summary"]


@dataclass(frozen=True)
class _Validated:
    """What the validation of one scenario object checked (its sections) and computed."""

    model_section: Any
    operating_point: Any
    initial: Any
    model_class: type
    params: dict[str, float]
    x0: Any
    solver: Any = None
    sampling: Any = None
    motors: Any = None


#: Per validated scenario object (by id, dropped with the object): the sections checked,
#: so the models made from them trust their values, and the initial state computed. Kept
#: outside the pydantic model: private attributes would enter its equality.
_VALIDATED: dict[int, _Validated] = {}


def _remember(sc: Scenario, done: _Validated) -> None:
    _VALIDATED[id(sc)] = done
    weakref.finalize(sc, _VALIDATED.pop, id(sc), None)


class Scenario(_Strict):
    """A complete simulation scenario."""

    model: ModelSection = ModelSection()
    operating_point: OperatingPoint = OperatingPoint()
    initial: Initial = Initial()
    controller: ControllerSection = ControllerSection()
    solver: SolverSection = SolverSection()
    limits: Limits = Limits()
    motors: dict[str, MotorSection] | None = None
    sampling: SamplingSection | None = None
    output: OutputSection = OutputSection()
    path: dict[str, Any] | None = None
    tyre: dict[str, Any] | None = None
    sensors: SensorsSection | None = None
    estimator: EstimatorSection | None = None
    description: str = ""

    #: Whether the run's step was chosen for ``[sampling] rate_hz`` (``[solver] dt`` not given).
    _step_chosen: bool = PrivateAttr(False)

    @model_validator(mode="wrap")
    @classmethod
    def _sampled_step(cls, data: Any, handler: Any) -> Any:
        """A sampled run without ``[solver] dt`` takes a step that divides the sample period."""
        if not isinstance(data, dict):  # a Scenario already (kept as it is, its step_chosen with it)
            return handler(data)
        chosen = False
        sampling, solver = data.get("sampling"), data.get("solver", {})
        rate = sampling.get("rate_hz") if isinstance(sampling, dict) else None
        # a bad rate is left to the section's own validation, which names the key
        if (
            isinstance(solver, dict)
            and "dt" not in solver
            and isinstance(rate, (int, float))
            and not isinstance(rate, bool)
            and math.isfinite(rate)
            and rate > 0
        ):
            from appell.control.sampled import step_for_rate

            data = {**data, "solver": {**solver, "dt": step_for_rate(float(rate))}}
            chosen = True
        out = handler(data)
        out._step_chosen = chosen
        return out

    @model_serializer(mode="wrap")
    def _leave_the_chosen_step_out(self, handler: Any) -> Any:
        """A dump re-validates to this scenario: a step chosen for the rate is chosen again (for its rate)."""
        data = handler(self)
        if self._step_chosen and isinstance(data, dict) and isinstance(data.get("solver"), dict):
            data["solver"] = {k: v for k, v in data["solver"].items() if k != "dt"}
        return data

    @property
    def step_chosen(self) -> bool:
        """Whether ``[solver] dt`` was chosen for the ``[sampling]`` rate (not given in the file)."""
        return bool(self._step_chosen)

    @model_validator(mode="after")
    def _check_against_model(self) -> Scenario:
        model, x0 = _check_sections(self)
        _remember(
            self,
            _Validated(
                self.model,
                self.operating_point,
                self.initial,
                type(model),
                dict(model.params),
                x0,
                self.solver,
                self.sampling,
                self.motors,
            ),
        )
        check_estimation(self, type(model))
        return self

    def estimator_for(self, model: Model) -> Any:
        """The estimator of ``[estimator]`` on the ``[sensors]`` for ``model`` (None without one).

        The sampled controller (``[sampling]``) hands what it makes of the readings to the law.
        """
        sampling = getattr(self, "sampling", None)
        rate = getattr(sampling, "rate_hz", None) if sampling is not None else None
        return estimator_for(self.estimator, self.sensors, model, rate)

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
        """The model with the ``[model]`` parameters (and what its contact's section gives).

        The parameter values were checked when the file was validated, so the model takes
        them as they are (validate once, at the boundary).
        """
        done = _VALIDATED.get(id(self))
        return self._make_model(checked=done is not None and done.model_section is self.model)

    def _make_model(self, checked: bool) -> Model:
        from appell.models.components import contact_of
        from appell.models.protocol import parameters_checked

        cls = self.model_class()
        contact = contact_of(cls)
        values = self.component_sections().get(contact.section) if contact.section is not None else None
        params = self.model.params()
        if not checked:
            return contact.make(cls, values, params)
        with parameters_checked(params):
            return contact.make(cls, values, params)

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
            x0 = self._checked_initial_state(model)
            if x0 is None:
                x0 = model.initial_state(**self.operating_point.values(), **initial)
        return model, x0, self.controller_for(model)

    def _checked_initial_state(self, model: Model) -> Any:
        """A copy of the initial state the validation computed, if it is ``model``'s (else None)."""
        done = _VALIDATED.get(id(self))
        if done is None or not (type(model) is done.model_class and model.params == done.params):
            return None  # not validated here, or another model: computed (and checked) again
        if done.operating_point is not self.operating_point or done.initial is not self.initial:
            return None
        return done.x0.copy()

    def controller_for(self, model: Model) -> Any:
        """The controller of the ``[controller]`` section for ``model`` (None for ``"none"``).

        With actuator limits in ``[limits]`` the PD and default laws are wrapped in
        :class:`appell.control.limits.Saturated`; the path follower applies them itself.
        With a ``[motors]`` section the law is wrapped last in
        :class:`appell.actuators.Actuated` (the motors deliver what it commands).
        With a ``[tyre]`` section the path follower is designed on the no-slip model and
        applied to the shared states (:class:`~appell.control.no_slip_design.NoSlipDesign`);
        the PD law reads the states of eq. 54 by name, which the tyre model keeps.
        """
        design = self.design_model(model) if self.controller.type == "path" else model
        law = self._controller_for(design)
        if design is not model and law is not None:
            from appell.control.no_slip_design import NoSlipDesign

            law = NoSlipDesign(law, tuple(design.state_names))
        law = self._sampled(model, law)
        if self.motors and law is not None:  # outermost: the motors deliver what the loop commands
            from appell.actuators import Actuated

            law = Actuated(law, self.motor_models()).bind(model)
        return law

    def _sampled(self, model: Model, law: Any) -> Any:
        """The law wrapped in :class:`~appell.control.sampled.Sampled` when ``[sampling]`` is given."""
        if self.sampling is None or law is None or self.controller.type == "nmpc":
            return law  # the NMPC samples itself at [sampling] rate_hz (it has no compiled kernel)
        from appell.control.sampled import Sampled

        s = self.sampling
        with values_checked(**self.checked_values()):  # checked by the section
            return Sampled(law, s.rate_hz, s.delay_samples, self.estimator_for(model)).bind(model)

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
        if kind == "nmpc":
            from appell.control.nmpc import NMPC

            c = self.controller
            nmpc_options: dict[str, Any] = {
                k: v
                for k, v in (
                    ("horizon_s", c.horizon_s),
                    ("intervals", c.intervals),
                    ("rate_hz", c.rate_hz),
                    ("mode", c.mode),
                )
                if v is not None
            }
            sampling = getattr(self, "sampling", None)  # [sampling] rate_hz, where the scenario has one
            if sampling is not None:
                nmpc_options["rate_hz"] = sampling.rate_hz
            # the [limits] torques and flywheel speeds are the problem's constraints (no clipping wrapper)
            bounds = {"torque": self.limits.torque_Nm, "flywheel_rate": self.limits.flywheel_rate}
            if c.plan is not None:  # track the plan (its own start and end) instead of straight running
                return NMPC(model, limits=bounds, reference=_load_plan(c.plan, model), **nmpc_options)
            return NMPC(model, limits=bounds, reference=self.operating_point.values(), **nmpc_options)
        if kind == "none":
            return None
        if kind == "default":
            law = model.default_controller()
        else:  # "pd" or another registered controller: its factory(model, gains)
            gains = self.controller.gains  # checked by the section: handed on as checked
            law = controller_factory(kind)(model, None if gains is None else CheckedValues(gains))
        if self.limits.has_actuator_limits():
            from appell.control.limits import Saturated

            return Saturated(law, **limits).bind(model)
        return law

    def motor_models(self) -> dict[str, Any]:
        """The ``[motors]`` section as :class:`appell.actuators.DCMotor` objects by input (empty without one)."""
        from appell.actuators import DCMotor

        done = _VALIDATED.get(id(self))
        trusted = done is not None and done.motors is self.motors  # checked by the sections: trusted
        out: dict[str, Any] = {}
        for name, table in (self.motors or {}).items():
            values = {key: getattr(table, key) for key in type(table).model_fields}
            with values_checked(**values) if trusted else nullcontext():
                out[name] = DCMotor(**values)
        return out

    def checked_values(self) -> dict[str, Any]:
        """The run's values this scenario's validation checked, for :func:`appell._validate.values_checked`.

        ``[solver]`` ``dt``, ``t_final``, ``rtol``, ``atol`` and ``[sampling]`` ``rate_hz``,
        ``delay_samples`` (with the step's fit to the sample period): checked when the file
        was validated (validate once, at the boundary), so ``simulate`` and ``Sampled`` run
        inside ``values_checked(**sc.checked_values())`` take them as they are. A section this
        scenario did not validate (a ``model_copy`` update) is left out: checked as a Python
        call is.
        """
        done = _VALIDATED.get(id(self))
        out: dict[str, Any] = {}
        if done is None:
            return out
        if done.solver is self.solver:
            s = self.solver
            out.update(dt=s.dt, t_final=s.t_final, rtol=s.rtol, atol=s.atol)
        if self.sampling is not None and done.sampling is self.sampling and done.solver is self.solver:
            out.update(rate_hz=self.sampling.rate_hz, delay_samples=self.sampling.delay_samples)
        return out

    def run(self) -> Any:
        """Simulate the scenario and return the :class:`~appell.simulate.Solution`."""
        from appell.simulate import simulate

        model, x0, controller = self.build()
        s = self.solver
        extra: dict[str, Any] = {}
        fall = self.fall_angle()
        if fall is not None:
            extra["fall_angle"] = fall
        with values_checked(**self.checked_values()):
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
        if self.sampling is not None:
            sol.meta["sampling"] = {"rate_hz": self.sampling.rate_hz, "delay_samples": self.sampling.delay_samples}
        if self.estimator is not None and len(sol.t) and "ekf_nis" in sol.meta.get("derived", {}):
            from appell.estimation import estimator_summary

            channels = len(self.estimator_for(model).log_names(model)) - 1  # the readings, not the NIS
            sol.meta["estimator"] = estimator_summary(model, sol, channels)
        self._report(model, controller, sol)
        return sol

    def summary(self, sol: Any) -> dict[str, Any]:
        """The run summary: :meth:`Solution.summary` plus what this scenario measured.

        Adds ``actuators`` (saturation fractions, peak flywheel speeds), ``motors`` (with a
        ``[motors]`` section: when and which motor saturated,
        :func:`appell.actuators.motor_report`), ``path_metrics`` (a path run), ``sampling`` (a
        sampled law: rate and delay), ``estimator`` (with an ``[estimator]``: RMS estimate errors
        and the NIS consistency, :func:`appell.estimation.estimator_summary`) and ``tyre`` (a run
        with a ``[tyre]`` section: peak friction use, ``slipped``, ``slip_onset_time`` (None
        without slip), ``slip_fraction``, ``min_normal_force``; see :func:`tyre_summary`) where
        :meth:`run` recorded them.
        """
        from appell.models.components import COMPONENT_SECTIONS

        out: dict[str, Any] = dict(sol.summary())
        for key in ("actuators", "motors", "path_metrics", "sampling", "estimator", *COMPONENT_SECTIONS):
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


def _load_plan(path: str, model: Model) -> Any:
    """The :class:`~appell.optimal.Plan` of ``[controller] plan``, checked against ``model`` (one-line errors)."""
    from appell.control.nmpc_reference import check_plan_fits
    from appell.errors import AppellError, ScenarioError
    from appell.optimal.plan import Plan
    from appell.simulate.solution import Solution

    try:
        plan = Plan.from_solution(Solution.load(path))
        check_plan_fits(model, plan)
    except (AppellError, OSError, ValueError, KeyError) as exc:
        raise ScenarioError(f"controller.plan: {path}: {str(exc).rstrip('.')}") from None
    return plan
