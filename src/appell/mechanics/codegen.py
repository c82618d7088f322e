"""Numeric code generation from symbolic matrices.

The symbolic result is crossed to numbers once: every output matrix is written as one
Python function with common-subexpression elimination, whose arguments are the state
``x`` (shape ``(..., n)``), the inputs ``u`` (``(..., m)``) and the parameter vector
``p`` (``(k,)`` or ``(..., k)``). Outputs are filled element by element into
preallocated arrays so that the same source works for one state or a batch, and,
being plain scalar arithmetic, can also be compiled by numba.
"""

from __future__ import annotations

import keyword
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sm
from sympy.physics.vector import dynamicsymbols
from sympy.printing.numpy import NumPyPrinter

__all__ = [
    "GeneratedFunction",
    "compile_source",
    "generate_source",
    "method_numerics",
    "namespace_source",
    "operation_count",
]


@dataclass(frozen=True)
class GeneratedFunction:
    """Source text of a generated function and its operation counts."""

    name: str
    source: str
    ops_before_cse: int
    ops_after_cse: int


_RESERVED = {
    "zeros",
    "sin",
    "cos",
    "tan",
    "sqrt",
    "exp",
    "log",
    "abs",
    "arctan2",
    "arcsin",
    "arccos",
    "arctan",
    "sinh",
    "cosh",
    "tanh",
    "pi",
    "sign",
    "min",
    "max",
    "minimum",
    "maximum",
}


class _Printer(NumPyPrinter):
    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": False, "inline": True})

    #: scalar code (math functions, numba) prints min/max; array code numpy's minimum/maximum
    scalar = False

    def _print_minmax(self, expr: sm.Expr, scalar_name: str, array_name: str) -> str:
        args = [self._print(a) for a in expr.args]
        if self.scalar:
            return f"{scalar_name}({', '.join(args)})"
        out = args[0]
        for a in args[1:]:
            out = f"{array_name}({out}, {a})"
        return out

    def _print_Min(self, expr: sm.Min) -> str:
        return self._print_minmax(expr, "min", "minimum")

    def _print_Max(self, expr: sm.Max) -> str:
        return self._print_minmax(expr, "max", "maximum")

    def _print_Pow(self, expr: sm.Pow, rational: bool = False) -> str:
        base, exp = expr.as_base_exp()
        if exp.is_Integer and 1 < int(exp) <= 4:
            b = self.parenthesize(base, sm.printing.precedence.PRECEDENCE["Mul"])
            # parenthesized: printed in a denominator, ``a/x*x`` would read as ``(a/x)*x``
            return "(" + "*".join([b] * int(exp)) + ")"
        if exp.is_Integer and -4 <= int(exp) < 0:
            b = self.parenthesize(base, sm.printing.precedence.PRECEDENCE["Mul"])
            return "1.0/(" + "*".join([b] * -int(exp)) + ")"
        if exp == sm.S.Half:
            return f"sqrt({self._print(base)})"
        return super()._print_Pow(expr)


def _sin_over_cos(arg: sm.Expr) -> sm.Expr:
    return sm.sin(arg) / sm.cos(arg)


def operation_count(exprs: Sequence[sm.Expr]) -> int:
    """Number of arithmetic operations of a list of expressions (sympy ``count_ops``)."""
    return int(sum(sm.count_ops(e) for e in exprs))


def generate_source(
    name: str,
    outputs: Mapping[str, sm.Matrix],
    arguments: Mapping[str, Sequence[sm.Symbol]],
    *,
    scalar: bool = False,
    dtype_of: Sequence[str] | None = None,
    optimizations: str | None = "basic",
) -> GeneratedFunction:
    """Write one function computing several matrices with shared subexpressions.

    Parameters
    ----------
    name : str
        Function name.
    outputs : mapping of str to Matrix
        Output name -> symbolic matrix (a column matrix gives a vector output).
    arguments : mapping of str to sequence of Symbol
        Argument name -> the symbols its last axis holds, in order.

    scalar : bool, optional
        Write a function of one state (arguments of shape ``(n,)``) with ``math``
        functions, which is several times faster for a single state in pure Python
        and is the form numba compiles.
    dtype_of : sequence of str, optional
        Argument names whose common dtype (``numpy.result_type``) the outputs take, so that
        complex arguments (complex-step differentiation) pass through; needs ``result_type``
        in the namespace the source is executed in. Ignored for ``scalar``; by default the
        outputs are float arrays.
    optimizations : str or None, optional
        Passed to :func:`sympy.cse` (``"basic"`` factors terms first, which pays on
        expanded expressions; ``None`` skips that pass, much faster on large sums of
        products such as the implicit form's pieces).

    Returns
    -------
    GeneratedFunction
        ``def name(<arguments>) -> tuple of arrays`` in the order of ``outputs``.
    """
    printer = _Printer()
    printer.scalar = scalar
    # a symbol printed like an argument, an output or a namespace function (a state
    # called ``x``, a parameter ``M``) would shadow it: give such locals a new name
    reserved = set(arguments) | set(outputs) | _RESERVED | set(keyword.kwlist)
    clash = {
        sym: sm.Symbol(f"{printer.doprint(sym)}_")
        for syms in arguments.values()
        for sym in syms
        if printer.doprint(sym) in reserved
    }
    if clash:
        arguments = {k: [clash.get(v, v) for v in syms] for k, syms in arguments.items()}
        outputs = {k: sm.Matrix(m).xreplace(clash) for k, m in outputs.items()}
    flat: list[sm.Expr] = []
    layout: list[tuple[str, tuple[int, int], bool]] = []
    for key, mat in outputs.items():
        mat = sm.Matrix(mat)
        is_vector = mat.shape[1] == 1
        layout.append((key, mat.shape, is_vector))
        flat.extend(list(mat))
    before = operation_count(flat)
    # tan(a) as sin(a)/cos(a): one fused sincos call serves both, and cos(a) is usually
    # there already (the unicycle's eq. 51 and the PD law (67) use cos(theta) and tan(theta))
    flat = [e.replace(sm.tan, _sin_over_cos) if e.has(sm.tan) else e for e in flat]
    replacements, reduced = sm.cse(flat, symbols=sm.numbered_symbols("_c"), optimizations=optimizations)
    after = operation_count([r for _, r in replacements]) + operation_count(reduced)
    lines = [f"def {name}({', '.join(arguments)}):"]
    lead = next(iter(arguments)) if arguments else None
    for arg, syms in arguments.items():
        for i, s in enumerate(syms):
            index = f"[{i}]" if scalar else f"[..., {i}]"
            lines.append(f"    {printer.doprint(s)} = {arg}{index}")
    shape_src = "()" if scalar or not lead else f"{lead}.shape[:-1]"
    dtype_src = ""
    if dtype_of and not scalar:
        lines.append(f"    _dtype = result_type({', '.join(dtype_of)})")
        dtype_src = ", dtype=_dtype"
    for key, shape, is_vector in layout:
        dims = f"({shape[0]},)" if is_vector else f"({shape[0]}, {shape[1]})"
        lines.append(f"    {key} = zeros({shape_src} + {dims}{dtype_src})")
    for sym, expr in replacements:
        lines.append(f"    {printer.doprint(sym)} = {printer.doprint(expr)}")
    k = 0
    for key, shape, is_vector in layout:
        for i in range(shape[0]):
            for j in range(shape[1]):
                expr = reduced[k]
                k += 1
                if expr == 0:
                    continue
                if scalar:
                    index = f"[{i}]" if is_vector else f"[{i}, {j}]"
                else:
                    index = f"[..., {i}]" if is_vector else f"[..., {i}, {j}]"
                lines.append(f"    {key}{index} = {printer.doprint(expr)}")
    lines.append(f"    return ({', '.join(key for key, _, _ in layout)},)")
    return GeneratedFunction(name, "\n".join(lines) + "\n", before, after)


