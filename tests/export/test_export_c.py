"""The controllers exported as C99 (issue #26): strict compile, no allocation, equal to the Python law."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from appell.control import PD, CompiledFunction, PythonLaw, SymbolicController, lqr_full_state
from appell.control.limits import Saturated
from appell.errors import InvalidInputError
from appell.export import HEADER, SOURCE, CController, export_c, load_c
from appell.models.unicycle import Unicycle
from appell.scenario import load_scenario
from appell.simulate.controller import Controller, ControllerKernel

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("nm") is None, reason="needs gcc and nm")

STRICT = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c"]
ALLOCATION = ("malloc", "calloc", "realloc", "free")


@pytest.fixture(scope="module")
def model() -> Unicycle:
    return Unicycle()


def _strict_object(folder: Path) -> Path:
    """Compile the export with the strict flags; the object file."""
    done = subprocess.run([*STRICT, SOURCE, "-o", "law.o"], cwd=folder, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return folder / "law.o"


def _symbols(obj: Path) -> list[tuple[str, str]]:
    out = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    return [(line.split()[-2], line.split()[-1]) for line in out.splitlines() if line.strip()]


def _states(model: Unicycle, n: int, seed: int) -> np.ndarray:
    """Random states around the upright run: angles within +-0.6 rad, rates within +-3 rad/s."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-3.0, 3.0, size=(n, model.n_states))
    for name in ("theta", "gamma", "psi", "phi", "alpha", "beta"):
        X[:, model.state_names.index(name)] = rng.uniform(-0.6, 0.6, n)
    return X


def _check_files(folder: Path) -> str:
    """The export compiles strictly, includes only math.h and stdint.h, allocates nothing, has no mutable globals."""
    for name in (HEADER, SOURCE):
        includes = re.findall(r"#include\s*[<\"]([^>\"]+)", (folder / name).read_text())
        assert set(includes) <= {"math.h", "stdint.h", HEADER}, includes
    symbols = _symbols(_strict_object(folder))
    names = {s for _, s in symbols}
    assert not names & set(ALLOCATION), names
    # data symbols: only read-only ones (r/R); b/B/d/D/C would be mutable file-scope state
    mutable = [(k, s) for k, s in symbols if k in "bBdDCG"]
    assert not mutable, mutable
    assert {"appell_control_init", "appell_control_step"} <= names
    return (folder / HEADER).read_text()


def test_pd_of_table3_set2_compiles_strictly_without_allocation_and_equals_python(model, tmp_path):
    sc = load_scenario("table3-set2")
    m, _, law = sc.build()
    done = export_c(m, law, out=tmp_path / "pd")
    header = _check_files(done.folder)
    # the header documents y and u (order and units), the rate, the limits and what is baked in
    assert "y[6] theta (rad)" in header and "y[0] sigma1 (rad/s)" in header and "u[1] M_b (N m)" in header
    assert "Sample rate: the law is continuous" in header
    assert "p_b = 30.0" in header and "g = 9.81 m/s^2" in header
    assert "#define APPELL_N_Y 14" in header and "#define APPELL_N_U 3" in header
    c = load_c(done.folder).bind(m)
    X = _states(m, 1000, seed=26)
    python = PD().bind(m)
    ref = np.array([python(x) for x in X])
    got = np.array([c.step(0.0, x) for x in X])
    assert np.max(np.abs(ref)) > 10.0  # the states reach far from zero: a real comparison
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("which", ["lqr", "saturated"])
def test_state_feedback_and_saturated_equal_python(which, model, tmp_path):
    if which == "lqr":
        law = lqr_full_state(model, speed=5.0).controller
    else:
        law = Saturated(PD(), torque_limit=8.0, flywheel_rate_limit=2.0).bind(model)
    done = export_c(model, law, out=tmp_path / which)
    header = _check_files(done.folder)
    if which == "saturated":
        assert "|M_b| <= 8.0 N m; no torque that spins its flywheel past 2.0 rad/s" in header
    c = load_c(done.folder).bind(model)
    X = _states(model, 1000, seed=1)
    bound = law.bind(model)
    ref = np.array([bound.law(0.0, x) for x in X])
    got = np.array([c.step(0.0, x) for x in X])
    if which == "saturated":  # both the clip and the flywheel block are exercised
        assert np.any(np.abs(ref) == 8.0) and np.any(ref == 0.0) and np.any((np.abs(ref) > 0) & (np.abs(ref) < 8))
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("scenario", ["lane-change", "table3-set2-small-motor"])
def test_path_follower_and_motors_equal_python(scenario, tmp_path):
    """The gain-scheduled follower (tables, projection, interpolation) and the DC motors, along their own run."""
    sc = load_scenario(scenario)
    m, x0, law = sc.build()
    done = export_c(m, law, out=tmp_path / "law")
    header = _check_files(done.folder)
    if scenario == "lane-change":  # its limits, and no misnamed gains (its array starts with a header)
        assert "|M_b| <= 5.0 N m; no torque that spins its flywheel past 300.0 rad/s" in header
        assert "Gains:" not in header
    else:
        assert "M_b: DCMotor(resistance=0.6," in header and "voltage_limit=24.0, current_limit=25.0" in header
    c = load_c(done.folder).bind(m)
    rng = np.random.default_rng(3)
    T = rng.uniform(0.0, 6.0, 300)
    X = x0 + rng.normal(scale=0.02, size=(300, m.n_states))
    if scenario == "lane-change":  # positions along the route, so that the projection works
        X[:, m.state_names.index("x_G")] += 3.4 * T
        # and the balancing flywheel about its 300 rad/s limit: its rate taken, torques blocked
        near = np.repeat(X[:100], 2, axis=0)
        near[:, m.state_names.index("sigma1")] += rng.uniform(-60.0, 60.0, 200)
        near[:, m.state_names.index("sigma5")] += rng.choice([-1.0, 1.0], 200) * rng.uniform(250.0, 350.0, 200)
        X = np.vstack([X, near])
        T = np.concatenate([T, np.repeat(T[:100], 2)])
    ref = np.array([law.law(t, x) for t, x in zip(T, X)])
    got = np.array([c.step(t, x) for t, x in zip(T, X)])
    assert np.std(ref) > 0.05
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
    if scenario == "lane-change":
        assert np.sum(ref[-200:, 1] == 0.0) >= 2  # the limit engaged (a test that cannot fail otherwise)


