"""The Radau IIA reference integrator of appell.simulate.stiff (issue #14, item 4 draft)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.simulate.stiff import RADAU_A, RADAU_C, radau5


def test_butcher_tableau_is_radau_iia():
    # row sums are the nodes, the last row is the weights b, and B(5): sum b c^(k-1) = 1/k
    assert np.allclose(RADAU_A.sum(axis=1), RADAU_C, atol=1e-15)
    b = RADAU_A[2]
    for k in range(1, 6):
        assert float(b @ RADAU_C ** (k - 1)) == pytest.approx(1.0 / k, abs=1e-14)
    # stage order 3, C(3): sum_j a_ij c_j^(k-1) = c_i^k / k
    for k in range(1, 4):
        assert np.allclose(RADAU_A @ RADAU_C ** (k - 1), RADAU_C**k / k, atol=1e-14)


def test_stiff_linear_problem_against_the_exact_solution():
    lam = -1e6

    def f(t, x):
        return np.array([lam * (x[0] - math.sin(t)) + math.cos(t), -x[1]])

    def jac(t, x):
        return np.array([[lam, 0.0], [0.0, -1.0]])

    t, x = radau5(f, jac, (0.0, 2.0), [1.0, 1.0], t_eval=[0.0, 0.5, 1.0, 2.0], rtol=1e-10, atol=1e-12)
    assert np.allclose(t, [0.0, 0.5, 1.0, 2.0])
    assert np.allclose(x[:, 0][1:], np.sin(t[1:]), atol=1e-9)
    assert np.allclose(x[:, 1], np.exp(-t), rtol=1e-8)


def test_error_falls_with_the_tolerance():
    def f(t, x):
        return np.array([x[1], -x[0]])

    def jac(t, x):
        return np.array([[0.0, 1.0], [-1.0, 0.0]])

    errs = []
    for tol in (1e-4, 1e-7, 1e-10):
        _, x = radau5(f, jac, (0.0, 10.0), [1.0, 0.0], rtol=tol, atol=tol)
        errs.append(abs(x[-1, 0] - math.cos(10.0)))
    assert errs[0] > errs[1] > errs[2] and errs[2] < 1e-8


def test_bad_arguments():
    with pytest.raises(InvalidInputError, match="t_span"):
        radau5(lambda t, x: x, lambda t, x: np.eye(1), (1.0, 0.0), [1.0])
    with pytest.raises(InvalidInputError, match="t_eval"):
        radau5(lambda t, x: x, lambda t, x: np.eye(1), (0.0, 1.0), [1.0], t_eval=[0.5, 0.2])


def test_matches_scipy_radau_on_the_stiff_tyre_unicycle():
    from appell.analysis.stiff_limit import SET2, stiff_reference
    from appell.control import PD
    from appell.models.tyre import LinearTyre
    from appell.models.tyre_unicycle import TyreUnicycle

    m = TyreUnicycle(tyre=LinearTyre(rolling_resistance=0.0).scaled(1e4))
    pd = PD().bind(m)
    x0 = m.initial_state(**SET2)
    t_eval = np.linspace(0.0, 0.5, 6)
    _, x_ref = stiff_reference(m, x0, 0.5, pd, t_eval=t_eval, rtol=1e-10, atol=1e-12)

    def jac(t, x):
        A, B = m.jacobian(x, pd(x))
        return A + B @ pd.jacobian(x)

    _, x = radau5(lambda t, x: m.rhs(x, pd(x)), jac, (0.0, 0.5), x0, t_eval=t_eval, rtol=1e-8, atol=1e-10)
    assert np.max(np.abs(x - x_ref)) < 1e-6
