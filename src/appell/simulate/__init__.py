"""Simulation: solvers separate from the vector field, and the ``Solution`` they return.

* :func:`simulate` — one run; ``method="rk4"`` / ``"dop853"`` run compiled (numba) where
  the model and controller allow it, ``"rk4-python"`` / ``"dop853-scipy"`` are the
  pure-Python references.
* :func:`simulate_batch` — many runs (initial states, parameter sets or PD gain sets) in
  parallel, returning a :class:`BatchResult`.
* :class:`CompiledModel` — the compiled right-hand side (:mod:`appell.simulate.compiled`).
"""

from __future__ import annotations

from typing import Any

from appell.simulate.core import DEFAULT_FALL_ANGLE, closed_loop_field, simulate
from appell.simulate.solution import FELL, FINISHED, NON_FINITE, Solution
from appell.simulate.solvers import DOP853, METHODS, RK4, Solver, get_solver

__all__ = [
    "DEFAULT_FALL_ANGLE",
    "DOP853",
    "FELL",
    "FINISHED",
    "METHODS",
    "NON_FINITE",
    "RK4",
    "BatchResult",
    "CompiledModel",
    "Solution",
    "Solver",
    "closed_loop_field",
    "get_solver",
    "simulate",
    "simulate_batch",
]


def __getattr__(name: str) -> Any:
    # the batch runner and the compiled model import numba lazily (only when used)
    if name in ("BatchResult", "simulate_batch"):
        from appell.simulate import batch

        return getattr(batch, name)
    if name == "CompiledModel":
        from appell.simulate.compiled import CompiledModel

        return CompiledModel
    raise AttributeError(f"module 'appell.simulate' has no attribute {name!r}")
