"""Adaptive Dormand–Prince 8(5,3) with the step control of Hairer's DOP853.

The tableau (``A``, ``B``, ``C``, the error weights ``E3``, ``E5`` and the dense-output
coefficients ``D``) is scipy's (:mod:`scipy.integrate._ivp.dop853_coefficients`), written
into the kernel as constants. The compiled kernel follows ``scipy.integrate.solve_ivp(
method="DOP853")`` step by step (same error norm, step-size rule and initial step), saves
at the times of the save grid with the 7th-order continuous extension, and locates the fall
event on it by bisection. The reference backend is scipy itself.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from appell.errors import InvalidInputError
from appell.simulate.solution import FELL, FINISHED, NON_FINITE
from appell.simulate.solvers.base import ADAPTIVE_KERNELS, Solver, VectorField, check_tolerance, register

if TYPE_CHECKING:  # pragma: no cover
    from appell.simulate.events import FallEvent
    from appell.simulate.saving import SaveAt

__all__ = ["DOP853", "AdaptiveSolver", "scipy_reference_run"]


def _array_literal(name: str, arr: np.ndarray) -> str:
    values = ", ".join(repr(float(v)) for v in np.asarray(arr, dtype=float).ravel())
    return f"{name} = np.array([{values}]).reshape({tuple(np.shape(arr))!r})\n"


@functools.cache
def _tableau_source() -> str:
    from scipy.integrate._ivp import dop853_coefficients as dc

    return "".join(
        _array_literal(name, arr)
        for name, arr in (
            ("DOP_A", dc.A),
            ("DOP_B", dc.B),
            ("DOP_C", dc.C),
            ("DOP_E3", dc.E3),
            ("DOP_E5", dc.E5),
            ("DOP_D", dc.D),
        )
    )


_KERNEL = '''

@njit(**_JIT)
def _rms_scaled(a, y, atol, rtol):
    s = 0.0
    for i in range(N_STATES):
        v = a[i] / (atol + abs(y[i]) * rtol)
        s += v * v
    return sqrt(s / N_STATES)


@njit(**_JIT)
def _dop_error(Ks, y, ynew, h, atol, rtol):
    """Error norm of the 5th- and 3rd-order estimates (Hairer's DOP853, as scipy)."""
    n = N_STATES
    e5s = 0.0
    e3s = 0.0
    for i in range(n):
        e5 = 0.0
        e3 = 0.0
        for r in range(13):
            e5 += Ks[r, i] * DOP_E5[r]
            e3 += Ks[r, i] * DOP_E3[r]
        sc = atol + max(abs(y[i]), abs(ynew[i])) * rtol
        e5 /= sc
        e3 /= sc
        e5s += e5 * e5
        e3s += e3 * e3
    if e5s == 0.0 and e3s == 0.0:
        return 0.0
    return abs(h) * e5s / sqrt((e5s + 0.01 * e3s) * n)


@njit(**_JIT)
def _dop_eval(Fd, y, s, out):
    for i in range(N_STATES):
        acc = 0.0
        for q in range(6, -1, -1):
            acc += Fd[q, i]
            if (6 - q) % 2 == 0:
                acc *= s
            else:
                acc *= 1 - s
        out[i] = acc + y[i]


@njit(**_JIT)
def _dop_stages(t, y, f, h, p, g, u, Ks, tmp, ynew, fnew):
    """One DOP853 step: stages K[0..11], the 8th-order solution and K[12] = f(y_new)."""
    n = N_STATES
    for i in range(n):
        Ks[0, i] = f[i]
    for s in range(1, 12):
        for i in range(n):
            acc = 0.0
            for r in range(s):
                acc += Ks[r, i] * DOP_A[s, r]
            tmp[i] = y[i] + acc * h
        control(t + DOP_C[s] * h, tmp, p, g, u)
        rhs(tmp, u, p, Ks[s])
    for i in range(n):
        acc = 0.0
        for r in range(12):
            acc += Ks[r, i] * DOP_B[r]
        ynew[i] = y[i] + h * acc
    control(t + h, ynew, p, g, u)
    rhs(ynew, u, p, fnew)
    for i in range(n):
        Ks[12, i] = fnew[i]


@njit(**_JIT)
def _dop_dense(t, y, ynew, fnew, h, p, g, u, Ks, tmp, Fd):
    """Coefficients of the 7th-order continuous extension over the last step."""
    n = N_STATES
    for s in range(13, 16):
        for i in range(n):
            acc = 0.0
            for r in range(s):
                acc += Ks[r, i] * DOP_A[s, r]
            tmp[i] = y[i] + acc * h
        control(t + DOP_C[s] * h, tmp, p, g, u)
        rhs(tmp, u, p, Ks[s])
    for i in range(n):
        dy = ynew[i] - y[i]
        Fd[0, i] = dy
        Fd[1, i] = h * Ks[0, i] - dy
        Fd[2, i] = 2 * dy - h * (fnew[i] + Ks[0, i])
        for q in range(4):
            acc = 0.0
            for r in range(16):
                acc += DOP_D[q, r] * Ks[r, i]
            Fd[3 + q, i] = h * acc


@njit(**_JIT)
def solver_core(x0, p, g, t_final, dt, grid, save_every, opts, fall_idx, fall, store,
                T, X, U, xf, uf, xdf, istat, fstat, peak, metrics):
    """Adaptive Dormand-Prince 8(5,3) with step control as scipy's DOP853.

    opts = (rtol, atol, max_steps). States are saved at the times ``grid`` (interpolated
    with the 7th-order continuous extension, or exact where a step ends on them); the fall
    event is located on the continuous extension by bisection. Returns #saved.
    """
    n = N_STATES
    m = N_INPUTS
    rtol = opts[0]
    atol = opts[1]
    max_steps = np.int64(opts[2])
    y = x0.copy()
    ynew = np.empty(n)
    f = np.empty(n)
    fnew = np.empty(n)
    tmp = np.empty(n)
    yk = np.empty(n)
    Ks = np.empty((16, n))
    Fd = np.empty((7, n))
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
    # initial step (Hairer, Norsett, Wanner II.4, as scipy's select_initial_step)
    interval = t_final
    d0 = _rms_scaled(y, y, atol, rtol)
    d1 = _rms_scaled(f, y, atol, rtol)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, interval)
    for i in range(n):
        tmp[i] = y[i] + h0 * f[i]
    control(h0, tmp, p, g, u)
    rhs(tmp, u, p, fnew)
    nfev += 1
    for i in range(n):
        yk[i] = fnew[i] - f[i]
    d2 = _rms_scaled(yk, y, atol, rtol) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
    h_abs = min(100 * h0, h1, interval)
    exponent = -1.0 / 8.0
    while t < t_final:
        if n_acc >= max_steps:
            status = 2
            reason = 2
            break
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        accepted = False
        rejected = False
        h = 0.0
        t_new = t
        while not accepted:
            if h_abs < min_step:
                break
            t_new = t + h_abs
            if t_new > t_final:
                t_new = t_final
            h = t_new - t
            h_abs = abs(h)
            _dop_stages(t, y, f, h, p, g, u, Ks, tmp, ynew, fnew)
            nfev += 12
            err = _dop_error(Ks, y, ynew, h, atol, rtol)
            if err < 1.0:
                if err == 0.0:
                    factor = 10.0
                else:
                    factor = min(10.0, 0.9 * err ** exponent)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                factor = 0.9 * err ** exponent
                if not (factor > 0.2):
                    factor = 0.2
                h_abs *= factor
                rejected = True
                n_rej += 1
        if not accepted:
            status = 2
            reason = 1
            break
        n_acc += 1
        finite = True
        for i in range(n):
            if not (ynew[i] - ynew[i] == 0.0):
                finite = False
        if not finite:
            status = 2
            break
        fell = _fell(ynew, fall_idx, fall)
        dense = False
        s_ev = 1.0
        if fell:
            _dop_dense(t, y, ynew, fnew, h, p, g, u, Ks, tmp, Fd)
            nfev += 3
            dense = True
            lo = 0.0
            hi = 1.0
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid <= lo or mid >= hi:
                    break
                _dop_eval(Fd, y, mid, tmp)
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
                    if not dense:
                        _dop_dense(t, y, ynew, fnew, h, p, g, u, Ks, tmp, Fd)
                        nfev += 3
                        dense = True
                    _dop_eval(Fd, y, (grid[jg] - t) / h, yk)
                j = _save(j, grid[jg], yk, p, g, u, T, X, U)
            jg += 1
        if fell:
            if s_ev < 1.0:
                _dop_eval(Fd, y, s_ev, ynew)
            j = _adaptive_fall(j, t_stop, ynew, s_ev * h, p, g, u, c, peak, pw, fstat, metrics, store, T, X, U)
            for i in range(n):
                y[i] = ynew[i]
            t = t_stop
            status = 1
            break
        if metrics:
            control(t_new, ynew, p, g, u)
            _update_metrics(ynew, u, p, c, peak, h, pw, fstat)
        t = t_new
        for i in range(n):
            y[i] = ynew[i]
            f[i] = fnew[i]
    return _adaptive_end(status, reason, n_acc, n_rej, nfev, j, jg, grid, t, y, p, g, u, store, T, X, U,
                         xf, uf, xdf, istat, fstat)
