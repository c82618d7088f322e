"""The kinds of values of the kernel-to-C translation and its small helpers (see :mod:`appell.export._translate`)."""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass
from typing import Any

from appell.errors import InvalidInputError
from appell.simulate.jit.ctranslate import MATH1, MATH2

#: The C name of a kernel function or constant (file scope: no leading underscore there).
PREFIX = "appell_k_"

# the math functions of C99 a kernel may call: the one table of appell's translations to C
_MATH1, _MATH2 = MATH1, MATH2
_CONSTANTS = {"pi": math.pi, "e": math.e}
#: Names a C variable may not have (keywords, math.h, stdint.h), renamed with a trailing ``_``.
_RESERVED = (
    set(
        "auto break case char const continue default do double else enum extern float for goto if inline int long "
        "register restrict return short signed sizeof static struct switch typedef union unsigned void volatile while "
        "_Bool _Complex _Imaginary bool main errno y0 y1 yn j0 j1 jn gamma signgam NAN INFINITY HUGE_VAL".split()
    )
    | set(_MATH1.values())
    | set(_MATH2.values())
    | {"fmin", "fmax", "round", "trunc", "remainder", "fmod"}
)

F, I, B = "double", "int64_t", "int"  # scalar kinds (B: a truth value)


@dataclass(frozen=True)
class Arr:
    """An array: a pointer and its length (``writable``: the function writes through it).

    ``size`` is the length of a local array of constant size (``np.zeros(3)``: a C array on the
    stack); ``None`` for an argument, whose length is passed beside it.
    """

    writable: bool = False
    size: int | None = None


@dataclass(frozen=True)
class Tup:
    """A tuple of scalars (a helper's return value, or a local holding one)."""

    kinds: tuple[str, ...]


def _refuse(node: ast.AST | None, why: str) -> InvalidInputError:
    line = getattr(node, "lineno", None)
    where = f" (kernel line {line}: {ast.unparse(node)[:80]!r})" if node is not None and line else ""
    return InvalidInputError(
        f"cannot export this controller to C: {why}{where}; only compiled laws written in the "
        "kernel subset (scalars, arrays, range loops, if/while, math functions) export."
    )


def _cname(name: str) -> str:
    return name + "_" if name in _RESERVED else name


def _literal(value: Any) -> tuple[str, str]:
    if isinstance(value, bool):
        return ("1" if value else "0"), B
    if isinstance(value, int):
        return (f"INT64_C({value})" if abs(value) > 2**31 - 1 else str(value)), I
    if isinstance(value, float):
        if math.isnan(value):
            return "NAN", F
        if math.isinf(value):
            return ("INFINITY" if value > 0 else "(-INFINITY)"), F
        text = repr(value)
        return (text if any(c in text for c in ".en") else text + ".0"), F
    raise InvalidInputError(f"cannot export the constant {value!r} to C (only numbers export).")


def _join(a: str, b: str) -> str:
    order = {B: 0, I: 1, F: 2}
    return a if order[a] >= order[b] else b


def _scalar_or(kind: Any) -> Any:
    return "arr" if isinstance(kind, Arr) else "scalar"
