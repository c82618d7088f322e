"""Compiled numerics: the generated right-hand side, controllers and solvers under numba.

The model's generated scalar source (``Model.numeric_code()["core_scalar"]``, which fills
``M``, ``F`` and ``q'`` of eqs. 51 and 19) is rewritten once into a numba kernel and written,
together with the controllers (the PD law of eq. 68 and full-state feedback
``u = u* - K (x - x*)``) and the solvers (fixed-step RK4 and the adaptive Dormand–Prince
8(5,3) pair of scipy's DOP853, with the fall event of |theta|, |gamma|), to a Python module
under ``appell.mechanics.cache.cache_dir() / "jit"``. The module is imported from there, so
numba's ``cache=True`` on-disk cache of the machine code is reused by later processes.

* The file is keyed by :meth:`Model.cache_key` (model, engine and codegen sources, library
  versions) together with this module's own source and numba's version; its first line
  embeds that key and the SHA-256 of the rest. A file whose header does not parse, whose
  key differs or whose body does not hash to the recorded value is stale or corrupted: it
  is rewritten (and numba's cached machine code for it removed) before anything is
  imported.
* Parameters, gains and tolerances are run-time arguments: a changed parameter set uses
  the same machine code (nothing is recompiled). The state and input sizes are compile-time
  constants of the module, and each solver is instantiated once per controller kind (open
  loop, PD, state feedback) so that the controller inlines into the loop; only the kernels
  a process calls are compiled (lazily, then loaded from numba's cache).
* ``M sigma' = F`` is solved inside the kernel. When ``M`` is symmetric (always for the
  Appell equations: ``M`` is the Hessian of the Gibbs function in the pseudo-accelerations,
  eq. 51) the entries are kept in registers and an unrolled LDL^T factorisation that skips
  the structural zeros of ``M`` is emitted; otherwise a dense Gaussian elimination with
  partial pivoting is used.

The entry points are :func:`kernels` (the compiled module of a model class),
:class:`CompiledModel` (compiled ``rhs`` at one or many states), :func:`supports` and
:func:`controller_arguments`, and :func:`run_rk4` / :func:`run_dop853`, which
:func:`appell.simulate.simulate` and :func:`appell.simulate.simulate_batch` call.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import math
import os
import re
import sys
import tempfile
import threading
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

from appell.errors import InvalidInputError
from appell.mechanics import cache

__all__ = [
    "STATUS_NAMES",
    "CompiledModel",
    "ControllerArguments",
    "RunOutput",
    "build_count",
    "clear_memory_cache",
    "compile_stats",
    "controller_arguments",
    "ensure_module_file",
    "kernel_name",
    "kernels",
    "module_path",
    "rk4_capacity",
    "rk4_steps",
    "run_dop853",
    "run_rk4",
    "save_grid",
    "status_message",
    "supports",
    "verify_module_file",
]

#: Status codes of the compiled solvers (index -> :class:`~appell.simulate.Solution` status).
STATUS_NAMES = ("finished", "fell", "non-finite")

#: Reason codes of a non-finite / failed adaptive run (``istat[4]``).
_REASONS = {
    0: "",
    1: "the step size fell below the resolution of the time axis",
    2: "the maximum number of steps was reached",
}

_FORMAT = 1
_HEADER_PREFIX = "# appell-jit "
_CONTROLLER_OPEN_LOOP = 0
_CONTROLLER_PD = 1
_CONTROLLER_STATE_FEEDBACK = 2
_KIND_SUFFIX = {_CONTROLLER_OPEN_LOOP: "_ol", _CONTROLLER_PD: "_pd", _CONTROLLER_STATE_FEEDBACK: "_sf"}

_lock = threading.RLock()
_modules: dict[str, ModuleType] = {}
_builds: Counter[str] = Counter()
_warm: set[tuple[str, str]] = set()


# ----------------------------------------------------------------------------- parsing
@dataclass
class _Parsed:
    """The pieces of one function written by ``codegen.generate_source(..., scalar=True)``."""

    name: str
    args: tuple[str, ...]
    unpack: list[str]
    shapes: dict[str, tuple[int, int]]
    body: list[str]
    outputs: dict[str, dict[tuple[int, int], str]] = field(default_factory=dict)


class _FormatError(ValueError):
    """The generated source does not have the layout this module rewrites."""


_RE_DEF = re.compile(r"^def (\w+)\(([\w, ]*)\):$")
_RE_UNPACK = re.compile(r"^    (\w+) = (\w+)\[(\d+)\]$")
_RE_ZEROS = re.compile(r"^    (\w+) = zeros\(\(\) \+ \((\d+),\s*(\d+)?\)\)$")
_RE_CSE = re.compile(r"^    (_c\d+) = (.+)$")
_RE_OUT = re.compile(r"^    (\w+)\[(\d+)(?:, (\d+))?\] = (.+)$")
_RE_RETURN = re.compile(r"^    return \((.*)\)$")


def _parse_generated(source: str) -> _Parsed:
    lines = source.rstrip("\n").split("\n")
    head = _RE_DEF.match(lines[0])
    if head is None:
        raise _FormatError(f"unexpected first line {lines[0]!r}")
    args = tuple(a.strip() for a in head.group(2).split(",") if a.strip())
    parsed = _Parsed(head.group(1), args, [], {}, [])
    returned = False
    for line in lines[1:]:
        if returned:
            raise _FormatError(f"code after the return statement: {line!r}")
        if (m := _RE_ZEROS.match(line)) is not None:
            rows, cols = int(m.group(2)), int(m.group(3) or 1)
            parsed.shapes[m.group(1)] = (rows, cols)
            parsed.outputs[m.group(1)] = {}
        elif (m := _RE_UNPACK.match(line)) is not None and m.group(2) in args:
            parsed.unpack.append(line)
        elif (m := _RE_CSE.match(line)) is not None:
            parsed.body.append(line)
        elif (m := _RE_OUT.match(line)) is not None and m.group(1) in parsed.shapes:
            i, j = int(m.group(2)), int(m.group(3) or 0)
            parsed.outputs[m.group(1)][(i, j)] = m.group(4)
        elif (m := _RE_RETURN.match(line)) is not None:
            returned = True
        else:
            raise _FormatError(f"unrecognised line {line!r}")
    if not returned:
        raise _FormatError("no return statement")
    return parsed


# ----------------------------------------------------------------------------- emitters
def sparse_ldlt_statements(
    n: int, m_nonzero: set[tuple[int, int]], f_nonzero: set[int], names: dict[str, str]
) -> list[tuple[str, str]]:
    """Assignments ``(target, expression)`` of an unrolled sparse LDL^T solve of ``M s = F``.

    ``M`` is symmetric with structural nonzeros ``m_nonzero``; ``M = L D L^T`` with unit lower
    ``L`` keeps track of the fill-in, so the zeros of M (the decoupled flywheel rows of eq. 52,
    for instance) cost nothing. ``names`` maps ``"M", "F", "L", "d", "i", "y", "s"`` to the
    variable prefixes of the target language (``{prefix}_{i}_{j}`` / ``{prefix}_{i}``).
    """
    M, F, L, d, inv, y, sol = (names[k] for k in ("M", "F", "L", "d", "i", "y", "s"))
    out: list[tuple[str, str]] = []
    low: set[tuple[int, int]] = set()
    for j in range(n):
        terms = "".join(f" - {L}_{j}_{k}*{L}_{j}_{k}*{d}_{k}" for k in range(j) if (j, k) in low)
        out.append((f"{d}_{j}", f"{M}_{j}_{j}{terms}"))
        out.append((f"{inv}_{j}", f"1.0/{d}_{j}"))
        for i in range(j + 1, n):
            ks = [k for k in range(j) if (i, k) in low and (j, k) in low]
            if (i, j) not in m_nonzero and not ks:
                continue
            low.add((i, j))
            first = f"{M}_{i}_{j}" if (i, j) in m_nonzero else "0.0"
            rest = "".join(f" - {L}_{i}_{k}*{L}_{j}_{k}*{d}_{k}" for k in ks)
            out.append((f"{L}_{i}_{j}", f"({first}{rest})*{inv}_{j}"))
    for i in range(n):
        first = f"{F}_{i}" if i in f_nonzero else "0.0"
        rest = "".join(f" - {L}_{i}_{k}*{y}_{k}" for k in range(i) if (i, k) in low)
        out.append((f"{y}_{i}", f"{first}{rest}"))
    for i in range(n - 1, -1, -1):
        rest = "".join(f" - {L}_{k}_{i}*{sol}_{k}" for k in range(i + 1, n) if (k, i) in low)
        out.append((f"{sol}_{i}", f"{y}_{i}*{inv}_{i}{rest}"))
    return out


def _emit_rhs_ldlt(parsed: _Parsed, n_sigma: int, n_q: int) -> str | None:
    """Rhs with ``M`` and ``F`` in locals and an unrolled sparse LDL^T solve (symmetric M)."""
    if parsed.args != ("x", "u", "p") or set(parsed.shapes) != {"M", "F", "qd"}:
        return None
    if parsed.shapes["M"] != (n_sigma, n_sigma) or parsed.shapes["F"] != (n_sigma, 1):
        return None
    if parsed.shapes["qd"] != (n_q, 1):
        return None
    mat = parsed.outputs["M"]
    for (i, j), expr in mat.items():
        if mat.get((j, i)) != expr:
            return None  # not (textually) symmetric: use the dense solve
    if any((i, i) not in mat for i in range(n_sigma)):
        return None
    lines = ["@njit(**_JIT)", "def rhs(x, u, p, out):"]
    lines += parsed.unpack + parsed.body
    for (i, j), expr in sorted(mat.items()):
        if i >= j:
            lines.append(f"    _aM_{i}_{j} = {expr}")
    for (i, _), expr in sorted(parsed.outputs["F"].items()):
        lines.append(f"    _aF_{i} = {expr}")
    for (i, _), expr in sorted(parsed.outputs["qd"].items()):
        lines.append(f"    out[{n_sigma + i}] = {expr}")
    for i in range(n_q):
        if (i, 0) not in parsed.outputs["qd"]:
            lines.append(f"    out[{n_sigma + i}] = 0.0")
    names = {"M": "_aM", "F": "_aF", "L": "_aL", "d": "_ad", "i": "_ai", "y": "_ay", "s": "_as"}
    f_nonzero = {i for (i, _) in parsed.outputs["F"]}
    n = n_sigma
    for target, expr in sparse_ldlt_statements(n, set(mat), f_nonzero, names):
        lines.append(f"    {target} = {expr}")
    for i in range(n):
        lines.append(f"    out[{i}] = _as_{i}")
    return "\n".join(lines) + "\n"


def _emit_rhs_dense(source: str, n_sigma: int, n_q: int) -> str:
    """Rhs calling the generated function unchanged and a pivoting Gaussian elimination."""
    name = _RE_DEF.match(source.split("\n", 1)[0])
    fname = name.group(1) if name else "core_scalar"
    return (
        "@njit(**_JIT)\n"
        + source.replace(f"def {fname}(", "def _generated_core(", 1)
        + f"""

