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

import numpy as np
import pytest
from legacy_kernels import LegacyDOP853, LegacyRK4  # the hand-written kernels of before

from appell.control import PD
from appell.errors import InvalidInputError
from appell.models.rolling_disc import RollingDisc
from appell.simulate import METHODS, register, simulate, simulate_batch
from appell.simulate.solvers import SOLVERS, ExplicitRungeKutta
from appell.simulate.solvers.dop853 import DOP853
from appell.simulate.solvers.rk4 import RK4

DEG = math.pi / 180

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


def test_rk4_lane_kernel_is_generated_from_its_tableau(unicycle, registered):
    """The lane kernel of batches is the generated fixed-step loop too: the hand-written one, bit for bit."""
    from legacy_kernels import _LEGACY_RK4_LANE_KERNEL

    # the same source but for the names of the step fractions
    assert RK4().lane_kernel_source == _LEGACY_RK4_LANE_KERNEL.replace("h2", "h_2").replace("h6", "h_6")
    registered(LegacyRK4)
    X0 = np.stack([unicycle.initial_state(5.0, d * DEG, d * DEG, -d * DEG) for d in (2.0, 5.0, 9.0, 30.0, 45.0)])
    new = simulate_batch(unicycle, X0, 1.0, 1e-3, PD(), method="rk4", lanes=True)
    old = simulate_batch(unicycle, X0, 1.0, 1e-3, PD(), method="legacy-rk4", lanes=True)
    assert new.meta["kernel"] == old.meta["kernel"] == "lanes"
    assert list(new.status) == list(old.status)
    np.testing.assert_array_equal(new.x_final, old.x_final)
    np.testing.assert_array_equal(new.n_fev, old.n_fev)


def test_a_plugin_tableau_runs_batches_on_the_lanes(registered):
    registered(ExplicitRungeKutta(name="ralston", **RALSTON))
    disc = RollingDisc()
    X0 = np.stack([disc.initial_state(speed=v, theta=0.05) for v in (0.1, 1.0, 2.0, 3.0, 4.0)])
    lanes = simulate_batch(disc, X0, 1.0, 1e-3, method="ralston", lanes=True)
    per_run = simulate_batch(disc, X0, 1.0, 1e-3, method="ralston", lanes=False)
    assert lanes.meta["kernel"] == "lanes" and per_run.meta["kernel"] == "per-run"
    assert list(lanes.status) == list(per_run.status) and "fell" in list(lanes.status)
    np.testing.assert_allclose(lanes.x_final, per_run.x_final, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(lanes.n_fev, per_run.n_fev)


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


def test_dop853_coefficients_are_scipys_without_importing_scipy_integrate():
    """The tableau is read from scipy's coefficient module alone (its package init costs 0.3 s a run)."""
    import subprocess
    import sys

    from scipy.integrate._ivp import dop853_coefficients as ref

    from appell.simulate.solvers.dop853 import _coefficients

    dc = _coefficients()
    for name in ("A", "B", "C", "E3", "E5", "D"):
        np.testing.assert_array_equal(getattr(dc, name), getattr(ref, name))
    assert dc.N_STAGES == ref.N_STAGES == 12
    code = "import sys\nfrom appell.simulate.solvers import DOP853\nDOP853()\nprint('scipy.integrate' in sys.modules)\n"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert done.stdout.strip() == "False", done.stdout + done.stderr
