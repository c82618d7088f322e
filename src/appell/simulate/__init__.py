"""Simulation: vector field, solver, saving and event as separate objects.

* :func:`simulate` — one run; ``method="rk4"`` / ``"dop853"`` run compiled (numba) where
  the model and controller allow it, ``"rk4-python"`` / ``"dop853-scipy"`` are the
  pure-Python references (:mod:`appell.simulate.api`).
* :func:`simulate_batch` — many runs (initial states, parameter sets or gain sets) in
  parallel, returning a :class:`BatchResult`.
* Solvers (:mod:`appell.simulate.solvers`: one module per method), saving
  (:class:`SaveAt`), the model's fall event (:class:`FallEvent`), results
  (:class:`Solution`, :class:`BatchResult`), one runner (:mod:`appell.simulate.runner`)
  and the generated kernels (:mod:`appell.simulate.jit`).
* :class:`SettleBand` — a settling time per run of a batch (``simulate_batch(settle=...)``).
* :class:`CompiledModel` — the compiled right-hand side.
* :func:`simulate_batch_jax` — the batch on JAX (``appell[jax]``; :mod:`appell.simulate.jax_backend`).
"""

from __future__ import annotations

from typing import Any

from appell.simulate.api import DEFAULT_FALL_ANGLE, simulate, simulate_batch
from appell.simulate.events import FallEvent
from appell.simulate.runner import closed_loop_field
from appell.simulate.saving import SaveAt
from appell.simulate.settle import SettleBand
from appell.simulate.solution import FELL, FINISHED, NON_FINITE, STATUS_NAMES, BatchResult, Solution
from appell.simulate.solvers import DOP853, METHODS, RK4, Solver, get_solver, register

__all__ = [
    "DEFAULT_FALL_ANGLE",
    "DOP853",
    "FELL",
    "FINISHED",
    "METHODS",
    "NON_FINITE",
    "RK4",
    "STATUS_NAMES",
    "BatchResult",
    "CompiledModel",
    "FallEvent",
    "SaveAt",
    "SettleBand",
    "Solution",
    "Solver",
    "closed_loop_field",
    "get_solver",
    "register",
    "simulate",
    "simulate_batch",
]


def __getattr__(name: str) -> Any:
    # the compiled model imports numba lazily (only when used)
    if name == "CompiledModel":
        from appell.simulate.compiled import CompiledModel

        return CompiledModel
    if name == "simulate_batch_jax":  # the optional JAX backend (appell[jax]) imports jax when run
        from appell.simulate.jax_backend import simulate_batch_jax

        return simulate_batch_jax
    raise AttributeError(f"module 'appell.simulate' has no attribute {name!r}")
