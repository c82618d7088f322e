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
:func:`appell.maneuver.paths.path_from_dict`) — with ``[controller] type = "path"``
(:class:`appell.control.PathFollower`). The run starts in the steady motion at the path's
start (``[operating_point]`` does not apply; ``[initial]`` values replace states of it).

Every section whose keys belong to a model (``[model]``, ``[operating_point]``,
``[initial]``, the number of PD gains) is validated against the protocol the model
declares (:class:`appell.models.base.Model`): an unknown key or an out-of-range value
gives one line naming the key.

    [output]
    name = "table3-set2"
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from appell.errors import ScenarioError
from appell.models.base import Model
from appell.models.registry import DEFAULT_MODEL

__all__ = ["Scenario", "format_validation_error", "load_scenario", "shipped_scenarios"]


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
        values = self.values()
        if name in values:
            return float(values[name])
        if f"{name}_deg" in values:
            return math.radians(float(values[f"{name}_deg"]))
        return None


class ControllerSection(_Strict):
    """The feedback law: the model's PD law, its default controller, or none."""

    type: Literal["pd", "default", "none", "path"] = "pd"
    gains: tuple[float, ...] | None = Field(None, description="PD gains (p_1, d_1, p_2, d_2, ...); model default")
    preview: float | None = Field(None, ge=0, description="path follower: curvature preview time (s)")
    speed_gain: float | None = Field(None, ge=0, description="path follower: along-track gain (1/s)")
    input_weight: float | None = Field(None, gt=0, description="path follower: LQR input weight")

    @field_validator("gains")
    @classmethod
    def _finite_gains(cls, v: tuple[float, ...] | None) -> tuple[float, ...] | None:
        for g in v or ():
            _finite(g)
        return v


class SolverSection(_Strict):
    """Integration method, step and duration."""

    method: Literal["rk4", "dop853", "rk4-python", "dop853-scipy"] = "rk4"
    dt: float = Field(1e-3, gt=0, description="step / sample spacing (s)")
    t_final: float = Field(20.0, gt=0, description="duration (s)")
    rtol: float | None = Field(None, gt=0)
    atol: float | None = Field(None, gt=0)
    save_every: int = Field(1, ge=1)

    @model_validator(mode="after")
    def _dt_fits(self) -> SolverSection:
        _finite(self.dt)
        _finite(self.t_final)
        if self.dt > self.t_final:
            raise ValueError(f"dt = {self.dt} is larger than t_final = {self.t_final}")
        return self


class Limits(_Strict):
    """The fall limit (degrees; the model's default when omitted) and the actuator limits.

    ``torque_Nm``: torque saturation (N m) of every motor, or per motor by input name;
    ``flywheel_rate``: top flywheel speed (rad/s) of every motor with a flywheel (the model's
    ``motor_coordinates``), or per motor.
    """

    fall_angle_deg: float | None = Field(None, gt=0, lt=90)
    torque_Nm: float | dict[str, float] | None = None
    flywheel_rate: float | dict[str, float] | None = None

    def actuator_limits(self) -> dict[str, Any]:
        """Keywords ``torque_limit``/``flywheel_rate_limit`` of the given actuator limits."""
        return {"torque_limit": self.torque_Nm, "flywheel_rate_limit": self.flywheel_rate}

    def has_actuator_limits(self) -> bool:
        """Whether a torque or flywheel speed limit is given."""
        return self.torque_Nm is not None or self.flywheel_rate is not None