def _clipped_balance(t, x, params):
    """A law of one's own (CompiledFunction): the balancing channel clipped, with a time term."""
    limit = params[0]
    m_b = 30.0 * x[6] + 15.0 * x[0] + 0.1 * math.sin(3.0 * t)
    return np.array([0.0, min(max(m_b, -limit), limit), -2.0 * x[8]])


def test_laws_of_ones_own_export_compiled_function_and_symbolic(model, tmp_path):
    import sympy as sm

    theta, sigma1, t, k = sm.symbols("theta sigma1 t k")
    laws = {
        "function": CompiledFunction(_clipped_balance, [4.0], names=["limit"]),
        "symbolic": SymbolicController([0, k * theta + 15 * sigma1 * sm.cos(t), 0], gains={"k": 30.0}),
    }
    X = _states(model, 300, seed=7)
    T = np.linspace(0.0, 3.0, 300)
    for name, law in laws.items():
        done = export_c(model, law, out=tmp_path / name)
        _check_files(done.folder)
        c = load_c(done.folder).bind(model)
        bound = law.bind(model)
        ref = np.array([bound.law(ti, x) for ti, x in zip(T, X)])
        got = np.array([c.step(ti, x) for ti, x in zip(T, X)])
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)
        if name == "function":
            assert np.any(np.abs(ref[:, 1]) == 4.0) and np.any(np.abs(ref[:, 1]) < 4.0)


class _Held:
    """The Python law with its input held over each step: the loop the C controller runs in."""

    @staticmethod
    def of(law):
        from appell.simulate.controller import Controller

        class Held(Controller):
            hold_input = True

            def __init__(self, inner):
                self.inner = inner

            def bind(self, m):
                return Held(self.inner.bind(m))

            def law(self, t, x):
                return self.inner.law(t, x)

            def __call__(self, x):
                return self.inner(x)

        return Held(law)


def _software_in_the_loop(tmp_path: Path, t_final: float) -> tuple[object, object]:
    from appell.simulate import simulate

    sc = load_scenario("table3-set2")
    m, x0, law = sc.build()
    c = load_c(export_c(m, law, out=tmp_path / "sil").folder)
    sil = simulate(m, x0, t_final, 1e-3, controller=c, method="rk4")
    ref = simulate(m, x0, t_final, 1e-3, controller=_Held.of(law), method="rk4")
    return sil, ref


def test_software_in_the_loop_matches_python_on_the_first_seconds(tmp_path):
    sil, ref = _software_in_the_loop(tmp_path, 2.0)
    assert sil.status == ref.status == "finished"
    np.testing.assert_allclose(np.asarray(sil.x), np.asarray(ref.x), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(sil.u), np.asarray(ref.u), rtol=0, atol=1e-9)
    assert np.max(np.abs(np.asarray(ref.u))) > 1.0


