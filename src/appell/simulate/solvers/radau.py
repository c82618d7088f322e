"""Radau IIA of order 5 (Hairer & Wanner's RADAU5), compiled, for stiff models (issue #14, item 4).

The three-stage Radau IIA collocation method (Hairer & Wanner, *Solving Ordinary
Differential Equations II*, 2nd ed., 1996, section IV.8) is L-stable and stiffly
accurate, so the fast tyre modes of the slipping unicycle (``~ -K/(m V)``, 1e4–1e6 1/s
for the stiffened tyres of :func:`appell.models.tyre.scale_stiffness`) are damped at any
step size and the step follows the slow motion only. The kernel is the algorithm of
``scipy.integrate.solve_ivp(method="Radau")`` step for step:

* the stage equations are solved by simplified Newton iterations in the transformed
  variables ``W = T^-1 Z`` — one real n x n system ``(mu_r/h I - J)`` and one complex
  n x n system ``(mu_c/h I - J)`` instead of the plain 3n x 3n one, each factorised once
  by the kernels' one LU with partial pivoting (:mod:`appell.mechanics.linsolve`) and
  reused across iterations, steps and rejections;
* the embedded error estimate ``(mu_r/h I - J)^-1 (f + (E Z)/h)`` (with one more filtered
  evaluation after a rejection), the predictive (Gustafsson) step-size controller and
  scipy's rule for keeping ``h`` (and the LU) when the change would be below 20 %;
* the Jacobian is taken by forward differences of the closed loop ``x' = f(x, k(t, x))``
  inside the kernel (``delta_j = sqrt(eps max(1e-5, |x_j|))``, as the Fortran RADAU5) and
  re-evaluated only when Newton converged slowly (rate > 1e-3 after more than two
  iterations) or failed. Finite differences, not the model's exact Jacobian, because the
  Jacobian needed is that of the closed loop: the compiled controller kernels
  (:meth:`appell.control.base.Controller.kernel`) have no derivative, and for n = 16 the
  n evaluations per Jacobian are a small part of a step's cost when it is reused;
* saving on the grid of :class:`~appell.simulate.saving.SaveAt` (the convention of the
  DOP853 kernel) uses the collocation polynomial of the step (order 3 dense output, the
  one scipy's ``RadauDenseOutput`` evaluates; exact where a step ends on a grid time),
  and the fall event is located on it by bisection.

The reference backend (``"radau-scipy"``) is scipy's ``Radau`` on the same closed-loop
field with scipy's finite-difference Jacobian; :func:`appell.analysis.stiff_limit.stiff_reference`
runs scipy's ``Radau`` / ``BDF`` with the model's exact Jacobian instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from appell.mechanics.linsolve import LU_SOURCE
from appell.simulate.solvers.base import ADAPTIVE_KERNELS, register
from appell.simulate.solvers.dop853 import AdaptiveSolver

if TYPE_CHECKING:  # pragma: no cover
    pass

__all__ = [
    "MU_COMPLEX",
    "MU_REAL",
    "RADAU_A",
    "RADAU_C",
    "RADAU_E",
    "RADAU_P",
    "RADAU_T",
    "RADAU_TI",
    "Radau",
    "radau_constants_source",
]

_S6 = math.sqrt(6.0)
#: Butcher matrix of the three-stage Radau IIA method (Hairer & Wanner 1996, Table IV.5.6).
RADAU_A = np.array(
    [
        [(88 - 7 * _S6) / 360, (296 - 169 * _S6) / 1800, (-2 + 3 * _S6) / 225],
        [(296 + 169 * _S6) / 1800, (88 + 7 * _S6) / 360, (-2 - 3 * _S6) / 225],
        [(16 - _S6) / 36, (16 + _S6) / 36, 1 / 9],
    ]
)
#: Its nodes; the last stage is the step's end (stiffly accurate: b = last row of A).
RADAU_C = np.array([(4 - _S6) / 10, (4 + _S6) / 10, 1.0])
#: Weights of the embedded error estimate ``(E . Z) / h`` (Hairer & Wanner, eq. IV.8.20).
RADAU_E = np.array([-13 - 7 * _S6, -13 + 7 * _S6, -1.0]) / 3
#: Real eigenvalue and complex eigenvalue of ``A^-1`` (the transformed Newton systems).
MU_REAL = 3 + 3 ** (2 / 3) - 3 ** (1 / 3)
MU_COMPLEX = complex(3 + 0.5 * (3 ** (1 / 3) - 3 ** (2 / 3)), -0.5 * (3 ** (5 / 6) + 3 ** (7 / 6)))
#: ``A^-1 = T diag(mu_r, [[a, -b], [b, a]]) T^-1`` (the transformation of RADAU5, as scipy).
RADAU_T = np.array(
    [
        [0.09443876248897524, -0.14125529502095421, 0.03002919410514742],
        [0.25021312296533332, 0.20412935229379994, -0.38294211275726192],
        [1.0, 1.0, 0.0],
    ]
)
RADAU_TI = np.array(
    [
        [4.17871859155190428, 0.32768282076106237, 0.52337644549944951],
        [-4.17871859155190428, -0.32768282076106237, 0.47662355450055044],
        [0.50287263494578682, -2.57192694985560522, 0.59603920482822492],
    ]
)
#: Collocation polynomial of a step: ``x(t + s h) = x + Z^T P [s, s^2, s^3]``.
RADAU_P = np.array(
    [
        [13 / 3 + 7 * _S6 / 3, -23 / 3 - 22 * _S6 / 3, 10 / 3 + 5 * _S6],
        [13 / 3 - 7 * _S6 / 3, -23 / 3 + 22 * _S6 / 3, 10 / 3 - 5 * _S6],
        [1 / 3, -8 / 3, 10 / 3],
    ]
)


def _array_literal(name: str, arr: np.ndarray) -> str:
    values = ", ".join(repr(float(v)) for v in np.asarray(arr, dtype=float).ravel())
    return f"{name} = np.array([{values}]).reshape({tuple(np.shape(arr))!r})\n"


def radau_constants_source() -> str:
    """The method's constants as numba-readable module globals (``RAD_*``)."""
    return (
        "".join(
            _array_literal(name, arr)
            for name, arr in (
                ("RAD_C", RADAU_C),
                ("RAD_E", RADAU_E),
                ("RAD_T", RADAU_T),
                ("RAD_TI", RADAU_TI),
                ("RAD_P", RADAU_P),
            )
        )
        + f"RAD_MU_REAL = {MU_REAL!r}\n"
        + f"RAD_MU_CR = {MU_COMPLEX.real!r}\n"
        + f"RAD_MU_CI = {MU_COMPLEX.imag!r}\n"
    )


