"""The kernel-to-C translation (appell.export._translate): every construct of the subset, C against Python."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from appell.control.limits import PyJit
from appell.errors import InvalidInputError
from appell.export import export_c, load_c
from appell.export._translate import translate
from appell.models.unicycle import Unicycle
from appell.simulate.controller import Controller, ControllerKernel

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

#: Every construct the translation knows, on values that take each branch (x within +-3).
_KERNEL = '''
HOLD_INPUT = True
_TK_TABLE = (3, -2, 7)
_TK_SCALE = 0.25
_TK_IDX = np.array([2, 0, 1], dtype=np.int64)


@njit(**_JIT)
def _tk_pair(a, n):
    """A tuple of a float and an int; an early return in a branch."""
    if n < 0:
        return -a, 0
    return a * _TK_SCALE, n // 3


@njit(**_JIT)
def _tk_count(v):
    """while with break and continue, integer floor division and modulo of negatives."""
    i = 0
    total = 0
    while True:
        i += 1
        if i % 2 == 0:
            continue
        total += (-7) // 2 + (-7) % 3 + i
        if i > 5:
            break
    return total + int(v)


@njit(**_JIT)
def control(t, x, p, g, u):
    """One law using all of it."""
    a, n = _tk_pair(x[0], int(x[1] * 2.0))
    k = _tk_count(x[2])
    s = 0.0
    for j in range(N_INPUTS - 1, -1, -1):
        s += g[j] * x[j + 3]
    for j in range(0, N_STATES, 5):
        s -= 0.01 * x[j] ** 2
    q = 7 / 2 + 2**3 + abs(-4) + abs(x[4])
    w = min(x[5], 0.5) + max(int(x[6]), -1) + np.sign(x[7]) + np.floor(x[8]) % 2.0
    lo = -1.0 < x[9] <= 1.0
    flag = (x[10] > 0.0) & (x[11] < 0.0) | (not lo)
    if x[12] > 1.0:
        c = np.arctan2(x[12], x[13]) + np.pi
    elif x[12] < -1.0:
        c = np.sqrt(abs(x[12])) * np.exp(-1.0) + np.hypot(x[12], 1.0) ** 0.5
    else:
        c = np.tanh(x[12]) if flag else np.cos(x[13]) ** 2
    u[0] = a + n + k + s
    u[1] = q + w + c + _TK_TABLE[int(abs(x[0])) % 3] + g[-1]
    u[2] = (1.0 if lo and flag else -1.0) * t + float(k) / 3 + x[_TK_IDX[int(abs(x[1])) % 3]]
'''


class _Everything(Controller):
    def kernel(self) -> ControllerKernel:
        return ControllerKernel(_KERNEL, np.array([0.5, -1.5, 2.0, 4.0]), "everything")

    def reference(self, t: float, x: np.ndarray) -> np.ndarray:
        space = {"njit": PyJit(), "_JIT": {}, "N_INPUTS": 3, "N_STATES": 14, "np": np}
        exec(_KERNEL, space)
        u = np.zeros(3)
        space["control"](t, x, None, self.kernel().gains, u)
        return u


def test_every_construct_of_the_subset_computes_what_python_does(tmp_path):
    model = Unicycle()
    law = _Everything()
    done = export_c(model, law, out=tmp_path / "all")
    assert not done.stateful
    strict = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", "appell_controller.c"]
    done_cc = subprocess.run(strict, cwd=done.folder, capture_output=True, text=True)
    assert done_cc.returncode == 0, done_cc.stderr
    c = load_c(done.folder).bind(model)
    rng = np.random.default_rng(11)
    X = rng.uniform(-3.0, 3.0, size=(500, 14))
    T = rng.uniform(0.0, 2.0, 500)
    ref = np.array([law.reference(t, x) for t, x in zip(T, X)])
    got = np.array([c.step(t, x) for t, x in zip(T, X)])
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
    assert len({round(v, 9) for v in ref[:, 1]}) > 100  # the branches give many different values


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ("    u[0] = x.sum()\n", "a call of a method"),
        ("    for v in x:\n        u[0] = v\n", "a for loop that is not over range"),
        ("    u[0] = [v for v in x][0]\n", "the expression ListComp"),
        ("    y = x\n    y = 1.0\n    u[0] = y\n", "holds values of different kinds"),
        ("    x = 1.0\n", "the array argument x is reassigned"),
        ("    u[0] = helper(x)\n", "neither a kernel helper nor a math function"),
        ("    for i in range(0.5):\n        u[0] = 1.0\n", "range(...) of a float"),
        ("    u[0] = x[0.5]\n", "an index that is not an integer"),
        ("    u[0] = z\n", "the name z is used before it is assigned"),
        ("    with open('f') as f:\n        pass\n", "the statement With"),
    ],
)
def test_what_is_outside_the_subset_is_refused_with_its_line(body, fragment):
    source = "@njit(**_JIT)\ndef control(t, x, p, g, u):\n" + body
    with pytest.raises(InvalidInputError, match="cannot export this controller to C") as info:
        translate(source, {"N_STATES": 14, "N_INPUTS": 3})
    assert fragment in str(info.value) and "kernel line" in str(info.value)


def test_a_kernel_without_control_is_refused():
    with pytest.raises(InvalidInputError, match=r"defines no control\(t, x, p, g, u\)"):
        translate("@njit(**_JIT)\ndef law(t, x, p, g, u):\n    u[0] = 1.0\n", {})


#: Local arrays of constant size: a workspace a helper fills, a result returned as a whole array.
_ARRAYS = """
_TA_N = 4


