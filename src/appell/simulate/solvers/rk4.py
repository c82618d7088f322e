"""Classical fourth-order Runge–Kutta with a fixed step (the paper's choice, section 4.3).

Tableau ``c = (0, 1/2, 1/2, 1)``, ``b = (1, 2, 2, 1) / 6``. The Python reference
(:meth:`RK4.step` in the loop of :meth:`Solver.reference_run`) and the numba kernel take
the same steps, save the same samples and stop on the same step of the fall event, so the
two agree to rounding (1e-10 over thousands of steps).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from appell.simulate.solvers.base import Solver, VectorField, register

__all__ = ["RK4"]

_KERNEL = '''
@njit(**_JIT)
def solver_core(x0, p, g, t_final, dt, grid, save_every, opts, fall_idx, fall, store,
                T, X, U, xf, uf, xdf, istat, fstat, peak, metrics):
    """Fixed-step classical RK4 of the closed loop with the fall event; returns #saved."""
    n = N_STATES
    m = N_INPUTS
    n_steps = np.int64(opts[0])
    x = x0.copy()
    xn = np.empty(n)
    tmp = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    u = np.empty(m)
    c = np.empty(m)
    pw = np.zeros(2)
    h2 = dt / 2
    h6 = dt / 6
    status = 0
    done = 0
    nfev = 0
    t_end = 0.0
    for i in range(fstat.shape[0]):
        fstat[i] = 0.0
    control(0.0, x, p, g, u)
    j = 0
    if store:
        j = _save(j, 0.0, x, p, g, u, T, X, U)
    if metrics:
        for i in range(peak.shape[0]):
            peak[i] = 0.0
        _update_metrics(x, u, p, c, peak, 0.0, pw, fstat)
    for k in range(1, n_steps + 1):
        t_prev = (k - 1) * dt
        control(t_prev, x, p, g, u)
        rhs(x, u, p, k1)
        for i in range(n):
            tmp[i] = x[i] + h2 * k1[i]
        control(t_prev + h2, tmp, p, g, u)
        rhs(tmp, u, p, k2)
        for i in range(n):
            tmp[i] = x[i] + h2 * k2[i]
        control(t_prev + h2, tmp, p, g, u)
        rhs(tmp, u, p, k3)
        for i in range(n):
            tmp[i] = x[i] + dt * k3[i]
        control(t_prev + dt, tmp, p, g, u)
        rhs(tmp, u, p, k4)
        nfev += 4
        acc = 0.0
        for i in range(n):
            v = x[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])
            xn[i] = v
            acc += v - v
        t_new = k * dt
        if not (acc == 0.0):  # a NaN or an infinity in the new state
            status = 2
            if store and T[j - 1] != t_prev:
                j = _save(j, t_prev, x, p, g, u, T, X, U)
            break
        for i in range(n):
            x[i] = xn[i]
        done = k
        t_end = t_new
        if metrics:
            control(t_new, x, p, g, u)
            _update_metrics(x, u, p, c, peak, dt, pw, fstat)
        fell = _fell(x, fall_idx, fall)
        if store and (fell or k % save_every == 0 or k == n_steps):
            j = _save(j, t_new, x, p, g, u, T, X, U)
        if fell:
            status = 1
            break
    _finish(t_end, x, p, g, xf, uf, xdf)
    istat[0] = status
    istat[1] = done
    istat[2] = 0
    istat[3] = nfev
    istat[4] = 0
    fstat[0] = t_end
    return j
'''


@register
@dataclass(frozen=True)
class RK4(Solver):
    """Classical fourth-order Runge–Kutta with a fixed step.

    Parameters
    ----------
    name : str
        Method name recorded in the solution (``"rk4"``, ``"rk4-python"``, ...).
    backend : {"auto", "compiled", "python"}
        Compiled loop when available (``"auto"``), always compiled, or the NumPy loop.
    """

    name: str = "rk4"
    backend: str = "auto"
    order: ClassVar[int] = 4
    adaptive: ClassVar[bool] = False
    reference: ClassVar[str] = "python"
    kernel_source: ClassVar[str] = _KERNEL
    #: Butcher tableau.
    c: ClassVar[tuple[float, ...]] = (0.0, 0.5, 0.5, 1.0)
    b: ClassVar[tuple[float, ...]] = (1 / 6, 1 / 3, 1 / 3, 1 / 6)

    @staticmethod
    def step(f: VectorField, t: float, x: np.ndarray, dt: float) -> np.ndarray:
        """One step of size ``dt`` from ``(t, x)``."""
        k1 = f(t, x)
        k2 = f(t + dt / 2, x + dt / 2 * k1)
        k3 = f(t + dt / 2, x + dt / 2 * k2)
        k4 = f(t + dt, x + dt * k3)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
