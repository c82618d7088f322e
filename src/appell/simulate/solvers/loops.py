"""The integration loops of explicit Runge–Kutta methods, written once and generated per tableau.

* :func:`fixed_step_kernel` — ``solver_core`` of a fixed-step method: the step's stages
  unrolled from the tableau inside the loop every fixed-step solver shares (saving every k-th
  step, the fall event, the divergence stop, the run metrics, a held input);
* :func:`adaptive_kernel` — ``solver_core`` of an adaptive method: the stages inside the
  adaptive loop (initial step, step-size rule, grid samples and the fall located on the dense
  output), with the method's error norm and dense output as hooks
  (:func:`embedded_pair_helpers`: an embedded pair and a Hermite interpolant; DOP853 its own);
* :func:`lane_kernel` — ``solve_lanes`` of a fixed-step method: the same loop over blocks of
  runs in SIMD registers (:mod:`appell.simulate.jit.lanes`).

:class:`~appell.simulate.solvers.tableau.ExplicitRungeKutta` calls them. Coefficients that
are exact binary images of small fractions (``1/6``, ``2/3``) are written as ``(dt / d) *
(n_1 k_1 + n_2 k_2 + ...)`` with integer ``n_j`` (the classical RK4 is then the hand-written
kernel operation for operation), others as float literals ``dt * (b_1 k_1 + ...)``, or term
by term (``accumulate``, DOP853's former loops).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from fractions import Fraction

from appell.simulate.solvers.base import ADAPTIVE_KERNELS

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

#: Largest common denominator written as ``dt / d`` with integer weights.
_MAX_DENOMINATOR = 100_000

Row = tuple[float, ...]


def rational_weights(values: Row) -> tuple[int, list[int]] | None:
    """``(d, [n_j])`` with ``values[j] == n_j / d`` exactly in binary, or None."""
    fracs = [Fraction(v).limit_denominator(_MAX_DENOMINATOR) for v in values]
    if any(float(f) != float(v) for f, v in zip(fracs, values)):
        return None
    d = math.lcm(*(f.denominator for f in fracs)) if fracs else 1
    if d > _MAX_DENOMINATOR:
        return None
    return d, [int(f * d) for f in fracs]


class _Coefficients:
    """Names the step fractions ``dt / d`` a kernel needs and writes its linear combinations."""

    def __init__(self, rational: bool = True) -> None:
        self.factors: dict[int, str] = {}
        self.rational = rational

    def factor(self, d: int) -> str:
        if d == 1:
            return "dt"
        return self.factors.setdefault(d, f"h_{d}")

    def prelude(self, indent: str) -> str:
        return "".join(f"{indent}{name} = dt / {d}\n" for d, name in sorted(self.factors.items()))

    def combination(self, weights: Row, names: list[str], index: str = "[i]") -> str | None:
        """``dt * sum_j weights[j] names[j][i]`` as kernel source, None when all weights are 0.

        ``names[j] + index`` is the element ``i`` of stage ``j`` (``k1[i]``, ``Ks[0, i]``).
        """
        terms = [(w, nm) for w, nm in zip(weights, names) if w != 0.0]
        if not terms:
            return None
        exact = rational_weights(tuple(w for w, _ in terms)) if self.rational else None
        if exact is not None:
            d, nums = exact
            parts = []
            for k, (num, (_, nm)) in enumerate(zip(nums, terms)):
                mag = abs(num)
                term = f"{nm}{index}" if mag == 1 else f"{mag} * {nm}{index}"
                if k == 0:
                    parts.append(term if num > 0 else f"-{term}")
                else:
                    parts.append(f" + {term}" if num > 0 else f" - {term}")
            body = "".join(parts)
            if len(terms) == 1 and nums[0] == 1:
                return f"{self.factor(d)} * {body}"
            return f"{self.factor(d)} * ({body})"
        body = "".join(
            (f"{w!r} * {nm}{index}" if k == 0 else f" {'-' if w < 0 else '+'} {abs(w)!r} * {nm}{index}")
            for k, (w, nm) in enumerate(terms)
        )
        return f"dt * ({body})"

    def time(self, c: float, base: str) -> str:
        """``base + c dt`` as kernel source."""
        if c == 0.0:
            return base
        exact = rational_weights((c,)) if self.rational else None
        if exact is not None:
            d, (num,) = exact
            h = self.factor(d)
            return f"{base} + {h}" if num == 1 else f"{base} + {num} * {h}"
        return f"{base} + {c!r} * dt"


def _accumulated(weights: Row, ks: list[str], index: str, indent: str, last: str) -> str:
    """``acc = sum_j k_j w_j`` term by term, zero weights included, then the line ``last``.

    The order of operations of a loop ``acc += K[r, i] * W[r]`` over constant arrays (how
    DOP853's kernel was written), so that a tableau written this way keeps its numbers.
    """
    terms = "".join(f"{indent}acc += {k}{index} * {w!r}\n" for w, k in zip(weights, ks))
    return f"{indent}acc = 0.0\n{terms}{indent}{last}\n"


def _stage_lines(
    coef: _Coefficients,
    a: tuple[Row, ...],
    c: Row,
    t0: str,
    y: str,
    ks: list[str],
    hold: bool,
    indent: str,
    index: str = "[i]",
    out: Callable[[int], str] | None = None,
    accumulate: bool = False,
) -> str:
    """Stages 2..s of a step from (t0, y): ``tmp = y + dt sum a_sj k_j``, then control and rhs.

    ``out(j)`` names the array stage ``j`` is written to (default ``ks[j]``); ``accumulate``
    writes the sums as :func:`_accumulated` does.
    """
    lines = []
    for s in range(1, len(c)):
        lines.append(f"{indent}for i in range(n):\n")
        if accumulate:
            lines.append(_accumulated(a[s][:s], ks, index, f"{indent}    ", f"tmp[i] = {y}[i] + acc * dt"))
        else:
            combo = coef.combination(a[s], ks[:s], index)
            lines.append(f"{indent}    tmp[i] = {y}[i] + {combo}\n" if combo else f"{indent}    tmp[i] = {y}[i]\n")
        call = f"control({coef.time(c[s], t0)}, tmp, p, g, u)\n"
        if hold:
            lines.append(f"{indent}if not HOLD_INPUT:  # a compile-time constant: a held input skips the stage calls\n")
            lines.append(f"{indent}    {call}")
        else:
            lines.append(f"{indent}{call}")
        lines.append(f"{indent}rhs(tmp, u, p, {out(s) if out else ks[s]})\n")
    return "".join(lines)


@functools.cache
def fixed_step_kernel(c: Row, a: tuple[Row, ...], b: Row) -> str:
    """Numba source of ``solver_core`` for the fixed-step method of a tableau (stages unrolled).

    The loop is the one every fixed-step solver shares: the input of the step's start is
    reused from the last sample or metrics call, a held input (``HOLD_INPUT``) skips the
    stage calls of ``control``, a non-finite new state stops the run (``status = 2``, the
    last finite state saved), and the fall event, the samples every ``save_every`` steps
    and the metrics follow each step.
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
    pw = np.zeros(2)
{coef.prelude("    ")}    status = 0
    done = 0
    nfev = 0
    t_end = 0.0
    for i in range(fstat.shape[0]):
        fstat[i] = 0.0
    control(0.0, x, p, g, u)
    fresh = True  # u holds control(t, x) at the current (t, x): the next stage 1 reuses it
    until_save = save_every
    j = 0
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
    """
    coef = _Coefficients(rational)
    error = coef.combination(b_error, [f"Ks[{j}" for j in range(len(b_error))], index=", i]") or "0.0"
    return f"""

@njit(**_JIT)
def _step_error(Ks, y, ynew, dt, atol, rtol):
    \"\"\"RMS norm of the embedded error estimate, scaled by the tolerances.\"\"\"
{coef.prelude("    ")}    s = 0.0
    for i in range(N_STATES):
        e = ({error}) / (atol + max(abs(y[i]), abs(ynew[i])) * rtol)
        s += e * e
    return sqrt(s / N_STATES)


@njit(**_JIT)
def _dense_prepare(t, y, ynew, fnew, h, p, g, u, Ks, tmp, Fd):
    \"\"\"Cubic Hermite dense output of the step: Fd = (y_new - y, h f, h f_new).\"\"\"
    for i in range(N_STATES):
        Fd[0, i] = ynew[i] - y[i]
        Fd[1, i] = h * Ks[0, i]
        Fd[2, i] = h * fnew[i]


@njit(**_JIT)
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
    size ``Ks`` and ``Fd``. ``accumulate`` writes the stage sums term by term with float
    literals (:func:`_accumulated`), else as :class:`_Coefficients` combinations.
    """
    coef = _Coefficients(not accumulate)
    s = len(b)
    ks = [f"Ks[{j}" for j in range(s)]
    stages = _stage_lines(
        coef, a, c, "t", "y", ks, False, " " * 12, index=", i]", out=lambda j: f"Ks[{j}]", accumulate=accumulate
    )
    if accumulate:
        update = _accumulated(b, ks, ", i]", " " * 16, "ynew[i] = y[i] + dt * acc")
    else:
        update = f"{' ' * 16}ynew[i] = y[i] + {coef.combination(b, ks, index=', i]') or '0.0'}\n"
    step_fractions = coef.prelude(" " * 12)  # dt / d of this step (dt is rebound to the step h)
    return (
        ADAPTIVE_KERNELS
        + helpers
        + f"""

@njit(**_JIT)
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


#: ``solve_lanes`` of a fixed-step method (:func:`lane_kernel`): :data:`~appell.simulate.jit.lanes.LANES`
#: runs of the fixed-step loop at once. Each lane takes the scalar kernel's operations in the
#: same order (with the vectorizable trigonometry of :mod:`appell.simulate.jit.vmath`, an ulp
#: from libm's), so a lane run agrees with ``solver_core`` to rounding; runs that diverge, fall
#: or pad the block are masked (their state frozen), and the block stops when no lane is
#: active. With ``settle_every > 0`` each lane also keeps the last sample step (steps ``0,
#: every, ...`` and the last) at which some ``|x[settle_idx]|`` exceeded ``band``, for the
#: settling time of :class:`~appell.simulate.settle.SettleBand`. ``@PRELUDE@``, ``@STAGES@``,
#: ``@UPDATE@`` and ``@N_STAGES@`` are filled from the tableau.
_LANE_TEMPLATE = '''
@njit(**_JIT)
def _deactivate(S, active, l):
    """Mask lane l out: its state is frozen and its peaks no longer change."""
    active[l] = False
    for i in range(N_STATES + N_INPUTS):
        S[O_MK + i * LANES + l] = 0.0


@njit(**_JIT)
def _settle_lanes(S, k, settle_idx, band, active, last_out):
    """Per active lane: step k is the last sample so far with some |x[settle_idx]| > band."""
    for l in range(LANES):
        if active[l]:
            for ii in range(settle_idx.shape[0]):
                if abs(S[O_X + settle_idx[ii] * LANES + l]) > band:
                    last_out[l] = k
                    break


@njit(**_JIT)
def _lane_block(X0, P, G, start, dt, n_steps, fall_idx, fall, metrics, settle_idx, band, settle_every, rate_idx,
                sat_thr, XF, UF, XDF, IST, FST, PEAK, SETTLE, RPEAK, SAT):
    n = N_STATES
    m = N_INPUTS
    L = LANES
    nL = N_STATES * LANES
    N = XF.shape[0]
    nl = min(L, N - start)
    S = np.zeros(N_ROWS * L)
    pw = np.zeros((2, L))
    en = np.zeros((2, L))
    active = np.zeros(L, dtype=np.bool_)
    status = np.zeros(L, dtype=np.int64)
    done = np.zeros(L, dtype=np.int64)
    t_end = np.zeros(L)
    for l in range(L):
        r = start + l if l < nl else start  # padding lanes repeat the block's first run
        ix = r if X0.shape[0] > 1 else 0
        ip = r if P.shape[0] > 1 else 0
        ig = r if G.shape[0] > 1 else 0
        for i in range(n):
            S[O_X + i * L + l] = X0[ix, i]
        for i in range(N_PARAMS):
            S[O_P + i * L + l] = P[ip, i]
        for i in range(N_GAINS):
            S[O_G + i * L + l] = G[ig, i]
        active[l] = True
        for i in range(n + m):
            S[O_MK + i * L + l] = 1.0
        if l >= nl:
            _deactivate(S, active, l)
@PRELUDE@    n_active = nl
    fresh = False  # U holds control(t, x) at the current state (XS = X): stage 1 reuses it
    if metrics:
        _metrics_lanes(S, 0.0, 0.0, pw, en, active)
        fresh = True
    last_out = np.full(L, -1, dtype=np.int64)  # the last sample step outside the settling band
    settle = settle_every > 0
    until_settle = settle_every
    n_rates = rate_idx.shape[0]
    rpeak = np.zeros((max(n_rates, 1), L))  # peaks of |x'[rate_idx]| at the samples before the last
    n_sat = sat_thr.shape[0]  # thresholds of |u_j| (NaN: no limit) counted at the same samples
    sat_n = np.zeros((max(n_sat, 1), L), dtype=np.int64)
    n_samples = np.zeros(L, dtype=np.int64)
    track = n_rates > 0 or n_sat > 0
    sampled = settle and track  # the state at the step's start is a sample: stage 1 has its rhs and input
    if settle:
        _settle_lanes(S, 0, settle_idx, band, active, last_out)
    for k in range(1, n_steps + 1):
        t_prev = (k - 1) * dt
        if not fresh:
            for j in range(nL):
                S[O_XS + j] = S[O_X + j]
            control_lanes(t_prev, S)
        fresh = False
        rhs_lanes_s(S)
        if sampled:
            sampled = False
            for l in range(L):
                if active[l]:
                    for ii in range(n_rates):
                        v = abs(S[O_K + rate_idx[ii] * L + l])
                        rpeak[ii, l] = v if v > rpeak[ii, l] else rpeak[ii, l]
                    n_samples[l] += 1
                    for jj in range(n_sat):
                        if abs(S[O_U + jj * L + l]) >= sat_thr[jj]:
                            sat_n[jj, l] += 1
@STAGES@        n_bad = 0
        for j in range(nL):
            v = S[O_X + j] + @UPDATE@
            S[O_XN + j] = v
            n_bad += (v - v) != 0.0  # NaN or infinity
        t_new = k * dt
        if n_bad > 0:  # which lanes (the scalar kernel's test: the sum of v - v is not 0)
            for l in range(L):
                acc = 0.0
                for i in range(n):
                    v = S[O_XN + i * L + l]
                    acc += v - v
                if active[l] and not (acc == 0.0):
                    status[l] = 2
                    _deactivate(S, active, l)
                    n_active -= 1
        for j in range(nL):
            S[O_X + j] = S[O_XN + j] if S[O_MK + j] != 0.0 else S[O_X + j]
        for l in range(L):
            if active[l]:
                done[l] = k
                t_end[l] = t_new
        if metrics:
            _metrics_lanes(S, t_new, dt, pw, en, active)
            fresh = True
        for l in range(L):
            if active[l]:
                for ii in range(fall_idx.shape[0]):
                    if abs(S[O_X + fall_idx[ii] * L + l]) >= fall:
                        status[l] = 1
                        _deactivate(S, active, l)
                        n_active -= 1
                        break
        if settle:  # the samples at steps 0, every, 2 every, ... and the last (a countdown)
            until_settle -= 1
            if until_settle == 0 or k == n_steps:
                _settle_lanes(S, k, settle_idx, band, active, last_out)
            if until_settle == 0:
                until_settle = settle_every
                sampled = track
        if n_active == 0:
            break
    xl = np.empty(n)
    for l in range(nl):
        r = start + l
        ip = r if P.shape[0] > 1 else 0
        ig = r if G.shape[0] > 1 else 0
        for i in range(n):
            xl[i] = S[O_X + i * L + l]
        _finish(t_end[l], xl, P[ip], G[ig], XF[r], UF[r], XDF[r])
        IST[r, 0] = status[l]
        IST[r, 1] = done[l]
        IST[r, 2] = 0
        IST[r, 3] = @N_STAGES@ * (done[l] + (1 if status[l] == 2 else 0))
        IST[r, 4] = 0
        FST[r, 0] = t_end[l]
        FST[r, 1] = en[0, l]
        FST[r, 2] = en[1, l]
        FST[r, 3] = 0.0
        for i in range(n + m):
            PEAK[r, i] = S[O_PK + i * L + l]
        # settling time: the sample after the last one outside (NaN if that is the last step)
        SETTLE[r] = np.nan
        if settle and status[l] == 0:
            if last_out[l] < 0:
                SETTLE[r] = 0.0
            elif last_out[l] < n_steps:
                SETTLE[r] = min(last_out[l] + settle_every, n_steps) * dt
        for ii in range(n_rates):  # the last sample (end, fall or last finite state) is XDF's
            v = abs(XDF[r, rate_idx[ii]])
            RPEAK[r, ii] = v if (v > rpeak[ii, l]) | (v != v) else rpeak[ii, l]
        if settle and n_sat > 0:
            # the last sample is UF's, unless a non-finite step followed a sample already counted
            last = 0 if (status[l] == 2 and done[l] % settle_every == 0) else 1
            for jj in range(n_sat):
                c = sat_n[jj, l] + (1 if last == 1 and abs(UF[r, jj]) >= sat_thr[jj] else 0)
                SAT[r, jj] = c / (n_samples[l] + last)


@njit(**_JIT)
def _metrics_lanes(S, t, dt, pw, en, active):
    """Per active lane: peaks of |x|, |u(t, x)| and the trapezoidal input work (as _update_metrics).

    Leaves XS = X and U = control(t, X) for the next step's first stage.
    """
    L = LANES
    nL = N_STATES * LANES
    for j in range(nL):
        S[O_XS + j] = S[O_X + j]
    control_lanes(t, S)
    for j in range(nL):
        v = abs(S[O_X + j])
        S[O_PK + j] = v if (S[O_MK + j] != 0.0) & (v > S[O_PK + j]) else S[O_PK + j]
    for j in range(N_INPUTS * LANES):
        v = abs(S[O_U + j])
        S[O_PK + nL + j] = v if (S[O_MK + nL + j] != 0.0) & (v > S[O_PK + nL + j]) else S[O_PK + nL + j]
    power_lanes_s(S)
    for l in range(L):
        pa = 0.0
        pn = 0.0
        for i in range(N_INPUTS):
            w = S[O_U + i * L + l] * S[O_C + i * L + l]
            pa += abs(w)
            pn += w
        if active[l]:
            if dt > 0.0:
                en[0, l] += 0.5 * dt * (pw[0, l] + pa)
                en[1, l] += 0.5 * dt * (pw[1, l] + pn)
            pw[0, l] = pa
            pw[1, l] = pn


@njit(**_JIT_PARALLEL)
def solve_lanes(X0, P, G, dt, n_steps, fall_idx, fall, settle_idx, band, settle_every, rate_idx, sat_thr, XF, UF,
                XDF, IST, FST, PEAK, SETTLE, RPEAK, SAT, metrics):
    """Blocks of LANES runs in parallel (rows of X0, P, G broadcast when they have one).

    settle_every > 0 tracks the settling time of |x[settle_idx]| within band (SETTLE, s),
    the peaks of |x'[rate_idx]| (RPEAK) and the fractions with |u_j| >= sat_thr[j] (SAT)
    over the samples at steps 0, every, ... and the last.
    """
    n_blocks = (XF.shape[0] + LANES - 1) // LANES
    for b in prange(n_blocks):
        _lane_block(X0, P, G, np.int64(b) * LANES, dt, n_steps, fall_idx, fall, metrics, settle_idx, band,
                    settle_every, rate_idx, sat_thr, XF, UF, XDF, IST, FST, PEAK, SETTLE, RPEAK, SAT)
'''


def lane_rows(stages: int, n: int, m: int) -> tuple[tuple[str, int], ...]:
    """Block-buffer rows of the lane kernel of a ``stages``-stage method.

    The state, the slopes of stages 1 .. s-1 (stage s stays in the shared row ``K``), the new
    state, the lane mask and the peaks.
    """
    slopes = tuple((f"K{j}", n) for j in range(1, stages))
    return (("X", n), *slopes, ("XN", n), ("MK", n + m), ("PK", n + m))


@functools.cache
def lane_kernel(c: Row, a: tuple[Row, ...], b: Row) -> str:
    """Numba source of ``solve_lanes`` for the fixed-step method of a tableau (stages unrolled).

    Stage ``j`` of a lane is ``S[O_K<j> + ...]`` (rows of :func:`lane_rows`), the last stage the
    shared rhs row ``S[O_K + ...]``; ``v`` in the stage sums is the stage just computed.
    """
    coef = _Coefficients()
    s = len(b)
    saved = [f"S[O_K{j + 1} + j]" for j in range(s)]
    out = []
    for st in range(1, s):
        names = saved[: st - 1] + ["v"]
        combo = coef.combination(a[st][:st], names, index="")
        out.append("        for j in range(nL):\n            v = S[O_K + j]\n")
        out.append(f"            S[O_K{st} + j] = v\n")
        out.append(
            f"            S[O_XS + j] = S[O_X + j] + {combo}\n" if combo else "            S[O_XS + j] = S[O_X + j]\n"
        )
        out.append(f"        control_lanes({coef.time(c[st], 't_prev')}, S)\n        rhs_lanes_s(S)\n")
    update = coef.combination(b, saved[: s - 1] + ["S[O_K + j]"], index="") or "0.0"
    return (
        _LANE_TEMPLATE.replace("@STAGES@", "".join(out))
        .replace("@UPDATE@", update)
        .replace("@PRELUDE@", coef.prelude("    "))
        .replace("@N_STAGES@", str(s))
    )
