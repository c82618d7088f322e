"""Issue 27, item 1: a single run's loop in C (``appell.simulate.jit.crun``) against its numba kernel.

The run module's ``solver_core`` (the solver, the law, the saving, the metrics, the fall
event) translated to C and built by the system compiler must do what the numba kernel of
the same source does: the same samples, statuses and statistics, the states to rounding
(the two compilers contract multiply-adds differently). Checked on the unicycle (RK4 with PD,
metrics, a fall), the Whipple bicycle (DOP853 on a save grid, dense output) and the Magic
Formula tyre model, the sampled law, the motors, the path follower and the estimator (its
random numbers numba's stream); a loop that leaves the dialect keeps numba.
"""

from __future__ import annotations

import math
import tempfile
import textwrap
from pathlib import Path

import numpy as np
import pytest

import appell.simulate.runner as runner
from appell.control import PD, Sampled
from appell.models.registry import create_model
from appell.simulate import simulate
from appell.simulate.jit import crun, ctier
from appell.simulate.jit.cdialect import ArrayKind, D, I, Untranslatable, _Unit
from appell.simulate.jit.ctranslate import _Function

needs_cc = pytest.mark.skipif(ctier.tier() == "numba", reason="no C compiler (or APPELL_C_TIER=0)")
DEG = math.pi / 180


def _both(monkeypatch, run):
    """``run()`` with the C loop and with the numba kernel; whether the C loop served the first."""
    used = []
    original = runner._c_solver

    def spy(*args):
        core = original(*args)
        used.append(core is not None)
        return core

    monkeypatch.setattr(runner, "_c_solver", spy)
    in_c = run()
    monkeypatch.setattr(runner, "_c_solver", lambda *args: None)
    in_numba = run()
    return in_c, in_numba, used == [True]


def _same(a, b, x_tol=1e-11):
    assert a.status == b.status
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_allclose(a.x, b.x, rtol=x_tol, atol=x_tol)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-10, atol=1e-10)
    for key in ("n_steps", "n_fev", "n_rejected"):
        assert a.meta.get(key) == b.meta.get(key), key


@needs_cc
@pytest.mark.parametrize("fall", [None, 30.0 * DEG])
def test_the_unicycle_rk4_loop_in_c_is_the_numba_loop(monkeypatch, fall):
    model = create_model("unicycle")
    x0 = model.initial_state(5.0, 8 * DEG, 8 * DEG, 8 * DEG)
    gains = (15.0, 15.0, 30.0, 15.0, 15.0, 15.0) if fall is None else (0.0,) * 6  # uncontrolled: it falls

    def run():
        return simulate(model, x0, 3.0, 1e-3, PD(*gains), method="rk4", fall_angle=fall, save_every=3)

    c, nb, used = _both(monkeypatch, run)
    assert used
    _same(c, nb)
    assert c.status == ("fell" if fall else "finished")


@needs_cc
def test_the_bicycle_dop853_loop_in_c_is_the_numba_loop(monkeypatch):
    model = create_model("whipple")
    x0 = np.zeros(model.n_states)
    x0[model.state_names.index("phi")] = 0.05
    speed = [i for i, s in enumerate(model.state_names) if s.endswith("_dot") and "R" in s]
    x0[speed[0]] = -4.6 / 0.3  # the rear wheel's rate at about 4.6 m/s

    def run():
        return simulate(model, x0, 3.0, 1e-2, method="dop853", rtol=1e-9, atol=1e-11)

    c, nb, used = _both(monkeypatch, run)
    assert used
    _same(c, nb, x_tol=1e-10)
    assert c.meta["n_rejected"] is not None and len(c.t) == 301  # the grid, from the dense output


@needs_cc
def test_the_tyre_model_loop_in_c_is_the_numba_loop(monkeypatch):
    model = create_model("tyre_unicycle_mf")
    x0 = model.initial_state(5.0, 4 * DEG, 4 * DEG, 4 * DEG)

    def run():
        return simulate(model, x0, 0.5, 1e-3, model.default_controller(), method="rk4")

    c, nb, used = _both(monkeypatch, run)
    assert used
    _same(c, nb)


@needs_cc
def test_a_model_without_inputs_runs_its_loop_in_c(monkeypatch):
    """The rolling disc has no input power function: the loop binds its own (no coefficients)."""
    model = create_model("rolling_disc")
    assert model.n_inputs == 0
    x0 = np.array(model.operating_point(speed=2.0), dtype=float)
    lean = model.state_names.index("theta")
    x0[lean] += 0.05  # off the steady rolling: its lean oscillates

    def run():
        return simulate(model, x0, 2.0, 1e-3, method="rk4")

    c, nb, used = _both(monkeypatch, run)
    assert used
    _same(c, nb)
    assert np.ptp(c.x[:, lean]) > 0.01  # a run that moved (a test that cannot fail otherwise)


