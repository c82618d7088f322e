"""An independent NumPy Radau IIA (order 5) for stiff models: the plain 3n-system cross-check.

The solver to use is the compiled :class:`appell.simulate.solvers.radau.Radau`
(``simulate(..., method="radau")``, issue #14 item 4): Hairer & Wanner's RADAU5 with the
transformed real/complex Newton systems, the embedded error estimate and the predictive
step-size control, as scipy's ``Radau``. This module keeps the first draft as a second,
independently written route to the same collocation solutions: the three-stage Radau IIA
method (Hairer & Wanner, *Solving Ordinary Differential Equations II*, 2nd ed., 1996,
section IV.5; order 5, L-stable, stiffly accurate) for any ``f(t, x)`` and its Jacobian
``jac(t, x)``, with the untransformed 3n x 3n Newton system and step doubling instead of
the embedded estimate. The tests compare the compiled solver with it.

Each step solves the stage equations ``Z = h (A ⊗ I) F(x + Z)`` by simplified Newton
iterations with the Jacobian at the start of the step, and the step size is controlled by
step doubling (Richardson estimate ``|x_h - x_{h/2,h/2}| / (2^5 - 1)``). The step lands
exactly on the requested output times.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from appell.errors import InvalidInputError
from appell.simulate.solvers.radau import RADAU_A, RADAU_C

__all__ = ["RADAU_A", "RADAU_C", "radau5"]


def _step(
    f: Callable[[float, np.ndarray], np.ndarray],
    J: np.ndarray,
    t: float,
    x: np.ndarray,
    h: float,
    tol: float,
    max_newton: int,
) -> np.ndarray | None:
    """One Radau IIA step of size ``h`` from ``(t, x)``; ``None`` when Newton does not converge."""
    from scipy.linalg import lu_factor, lu_solve

    n = len(x)
    lu = lu_factor(np.eye(3 * n) - h * np.kron(RADAU_A, J))
    Z = np.zeros(3 * n)
    last = math.inf
    for _ in range(max_newton):
        F = np.concatenate([f(t + RADAU_C[i] * h, x + Z[i * n : (i + 1) * n]) for i in range(3)])
        if not np.all(np.isfinite(F)):
            return None
        residual = -Z + h * (np.kron(RADAU_A, np.eye(n)) @ F)
        dZ = lu_solve(lu, residual)
        Z = Z + dZ
        size = float(np.max(np.abs(dZ)))
        if size <= tol:
            return x + Z[2 * n :]
        if size > 2.0 * last:  # diverging
            return None
        last = size
    return None


def radau5(
    f: Callable[[float, np.ndarray], np.ndarray],
    jac: Callable[[float, np.ndarray], np.ndarray],
    t_span: tuple[float, float],
    x0: Any,
    *,
    t_eval: Any = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    h0: float | None = None,
    max_steps: int = 200_000,
    max_newton: int = 12,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate ``x' = f(t, x)`` with the three-stage Radau IIA method.

    Parameters
    ----------
    f : callable
        ``f(t, x) -> ndarray (n,)``.
    jac : callable
        ``jac(t, x) -> ndarray (n, n)``, the exact Jacobian (e.g. ``Model.jacobian``).
    t_span : (float, float)
        Start and end time (s), ``t1 > t0``.
    x0 : array_like, shape (n,)
    t_eval : array_like, optional
        Increasing output times within ``t_span`` (default: both ends).
    rtol, atol : float
        Tolerances of the step-doubling error estimate.
    h0 : float, optional
        First step (default: 1e-6 of the span).
    max_steps : int
        Refuse to take more steps than this.
    max_newton : int
        Simplified Newton iterations per stage solve.

    Returns
    -------
    t : ndarray, shape (K,)
    x : ndarray, shape (K, n)

    Raises
    ------
    InvalidInputError
        For a bad span, tolerance or output time, or when the step size underflows.
    """
    t0, t1 = (float(v) for v in t_span)
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise InvalidInputError(f"t_span={t_span!r} must be two finite times with t1 > t0.")
    if not (rtol > 0 and atol > 0):
        raise InvalidInputError(f"rtol={rtol!r}, atol={atol!r} must both be positive.")
    x = np.asarray(x0, dtype=float).copy()
    outs = np.array([t0, t1] if t_eval is None else t_eval, dtype=float)
    if outs.ndim != 1 or np.any(np.diff(outs) < 0) or outs[0] < t0 or outs[-1] > t1:
        raise InvalidInputError("t_eval must be increasing times inside t_span.")
    h = (t1 - t0) * 1e-6 if h0 is None else float(h0)
    newton_tol = 0.01 * (atol + rtol * float(np.max(np.abs(x))))
    t = t0
    ts, xs = [], []
    k = 0
    while k < len(outs) and outs[k] <= t0:
        ts.append(outs[k])
        xs.append(x.copy())
        k += 1
    steps = 0
    while k < len(outs):
        if steps >= max_steps:
            raise InvalidInputError(f"radau5 took max_steps={max_steps} steps before t={outs[k]:g}; raise it.")
        target = outs[k]
        h_try = min(h, target - t)
        shortened = h_try < h  # cut to land on an output time
        J = jac(t, x)
        full = _step(f, J, t, x, h_try, newton_tol, max_newton)
        half = _step(f, J, t, x, h_try / 2, newton_tol, max_newton)
        two = None
        if half is not None:
            two = _step(f, jac(t + h_try / 2, half), t + h_try / 2, half, h_try / 2, newton_tol, max_newton)
        steps += 1
        if full is None or two is None:
            h = h_try / 4
        else:
            scale = atol + rtol * np.maximum(np.abs(x), np.abs(two))
            err = float(np.max(np.abs(two - full) / scale)) / 31.0
            accepted = err <= 1.0
            if accepted:
                t = target if shortened or h_try == target - t else t + h_try
                x = two
                while k < len(outs) and outs[k] <= t:
                    ts.append(outs[k])
                    xs.append(x.copy())
                    k += 1
            factor = 0.9 * err ** (-1.0 / 6.0) if err > 0 else 4.0
            h_new = h_try * min(4.0, max(0.2, factor))
            h = max(h_new, h) if accepted and shortened else h_new
        if h < 1e-14 * max(1.0, abs(t)):
            raise InvalidInputError(f"radau5: the step size underflowed at t={t:g}; the problem may be singular.")
    return np.array(ts), np.array(xs)
