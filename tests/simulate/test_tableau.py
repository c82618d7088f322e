"""Explicit Runge–Kutta methods given by their tableau, on loops written once (issue #23 item 4).

* The classical RK4, now the tableau on the generated fixed-step loop, reproduces the
  hand-written kernel it replaced (kept below as it was) bit for bit, and its Python
  reference to rounding; the same tableau registered under another name gives the same
  numbers (what a plug-in package does).
* A tableau of another method (Ralston's, order 2) runs compiled, agrees with its
  reference, and converges with its order.
* DOP853, now its tableau on the generated adaptive loop with its own error norm and dense
  output, reproduces its hand-written kernel (kept below) bit for bit.
* An embedded pair (Bogacki–Shampine 3(2)) runs adaptively: it meets its tolerance against
  a fine RK4 reference, agrees with its NumPy reference, and locates a fall.
* Bad tableaux are refused with a message naming the entry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from appell.control import PD
from appell.errors import InvalidInputError
from appell.models.rolling_disc import RollingDisc
from appell.simulate import METHODS, Solver, register, simulate
from appell.simulate.solvers import SOLVERS, ExplicitRungeKutta
from appell.simulate.solvers.base import ADAPTIVE_KERNELS
from appell.simulate.solvers.dop853 import DOP853, AdaptiveSolver, _tableau_source
from appell.simulate.solvers.rk4 import RK4

DEG = math.pi / 180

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


@dataclass(frozen=True)
class LegacyRK4(Solver):
    """The hand-written RK4 kernel of before (reference: the generated loop must equal it)."""

    name: str = "legacy-rk4"
    backend: str = "auto"
    order: ClassVar[int] = 4
    kernel_source: ClassVar[str] = _LEGACY_RK4_KERNEL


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


RALSTON = dict(c=(0.0, 2 / 3), a=((), (2 / 3,)), b=(1 / 4, 3 / 4), order=2)
BOGACKI_SHAMPINE = dict(
    c=(0.0, 1 / 2, 3 / 4, 1.0),
    a=((), (1 / 2,), (0.0, 3 / 4), (2 / 9, 1 / 3, 4 / 9)),
    b=(2 / 9, 1 / 3, 4 / 9, 0.0),
    b_low=(7 / 24, 1 / 4, 1 / 3, 1 / 8),
    order=3,
    error_order=2,
)


def _unregister(*names: str) -> None:
    for name in names:
        for key in [k for k in METHODS if k == name or k.startswith(f"{name}-")]:
            METHODS.pop(key, None)
        SOLVERS.pop(name, None)


@pytest.fixture
def registered():
    names: list[str] = []

    def add(solver):
        register(solver)
        names.append(solver.name)
        return solver

    yield add
    _unregister(*names)


def test_rk4_is_its_tableau_and_reproduces_the_hand_written_kernel(unicycle, registered):
    registered(LegacyRK4)
    assert isinstance(RK4(), ExplicitRungeKutta) and RK4().stages == 4 and not RK4().adaptive
    x0 = unicycle.initial_state(5.0, 4 * DEG, 4 * DEG, 4 * DEG)
    new = simulate(unicycle, x0, 1.0, 1e-3, PD(), method="rk4-compiled", save_every=7)
    old = simulate(unicycle, x0, 1.0, 1e-3, PD(), method="legacy-rk4-compiled", save_every=7)
    np.testing.assert_array_equal(new.t, old.t)
    np.testing.assert_array_equal(new.x, old.x)  # bit for bit
    np.testing.assert_array_equal(new.u, old.u)
    assert new.meta["n_fev"] == old.meta["n_fev"] == 4000
    # a fall: the same step, the same state
    tilt = unicycle.initial_state(5.0, 40 * DEG, 4 * DEG, 4 * DEG)
    new = simulate(unicycle, tilt, 3.0, 1e-3, None, method="rk4-compiled")
    old = simulate(unicycle, tilt, 3.0, 1e-3, None, method="legacy-rk4-compiled")
    assert new.status == old.status == "fell"
    np.testing.assert_array_equal(new.x, old.x)
    # and the NumPy reference of the tableau is the textbook step, bit for bit
    rng = np.random.default_rng(3)
    mat = rng.normal(size=(5, 5))

    def f(t, x):
        return mat @ x + math.sin(t)

    x, t, h = rng.normal(size=5), 0.3, 1e-2
    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    np.testing.assert_array_equal(RK4().step(f, t, x, h), x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))


def test_the_same_tableau_under_another_name_gives_the_same_numbers(unicycle, registered):
    rk = RK4()
    registered(ExplicitRungeKutta(name="classic4", c=rk.c, a=rk.a, b=rk.b, order=4))
    assert {"classic4", "classic4-compiled", "classic4-python"} <= set(METHODS)
    x0 = unicycle.initial_state(5.0, 4 * DEG, 4 * DEG, 4 * DEG)
    mine = simulate(unicycle, x0, 0.5, 1e-3, PD(), method="classic4")
    builtin = simulate(unicycle, x0, 0.5, 1e-3, PD(), method="rk4")
    assert mine.meta["backend"] == "compiled" and mine.meta["method"] == "classic4"
    np.testing.assert_array_equal(mine.x, builtin.x)
    ref = simulate(unicycle, x0, 0.5, 1e-3, PD(), method="classic4-python")
    np.testing.assert_array_equal(ref.x, simulate(unicycle, x0, 0.5, 1e-3, PD(), method="rk4-python").x)


def test_dop853_on_the_shared_adaptive_loop_reproduces_the_hand_written_kernel(unicycle, registered):
    registered(LegacyDOP853)
    dop = DOP853()
    assert isinstance(dop, ExplicitRungeKutta) and dop.adaptive and dop.stages == 12 and dop.order == 8
    for tilt, rtol, save in ((8, 1e-10, 1), (15, 1e-6, 10)):
        x0 = unicycle.initial_state(5.0, tilt * DEG, tilt * DEG, tilt * DEG)
        new = simulate(unicycle, x0, 2.0, 1e-3, PD(), method="dop853", rtol=rtol, atol=rtol / 100, save_every=save)
        old = simulate(
            unicycle, x0, 2.0, 1e-3, PD(), method="legacy-dop853", rtol=rtol, atol=rtol / 100, save_every=save
        )
        assert new.meta["backend"] == old.meta["backend"] == "compiled"
        np.testing.assert_array_equal(new.t, old.t)
        np.testing.assert_array_equal(new.x, old.x)  # bit for bit: the same steps, samples and dense output
        assert (new.meta["n_steps"], new.meta["n_rejected"], new.meta["n_fev"]) == (
            old.meta["n_steps"],
            old.meta["n_rejected"],
            old.meta["n_fev"],
        )
    # a fall located on the 7th-order dense output, at the same time and state
    tilt = unicycle.initial_state(5.0, 40 * DEG, 4 * DEG, 4 * DEG)
    new = simulate(unicycle, tilt, 3.0, 1e-3, None, method="dop853")
    old = simulate(unicycle, tilt, 3.0, 1e-3, None, method="legacy-dop853")
    assert new.status == old.status == "fell" and new.t[-1] == old.t[-1]
    np.testing.assert_array_equal(new.x, old.x)


def _close(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def test_a_tableau_runs_compiled_and_converges_with_its_order(registered):
    registered(ExplicitRungeKutta(name="ralston", **RALSTON))
    disc = RollingDisc()
    x0 = disc.initial_state(speed=2.0, theta=0.05)
    fast = simulate(disc, x0, 1.0, 1e-3, method="ralston", save_every=10)
    ref = simulate(disc, x0, 1.0, 1e-3, method="ralston-python", save_every=10)
    assert fast.meta["backend"] == "compiled" and ref.meta["backend"] == "python"
    assert fast.meta["n_fev"] == 2000
    np.testing.assert_array_equal(fast.t, ref.t)
    assert _close(fast.x, ref.x) < 1e-12
    exact = simulate(disc, x0, 1.0, 1e-4, method="rk4").x[-1]
    errs = [np.max(np.abs(simulate(disc, x0, 1.0, dt, method="ralston").x[-1] - exact)) for dt in (2e-3, 1e-3)]
    assert 3.5 < errs[0] / errs[1] < 4.5, errs


def test_an_embedded_pair_steps_adaptively(registered):
    registered(ExplicitRungeKutta(name="bs32", **BOGACKI_SHAMPINE))
    solver = ExplicitRungeKutta(name="bs32", **BOGACKI_SHAMPINE)
    assert solver.adaptive and solver.kernel_options(1.0, 1e-3).tolist() == [1e-10, 1e-12, 1e7]
    disc = RollingDisc()
    x0 = disc.initial_state(speed=2.0, theta=0.05)
    exact = simulate(disc, x0, 1.0, 1e-3, method="rk4", save_every=100)
    fast = simulate(disc, x0, 1.0, 1e-3, method="bs32", rtol=1e-8, atol=1e-10, save_every=100)
    ref = simulate(disc, x0, 1.0, 1e-3, method="bs32-python", rtol=1e-8, atol=1e-10, save_every=100)
    assert fast.meta["backend"] == "compiled" and fast.status == "finished"
    np.testing.assert_allclose(fast.t, exact.t)
    assert _close(fast.x, exact.x) < 1e-6
    assert _close(fast.x, ref.x) < 1e-9
    assert fast.meta["n_steps"] > 0 and fast.meta["n_fev"] >= 4 * fast.meta["n_steps"]
    # a looser tolerance takes fewer steps and is less accurate
    loose = simulate(disc, x0, 1.0, 1e-3, method="bs32", rtol=1e-5, atol=1e-7, save_every=100)
    assert loose.meta["n_steps"] < fast.meta["n_steps"] and _close(loose.x, exact.x) > _close(fast.x, exact.x)
    # a fall is located on the interpolant, as the reference does
    slow = disc.initial_state(speed=0.1, theta=0.1)
    fell = simulate(disc, slow, 2.0, 1e-3, method="bs32", fall_angle=30 * DEG)
    fell_ref = simulate(disc, slow, 2.0, 1e-3, method="bs32-python", fall_angle=30 * DEG)
    assert fell.status == fell_ref.status == "fell"
    assert abs(abs(fell["theta"][-1]) - 30 * DEG) < 1e-6 and abs(fell.t[-1] - fell_ref.t[-1]) < 1e-9


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(c=(0.0, 0.5), a=((), (0.5,)), b=(1.0,), order=2), "one per stage"),
        (dict(c=(0.0, 0.5), a=((), (0.4,)), b=(0.0, 1.0), order=2), "c\\[1\\] = 0.5 is not the sum"),
        (dict(c=(0.0, 0.5), a=((1.0,), (0.5,)), b=(0.0, 1.0), order=2), "on or above the diagonal"),
        (dict(c=(0.0, 0.5), a=((), (0.5,)), b=(0.0, float("nan")), order=2), "b\\[1\\] = nan"),
        (dict(c=(0.0, 0.5), a=((), (0.5,)), b=(0.0, 1.0), order=0), "order=0"),
        (dict(c=(0.0, 0.5), a=((), (0.5,)), b=(0.0, 1.0), order=2, b_low=(1.0, 0.0)), "error_order"),
        (dict(c=(0.0, 0.5), a=((), (0.5,)), b=(0.0, 1.0), order=2, error_order=1), "needs b_error or b_low"),
        (dict(c=(0.0,), a=((),), b=(1.0,), order=1, b_low=(1.0,), error_order=1, rtol=0.0), "rtol"),
    ],
)
def test_bad_tableaux_are_refused(kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        ExplicitRungeKutta(name="bad", **kwargs)


def test_register_refuses_what_is_not_a_solver():
    with pytest.raises(InvalidInputError, match="ExplicitRungeKutta"):
        register(object())  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="no name"):
        register(ExplicitRungeKutta(**RALSTON))