_KERNEL = '''

@njit(**(_JIT | _INNER))
def _rad_norm(v, scale):
    s = 0.0
    for i in range(v.shape[0]):
        w = v[i] / scale[i]
        s += w * w
    return sqrt(s / v.shape[0])


@njit(**(_JIT | _INNER))
def _rad_jacobian(t, y, f0, p, g, u, J, tmp, ftmp):
    """Forward-difference Jacobian of the closed loop at (t, y) (f0 = its field there)."""
    n = N_STATES
    for i in range(n):
        tmp[i] = y[i]
    for j in range(n):
        yj = y[j]
        tmp[j] = yj + sqrt(2.220446049250313e-16 * max(1e-5, abs(yj)))
        d = tmp[j] - yj  # the increment actually represented
        control(t, tmp, p, g, u)
        rhs(tmp, u, p, ftmp)
        for i in range(n):
            J[i, j] = (ftmp[i] - f0[i]) / d
        tmp[j] = yj


@njit(**(_JIT | _INNER))
def _rad_factor(J, h, LUr, pr, LUc, pc):
    """LU factors of mu_r/h I - J and mu_c/h I - J; False when one is singular."""
    n = N_STATES
    mr = RAD_MU_REAL / h
    mc = complex(RAD_MU_CR, RAD_MU_CI) / h
    for i in range(n):
        for j in range(n):
            LUr[i, j] = -J[i, j]
            LUc[i, j] = -J[i, j]
        LUr[i, i] += mr
        LUc[i, i] += mc
    _lu_factor(LUr, pr)
    _lu_factor(LUc, pc)
    return not (_lu_singular(LUr) or _lu_singular(LUc))


@njit(**(_JIT | _INNER))
def _rad_newton(t, y, h, Z, W, F, dW, scale, tol, LUr, pr, LUc, pc, p, g, u, tmp, br, bc):
    """Simplified Newton for the collocation system (scipy's solve_collocation_system).

    Z (3, n) holds the initial guess and the solution. Returns (converged, iterations, rate).
    """
    n = N_STATES
    maxiter = 6
    mr = RAD_MU_REAL / h
    mc = complex(RAD_MU_CR, RAD_MU_CI) / h
    for r in range(3):
        for i in range(n):
            W[r, i] = RAD_TI[r, 0] * Z[0, i] + RAD_TI[r, 1] * Z[1, i] + RAD_TI[r, 2] * Z[2, i]
    norm_old = -1.0
    rate = -1.0
    converged = False
    k = 0
    for k in range(maxiter):
        finite = True
        for r in range(3):
            for i in range(n):
                tmp[i] = y[i] + Z[r, i]
            control(t + RAD_C[r] * h, tmp, p, g, u)
            rhs(tmp, u, p, F[r])
            for i in range(n):
                if not (F[r, i] - F[r, i] == 0.0):
                    finite = False
        if not finite:
            break
        for i in range(n):
            br[i] = RAD_TI[0, 0] * F[0, i] + RAD_TI[0, 1] * F[1, i] + RAD_TI[0, 2] * F[2, i] - mr * W[0, i]
            re = RAD_TI[1, 0] * F[0, i] + RAD_TI[1, 1] * F[1, i] + RAD_TI[1, 2] * F[2, i]
            im = RAD_TI[2, 0] * F[0, i] + RAD_TI[2, 1] * F[1, i] + RAD_TI[2, 2] * F[2, i]
            bc[i] = complex(re, im) - mc * complex(W[1, i], W[2, i])
        _lu_solve(LUr, pr, br)
        _lu_solve(LUc, pc, bc)
        s = 0.0
        for i in range(n):
            dW[0, i] = br[i]
            dW[1, i] = bc[i].real
            dW[2, i] = bc[i].imag
            for r in range(3):
                w = dW[r, i] / scale[i]
                s += w * w
        dnorm = sqrt(s / (3 * n))
        if norm_old >= 0.0:
            rate = dnorm / norm_old
        if rate >= 0.0 and (rate >= 1.0 or rate ** (maxiter - k) / (1.0 - rate) * dnorm > tol):
            break
        for r in range(3):
            for i in range(n):
                W[r, i] += dW[r, i]
        for r in range(3):
            for i in range(n):
                Z[r, i] = RAD_T[r, 0] * W[0, i] + RAD_T[r, 1] * W[1, i] + RAD_T[r, 2] * W[2, i]
        if dnorm == 0.0 or (rate >= 0.0 and rate / (1.0 - rate) * dnorm < tol):
            converged = True
            break
        norm_old = dnorm
    return converged, k + 1, rate


@njit(**(_JIT | _INNER))
def _rad_eval(Q, y, s, out):
    """Collocation polynomial of the last step at fraction s: y + Q [s, s^2, s^3]."""
    for i in range(N_STATES):
        out[i] = y[i] + s * (Q[i, 0] + s * (Q[i, 1] + s * Q[i, 2]))


@njit(**(_JIT | _INNER))
def _rad_dense(Z, Q):
    for i in range(N_STATES):
        for k in range(3):
            Q[i, k] = Z[0, i] * RAD_P[0, k] + Z[1, i] * RAD_P[1, k] + Z[2, i] * RAD_P[2, k]


@njit(**(_JIT | _INNER))
def _rad_factor_of(h_abs, h_abs_old, err, err_old):
    """Predictive step-size factor (Gustafsson), as scipy's predict_factor; err_old < 0: none."""
    if err_old < 0.0 or h_abs_old < 0.0 or err == 0.0:
        multiplier = 1.0
    else:
        multiplier = h_abs / h_abs_old * (err_old / err) ** 0.25
    if err == 0.0:
        return np.inf
    return min(1.0, multiplier) * err ** -0.25


@njit(**_JIT)
def solver_core(x0, p, g, t_final, dt, grid, save_every, opts, fall_idx, fall, store,
                T, X, U, xf, uf, xdf, istat, fstat, peak, metrics):
    """Radau IIA (order 5) with the step control of scipy's Radau (Hairer & Wanner's RADAU5).

    opts = (rtol, atol, max_steps). States are saved at the times ``grid`` (the step's
    collocation polynomial, or exact where a step ends on them); the fall event is located
    on the polynomial by bisection. Returns #saved.
    """
    n = N_STATES
    m = N_INPUTS
    rtol = opts[0]
    atol = opts[1]
    max_steps = np.int64(opts[2])
    eps = 2.220446049250313e-16
    newton_tol = max(10.0 * eps / rtol, min(0.03, sqrt(rtol)))
    y = x0.copy()
    ynew = np.empty(n)
    f = np.empty(n)
    fnew = np.empty(n)
    tmp = np.empty(n)
    ftmp = np.empty(n)
    yk = np.empty(n)
    scale = np.empty(n)
    err_v = np.empty(n)
    ze = np.empty(n)
    J = np.empty((n, n))
    LUr = np.empty((n, n))
    LUc = np.empty((n, n), dtype=np.complex128)
    pr = np.zeros(n, dtype=np.int64)
    pc = np.zeros(n, dtype=np.int64)
    br = np.empty(n)
    bc = np.empty(n, dtype=np.complex128)
    Z = np.zeros((3, n))
    W = np.empty((3, n))
    F = np.empty((3, n))
    dW = np.empty((3, n))
    Q = np.zeros((n, 3))
    Qold = np.zeros((n, 3))
    yold = np.empty(n)
    u = np.empty(m)
    c = np.empty(m)
    pw = np.zeros(2)
    status = 0
    reason = 0
    n_acc = 0
    n_rej = 0
    nfev = 0
    t = 0.0
    n_grid = grid.shape[0]
    j, jg = _adaptive_start(y, p, g, u, c, peak, pw, fstat, metrics, grid, store, T, X, U)
    control(0.0, y, p, g, u)
    rhs(y, u, p, f)
    nfev += 1
    # initial step (Hairer, Norsett, Wanner I, II.4, with the error order 3 as scipy's Radau)
    for i in range(n):
        scale[i] = atol + abs(y[i]) * rtol
    d0 = _rad_norm(y, scale)
    d1 = _rad_norm(f, scale)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, t_final)
    for i in range(n):
        tmp[i] = y[i] + h0 * f[i]
    control(h0, tmp, p, g, u)
    rhs(tmp, u, p, fnew)
    nfev += 1
    for i in range(n):
        yk[i] = fnew[i] - f[i]
    d2 = _rad_norm(yk, scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** 0.25
    h_abs = min(100 * h0, h1, t_final)
    h_abs_prev = -1.0  # scipy's h_abs_old (the step size proposed before the last step)
    err_prev = -1.0
    _rad_jacobian(0.0, y, f, p, g, u, J, tmp, ftmp)
    nfev += n
    current_jac = True
    have_lu = False
    have_dense = False
    h_old = 1.0
    t_old = 0.0
    err_norm = 0.0
    n_iter = 0
    rate = -1.0
    while t < t_final:
        if n_acc >= max_steps:
            status = 2
            reason = 2
            break
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        h_abs_start = h_abs
        if h_abs < min_step:
            h_abs = min_step
            h_abs_old = -1.0
            err_old = -1.0
        else:
            h_abs_old = h_abs_prev
            err_old = err_prev
        rejected = False
        accepted = False
        h = 0.0
        t_new = t
        safety = 0.9
        while not accepted:
            if h_abs < min_step:
                break
            t_new = t + h_abs
            if t_new > t_final:
                t_new = t_final
            h = t_new - t
            h_abs = abs(h)
            # initial guess: the previous step's collocation polynomial extrapolated
            for r in range(3):
                if have_dense:
                    _rad_eval(Qold, yold, (t + h * RAD_C[r] - t_old) / h_old, tmp)
                    for i in range(n):
                        Z[r, i] = tmp[i] - y[i]
                else:
                    for i in range(n):
                        Z[r, i] = 0.0
            for i in range(n):
                scale[i] = atol + abs(y[i]) * rtol
            converged = False
            while not converged:
                if not have_lu:
                    have_lu = _rad_factor(J, h, LUr, pr, LUc, pc)
                if have_lu:
                    converged, n_iter, rate = _rad_newton(
                        t, y, h, Z, W, F, dW, scale, newton_tol, LUr, pr, LUc, pc, p, g, u, tmp, br, bc
                    )
                    nfev += 3 * n_iter
                if not converged:
                    if current_jac:
                        break
                    _rad_jacobian(t, y, f, p, g, u, J, tmp, ftmp)
                    nfev += n
                    current_jac = True
                    have_lu = False
            if not converged:
                h_abs *= 0.5
                have_lu = False
                n_rej += 1
                continue
            for i in range(n):
                ynew[i] = y[i] + Z[2, i]
                ze[i] = (RAD_E[0] * Z[0, i] + RAD_E[1] * Z[1, i] + RAD_E[2] * Z[2, i]) / h
                err_v[i] = f[i] + ze[i]
            _lu_solve(LUr, pr, err_v)
            for i in range(n):
                scale[i] = atol + max(abs(y[i]), abs(ynew[i])) * rtol
            err_norm = _rad_norm(err_v, scale)
            safety = 0.9 * 13.0 / (12.0 + n_iter)
            if rejected and err_norm > 1.0:
                # filtered estimate after a rejection (Hairer & Wanner IV.8, as scipy)
                for i in range(n):
                    tmp[i] = y[i] + err_v[i]
                control(t, tmp, p, g, u)
                rhs(tmp, u, p, ftmp)
                nfev += 1
                for i in range(n):
                    err_v[i] = ftmp[i] + ze[i]
                _lu_solve(LUr, pr, err_v)
                err_norm = _rad_norm(err_v, scale)
            if not (err_norm <= 1.0):
                if not (err_norm - err_norm == 0.0):
                    err_norm = 1e300
                factor = _rad_factor_of(h_abs, h_abs_old, err_norm, err_old)
                h_abs *= max(0.2, safety * factor)
                have_lu = False
                rejected = True
                n_rej += 1
            else:
                accepted = True
        if not accepted:
            status = 2
            reason = 1
            break
        n_acc += 1
        recompute_jac = n_iter > 2 and rate > 1e-3
        factor = _rad_factor_of(h_abs, h_abs_old, err_norm, err_old)
        factor = min(10.0, safety * factor)
        if not recompute_jac and factor < 1.2:
            factor = 1.0
        else:
            have_lu = False
        control(t_new, ynew, p, g, u)
        rhs(ynew, u, p, fnew)
        nfev += 1
        finite = True
        for i in range(n):
            if not (ynew[i] - ynew[i] == 0.0 and fnew[i] - fnew[i] == 0.0):
                finite = False
        if not finite:
            status = 2
            break
        _rad_dense(Z, Q)
        fell = _fell(ynew, fall_idx, fall)
        s_ev = 1.0
        if fell:
            lo = 0.0
            hi = 1.0
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid <= lo or mid >= hi:
                    break
                _rad_eval(Q, y, mid, tmp)
                if _fell(tmp, fall_idx, fall):
                    hi = mid
                else:
                    lo = mid
            s_ev = hi
        t_stop = t + s_ev * h if fell else t_new
        while jg < n_grid and grid[jg] <= t_stop:
            if store:
                if grid[jg] == t_new:
                    for i in range(n):
                        yk[i] = ynew[i]
                else:
                    _rad_eval(Q, y, (grid[jg] - t) / h, yk)
                j = _save(j, grid[jg], yk, p, g, u, T, X, U)
            jg += 1
        if fell:
            if s_ev < 1.0:
                _rad_eval(Q, y, s_ev, ynew)
            j = _adaptive_fall(j, t_stop, ynew, s_ev * h, p, g, u, c, peak, pw, fstat, metrics, store, T, X, U)
            for i in range(n):
                y[i] = ynew[i]
            t = t_stop
            status = 1
            break
        if metrics:
            control(t_new, ynew, p, g, u)
            _update_metrics(ynew, u, p, c, peak, h, pw, fstat)
        if recompute_jac:
            _rad_jacobian(t_new, ynew, fnew, p, g, u, J, tmp, ftmp)
            nfev += n
            current_jac = True
        else:
            current_jac = False
        # scipy keeps the step size proposed before this step as h_abs_old
        h_abs_prev = h_abs_start
        err_prev = err_norm
        h_abs = h_abs * factor
        for i in range(n):
            yold[i] = y[i]
            for k in range(3):
                Qold[i, k] = Q[i, k]
        t_old = t
        h_old = h
        have_dense = True
        t = t_new
        for i in range(n):
            y[i] = ynew[i]
            f[i] = fnew[i]
    return _adaptive_end(status, reason, n_acc, n_rej, nfev, j, jg, grid, t, y, p, g, u, store, T, X, U,
                         xf, uf, xdf, istat, fstat)
'''