@needs_cc
@pytest.mark.parametrize("delay", [0, 1])
def test_the_sampled_loop_in_c_is_the_numba_loop(monkeypatch, delay):
    """The zero-order hold and the delay line (``Sampled``, issue #24) in C: the same samples and inputs."""
    model = create_model("unicycle")
    x0 = model.initial_state(5.0, 8 * DEG, 8 * DEG, 8 * DEG)

    def run():
        return simulate(model, x0, 3.0, 1e-3, Sampled(PD(), 250.0, delay), method="rk4")

    c, nb, used = _both(monkeypatch, run)
    assert used
    _same(c, nb)
    held = c.u[1:8, 0]  # at 250 Hz and dt = 1e-3 the input holds for four steps
    assert np.ptp(held[:3]) == 0.0 and held[3] != held[2]


@needs_cc
def test_the_motor_loop_in_c_is_the_numba_loop(monkeypatch):
    """``Actuated`` (the DC motors' current and voltage limits at the shaft speed) in C: the same run."""
    from appell.scenario import shipped_scenarios
    from appell.scenario.files import load_scenario

    sc = load_scenario(shipped_scenarios()["table3-set2-small-motor"])
    model, x0, ctrl = sc.build()

    def run():
        return simulate(model, x0, 10.0, 1e-3, ctrl, method="rk4", fall_angle=sc.fall_angle())

    c, nb, used = _both(monkeypatch, run)
    assert used
    _same(c, nb)
    assert c.status == "fell"  # the undersized flywheel motor: the run the scenario shows


@needs_cc
@pytest.mark.parametrize("name", ["lane-change", "tyre-lane-change"])
def test_the_path_follower_loop_in_c_is_the_numba_loop(monkeypatch, name):
    """The path follower (projection, schedule, limits; issue #27 item 4) in C: the same lane change."""
    from appell.scenario import shipped_scenarios
    from appell.scenario.files import load_scenario

    model, x0, ctrl = load_scenario(shipped_scenarios()[name]).build()
    c, nb, used = _both(monkeypatch, lambda: simulate(model, x0, 6.0, 1e-3, ctrl, method="rk4"))
    assert used
    _same(c, nb)
    assert c.status == "finished"


@needs_cc
def test_the_estimator_loop_in_c_is_the_numba_loop(monkeypatch):
    """The EKF (issue #24) in C: the same draws, readings and estimates, the same run to rounding.

    The quantized encoders make the closed loop carry a difference of rounding into whole
    counts later in a run (a 20 s run of table3-set2-ekf: the lean within 1e-4 rad of the
    numba run's, the balancing flywheel's angle within radians); over its first half
    second the two agree to rounding.
    """
    from appell.scenario import shipped_scenarios
    from appell.scenario.files import load_scenario

    model, x0, ctrl = load_scenario(shipped_scenarios()["table3-set2-ekf"]).build()
    c, nb, used = _both(monkeypatch, lambda: simulate(model, x0, 0.4, 1e-3, ctrl, method="rk4"))
    assert used
    _same(c, nb)
    assert c.status == "finished" and np.ptp(c.u[:, 1]) > 0.0


@needs_cc
@pytest.mark.parametrize("seed", [7, 12345, 2**32 + 5])
def test_the_c_random_stream_is_numbas(seed):
    """``np.random.seed`` and ``standard_normal()`` in C draw numba's stream bit for bit (the EKF's noise)."""
    import ctypes

    from numba import njit

    from appell.simulate.jit.cdialect import RNG_HELPERS

    @njit
    def draws(seed, n):
        np.random.seed(seed)  # noqa: NPY002 - numba's legacy stream is what the C draws
        out = np.empty(n)
        for i in range(n):
            out[i] = np.random.standard_normal()  # noqa: NPY002
        return out

    c = "#include <math.h>\n#include <stdint.h>\n" + RNG_HELPERS
    c += "void draws(int64_t s, int64_t n, double *out)\n{\n    appell_rng_seed((uint32_t)s);\n"
    c += "    for (int64_t i = 0; i < n; i++) out[i] = appell_rng_normal();\n}\n"
    c += "double unseeded(void)\n{\n    return appell_rng_normal();\n}\n"
    with tempfile.TemporaryDirectory() as tmp:
        stem = Path(tmp) / "rng.py"
        stem.write_text("")
        lib = ctypes.CDLL(str(ctier.build(str(stem), c, ctier._compiler())))
    lib.unseeded.restype = ctypes.c_double
    # a draw before any seed (in this library, on this thread) does not hang: the reference seed
    assert lib.unseeded() == draws(5489, 1)[0]
    lib.draws.argtypes = [ctypes.c_int64, ctypes.c_int64, ctypes.c_void_p]
    n = 1500  # past a reshuffle of the twister's 624 words
    got = np.empty(n)
    lib.draws(seed, n, got.ctypes.data)
    np.testing.assert_array_equal(got, draws(seed % 2**32, n))


