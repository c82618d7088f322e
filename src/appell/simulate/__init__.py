"""Simulation: solvers separate from the vector field, and the ``Solution`` they return."""

from __future__ import annotations

from appell.simulate.core import DEFAULT_FALL_ANGLE, closed_loop_field, simulate
from appell.simulate.solution import FELL, FINISHED, NON_FINITE, Solution
from appell.simulate.solvers import DOP853, RK4, Solver, get_solver

__all__ = [
    "DEFAULT_FALL_ANGLE",
    "DOP853",
    "FELL",
    "FINISHED",
    "NON_FINITE",
    "RK4",
    "Solution",
    "Solver",
    "closed_loop_field",
    "get_solver",
    "simulate",
]
