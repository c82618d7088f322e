"""The one pivoting solve of the compiled kernels (issue #23, item 4).

Three hand-written pivoting eliminations (the dense rhs, the implicit kernel, the Radau
kernel) became the one LU of :mod:`appell.mechanics.linsolve`; the kernels paste it in.
The factors are checked against ``P A = L U`` and NumPy's solve on real and complex
systems, the pivots against the partial-pivoting rule, and the singular case is reported
rather than divided by zero (which numba refuses for complex numbers).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from appell.mechanics.linsolve import LU_SOURCE, lu_source

_SRC = Path(__file__).resolve().parents[2] / "src" / "appell"


# The eliminations the one LU replaced, as they were written (issue #23): the dense rhs's
# (appell/codegen/emit.py, the right-hand side carried along) and the Radau kernel's
# factor-and-solve (appell/simulate/solvers/radau.py).
_LEGACY = """
@njit(**_JIT)
def legacy_dense(A, b, out):
    n = A.shape[0]
    for k in range(n):
        piv = k
        best = abs(A[k, k])
        for i in range(k + 1, n):
            v = abs(A[i, k])
            if v > best:
                best = v
                piv = i
        if piv != k:
            for j in range(k, n):
                tmp = A[k, j]
                A[k, j] = A[piv, j]
                A[piv, j] = tmp
            tmp = b[k]
            b[k] = b[piv]
            b[piv] = tmp
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            fac = A[i, k] * inv
            if fac != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= fac * A[k, j]
                b[i] -= fac * b[k]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= A[i, j] * out[j]
        out[i] = s / A[i, i]


@njit(**_JIT)
def _rad_lu(A, piv):
    n = A.shape[0]
    for k in range(n):
        q = k
        best = np.abs(A[k, k])  # the module's abs is math.fabs (real only)
        for i in range(k + 1, n):
            v = np.abs(A[i, k])
            if v > best:
                best = v
                q = i
        piv[k] = q
        if best == 0.0:
            return False
        if q != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[q, j]
                A[q, j] = tmp
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            fac = A[i, k] * inv
            A[i, k] = fac
            if fac != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= fac * A[k, j]
    return True