class OutputSection(_Strict):
    """What to write."""

    name: str = Field("run", pattern=r"^[A-Za-z0-9_.-]+$")
    csv: bool = True
    npz: bool = True
    figures: bool = True
    animate: bool = False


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
    description: str = ""

    @model_validator(mode="after")
    def _check_against_model(self) -> Scenario:
        _check_sections(self)
        return self

    def model_class(self) -> type[Model]:
        """The model class named by ``[model] name``."""
        return _model_class(self.model.name)

    def fall_angle(self) -> float | None:
        """The fall limit in radians (the model's default when not given; None if it cannot fall)."""
        cls = self.model_class()
        if self.limits.fall_angle_deg is not None:
            return math.radians(self.limits.fall_angle_deg)
        return cls.fall.limit if cls.fall is not None else None

    def reference(self) -> tuple[Any, Any, Any]:
        """``(path, speed profile, route or None)`` of the ``[path]`` section."""
        from appell.maneuver.paths import path_from_dict, speed_profile_from_dict
        from appell.maneuver.routes import route

        table = dict(self.path or {})
        if "route" in table:
            name = table.pop("route")
            cruise = table.pop("cruise", None)
            if table:
                raise _SectionError(
                    f"path.{next(iter(table))}",
                    "a route takes only cruise (m/s) besides its name; give route or a path",
                )
            rt = route(str(name), cruise)
            return rt.path, rt.speed, rt
        speed = table.pop("speed", None)
        if speed is None:
            raise _SectionError("path.speed", "missing (give a [path.speed] table with cruise, accel, decel)")
        path = path_from_dict(table)
        return path, speed_profile_from_dict(speed, path), None

    def build(self) -> tuple[Model, Any, Any]:
        """``(model, x0, controller)`` of the scenario."""
        cls = self.model_class()
        model = cls(**self.model.params())
        initial: dict[str, float] = {}
        for name in cls.state_names:
            value = self.initial.radians(name)
            if value is not None:
                initial[name] = value
        if self.controller.type == "path":
            from appell.control.pathfollow import start_state

            path, speed, _ = self.reference()
            x0 = start_state(model, path, speed.v_start)
            for name, value in initial.items():
                x0[cls.state_names.index(name)] = value
        else:
            x0 = model.initial_state(**self.operating_point.values(), **initial)
        return model, x0, self.controller_for(model)

    def controller_for(self, model: Model) -> Any:
        """The controller of the ``[controller]`` section for ``model`` (None for ``"none"``).

        With actuator limits in ``[limits]`` the PD and default laws are wrapped in
        :class:`appell.control.limits.Saturated`; the path follower applies them itself.
        """
        kind = self.controller.type
        limits = self.limits.actuator_limits()
        if kind == "path":
            from appell.control.pathfollow import PathFollower

            path, speed, _ = self.reference()
            c = self.controller
            options: dict[str, Any] = {
                k: v
                for k, v in (("preview", c.preview), ("speed_gain", c.speed_gain), ("input_weight", c.input_weight))
                if v is not None
            }
            return PathFollower(path, speed, **limits, **options).bind(model)
        if kind == "none":
            return None
        if kind == "default":
            law = model.default_controller()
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

    def _report(self, model: Model, controller: Any, sol: Any) -> None:
        """Actuator use (saturation fractions, peak flywheel speeds) and, with a path, its metrics."""
        import numpy as np

        from appell.control.limits import limits_arrays, motor_coordinates
        from appell.maneuver.metrics import path_metrics, saturation_fractions

        torque, _, _ = limits_arrays(model, self.limits.torque_Nm, self.limits.flywheel_rate)
        if len(sol.t):
            f = model.rhs(np.asarray(sol.x), np.asarray(sol.u))
            names = tuple(model.state_names)
            sat = saturation_fractions(sol.u, torque)
            sol.meta["actuators"] = {
                "torque_limit": {n: float(v) for n, v in zip(model.input_names, torque)},
                "saturation_fraction": {n: float(v) for n, v in zip(model.input_names, sat)},
                "peak_flywheel_rate": {
                    inp: float(np.max(np.abs(f[:, names.index(c)]))) for inp, c in motor_coordinates(model).items()
                },
            }
            if self.controller.type == "path":
                path, speed, rt = self.reference()
                sol.meta["path_metrics"] = path_metrics(model, sol, path, speed, route=rt, torque_limits=torque)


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

    cls = _model_class(sc.model.name)
    for key, value in sc.model.values().items():
        try:
            cls.parameter(key).check(value)
        except InvalidParameterError as exc:
            if key not in {p.name for p in cls.parameters}:
                names = ", ".join(p.name for p in cls.parameters)
                raise _SectionError(f"model.{key}", f"unknown key (parameters of {cls.name}: {names})") from None
            raise _SectionError(f"model.{key}", str(exc).rstrip(".")) from None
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
        if name not in cls.state_names or (key.endswith("_deg") and name not in cls.angle_states):
            angles = ", ".join(f"{a}_deg" for a in cls.angle_states)
            raise _SectionError(
                f"initial.{key}",
                f"unknown key (states of {cls.name}: {', '.join(cls.state_names)}; in degrees: {angles})",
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
            limits_arrays(cls(**sc.model.params()), sc.limits.torque_Nm, sc.limits.flywheel_rate)
        except (InvalidInputError, TypeError, ValueError) as exc:
            raise _SectionError("limits", str(exc).rstrip(".")) from None
    if sc.limits.fall_angle_deg is not None and cls.fall is None:
        raise _SectionError("limits.fall_angle_deg", f"{cls.name} declares no fall condition")
    # the model's own checks of the initial state (e.g. the singularity of eq. 18)
    try:
        model = cls(**sc.model.params())
        initial = {n: sc.initial.radians(n) for n in cls.state_names if sc.initial.radians(n) is not None}
        model.initial_state(**sc.operating_point.values(), **initial)
    except (InvalidInputError, InvalidParameterError) as exc:
        raise _SectionError("initial", str(exc).rstrip(".")) from None


def format_validation_error(exc: ValidationError, source: str) -> str:
    """One line naming the first offending key and the problem."""
    err = exc.errors()[0]
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, _SectionError):
        more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
        return f"{source}: {inner.loc}: {inner.msg}{more}"
    loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif "input" in err and err["type"] not in ("missing",):
        msg = f"{msg} (got {err['input']!r})"
    more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{source}: {loc}: {msg}{more}"


def shipped_scenarios() -> dict[str, Path]:
    """Scenario files shipped with the package, by name.

    Those of ``appell/scenarios/`` and of every paper package's ``scenarios/`` folder
    (:func:`appell.papers.shipped_files`), e.g. ``table3-set2`` of
    :mod:`appell.papers.cao2024`.
    """
    from appell.papers import shipped_files

    return shipped_files("scenarios")


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (or a shipped name such as ``table3-set2``).

    Raises
    ------
    ScenarioError
        One-line message naming the file, the key and the problem.
    """
    p = Path(path)
    if not p.exists():
        shipped = shipped_scenarios()
        if str(path) in shipped:
            p = shipped[str(path)]
        else:
            raise ScenarioError(f"{path}: no such scenario file (shipped scenarios: {', '.join(sorted(shipped))})")
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: invalid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read: {exc}") from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(format_validation_error(exc, str(p))) from None
