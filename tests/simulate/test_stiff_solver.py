"""The compiled Radau IIA solver (issue #14, item 4): order, scipy agreement, stiff tyre runs.

Textbook problems run the solver kernel on a plain numba ``rhs`` (no model): the kernel
source is written into a module with a zero controller, the fall kernel and the shared
field kernels, as :mod:`appell.simulate.jit.module` does for a model.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.simulate import METHODS, get_solver, simulate
from appell.simulate.solvers.radau import MU_COMPLEX, MU_REAL, RADAU_A, RADAU_C, RADAU_E, RADAU_P, RADAU_T, RADAU_TI

# one rhs for both textbook problems (one compile): p[0] > 0 is Van der Pol with mu = p[0],
# else x' = A x with A = p[1:17] (row major, 4 x 4)
_TEXTBOOK_RHS = """
@njit(**_JIT)
def rhs(x, u, p, out):
    if p[0] > 0.0:
        out[0] = x[1]
        out[1] = p[0] * ((1.0 - x[0] * x[0]) * x[1]) - x[0]
        out[2] = 0.0
        out[3] = 0.0
    else:
        for i in range(4):
            s = 0.0
            for j in range(4):
                s += p[1 + 4 * i + j] * x[j]
            out[i] = s
"""


def _standalone(solver: Any, rhs_source: str, n: int, folder: Path) -> ModuleType:
    from appell.simulate.events import FALL_KERNEL
    from appell.simulate.jit.module import _prelude
    from appell.simulate.solvers.base import FIELD_KERNELS, METRICS_KERNEL

    source = "".join(
        [
            _prelude(),
            f"N_STATES = {n}\nN_INPUTS = 1\n\n",
            rhs_source,
            "\n@njit(**_JIT)\ndef control(t, x, p, g, u):\n    u[0] = 0.0\n",
            "\n@njit(**_JIT)\ndef power_coeffs(x, p, out):\n    out[0] = 0.0\n",
            FALL_KERNEL,
            METRICS_KERNEL,
            FIELD_KERNELS,
            "\n\n",
            solver.kernel(),
        ]
    )
    # named by its content, so numba's on-disk cache of an unchanged kernel is reused
    name = "radau_textbook_" + hashlib.sha256(source.encode()).hexdigest()[:16]
    path = folder / f"{name}.py"
    if not path.exists() or path.read_text() != source:
        path.write_text(source)
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # numba's cached machine code looks its module up by name
    spec.loader.exec_module(mod)
    return mod


def _run(mod: ModuleType, rtol: float, atol: float, x0: Any, p: Any, t_final: float, grid: Any) -> tuple[Any, ...]:
    x0 = np.asarray(x0, float)
    n = len(x0)
    grid = np.asarray(grid, float)
    cap = len(grid) + 2
    T, X, U = np.empty(cap), np.empty((cap, n)), np.empty((cap, 1))
    xf, uf, xdf = np.empty(n), np.empty(1), np.empty(n)
    ist, fst, peak = np.zeros(5, dtype=np.int64), np.zeros(4), np.zeros(n + 1)
    opts = get_solver("radau", rtol=rtol, atol=atol).kernel_options(t_final, 0.0)
    k = mod.solver_core(
        x0, np.asarray(p, float), np.zeros(1), float(t_final), 0.0, grid, 1, opts,
        np.zeros(0, dtype=np.int64), 1e300, True, T, X, U, xf, uf, xdf, ist, fst, peak, False,
    )  # fmt: skip
    return T[:k], X[:k], ist


@pytest.fixture(scope="module")
def textbook(tmp_path_factory: pytest.TempPathFactory) -> ModuleType:
    from appell.mechanics import cache

    folder = cache.cache_dir() / "tests"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only cache: compile in a temporary folder
        folder = tmp_path_factory.mktemp("radau")
    return _standalone(get_solver("radau"), _TEXTBOOK_RHS, 4, folder)


def test_constants_are_radau_iia_and_scipys():
    from scipy.integrate._ivp import radau as sr

    # the transformation diagonalises A^-1: eigenvalues mu_r and the pair mu_c, conj(mu_c)
    w = np.linalg.eigvals(np.linalg.inv(RADAU_A))
    assert np.min(np.abs(w - MU_REAL)) < 1e-12 and np.min(np.abs(w - MU_COMPLEX)) < 1e-12
    assert np.allclose(RADAU_T @ RADAU_TI, np.eye(3), atol=1e-14)
    for mine, theirs in ((RADAU_C, sr.C), (RADAU_E, sr.E), (RADAU_T, sr.T), (RADAU_TI, sr.TI), (RADAU_P, sr.P)):
        np.testing.assert_allclose(mine, theirs, rtol=1e-15, atol=1e-15)
    # the collocation polynomial Z^T P [s, s^2, s^3] passes through the stages at s = c_i
    S = np.array([RADAU_C, RADAU_C**2, RADAU_C**3])
    assert np.allclose(RADAU_P @ S, np.eye(3), atol=1e-13)


def test_registry_names_and_bad_options():
    assert {"radau", "radau-compiled", "radau-scipy"} <= set(METHODS)
    assert get_solver("radau-scipy").backend == "scipy"
    with pytest.raises(InvalidInputError, match="rtol=0"):
        get_solver("radau", rtol=0.0)
    with pytest.raises(InvalidInputError, match="max_steps=0"):
        get_solver("radau", max_steps=0)


@pytest.mark.slow
def test_order_five_on_a_stiff_linear_problem(textbook):
    # x' = A x with eigenvalues +-i (slow) and -1e4, -1e6 (stiff), started on the slow
    # subspace: the exact solution is V (cos t, -sin t, 0, 0)
    rng = np.random.default_rng(1)
    V = np.eye(4) + 0.3 * rng.normal(size=(4, 4))
    D = np.zeros((4, 4))
    D[0, 1], D[1, 0], D[2, 2], D[3, 3] = 1.0, -1.0, -1e4, -1e6
    A = V @ D @ np.linalg.inv(V)
    t_final = 10.0
    exact = V @ np.array([math.cos(t_final), -math.sin(t_final), 0.0, 0.0])
    p = np.concatenate([[0.0], A.ravel()])
    steps, errors = [], []
    for tol in (1e-4, 1e-5, 1e-6, 1e-7):
        _, X, ist = _run(textbook, tol, tol, V[:, 0], p, t_final, [t_final])
        assert ist[0] == 0
        steps.append(ist[1])
        errors.append(np.max(np.abs(X[-1] - exact)))
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert -5.8 < slope < -4.4, (steps, errors, slope)  # global error ~ h^5 (order 2s - 1)
    assert steps[-1] < 300  # the -1e6 mode does not limit the step (explicit: h < 3e-6)


@pytest.mark.slow
def test_van_der_pol_mu_1000_matches_scipy_radau(textbook):
    from scipy.integrate import solve_ivp

    mu = 1e3
    grid = np.linspace(0.0, 2000.0, 21)

    def f(t, y):
        return [y[1], mu * (1 - y[0] ** 2) * y[1] - y[0]]

    def jac(t, y):
        return [[0.0, 1.0], [-2 * mu * y[0] * y[1] - 1.0, mu * (1 - y[0] ** 2)]]

    tight = solve_ivp(f, (0, 2000), [2.0, 0.0], method="Radau", t_eval=grid, rtol=1e-12, atol=1e-12, jac=jac)
    scale = np.array([1.0, mu])  # y2 reaches ~ mu at the jumps
    for tol in (1e-6, 1e-9):
        _, X, ist = _run(textbook, tol, tol * 1e-2, [2.0, 0.0, 0.0, 0.0], [mu], 2000.0, grid)
        ref = solve_ivp(f, (0, 2000), [2.0, 0.0], method="Radau", t_eval=grid, rtol=tol, atol=tol * 1e-2)
        assert ist[0] == 0
        mine = np.max(np.abs(X[:, :2] - tight.y.T) / scale)
        theirs = np.max(np.abs(ref.y.T - tight.y.T) / scale)
        # the same method and step control (the two padding states change the RMS norm, so
        # the step sequences differ slightly): the same accuracy
        assert mine < 3 * theirs + 1e-12
        assert np.max(np.abs(X[:, :2] - ref.y.T) / scale) < 3 * theirs + 1e-12
    assert np.max(np.abs(X[:, :2] - tight.y.T) / scale) < 1e-7


# ---------------------------------------------------------------- the stiff tyre unicycle
def _tyre(factor: float) -> Any:
    from appell.models.tyre import LinearTyre, scale_stiffness
    from appell.models.tyre_unicycle import TyreUnicycle

    return TyreUnicycle(tyre=scale_stiffness(LinearTyre(), factor))


@pytest.mark.slow
@pytest.mark.parametrize("factor", [1e2, 1e4])
def test_stiff_tyre_unicycle_matches_scipy_radau_and_bdf(factor):
    from appell.analysis.stiff_limit import SET2, stiff_reference
    from appell.control import PD

    m = _tyre(factor)
    x0 = m.initial_state(**SET2)
    sol = simulate(m, x0, 1.0, 0.05, PD(), method="radau-compiled", rtol=1e-10, atol=1e-12)
    assert sol.meta["backend"] == "compiled" and sol.status == "finished"
    for method in ("Radau", "BDF"):
        # scipy with the model's exact closed-loop Jacobian
        _, x_ref = stiff_reference(m, x0, 1.0, PD(), t_eval=sol.t, rtol=1e-11, atol=1e-13, method=method)
        assert np.max(np.abs(sol.x - x_ref)) < 2e-8, method


@pytest.mark.slow
def test_stiff_tyre_radau_takes_few_steps_where_dop853_takes_many():
    from appell.analysis.stiff_limit import SET2
    from appell.control import PD

    m = _tyre(1e4)
    x0 = m.initial_state(**SET2)
    stiff = simulate(m, x0, 0.2, 0.01, PD(), method="radau", rtol=1e-6, atol=1e-9)
    explicit = simulate(m, x0, 0.2, 0.01, PD(), method="dop853", rtol=1e-6, atol=1e-9)
    assert stiff.status == explicit.status == "finished"
    assert stiff.meta["backend"] == explicit.meta["backend"] == "compiled"
    # DOP853's step is bounded by the fastest tyre mode (stability), Radau's by accuracy
    assert explicit.meta["n_steps"] > 100 * stiff.meta["n_steps"]
    assert explicit.meta["n_fev"] > 10 * stiff.meta["n_fev"]
    assert np.max(np.abs(stiff.x - explicit.x)) < 1e-5


@pytest.mark.slow
def test_compiled_radau_follows_scipys_radau_reference_backend():
    from appell.analysis.stiff_limit import SET2
    from appell.control import PD

    m = _tyre(1e2)
    x0 = m.initial_state(**SET2)
    fast = simulate(m, x0, 0.5, 0.05, PD(), method="radau", rtol=1e-7, atol=1e-9)
    ref = simulate(m, x0, 0.5, 0.05, PD(), method="radau-scipy", rtol=1e-7, atol=1e-9)
    assert (fast.meta["backend"], ref.meta["backend"]) == ("compiled", "scipy")
    np.testing.assert_allclose(fast.t, ref.t)
    # the same algorithm (the finite-difference Jacobians differ): agreement at the tolerance
    assert np.max(np.abs(fast.x - ref.x) / (1e-9 + np.abs(ref.x))) < 1e-7


def test_agrees_with_the_independent_plain_newton_radau(textbook):
    # appell.simulate.stiff.radau5: the untransformed 3n Newton system and step doubling
    from appell.simulate.stiff import radau5

    lam = np.array([[-1e5, 1.0], [0.0, -0.5]])
    A = np.zeros((4, 4))
    A[:2, :2] = lam
    A[2, 3], A[3, 2] = 1.0, -1.0
    p = np.concatenate([[0.0], A.ravel()])
    x0 = np.array([1.0, 1.0, 0.0, 1.0])
    grid = np.linspace(0.0, 4.0, 9)
    _, X, ist = _run(textbook, 1e-10, 1e-12, x0, p, 4.0, grid)
    t2, X2 = radau5(lambda t, x: A @ x, lambda t, x: A, (0.0, 4.0), x0, t_eval=grid, rtol=1e-10, atol=1e-12)
    assert ist[0] == 0
    np.testing.assert_allclose(t2, grid)
    assert np.max(np.abs(X - X2)) < 1e-8
    # and both follow the exact slow solution: x2 = e^(-t/2), (x3, x4) a rotation
    np.testing.assert_allclose(X[:, 1], np.exp(-0.5 * grid), rtol=1e-8)
    np.testing.assert_allclose(X[:, 3], np.cos(grid), atol=1e-8)


@pytest.mark.slow
def test_fall_event_located_as_by_dop853():
    # no controller: the slipping unicycle falls over; both adaptive kernels locate |theta| or
    # |gamma| = 80 deg on their continuous extensions
    m = _tyre(1.0)
    x0 = m.initial_state(speed=1.0, theta=0.3, gamma=0.3)
    stiff = simulate(m, x0, 5.0, 0.01, method="radau", rtol=1e-10, atol=1e-12)
    explicit = simulate(m, x0, 5.0, 0.01, method="dop853", rtol=1e-10, atol=1e-12)
    assert stiff.meta["backend"] == explicit.meta["backend"] == "compiled"
    assert stiff.status == explicit.status == "fell"
    assert abs(stiff.t[-1] - explicit.t[-1]) < 1e-6
    assert max(abs(stiff["theta"][-1]), abs(stiff["gamma"][-1])) == pytest.approx(math.radians(80.0), abs=1e-6)


@pytest.mark.slow
def test_batch_of_stiff_runs_equals_one_at_a_time():
    from appell.control import PD
    from appell.simulate import simulate_batch

    m = _tyre(1e4)
    X0 = np.array([m.initial_state(speed=v, theta=0.1, gamma=-0.05, psi=0.1) for v in (2.0, 3.5, 5.0)])
    batch = simulate_batch(m, X0, 0.5, 0.05, PD(), method="radau", rtol=1e-8, atol=1e-10)
    for i, x0 in enumerate(X0):
        one = simulate(m, x0, 0.5, 0.05, PD(), method="radau", rtol=1e-8, atol=1e-10)
        np.testing.assert_array_equal(batch.x_final[i], one.x[-1])  # the same kernel, bit for bit
        assert batch.n_steps[i] == one.meta["n_steps"]