@njit(**_JIT)
def _rad_solve(LU, piv, b):
    n = LU.shape[0]
    for k in range(n):
        q = piv[k]
        if q != k:
            tmp = b[k]
            b[k] = b[q]
            b[q] = tmp
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= LU[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * b[j]
        b[i] = s / LU[i, i]
"""


@pytest.fixture(scope="module")
def lu():
    pytest.importorskip("numba")
    from numba import njit

    from appell.simulate.jit.module import JIT_OPTIONS

    # the kernels' options (FMA contraction included), without the on-disk cache
    options = {**JIT_OPTIONS, "cache": False}
    namespace = {"np": np, "njit": njit, "_JIT": options, "abs": math.fabs}  # a module's abs
    exec(compile(LU_SOURCE + lu_source(5) + _LEGACY, "<lu>", "exec"), namespace)
    return namespace


def _plu(LU: np.ndarray, piv: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(piv)
    PA = A.copy()
    for k, q in enumerate(piv):
        PA[[k, q]] = PA[[q, k]]
    L = np.tril(LU, -1) + np.eye(n)
    return PA, L, np.triu(LU)


@pytest.mark.parametrize("dtype", [float, complex])
def test_factors_and_solve(lu, dtype):
    rng = np.random.default_rng(23)
    for n in (1, 2, 5, 16):
        A = rng.normal(size=(n, n)).astype(dtype)
        b = rng.normal(size=n).astype(dtype)
        if dtype is complex:
            A += 1j * rng.normal(size=(n, n))
            b += 1j * rng.normal(size=n)
        LU = A.copy()
        piv = np.zeros(n, dtype=np.int64)
        lu["_lu_factor"](LU, piv)
        PA, L, U = _plu(LU, piv, A)
        np.testing.assert_allclose(L @ U, PA, rtol=0, atol=1e-13 * np.abs(A).max())
        assert np.all(np.abs(L) <= 1.0 + 1e-15)  # partial pivoting: multipliers of modulus <= 1
        assert not lu["_lu_singular"](LU)
        x = b.copy()
        lu["_lu_solve"](LU, piv, x)
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(A @ x, b, rtol=0, atol=1e-12 * (1 + np.abs(b).max()))


def test_pivot_is_the_largest_entry_below_the_diagonal(lu):
    A = np.array([[1.0, 2.0, 0.0], [-4.0, 1.0, 1.0], [3.0, 0.0, 5.0]])
    LU = A.copy()
    piv = np.zeros(3, dtype=np.int64)
    lu["_lu_factor"](LU, piv)
    assert piv[0] == 1  # |-4| is the largest of the first column
    assert LU[0, 0] == -4.0 and LU[1, 0] == -0.25 and LU[2, 0] == -0.75


@pytest.mark.parametrize("dtype", [float, complex])
def test_singular_is_reported_not_divided_by(lu, dtype):
    A = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]], dtype=dtype)
    A[:, 1] = 0.0  # a zero column: no pivot at step 1
    LU = A.copy()
    piv = np.zeros(3, dtype=np.int64)
    lu["_lu_factor"](LU, piv)  # complex 1/0 would raise ZeroDivisionError in numba
    assert lu["_lu_singular"](LU)


def test_one_pivoting_elimination_in_the_sources():
    """The pivot search of a partial-pivoting elimination is written once, in linsolve."""
    search = re.compile(r"abs\(\w+\[i, k\]\)")
    found = sorted(str(p.relative_to(_SRC)) for p in _SRC.rglob("*.py") if search.search(p.read_text()))
    assert found == ["mechanics/linsolve.py"]


def test_the_kernels_paste_the_one_solve():
    from appell.codegen.emit import emit_rhs_dense
    from appell.simulate.solvers.radau import Radau

    core = "def core_scalar(x, u, p):\n    return (M, F, qd,)\n"
    dense = emit_rhs_dense(core, 2, 1)
    assert lu_source(2) in dense and "_lu_factor_2(M, piv)" in dense
    assert LU_SOURCE in Radau().kernel()
    runtime = (_SRC / "mechanics" / "_implicit_runtime.py").read_text()
    assert "lu_source(n)" in runtime and "_lu_factor_{ns}(M, piv)" in runtime


def test_one_size_is_the_same_solve(lu):
    """lu_source(n): constant loop bounds, the same operations as the generic source, bit for bit."""
    rng = np.random.default_rng(6)
    for A, b in _systems(rng, float, 400):
        if len(b) != 5:
            continue
        LU0, p0, x0 = A.copy(), np.zeros(5, dtype=np.int64), b.copy()
        lu["_lu_factor"](LU0, p0)
        lu["_lu_solve"](LU0, p0, x0)
        LU1, p1, x1 = A.copy(), np.zeros(5, dtype=np.int64), b.copy()
        lu["_lu_factor_5"](LU1, p1)
        lu["_lu_solve_5"](LU1, p1, x1)
        assert LU0.tobytes() == LU1.tobytes() and x0.tobytes() == x1.tobytes()
    with pytest.raises(ValueError, match="positive integer"):
        lu_source(0)


def _systems(rng: np.random.Generator, dtype: type, count: int):
    for _ in range(count):
        n = int(rng.integers(1, 17))
        A = rng.normal(size=(n, n))
        A[rng.random((n, n)) < 0.3] = 0.0  # structural zeros (the skipped multipliers)
        A[np.arange(n), np.arange(n)] += 0.1 * rng.normal(size=n)
        b = rng.normal(size=n)
        if dtype is complex:
            A = A + 1j * rng.normal(size=(n, n)) * (A != 0)
            b = b + 1j * rng.normal(size=n)
        yield A, b


def test_bit_for_bit_the_dense_elimination_it_replaced(lu):
    """The dense rhs and the implicit kernel carried b along the elimination: the same bits."""
    rng = np.random.default_rng(4)
    for A, b in _systems(rng, float, 300):
        n = len(b)
        old = np.empty(n)
        lu["legacy_dense"](A.copy(), b.copy(), old)
        LU, piv, new = A.copy(), np.zeros(n, dtype=np.int64), b.copy()
        lu["_lu_factor"](LU, piv)
        lu["_lu_solve"](LU, piv, new)
        assert old.tobytes() == new.tobytes()


@pytest.mark.parametrize("dtype", [float, complex])
def test_bit_for_bit_the_radau_factors_it_replaced(lu, dtype):
    """Radau's own LU (real and complex systems): the same factors, pivots and solution bits."""
    rng = np.random.default_rng(5)
    for A, b in _systems(rng, dtype, 300):
        n = len(b)
        LU0, p0, x0 = A.copy(), np.zeros(n, dtype=np.int64), b.copy()
        assert lu["_rad_lu"](LU0, p0)
        lu["_rad_solve"](LU0, p0, x0)
        LU1, p1, x1 = A.copy(), np.zeros(n, dtype=np.int64), b.copy()
        lu["_lu_factor"](LU1, p1)
        assert not lu["_lu_singular"](LU1)
        lu["_lu_solve"](LU1, p1, x1)
        assert LU0.tobytes() == LU1.tobytes() and p0.tobytes() == p1.tobytes()
        # the forward substitution skips zero multipliers now (0.0 * x is not subtracted):
        # the same bits here; only a non-finite b, or the sign of an exact zero, could tell
        assert x0.tobytes() == x1.tobytes()
