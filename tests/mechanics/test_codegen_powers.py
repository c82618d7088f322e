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
