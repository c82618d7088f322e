"""The solver registry: a new solver is one module (here: a class in this test module).

A compiled Heun (explicit trapezoidal, order 2) with its Python reference is defined below,
registered, and runs through ``simulate`` and ``simulate_batch`` like the built-in ones:
compiled and reference agree, and the method converges with order two. Also: the rolling
disc (no inputs, fall state theta only) simulates compiled with its own fall condition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.models.rolling_disc import RollingDisc
from appell.simulate import METHODS, Solver, register, simulate, simulate_batch
from appell.simulate.solvers import SOLVERS

DEG = math.pi / 180

_HEUN_KERNEL = '''
@njit(**_JIT)
def solver_core(x0, p, g, t_final, dt, grid, save_every, opts, fall_idx, fall, store,
                T, X, U, xf, uf, xdf, istat, fstat, peak, metrics):
    """Heun's method (explicit trapezoidal rule) with the fall event."""
    n = N_STATES
    n_steps = np.int64(opts[0])
    x = x0.copy()
    tmp = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    u = np.empty(N_INPUTS)
    c = np.empty(N_INPUTS)
    pw = np.zeros(2)
    status = 0
    done = 0
    t_end = 0.0
    for i in range(fstat.shape[0]):
        fstat[i] = 0.0
    j = 0
    if store:
        j = _save(j, 0.0, x, p, g, u, T, X, U)
    if metrics:
        control(0.0, x, p, g, u)
        _update_metrics(x, u, p, c, peak, 0.0, pw, fstat)
    for k in range(1, n_steps + 1):
        t_prev = (k - 1) * dt
        control(t_prev, x, p, g, u)
        rhs(x, u, p, k1)
        for i in range(n):
            tmp[i] = x[i] + dt * k1[i]
        control(t_prev + dt, tmp, p, g, u)
        rhs(tmp, u, p, k2)
        finite = True
        for i in range(n):
            tmp[i] = x[i] + 0.5 * dt * (k1[i] + k2[i])
            if not (tmp[i] - tmp[i] == 0.0):
                finite = False
        if not finite:
            status = 2
            break
        for i in range(n):
            x[i] = tmp[i]
        done = k
        t_end = k * dt
        if metrics:
            control(t_end, x, p, g, u)
            _update_metrics(x, u, p, c, peak, dt, pw, fstat)
        fell = _fell(x, fall_idx, fall)
        if store and (fell or k % save_every == 0 or k == n_steps):
            j = _save(j, t_end, x, p, g, u, T, X, U)
        if fell:
            status = 1
            break
    _finish(t_end, x, p, g, xf, uf, xdf)
    istat[0] = status
    istat[1] = done
    istat[2] = 0
    istat[3] = 2 * done
    istat[4] = 0
    fstat[0] = t_end
    return j
