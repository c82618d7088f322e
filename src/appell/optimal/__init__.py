"""Optimal control on appell's own equations, through CasADi (the ``appell[optimal]`` extra).

:mod:`appell.optimal.bridge` crosses a model's symbolic equations into CasADi functions:
the right-hand side (:func:`casadi_rhs`), the residual of the Appell equations
(:func:`casadi_residual`, also for implicit models) and the one-interval RK4 integrator
(:func:`interval_integrator`) that multiple shooting and the NMPC call once per interval.

On it (issue #25, item 2): :func:`plan` finds an optimal maneuver (:class:`Problem`: start,
end, limits, objective) by multiple shooting with IPOPT and returns a :class:`Plan`;
:func:`replay` runs the plan on the nonlinear model under the time-varying LQR
:class:`PlanTracker`.
"""

from appell.optimal.bridge import (
    casadi_friction_use,
    casadi_residual,
    casadi_rhs,
    import_casadi,
    interval_integrator,
    to_casadi,
)
from appell.optimal.plan import Plan, PlanInfeasibleError, plan
from appell.optimal.problem import PlanGate, PlanLimits, PlanSection, Problem
from appell.optimal.tracking import PlanTracker, replay, replay_error, tracking_gains

__all__ = [
    "Plan",
    "PlanGate",
    "PlanInfeasibleError",
    "PlanLimits",
    "PlanSection",
    "PlanTracker",
    "Problem",
    "casadi_friction_use",
    "casadi_residual",
    "casadi_rhs",
    "import_casadi",
    "interval_integrator",
    "plan",
    "replay",
    "replay_error",
    "to_casadi",
    "tracking_gains",
]