@needs_cc
def test_a_loop_outside_the_dialect_keeps_its_numba_kernel(monkeypatch):
    """A source the translation refuses runs on its numba kernel, and the refusal is remembered."""
    model = create_model("unicycle")
    x0 = model.initial_state(5.0, 4 * DEG, 4 * DEG, 4 * DEG)
    monkeypatch.setattr(crun, "_solvers", {})
    monkeypatch.setattr(crun, "_translator", lambda: f"a refusing translator {id(monkeypatch)}")

    def refuse(*args):
        raise Untranslatable("a construct the dialect leaves out")

    monkeypatch.setattr(crun, "translate_run", refuse)

    def run():
        return simulate(model, x0, 0.2, 1e-3, PD(), method="rk4")

    _, _, used = _both(monkeypatch, run)
    assert not used
    # the refusal is remembered beside the module: the next process does not translate it again
    monkeypatch.setattr(crun, "_solvers", {})
    monkeypatch.setattr(crun, "translate_run", lambda *args: pytest.fail("translated again"))
    _, _, used = _both(monkeypatch, run)
    assert not used


def test_the_entry_refuses_arrays_it_cannot_pass():
    kinds = crun.entry_kinds(2, 1)
    good = [np.zeros(2), np.zeros(3), np.zeros(4), 1.0, 1e-3, np.zeros(1), 1, np.zeros(3)]
    good += [np.zeros(1, dtype=np.int64), 0.5, True, np.zeros(5), np.zeros((5, 2)), np.zeros((5, 1))]
    good += [np.zeros(2), np.zeros(1), np.zeros(2), np.zeros(5, dtype=np.int64), np.zeros(4), np.zeros(3), False]
    assert crun.accepts(kinds, tuple(good))
    for k, bad in [(0, np.zeros(3)), (12, np.zeros((5, 3))), (17, np.zeros(5)), (2, np.zeros((4, 2))[:, 0])]:
        args = list(good)
        args[k] = bad
        assert not crun.accepts(kinds, tuple(args)), k


_RUN_DIALECT = """
TAB = np.array([1.0, -2.0, 0.5, -0.25]).reshape((2, 2))
FLAG = False
IDX = (2, 0, 1)
LAST = 2 * 1 + 0  # folded: an integer expression of constants


def _three(t):
    return (t, 2.0 * t, -t)


def _total(a):
    s = 0.0
    for k in range(a.shape[0]):
        s += a[np.uint64(k)]
    return s


def _pair(a, n):
    s = 0.0
    k = 0
    while k < n:
        if a[k] < 0.0:
            k += 1
            continue
        s += a[k]
        if s > 10.0:
            break
        k += 1
    return s, k


def _put(row, j, v):
    stream_store(row, j, v)


def solver_core(x0, p, X, t, nsteps, out):
    y = x0.copy()
    tot, last = _pair(p, p.shape[0])
    for j in range(X.shape[0]):
        for i in range(3):
            _put(X[j], i, y[i] * TAB[i % 2, j % 2] + tot)
    m = min(tot, 3.0, t * 2)
    if not FLAG:
        out[0] = m + np.nextafter(1.0, np.inf) - 1.0
    out[1] = last
    w = _three(t)
    both = 0
    for k in range(3):
        both += ((w[k] > 0.0) & (y[IDX[k]] < 0.0)) | (w[k] < -1.0)
    out[2] = both + w[IDX[LAST - 2]] + np.round(2.5) + 10.0 * np.round(t * 5.0)  # half to even: 2, 4
    out[3] = _total(p[:nsteps - 5]) + 10.0 * _total(p[:nsteps])  # numba's slice: clipped to the array
    tail = p[-2:]  # from the end, as Python counts
    out[3] += 100.0 * _total(tail) + 1000.0 * _total(p[3 - nsteps : -1]) + 1e4 * tail.shape[0]
    return X.shape[0] + nsteps
"""


def _python_run(x0, p, X, t, nsteps, out):
    namespace = {"np": np, "stream_store": lambda a, j, v: a.__setitem__(j, v)}
    exec(textwrap.dedent(_RUN_DIALECT), namespace)
    return namespace["solver_core"](x0, p, X, t, nsteps, out)


