"""Time integrators, kept separate from the vector field.

:class:`RK4` is the paper's fixed-step classical Runge–Kutta method (section 4.3);
:class:`DOP853` is the adaptive Dormand–Prince 8(5,3) pair. Each has a ``backend``:

* ``"auto"`` (default) — the numba-compiled solver of :mod:`appell.simulate.compiled`
  (the whole loop, controller and fall event in machine code) when the model and the
  controller have a compiled form, otherwise the Python reference;
* ``"compiled"`` — the compiled solver, or an error naming why it is not available;
* ``"python"`` (RK4) / ``"scipy"`` (DOP853) — the pure-Python reference: a NumPy RK4 loop
  over ``Model.rhs``, or ``scipy.integrate.solve_ivp(method="DOP853")``.

Method names accepted by :func:`get_solver` (and ``simulate(method=...)``):
``"rk4"``, ``"rk4-compiled"``, ``"rk4-python"``, ``"dop853"``, ``"dop853-compiled"``,
``"dop853-scipy"``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from appell.errors import InvalidInputError

__all__ = ["DOP853", "RK4", "SOLVERS", "Solver", "get_solver"]

VectorField = Callable[[float, np.ndarray], np.ndarray]


class Solver:
    """Base class: a named integration method with an order and a backend."""

    name: str = ""
    order: int = 0
    adaptive: bool = False
    backend: str = "auto"
    backends: ClassVar[tuple[str, ...]] = ("auto",)

    def _check_backend(self) -> None:
        if self.backend not in self.backends:
            raise InvalidInputError(
                f"backend={self.backend!r} is not available for {type(self).__name__}; "
                f"choose one of {', '.join(self.backends)}."
            )


@dataclass(frozen=True)
class RK4(Solver):
    """Classical fourth-order Runge–Kutta with a fixed step.

    Parameters
    ----------
    backend : {"auto", "compiled", "python"}
        Compiled loop when available (``"auto"``), always compiled, or the NumPy loop.
    """

    name: str = "rk4"
    order: int = 4
    adaptive: bool = False
    backend: str = "auto"
    backends: ClassVar[tuple[str, ...]] = ("auto", "compiled", "python")

    def __post_init__(self) -> None:
        self._check_backend()

    @staticmethod
    def step(f: VectorField, t: float, x: np.ndarray, dt: float) -> np.ndarray:
        """One step of size ``dt`` from ``(t, x)``."""
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@dataclass(frozen=True)
class DOP853(Solver):
    """Adaptive Dormand–Prince 8(5,3) with the step control of Hairer's DOP853.

    The compiled backend follows scipy's ``solve_ivp(method="DOP853")`` step by step
    (same tableau, error norm, step-size rule and initial step) and saves at multiples of
    the save step with the 7th-order continuous extension.

    Parameters
    ----------
    rtol, atol : float
        Relative and absolute tolerances.
    backend : {"auto", "compiled", "scipy"}
        Compiled solver when available (``"auto"``), always compiled, or scipy.
    max_steps : int
        Limit on accepted steps of the compiled solver (the run ends ``"non-finite"``
        with a message when it is reached).
    """

    name: str = "dop853"
    order: int = 8
    adaptive: bool = True
    rtol: float = 1e-10
    atol: float = 1e-12
    backend: str = "auto"
    backends: ClassVar[tuple[str, ...]] = ("auto", "compiled", "scipy")
    max_steps: int = 10_000_000

    def __post_init__(self) -> None:
        for key in ("rtol", "atol"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidInputError(f"{key}={v!r} must be a positive finite tolerance.")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise InvalidInputError(f"max_steps={self.max_steps!r} must be an integer >= 1.")
        self._check_backend()


SOLVERS: dict[str, type[Solver]] = {"rk4": RK4, "dop853": DOP853}

#: Method name -> (solver class, backend).
METHODS: dict[str, tuple[type[Solver], str]] = {
    "rk4": (RK4, "auto"),
    "rk4-compiled": (RK4, "compiled"),
    "rk4-python": (RK4, "python"),
    "dop853": (DOP853, "auto"),
    "dop853-compiled": (DOP853, "compiled"),
    "dop853-scipy": (DOP853, "scipy"),
}


def get_solver(method: str | Solver, **options: float) -> Solver:
    """Solver instance from a method name (see :data:`METHODS`) or pass an instance through.

    ``"rk4"`` and ``"dop853"`` use the compiled solvers where the model and controller
    allow it; ``"rk4-python"`` and ``"dop853-scipy"`` are the pure-Python references.
    ``options`` (``rtol``, ``atol``; ``None`` values are ignored) go to DOP853.
    """
    if isinstance(method, Solver):
        return method
    key = str(method).lower()
    if key not in METHODS:
        raise InvalidInputError(f"method={method!r} is not a known solver; choose one of {', '.join(METHODS)}.")
    cls, backend = METHODS[key]
    if cls is RK4:
        return RK4(name=key, backend=backend)
    opts = {k: v for k, v in options.items() if v is not None}
    return cls(name=key, backend=backend, **opts)
