"""Runtime half of the code generator: execute generated source without importing sympy."""

from __future__ import annotations

from typing import Any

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


_COMPLEX_SAFE_SRC = "from numpy import result_type\n"


def compile_source(source: str, name: str, *, scalar: bool = False, complex_safe: bool = False) -> Any:
    """Execute generated source in its namespace and return the named function.

    Parameters
    ----------
    source : str
        The generated ``def name(...)``.
    name : str
        Its name.
    scalar : bool, optional
        Scalar code (``math`` functions) instead of array code.
    complex_safe : bool, optional
        Array code whose outputs take the arguments' dtype (written with ``dtype_of``, it
        needs ``result_type``): the implicit pieces and the complex-step linearization.
    """
    namespace: dict[str, Any] = {}
    extra = _COMPLEX_SAFE_SRC if complex_safe else ""
    label = "appell-implicit" if complex_safe else "appell-generated"
    code = namespace_source(scalar) + extra + source
    exec(compile(code, f"<{label} {name}>", "exec"), namespace)
    return namespace[name]