@njit(**_JIT)
def rhs(x, u, p, out):
    M, F, qd = _generated_core(x, u, p)
    n = {n_sigma}
    A = M.copy()
    b = F.copy()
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
    for i in range({n_q}):
        out[n + i] = qd[i]
"""
    )


def _emit_power(model_cls: type) -> tuple[str, bool]:
    """``power_coeffs(x, p, out)``: ``dP/du_j``, the rate each motor drives (input power)."""
    n_u = len(model_cls.input_names)
    fallback = f"@njit(**_JIT)\ndef power_coeffs(x, p, out):\n    for i in range({n_u}):\n        out[i] = np.nan\n"
    if n_u == 0:
        return "@njit(**_JIT)\ndef power_coeffs(x, p, out):\n    pass\n", False
    try:
        import sympy as sm

        from appell.mechanics.codegen import generate_source

        sym = model_cls.symbolic()
        power = sm.sympify(sym.input_power)
        coeffs = [sm.diff(power, s) for s in sym.inputs]
        if any(set(c.free_symbols) & set(sym.inputs) for c in coeffs):
            return fallback, False  # not linear in the inputs
        gen = generate_source(
            "power_scalar",
            {"c": sm.Matrix(coeffs)},
            {"x": sym.state, "p": sym.params},
            scalar=True,
        )
        parsed = _parse_generated(gen.source)
    except Exception:  # a model without an input power still gets the solvers
        return fallback, False
    lines = ["@njit(**_JIT)", "def power_coeffs(x, p, out):", *parsed.unpack, *parsed.body]
    values = parsed.outputs.get("c", {})
    for i in range(n_u):
        lines.append(f"    out[{i}] = {values.get((i, 0), '0.0')}")
    return "\n".join(lines) + "\n", True


# ----------------------------------------------------------------------------- kernels
_SHARED_KERNELS = '''
@njit(**_JIT)
def rhs_checked(x, u, p, out):
    rhs(x, u, p, out)


@njit(**_JIT_PARALLEL)
def rhs_many(X, U, P, OUT):
    """Rhs at many states (rows), in parallel."""
    for k in prange(X.shape[0]):
        i = np.int64(k)
        iu = i if U.shape[0] > 1 else np.int64(0)
        ip = i if P.shape[0] > 1 else np.int64(0)
        rhs(X[i], U[iu], P[ip], OUT[i])


@njit(**_JIT)
def _update_metrics(x, u, p, c, peak, dt, pw, fst):
    """Peaks of |x|, |u| and the trapezoidal motor energy (fst[1] = int |P_j|, fst[2] = int P)."""
    n = N_STATES
    for i in range(n):
        v = abs(x[i])
        if v > peak[i]:
            peak[i] = v
    for j in range(N_INPUTS):
        v = abs(u[j])
        if v > peak[n + j]:
            peak[n + j] = v
    power_coeffs(x, p, c)
    pa = 0.0
    pn = 0.0
    for j in range(N_INPUTS):
        w = u[j] * c[j]
        pa += abs(w)
        pn += w
    if dt > 0.0:
        fst[1] += 0.5 * dt * (pw[0] + pa)
        fst[2] += 0.5 * dt * (pw[1] + pn)
    pw[0] = pa
    pw[1] = pn


@njit(**_JIT)
def _fell(x, fall_idx, fall):
    for ii in range(fall_idx.shape[0]):
        if abs(x[fall_idx[ii]]) >= fall:
            return True
    return False


@njit(**_JIT)
def _rms_scaled(a, y, atol, rtol):
    s = 0.0
    for i in range(N_STATES):
        v = a[i] / (atol + abs(y[i]) * rtol)
        s += v * v
    return sqrt(s / N_STATES)


@njit(**_JIT)
def _dop_error(Ks, y, ynew, h, atol, rtol):
    """Error norm of the 5th- and 3rd-order estimates (Hairer's DOP853, as scipy)."""
    n = N_STATES
    e5s = 0.0
    e3s = 0.0
    for i in range(n):
        e5 = 0.0
        e3 = 0.0
        for r in range(13):
            e5 += Ks[r, i] * DOP_E5[r]
            e3 += Ks[r, i] * DOP_E3[r]
        sc = atol + max(abs(y[i]), abs(ynew[i])) * rtol
        e5 /= sc
        e3 /= sc
        e5s += e5 * e5
        e3s += e3 * e3
    if e5s == 0.0 and e3s == 0.0:
        return 0.0
    return abs(h) * e5s / sqrt((e5s + 0.01 * e3s) * n)


@njit(**_JIT)
def _dop_eval(Fd, y, s, out):
    for i in range(N_STATES):
        acc = 0.0
        for q in range(6, -1, -1):
            acc += Fd[q, i]
            if (6 - q) % 2 == 0:
                acc *= s
            else:
                acc *= 1 - s
        out[i] = acc + y[i]

@njit(**_JIT)
def control_ol(x, gains, K, xr, ur, u):
    """Open loop: the constant input u*."""
    for i in range(N_INPUTS):
        u[i] = ur[i]


@njit(**_JIT)
def control_pd(x, gains, K, xr, ur, u):
    """The PD law of eqs. 67-68 with the angle rates of eq. 19."""
    th = x[PD_THETA]
    c = cos(th)
    u[0] = gains[0] * x[PD_GAMMA] + gains[1] * (x[PD_S4] - x[PD_S3] * sin(th) / c)
    u[1] = gains[2] * th + gains[3] * x[PD_S1]
    u[2] = gains[4] * x[PD_PSI] + gains[5] * x[PD_S3] / c


@njit(**_JIT)
def control_sf(x, gains, K, xr, ur, u):
    """Full-state feedback u = u* - K (x - x*)."""
    for i in range(N_INPUTS):
        s = 0.0
        for j in range(N_STATES):
            s += (x[j] - xr[j]) * K[i, j]
        u[i] = ur[i] - s

'''

# instantiated once per controller kind (__K__ -> ol, pd, sf) so that the controller
# is a compile-time choice and inlines into the solver loops
_KIND_KERNELS = '''
@njit(**_JIT)
def field__K__(x, p, gains, K, xr, ur, u, out):
    """Closed-loop vector field x' = f(x, k(x)) (eq. 59) with the controller control__K__."""
    control__K__(x, gains, K, xr, ur, u)
    rhs(x, u, p, out)


@njit(**_JIT)
def _finish__K__(x, p, gains, K, xr, ur, xf, uf, xdf):
    for i in range(N_STATES):
        xf[i] = x[i]
    field__K__(x, p, gains, K, xr, ur, uf, xdf)


@njit(**_JIT)
def rk4_core__K__(x0, p, gains, K, xr, ur, dt, n_steps, save_every, fall_idx, fall,
                  store, T, X, U, xf, uf, xdf, istat, fstat, peak, metrics):
    """Fixed-step classical RK4 of the closed loop with the fall event; returns #saved."""
    n = N_STATES
    m = N_INPUTS
    x = x0.copy()
    xn = np.empty(n)
    tmp = np.empty(n)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    u = np.empty(m)
    c = np.empty(m)
    pw = np.zeros(2)
    h2 = dt / 2
    h6 = dt / 6
    status = 0
    done = 0
    nfev = 0
    t_end = 0.0
    for i in range(fstat.shape[0]):
        fstat[i] = 0.0
    control__K__(x, gains, K, xr, ur, u)
    j = 0
    if store:
        T[0] = 0.0
        for i in range(n):
            X[0, i] = x[i]
        for i in range(m):
            U[0, i] = u[i]
        j = 1
    if metrics:
        for i in range(peak.shape[0]):
            peak[i] = 0.0
        _update_metrics(x, u, p, c, peak, 0.0, pw, fstat)
    for k in range(1, n_steps + 1):
        t_prev = (k - 1) * dt
        control__K__(x, gains, K, xr, ur, u)
        rhs(x, u, p, k1)
        for i in range(n):
            tmp[i] = x[i] + h2 * k1[i]
        control__K__(tmp, gains, K, xr, ur, u)
        rhs(tmp, u, p, k2)
        for i in range(n):
            tmp[i] = x[i] + h2 * k2[i]
        control__K__(tmp, gains, K, xr, ur, u)
        rhs(tmp, u, p, k3)
        for i in range(n):
            tmp[i] = x[i] + dt * k3[i]
        control__K__(tmp, gains, K, xr, ur, u)
        rhs(tmp, u, p, k4)
        nfev += 4
        acc = 0.0
        for i in range(n):
            v = x[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])
            xn[i] = v
            acc += v - v
        t_new = k * dt
        if not (acc == 0.0):  # a NaN or an infinity in the new state
            status = 2
            if store and T[j - 1] != t_prev:
                control__K__(x, gains, K, xr, ur, u)
                T[j] = t_prev
                for i in range(n):
                    X[j, i] = x[i]
                for i in range(m):
                    U[j, i] = u[i]
                j += 1
            break
        for i in range(n):
            x[i] = xn[i]
        done = k
        t_end = t_new
        if metrics:
            control__K__(x, gains, K, xr, ur, u)
            _update_metrics(x, u, p, c, peak, dt, pw, fstat)
        fell = _fell(x, fall_idx, fall)
        if store and (fell or k % save_every == 0 or k == n_steps):
            control__K__(x, gains, K, xr, ur, u)
            T[j] = t_new
            for i in range(n):
                X[j, i] = x[i]
            for i in range(m):
                U[j, i] = u[i]
            j += 1
        if fell:
            status = 1
            break
    _finish__K__(x, p, gains, K, xr, ur, xf, uf, xdf)
    istat[0] = status
    istat[1] = done
    istat[2] = 0
    istat[3] = nfev
    istat[4] = 0
    fstat[0] = t_end
    return j


