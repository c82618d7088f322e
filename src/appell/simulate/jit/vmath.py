"""``sin``, ``cos`` and ``tan`` in plain arithmetic, for every generated kernel.

numba lowers ``math.sin`` / ``math.cos`` / ``math.tan`` to calls into the C library, which
LLVM cannot vectorize (no vector math library is wired into numba here). The lane kernels
(:mod:`appell.simulate.jit.lanes`) evaluate a model's equations for a block of runs in SIMD
registers, and with library calls the trigonometry of the rhs (seven calls per evaluation
for the unicycle) would dominate. These functions are the classic fdlibm algorithms —
Cody–Waite reduction by pi/2 in three parts (``__ieee754_rem_pio2``'s medium case, done
unconditionally) and the ``__kernel_sin`` / ``__kernel_cos`` minimax polynomials on
``[-pi/4, pi/4]`` — written without branches (quadrant by selects), so they inline and
vectorize. Against mpmath they are accurate to about 1 ulp for ``|x| < 1e6`` (the error grows slowly
beyond: the reduction constants carry 33 + 33 + 33 bits of pi/2), ``tan`` = sin / cos of the
same reduced argument to about 2 ulp; NaN and infinities give NaN.

The lane modules import them in place of the ``math`` functions; the per-run kernels keep
libm (faster in scalar code). The two differ by an ulp or two of these functions, which
the tests bound (``tests/simulate/test_lanes.py``); a scalar kernel compiled with these
functions equals its lane form bit for bit.
"""

from __future__ import annotations

import math
from typing import Any

from numba import njit

__all__ = ["cos", "sin", "tan"]

_JIT: dict[str, Any] = {"cache": True, "error_model": "numpy", "nogil": True, "inline": "always"}

_INVPIO2 = 6.36619772367581382433e-01  # 2 / pi
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_1T = 6.07710050650619224932e-11  # pi/2 - _PIO2_1
_PIO2_2 = 6.07710050630396597660e-11  # second 33 bits of pi/2
_PIO2_2T = 2.02226624879595063154e-21  # pi/2 - (_PIO2_1 + _PIO2_2)
_PIO2_3 = 2.02226624871116645580e-21  # third 33 bits of pi/2
_PIO2_3T = 8.47842766036889956997e-32  # pi/2 - (_PIO2_1 + _PIO2_2 + _PIO2_3)

_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10

_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@njit(**_JIT)
def _reduce(x: float) -> tuple[float, float, float]:
    """``x = n pi/2 + (y0 + y1)`` with ``|y0 + y1| <= pi/4`` (fdlibm, three-part Cody–Waite)."""
    fn = math.floor(x * _INVPIO2 + 0.5)
    r = x - fn * _PIO2_1
    w = fn * _PIO2_1T
    t = r
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    t = r
    w = fn * _PIO2_3
    r = t - w
    w = fn * _PIO2_3T - ((t - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    return y0, y1, fn


@njit(**_JIT)
def _ksin(x: float, y: float) -> float:
    z = x * x
    w = z * z
    r = _S2 + z * (_S3 + z * _S4) + z * w * (_S5 + z * _S6)
    v = z * x
    return x - ((z * (0.5 * y - v * r) - y) - v * _S1)


@njit(**_JIT)
def _kcos(x: float, y: float) -> float:
    z = x * x
    w = z * z
    r = z * (_C1 + z * (_C2 + z * _C3)) + w * w * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - x * y))


@njit(**_JIT)
def sin(x: float) -> float:
    """Sine of ``x`` (rad), about 1 ulp."""
    y0, y1, fn = _reduce(x)
    s = _ksin(y0, y1)
    c = _kcos(y0, y1)
    q = fn - 4.0 * math.floor(fn * 0.25)  # quadrant 0..3
    v = c if (q == 1.0) | (q == 3.0) else s
    return -v if q >= 2.0 else v


@njit(**_JIT)
def cos(x: float) -> float:
    """Cosine of ``x`` (rad), about 1 ulp."""
    y0, y1, fn = _reduce(x)
    s = _ksin(y0, y1)
    c = _kcos(y0, y1)
    q = fn - 4.0 * math.floor(fn * 0.25)
    v = s if (q == 1.0) | (q == 3.0) else c
    return -v if (q == 1.0) | (q == 2.0) else v


@njit(**_JIT)
def tan(x: float) -> float:
    """Tangent of ``x`` (rad): sine over cosine of the same reduced argument, about 2 ulp."""
    y0, y1, fn = _reduce(x)
    s = _ksin(y0, y1)
    c = _kcos(y0, y1)
    q = fn - 4.0 * math.floor(fn * 0.25)
    return -c / s if (q == 1.0) | (q == 3.0) else s / c
