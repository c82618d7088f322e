"""The integration loops of explicit Runge–Kutta methods, written once and generated per tableau.

* :func:`fixed_step_kernel` — ``solver_core`` of a fixed-step method: the step's stages
  unrolled from the tableau inside the loop every fixed-step solver shares (saving every k-th
  step, the fall event, the divergence stop, the run metrics, a held input);
* :func:`adaptive_kernel` — ``solver_core`` of an adaptive method: the stages inside the
  adaptive loop (initial step, step-size rule, grid samples and the fall located on the dense
  output), with the method's error norm and dense output as hooks
  (:func:`embedded_pair_helpers`: an embedded pair and a Hermite interpolant; DOP853 its own);
* :func:`lane_kernel` — ``solve_lanes`` of a fixed-step method: the same loop over blocks of
  runs in SIMD registers (:mod:`appell.simulate.jit.lanes`), in
  :mod:`appell.simulate.solvers.lane_loops`.

:class:`~appell.simulate.solvers.tableau.ExplicitRungeKutta` calls them. The stages are
written from the tableau by :mod:`appell.simulate.solvers.stages`.
"""

from __future__ import annotations

import functools

from appell.simulate.solvers.base import ADAPTIVE_KERNELS
from appell.simulate.solvers.lane_loops import lane_kernel, lane_rows
from appell.simulate.solvers.stages import Row, _Coefficients, _stage_lines, rational_weights

__all__ = [
    "HERMITE_ROWS",
    "Row",
    "adaptive_kernel",
    "embedded_pair_helpers",
    "fixed_step_kernel",
    "lane_kernel",
    "lane_rows",
    "rational_weights",
]


