"""Regression: small integer powers printed as products must stay grouped in denominators."""

from __future__ import annotations

import numpy as np
import sympy as sm

from appell.mechanics._runtime import compile_source
from appell.mechanics.codegen import generate_source


def test_power_in_a_denominator_is_parenthesized():
    a, b = sm.symbols("a b")
    exprs = sm.Matrix([a / b**2, a / (b**3 * a**2), (a + b) ** 2 / b**4, a**-2])
    expected = np.array([2 / 9, 2 / (27 * 4), 25 / 81, 1 / 4])
    for scalar in (True, False):
        gen = generate_source("f", {"o": exprs}, {"x": [a, b]}, scalar=scalar)
        (out,) = compile_source(gen.source, "f", scalar=scalar)(np.array([2.0, 3.0]))
        assert np.allclose(out, expected, rtol=1e-14)


def test_tan_is_generated_as_sin_over_cos_sharing_the_cos():
    """tan(a) becomes sin(a)/cos(a): with cos(a) in the same code, one sincos call serves both."""
    a, b = sm.symbols("a b")
    exprs = sm.Matrix([b * sm.tan(a), b / sm.cos(a), sm.tan(a + b)])
    x = np.array([0.7, -1.3])
    expected = np.array([x[1] * np.tan(x[0]), x[1] / np.cos(x[0]), np.tan(x[0] + x[1])])
    for scalar in (True, False):
        gen = generate_source("f", {"o": exprs}, {"x": [a, b]}, scalar=scalar)
        assert "tan(" not in gen.source
        assert gen.source.count("cos(a)") == 1  # the one cos(a) is shared by tan(a) and 1/cos(a)
        (out,) = compile_source(gen.source, "f", scalar=scalar)(x)
        np.testing.assert_allclose(np.ravel(out), expected, rtol=4e-16)


def test_the_kernels_fuse_multiply_adds_and_nothing_else():
    """numba options of every generated kernel: FMA contraction only, as gcc -O3's default."""
    from appell.simulate.jit.module import _PRELUDE, JIT_OPTIONS

    assert JIT_OPTIONS["fastmath"] == {"contract"}
    ns: dict = {}
    exec(_PRELUDE.format(namespace=""), ns)
    assert ns["_JIT"] == JIT_OPTIONS
    assert ns["_JIT_PARALLEL"] == JIT_OPTIONS | {"parallel": True}
