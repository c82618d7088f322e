"""Explicit Runge–Kutta methods given by their tableau, on loops written once (issue #23 item 4).

* The classical RK4, now the tableau on the generated fixed-step loop, reproduces the
  hand-written kernel it replaced (kept below as it was) bit for bit, and its Python
  reference to rounding; the same tableau registered under another name gives the same
  numbers (what a plug-in package does).
* A tableau of another method (Ralston's, order 2) runs compiled, agrees with its
  reference, and converges with its order.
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
