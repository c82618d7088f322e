"""The one pivoting solve of the compiled kernels: numba source of an LU with partial pivoting.

Every generated kernel that solves a small dense system pastes :data:`LU_SOURCE` (or
:func:`lu_source` of its size) into its module and calls its three functions, so there is
one elimination to read, test and keep right:

* ``_lu_factor(A, piv)`` — ``P A = L U`` in place (Doolittle, row pivoting on the largest
  modulus, ties to the upper row), real or complex ``A``; the unit lower ``L`` below the
  diagonal, ``U`` on and above it, the row chosen at step ``k`` in ``piv[k]``. A column
  with no nonzero pivot is left uneliminated (no division by zero, which numba refuses for
  complex numbers); :func:`_lu_singular` tells;
* ``_lu_solve(LU, piv, b)`` — ``A x = b`` in place with the factors (``b`` a vector; a
  matrix right-hand side is solved column by column), so the factors of a Newton matrix
  are reused across iterations (the Radau kernel) and one factorisation serves several
  right-hand sides (the implicit kernel's constraint block);
* ``_lu_singular(LU)`` — whether a pivot is zero (the matrix is singular).

Zero multipliers are skipped (structural zeros of ``M`` cost nothing). The operations are
those of the elimination with the right-hand side carried along (the dense rhs of
:func:`appell.codegen.emit.emit_rhs_dense` and the implicit kernel of
:mod:`appell.mechanics._implicit_runtime` before issue #23): each entry of ``b`` sees the
same multipliers in the same order. The source is straight-line numba (no early return,
no value returned by a function that writes its arguments), so the JAX backend translates
it too (:func:`appell.simulate.jax_backend.translate_kernel`).

:func:`lu_source` gives the same three functions for one size (constant loop bounds,
suffixed names ``_lu_factor_<n>``, ...), as the rhs kernels paste them. The module that
pastes it provides ``np``, ``njit`` and ``_JIT``
(:mod:`appell.simulate.jit.module`).
"""

from __future__ import annotations

__all__ = ["LU_SOURCE", "lu_source"]

_TEMPLATE = '''

@njit(**_JIT)
def _lu_factor{S}(A, piv):
    """P A = L U in place with partial pivoting (real or complex A); the pivot rows in piv."""
    n = {N_A}
    for k in range(n):
        q = k
        best = np.abs(A[k, k])  # np.abs: a module's abs may be math.fabs (real only)
        for i in range(k + 1, n):
            v = np.abs(A[i, k])
            if v > best:
                best = v
                q = i
        piv[k] = q
        if q != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[q, j]
                A[q, j] = tmp
        if best != 0.0:  # else a zero column: singular (_lu_singular{S}), nothing to eliminate
            inv = 1.0 / A[k, k]
            for i in range(k + 1, n):
                fac = A[i, k] * inv
                A[i, k] = fac
                if fac != 0.0:
                    for j in range(k + 1, n):
                        A[i, j] -= fac * A[k, j]


@njit(**_JIT)
def _lu_solve{S}(LU, piv, b):
    """Solve A x = b in place (b holds x on return) with the factors of _lu_factor{S}."""
    n = {N_LU}
    for k in range(n):
        q = piv[k]
        if q != k:
            tmp = b[k]
            b[k] = b[q]
            b[q] = tmp
    for i in range(n):
        s = b[i]
        for j in range(i):
            fac = LU[i, j]
            if fac != 0.0:
                s -= fac * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= LU[i, j] * b[j]
        b[i] = s / LU[i, i]


@njit(**_JIT)
def _lu_singular{S}(LU):
    """Whether a pivot of the factors of _lu_factor{S} is zero (the matrix is singular)."""
    for k in range({N_LU}):
        if LU[k, k] == 0.0:
            return True
    return False
'''


def lu_source(size: int | None = None) -> str:
    """The numba source of the one LU: generic (``size=None``) or for ``size`` x ``size`` systems.

    Generic, the functions are ``_lu_factor``, ``_lu_solve`` and ``_lu_singular`` and read
    the size from the matrix (the Radau kernel's ``N_STATES`` systems, real and complex);
    for one size they are ``_lu_factor_<size>``, ... with the loop bounds constant, which
    lets the compiler unroll them (the rhs kernels, where the solve is a good part of a
    call). The operations are the same either way.

    Parameters
    ----------
    size : int, optional
        The size of the systems (a positive integer), or None for any size.
    """
    if size is None:
        return _TEMPLATE.format(S="", N_A="A.shape[0]", N_LU="LU.shape[0]")
    n = int(size)
    if n != size or n < 1:
        raise ValueError(f"size={size!r} must be a positive integer (the order of the systems solved).")
    return _TEMPLATE.format(S=f"_{n}", N_A=str(n), N_LU=str(n))


#: Numba source of ``_lu_factor``, ``_lu_solve`` and ``_lu_singular`` for systems of any size.
LU_SOURCE = lu_source()
