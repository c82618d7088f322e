"""The lane loop of fixed-step explicit Runge–Kutta methods: ``solve_lanes`` generated per tableau.

:func:`lane_kernel` writes the step's stages (:mod:`appell.simulate.solvers.stages`) into the
loop that runs a block of runs in SIMD registers (:mod:`appell.simulate.jit.lanes`): the same
step sequence, fall event, divergence stop and run metrics as the scalar fixed-step loop of
:mod:`appell.simulate.solvers.loops`; :func:`lane_rows` lists the rows of the block buffer it
uses.
"""

from __future__ import annotations

import functools

from appell.simulate.solvers.stages import Row, _Coefficients

__all__ = ["lane_kernel", "lane_rows"]

#: ``solve_lanes`` of a fixed-step method (:func:`lane_kernel`): :data:`~appell.simulate.jit.lanes.LANES`
#: runs of the fixed-step loop at once. Each lane takes the scalar kernel's operations in the
#: same order (with the vectorizable trigonometry of :mod:`appell.simulate.jit.vmath`, an ulp
#: from libm's), so a lane run agrees with ``solver_core`` to rounding; runs that diverge, fall
#: or pad the block are masked (their state frozen), and the block stops when no lane is
#: active. With ``save_every > 0`` each lane saves the samples ``solver_core`` saves (``t = 0``,
#: every ``save_every``-th step, the last step, the step it fell at, the last finite state
#: before a non-finite step). With ``settle_every > 0`` each lane also keeps the last sample
#: step (steps ``0, every, ...`` and the last) at which some ``|x[settle_idx]|`` exceeded ``band``, for the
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


def lane_rows(stages: int, n: int, m: int) -> tuple[tuple[str, int], ...]:
    """Block-buffer rows of the lane kernel of a ``stages``-stage method.

    The state, the slopes of stages 1 .. s-1 (stage s stays in the shared row ``K``), the new
    state, the lane mask and the peaks.

    Parameters
    ----------
    stages : int
        Number of stages ``s`` of the method.
    n : int
        Number of states.
    m : int
        Number of inputs.
    """
    slopes = tuple((f"K{j}", n) for j in range(1, stages))
    return (("X", n), *slopes, ("XN", n), ("MK", n + m), ("PK", n + m))


@functools.cache
def lane_kernel(c: Row, a: tuple[Row, ...], b: Row) -> str:
    """Numba source of ``solve_lanes`` for the fixed-step method of a tableau (stages unrolled).

    Stage ``j`` of a lane is ``S[O_K<j> + ...]`` (rows of :func:`lane_rows`), the last stage the
    shared rhs row ``S[O_K + ...]``; ``v`` in the stage sums is the stage just computed.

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