@njit(**_JIT)
def _ta_fill(w, v):
    for i in range(w.shape[0]):
        w[i] = v * (i + 1)


@njit(**_JIT)
def _ta_law(t, x):
    out = np.zeros(3)
    w = np.empty(_TA_N + 1)
    _ta_fill(w, x[0])
    for i in range(3):
        out[i] = w[i + 1] + x[i + 1] * t
    ones = np.ones(2)
    out[2] += ones[0] + ones[1] + len(w)
    return out


@njit(**_JIT)
def control(t, x, p, g, u):
    r = _ta_law(t, x)
    for i in range(N_INPUTS):
        u[i] = r[i] * g[0]
"""


def test_local_arrays_of_constant_size_are_c_arrays(tmp_path):
    class Arrays(Controller):
        def kernel(self) -> ControllerKernel:
            return ControllerKernel(_ARRAYS, np.array([2.0]), "arrays")

    model = Unicycle()
    done = export_c(model, Arrays(), out=tmp_path / "arrays")
    source = (done.folder / "appell_controller.c").read_text()
    assert "double w[5] = {0};" in source and "double out[3] = {0};" in source
    strict = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", "appell_controller.c"]
    done_cc = subprocess.run(strict, cwd=done.folder, capture_output=True, text=True)
    assert done_cc.returncode == 0, done_cc.stderr
    c = load_c(done.folder).bind(model)
    space = {"njit": PyJit(), "_JIT": {}, "N_INPUTS": 3, "np": np}
    exec(_ARRAYS, space)
    rng = np.random.default_rng(2)
    for t, x in zip(rng.uniform(0, 1, 50), rng.normal(size=(50, 14))):
        ref = np.zeros(3)
        space["control"](t, x, None, np.array([2.0]), ref)
        np.testing.assert_allclose(c.step(t, x), ref, rtol=1e-14, atol=1e-14)


def test_a_local_array_of_a_run_time_size_is_refused():
    source = "@njit(**_JIT)\ndef control(t, x, p, g, u):\n    w = np.zeros(int(g[0]))\n    u[0] = w[0]\n"
    with pytest.raises(InvalidInputError, match="of a size that is not a constant"):
        translate(source, {"N_INPUTS": 3})


def test_loops_keep_python_semantics_where_c_would_differ(tmp_path):
    """The name keeps its last value after the loop; a body that assigns it or the bound does not
    change the iteration (the bounds are evaluated once)."""
    source = """
@njit(**_JIT)
def control(t, x, p, g, u):
    n = 4
    s = 0.0
    for i in range(n):
        s += x[i]
        n = 1
        i = 10
    last = -1
    for j in range(3):
        last = j
    u[0] = s + i
    u[1] = j + last
    for k in range(0):
        s = 100.0
    u[2] = s
"""

    class Loops(Controller):
        def kernel(self) -> ControllerKernel:
            return ControllerKernel(source, np.zeros(1), "loops")

    model = Unicycle()
    done = export_c(model, Loops(), out=tmp_path / "loops")
    c = load_c(done.folder).bind(model)
    space = {"njit": PyJit(), "_JIT": {}}
    exec(source, space)
    x = np.arange(14.0) * 0.5
    ref = np.zeros(3)
    space["control"](0.0, x, None, np.zeros(1), ref)
    assert ref.tolist() == [13.0, 4.0, 3.0]
    np.testing.assert_array_equal(c.step(0.0, x), ref)
