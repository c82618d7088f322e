"""The checks across sections: a scenario's values against its model and against each other."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from appell._validate import check_memory
from appell.errors import InvalidInputError
from appell.models.base import Model
from appell.scenario.sections import FIXED_STEP_METHODS, _SectionError

if TYPE_CHECKING:
    from appell.scenario.core import Scenario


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
    from appell.models.registry import model_class

    try:
        return model_class(name)
    except InvalidInputError as exc:
        raise _SectionError("model.name", str(exc).rstrip(".")) from None


def _check_sections(sc: Scenario) -> tuple[Model, Any]:
    """Validate the model-declared sections against the model's protocol.

    Returns the model the checks used (shared, never handed out) and the initial state
    they computed on it (what :meth:`Scenario.build` starts from).
    """
    from appell.errors import InvalidParameterError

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
    if sc.motors is not None:  # the motors' inputs before the controller that drives them
        _check_motors(sc, cls)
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
    # the model's own checks of the initial state (e.g. the singularity of eq. 18); the
    # operating-point keywords were checked above. The state is kept for build().
    from appell.models.protocol import operating_point_checked

    try:
        model = _checking_model(sc)
        with operating_point_checked(sc.operating_point.values()):
            x0 = model.initial_state(**sc.operating_point.values(), **sc.initial.all_radians(cls.state_names))
    except (InvalidInputError, InvalidParameterError) as exc:
        raise _SectionError("initial", str(exc).rstrip(".")) from None
    return model, x0


def _check_motors(sc: Scenario, cls: type[Model]) -> None:
    """Each ``[motors.<input>]`` names an input whose shaft speed the model declares (its Motors component)."""
    from appell.actuators.motors import _shaft_coordinates

    if not sc.motors:
        raise _SectionError(
            "motors",
            f"an empty [motors] section puts a motor on no input; add a [motors.<input>] table (inputs of "
            f"{cls.name}: {', '.join(cls.input_names)}) or remove the section",
        )
    for name in sc.motors:
        if name not in cls.input_names:
            raise _SectionError(
                f"motors.{name}", f"{cls.name} has inputs {', '.join(cls.input_names)}; name one of them"
            )
        try:
            _shaft_coordinates(cls, name)
        except InvalidInputError as exc:
            raise _SectionError(f"motors.{name}", str(exc).rstrip(".")) from None


#: The ``[controller]`` keys of the path follower (``type = "path"``).
_PATH_CONTROLLER_KEYS = ("preview", "speed_gain", "input_weight", "hold_input")
#: The ``[controller]`` keys of the NMPC (``type = "nmpc"``).
_NMPC_CONTROLLER_KEYS = ("horizon_s", "intervals", "rate_hz", "mode", "plan")


def _check_nmpc(sc: Scenario) -> None:
    """The NMPC's own keys and what it needs of the other sections."""
    kind = sc.controller.type
    if kind != "nmpc":
        for key in _NMPC_CONTROLLER_KEYS:
            if getattr(sc.controller, key) is not None:
                raise _SectionError(
                    f"controller.{key}",
                    f'{key} is an option of the NMPC (type = "nmpc"); type = {kind!r} ignores it: remove it, '
                    'or set type = "nmpc"',
                )
        return
    if sc.solver.method not in FIXED_STEP_METHODS:
        raise _SectionError(
            "solver.method",
            f"the NMPC holds its input between samples, which needs a fixed-step solver; got {sc.solver.method!r}, "
            f"use one of {', '.join(FIXED_STEP_METHODS)}",
        )
    # a [sampling] section (where the scenario has one) gives the NMPC its rate; it samples itself
    sampling = getattr(sc, "sampling", None)
    if sampling is not None:
        if sc.controller.rate_hz is not None:
            raise _SectionError(
                "controller.rate_hz",
                "[sampling] rate_hz already sets the NMPC's rate: give the rate in one place (remove one of them)",
            )
        if getattr(sampling, "delay_samples", 0):
            raise _SectionError(
                "sampling.delay_samples",
                "the NMPC applies each solution at its sample (no computation delay is modelled): remove delay_samples",
            )
    if sc.controller.plan is not None:
        from pathlib import Path

        where = Path(sc.controller.plan)
        if not where.is_file():
            raise _SectionError(
                "controller.plan",
                f"{sc.controller.plan!r}: no such file (or not a file); give the plan.npz that "
                "`appell plan FILE.toml --out DIR` wrote (relative to the working folder)",
            )
    rate = sc.controller.rate_hz or (sampling.rate_hz if sampling is not None else 50.0)
    steps = 1.0 / (rate * sc.solver.dt)
    if steps < 1 - 1e-9 or abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
        raise _SectionError(
            "controller.rate_hz",
            f"the control period 1/rate_hz = {1.0 / rate:g} s is not a whole number of solver steps dt = "
            f"{sc.solver.dt:g} s; choose rate_hz so that 1/(rate_hz dt) is a whole number (50 Hz at dt = 1e-3)",
        )


