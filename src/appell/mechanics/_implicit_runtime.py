"""Numeric half of the implicit Gibbs–Appell form (no sympy): assembly, Newton, kernels.

The generated functions (see :func:`appell.mechanics.implicit.generate_implicit`) give, at
each state, the constraint matrix ``A_c(q)`` and, once the dependent speeds are known, the
per-body pieces. This module assembles the Appell equations from them (eq. 50 with partial
accelerations ``V T``; see :mod:`appell.mechanics.implicit`), batched over leading axes and
complex-safe (so the rhs can be differentiated by the complex step), and writes the same
assembly as a numba kernel ``rhs(x, u, p, out)`` for the compiled solvers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from appell.errors import InvalidStateError
from appell.mechanics._runtime import compile_source
from appell.mechanics.linsolve import lu_source

__all__ = [
    "ImplicitFunctions",
    "complete_configuration",
    "complex_step_jacobian",
    "configuration_residual",
    "dependent_speeds",
    "fold_dependent",
    "implicit_energy",
    "implicit_kernel_source",
    "implicit_mass_matrix",
    "implicit_rhs",
]


class ImplicitFunctions:
    """The compiled generated functions of an implicit model and their layout."""

    def __init__(self, code: Mapping[str, Any]) -> None:
        self.layout = dict(code["layout"])
        self.constraint = _compile(code["constraint"], "constraint")
        self.pieces = _compile(code["pieces"], "pieces")
        self.config = _compile(code["config"], "config")


def _compile(source: str, name: str) -> Callable[..., Any]:
    # the one compiler of generated code, complex-safe (the complex step differentiates it)
    return compile_source(source, name, complex_safe=True)  # type: ignore[no-any-return]


def _speeds(fn: ImplicitFunctions, x: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Full speeds ``w``, ``T = dw/dsigma`` and the factor ``A_d`` (None without constraints)."""
    lay = fn.layout
    ns, nd = lay["n_sigma"], lay["n_dep"]
    sigma = x[..., lay["sigma_idx"]]
    batch = x.shape[:-1]
    T = np.zeros(batch + (ns + nd, ns), dtype=x.dtype)
    T[..., np.arange(ns), np.arange(ns)] = 1.0
    if nd == 0:
        return sigma, T, None
    (Ac,) = fn.constraint(x, p)
    Ac = Ac[..., :nd, :]
    Ai, Ad = Ac[..., :ns], Ac[..., ns:]
    X = np.linalg.solve(Ad, Ai)
    T[..., ns:, :] = -X
    w = np.concatenate([sigma, -(X @ sigma[..., None])[..., 0]], axis=-1)
    return w, T, Ad


