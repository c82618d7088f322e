"""Linearization about straight running (eqs. 57, 60–61) vs Appendix B and differences."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sm

from appell.analysis.closed_forms import APPENDIX_B_A, APPENDIX_B_B, appendix_b
from appell.errors import InvalidInputError
from appell.mechanics.linearize import linearize_symbolic
from appell.models.unicycle import TABLE_2, Unicycle


@pytest.fixture(scope="module")
def symbolic_AB():
    from appell.models.unicycle import Unicycle

    sym = Unicycle.symbolic()
    S = sym.symbol
    v, wb, ws = sm.symbols("v omega_b omega_s", real=True)
    A, B = linearize_symbolic(sym, {S("sigma2"): v / S("R"), S("sigma5"): wb, S("sigma6"): ws})
    return sym, A, B, (v, wb, ws)


def test_every_appendix_b_entry_matches_symbolically(symbolic_AB):
    sym, A, B, (v, wb, ws) = symbolic_AB
    params = {p.name: p for p in sym.params}
    closed = appendix_b({k: params[k] for k in params}, v, wb, ws)
    for i, j in APPENDIX_B_A:
        assert sm.simplify(A[i - 1, j - 1] - closed[f"A{i}{j}"]) == 0, f"A{i}{j}"
    for i, j in APPENDIX_B_B:
        assert sm.simplify(B[i - 1, j - 1] - closed[f"B{i}{j}"]) == 0, f"B{i}{j}"


def test_entries_the_appendix_does_not_list(symbolic_AB):
    """Flywheel rows of B (eq. 52) and the kinematic rows of A (eq. 19 linearized)."""
    sym, A, B, (v, _, _) = symbolic_AB
    p = {s.name: s for s in sym.params}
    assert sm.simplify(B[4, 1] - 2 / (p["m_b"] * p["r_b"] ** 2)) == 0
    assert sm.simplify(B[5, 2] - 2 / (p["m_s"] * p["r_s"] ** 2)) == 0
    kin = {
        (7, 1): 1,
        (8, 4): 1,
        (9, 3): 1,
        (10, 2): p["R"],
        (11, 1): -p["R"],
        (11, 9): v,
        (12, 2): 1,
        (13, 1): -1,
        (13, 5): 1,
        (14, 3): -1,
        (14, 6): 1,
    }
    for i in range(6, 14):
        for j in range(14):
            want = kin.get((i + 1, j + 1), 0)
            assert sm.simplify(A[i, j] - want) == 0, (i + 1, j + 1)
    # rows 5 and 6 of A vanish (the flywheel rates are driven by the torques only)
    assert all(A[4, j] == 0 and A[5, j] == 0 for j in range(14))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_numeric_linearization_matches_appendix_b_random_points(seed):
    rng = np.random.default_rng(seed)
    params = {k: v * rng.uniform(0.6, 1.4) for k, v in TABLE_2.items()}
    model = Unicycle(**params)
    v, wb, ws = rng.uniform(-6, 8), rng.uniform(-80, 80), rng.uniform(-80, 80)
    A, B = model.linearize(speed=v, omega_b=wb, omega_s=ws)
    closed = {k: float(e) for k, e in appendix_b(params, v, wb, ws).items()}
    for i, j in APPENDIX_B_A:
        assert A[i - 1, j - 1] == pytest.approx(closed[f"A{i}{j}"], rel=1e-12, abs=1e-12)
    for i, j in APPENDIX_B_B:
        assert B[i - 1, j - 1] == pytest.approx(closed[f"B{i}{j}"], rel=1e-12)


@pytest.mark.parametrize("point", [(5.0, 30.0, -20.0), (-2.0, 100.0, 55.0), (1.3, 0.0, 12.0)])
def test_linearization_matches_central_differences(unicycle, point):
    speed, wb, ws = point
    A, B = unicycle.linearize(speed=speed, omega_b=wb, omega_s=ws)
    x0 = unicycle.operating_point(speed, wb, ws)
    u0 = np.zeros(3)
    n = len(x0)
    A_fd = np.zeros((n, n))
    B_fd = np.zeros((n, 3))
    for j in range(n):
        h = 1e-6 * max(1.0, abs(x0[j]))
        e = np.zeros(n)
        e[j] = h
        A_fd[:, j] = (unicycle.rhs(x0 + e, u0) - unicycle.rhs(x0 - e, u0)) / (2 * h)
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-4
        B_fd[:, j] = (unicycle.rhs(x0, u0 + e) - unicycle.rhs(x0, u0 - e)) / 2e-4
    scale = np.max(np.abs(A))
    assert np.max(np.abs(A - A_fd)) <= 1e-6 * scale
    assert np.max(np.abs(B - B_fd)) <= 1e-6 * np.max(np.abs(B))


def test_jacobian_away_from_equilibrium_matches_differences(unicycle):
    """The engine's Jacobian keeps dM/dx * sigma' terms: check at a generic state."""
    rng = np.random.default_rng(7)
    x = rng.normal(size=14)
    x[6:8] = rng.uniform(-0.8, 0.8, 2)
    u = rng.normal(size=3)
    A, _B = unicycle.jacobian(x, u)
    A_fd = np.zeros_like(A)
    for j in range(14):
        e = np.zeros(14)
        e[j] = 1e-6
        A_fd[:, j] = (unicycle.rhs(x + e, u) - unicycle.rhs(x - e, u)) / 2e-6
    assert np.max(np.abs(A - A_fd)) <= 1e-6 * np.max(np.abs(A))


def test_state_space_object(unicycle):
    import control

    sys = unicycle.state_space(speed=5.0)
    assert isinstance(sys, control.StateSpace)
    A, B = unicycle.linearize(speed=5.0, omega_b=0.0, omega_s=0.0)
    assert A.shape == (14, 14) and B.shape == (14, 3)
    np.testing.assert_allclose(sys.A, A)
    np.testing.assert_allclose(sys.B, B)


def test_bad_operating_points(unicycle):
    with pytest.raises(InvalidInputError, match="speed"):
        unicycle.linearize(speed=float("nan"))
    with pytest.raises(InvalidInputError, match="omega_b"):
        unicycle.linearize(speed=1.0, omega_b=float("inf"))
    with pytest.raises(TypeError, match="omega_x"):
        unicycle.linearize(speed=1.0, omega_x=2.0)  # type: ignore[call-arg]
    A, _ = unicycle.linearize(speed=-3.0)  # rolling backwards is valid
    assert A[0, 2] < 0  # A13 is proportional to v*