@register
@dataclass(frozen=True)
class Radau(AdaptiveSolver):
    """Radau IIA of order 5 with the step control of Hairer & Wanner's RADAU5 (as scipy's Radau).

    L-stable and stiffly accurate: for the stiff tyre-contact unicycle (issue #14), whose
    explicit integration is bounded by the fastest tyre mode.

    Parameters
    ----------
    name : str
        Method name recorded in the solution.
    rtol, atol : float
        Relative and absolute tolerances of the embedded error estimate.
    backend : {"auto", "compiled", "scipy"}
        Compiled solver when available (``"auto"``), always compiled, or scipy's ``Radau``.
    max_steps : int
        Limit on accepted steps of the compiled solver (the run ends ``"non-finite"`` with
        a message when it is reached).

    Notes
    -----
    The run statistics count a step halved after a failed Newton iteration as rejected,
    and the finite-difference Jacobians in ``n_fev`` (``n`` evaluations each).
    """

    name: str = "radau"
    backend: str = "auto"
    rtol: float = 1e-8
    atol: float = 1e-10
    max_steps: int = 10_000_000
    order: ClassVar[int] = 5
    scipy_method: ClassVar[str] = "Radau"
    kernel_source: ClassVar[str] = _KERNEL

    def kernel(self) -> str:
        """The kernel source with the method's constants, the shared adaptive helpers and the LU prepended."""
        return radau_constants_source() + ADAPTIVE_KERNELS + LU_SOURCE + self.kernel_source