@njit(**_JIT)
def _dop_stages__K__(y, f, h, p, gains, K, xr, ur, u, Ks, tmp, ynew, fnew):
    """One DOP853 step: stages K[0..11], the 8th-order solution and K[12] = f(y_new)."""
    n = N_STATES
    for i in range(n):
        Ks[0, i] = f[i]
    for s in range(1, 12):
        for i in range(n):
            acc = 0.0
            for r in range(s):
                acc += Ks[r, i] * DOP_A[s, r]
            tmp[i] = y[i] + acc * h
        control__K__(tmp, gains, K, xr, ur, u)
        rhs(tmp, u, p, Ks[s])
    for i in range(n):
        acc = 0.0
        for r in range(12):
            acc += Ks[r, i] * DOP_B[r]
        ynew[i] = y[i] + h * acc
    control__K__(ynew, gains, K, xr, ur, u)
    rhs(ynew, u, p, fnew)
    for i in range(n):
        Ks[12, i] = fnew[i]


@njit(**_JIT)
def _dop_dense__K__(y, ynew, fnew, h, p, gains, K, xr, ur, u, Ks, tmp, Fd):
    """Coefficients of the 7th-order continuous extension over the last step."""
    n = N_STATES
    for s in range(13, 16):
        for i in range(n):
            acc = 0.0
            for r in range(s):
                acc += Ks[r, i] * DOP_A[s, r]
            tmp[i] = y[i] + acc * h
        control__K__(tmp, gains, K, xr, ur, u)
        rhs(tmp, u, p, Ks[s])
    for i in range(n):
        dy = ynew[i] - y[i]
        Fd[0, i] = dy
        Fd[1, i] = h * Ks[0, i] - dy
        Fd[2, i] = 2 * dy - h * (fnew[i] + Ks[0, i])
        for q in range(4):
            acc = 0.0
            for r in range(16):
                acc += DOP_D[q, r] * Ks[r, i]
            Fd[3 + q, i] = h * acc


