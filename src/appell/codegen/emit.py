"""Emitters: numba source for the rhs (eqs. 51 and 19), the input power and sympy laws.

* :func:`rhs_source` — ``rhs(x, u, p, out)``: the generated scalar code of ``M``, ``F`` and
  ``q'`` with ``M sigma' = F`` solved in the kernel. ``M`` is symmetric for the Appell
  equations (the Hessian of the Gibbs function in the pseudo-accelerations, eq. 51), so its
  entries are kept in locals and an unrolled LDL^T factorisation that skips the structural
  zeros of ``M`` is emitted (:func:`sparse_ldlt_statements`); otherwise the generated
  function is called unchanged and the LU with partial pivoting of
  :mod:`appell.mechanics.linsolve` solves.
  This is the default of :meth:`appell.models.base.Model.rhs_kernel_source`.
* :func:`power_source` — ``power_coeffs(x, p, out)``: ``dP/du_j`` of the input power, the
  rate each input drives (for the motor energy of batch runs).
* :func:`sympy_kernel` / :func:`sympy_numpy` — a column of sympy expressions as a numba
  function writing into an output array, or as a vectorised NumPy function (the compiled
  and the reference form of a law written symbolically, e.g. the PD law of eq. 67).

Every emitted function is decorated ``@njit(**_JIT)``; the module writer
(:mod:`appell.simulate.jit.module`) defines ``_JIT`` and imports the math functions.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

from appell.codegen.parse import RE_DEF, GeneratedFormatError, ParsedFunction, parse_generated
from appell.mechanics.linsolve import lu_source

# ``model_cls`` below is a model class (appell.models.base.Model), typed ``Any``: this layer
# sits below appell.models and reads only its declarations (numeric_code(), symbolic(),
# sigma_names, state_names, input_names)

__all__ = [
    "allocates",
    "emit_rhs_dense",
    "emit_rhs_ldlt",
    "power_source",
    "rhs_source",
    "sparse_ldlt_statements",
    "sympy_kernel",
    "sympy_numpy",
]

#: A call in a kernel that creates an array (or a matrix product): a kernel that has one needs
#: numba's reference counting (a caller compiled without it cannot call the kernel).
_ALLOCATING_CALL = re.compile(
    r"\b(zeros|empty|ones|full|array|asarray|copy|arange|linspace|concatenate|dot)\s*\(|\s@\s"
)


def allocates(source: str) -> bool:
    """Whether numba source creates an array (``np.empty``, ``.copy()``, ``@``, ...).

    Parameters
    ----------
    source : str
        Kernel source (a generated rhs, a printed sympy law).
    """
    return _ALLOCATING_CALL.search(source) is not None


def sparse_ldlt_statements(
    n: int, m_nonzero: set[tuple[int, int]], f_nonzero: set[int], names: dict[str, str]
) -> list[tuple[str, str]]:
    """Assignments ``(target, expression)`` of an unrolled sparse LDL^T solve of ``M s = F``.

    ``M`` is symmetric with structural nonzeros ``m_nonzero``; ``M = L D L^T`` with unit lower
    ``L`` keeps track of the fill-in, so the zeros of M (the decoupled flywheel rows of eq. 52,
    for instance) cost nothing. ``names`` maps ``"M", "F", "L", "d", "i", "y", "s"`` to the
    variable prefixes of the target language (``{prefix}_{i}_{j}`` / ``{prefix}_{i}``).

    Parameters
    ----------
    n : int
        Size of the system.
    m_nonzero : set of (int, int)
        Structural nonzeros ``(i, j)`` of ``M`` (both triangles or the lower one).
    f_nonzero : set of int
        Structural nonzeros of ``F``.
    names : dict
        Variable prefixes of ``"M", "F", "L", "d", "i", "y", "s"`` in the target language.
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


def emit_rhs_ldlt(parsed: ParsedFunction, n_sigma: int, n_q: int) -> str | None:
    """Rhs with ``M`` and ``F`` in locals and an unrolled sparse LDL^T solve (symmetric M).

    Returns ``None`` when the parsed function is not the ``(M, F, qd)`` core or ``M`` is not
    (textually) symmetric with a full diagonal.

    Parameters
    ----------
    parsed : ParsedFunction
        The generated scalar core, parsed (:func:`appell.codegen.parse.parse_generated`).
    n_sigma : int
        Number of pseudo-velocities (the size of ``M``).
    n_q : int
        Number of coordinates (the length of ``qd``).
    """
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
    for target, expr in sparse_ldlt_statements(n_sigma, set(mat), f_nonzero, names):
        lines.append(f"    {target} = {expr}")
    for i in range(n_sigma):
        lines.append(f"    out[{i}] = _as_{i}")
    return "\n".join(lines) + "\n"


