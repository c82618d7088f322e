"""Optimal control built from the symbolic equations: CasADi functions, optimal maneuvers (issue #25).

Needs the optional extra ``appell[optimal]`` (CasADi, with IPOPT bundled).

* :mod:`appell.optimal.bridge` — a model's right-hand side as CasADi functions
  (``casadi_rhs``, ``interval_integrator``);
* :func:`plan` — an optimal maneuver (:class:`Problem`: start, end, limits, objective) by
  multiple shooting, returned as a :class:`Plan`;
* :func:`replay` — the plan on the nonlinear model under the time-varying LQR
  :class:`PlanTracker`.
"""

from __future__ import annotations

from typing import Any

from appell.optimal.plan import Plan, PlanInfeasibleError, plan
from appell.optimal.problem import PlanLimits, PlanSection, Problem
from appell.optimal.tracking import PlanTracker, replay, replay_error, tracking_gains

__all__ = [
    "Plan",
    "PlanInfeasibleError",
    "PlanLimits",
    "PlanSection",
    "PlanTracker",
    "Problem",
    "casadi_rhs",
    "interval_integrator",
    "plan",
    "replay",
    "replay_error",
    "tracking_gains",
]


def __getattr__(name: str) -> Any:
    """The bridge's functions, imported on first use (they need CasADi)."""
    if name in ("casadi_rhs", "interval_integrator"):
        from appell.optimal import bridge

        return getattr(bridge, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