def test_sampled_pd_with_a_sample_of_delay_in_the_loop_matches_the_compiled_run(tmp_path):
    """Sampled (500 Hz, one sample late): the hold, the delay line and the reset live in the C state."""
    from appell.control.sampled import Sampled
    from appell.simulate import simulate

    m, x0, law = load_scenario("table3-set2").build()
    sampled = Sampled(law, 500.0, delay_samples=1).bind(m)
    done = export_c(m, sampled, out=tmp_path / "sampled")
    header = _check_files(done.folder)
    assert done.stateful and done.sample_rate_hz == 500.0
    assert "Sample rate: 500 Hz" in header and "delay 1 sample(s)" in header and "double g[" in header
    sil = simulate(m, x0, 3.0, 1e-3, controller=load_c(done.folder), method="rk4")
    compiled = simulate(m, x0, 3.0, 1e-3, controller=sampled, method="rk4")
    assert compiled.meta["backend"] == "compiled" and sil.status == compiled.status == "finished"
    np.testing.assert_allclose(np.asarray(sil.x), np.asarray(compiled.x), rtol=0, atol=1e-9)
    u = np.asarray(sil.u)
    assert np.all(u[:2] == 0.0) and np.any(u[2] != 0.0)  # nothing before the first command arrives


@pytest.mark.slow
def test_software_in_the_loop_runs_table3_set2_as_python(tmp_path):
    sil, ref = _software_in_the_loop(tmp_path, 20.0)
    assert sil.status == ref.status == "finished"
    np.testing.assert_allclose(np.asarray(sil.x), np.asarray(ref.x), rtol=0, atol=1e-9)


#: A kernel with memory in its array (as a sampled loop keeps one): a running sum of x[0], through a
#: helper that returns a tuple, a while loop, floor division, a negative index and an integer min.
_MEMORY_KERNEL = """
@njit(**_JIT)
def _acc(g, v):
    g[g.shape[0] - 1] += v
    return g[-1], v * 2.0


@njit(**_JIT)
def control(t, x, p, g, u):
    total, twice = _acc(g, x[0])
    k = 0
    while k < N_INPUTS:
        u[k] = total + twice * (k // 2) + min(k, 1) - g[0] * t
        k += 1
"""


class _Memory(Controller):
    def kernel(self):
        return ControllerKernel(_MEMORY_KERNEL, np.array([0.5, 0.0]), "memory")

    def reference(self, steps):
        from appell.control.limits import PyJit

        space = {"njit": PyJit(), "_JIT": {}, "N_INPUTS": 3}
        exec(_MEMORY_KERNEL, space)
        g = self.kernel().gains.copy()
        out = []
        for t, x in steps:
            u = np.zeros(3)
            space["control"](t, x, None, g, u)
            out.append(u)
        return np.array(out)


def test_a_law_with_memory_keeps_it_in_the_state_struct_and_starts_fresh_per_run(model, tmp_path):
    done = export_c(model, _Memory(), out=tmp_path / "mem")
    header = _check_files(done.folder)
    assert done.stateful and "double g[2];" in header
    c = load_c(done.folder)
    assert isinstance(c, CController) and c.hold_input
    X = _states(model, 20, seed=5)
    steps = [(0.01 * k, x) for k, x in enumerate(X)]
    ref = _Memory().reference(steps)
    for _ in range(2):  # each bind is a new run: appell_control_init resets the memory
        run = c.bind(model)
        got = np.array([run.law(t, x) for t, x in steps])
        np.testing.assert_allclose(got, ref, rtol=1e-14, atol=1e-14)
        # the saved inputs recomputed after a run: the command of that step, no second step
        assert np.array_equal(run.law(*steps[3]), ref[3])
    with pytest.raises(InvalidInputError, match=r"takes \(14,\)"):
        c.step(0.0, X[0][:3])


def test_a_kernel_outside_the_subset_is_refused_with_its_line(model, tmp_path):
    class Odd(Controller):
        def kernel(self):
            src = "@njit(**_JIT)\ndef control(t, x, p, g, u):\n    u[0] = np.dot(x, x)\n"
            return ControllerKernel(src, np.zeros(1), "odd")

    with pytest.raises(
        InvalidInputError, match=r"to C: the function dot: neither a kernel helper nor a math .*kernel line 3"
    ):
        export_c(model, Odd(), out=tmp_path / "odd")
    assert not (tmp_path / "odd").exists()


def test_the_library_is_cached_by_the_sources_hash(model, tmp_path):
    from appell.export import compile_library

    first = compile_library(export_c(model, PD(), out=tmp_path / "a").folder)
    again = compile_library(export_c(model, PD(), out=tmp_path / "b").folder)
    other = compile_library(export_c(model, PD(p_b=31.0), out=tmp_path / "c").folder)
    assert first == again and first != other
    assert first.is_file() and other.is_file()


