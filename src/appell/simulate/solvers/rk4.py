"""Classical fourth-order Runge–Kutta with a fixed step (the paper's choice, section 4.3).

Tableau ``c = (0, 1/2, 1/2, 1)``, ``b = (1, 2, 2, 1) / 6``: an
:class:`~appell.simulate.solvers.tableau.ExplicitRungeKutta` whose scalar kernel is the
shared fixed-step loops generated for this tableau (one run, and blocks of runs in SIMD lanes).
The Python reference
(:meth:`ExplicitRungeKutta.step` in the loop of :meth:`Solver.reference_run`) and the numba
kernel take the same steps, save the same samples and stop on the same step of the fall
event, so the two agree to rounding (1e-10 over thousands of steps).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from appell.simulate.solvers.base import register
from appell.simulate.solvers.tableau import ExplicitRungeKutta

__all__ = ["RK4"]


@register
@dataclass(frozen=True)
class RK4(ExplicitRungeKutta):
    """Classical fourth-order Runge–Kutta with a fixed step: its tableau on the shared loop.

    The scalar kernel (``solver_core``) and the lane kernel of final-state batches
    (``solve_lanes``) are the fixed-step loops of :mod:`.loops` generated for this tableau.

    Parameters
    ----------
    name : str
        Method name recorded in the solution (``"rk4"``, ``"rk4-python"``, ...).
    backend : {"auto", "compiled", "python"}
        Compiled loop when available (``"auto"``), always compiled, or the NumPy loop.
    """

    name: str = "rk4"
    backend: str = "auto"
    c: tuple[float, ...] = (0.0, 0.5, 0.5, 1.0)
    a: tuple[tuple[float, ...], ...] = ((), (0.5,), (0.0, 0.5), (0.0, 0.0, 1.0))
    b: tuple[float, ...] = (1 / 6, 1 / 3, 1 / 3, 1 / 6)
    order: int = 4  # type: ignore[misc]  # a field of ExplicitRungeKutta
    reference: ClassVar[str] = "python"