def method_numerics(method: Any) -> dict[str, Any]:
    """Generated complex-safe numeric code of an :class:`~appell.mechanics.AppellMethod`.

    The method's own states and inputs become plain symbols ``_x<i>``, ``_u<i>``; the other
    free symbols are the parameters (sorted by name). The explicit form's ``M``, ``F``, ``q'``
    are written by :func:`generate_source` with complex-safe outputs, the implicit form's
    pieces by :func:`appell.mechanics.implicit.generate_implicit`: the pipeline the models use.

    Parameters
    ----------
    method : AppellMethod
        A derived method (either form).

    Returns
    -------
    dict
        ``state`` (the method's state), ``params`` (the parameter symbols in the order of
        the parameter vector), ``plain`` (dynamic symbol -> plain symbol) and ``equations``
        (:class:`~appell.mechanics.numeric.NumericEquations`).
    """
    from appell.mechanics._implicit_runtime import ImplicitFunctions
    from appell.mechanics.numeric import ExplicitEquations, ImplicitEquations

    t = dynamicsymbols._t
    plain = {s: sm.Symbol(f"_x{i}") for i, s in enumerate(method.state)}
    inputs = [sm.Symbol(f"_u{i}") for i in range(len(method.inputs))]
    to_plain = dict(plain)
    to_plain.update(zip(method.inputs, inputs))
    implicit = method.form == "implicit"
    if implicit:
        exprs: list[Any] = [method.implicit.qdot, method.implicit.constraint_matrix, method.implicit.active_forces]
        exprs += [b.partial_velocity for b in method.implicit.bodies] + [b.inertia for b in method.implicit.bodies]
        exprs += [b.mass for b in method.implicit.bodies] + [method.implicit.configuration_constraints]
    else:
        exprs = [method.mass_matrix, method.forcing, method.qdot]
    free: set[sm.Symbol] = set()
    for e in exprs:
        free |= {s for s in sm.sympify(e).free_symbols if s != t}
    params = sorted(free - set(inputs) - set(method.inputs), key=str)
    memo: dict[str, Any] = {"state": list(method.state), "params": params, "plain": to_plain}
    x_plain = [plain[s] for s in method.state]
    if implicit:
        from appell.mechanics.implicit import generate_implicit

        code = generate_implicit(method.implicit.xreplace(dict(to_plain)), x_plain, inputs, params)
        memo["equations"] = ImplicitEquations(ImplicitFunctions(code))
        return memo
    outputs = {
        "M": method.mass_matrix.xreplace(to_plain),
        "F": method.forcing.xreplace(to_plain),
        "qd": method.qdot.xreplace(to_plain),
    }
    args = {"x": x_plain, "u": inputs, "p": params}
    core = compile_source(
        generate_source("core", outputs, args, dtype_of=("x", "u", "p")).source, "core", complex_safe=True
    )
    index = {s: i for i, s in enumerate(method.state)}
    sigma_idx = [index[s] for s in method.u]
    q_idx = [index[s] for s in method.q]
    n = len(method.state)

    def assemble(sigma_dot: Any, qd: Any) -> Any:
        out = np.empty(sigma_dot.shape[:-1] + (n,), dtype=np.result_type(sigma_dot, qd))
        out[..., sigma_idx] = sigma_dot
        out[..., q_idx] = qd
        return out

    memo["equations"] = ExplicitEquations(core, assemble, len(sigma_idx), len(inputs))
    return memo


# the runtime half (no sympy) lives in _runtime so that warm processes skip importing sympy
from appell.mechanics._runtime import compile_source, namespace_source  # noqa: E402
