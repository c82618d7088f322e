"""Runtime half of the code generator: execute generated source without importing sympy."""

from __future__ import annotations

__all__ = ["compile_source", "namespace_source"]

_NAMESPACE_SRC = (
    "from numpy import (zeros, sin, cos, tan, sqrt, exp, log, abs, arctan2, arcsin, arccos,"
    " arctan, sinh, cosh, tanh, pi, sign, minimum, maximum)\n"
)
_SCALAR_NAMESPACE_SRC = (
    "from numpy import zeros\n"
    "from math import (sin, cos, tan, sqrt, exp, log, fabs as abs, atan2 as arctan2,"
    " asin as arcsin, acos as arccos, atan as arctan, sinh, cosh, tanh, pi)\n"
)


def namespace_source(scalar: bool) -> str:
    """Import lines the generated source needs (numpy ufuncs, or ``math`` for scalars)."""
    return _SCALAR_NAMESPACE_SRC if scalar else _NAMESPACE_SRC


def compile_source(source: str, name: str, *, scalar: bool = False) -> object:
    """Execute generated source in its namespace and return the named function."""
    namespace: dict[str, object] = {}
    code = namespace_source(scalar) + source
    exec(compile(code, f"<appell-generated {name}>", "exec"), namespace)
    return namespace[name]