@njit(**_JIT)
def dop853_core__K__(x0, p, gains, K, xr, ur, t_final, grid, rtol, atol, max_steps,
                fall_idx, fall, store, T, X, U, xf, uf, xdf, istat, fstat, peak, metrics):
    """Adaptive Dormand-Prince 8(5,3) with step control as scipy's DOP853.

    States are saved at the times ``grid`` (interpolated with the 7th-order continuous
    extension, or exact where a step ends on them); the fall event is located on the
    continuous extension by bisection. Returns the number of saved samples.
    """
    n = N_STATES
    m = N_INPUTS
    y = x0.copy()
    ynew = np.empty(n)
    f = np.empty(n)
    fnew = np.empty(n)
    tmp = np.empty(n)
    yk = np.empty(n)
    Ks = np.empty((16, n))
    Fd = np.empty((7, n))
    u = np.empty(m)
    c = np.empty(m)
    pw = np.zeros(2)
    for i in range(fstat.shape[0]):
        fstat[i] = 0.0
    status = 0
    reason = 0
    n_acc = 0
    n_rej = 0
    nfev = 0
    t = 0.0
    n_grid = grid.shape[0]
    jg = 0
    j = 0
    control__K__(y, gains, K, xr, ur, u)
    if metrics:
        for i in range(peak.shape[0]):
            peak[i] = 0.0
        _update_metrics(y, u, p, c, peak, 0.0, pw, fstat)
    while jg < n_grid and grid[jg] <= 0.0:
        if store:
            T[j] = grid[jg]
            for i in range(n):
                X[j, i] = y[i]
            for i in range(m):
                U[j, i] = u[i]
            j += 1
        jg += 1
    field__K__(y, p, gains, K, xr, ur, u, f)
    nfev += 1
    # initial step (Hairer, Norsett, Wanner II.4, as scipy's select_initial_step)
    interval = t_final
    d0 = _rms_scaled(y, y, atol, rtol)
    d1 = _rms_scaled(f, y, atol, rtol)
    if d0 < 1e-5 or d1 < 1e-5:
        h0 = 1e-6
    else:
        h0 = 0.01 * d0 / d1
    h0 = min(h0, interval)
    for i in range(n):
        tmp[i] = y[i] + h0 * f[i]
    field__K__(tmp, p, gains, K, xr, ur, u, fnew)
    nfev += 1
    for i in range(n):
        yk[i] = fnew[i] - f[i]
    d2 = _rms_scaled(yk, y, atol, rtol) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
    h_abs = min(100 * h0, h1, interval)
    exponent = -1.0 / 8.0
    while t < t_final:
        if n_acc >= max_steps:
            status = 2
            reason = 2
            break
        min_step = 10 * abs(np.nextafter(t, np.inf) - t)
        if h_abs < min_step:
            h_abs = min_step
        accepted = False
        rejected = False
        h = 0.0
        t_new = t
        while not accepted:
            if h_abs < min_step:
                break
            t_new = t + h_abs
            if t_new > t_final:
                t_new = t_final
            h = t_new - t
            h_abs = abs(h)
            _dop_stages__K__(y, f, h, p, gains, K, xr, ur, u, Ks, tmp, ynew, fnew)
            nfev += 12
            err = _dop_error(Ks, y, ynew, h, atol, rtol)
            if err < 1.0:
                if err == 0.0:
                    factor = 10.0
                else:
                    factor = min(10.0, 0.9 * err ** exponent)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                accepted = True
            else:
                factor = 0.9 * err ** exponent
                if not (factor > 0.2):
                    factor = 0.2
                h_abs *= factor
                rejected = True
                n_rej += 1
        if not accepted:
            status = 2
            reason = 1
            break
        n_acc += 1
        finite = True
        for i in range(n):
            if not (ynew[i] - ynew[i] == 0.0):
                finite = False
        if not finite:
            status = 2
            break
        fell = _fell(ynew, fall_idx, fall)
        dense = False
        s_ev = 1.0
        if fell:
            _dop_dense__K__(y, ynew, fnew, h, p, gains, K, xr, ur, u, Ks, tmp, Fd)
            nfev += 3
            dense = True
            lo = 0.0
            hi = 1.0
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if mid <= lo or mid >= hi:
                    break
                _dop_eval(Fd, y, mid, tmp)
                if _fell(tmp, fall_idx, fall):
                    hi = mid
                else:
                    lo = mid
            s_ev = hi
        t_stop = t + s_ev * h if fell else t_new
        while jg < n_grid and grid[jg] <= t_stop:
            if store:
                if grid[jg] == t_new:
                    for i in range(n):
                        yk[i] = ynew[i]
                else:
                    if not dense:
                        _dop_dense__K__(y, ynew, fnew, h, p, gains, K, xr, ur, u, Ks, tmp,
                                   Fd)
                        nfev += 3
                        dense = True
                    _dop_eval(Fd, y, (grid[jg] - t) / h, yk)
                control__K__(yk, gains, K, xr, ur, u)
                T[j] = grid[jg]
                for i in range(n):
                    X[j, i] = yk[i]
                for i in range(m):
                    U[j, i] = u[i]
                j += 1
            jg += 1
        if fell:
            if s_ev < 1.0:
                _dop_eval(Fd, y, s_ev, ynew)
            control__K__(ynew, gains, K, xr, ur, u)
            if metrics:
                _update_metrics(ynew, u, p, c, peak, s_ev * h, pw, fstat)
            if store:
                T[j] = t_stop
                for i in range(n):
                    X[j, i] = ynew[i]
                for i in range(m):
                    U[j, i] = u[i]
                j += 1
            for i in range(n):
                y[i] = ynew[i]
            t = t_stop
            status = 1
            break
        if metrics:
            control__K__(ynew, gains, K, xr, ur, u)
            _update_metrics(ynew, u, p, c, peak, h, pw, fstat)
        t = t_new
        for i in range(n):
            y[i] = ynew[i]
            f[i] = fnew[i]
    if status == 0:
        while jg < n_grid:  # grid times that round to t_final
            if store:
                control__K__(y, gains, K, xr, ur, u)
                T[j] = grid[jg]
                for i in range(n):
                    X[j, i] = y[i]
                for i in range(m):
                    U[j, i] = u[i]
                j += 1
            jg += 1
    _finish__K__(y, p, gains, K, xr, ur, xf, uf, xdf)
    istat[0] = status
    istat[1] = n_acc
    istat[2] = n_rej
    istat[3] = nfev
    istat[4] = reason
    fstat[0] = t
    return j


