"""The C tier of the model modules (issue #27 item 1): the translation, its agreement, its fallbacks."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from numba import njit, types

from appell.models.registry import available_models, create_model
from appell.simulate.jit import ctier
from appell.simulate.jit.ctranslate import Untranslatable, translate_kernels
from appell.simulate.jit.module import model_module

needs_cc = pytest.mark.skipif(ctier.tier() == "numba", reason="no C compiler (or APPELL_C_TIER=0)")


def _load(c_source: str, tmp_path, name: str):
    """``c_source`` built into a library beside a stand-in module file and loaded into the process."""
    stem = tmp_path / f"unit_{name}_{abs(hash(c_source)) % 10**8}.py"
    stem.write_text("")
    assert ctier.load(str(stem), c_source)


_DIALECT = """
K = np.array([2, 0, 1], dtype=np.int64)
SCALE = 0.5


@njit(**_JIT)
def _pieces(x, p):
    M = zeros(() + (3, 3))
    F = zeros(() + (3,))
    for i in range(3):
        for j in range(3):
            M[i, j] = x[i] * (j + 1) + (1.0 if i == j else 0.0) * p[0]
        F[i] = sin(x[i]) * cos(x[K[i]]) - tanh(x[i]) ** 2 + arctan(x[i]) / 3
    return (M, F,)


@njit(**_JIT)
def _small(A):
    n = 3
    for k in range(n):
        if A[k, k] == 0.0:
            return True
    return False


@njit(**_JIT)
def rhs(x, u, p, out):
    n = 3
    M, F = _pieces(x, p)
    s = 0.0
    for i in range(n - 1, -1, -1):
        s += F[i] * M[i, n - 1 - i]
    for s in range(n):  # the name reused as a loop variable (an int here)
        out[s] = F[s] + u[0] * 7 + (s + 7) // 2 + (-7 - s) // 2 + 7 % 3 + (-7 - s) % 3 + 7 / 2
    piv = np.empty(n, dtype=np.int64)
    for i in range(n):
        piv[i] = K[i]
    out[3] = s * SCALE if not _small(M) else -1.0
    out[4] = max(x[0], x[1]) - min(x[0], 2.0) + abs(x[2]) + sqrt(abs(x[1])) + M[piv[0], piv[2]]
    out[5] = np.abs(x[0]) + pi + x[0] ** (-3 / 2) if x[0] > 0 else exp(x[1])
"""


def _python_reference(x, u, p):
    """The dialect source run as plain Python (NumPy arrays, the math functions): the C's reference."""
    namespace = {
        "np": np,
        "zeros": np.zeros,
        "njit": lambda **kw: lambda f: f,
        "_JIT": {},
        "pi": math.pi,
        **{f: getattr(math, f) for f in ("sin", "cos", "tanh", "sqrt", "exp")},
        "arctan": math.atan,
        "abs": abs,
    }
    exec(textwrap.dedent(_DIALECT), namespace)
    out = np.zeros(6)
    namespace["rhs"](x, u, p, out)
    return out


@needs_cc
@pytest.mark.parametrize("x0", [0.7, -0.4])
def test_the_dialect_in_c_agrees_with_python(tmp_path, x0):
    """Arrays of two dimensions, helpers returning arrays or a bool, Python's integer division, loops."""
    c = translate_kernels(_DIALECT, {"rhs": 4}, "appell_unit_dialect")
    _load(c, tmp_path, "dialect")
    fn = types.ExternalFunction("appell_unit_dialect_rhs", types.void(*[types.voidptr] * 4))

    @njit
    def call(x, u, p, out):
        fn(x.ctypes, u.ctypes, p.ctypes, out.ctypes)

    x, u, p = np.array([x0, 0.3, -1.2]), np.array([0.25]), np.array([2.0])
    out = np.zeros(6)
    call(x, u, p, out)
    ref = _python_reference(x, u, p)
    np.testing.assert_allclose(out, ref, rtol=1e-14, atol=1e-14)


