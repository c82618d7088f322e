"""The hand-written kernels that the generated loops replaced (issue #23), kept as they were.

``tests/simulate/test_tableau.py`` runs them beside the generated ones: the classical RK4's
scalar and lane kernels (``appell/simulate/solvers/rk4.py``) and DOP853's kernel
(``appell/simulate/solvers/dop853.py``, with scipy's constants and the shared adaptive
helpers prepended as it did), registered as the solvers ``legacy-rk4`` and ``legacy-dop853``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from appell.simulate import Solver
from appell.simulate.solvers.base import ADAPTIVE_KERNELS
from appell.simulate.solvers.dop853 import AdaptiveSolver, _tableau_source

# The RK4 kernel as it was written by hand before RK4 became a tableau (appell/simulate/
# solvers/rk4.py up to issue #23), kept to check that the generated loop is the same code.
_LEGACY_RK4_KERNEL = '''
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
        for i in range(n):
            tmp[i] = x[i] + h2 * k1[i]
        if not HOLD_INPUT:  # a compile-time constant: a held input skips the stage calls
            control(t_prev + h2, tmp, p, g, u)
        rhs(tmp, u, p, k2)
        for i in range(n):
            tmp[i] = x[i] + h2 * k2[i]
        if not HOLD_INPUT:
            control(t_prev + h2, tmp, p, g, u)
        rhs(tmp, u, p, k3)
        for i in range(n):
            tmp[i] = x[i] + dt * k3[i]
        if not HOLD_INPUT:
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

_LEGACY_RK4_LANE_KERNEL = '''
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
def _store_lanes(S, t, which, start, js, TS, XS, US):
    """Save sample js[l] (time, state and the input in U) of every lane l with which[l]; clears which."""
    for l in range(LANES):
        if which[l]:
            r = start + l
            j = js[l]
            TS[r, j] = t
            for i in range(N_STATES):
                XS[r, j, i] = S[O_X + i * LANES + l]
            for i in range(N_INPUTS):
                US[r, j, i] = S[O_U + i * LANES + l]
            js[l] = j + 1
            which[l] = False


@njit(**_JIT)
def _control_at_state(t, S):
    """U = control(t, X) for every lane (XS = X): what a sample saves and the next stage 1 reuses."""
    for j in range(N_STATES * LANES):
        S[O_XS + j] = S[O_X + j]
    control_lanes(t, S)


@njit(**_JIT)
def _lane_block(X0, P, G, start, dt, n_steps, fall_idx, fall, metrics, settle_idx, band, settle_every, rate_idx,
                sat_thr, XF, UF, XDF, IST, FST, PEAK, SETTLE, RPEAK, SAT, save_every, TS, XS, US, NS):
    n = N_STATES
    m = N_INPUTS
    L = LANES
    nL = N_STATES * LANES
    N = XF.shape[0]
    nl = min(L, N - start)
    n_g = G.shape[1] if G_RUNTIME_ROWS > 0 else N_GAINS  # gains sized per block (run lane by lane)
    S = np.zeros((N_ROWS + G_RUNTIME_ROWS * n_g) * L)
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
        for i in range(n_g):
            S[O_G + i * L + l] = G[ig, i]
        active[l] = True
        for i in range(n + m):
            S[O_MK + i * L + l] = 1.0
        if l >= nl:
            _deactivate(S, active, l)
    h2 = dt / 2
    h6 = dt / 6
    n_active = nl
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
    # samples (save_every > 0): t = 0, every save_every-th step, the last step, the step a lane
    # fell at and the last finite state before a non-finite step, as the scalar loop saves them
    store = save_every > 0
    js = np.zeros(L, dtype=np.int64)
    save_now = np.zeros(L, dtype=np.bool_)
    fell_now = np.zeros(L, dtype=np.bool_)
    until_save = save_every
    if store:
        if not fresh:
            _control_at_state(0.0, S)
            fresh = True
        for l in range(nl):
            save_now[l] = True
        _store_lanes(S, 0.0, save_now, start, js, TS, XS, US)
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
        for j in range(nL):
            v = S[O_K + j]
            S[O_K1 + j] = v
            S[O_XS + j] = S[O_X + j] + h2 * v
        control_lanes(t_prev + h2, S)
        rhs_lanes_s(S)
        for j in range(nL):
            v = S[O_K + j]
            S[O_K2 + j] = v
            S[O_XS + j] = S[O_X + j] + h2 * v
        control_lanes(t_prev + h2, S)
        rhs_lanes_s(S)
        for j in range(nL):
            v = S[O_K + j]
            S[O_K3 + j] = v
            S[O_XS + j] = S[O_X + j] + dt * v
        control_lanes(t_prev + dt, S)
        rhs_lanes_s(S)
        n_bad = 0
        for j in range(nL):
            v = S[O_X + j] + h6 * (S[O_K1 + j] + 2 * S[O_K2 + j] + 2 * S[O_K3 + j] + S[O_K + j])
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
                    save_now[l] = store and l < nl and TS[start + l, js[l] - 1] != t_prev
            n_last = 0
            for l in range(L):
                n_last += save_now[l]
            if n_last > 0:  # X still holds the state at t_prev (the update below comes after)
                _control_at_state(t_prev, S)
                _store_lanes(S, t_prev, save_now, start, js, TS, XS, US)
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
                        fell_now[l] = True
                        break
        if store:
            until_save -= 1  # a countdown, as the scalar loop's
            due = until_save == 0 or k == n_steps
            n_save = 0
            for l in range(nl):
                save_now[l] = (active[l] and due) or fell_now[l]
                n_save += save_now[l]
            if n_save > 0:
                if not fresh:
                    _control_at_state(t_new, S)
                    fresh = True
                _store_lanes(S, t_new, save_now, start, js, TS, XS, US)
            if until_save == 0:
                until_save = save_every
        for l in range(L):
            fell_now[l] = False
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
        NS[r] = js[l]
        IST[r, 1] = done[l]
        IST[r, 2] = 0
        IST[r, 3] = 4 * (done[l] + (1 if status[l] == 2 else 0))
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
                XDF, IST, FST, PEAK, SETTLE, RPEAK, SAT, metrics, save_every, TS, XS, US, NS):
    """Blocks of LANES runs in parallel (rows of X0, P, G broadcast when they have one).

    settle_every > 0 tracks the settling time of |x[settle_idx]| within band (SETTLE, s),
    the peaks of |x'[rate_idx]| (RPEAK) and the fractions with |u_j| >= sat_thr[j] (SAT)
    over the samples at steps 0, every, ... and the last. save_every > 0 saves the samples
    of the scalar loop's save_every into TS, XS, US (NS of them per run).
    """
    n_blocks = (XF.shape[0] + LANES - 1) // LANES
    for b in prange(n_blocks):
        _lane_block(X0, P, G, np.int64(b) * LANES, dt, n_steps, fall_idx, fall, metrics, settle_idx, band,
                    settle_every, rate_idx, sat_thr, XF, UF, XDF, IST, FST, PEAK, SETTLE, RPEAK, SAT, save_every,
                    TS, XS, US, NS)
'''


@dataclass(frozen=True)
class LegacyRK4(Solver):
    """The hand-written RK4 kernel of before (reference: the generated loop must equal it)."""

    name: str = "legacy-rk4"
    backend: str = "auto"
    order: ClassVar[int] = 4
    kernel_source: ClassVar[str] = _LEGACY_RK4_KERNEL
    lane_kernel_source: ClassVar[str] = _LEGACY_RK4_LANE_KERNEL

    @staticmethod
    def lane_rows(n: int, m: int) -> tuple[tuple[str, int], ...]:
        return (("X", n), ("K1", n), ("K2", n), ("K3", n), ("XN", n), ("MK", n + m), ("PK", n + m))


# The DOP853 kernel as it was written by hand before DOP853 went onto the shared adaptive loop
# (appell/simulate/solvers/dop853.py up to issue #23), with scipy's constants and the shared
# adaptive helpers prepended as it did.
_LEGACY_DOP853_KERNEL = '''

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
class LegacyDOP853(AdaptiveSolver):
    """The hand-written DOP853 kernel of before (the shared loop must give its numbers)."""

    name: str = "legacy-dop853"
    backend: str = "auto"
    scipy_method: ClassVar[str] = "DOP853"
    kernel_source: ClassVar[str] = _LEGACY_DOP853_KERNEL

    def kernel(self) -> str:
        return _tableau_source() + ADAPTIVE_KERNELS + self.kernel_source