def _check_ignored(sc: Scenario) -> None:
    """Refuse keys the chosen combination of sections would silently ignore."""
    kind = sc.controller.type
    _check_nmpc(sc)
    # the PD law and plug-in controllers (factory(model, gains)) take gains; the other built-ins ignore them
    if sc.controller.gains is not None and kind in ("default", "none", "path", "nmpc"):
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
    if sc.motors and (kind == "none" or (kind == "default" and _checking_model(sc).default_controller() is None)):
        what = "applies none" if kind == "none" else f"is none for {sc.model_class().name}"
        raise _SectionError(
            f"motors.{next(iter(sc.motors))}",
            f"the motors deliver the torque the controller commands, but type = {kind!r} {what}: remove [motors], "
            "or choose a controller",
        )
    if sc.sampling is not None and (
        kind == "none" or (kind == "default" and _checking_model(sc).default_controller() is None)
    ):
        raise _SectionError(
            "sampling.rate_hz",
            f"[sampling] samples the controller, but type = {kind!r} gives none: remove [sampling], or choose a "
            "controller",
        )
    if sc.sampling is not None:
        _check_sampled_step(sc)
    if kind == "path" and sc.operating_point.values():
        key = next(iter(sc.operating_point.values()))
        raise _SectionError(
            f"operating_point.{key}",
            "a path run starts in the steady motion at the path's start (its speed profile sets the speed), "
            "so [operating_point] does not apply: remove it ([initial] may still set states)",
        )


def _check_sampled_step(sc: Scenario) -> None:
    """A sampled run needs a fixed-step compiled solver whose step divides the sample period."""
    assert sc.sampling is not None
    rate, s = sc.sampling.rate_hz, sc.solver
    from appell.simulate.solvers import get_solver

    solver = get_solver(s.method)
    if solver.adaptive or solver.backend == solver.reference:
        raise _SectionError(
            "solver.method",
            f"[sampling] holds the command between samples on the compiled fixed-step loop; method = "
            f'{s.method!r} cannot run it: use method = "rk4"',
        )
    from appell.control.sampled import divides_period

    if not divides_period(rate, s.dt):
        from appell.control.sampled import step_for_rate

        raise _SectionError(
            "solver.dt",
            f"dt = {s.dt:g} s does not divide the sample period 1/rate_hz = {1.0 / rate:g} s; use dt = "
            f"{step_for_rate(rate, min(s.dt, 1e-3)):.10g} (or leave dt out to have it chosen)",
        )


#: Models the checks of :func:`_check_sections` use, by (name, parameters, tyre): a sweep
#: validates thousands of scenarios that share one parameter set. Never handed out.
_checking_models: dict[tuple[Any, ...], Model] = {}


def _checking_model(sc: Scenario) -> Model:
    # called once each value of [model] has been checked: the set is checked here, once
    key = (sc.model_class(), tuple(sorted(sc.model.values().items())), sections_key(sc))
    try:
        model = _checking_models.get(key)
    except TypeError:  # an unhashable value: no memo
        return _checked_set(sc)
    if model is None:
        model = _checked_set(sc)
        if len(_checking_models) >= 64:
            _checking_models.clear()
        _checking_models[key] = model
    return model


def _checked_set(sc: Scenario) -> Model:
    """The model of ``sc`` (each value checked by :func:`_check_sections`), its set checked."""
    model = sc._make_model(checked=True)
    model._check_parameters(model.params)  # the relations among the values (a bicycle's trail ...)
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