def emit_rhs_dense(source: str, n_sigma: int, n_q: int) -> str:
    """Rhs calling the generated function unchanged and the pivoting solve of ``M sigma' = F``.

    The solve is the one LU with partial pivoting of the kernels
    (:func:`appell.mechanics.linsolve.lu_source` of size ``n_sigma``, pasted in), on the
    generated core's own ``M`` and ``F`` (fresh arrays of each call).

    Parameters
    ----------
    source : str
        The generated scalar core ``def <name>(x, u, p, M, F, qd)`` (Python source).
    n_sigma : int
        Number of pseudo-velocities (the size of ``M``).
    n_q : int
        Number of coordinates (the length of ``qd``).
    """
    name = RE_DEF.match(source.split("\n", 1)[0])
    fname = name.group(1) if name else "core_scalar"
    return (
        "@njit(**_JIT)\n"
        + source.replace(f"def {fname}(", "def _generated_core(", 1)
        + lu_source(n_sigma)
        + f"""

@njit(**_JIT)
def rhs(x, u, p, out):
    M, F, qd = _generated_core(x, u, p)
    n = {n_sigma}
    piv = np.empty(n, dtype=np.int64)
    _lu_factor_{n_sigma}(M, piv)
    _lu_solve_{n_sigma}(M, piv, F)
    for i in range(n):
        out[i] = F[i]
    for i in range({n_q}):
        out[n + i] = qd[i]
"""
    )


def rhs_source(model_cls: Any) -> tuple[str, str]:
    """Numba source of ``rhs(x, u, p, out)`` of an explicit model, and the solve used.

    Returns
    -------
    source : str
    variant : {"ldlt", "dense"}
    """
    source = model_cls.numeric_code()["core_scalar"]
    n_sigma = len(model_cls.sigma_names)
    n_q = len(model_cls.state_names) - n_sigma
    try:
        ldlt = emit_rhs_ldlt(parse_generated(source), n_sigma, n_q)
    except GeneratedFormatError:
        ldlt = None
    if ldlt is not None:
        return ldlt, "ldlt"
    return emit_rhs_dense(source, n_sigma, n_q), "dense"


def power_source(model_cls: Any) -> tuple[str, bool]:
    """``power_coeffs(x, p, out)``: ``dP/du_j``, the rate each input drives (input power).

    Returns the source and whether the power is available (linear in the inputs); without
    it the coefficients are NaN.
    """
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
        gen = generate_source("power_scalar", {"c": sm.Matrix(coeffs)}, {"x": sym.state, "p": sym.params}, scalar=True)
        parsed = parse_generated(gen.source)
    except Exception:  # a model without an input power still gets the solvers
        return fallback, False
    lines = ["@njit(**_JIT)", "def power_coeffs(x, p, out):", *parsed.unpack, *parsed.body]
    values = parsed.outputs.get("c", {})
    for i in range(n_u):
        lines.append(f"    out[{i}] = {values.get((i, 0), '0.0')}")
    return "\n".join(lines) + "\n", True


def _generate(
    name: str, outputs: Mapping[str, Any], arguments: Mapping[str, Sequence[Any]], time: Any, scalar: bool
) -> str:
    import sympy as sm

    from appell.mechanics.codegen import generate_source

    args = dict(arguments)
    if time is not None:
        args["tv"] = [time]
    outs = {k: sm.Matrix(v) for k, v in outputs.items()}
    return generate_source(name, outs, args, scalar=scalar).source


def sympy_kernel(
    name: str,
    expressions: Sequence[Any],
    arguments: Mapping[str, Sequence[Any]],
    *,
    time: Any = None,
) -> str:
    """Numba source of ``name(t, <arguments>, u)`` writing ``u[i] = expressions[i]``.

    Parameters
    ----------
    name : str
        Function name, e.g. ``"control"``.
    expressions : sequence of sympy expressions
        One per output entry.
    arguments : mapping of str to sequence of Symbol
        Argument arrays (``{"x": states, "p": parameters, "g": gains}``), in the order of
        the signature after ``t``.
    time : Symbol, optional
        The symbol standing for the time ``t`` in the expressions.
    """
    src = _generate(name, {"u": list(expressions)}, arguments, time, scalar=True)
    parsed = parse_generated(src)
    sig = ", ".join(["t", *arguments, "u"])
    lines = ["@njit(**_JIT)", f"def {name}({sig}):"]
    if time is not None:
        lines.append("    tv = (t,)")
    lines += parsed.unpack + parsed.body
    values = parsed.outputs.get("u", {})
    for i in range(len(expressions)):
        lines.append(f"    u[{i}] = {values.get((i, 0), '0.0')}")
    return "\n".join(lines) + "\n"


def sympy_numpy(
    name: str,
    outputs: Mapping[str, Any],
    arguments: Mapping[str, Sequence[Any]],
    *,
    time: Any = None,
) -> str:
    """Vectorised NumPy source ``name(<arguments>[, tv])`` returning the ``outputs`` matrices.

    The reference (Python) form of a law emitted by :func:`sympy_kernel`; a ``time`` symbol
    adds a last argument ``tv`` holding ``[t]``. Execute it with
    :func:`appell.mechanics.codegen.compile_source`.

    Parameters
    ----------
    name : str
        Name of the generated function.
    outputs : mapping
        Output name -> sympy matrix (or expression) to return, in order.
    arguments : mapping
        Argument name -> sequence of the sympy symbols it holds, in order.
    time : sympy.Symbol, optional
        The time symbol, passed in a last argument ``tv`` (``[t]``, s).
    """
    return _generate(name, outputs, arguments, time, scalar=False)