'''


@dataclass(frozen=True)
class AdaptiveSolver(Solver):
    """An adaptive solver with tolerances, a step limit and scipy's ``solve_ivp`` as reference.

    Subclasses set ``scipy_method`` (the ``solve_ivp`` method of the same algorithm), the
    kernel and its constants.
    """

    rtol: float = 1e-10
    atol: float = 1e-12
    max_steps: int = 10_000_000
    adaptive: ClassVar[bool] = True
    reference: ClassVar[str] = "scipy"
    scipy_method: ClassVar[str] = ""

    def __post_init__(self) -> None:
        check_tolerance("rtol", self.rtol)
        check_tolerance("atol", self.atol)
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise InvalidInputError(f"max_steps={self.max_steps!r} must be an integer >= 1.")
        super().__post_init__()

    def kernel_options(self, t_final: float, dt: float) -> np.ndarray:
        """``[rtol, atol, max_steps]``."""
        return np.array([self.rtol, self.atol, float(self.max_steps)])

    def reference_run(
        self, field: VectorField, x0: np.ndarray, t_final: float, dt: float, save: SaveAt, event: FallEvent
    ) -> tuple[np.ndarray, np.ndarray, str, str]:
        """``scipy.integrate.solve_ivp(method=scipy_method)`` on the save grid, with the event."""
        return scipy_reference_run(self.scipy_method, field, x0, t_final, dt, save, event, self.rtol, self.atol)


@register
@dataclass(frozen=True)
class DOP853(AdaptiveSolver):
    """Adaptive Dormand–Prince 8(5,3) with the step control of Hairer's DOP853.

    Parameters
    ----------
    name : str
        Method name recorded in the solution.
    rtol, atol : float
        Relative and absolute tolerances.
    backend : {"auto", "compiled", "scipy"}
        Compiled solver when available (``"auto"``), always compiled, or scipy.
    max_steps : int
        Limit on accepted steps of the compiled solver (the run ends ``"non-finite"`` with
        a message when it is reached).
    """

    name: str = "dop853"
    backend: str = "auto"
    rtol: float = 1e-10
    atol: float = 1e-12
    max_steps: int = 10_000_000
    order: ClassVar[int] = 8
    scipy_method: ClassVar[str] = "DOP853"
    kernel_source: ClassVar[str] = _KERNEL

    def kernel(self) -> str:
        """The kernel source with scipy's tableau (constants) and the shared adaptive helpers prepended."""
        return _tableau_source() + ADAPTIVE_KERNELS + self.kernel_source


def scipy_reference_run(
    method: str,
    field: VectorField,
    x0: np.ndarray,
    t_final: float,
    dt: float,
    save: SaveAt,
    event: FallEvent,
    rtol: float,
    atol: float,
) -> tuple[np.ndarray, np.ndarray, str, str]:
    """``scipy.integrate.solve_ivp(method=method)`` on the save grid with the fall event.

    The reference backend of the adaptive solvers (``"dop853-scipy"``, ``"radau-scipy"``):
    ``(t, x, status, message)`` as :meth:`Solver.reference_run`.
    """
    from scipy.integrate import solve_ivp

    from appell.simulate.events import status_message

    events = []
    if len(event.indices):

        def fell(t: float, x: np.ndarray) -> float:
            return event.distance(x)

        fell.terminal = True  # type: ignore[attr-defined]
        events.append(fell)
    t_eval = save.grid(t_final, dt)
    with np.errstate(all="ignore"):
        try:
            res = solve_ivp(
                field,
                (0.0, t_final),
                x0,
                method=method,
                t_eval=t_eval,
                rtol=rtol,
                atol=atol,
                events=events or None,
            )
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            return np.array([0.0]), x0[None, :].copy(), NON_FINITE, f"the adaptive solver failed: {exc}"
    t = np.asarray(res.t, dtype=float)
    y = np.asarray(res.y, dtype=float)
    x = y.T if y.ndim == 2 and y.size else np.empty((0, len(x0)))
    if len(t) == 0:  # failed before the first saved point: keep the initial state
        t, x = np.array([0.0]), x0[None, :].copy()
    if res.status == 1:
        te, xe = res.t_events[0], res.y_events[0]
        if len(te):
            t = np.append(t, te[0])
            x = np.vstack([x, xe[0]])
        return t, x, FELL, status_message(1, 0, float(t[-1]), t_final, event)
    finite = np.all(np.isfinite(x), axis=1)
    if res.status < 0 or not np.all(finite):
        keep = np.argmin(finite) if not np.all(finite) else len(t)
        return t[:keep], x[:keep], NON_FINITE, f"the adaptive solver failed: {res.message}"
    return t, x, FINISHED, status_message(0, 0, t_final, t_final, event)