@njit(**_JIT_PARALLEL)
def rk4_batch__K__(X0, P, G, K, xr, ur, dt, n_steps, save_every, fall_idx, fall,
              store, T, X, U, NS, XF, UF, XDF, IST, FST, PEAK, metrics):
    """RK4 runs i = 0..N-1 in parallel (rows of X0, P, G broadcast when they have one)."""
    for k in prange(XF.shape[0]):
        i = np.int64(k)
        ix = i if X0.shape[0] > 1 else np.int64(0)
        ip = i if P.shape[0] > 1 else np.int64(0)
        ig = i if G.shape[0] > 1 else np.int64(0)
        js = i if store else np.int64(0)
        NS[i] = rk4_core__K__(X0[ix], P[ip], G[ig], K, xr, ur, dt, n_steps, save_every,
                         fall_idx, fall, store, T[js], X[js], U[js], XF[i], UF[i], XDF[i],
                         IST[i], FST[i], PEAK[i], metrics)


@njit(**_JIT_PARALLEL)
def dop853_batch__K__(X0, P, G, K, xr, ur, t_final, grid, rtol, atol, max_steps,
                 fall_idx, fall, store, T, X, U, NS, XF, UF, XDF, IST, FST, PEAK, metrics):
    """DOP853 runs i = 0..N-1 in parallel."""
    for k in prange(XF.shape[0]):
        i = np.int64(k)
        ix = i if X0.shape[0] > 1 else np.int64(0)
        ip = i if P.shape[0] > 1 else np.int64(0)
        ig = i if G.shape[0] > 1 else np.int64(0)
        js = i if store else np.int64(0)
        NS[i] = dop853_core__K__(X0[ix], P[ip], G[ig], K, xr, ur, t_final, grid, rtol,
                            atol, max_steps, fall_idx, fall, store, T[js], X[js], U[js],
                            XF[i], UF[i], XDF[i], IST[i], FST[i], PEAK[i], metrics)