@pytest.mark.parametrize(
    ("controller", "fragment"),
    [
        (lambda x: np.zeros(3), "a plain Python callable has no compiled form"),
        (PythonLaw(lambda x: np.zeros(3)), "has no compiled kernel"),
        (None, "there is no law to export"),
    ],
)
def test_unexportable_controllers_are_refused_in_one_line(controller, fragment, model, tmp_path):
    with pytest.raises(InvalidInputError, match=fragment) as info:
        export_c(model, controller, out=tmp_path / "x")
    assert "\n" not in str(info.value)
    assert not (tmp_path / "x").exists()


def test_an_output_folder_that_is_a_file_is_refused(model, tmp_path):
    target = tmp_path / "afile"
    target.write_text("keep me")
    with pytest.raises(InvalidInputError, match="exists and is not a folder"):
        export_c(model, PD(), out=target)
    assert target.read_text() == "keep me"


def test_an_estimator_that_is_not_an_ekf_is_refused(model, tmp_path):
    with pytest.raises(InvalidInputError, match="does not export to C; give appell"):
        export_c(model, PD(), estimator=object(), out=tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_a_read_only_cache_still_builds(model, tmp_path, monkeypatch):
    import os

    if os.geteuid() == 0:  # root writes through a read-only mode: stand in a file for the cache folder
        blocked = tmp_path / "cache-is-a-file"
        blocked.write_text("")
    else:
        blocked = tmp_path / "ro"
        blocked.mkdir(mode=0o500)
    monkeypatch.setenv("APPELL_CACHE_DIR", str(blocked))
    c = load_c(export_c(model, PD(), out=tmp_path / "pd").folder).bind(model)
    x = _states(model, 1, seed=9)[0]
    np.testing.assert_allclose(c.step(0.0, x), PD().bind(model)(x), rtol=1e-12, atol=1e-12)


def test_a_sampled_loop_with_an_estimator_not_an_ekf_is_refused_in_one_line(model, tmp_path):
    from appell.control.sampled import EstimatorKernel, Sampled

    class Estimator:
        def kernel(self, model, rate_hz):
            source = "@njit(**_JIT)\ndef estimate(t, k, x, p, g, o, u_prev, xs, lg):\n    for i in range(N_STATES):\n"
            return EstimatorKernel(source + "        xs[i] = x[i]\n", np.zeros(1), "copy")

    law = Sampled(PD(), 500.0, estimator=Estimator()).bind(model)
    with pytest.raises(InvalidInputError, match="its estimator Estimator does not export to C") as info:
        export_c(model, law, out=tmp_path / "x")
    assert "\n" not in str(info.value) and not (tmp_path / "x").exists()


def test_a_description_cannot_end_the_header_comment(model, tmp_path, monkeypatch):
    monkeypatch.setattr(PD, "describe", lambda self: "PD */ int broken; /* of one's own")
    done = export_c(model, PD(), out=tmp_path / "pd")
    _check_files(done.folder)  # compiles strictly: the comment still holds the description
    assert "PD * / int broken; / * of one's own" in (done.folder / HEADER).read_text()


def test_the_tracker_of_a_planned_maneuver_exports(model, tmp_path):
    """appell plan's replay law (time-varying LQR on the plan's grid, clipped) runs on the board too."""
    pytest.importorskip("casadi")
    from appell.optimal.plan import plan
    from appell.optimal.problem import Problem
    from appell.optimal.tracking import PlanTracker

    p = plan(
        model, Problem(t_final=2.0, start={"speed": 5.0}, end={"y_G": 0.5, "speed": 5.0}, limits={"torque_Nm": 5.0})
    )
    tracker = PlanTracker(model, p)
    done = export_c(model, tracker, out=tmp_path / "track")
    _check_files(done.folder)
    c = load_c(done.folder).bind(model)
    rng = np.random.default_rng(4)
    T = rng.uniform(0.0, 2.0, 300)
    X = p.x[rng.integers(0, len(p.x), 300)] + rng.normal(scale=0.01, size=(300, model.n_states))
    ref = np.array([tracker.law(t, x) for t, x in zip(T, X)])
    got = np.array([c.step(t, x) for t, x in zip(T, X)])
    assert np.any(np.abs(ref) == 5.0) and np.any(np.abs(ref) < 5.0)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


def test_an_nmpc_exports_its_interval_functions_not_a_controller_step(model, tmp_path):
    """Issue #26: "NMPC exports its generated interval functions"; its QP solve is not C (no step function)."""
    from appell.control.nmpc import NMPC
    from appell.export.nmpc import INTERVALS_SOURCE, ExportedIntervals

    done = export_c(model, NMPC(model, horizon_s=0.2, intervals=5, compile=False), out=tmp_path / "x")
    assert isinstance(done, ExportedIntervals)
    assert (tmp_path / "x" / INTERVALS_SOURCE).is_file() and not (tmp_path / "x" / SOURCE).exists()
