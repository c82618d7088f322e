"""Optimal control on appell's own equations, through CasADi (the ``appell[optimal]`` extra).

:mod:`appell.optimal.bridge` crosses a model's symbolic equations into CasADi functions:
the right-hand side (:func:`casadi_rhs`), the residual of the Appell equations
(:func:`casadi_residual`, also for implicit models) and the one-interval RK4 integrator
(:func:`interval_integrator`) that multiple shooting and the NMPC call once per interval.
"""

from appell.optimal.bridge import casadi_residual, casadi_rhs, import_casadi, interval_integrator, to_casadi

__all__ = ["casadi_residual", "casadi_rhs", "import_casadi", "interval_integrator", "to_casadi"]
