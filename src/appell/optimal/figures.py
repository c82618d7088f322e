"""Figures of a plan and its replay: the path, the angles, the torques against their limits."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from appell.optimal.plan import Plan
    from appell.simulate.solution import Solution

__all__ = ["plan_figures"]


def _limit(limits: dict[str, Any], key: str, name: str) -> float | None:
    value = limits.get(key)
    if isinstance(value, dict):
        value = value.get(name)
    return None if value is None else float(value)


def plan_figures(plan: Plan, replay: Solution | None = None) -> dict[str, Any]:
    """The figures of ``plan`` (and of its replay, dashed): ``path``, ``angles``, ``torques``.

    Parameters
    ----------
    plan : Plan
        The plan.
    replay : Solution, optional
        Its tracked replay (:func:`appell.optimal.replay`).

    Returns
    -------
    dict
        Name -> matplotlib Figure (save with :func:`appell.viz.figures.save_figure`).
    """
    from appell.viz.figures import pyplot

    plt = pyplot()
    figs: dict[str, Any] = {}
    names = plan.state_names
    if "x_G" in names and "y_G" in names:
        fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
        ax.plot(plan["x_G"], plan["y_G"], label="plan")
        if replay is not None:
            ax.plot(replay["x_G"], replay["y_G"], "--", label="replay (TV-LQR)")
        ax.set_xlabel("x_G (m)")
        ax.set_ylabel("y_G (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"path: {plan.objective_name} plan, {plan.t_final:.3g} s")
        ax.legend()
        figs["path"] = fig
    angles = [n for n in names if n in ("theta", "gamma", "psi")] or [
        n for i, n in enumerate(names) if n.endswith(("theta", "phi")) and i < 10
    ]
    fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
    for n in angles:
        (line,) = ax.plot(plan.t, np.degrees(plan[n]), label=n)
        if replay is not None:
            ax.plot(replay.t, np.degrees(replay[n]), "--", color=line.get_color())
    lean = plan.limits.get("lean_deg")
    if lean is not None:
        for sign in (-1, 1):
            ax.axhline(sign * float(lean), color="k", lw=0.8, ls=":")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("angle (deg)")
    ax.set_title("angles (dashed: replay; dotted: lean limit)" if lean is not None else "angles (dashed: replay)")
    ax.legend()
    figs["angles"] = fig
    fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
    peak = max(float(np.max(np.abs(plan.u))), 1e-9)
    off_scale = []
    for n in plan.input_names:
        (line,) = ax.step(plan.t, plan[n], where="post", label=n)
        if replay is not None:
            ax.plot(replay.t, replay[n], "--", lw=0.8, color=line.get_color())
        limit = _limit(plan.limits, "torque_Nm", n)
        if limit is not None and math.isfinite(limit):
            for sign in (-1, 1):
                ax.axhline(sign * limit, color=line.get_color(), lw=0.8, ls=":")
            if limit > 4 * peak:  # a limit far above the torques used would flatten them: said instead
                off_scale.append(f"{n} {limit:g}")
    if off_scale:
        ax.set_ylim(-1.2 * peak, 1.2 * peak)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("torque (N m)")
    title = "torques against their limits (dotted)"
    ax.set_title(title + (f"; off scale: +-{', '.join(off_scale)} N m" if off_scale else ""))
    ax.legend()
    figs["torques"] = fig
    return figs