@needs_cc
def test_the_run_dialect_in_c_agrees_with_python(tmp_path):
    """while / continue / break, tuples of scalars (unpacked, or indexed as ``w[k]``), rows of 2-D arrays,
    run-time sizes, reshaped constants, tuple constants, folded integer constants, ``np.uint64``
    indices, ``&`` and ``|`` of truth values, prefix slices ``a[:n]`` passed to a helper, ``np.round``."""
    import ctypes

    kinds = [ArrayKind(D, (3,)), ArrayKind(D, (None,)), ArrayKind(D, (None, 3)), D, I, ArrayKind(D, (None,))]
    unit = _Unit(_RUN_DIALECT, _Function, constants={}, externals={})
    sig = unit.signature("solver_core", kinds)
    assert sig.returns == I
    body = "\n\n".join(["#include <math.h>\n#include <stdint.h>", *unit.used_constants.values()])
    from appell.simulate.jit.cdialect import _HELPERS, SLICE_HELPERS, STREAM_HELPERS

    c = "\n\n".join([body, _HELPERS, STREAM_HELPERS, SLICE_HELPERS, *unit.texts])
    c += (
        "\nint64_t entry(double *x0, double *p, int64_t p_s0, double *X, int64_t X_s0, double t, int64_t n,"
        " double *out, int64_t out_s0)\n{ return k_solver_core(x0, p, p_s0, X, X_s0, t, n, out, out_s0); }\n"
    )
    stem = tmp_path / "unit_run_dialect.py"
    stem.write_text("")
    lib = ctypes.CDLL(str(ctier.build(str(stem), c, ctier._compiler())))
    entry = lib.entry
    entry.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64]
    entry.argtypes += [ctypes.c_double, ctypes.c_int64, ctypes.c_void_p, ctypes.c_int64]
    entry.restype = ctypes.c_int64
    for p in (np.array([1.0, -1.0, 4.0, 8.0, 2.0]), np.array([-1.0, -2.0])):
        x0, X, out = np.array([0.3, -0.7, 1.1]), np.zeros((4, 3)), np.zeros(4)
        Xr, outr = X.copy(), out.copy()
        got = entry(x0.ctypes.data, p.ctypes.data, len(p), X.ctypes.data, 4, 0.9, 7, out.ctypes.data, 4)
        want = _python_run(x0, p, Xr, 0.9, 7, outr)
        assert got == want
        np.testing.assert_array_equal(X, Xr)
        np.testing.assert_array_equal(out, outr)


@pytest.mark.parametrize(
    "body, why",
    [
        ("    i = 0\n    while i < 3:\n        i += 1\n    else:\n        i = 0\n    return i\n", "While"),
        ("    r = x0\n    return 0\n", "alias"),
        ("    y = p.copy()\n    return 0\n", "copy of p"),
        ("    v = X[0]\n    _f(v)\n    return 0\n\n\ndef _f(a):\n    a[0] = 1.0\n", "row v"),
        # C evaluates a call's arguments and an operator's operands in no fixed order
        ("    s = np.random.standard_normal() - np.random.standard_normal()\n    return 0\n", "random draw"),
        ("    s = max(np.random.standard_normal(), 0.0)\n    return 0\n", "random draw"),
        ("    random.seed(7)\n    return 0\n", "statement"),  # the standard library's, not numba's NumPy stream
        ("    w = p[_g(p):]\n    return 0\n\n\ndef _g(a):\n    a[0] = 1.0\n    return 1\n", "side effect"),
    ],
)
def test_what_leaves_the_run_dialect_is_refused(body, why):
    source = "def solver_core(x0, p, X):\n" + body
    kinds = [ArrayKind(D, (3,)), ArrayKind(D, (None,)), ArrayKind(D, (None, 3))]
    with pytest.raises(Untranslatable, match=why):
        _Unit(source, _Function, constants={}, externals={}).signature("solver_core", kinds)


@needs_cc
def test_a_built_loop_is_found_again_without_translating(monkeypatch):
    """The library is named by the run module's source and the translator: a warm run translates nothing."""
    model = create_model("unicycle")
    x0 = model.initial_state(5.0, 4 * DEG, 4 * DEG, 4 * DEG)
    first = simulate(model, x0, 0.2, 1e-3, PD(), method="rk4")
    monkeypatch.setattr(crun, "_solvers", {})  # a new process, as far as the loop is concerned

    def refuse(*args):
        raise AssertionError("translated again")

    monkeypatch.setattr(crun, "translate_run", refuse)
    again = simulate(model, x0, 0.2, 1e-3, PD(), method="rk4")
    assert any(fn is not None for fn in crun._solvers.values())
    np.testing.assert_array_equal(first.x, again.x)