'''


def _array_literal(name: str, arr: np.ndarray) -> str:
    values = ", ".join(repr(float(v)) for v in np.asarray(arr, dtype=float).ravel())
    return f"{name} = np.array([{values}]).reshape({tuple(np.shape(arr))!r})\n"


def _dop853_constants() -> str:
    from scipy.integrate._ivp import dop853_coefficients as dc

    return "".join(
        [
            _array_literal("DOP_A", dc.A),
            _array_literal("DOP_B", dc.B),
            _array_literal("DOP_C", dc.C),
            _array_literal("DOP_E3", dc.E3),
            _array_literal("DOP_E5", dc.E5),
            _array_literal("DOP_D", dc.D),
        ]
    )


_PD_NAMES = {
    "PD_S1": "sigma1",
    "PD_S3": "sigma3",
    "PD_S4": "sigma4",
    "PD_THETA": "theta",
    "PD_GAMMA": "gamma",
    "PD_PSI": "psi",
}


def _module_body(model_cls: type) -> tuple[str, str]:
    """Source of the compiled module of ``model_cls`` and the solve variant used."""
    from appell.mechanics._runtime import namespace_source

    n_sigma = len(model_cls.sigma_names)
    n_states = len(model_cls.state_names)
    # the model emits its rhs kernel (explicit: _emit_rhs_ldlt / _emit_rhs_dense below)
    rhs_src = model_cls.rhs_kernel_source()
    variant = model_cls.rhs_kernel_variant()
    power_src, _ = _emit_power(model_cls)
    names = list(model_cls.state_names)
    pd = "".join(f"{k} = {names.index(v) if v in names else 0}\n" for k, v in _PD_NAMES.items())
    parts = [
        f'"""numba kernels of {model_cls.__name__} written by appell.simulate.compiled '
        '(do not edit: rewritten when stale)."""\n',
        "# ruff: noqa\n",
        "import numpy as np\n",
        namespace_source(True),
        "from numba import njit, prange\n\n",
        '_JIT = {"cache": True, "error_model": "numpy", "nogil": True}\n',
        '_JIT_PARALLEL = {"cache": True, "error_model": "numpy", "nogil": True, "parallel": True}\n',
        f"N_STATES = {n_states}\nN_SIGMA = {n_sigma}\nN_INPUTS = {len(model_cls.input_names)}\n",
        f"N_PARAMS = {len(model_cls.parameters)}\nSOLVE_VARIANT = {variant!r}\n",
        pd,
        _dop853_constants(),
        "\n\n",
        rhs_src,
        "\n\n",
        power_src,
        _SHARED_KERNELS,
        *(_KIND_KERNELS.replace("__K__", suffix) for suffix in _KIND_SUFFIX.values()),
    ]
    return "".join(parts), variant


# ----------------------------------------------------------------------------- module files
def _numba_version() -> str:
    try:
        from importlib.metadata import version

        return version("numba")
    except Exception:  # pragma: no cover
        return "unknown"


def _module_key(model_cls: type) -> str:
    memo = f"jitkey:{model_cls.__module__}.{model_cls.__qualname__}"
    loaded = model_cls._loaded
    if memo in loaded:
        return loaded[memo]
    key = cache.digest(
        "appell-jit",
        str(_FORMAT),
        model_cls.cache_key(),
        Path(__file__).read_bytes(),
        _numba_version(),
        f"{sys.version_info[0]}.{sys.version_info[1]}",
    )
    loaded[memo] = key
    return key


def _module_name(model_cls: type) -> str:
    return f"appell_jit_{model_cls.__name__.lower()}_{_module_key(model_cls)[:20]}"


def module_path(model: Any) -> Path:
    """Path of the compiled module file of a model (class or instance)."""
    cls = model if isinstance(model, type) else type(model)
    return cache.cache_dir() / "jit" / f"{_module_name(cls)}.py"


def verify_module_file(path: Path, key: str) -> bool:
    """True when ``path`` holds a module written for ``key`` whose body hashes as recorded.

    Parameters
    ----------
    path : Path
        The module file.
    key : str
        The expected key (see :func:`module_path`).
    """
    try:
        raw = path.read_bytes()
    except OSError:
        return False
    newline = raw.find(b"\n")
    if newline < 0 or not raw.startswith(_HEADER_PREFIX.encode()):
        return False
    try:
        header = json.loads(raw[len(_HEADER_PREFIX) : newline])
    except (ValueError, UnicodeDecodeError):
        return False
    body = raw[newline + 1 :]
    return (
        isinstance(header, dict)
        and header.get("format") == _FORMAT
        and header.get("key") == key
        and header.get("sha256") == hashlib.sha256(body).hexdigest()
    )


def _purge_numba_cache(path: Path) -> None:
    """Remove numba's cached machine code of a module file (index and object files)."""
    pycache = path.parent / "__pycache__"
    if not pycache.is_dir():
        return
    for entry in pycache.glob(f"{path.stem}.*"):
        try:
            entry.unlink()
        except OSError:
            pass


def _write_module(path: Path, key: str, body: str, model_name: str) -> None:
    header = json.dumps(
        {"format": _FORMAT, "key": key, "sha256": hashlib.sha256(body.encode()).hexdigest(), "model": model_name}
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    _purge_numba_cache(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".py")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(_HEADER_PREFIX + header + "\n" + body)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _builds[str(path)] += 1


def ensure_module_file(model: Any) -> Path:
    """Write the compiled module file of ``model`` unless a valid one exists; its path.

    A missing, stale (other key) or corrupted (hash mismatch) file is rebuilt, its numba
    machine-code cache removed, and the rebuild counted (:func:`build_count`). When the
    cache directory cannot be written, a per-user directory under the system's temporary
    directory is used instead.
    """
    cls = model if isinstance(model, type) else type(model)
    path = module_path(cls)
    key = _module_key(cls)
    with _lock:
        if verify_module_file(path, key):
            return path
        body, _ = _module_body(cls)
        try:
            _write_module(path, key, body, cls.__name__)
            return path
        except OSError:
            uid = os.getuid() if hasattr(os, "getuid") else 0
            alt = Path(tempfile.gettempdir()) / f"appell-jit-{uid}" / path.name
            if not verify_module_file(alt, key):
                _write_module(alt, key, body, cls.__name__)
            return alt


def build_count(model: Any) -> int:
    """How many times this process has (re)written the compiled module file of ``model``."""
    return _builds[str(module_path(model))]


def clear_memory_cache() -> None:
    """Forget the modules loaded by this process (the files and numba's cache stay)."""
    with _lock:
        _modules.clear()


def kernels(model: Any) -> ModuleType:
    """The compiled module of a model class or instance (built and imported on first use).

    The module file is verified on every first use in a process (see
    :func:`ensure_module_file`); a module already imported from an identical file is
    reused, so a rebuilt-but-identical file does not trigger a recompilation here.
    """
    cls = model if isinstance(model, type) else type(model)
    name = _module_name(cls)
    with _lock:
        mod = _modules.get(name)
        if mod is not None:
            return mod
        path = ensure_module_file(cls)
        mod = sys.modules.get(name)
        if mod is None or getattr(mod, "__file__", None) != str(path):
            spec = importlib.util.spec_from_file_location(name, path)
            if spec is None or spec.loader is None:  # pragma: no cover
                raise ImportError(f"cannot import the compiled module {path}")
            mod = importlib.util.module_from_spec(spec)
            sys.modules[name] = mod
            try:
                spec.loader.exec_module(mod)
            except BaseException:
                sys.modules.pop(name, None)
                raise
        _modules[name] = mod
        return mod


def _call(mod: ModuleType, fname: str, *args: Any) -> Any:
    """Call a kernel; its first call (numba compile or cache load) filters numba's warnings."""
    fn = getattr(mod, fname)
    tag = (mod.__name__, fname)
    if tag in _warm:
        return fn(*args)
    from numba.core.errors import NumbaWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaWarning)
        out = fn(*args)
    _warm.add(tag)
    return out


def compile_stats(model: Any) -> dict[str, dict[str, int]]:
    """Per kernel: number of compiled signatures and numba cache hits / misses so far.

    Only kernels that have been called in this process appear with nonzero counts.
    """
    mod = kernels(model)
    names = ["rhs", "rhs_checked", "rhs_many"]
    for suffix in _KIND_SUFFIX.values():
        names += [f"{k}{suffix}" for k in ("rk4_core", "dop853_core", "rk4_batch", "dop853_batch")]
    out: dict[str, dict[str, int]] = {}
    for fname in names:
        disp = getattr(mod, fname)
        stats = disp.stats
        out[fname] = {
            "signatures": len(disp.signatures),
            "cache_hits": int(sum(stats.cache_hits.values())),
            "cache_misses": int(sum(stats.cache_misses.values())),
        }
    return out


def kernel_name(base: str, ctrl: ControllerArguments) -> str:
    """Name of the kernel ``base`` (``"rk4_batch"``, ...) specialised for the controller kind."""
    return base + _KIND_SUFFIX[ctrl.kind]


# ----------------------------------------------------------------------------- support
class ControllerArguments(NamedTuple):
    """A controller in the form the kernels take: kind code and its arrays."""

    kind: int
    gains: np.ndarray
    K: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray


def _model_reason(model: Any) -> str | None:
    from appell.models.base import Model

    if importlib.util.find_spec("numba") is None:
        return "numba is not installed"
    if not isinstance(model, Model):
        return f"{type(model).__name__} is not an appell Model"
    if type(model)._assemble is not Model._assemble:
        return f"{type(model).__name__} overrides the state layout (_assemble)"
    if len(model.sigma_names) == 0:
        return f"{type(model).__name__} has no pseudo-velocities"
    return None


def controller_arguments(model: Any, controller: Any = None, u: Any = None) -> ControllerArguments | str:
    """The kernel form of ``controller`` (or open-loop ``u``), or why it is not supported.

    Supported: no controller with a constant (or no) input, :class:`appell.control.PD`
    (eq. 68; needs the unicycle's state names) and :class:`appell.control.StateFeedback`.
    """
    from appell.control.laws import PD, StateFeedback

    n, m = model.n_states, model.n_inputs
    zeros_k = np.zeros((m, n))
    zeros_x = np.zeros(n)
    if controller is None:
        if callable(u):
            return "a time-varying open-loop input u(t, x) is evaluated in Python"
        ur = np.zeros(m) if u is None else np.asarray(u, dtype=float).reshape(-1)
        if ur.shape != (m,) or not np.all(np.isfinite(ur)):
            return f"u has shape {np.shape(u)}; expected ({m},) finite inputs"
        return ControllerArguments(_CONTROLLER_OPEN_LOOP, np.zeros(6), zeros_k, zeros_x, np.ascontiguousarray(ur))
    if type(controller) is PD:
        missing = [v for v in _PD_NAMES.values() if v not in model.state_names]
        if missing or m != 3:
            return f"the PD law of eq. 68 needs the unicycle's states and 3 inputs ({missing})"
        return ControllerArguments(
            _CONTROLLER_PD,
            np.array(controller.gains, dtype=float),
            zeros_k,
            zeros_x,
            np.zeros(m),
        )
    if type(controller) is StateFeedback:
        K = np.ascontiguousarray(controller.K, dtype=float)
        if K.shape != (m, n):
            return f"StateFeedback K has shape {K.shape}; the model needs ({m}, {n})"
        return ControllerArguments(
            _CONTROLLER_STATE_FEEDBACK,
            np.zeros(6),
            K,
            np.ascontiguousarray(controller.x_ref, dtype=float),
            np.ascontiguousarray(controller.u_ref, dtype=float),
        )
    return f"controller {type(controller).__name__} has no compiled form"


def supports(model: Any, controller: Any = None, u: Any = None) -> str | None:
    """``None`` when the compiled solvers can run this model and controller, else why not."""
    reason = _model_reason(model)
    if reason is not None:
        return reason
    ctrl = controller_arguments(model, controller, u)
    return ctrl if isinstance(ctrl, str) else None


# ----------------------------------------------------------------------------- compiled model
class CompiledModel:
    """The compiled right-hand side of a model (eqs. 51 and 19 with ``M sigma' = F`` solved).

    Parameters
    ----------
    model : Model
        E.g. :class:`appell.models.unicycle.Unicycle`; its parameter vector ``model.p`` is
        used unless another is passed to :meth:`rhs`.

    Examples
    --------
    >>> from appell.models.unicycle import Unicycle
    >>> cm = CompiledModel(Unicycle())
    >>> cm.rhs(Unicycle().initial_state(5.0, 0.1)).shape
    (14,)
    """

    def __init__(self, model: Any) -> None:
        reason = _model_reason(model)
        if reason is not None:
            raise InvalidInputError(f"cannot compile {model!r}: {reason}.")
        self.model = model
        self.module = kernels(model)

    @property
    def solve_variant(self) -> str:
        """``"ldlt"`` (unrolled sparse LDL^T, symmetric M) or ``"dense"`` (pivoting GE)."""
        return str(self.module.SOLVE_VARIANT)

    def _params(self, p: Any) -> np.ndarray:
        if p is None:
            return np.ascontiguousarray(self.model.p, dtype=float)
        arr = np.ascontiguousarray(p, dtype=float)
        k = len(self.model.p)
        if arr.shape[-1:] != (k,) or arr.ndim > 2:
            raise InvalidInputError(f"p has shape {arr.shape}; expected ({k},) or (N, {k}).")
        return arr

    def rhs(self, x: Any, u: Any = None, p: Any = None) -> np.ndarray:
        """Time derivative ``x' = f(x, u; p)`` at one state ``(n,)`` or many ``(N, n)``.

        Parameters
        ----------
        x : array_like, shape (n,) or (N, n)
            States in the model's order.
        u : array_like, shape (m,) or (N, m), optional
            Inputs (zero when omitted).
        p : array_like, shape (k,) or (N, k), optional
            Parameter vector(s) in the model's parameter order; ``model.p`` by default.

        Returns
        -------
        ndarray
            Same shape as ``x``.
        """
        model = self.model
        xs = np.ascontiguousarray(model._check_state(x), dtype=float)
        us = np.ascontiguousarray(model._check_input(u, xs), dtype=float)
        ps = self._params(p)
        if xs.ndim == 1 and us.ndim == 1 and ps.ndim == 1:
            out = np.empty(model.n_states)
            _call(self.module, "rhs_checked", xs, us, ps, out)
            return out
        X = np.atleast_2d(xs)
        U = np.atleast_2d(us)
        P = np.atleast_2d(ps)
        N = max(X.shape[0], U.shape[0], P.shape[0])
        for name, arr in (("x", X), ("u", U), ("p", P)):
            if arr.shape[0] not in (1, N):
                raise InvalidInputError(f"{name} has {arr.shape[0]} rows; give 1 or {N} (one per state).")
        if X.shape[0] != N:
            X = np.ascontiguousarray(np.broadcast_to(X, (N, X.shape[1])))
        out = np.empty((N, model.n_states))
        _call(self.module, "rhs_many", X, U, P, out)
        return out


# ----------------------------------------------------------------------------- runners
@dataclass
class RunOutput:
    """What one compiled run returns (arrays trimmed to the saved samples)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: str
    message: str
    x_final: np.ndarray
    u_final: np.ndarray
    xdot_final: np.ndarray
    t_end: float
    n_steps: int
    n_rejected: int
    n_fev: int
    peak: np.ndarray
    energy_abs: float
    energy_net: float


def status_message(code: int, reason: int, t_end: float, t_final: float, fall: float) -> str:
    """The human-readable account of a compiled run's end (as the Python solvers word it)."""
    if code == 0:
        return f"reached t_final = {t_final:g} s"
    if code == 1:
        return f"fell: |tilt| or |pitch| reached {math.degrees(fall):.4g} deg at t = {t_end:.6g} s"
    if reason:
        return f"the adaptive solver failed: {_REASONS.get(reason, 'unknown')} (t = {t_end:.6g} s)"
    return f"the state became non-finite after t = {t_end:.6g} s; data kept up to {t_end:.6g} s"


def rk4_steps(t_final: float, dt: float) -> int:
    """Number of RK4 steps for ``t_final`` (as the Python loop: round, else ceil)."""
    n_steps = int(round(t_final / dt))
    if abs(n_steps * dt - t_final) > 1e-9 * t_final:
        n_steps = math.ceil(t_final / dt)
    return max(n_steps, 1)


def rk4_capacity(n_steps: int, save_every: int) -> int:
    """Number of samples an RK4 run saves at most (t = 0, every ``save_every`` steps, end)."""
    return 1 + n_steps // save_every + (1 if n_steps % save_every else 0) + 1


def save_grid(t_final: float, save_dt: float) -> np.ndarray:
    """Save times of the adaptive solver: multiples of ``save_dt`` up to ``t_final``."""
    n = int(round(t_final / save_dt))
    grid = np.linspace(0.0, n * save_dt, n + 1)
    grid = grid[grid <= t_final + 1e-12]
    if t_final - grid[-1] > 1e-9 * max(1.0, t_final):  # always end on t_final, as RK4 does
        grid = np.append(grid, t_final)
    return np.ascontiguousarray(np.minimum(grid, t_final))


def _fall_array(fall_idx: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(list(fall_idx), dtype=np.int64).reshape(-1))


def _output(cap: int, n: int, m: int, store: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if store:
        return np.empty(cap), np.empty((cap, n)), np.empty((cap, m))
    return np.empty(1), np.empty((1, n)), np.empty((1, m))


def run_rk4(
    model: Any,
    x0: np.ndarray,
    ctrl: ControllerArguments,
    t_final: float,
    dt: float,
    *,
    save_every: int = 1,
    fall_idx: Any = (),
    fall: float = math.inf,
    store: bool = True,
    metrics: bool = False,
    p: np.ndarray | None = None,
) -> RunOutput:
    """One compiled fixed-step RK4 run (same step sequence and saving as ``"rk4-python"``).

    Parameters
    ----------
    model : Model
        The model (its compiled module is built or loaded on first use).
    x0 : ndarray, shape (n,)
        Initial state.
    ctrl : ControllerArguments
        From :func:`controller_arguments` (PD of eq. 68, state feedback or open loop).
    t_final, dt : float
        Duration and step (s); the step count is :func:`rk4_steps`.
    save_every : int
        Keep every ``save_every``-th step (and the last one).
    fall_idx : sequence of int
        State indices of the fall event ``|x_i| >= fall`` (theta, gamma for the unicycle).
    fall : float
        Fall angle (rad).
    store : bool
        Keep the samples; ``False`` returns only the final state and statistics.
    metrics : bool
        Track peaks of ``|x|``, ``|u|`` and the motor energy (see ``BatchResult``).
    p : ndarray, optional
        Parameter vector (``model.p`` by default).

    Returns
    -------
    RunOutput
    """
    mod = kernels(model)
    n, m = model.n_states, model.n_inputs
    n_steps = rk4_steps(t_final, dt)
    T, X, U = _output(rk4_capacity(n_steps, save_every), n, m, store)
    xf, uf, xdf = np.empty(n), np.empty(m), np.empty(n)
    ist = np.zeros(5, dtype=np.int64)
    fst = np.zeros(4)
    peak = np.zeros(n + m)
    pv = np.ascontiguousarray(model.p if p is None else p, dtype=float)
    k = _call(
        mod,
        "rk4_core" + _KIND_SUFFIX[ctrl.kind],
        np.ascontiguousarray(x0, dtype=float),
        pv,
        ctrl.gains,
        ctrl.K,
        ctrl.x_ref,
        ctrl.u_ref,
        float(dt),
        int(n_steps),
        int(save_every),
        _fall_array(fall_idx),
        float(fall),
        bool(store),
        T,
        X,
        U,
        xf,
        uf,
        xdf,
        ist,
        fst,
        peak,
        bool(metrics),
    )
    return _pack(T, X, U, k, store, xf, uf, xdf, ist, fst, peak, t_final, fall)


def run_dop853(
    model: Any,
    x0: np.ndarray,
    ctrl: ControllerArguments,
    t_final: float,
    save_dt: float,
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    max_steps: int = 10_000_000,
    fall_idx: Any = (),
    fall: float = math.inf,
    store: bool = True,
    metrics: bool = False,
    p: np.ndarray | None = None,
    grid: np.ndarray | None = None,
) -> RunOutput:
    """One compiled adaptive DOP853 run saving at multiples of ``save_dt`` (or ``grid``).

    The steps follow scipy's ``DOP853`` (tableau, error norm, step control and initial
    step); samples between step ends come from the 7th-order continuous extension, and
    the fall event is located on it by bisection. Parameters as :func:`run_rk4`, plus
    ``rtol``/``atol`` (tolerances), ``max_steps`` (limit on accepted steps; reaching it
    ends the run ``"non-finite"`` with a message) and ``grid`` (explicit save times in
    ``[0, t_final]``, increasing).

    Returns
    -------
    RunOutput
    """
    mod = kernels(model)
    n, m = model.n_states, model.n_inputs
    g = save_grid(t_final, save_dt) if grid is None else np.ascontiguousarray(grid, float)
    T, X, U = _output(len(g) + 1, n, m, store)
    xf, uf, xdf = np.empty(n), np.empty(m), np.empty(n)
    ist = np.zeros(5, dtype=np.int64)
    fst = np.zeros(4)
    peak = np.zeros(n + m)
    pv = np.ascontiguousarray(model.p if p is None else p, dtype=float)
    k = _call(
        mod,
        "dop853_core" + _KIND_SUFFIX[ctrl.kind],
        np.ascontiguousarray(x0, dtype=float),
        pv,
        ctrl.gains,
        ctrl.K,
        ctrl.x_ref,
        ctrl.u_ref,
        float(t_final),
        g,
        float(rtol),
        float(atol),
        int(max_steps),
        _fall_array(fall_idx),
        float(fall),
        bool(store),
        T,
        X,
        U,
        xf,
        uf,
        xdf,
        ist,
        fst,
        peak,
        bool(metrics),
    )
    return _pack(T, X, U, k, store, xf, uf, xdf, ist, fst, peak, t_final, fall)


def _pack(
    T: np.ndarray,
    X: np.ndarray,
    U: np.ndarray,
    k: int,
    store: bool,
    xf: np.ndarray,
    uf: np.ndarray,
    xdf: np.ndarray,
    ist: np.ndarray,
    fst: np.ndarray,
    peak: np.ndarray,
    t_final: float,
    fall: float,
) -> RunOutput:
    code = int(ist[0])
    k = int(k) if store else 0
    return RunOutput(
        t=T[:k].copy(),
        x=X[:k].copy(),
        u=U[:k].copy(),
        status=STATUS_NAMES[code],
        message=status_message(code, int(ist[4]), float(fst[0]), t_final, fall),
        x_final=xf,
        u_final=uf,
        xdot_final=xdf,
        t_end=float(fst[0]),
        n_steps=int(ist[1]),
        n_rejected=int(ist[2]),
        n_fev=int(ist[3]),
        peak=peak,
        energy_abs=float(fst[1]),
        energy_net=float(fst[2]),
    )
