"""Scenario files: one simulation described in TOML and validated by a typed model.

Example (the paper's Table 3, set 2)::

    [model]              # any subset of Table 1 (SI units); Table 2 for the rest
    m_w = 2.0

    [operating_point]
    speed = 5.0          # v* (m/s)
    omega_b = 0.0        # flywheel rates (rad/s)
    omega_s = 0.0

    [initial]            # eq. 73; *_deg in degrees, or theta/gamma/psi in radians
    theta_deg = 8.0
    gamma_deg = 8.0
    psi_deg = 8.0

    [controller]
    type = "pd"          # "pd" (eqs. 67-68) or "none"
    gains = [15.0, 15.0, 30.0, 15.0, 15.0, 15.0]   # (p_w, d_w, p_b, d_b, p_s, d_s), eq. 72

    [solver]
    method = "rk4"
    dt = 1e-3
    t_final = 20.0

    [limits]
    fall_angle_deg = 80.0

    [output]
    name = "table3-set2"
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from appell.errors import ScenarioError

__all__ = ["Scenario", "format_validation_error", "load_scenario", "shipped_scenarios"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _finite(v: float) -> float:
    if not math.isfinite(v):
        raise ValueError("must be a finite number")
    return v


class ModelSection(_Strict):
    """Table 1 parameters (SI units); omitted ones take their Table 2 values."""

    m_w: float | None = Field(None, gt=0, description="mass of rolling wheel (kg)")
    R: float | None = Field(None, gt=0, description="wheel radius (m)")
    m: float | None = Field(None, gt=0, description="body mass (kg)")
    h: float | None = Field(None, gt=0, description="wheel centre to body mass centre (m)")
    J_x: float | None = Field(None, gt=0, description="body inertia about x3 (kg m^2)")
    J_y: float | None = Field(None, gt=0, description="body inertia about y3 (kg m^2)")
    J_z: float | None = Field(None, gt=0, description="body inertia about z3 (kg m^2)")
    m_b: float | None = Field(None, gt=0, description="balancing flywheel mass (kg)")
    r_b: float | None = Field(None, gt=0, description="balancing flywheel radius (m)")
    m_s: float | None = Field(None, gt=0, description="steering flywheel mass (kg)")
    r_s: float | None = Field(None, gt=0, description="steering flywheel radius (m)")
    g: float | None = Field(None, gt=0, description="gravity (m/s^2)")

    @field_validator("*")
    @classmethod
    def _is_finite(cls, v: float | None) -> float | None:
        return None if v is None else _finite(v)

    def params(self) -> dict[str, float]:
        """The parameters that were given."""
        return {k: v for k, v in self.model_dump().items() if v is not None}


class OperatingPoint(_Strict):
    """Straight running of eq. 57."""

    speed: float = Field(5.0, description="v* (m/s); negative rolls backwards")
    omega_b: float = Field(0.0, description="balancing flywheel rate (rad/s)")
    omega_s: float = Field(0.0, description="steering flywheel rate (rad/s)")

    _fin = field_validator("speed", "omega_b", "omega_s")(classmethod(lambda cls, v: _finite(v)))


class Initial(_Strict):
    """Initial angles of eq. 73: radians, or degrees with the ``_deg`` suffix."""

    theta: float | None = None
    gamma: float | None = None
    psi: float | None = None
    theta_deg: float | None = None
    gamma_deg: float | None = None
    psi_deg: float | None = None

    @field_validator("*")
    @classmethod
    def _is_finite(cls, v: float | None) -> float | None:
        return None if v is None else _finite(v)

    @model_validator(mode="after")
    def _one_unit(self) -> Initial:
        for name in ("theta", "gamma", "psi"):
            if getattr(self, name) is not None and getattr(self, f"{name}_deg") is not None:
                raise ValueError(f"give either {name} (rad) or {name}_deg (deg), not both")
        for name in ("theta", "gamma"):
            value = self.radians(name)
            if abs(value) >= math.pi / 2:
                raise ValueError(f"{name} = {math.degrees(value):g} deg is at or beyond the singularity at 90 deg")
        return self

    def radians(self, name: str) -> float:
        """The angle ``name`` in radians."""
        rad = getattr(self, name)
        if rad is not None:
            return float(rad)
        deg = getattr(self, f"{name}_deg")
        return math.radians(deg) if deg is not None else 0.0


class ControllerSection(_Strict):
    """The feedback law."""

    type: Literal["pd", "none"] = "pd"
    gains: tuple[float, float, float, float, float, float] = (15.0, 15.0, 30.0, 15.0, 15.0, 15.0)

    @field_validator("gains")
    @classmethod
    def _finite_gains(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        for g in v:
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
    """Fall limit on |theta| and |gamma|."""

    fall_angle_deg: float = Field(80.0, gt=0, lt=90)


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
    description: str = ""

    def build(self) -> tuple[Any, Any, Any]:
        """``(model, x0, controller)`` of the scenario."""
        from appell.control import PD
        from appell.models.unicycle import Unicycle

        model = Unicycle(**self.model.params())
        op = self.operating_point
        x0 = model.initial_state(
            speed=op.speed,
            theta=self.initial.radians("theta"),
            gamma=self.initial.radians("gamma"),
            psi=self.initial.radians("psi"),
            omega_b=op.omega_b,
            omega_s=op.omega_s,
        )
        controller = PD(*self.controller.gains) if self.controller.type == "pd" else None
        return model, x0, controller

    def run(self) -> Any:
        """Simulate the scenario and return the :class:`~appell.simulate.Solution`."""
        from appell.simulate import simulate

        model, x0, controller = self.build()
        s = self.solver
        sol = simulate(
            model,
            x0,
            s.t_final,
            s.dt,
            controller=controller,
            method=s.method,
            fall_angle=math.radians(self.limits.fall_angle_deg),
            save_every=s.save_every,
            rtol=s.rtol,
            atol=s.atol,
        )
        sol.meta["scenario"] = self.output.name
        return sol


def format_validation_error(exc: ValidationError, source: str) -> str:
    """One line naming the first offending key and the problem."""
    err = exc.errors()[0]
    loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif "input" in err and err["type"] not in ("missing",):
        msg = f"{msg} (got {err['input']!r})"
    more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
    return f"{source}: {loc}: {msg}{more}"


def shipped_scenarios() -> dict[str, Path]:
    """Scenario files shipped with the package (the paper's Table 3 sets)."""
    root = resources.files("appell") / "scenarios"
    return {p.name.removesuffix(".toml"): Path(str(p)) for p in root.iterdir() if p.name.endswith(".toml")}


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