'''


@dataclass(frozen=True)
class Heun(Solver):
    """Heun's method: the tableau c = (0, 1), b = (1/2, 1/2)."""

    name: str = "heun"
    backend: str = "auto"
    order: ClassVar[int] = 2
    kernel_source: ClassVar[str] = _HEUN_KERNEL

    @staticmethod
    def step(f, t, x, dt):
        k1 = f(t, x)
        k2 = f(t + dt, x + dt * k1)
        return x + dt / 2 * (k1 + k2)


@pytest.fixture
def heun():
    register(Heun)
    yield Heun
    for key in ("heun", "heun-compiled", "heun-python"):
        METHODS.pop(key, None)
    SOLVERS.pop("heun", None)


def _close(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def test_a_registered_solver_runs_compiled_and_as_reference(unicycle, heun):
    from appell.control import PD

    assert {"heun", "heun-compiled", "heun-python"} <= set(METHODS)
    x0 = unicycle.initial_state(5.0, 4 * DEG, 4 * DEG, 4 * DEG)
    fast = simulate(unicycle, x0, 0.2, 1e-3, PD(), method="heun", save_every=5)
    ref = simulate(unicycle, x0, 0.2, 1e-3, PD(), method="heun-python", save_every=5)
    assert fast.meta["backend"] == "compiled" and ref.meta["backend"] == "python"
    assert fast.meta["method"] == "heun" and fast.meta["n_fev"] == 400
    np.testing.assert_array_equal(fast.t, ref.t)
    assert _close(fast.x, ref.x) < 1e-10 and _close(fast.u, ref.u) < 1e-10
    # second order: halving the step divides the error by about four
    exact = simulate(unicycle, x0, 0.2, 1e-4, PD(), method="rk4").x[-1]
    errs = [np.max(np.abs(simulate(unicycle, x0, 0.2, dt, PD(), method="heun").x[-1] - exact)) for dt in (1e-3, 5e-4)]
    assert 3.0 < errs[0] / errs[1] < 5.0, errs
    # and batches take it too, as single runs (those in C on the C tier: to rounding)
    X0 = np.stack([x0, unicycle.initial_state(5.0, -3 * DEG, 2 * DEG, 0.0)])
    res = simulate_batch(unicycle, X0, 0.2, 1e-3, method="heun")
    one = simulate(unicycle, X0[1], 0.2, 1e-3, PD(), method="heun")
    np.testing.assert_allclose(res.x_final[1], one.x[-1], rtol=1e-13, atol=1e-13)


def test_unknown_method_names_the_registered_ones(unicycle, heun):
    with pytest.raises(InvalidInputError, match="heun-compiled"):
        simulate(unicycle, unicycle.initial_state(5.0), 0.1, 1e-3, method="euler")


def test_rolling_disc_falls_by_its_own_condition_compiled():
    disc = RollingDisc()
    x0 = disc.initial_state(speed=0.1, theta=0.1)  # far below the critical speed: it falls
    fast = simulate(disc, x0, 2.0, 1e-3, method="rk4")
    ref = simulate(disc, x0, 2.0, 1e-3, method="rk4-python")
    assert fast.meta["backend"] == "compiled"
    assert fast.status == ref.status == "fell" and fast.t[-1] == ref.t[-1] < 2.0
    assert "|theta| reached 80 deg" in fast.message and fast.message == ref.message
    assert abs(fast["theta"][-1]) >= 80 * DEG and fast.u.shape == (len(fast.t), 0)
    assert _close(fast.x, ref.x) < 1e-9
    low = simulate(disc, x0, 2.0, 1e-3, method="dop853", fall_angle=30 * DEG)
    assert low.status == "fell" and abs(abs(low["theta"][-1]) - 30 * DEG) < 1e-9 and low.t[-1] < fast.t[-1]
    # above the critical speed it keeps rolling; a batch reports the disc's own metrics
    fast_disc = disc.initial_state(speed=2.0, theta=0.05)
    res = simulate_batch(disc, np.stack([x0, fast_disc]), 2.0, 1e-3)
    assert list(res.status) == ["fell", "finished"]
    metrics = res.metrics()
    assert "peak_abs_theta" in metrics and "motor_energy_abs" not in metrics
    np.testing.assert_allclose(metrics["final_phi_dot"], res.xdot_final[:, 7])
    with pytest.raises(InvalidInputError, match="theta"):
        simulate(disc, x0, 1.0, 1e-3, fall_angle=math.pi / 2)


def test_save_at_explicit_times(unicycle):
    from appell.control import PD
    from appell.simulate import SaveAt

    ts = [0.0, 0.013, 0.1, 0.25]
    x0 = unicycle.initial_state(5.0, 4 * DEG, 4 * DEG, 4 * DEG)
    fast = simulate(unicycle, x0, 0.25, 1e-3, PD(), method="dop853", saveat=SaveAt(ts=ts))
    ref = simulate(unicycle, x0, 0.25, 1e-3, PD(), method="dop853-scipy", saveat=SaveAt(ts=ts))
    assert fast.meta["backend"] == "compiled"
    np.testing.assert_array_equal(fast.t, ts)
    np.testing.assert_allclose(ref.t, ts)
    assert _close(fast.x, ref.x) < 1e-9
    with pytest.raises(InvalidInputError, match="fixed step"):
        simulate(unicycle, x0, 0.25, 1e-3, PD(), method="rk4", saveat=SaveAt(ts=ts))
    with pytest.raises(InvalidInputError, match="increasing"):
        SaveAt(ts=[0.2, 0.1])