@functools.cache
def fixed_step_kernel(c: Row, a: tuple[Row, ...], b: Row) -> str:
    """Numba source of ``solver_core`` for the fixed-step method of a tableau (stages unrolled).

    The loop is the one every fixed-step solver shares: the input of the step's start is
    reused from the last sample or metrics call, a held input (``HOLD_INPUT``) skips the
    stage calls of ``control``, a non-finite new state stops the run (``status = 2``, the
    last finite state saved), and the fall event, the samples every ``save_every`` steps
    and the metrics follow each step.

    Parameters
    ----------
    c : tuple of float
        Nodes ``c_1 = 0, c_2, ..., c_s`` of the tableau.
    a : tuple of tuple of float
        Its strictly lower triangle: row ``i`` holds ``a_i1 .. a_i(i-1)`` (the first row empty).
    b : tuple of float
        Weights of the solution that is propagated.
    """
    coef = _Coefficients()
    s = len(b)
    ks = [f"k{j + 1}" for j in range(s)]
    stages = _stage_lines(coef, a, c, "t_prev", "x", ks, True, " " * 8)
    update = coef.combination(b, ks) or "0.0"
    allocs = "".join(f"    {k} = np.empty(n)\n" for k in ks)
    return f'''
@njit(**_JIT)
def solver_core(x0, p, g, t_final, dt, grid, save_every, opts, fall_idx, fall, store,
                T, X, U, xf, uf, xdf, istat, fstat, peak, metrics):
    """Fixed-step explicit Runge-Kutta ({s} stages) of the closed loop with the fall event; returns #saved."""
    n = N_STATES
    m = N_INPUTS
    n_steps = np.int64(opts[0])
    x = x0.copy()
    xn = np.empty(n)
    tmp = np.empty(n)
{allocs}    u = np.empty(m)
    c = np.empty(m)
    pw = np.empty(2)  # one allocation form compiled (np.zeros is a second overload)
    pw[0] = 0.0
    pw[1] = 0.0
{coef.prelude("    ")}    status = 0
    done = 0
    nfev = 0
    t_end = 0.0
    for i in range(fstat.shape[0]):
        fstat[i] = 0.0
    control(0.0, x, p, g, u)
    fresh = True  # u holds control(t, x) at the current (t, x): the next stage 1 reuses it
    until_save = save_every
    j = np.int64(0)  # not a literal 0: one compiled _store, not one more for the literal
    if store:
        j = _store(j, 0.0, x, u, T, X, U)
    if metrics:
        for i in range(peak.shape[0]):
            peak[i] = 0.0
        _update_metrics(x, u, p, c, peak, 0.0, pw, fstat)
    for k in range(1, n_steps + 1):
        t_prev = (k - 1) * dt
        if not fresh:
            control(t_prev, x, p, g, u)
        fresh = False
        rhs(x, u, p, k1)
{stages}        nfev += {s}
        acc = 0.0
        for i in range(n):
            v = x[i] + {update}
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
            fresh = True
            _update_metrics(x, u, p, c, peak, dt, pw, fstat)
        fell = _fell(x, fall_idx, fall)
        until_save -= 1  # a countdown, not k % save_every: no integer division per step
        if store and (fell or until_save == 0 or k == n_steps):
            if not fresh:
                control(t_new, x, p, g, u)
                fresh = True
            j = _store(j, t_new, x, u, T, X, U)
        if until_save == 0:
            until_save = save_every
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


def embedded_pair_helpers(b_error: Row, rational: bool = True) -> str:
    """``_step_error``, ``_dense_prepare`` and ``_dense_eval`` of an embedded pair (the defaults).

    The error ``h sum_j b_error[j] k_j`` in the RMS norm scaled by ``atol + max(|y|,
    |y_new|) rtol`` (scipy's ``RungeKutta``), and the cubic Hermite interpolant of the step's
    ends as dense output (no extra evaluation: ``f`` at both ends is known).

    Parameters
    ----------
    b_error : tuple of float
        Weights of the error estimate (``b - b_hat`` of the embedded pair).
    rational : bool, optional
        Write exact small fractions as integer combinations over ``dt / d``.
    """
    coef = _Coefficients(rational)
    error = coef.combination(b_error, [f"Ks[{j}" for j in range(len(b_error))], index=", i]") or "0.0"
    return f"""

@njit(**(_JIT | _INNER))
def _step_error(Ks, y, ynew, dt, atol, rtol):
    \"\"\"RMS norm of the embedded error estimate, scaled by the tolerances.\"\"\"
{coef.prelude("    ")}    s = 0.0
    for i in range(N_STATES):
        e = ({error}) / (atol + max(abs(y[i]), abs(ynew[i])) * rtol)
        s += e * e
    return sqrt(s / N_STATES)


@njit(**(_JIT | _INNER))
def _dense_prepare(t, y, ynew, fnew, h, p, g, u, Ks, tmp, Fd):
    \"\"\"Cubic Hermite dense output of the step: Fd = (y_new - y, h f, h f_new).\"\"\"
    for i in range(N_STATES):
        Fd[0, i] = ynew[i] - y[i]
        Fd[1, i] = h * Ks[0, i]
        Fd[2, i] = h * fnew[i]


@njit(**(_JIT | _INNER))
def _dense_eval(Fd, y, s, out):
    \"\"\"The interpolant at the fraction s of the step.\"\"\"
    s2 = s * s
    s3 = s2 * s
    w0 = -2 * s3 + 3 * s2
    w1 = s3 - 2 * s2 + s
    w2 = s3 - s2
    for i in range(N_STATES):
        out[i] = y[i] + w0 * Fd[0, i] + w1 * Fd[1, i] + w2 * Fd[2, i]
"""


#: Rows of ``Fd`` and extra field evaluations of the default dense output (Hermite).
HERMITE_ROWS = 3


def tableau_stages(a: str, c: str, first: int, stop: int, h: str, indent: str) -> str:
    """Stages ``first .. stop - 1`` from ``(t, y)`` over a tableau held as constant arrays ``a``, ``c``.

    ``tmp = y + h sum_r Ks[r] a[s, r]`` (the sum in stage order, zero weights included), then
    the field into ``Ks[s]``: the loop of DOP853's steps and of its dense output's extra stages.

    Parameters
    ----------
    a, c : str
        Names of the kernel's ``A`` (2-D) and ``C`` arrays.
    first, stop : int
        The stages written (``range(first, stop)``).
    h : str
        Name of the step.
    indent : str
        Indentation of the loop.
    """
    body = f"""for s in range({first}, {stop}):
    for i in range(n):
        acc = 0.0
        for r in range(s):
            acc += Ks[r, i] * {a}[s, r]
        tmp[i] = y[i] + acc * {h}
    control(t + {c}[s] * {h}, tmp, p, g, u)
    rhs(tmp, u, p, Ks[s])
"""
    return "".join(f"{indent}{line}\n" for line in body.splitlines())


#: The propagated solution's sum over ``_RK_B`` (inside the loop over the states).
_TABLEAU_UPDATE = """                acc = 0.0
                for r in range({s}):
                    acc += Ks[r, i] * _RK_B[r]
                ynew[i] = y[i] + dt * acc
"""


def _tableau_arrays(c: Row, a: tuple[Row, ...], b: Row) -> str:
    """Module constants ``_RK_A`` (s x s, the strict lower triangle), ``_RK_C`` and ``_RK_B``."""
    s = len(b)
    rows = [[float(v) for v in a[i][:i]] + [0.0] * (s - i) for i in range(s)]
    flat = ", ".join(repr(v) for row in rows for v in row)
    return (
        f"\n\n_RK_A = np.array([{flat}]).reshape(({s}, {s}))\n"
        f"_RK_C = np.array([{', '.join(repr(float(v)) for v in c)}])\n"
        f"_RK_B = np.array([{', '.join(repr(float(v)) for v in b)}])\n"
    )


@functools.cache
def adaptive_kernel(
    c: Row,
    a: tuple[Row, ...],
    b: Row,
    error_order: int,
    helpers: str,
    k_rows: int = 0,
    dense_rows: int = HERMITE_ROWS,
    dense_fev: int = 0,
    accumulate: bool = False,
) -> str:
    """Numba source of ``solver_core`` for an adaptive explicit Runge–Kutta method.

    The loop every adaptive explicit method shares (DOP853's of scipy): the initial step of
    Hairer–Nørsett–Wanner II.4, the stages (unrolled from the tableau; ``Ks[j]`` holds stage
    ``j + 1`` and ``Ks[s]`` the field at the new state, reused by the next step), the factor
    ``0.9 err^(-1/(error_order + 1))`` clipped to [0.2, 10] (no growth right after a
    rejection), the samples on the grid and the fall located by bisection on the dense
    output, the divergence and step-limit stops. ``helpers`` defines the method's
    ``_step_error(Ks, y, ynew, h, atol, rtol)``, ``_dense_prepare(t, y, ynew, fnew, h, p, g,
    u, Ks, tmp, Fd)`` (``dense_fev`` more evaluations, into ``Ks`` rows beyond ``s``) and
    ``_dense_eval(Fd, y, s, out)`` (:func:`embedded_pair_helpers`: the embedded error and a
    Hermite interpolant; DOP853 its own). ``k_rows`` (at least ``s + 1``) and ``dense_rows``
    size ``Ks`` and ``Fd``. ``accumulate`` writes the stage sums as loops over the tableau
    (constant arrays; the term-by-term order, zero weights included), else as
    :class:`_Coefficients` combinations unrolled.

    Parameters
    ----------
    c : tuple of float
        Nodes ``c_1 = 0, c_2, ..., c_s`` of the tableau.
    a : tuple of tuple of float
        Its strictly lower triangle: row ``i`` holds ``a_i1 .. a_i(i-1)`` (the first row empty).
    b : tuple of float
        Weights of the solution that is propagated.
    error_order : int
        Order of the error estimate (sets the step-size factor's exponent).
    helpers : str
        Numba source of ``_step_error``, ``_dense_prepare`` and ``_dense_eval``.
    k_rows : int, optional
        Rows of ``Ks``; at least ``s + 1`` are allocated.
    dense_rows : int, optional
        Rows of the dense-output array ``Fd``.
    dense_fev : int, optional
        Evaluations of the field the dense output needs beyond the step's.
    accumulate : bool, optional
        Write the stage sums as loops over the tableau's arrays (DOP853).
    """
    coef = _Coefficients(not accumulate)
    s = len(b)
    ks = [f"Ks[{j}" for j in range(s)]
    tableau = ""
    if accumulate:
        # loops over the tableau as constant arrays: the operations of the term-by-term sums
        # (zero weights included, in order), a twelfth of the code to type and lower on a first run
        tableau = _tableau_arrays(c, a, b)
        stages = tableau_stages("_RK_A", "_RK_C", 1, s, "dt", " " * 12)
        update = _TABLEAU_UPDATE.format(s=s)
    else:
        stages = _stage_lines(coef, a, c, "t", "y", ks, False, " " * 12, index=", i]", out=lambda j: f"Ks[{j}]")
        update = f"{' ' * 16}ynew[i] = y[i] + {coef.combination(b, ks, index=', i]') or '0.0'}\n"
    step_fractions = coef.prelude(" " * 12)  # dt / d of this step (dt is rebound to the step h)
    return (
        ADAPTIVE_KERNELS
        + helpers
        + tableau
        + f"""

@njit(**(_JIT | _INNER))
def _rms_scaled(a, y, atol, rtol):
    s = 0.0
    for i in range(N_STATES):
        v = a[i] / (atol + abs(y[i]) * rtol)
        s += v * v
    return sqrt(s / N_STATES)


@njit(**_JIT)
def solver_core(x0, p, g, t_final, dt, grid, save_every, opts, fall_idx, fall, store,
                T, X, U, xf, uf, xdf, istat, fstat, peak, metrics):
    \"\"\"Adaptive explicit Runge-Kutta ({s} stages, error order {error_order}); opts = (rtol, atol, max_steps).

    States are saved at the times ``grid`` (from the dense output, or exact where a step ends
    on them); the fall event is located on the dense output by bisection. Returns #saved.
    \"\"\"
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
    Ks = np.empty(({max(k_rows, s + 1)}, n))
    Fd = np.empty(({dense_rows}, n))
    u = np.empty(m)
    c = np.empty(m)
    pw = np.empty(2)  # one allocation form compiled (np.zeros is a second overload)
    pw[0] = 0.0
    pw[1] = 0.0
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
        h1 = (0.01 / max(d1, d2)) ** (1.0 / {error_order + 1}.0)
    h_abs = min(100 * h0, h1, interval)
    exponent = -1.0 / {error_order + 1}.0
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
            dt = h
{step_fractions}            for i in range(n):
                Ks[0, i] = f[i]
{stages}            for i in range(n):
{update}            control(t + h, ynew, p, g, u)
            rhs(ynew, u, p, fnew)
            for i in range(n):
                Ks[{s}, i] = fnew[i]
            nfev += {s}
            err = _step_error(Ks, y, ynew, h, atol, rtol)
            if err < 1.0:
                if err == 0.0:
                    factor = 10.0
                else:
                    factor = min(10.0, 0.9 * err ** exponent)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:  # too large, or NaN: a smaller step (a diverged run ends at the smallest one)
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
            _dense_prepare(t, y, ynew, fnew, h, p, g, u, Ks, tmp, Fd)
            nfev += {dense_fev}
            dense = True
            lo = 0.0
            hi = 1.0
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid <= lo or mid >= hi:
                    break
                _dense_eval(Fd, y, mid, tmp)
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
                        _dense_prepare(t, y, ynew, fnew, h, p, g, u, Ks, tmp, Fd)
                        nfev += {dense_fev}
                        dense = True
                    _dense_eval(Fd, y, (grid[jg] - t) / h, yk)
                j = _save(j, grid[jg], yk, p, g, u, T, X, U)
            jg += 1
        if fell:
            if s_ev < 1.0:
                _dense_eval(Fd, y, s_ev, ynew)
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
"""
    )
