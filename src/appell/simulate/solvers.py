"""Time integrators, kept separate from the vector field.

:class:`RK4` is the paper's fixed-step classical Runge–Kutta method (section 4.3);
:class:`DOP853` wraps scipy's adaptive Dormand–Prince 8(5,3) for comparison.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from appell.errors import InvalidInputError

__all__ = ["DOP853", "RK4", "SOLVERS", "Solver", "get_solver"]

VectorField = Callable[[float, np.ndarray], np.ndarray]


class Solver:
    """Base class: a named integration method with an order."""

    name: str = ""
    order: int = 0
    adaptive: bool = False


@dataclass(frozen=True)
class RK4(Solver):
    """Classical fourth-order Runge–Kutta with a fixed step."""

    name: str = "rk4"
    order: int = 4
    adaptive: bool = False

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
    """scipy's adaptive Dormand–Prince 8(5,3) (``solve_ivp(method="DOP853")``)."""

    name: str = "dop853"
    order: int = 8
    adaptive: bool = True
    rtol: float = 1e-10
    atol: float = 1e-12

    def __post_init__(self) -> None:
        for key in ("rtol", "atol"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InvalidInputError(f"{key}={v!r} must be a positive finite tolerance.")


SOLVERS: dict[str, type[Solver]] = {"rk4": RK4, "dop853": DOP853}


def get_solver(method: str | Solver, **options: float) -> Solver:
    """Solver instance from a name (``"rk4"``, ``"dop853"``) or pass an instance through."""
    if isinstance(method, Solver):
        return method
    key = str(method).lower()
    if key not in SOLVERS:
        raise InvalidInputError(
            f"method={method!r} is not a known solver; choose one of {', '.join(SOLVERS)}."
        )
    cls = SOLVERS[key]
    if cls is RK4:
        return RK4()
    return cls(**{k: v for k, v in options.items() if v is not None})
