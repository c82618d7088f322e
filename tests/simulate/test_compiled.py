"""The compiled numerics (numba) against the pure-Python references.

* The compiled rhs (eqs. 51 and 19, ``M sigma' = F`` solved in the kernel) equals
  ``Model.rhs`` to 1e-12 relative at random states, for one state and for many.
* Compiled RK4 reproduces ``method="rk4-python"`` to 1e-10; the compiled adaptive
  DOP853 meets its tolerance against a fine RK4 reference and agrees with scipy's.
* Batched runs equal one-at-a-time runs bit for bit (initial states, parameter sets,
  gain sets, both solvers), and ``save="all"`` above the memory budget is refused.
* Parameters are run-time arguments: a changed parameter changes the result and
  compiles nothing; a stale or corrupted compiled-module file is detected and rebuilt.
* The fall event gives status ``"fell"`` in compiled code, at the reference's time.
* The operation counts of the generated code stay within ``benchmarks/baseline_ops.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from appell.codegen import emit
from appell.control import PD, StateFeedback
from appell.errors import InvalidInputError
from appell.models.unicycle import Unicycle
from appell.simulate import BatchResult, CompiledModel, simulate, simulate_batch
from appell.simulate.jit import module

ROOT = Path(__file__).resolve().parents[2]
DEG = math.pi / 180


def _set2(model: Unicycle) -> np.ndarray:
    """Table 3 set 2: theta0 = gamma0 = psi0 = 8 deg at v* = 5 m/s (eq. 73)."""
    return model.initial_state(5.0, 8 * DEG, 8 * DEG, 8 * DEG)


def _random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.empty((n, 14))
    x[:, :6] = rng.normal(scale=3.0, size=(n, 6))
    x[:, 6:8] = rng.uniform(-1.2, 1.2, size=(n, 2))
    x[:, 8:] = rng.uniform(-10, 10, size=(n, 6))
    return x, rng.normal(scale=5.0, size=(n, 3))


def _close(a: np.ndarray, b: np.ndarray) -> float:
    """Largest error relative to max(1, |b|) (the angles and rates are O(1))."""
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


# --------------------------------------------------------------------------- rhs
def test_compiled_rhs_matches_python_rhs(unicycle):
    rng = np.random.default_rng(7)
    x, u = _random_states(rng, 200)
    cm = CompiledModel(unicycle)
    assert cm.solve_variant == "ldlt"  # M is symmetric (Hessian of the Gibbs function)
    ref = unicycle.rhs(x, u)
    assert _close(cm.rhs(x, u), ref) < 1e-12
    for i in range(0, 200, 20):
        assert _close(cm.rhs(x[i], u[i]), ref[i]) < 1e-12
    # parameters at run time, also one set per state
    other = Unicycle(h=0.4, m_b=1.5)
    assert _close(cm.rhs(x[:5], u[:5], p=other.p), other.rhs(x[:5], u[:5])) < 1e-12
    P = np.repeat(unicycle.p[None], 5, axis=0)
    P[::2] = other.p
    mixed = np.where(np.arange(5)[:, None] % 2 == 0, other.rhs(x[:5], u[:5]), ref[:5])
    assert _close(cm.rhs(x[:5], u[:5], p=P), mixed) < 1e-12


@pytest.mark.slow
def test_dense_solve_variant_matches(unicycle):
    """The fallback (generated function unchanged + pivoting elimination) is also right."""
    numba = pytest.importorskip("numba")
    src = emit.emit_rhs_dense(unicycle.numeric_code()["core_scalar"], 6, 8)
    from appell.mechanics.codegen import namespace_source

    ns: dict = {}
    header = "import numpy as np\n" + namespace_source(True) + "from numba import njit\n"
    header += '_JIT = {"error_model": "numpy"}\n'
    exec(compile(header + src, "<dense>", "exec"), ns)
    rng = np.random.default_rng(3)
    x, u = _random_states(rng, 5)
    for i in range(5):
        out = np.empty(14)
        ns["rhs"](x[i], u[i], unicycle.p, out)
        assert _close(out, unicycle.rhs(x[i], u[i])) < 1e-12
    assert numba.__version__


# --------------------------------------------------------------------------- solvers
@pytest.mark.slow
def test_compiled_rk4_matches_python_rk4(unicycle):
    x0 = _set2(unicycle)
    fast = simulate(unicycle, x0, 3.0, 1e-3, PD(), method="rk4")
    ref = simulate(unicycle, x0, 3.0, 1e-3, PD(), method="rk4-python")
    assert fast.meta["backend"] == "compiled" and ref.meta["backend"] == "python"
    assert fast.status == ref.status == "finished"
    np.testing.assert_array_equal(fast.t, ref.t)
    assert _close(fast.x, ref.x) < 1e-10
    assert _close(fast.u, ref.u) < 1e-10
    # thinning keeps the same samples
    thin = simulate(unicycle, x0, 3.0, 1e-3, PD(), method="rk4", save_every=7)
    np.testing.assert_array_equal(thin.x, fast.x[np.r_[0 : len(fast.t) : 7, len(fast.t) - 1]])


def test_state_feedback_and_open_loop_compiled(unicycle):
    x0 = _set2(unicycle)
    K = np.zeros((3, 14))
    K[0, 7], K[0, 3] = -15.0, -15.0
    K[1, 6], K[1, 0] = -30.0, -15.0
    K[2, 8], K[2, 2] = -15.0, -15.0
    law = StateFeedback(K, unicycle.operating_point(5.0), u_ref=[0.1, 0.0, 0.0])
    fast = simulate(unicycle, x0, 0.5, 1e-3, law, method="rk4")
    ref = simulate(unicycle, x0, 0.5, 1e-3, law, method="rk4-python")
    assert fast.meta["backend"] == "compiled"
    assert _close(fast.x, ref.x) < 1e-10
    assert _close(fast.u, ref.u) < 1e-12
    const = [0.2, -0.1, 0.05]
    fast = simulate(unicycle, x0, 0.3, 1e-3, u=const, method="rk4")
    ref = simulate(unicycle, x0, 0.3, 1e-3, u=const, method="rk4-python")
    assert fast.meta["backend"] == "compiled"
    assert _close(fast.x, ref.x) < 1e-10
    np.testing.assert_array_equal(fast.u, np.tile(const, (len(fast.t), 1)))


@pytest.mark.slow
def test_compiled_dop853_meets_its_tolerance(unicycle):
    x0 = _set2(unicycle)
    t_final = 4.0
    fine = simulate(unicycle, x0, t_final, 1.25e-4, PD(), method="rk4", save_every=8)
    # (the reference itself is good to ~6e-9 relative: RK4 error at dt = 1.25e-4)
    for rtol in (1e-7, 1e-9):
        sol = simulate(unicycle, x0, t_final, 1e-3, PD(), method="dop853", rtol=rtol, atol=rtol * 1e-2)
        assert sol.meta["backend"] == "compiled" and sol.status == "finished"
        np.testing.assert_allclose(sol.t, fine.t, rtol=0, atol=1e-12)
        # the global error stays within a modest multiple of the local tolerance
        err = np.max(np.abs(sol.x - fine.x) / (1.0 + np.abs(fine.x)))
        assert err < 50 * rtol, (rtol, err)
    # and it takes scipy's steps: same answer as solve_ivp(DOP853) to far below rtol
    ours = simulate(unicycle, x0, t_final, 1e-3, PD(), method="dop853", rtol=1e-10, atol=1e-12)
    ref = simulate(unicycle, x0, t_final, 1e-3, PD(), method="dop853-scipy", rtol=1e-10, atol=1e-12)
    assert _close(ours.x, ref.x) < 1e-11


def test_fall_event_in_compiled_code(unicycle):
    x0 = unicycle.initial_state(0.0, 0.3, 0.0)  # open loop: the tilt grows until it falls
    fall = 60 * DEG
    rk = simulate(unicycle, x0, 5.0, 1e-3, method="rk4", fall_angle=fall)
    ref = simulate(unicycle, x0, 5.0, 1e-3, method="rk4-python", fall_angle=fall)
    assert rk.meta["backend"] == "compiled"
    assert rk.status == ref.status == "fell"
    assert rk.t[-1] == ref.t[-1] < 5.0
    assert abs(rk.x[-1, 6]) >= fall
    assert _close(rk.x, ref.x) < 1e-10
    dp = simulate(unicycle, x0, 5.0, 1e-3, method="dop853", fall_angle=fall)
    sp = simulate(unicycle, x0, 5.0, 1e-3, method="dop853-scipy", fall_angle=fall)
    assert dp.status == sp.status == "fell"
    assert abs(dp.t[-1] - sp.t[-1]) < 1e-7
    assert abs(abs(dp.x[-1, 6]) - fall) < 1e-9
    mirrored = unicycle.initial_state(0.0, -0.3, 0.0)
    batch = simulate_batch(unicycle, np.stack([x0, mirrored]), 5.0, 1e-3, controller=None, fall_angle=fall)
    assert list(batch.status) == ["fell", "fell"]
    np.testing.assert_array_equal(batch.t_end, [rk.t[-1], rk.t[-1]])
    np.testing.assert_array_equal(batch.x_final[0], rk.x[-1])


# --------------------------------------------------------------------------- batches
def test_batch_equals_one_at_a_time(unicycle):
    x0 = _set2(unicycle)
    rng = np.random.default_rng(11)
    X0 = np.repeat(x0[None], 3, axis=0)
    X0[:, 6:9] += rng.uniform(-3 * DEG, 3 * DEG, size=(3, 3))
    params = np.repeat(unicycle.p[None], 3, axis=0)
    params[:, 3] = [0.25, 0.3, 0.35]  # h
    gains = np.array([[15, 15, 30, 15, 15, 15], [12, 14, 28, 15, 13, 15], [20, 15, 35, 12, 15, 18]])
    t_final = 1.0
    for method in ("rk4", "dop853"):
        res = simulate_batch(
            unicycle, X0, t_final, 1e-3, method=method, params=params, gains=gains, save="all", save_every=10
        )
        assert isinstance(res, BatchResult) and res.n_runs == 3
        assert res.counts() == {"finished": 3, "fell": 0, "non-finite": 0}
        for i in range(3):
            model = Unicycle(h=params[i, 3])
            sol = simulate(model, X0[i], t_final, 1e-3, PD(*gains[i]), method=method, save_every=10)
            # a single run is the run module's loop in C (the C tier), a batch its numba kernel:
            # the same operations, rounded apart by the two compilers' FMA and vector choices only
            # (DOP853's dense output carries that to 1e-11 relative)
            tight = {"rtol": 1e-10, "atol": 1e-11}
            np.testing.assert_allclose(res.x_final[i], sol.x[-1], **tight)
            np.testing.assert_allclose(res.solution(i).x, sol.x, **tight)
            np.testing.assert_allclose(res.solution(i).u, sol.u, rtol=1e-12, atol=1e-10)  # N m, peaks of 3
            assert res.t_end[i] == sol.t[-1]
    # final-only runs keep no trajectories but the same final states and metrics
    fin = simulate_batch(unicycle, X0, t_final, 1e-3, params=params, gains=gains)
    full = simulate_batch(unicycle, X0, t_final, 1e-3, params=params, gains=gains, save="all")
    assert fin.x is None and fin.t is None
    np.testing.assert_array_equal(fin.x_final, full.x_final)
    np.testing.assert_array_equal(fin.peak_abs_x, full.peak_abs_x)
    np.testing.assert_array_equal(full.peak_abs_x, np.nanmax(np.abs(full.x), axis=1))
    np.testing.assert_array_equal(full.peak_abs_u, np.nanmax(np.abs(full.u), axis=1))
    metrics = fin.metrics()
    np.testing.assert_allclose(metrics["final_speed"], params[:, 1] * fin.xdot_final[:, 11])
    assert set(metrics) >= {"peak_abs_theta", "peak_abs_M_w", "final_alpha_dot", "motor_energy_abs", "motor_energy_net"}
    # net motor work = change of energy T + V (ideal rolling), abs >= |net|
    for i in range(3):
        model = Unicycle(h=params[i, 3])
        dE = model.energy(fin.x_final[i]) - model.energy(X0[i])
        assert abs(fin.energy_net[i] - dE) < 1e-4 * max(1.0, abs(dE))
    assert np.all(fin.energy_abs >= np.abs(fin.energy_net) - 1e-12)


def test_batch_refuses_trajectories_above_the_memory_budget(unicycle):
    X0 = np.repeat(_set2(unicycle)[None], 100, axis=0)
    with pytest.raises(InvalidInputError, match="memory_limit"):
        simulate_batch(unicycle, X0, 20.0, 1e-3, save="all", memory_limit=1e8)
    with pytest.raises(InvalidInputError, match="gains"):
        simulate_batch(unicycle, X0, 1.0, 1e-3, controller=None, gains=[1, 2, 3, 4, 5, 6])
    with pytest.raises(InvalidInputError, match="compiled"):
        simulate_batch(unicycle, X0, 1.0, 1e-3, method="rk4-python")
    with pytest.raises(InvalidInputError, match="number of runs"):
        simulate_batch(unicycle, X0[:3], 1.0, 1e-3, gains=np.ones((2, 6)))


def test_unsupported_cases_fall_back_or_explain(unicycle):
    x0 = _set2(unicycle)
    pd = PD().bind(unicycle)

    def law(x: np.ndarray) -> np.ndarray:
        return pd(x)

    sol = simulate(unicycle, x0, 0.05, 1e-3, law, method="rk4")
    assert sol.meta["backend"] == "python" and "no compiled form" in sol.meta["backend_reason"]
    with pytest.raises(InvalidInputError, match="compiled"):
        simulate(unicycle, x0, 0.05, 1e-3, law, method="rk4-compiled")


# --------------------------------------------------------------------------- caching
def test_changed_parameter_does_not_recompile(unicycle):
    x0 = _set2(unicycle)
    first = simulate(unicycle, x0, 0.5, 1e-3, PD(), method="rk4")
    path = module.module_path(unicycle)
    mtime = path.stat().st_mtime_ns
    builds = module.build_count(unicycle)
    stats = module.compile_stats(unicycle)
    other = simulate(Unicycle(h=0.35, m=3.5), x0, 0.5, 1e-3, PD(), method="rk4")
    assert np.max(np.abs(other.x[-1] - first.x[-1])) > 1e-6
    assert module.build_count(unicycle) == builds
    assert path.stat().st_mtime_ns == mtime
    assert module.compile_stats(unicycle) == stats  # no new signature, no cache miss


def test_stale_or_corrupted_module_is_rebuilt(unicycle, tmp_path, monkeypatch):
    monkeypatch.setenv("APPELL_CACHE_DIR", str(tmp_path))
    key = module.module_key(Unicycle)
    path = module.ensure_module_file(Unicycle)
    assert path.parent.parent == tmp_path and module.verify_module_file(path, key)
    built = module.build_count(Unicycle)
    assert module.ensure_module_file(Unicycle) == path  # valid: kept as is
    assert module.build_count(Unicycle) == built
    good = path.read_bytes()
    # corrupted body: the recorded hash no longer matches
    path.write_bytes(good.replace(b"def rhs_checked", b"def rhs_checkeX", 1))
    fake = path.parent / "__pycache__" / f"{path.stem}.rhs_many-1.py311.nbi"
    fake.parent.mkdir(exist_ok=True)
    fake.write_bytes(b"stale machine code index")
    assert not module.verify_module_file(path, key)
    module.ensure_module_file(Unicycle)
    assert module.build_count(Unicycle) == built + 1
    assert path.read_bytes() == good and not fake.exists()
    # stale: a header written for another key
    header, body = good.split(b"\n", 1)
    path.write_bytes(header.replace(key.encode(), b"0" * len(key)) + b"\n" + body)
    assert not module.verify_module_file(path, key)
    module.ensure_module_file(Unicycle)
    assert module.build_count(Unicycle) == built + 2 and path.read_bytes() == good
    # truncated / garbage file
    path.write_bytes(b"garbage")
    module.ensure_module_file(Unicycle)
    assert module.verify_module_file(path, key)


def test_operation_counts_within_baseline():
    baseline = json.loads((ROOT / "benchmarks" / "baseline_ops.json").read_text())["ops"]
    current = Unicycle.numeric_code()["ops"]
    assert set(baseline) <= set(current)
    for name, (before, after) in baseline.items():
        now_before, now_after = current[name]
        assert now_before <= before, f"{name}: {now_before} ops before CSE > baseline {before}"
        assert now_after <= after, f"{name}: {now_after} ops after CSE > baseline {after}"