def _assemble(
    fn: ImplicitFunctions, x: np.ndarray, u: np.ndarray, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``M``, ``F`` (eq. 51), ``q'`` and the full speeds at states ``x``."""
    lay = fn.layout
    ns, nd, nb = lay["n_sigma"], lay["n_dep"], lay["n_bodies"]
    w, T, Ad = _speeds(fn, x, p)
    qd, bc, fu, V, W, a0, al0, J, m = fn.pieces(x, w, u, p)
    batch = x.shape[:-1]
    t0 = np.zeros(batch + (ns + nd,), dtype=x.dtype)
    if nd:
        assert Ad is not None  # dependent speeds come with their constraint block
        t0[..., ns:] = -np.linalg.solve(Ad, bc[..., :nd, None])[..., 0]
    VT = (V @ T).reshape(batch + (nb, 3, ns))
    WT = (W @ T).reshape(batch + (nb, 3, ns))
    ar = ((V @ t0[..., None])[..., 0] + a0).reshape(batch + (nb, 3))
    alr = ((W @ t0[..., None])[..., 0] + al0).reshape(batch + (nb, 3))
    om = (W @ w[..., None])[..., 0].reshape(batch + (nb, 3))
    Jb = J.reshape(batch + (nb, 3, 3))
    Jom = (Jb @ om[..., None])[..., 0]
    M = np.einsum("...bis,...b,...bit->...st", VT, m, VT) + np.einsum("...bis,...bij,...bjt->...st", WT, Jb, WT)
    rest = (Jb @ alr[..., None])[..., 0] + np.cross(om, Jom)
    F = (np.swapaxes(T, -1, -2) @ fu[..., None])[..., 0]
    F = F - np.einsum("...bis,...b,...bi->...s", VT, m, ar) - np.einsum("...bis,...bi->...s", WT, rest)
    return M, F, qd, w


def _broadcast(x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    return np.broadcast_to(x, batch + x.shape[-1:]), np.broadcast_to(u, batch + u.shape[-1:])


def implicit_rhs(fn: ImplicitFunctions, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``x' = f(x, u)`` in the model's state order (batched, complex-safe)."""
    x, u = _broadcast(x, u)
    lay = fn.layout
    M, F, qd, _ = _assemble(fn, x, u, p)
    sd = np.linalg.solve(M, F[..., None])[..., 0]
    out = np.empty(x.shape, dtype=np.result_type(x, u, p))
    out[..., lay["q_idx"]] = qd
    out[..., lay["sigma_idx"]] = sd
    return out


def implicit_mass_matrix(fn: ImplicitFunctions, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Mass matrix ``M(q)`` of the Appell equations in the independent speeds."""
    u = np.zeros(x.shape[:-1] + (fn.layout["n_inputs"],))
    return _assemble(fn, x, u, p)[0]


def implicit_energy(
    fn: ImplicitFunctions, x: np.ndarray, u: np.ndarray, p: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Total energy ``T + V`` and the input power ``w . (f(u) - f(0))`` at states ``x``."""
    x, u = _broadcast(x, u)
    lay = fn.layout
    nb = lay["n_bodies"]
    w, _, _ = _speeds(fn, x, p)
    _, _, fu, V, W, _, _, J, m = fn.pieces(x, w, u, p)
    _, _, fu0, *_ = fn.pieces(x, w, np.zeros_like(u), p)
    batch = x.shape[:-1]
    v = (V @ w[..., None])[..., 0].reshape(batch + (nb, 3))
    om = (W @ w[..., None])[..., 0].reshape(batch + (nb, 3))
    Jb = J.reshape(batch + (nb, 3, 3))
    ke = 0.5 * np.einsum("...b,...bi,...bi->...", m, v, v) + 0.5 * np.einsum("...bi,...bij,...bj->...", om, Jb, om)
    _, _, pe = fn.config(x, p)
    power = np.einsum("...i,...i->...", w, fu - fu0)
    return ke + pe[..., 0], power


def dependent_speeds(fn: ImplicitFunctions, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """All speeds (independent, then dependent) at states ``x``."""
    return _speeds(fn, x, p)[0]


def configuration_residual(fn: ImplicitFunctions, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Holonomic constraint residuals ``f_h(q)`` (shape ``(..., n_h)``)."""
    fh, _, _ = fn.config(x, p)
    return fh[..., : fn.layout["n_h"]]


def complete_configuration(
    fn: ImplicitFunctions, x: np.ndarray, p: np.ndarray, *, tol: float = 1e-13, max_iter: int = 50
) -> np.ndarray:
    """Solve ``f_h(q) = 0`` for the dependent coordinates by Newton's method (batched).

    The independent coordinates and all speeds are kept; the dependent coordinates in ``x``
    are the starting guess.
    """
    lay = fn.layout
    nh = lay["n_h"]
    x = np.array(x, dtype=float, copy=True)
    if nh == 0:
        return x
    dep_idx, dep_cols = lay["q_dep_idx"], lay["q_dep_cols"]
    for _ in range(max_iter):
        fh, dfh, _ = fn.config(x, p)
        fh = fh[..., :nh]
        if np.all(np.abs(fh) <= tol):
            return x
        Jd = dfh[..., :nh, :][..., dep_cols]
        try:
            step = np.linalg.solve(Jd, fh[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break
        x[..., dep_idx] -= step
        if not np.all(np.isfinite(x)):
            break
    fh = fn.config(x, p)[0][..., :nh]
    if np.all(np.abs(fh) <= 1e3 * tol):
        return x
    raise InvalidStateError(
        f"the configuration constraints could not be solved for the dependent coordinates (residual "
        f"{float(np.max(np.abs(fh))):.3g} after {max_iter} Newton steps); start from a configuration "
        "closer to a feasible one (e.g. smaller lean and steer angles)."
    )


def complex_step_jacobian(
    f: Callable[[np.ndarray, np.ndarray], np.ndarray], x: np.ndarray, u: np.ndarray, h: float = 1e-30
) -> tuple[np.ndarray, np.ndarray]:
    """``(df/dx, df/du)`` of a complex-safe ``f(x, u)`` by the complex step (exact to round-off).

    ``df/dx_j = Im f(x + i h e_j) / h`` (Squire & Trapp 1998): no subtraction, so no
    cancellation, and the derivative is correct to machine precision.
    """
    n, m = x.shape[-1], u.shape[-1]
    X = x[None, :] + 1j * h * np.eye(n)
    U = np.broadcast_to(u.astype(complex), (n, m))
    A = (f(X, U).imag / h).T
    if m:
        Xb = np.broadcast_to(x.astype(complex), (m, n))
        Ub = u[None, :] + 1j * h * np.eye(m)
        B = (f(Xb, Ub).imag / h).T
    else:
        B = np.zeros((n, 0))
    return np.ascontiguousarray(A), np.ascontiguousarray(B)


# ----------------------------------------------------------------------------- numba kernel
def _rename(source: str, old: str, new: str) -> str:
    return source.replace(f"def {old}(", f"def {new}(", 1)


def implicit_kernel_source(code: Mapping[str, Any]) -> str:
    """Numba source of ``rhs(x, u, p, out)`` for an implicit model.

    Pasted into :mod:`appell.simulate.compiled`'s module, which provides ``np``, ``njit``,
    ``_JIT`` and the ``math`` names of :func:`appell.mechanics._runtime.namespace_source`.
    The assembly is the numeric half of the implicit form (module docstring); ``A_d`` (once,
    for both of its right-hand sides) and ``M`` are solved by the one LU with partial
    pivoting of the kernels (:func:`appell.mechanics.linsolve.lu_source` of each size, pasted in).
    """
    lay = code["layout"]
    ns, nd, nb, nq = lay["n_sigma"], lay["n_dep"], lay["n_bodies"], lay["n_q"]
    nu = ns + nd
    nd_lu = max(nd, 1)  # the size of the A_d solve's functions (typed, not run, without constraints)
    q_idx = ", ".join(str(i) for i in lay["q_idx"]) + ","
    s_idx = ", ".join(str(i) for i in lay["sigma_idx"]) + ","
    parts = [
        "@njit(**_JIT)\n" + _rename(code["constraint_scalar"], "constraint_scalar", "_impl_constraint"),
        "@njit(**_JIT)\n" + _rename(code["pieces_scalar"], "pieces_scalar", "_impl_pieces"),
        *(lu_source(n) for n in sorted({ns, nd_lu})),
        f"""
_IMPL_Q_IDX = np.array([{q_idx}], dtype=np.int64)
_IMPL_S_IDX = np.array([{s_idx}], dtype=np.int64)


@njit(**_JIT)
def rhs(x, u, p, out):
    ns = {ns}
    nd = {nd}
    nu = {nu}
    nb = {nb}
    w = np.zeros(nu)
    T = np.zeros((nu, ns))
    t0 = np.zeros(nu)
    for i in range(ns):
        w[i] = x[_IMPL_S_IDX[i]]
        T[i, i] = 1.0
    if nd > 0:
        (Ac,) = _impl_constraint(x, p)
        Ad = np.empty((nd, nd))
        X = np.empty((nd, ns))
        piv_d = np.empty(nd, dtype=np.int64)
        col = np.empty(nd)
        for i in range(nd):
            for j in range(nd):
                Ad[i, j] = Ac[i, ns + j]
            for j in range(ns):
                X[i, j] = Ac[i, j]
        _lu_factor_{nd_lu}(Ad, piv_d)  # once: for the columns of X here and for bc below
        for j in range(ns):
            for i in range(nd):
                col[i] = X[i, j]
            _lu_solve_{nd_lu}(Ad, piv_d, col)
            for i in range(nd):
                X[i, j] = col[i]
        for i in range(nd):
            s = 0.0
            for j in range(ns):
                T[ns + i, j] = -X[i, j]
                s -= X[i, j] * w[j]
            w[ns + i] = s
    qd, bc, fu, V, W, a0, al0, J, m = _impl_pieces(x, w, u, p)
    if nd > 0:
        for i in range(nd):
            col[i] = bc[i]
        _lu_solve_{nd_lu}(Ad, piv_d, col)
        for i in range(nd):
            t0[ns + i] = -col[i]
    M = np.zeros((ns, ns))
    F = np.zeros(ns)
    for i in range(nu):
        fi = fu[i]
        for s in range(ns):
            F[s] += T[i, s] * fi
    VT = np.zeros((3, ns))
    WT = np.zeros((3, ns))
    ar = np.zeros(3)
    alr = np.zeros(3)
    om = np.zeros(3)
    Jom = np.zeros(3)
    rest = np.zeros(3)
    for b in range(nb):
        mb = m[b]
        for r in range(3):
            row = 3 * b + r
            ar[r] = a0[row]
            alr[r] = al0[row]
            om[r] = 0.0
            for s in range(ns):
                VT[r, s] = 0.0
                WT[r, s] = 0.0
            for i in range(nu):
                vi = V[row, i]
                wi = W[row, i]
                if vi != 0.0:
                    ar[r] += vi * t0[i]
                    for s in range(ns):
                        VT[r, s] += vi * T[i, s]
                if wi != 0.0:
                    alr[r] += wi * t0[i]
                    om[r] += wi * w[i]
                    for s in range(ns):
                        WT[r, s] += wi * T[i, s]
        for r in range(3):
            Jom[r] = 0.0
            rest[r] = 0.0
            for c in range(3):
                Jom[r] += J[3 * b + r, c] * om[c]
                rest[r] += J[3 * b + r, c] * alr[c]
        rest[0] += om[1] * Jom[2] - om[2] * Jom[1]
        rest[1] += om[2] * Jom[0] - om[0] * Jom[2]
        rest[2] += om[0] * Jom[1] - om[1] * Jom[0]
        for s in range(ns):
            acc = 0.0
            for r in range(3):
                acc += mb * VT[r, s] * ar[r] + WT[r, s] * rest[r]
            F[s] -= acc
            for t in range(s, ns):
                acc = 0.0
                for r in range(3):
                    acc += mb * VT[r, s] * VT[r, t]
                    jw = 0.0
                    for c in range(3):
                        jw += J[3 * b + r, c] * WT[c, t]
                    acc += WT[r, s] * jw
                M[s, t] += acc
                if t != s:
                    M[t, s] += acc
    piv = np.empty(ns, dtype=np.int64)
    _lu_factor_{ns}(M, piv)
    _lu_solve_{ns}(M, piv, F)
    for i in range({nq}):
        out[_IMPL_Q_IDX[i]] = qd[i]
    for i in range(ns):
        out[_IMPL_S_IDX[i]] = F[i]
""",
    ]
    return "\n\n".join(parts)


def fold_dependent(fn: ImplicitFunctions, A: np.ndarray, x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``A`` on the constraint manifold: dependent-coordinate columns folded into the others.

    ``A[:, ind] += A[:, dep] dq_dep/dq_ind`` with ``dq_dep/dq_ind = -(df/dq_dep)^-1 df/dq_ind``
    (the holonomic constraints differentiated at ``x``), then ``A[:, dep] = 0``.
    """
    lay = fn.layout
    nh = lay["n_h"]
    if nh == 0:
        return A
    _, dfh, _ = fn.config(x, p)
    dfh = np.asarray(dfh[:nh], dtype=float)
    n_ind = len(lay["q_ind_idx"])
    D = -np.linalg.solve(dfh[:, lay["q_dep_cols"]], dfh[:, :n_ind])
    out = np.array(A, dtype=float, copy=True)
    ind, dep = lay["q_ind_idx"], lay["q_dep_idx"]
    out[:, ind] += out[:, dep] @ D
    out[:, dep] = 0.0
    return out