@pytest.mark.parametrize(
    "body, why",
    [
        ("    y = x[1:3]\n    out[0] = y[0]\n", "slice"),
        ("    i = 0\n    while i < 3:\n        i += 1\n    out[0] = i\n", "While"),
        ("    n = int(p[0])\n    w = np.zeros(n)\n    out[0] = w[0]\n", "not a constant"),
        ("    out[0] = len(x)\n", "used as a number"),
        ("    out[0] = hex(3)\n", "call of hex"),
        ("    for i in range(3):\n        i = 2\n        out[i] = 1.0\n", "assigned in the loop"),
    ],
)
def test_what_leaves_the_dialect_is_refused(body, why):
    source = "def rhs(x, u, p, out):\n" + body
    with pytest.raises(Untranslatable, match=why):
        translate_kernels(source, {"rhs": 4}, "appell_unit_refused")


@needs_cc
@pytest.mark.parametrize("name", available_models())
def test_every_shipped_model_runs_on_the_c_tier_and_agrees_with_its_numba_kernels(name):
    model = create_model(name)
    mod = model_module(model)
    assert mod.C_TIER is True, f"{name}'s kernels are not on the C tier"
    assert mod.rhs.py_func.__name__ == "rhs_c"
    assert mod.RHS_ALLOCATION_FREE is True  # the C rhs creates no array
    rng = np.random.default_rng(7)
    n, m = model.n_states, model.n_inputs
    p = np.ascontiguousarray(model.p, dtype=float)
    worst = 0.0
    for _ in range(40):
        x, u = rng.normal(size=n) * 0.3, rng.normal(size=m)
        a, b = np.empty(n), np.empty(n)
        mod.rhs(x, u, p, a)
        mod.rhs_numba(x, u, p, b)
        assert np.isfinite(b).all()
        worst = max(worst, float(np.max(np.abs(a - b) / (1.0 + np.abs(b)))))
    assert worst < 1e-12, worst
    if mod.HAS_POWER:
        x = rng.normal(size=n) * 0.3
        a, b = np.zeros(3 * m + 8), np.zeros(3 * m + 8)
        mod.power_coeffs(x, p, a)
        mod.power_coeffs_numba(x, p, b)
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def _fresh(env_extra: dict[str, str], tmp_path, code: str) -> str:
    env = dict(os.environ, APPELL_CACHE_DIR=str(tmp_path / "cache"), **env_extra)
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout + done.stderr


_DISC_RUN = (
    "from appell.models.rolling_disc import RollingDisc\n"
    "from appell.simulate import simulate\n"
    "from appell.simulate.jit.module import model_module\n"
    "m = RollingDisc()\n"
    "sol = simulate(m, m.initial_state(), 0.5, 1e-3)\n"
    "print('C_TIER', model_module(m).C_TIER, 'status', sol.status, 'x_end', repr(float(sol.x[-1, 0])))\n"
)


@pytest.mark.slow
@needs_cc
def test_off_switch_and_a_broken_compiler_fall_back_to_numba(tmp_path):
    """``APPELL_C_TIER=0`` and a compiler that fails: the numba kernels, one warning, the same run."""
    on = _fresh({}, tmp_path / "on", _DISC_RUN)
    off = _fresh({"APPELL_C_TIER": "0"}, tmp_path / "off", _DISC_RUN)
    broken = _fresh({"CC": "/bin/false"}, tmp_path / "broken", _DISC_RUN)
    assert "C_TIER True" in on and "C_TIER False" in off and "C_TIER False" in broken
    assert "could not be built" in broken and "APPELL_C_TIER=0" in broken
    assert not list((tmp_path / "off" / "cache" / "jit").glob("*.so"))
    x_on, x_off = (float(s.split("x_end ")[1].split()[0]) for s in (on, off))
    assert abs(x_on - x_off) < 1e-12 and "status finished" in on.replace("'", "")


@needs_cc
def test_a_library_others_can_write_is_rebuilt_before_it_is_loaded(tmp_path):
    c = translate_kernels(_DIALECT, {"rhs": 4}, "appell_unit_trust")
    module_file = tmp_path / "unit_trust.py"
    module_file.write_text("")
    assert ctier.load(str(module_file), c)
    (library,) = tmp_path.glob("unit_trust.*.so")
    assert library.stat().st_mode & 0o777 == 0o700
    library.chmod(0o666)  # writable by others: never loaded as it is
    assert ctier.load(str(module_file), c)
    (rebuilt,) = tmp_path.glob("unit_trust.*.so")
    assert rebuilt == library and rebuilt.stat().st_mode & 0o777 == 0o700
