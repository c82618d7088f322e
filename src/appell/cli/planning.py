"""``appell plan FILE.toml --out DIR``: an optimal maneuver planned, replayed and written (issue #25).

The plan file has the sections ``[model]`` (as a scenario's), ``[plan]`` (with ``[plan.start]``
and ``[plan.end]``: :class:`appell.optimal.PlanSection`), ``[limits]``
(:class:`appell.optimal.PlanLimits`), and optionally ``[replay]`` (``enabled``, ``dt``) and
``[output]`` (``figures``, ``svg``). Every key is validated strictly, unknown keys refused,
as in a scenario file. Written: ``plan.npz`` (``Solution.load`` reads it; ``Plan.from_solution``
turns it back into a plan), ``replay.npz``, ``plan.json`` and the figures ``path``,
``angles`` and ``torques`` (PNG).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from appell.cli._shared import _write_text_atomic, app, console, staged_output
from appell.errors import AppellError, ScenarioError
from appell.optimal.problem import PlanLimits, PlanSection, Problem
from appell.scenario.sections import PositiveFloat, SBool

__all__ = ["PlanFile", "load_plan_file", "plan_command"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ReplaySection(_Strict):
    """``[replay]``: whether to replay the plan, and the step of the RK4 (s; default the plan's substep)."""

    enabled: SBool = True
    dt: PositiveFloat | None = None


class PlanOutput(_Strict):
    """``[output]``: which figures to write."""

    figures: SBool = True
    svg: SBool = False


class PlanFile(_Strict):
    """A plan file: the model, the problem, its limits, the replay and the output."""

    model: dict[str, Any] = Field(default_factory=dict)
    plan: PlanSection
    limits: PlanLimits = Field(default_factory=PlanLimits)
    replay: ReplaySection = Field(default_factory=ReplaySection)
    output: PlanOutput = Field(default_factory=PlanOutput)

    def problem(self) -> Problem:
        """The :class:`~appell.optimal.Problem` of ``[plan]`` and ``[limits]``."""
        return Problem(**dict(self.plan), limits=self.limits)


def load_plan_file(path: str | Path) -> tuple[Any, PlanFile]:
    """Read and validate a plan file: ``(model, PlanFile)``.

    Parameters
    ----------
    path : str or Path
        The TOML file.

    Raises
    ------
    ScenarioError
        One line naming the file, the key and the problem.
    """
    from appell.models.registry import DEFAULT_MODEL, available_models, create_model
    from appell.scenario.files import format_validation_error, read_toml, resolve_input_file

    p = resolve_input_file(path, {}, "plan")
    data = read_toml(p)
    if not data:
        raise ScenarioError(f"{p}: the plan file is empty; write at least [plan] t_final = 6.0 and [plan.end]")
    try:
        spec = PlanFile.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(format_validation_error(exc, str(p))) from None
    params = dict(spec.model)
    name = params.pop("name", DEFAULT_MODEL)
    if not isinstance(name, str) or name not in available_models():
        raise ScenarioError(
            f"{p}: model.name: {name!r} is not a registered model; use one of {', '.join(available_models())}"
        )
    for key, value in params.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ScenarioError(f"{p}: model.{key}: must be a finite number in SI units (got {value!r})")
    try:
        model = create_model(name, **{k: float(v) for k, v in params.items()})
    except AppellError as exc:
        raise ScenarioError(f"{p}: model: {exc}") from None
    try:
        spec.problem().resolve(model)  # the start, end and limits checked against the model now
    except AppellError as exc:
        raise ScenarioError(f"{p}: {exc}") from None
    dt, plan = spec.replay.dt, spec.plan
    if dt is not None and plan.objective == "effort":  # a fixed horizon: the substep is known now
        substep = plan.t_final / (plan.intervals * plan.substeps)
        ratio = substep / dt
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ScenarioError(
                f"{p}: replay.dt: {dt:g} s does not divide the plan's substep {substep:g} s "
                f"(t_final / (intervals * substeps)); give substep / k for a whole k >= 1"
            )
    return model, spec


@app.command("plan")
def plan_command(
    file: Annotated[str, typer.Argument(help="Plan TOML file ([model], [plan], [plan.start], [plan.end], [limits])")],
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("plan"),
) -> None:
    """Plan an optimal maneuver (multiple shooting, IPOPT) and replay it under a TV-LQR tracking law.

    Writes plan.npz (Solution.load reads it), replay.npz, plan.json (objective, status, CPU
    time, replay error) and the figures path, angles and torques. A problem with no solution
    under its limits ends with one line naming the constraint that binds.
    """
    from appell.optimal import plan, replay
    from appell.optimal.figures import plan_figures
    from appell.viz.figures import save_figure

    model, spec = load_plan_file(file)
    problem = spec.problem()
    with staged_output(out) as stage:
        result = plan(model, problem)
        result.to_solution().to_npz(stage / "plan.npz")
        summary: dict[str, Any] = {"model": model.name, **result.summary()}
        sol = None
        if spec.replay.enabled:
            sol = replay(model, result, dt=spec.replay.dt)
            sol.to_npz(stage / "replay.npz")
            summary["replay"] = {"status": sol.status, "message": sol.message, **sol.meta["replay_error"]}
        _write_text_atomic(stage / "plan.json", json.dumps(summary, indent=2, default=float) + "\n")
        if spec.output.figures:
            for name, fig in plan_figures(result, sol).items():
                save_figure(fig, stage / name, svg=spec.output.svg)
    stats = result.stats
    console.print(
        f"plan: [bold]{result.status}[/bold], {result.objective_name} = {result.objective:.6g}, "
        f"T = {result.t_final:.4g} s, {stats['iterations']} iterations, {stats['cpu_time_s']:.2f} s CPU",
        highlight=False,
    )
    if sol is not None:
        err = sol.meta["replay_error"]
        console.print(
            f"replay: {sol.status}, largest distance from the plan {err['position_m'] * 1e3:.3g} mm", highlight=False
        )
    console.print(f"written to {out}/")
