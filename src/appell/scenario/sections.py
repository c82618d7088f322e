"""The sections of a scenario file: strict value types and one model per section."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Any

from pydantic import (
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    field_validator,
    model_validator,
)

from appell.errors import InvalidInputError
from appell.models.registry import DEFAULT_MODEL
from appell.registry import available_controllers
from appell.simulate.solvers.base import check_tolerance

__all__ = [
    "FiniteFloat",
    "NonNegativeFloat",
    "PositiveFloat",
    "SBool",
    "SFloat",
    "SInt",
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


def _check_gains(gains: tuple[float, ...]) -> tuple[float, ...]:
    # the one check of a scenario's gains: the laws made from them take them as checked
    for i, g in enumerate(gains):
        if not math.isfinite(g):
            raise ValueError(f"gains[{i}] = {g} must be a finite number")
    return gains


class _SectionError(ValueError):
    """A problem with one key of a model-declared section (its location is ``loc``)."""

    def __init__(self, loc: str, msg: str) -> None:
        super().__init__(f"{loc}: {msg}")
        self.loc = loc
        self.msg = msg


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
    horizon_s: PositiveFloat | None = Field(None, le=60, description="nmpc: prediction horizon (s; default 1)")
    intervals: SInt | None = Field(None, ge=1, le=400, description="nmpc: shooting intervals (default 50)")
    rate_hz: PositiveFloat | None = Field(None, le=1e5, description="nmpc: control rate (Hz; default 50)")
    mode: str | None = Field(None, description='nmpc: "rti" (one SQP iteration per sample, default) or "converged"')
    plan: str | None = Field(
        None, description="nmpc: a plan.npz written by appell plan to track (relative to the working folder)"
    )

    @field_validator("mode")
    @classmethod
    def _known_mode(cls, v: str | None) -> str | None:
        if v is not None and v not in ("rti", "converged"):
            raise ValueError(f'unknown NMPC mode {v!r}; choose "rti" or "converged"')
        return v

    @field_validator("type")
    @classmethod
    def _known_type(cls, v: str) -> str:
        names = available_controllers()  # the built-in types, then registered ones (appell.controllers plug-ins)
        if v not in names:
            raise ValueError(f"unknown controller type {v!r}; choose one of {', '.join(names)}")
        return v

    @field_validator("gains")
    @classmethod
    def _finite_gains(cls, v: tuple[float, ...] | None) -> tuple[float, ...] | None:
        return None if v is None else _check_gains(v)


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


class MotorSection(_Strict):
    """One ``[motors.<input>]`` table: a DC motor on that input (:class:`appell.actuators.DCMotor`).

    Every key is required (SI units): ``resistance`` (ohm), ``inductance`` (H, may be 0),
    ``torque_constant`` (N m/A, also the back-EMF constant), ``gear_ratio``, ``rotor_inertia``
    (kg m^2, may be 0), ``voltage_limit`` (V), ``current_limit`` (A).
    """

    resistance: PositiveFloat
    inductance: NonNegativeFloat
    torque_constant: PositiveFloat
    gear_ratio: PositiveFloat
    rotor_inertia: NonNegativeFloat
    voltage_limit: PositiveFloat
    current_limit: PositiveFloat


class SamplingSection(_Strict):
    """Sampled-data control (:class:`appell.control.sampled.Sampled`): the law runs at ``rate_hz``.

    ``rate_hz``: sample rate (Hz, finite, > 0); ``delay_samples``: whole samples of computation
    delay (>= 0). Without ``[solver] dt`` the run takes the largest step <= 1 ms that divides
    the sample period; a ``dt`` that does not divide it is refused.
    """

    rate_hz: PositiveFloat = Field(description="sample rate of the controller (Hz)")
    delay_samples: SInt = Field(0, ge=0, le=1_000_000, description="samples of computation delay")

    def step(self) -> float:
        """The fixed step a sampled run takes when ``[solver] dt`` is not given (s)."""
        from appell.control.sampled import step_for_rate

        return step_for_rate(self.rate_hz)


class OutputSection(_Strict):
    """What to write."""

    name: str = Field("run", pattern=r"^[A-Za-z0-9_.-]+$")
    csv: SBool = True
    npz: SBool = True
    figures: SBool = True
    animate: SBool = False
