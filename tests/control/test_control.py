"""PD law, closed loop (eqs. 67–71, B7, B9) and pole placement (section 4.2)."""

from __future__ import annotations

import numpy as np
import pytest

from appell.analysis import closed_loop_eigenvalues, closed_loop_matrix, closed_loop_polynomial
from appell.analysis.closed_forms import appendix_b, appendix_b_closed_loop
from appell.control import (
    PD,
    PolePlacementError,
    lqr_full_state,
    pd_from_poles,
    place_full_state,
    place_pd,
)
from appell.errors import InvalidInputError
from appell.models.unicycle import Unicycle

PAPER_POLES = [-405.18, -119.97, -13.09, -0.93, -0.57, -0.35]


def test_default_gains_are_eq_72(unicycle):
    assert PD().bind(unicycle).gains == (15.0, 15.0, 30.0, 15.0, 15.0, 15.0)


def test_pd_law_eq_68_and_its_jacobian(unicycle):
    rng = np.random.default_rng(0)
    pd = PD(1.0, 2.0, 3.0, 4.0, 5.0, 6.0, model=unicycle)
    x = rng.normal(size=14)
    x[6] = 0.3
    u = pd(x)
    theta, gamma, psi = x[6], x[7], x[8]
    assert u[0] == pytest.approx(1 * gamma + 2 * (x[3] - x[2] * np.tan(theta)))
    assert u[1] == pytest.approx(3 * theta + 4 * x[0])
    assert u[2] == pytest.approx(5 * psi + 6 * x[2] / np.cos(theta))
    # rates from the model's kinematics (eq. 19) give eq. 67
    xd = unicycle.rhs(x, np.zeros(3))
    assert u[0] == pytest.approx(1 * gamma + 2 * xd[7])
    assert u[2] == pytest.approx(5 * psi + 6 * xd[8])
    K = pd.jacobian(x)
    K_fd = np.array([(pd(x + e) - pd(x - e)) / 2e-7 for e in np.eye(14) * 1e-7]).T
    np.testing.assert_allclose(K, K_fd, atol=1e-6)
    np.testing.assert_allclose(pd(np.stack([x, x])), np.stack([u, u]))


def test_closed_loop_eigenvalues_of_the_paper(unicycle):
    Ab = closed_loop_matrix(unicycle, PD(), speed=5.0, omega_b=0.0, omega_s=0.0)
    assert Ab.shape == (14, 14)
    lam = closed_loop_eigenvalues(Ab, unicycle)
    assert np.all(np.abs(lam.imag) < 1e-9)
    np.testing.assert_allclose(np.sort(lam.real), sorted(PAPER_POLES), atol=0.005)
    roots = np.sort(np.roots(closed_loop_polynomial(Ab, unicycle)).real)
    np.testing.assert_allclose(roots, sorted(PAPER_POLES), atol=0.005)
    # det(lambda I - A_bar) = p(lambda) lambda^8 (eq. 71)
    assert np.sum(np.abs(np.linalg.eigvals(Ab)) < 1e-6) == 8


def test_closed_loop_matches_finite_difference_jacobian(unicycle):
    pd = PD(model=unicycle)
    x0 = unicycle.operating_point(5.0)
    f = lambda x: unicycle.rhs(x, pd(x))  # noqa: E731
    J = np.array([(f(x0 + e) - f(x0 - e)) / 2e-6 for e in np.eye(14) * 1e-6]).T
    Ab = closed_loop_matrix(unicycle, pd, speed=5.0)
    np.testing.assert_allclose(J, Ab, atol=1e-5 * np.max(np.abs(Ab)))
    lam_fd = np.sort(np.linalg.eigvals(J).real)[:6]
    np.testing.assert_allclose(lam_fd, sorted(PAPER_POLES), atol=0.005)


def test_closed_loop_entries_eq_b7_and_polynomial_b9(unicycle):
    rng = np.random.default_rng(5)
    gains = dict(zip(("p_w", "d_w", "p_b", "d_b", "p_s", "d_s"), rng.uniform(1, 40, 6)))
    speed, wb, ws = 4.0, 20.0, -10.0
    Ab = closed_loop_matrix(unicycle, PD(**gains), speed, wb, ws)
    cl = {
        k: float(v)
        for k, v in appendix_b_closed_loop(gains, unicycle.params, speed=speed, omega_b=wb, omega_s=ws).items()
    }
    ol = {k: float(v) for k, v in appendix_b(unicycle.params, speed, wb, ws).items()}
    pos = {
        "A11": (1, 1),
        "A17": (1, 7),
        "A24": (2, 4),
        "A28": (2, 8),
        "A33": (3, 3),
        "A39": (3, 9),
        "A44": (4, 4),
        "A48": (4, 8),
    }
    for key, (i, j) in pos.items():
        assert Ab[i - 1, j - 1] == pytest.approx(cl[key], rel=1e-10), key
    # the reliable coefficients of (B9); the lambda^2 one is garbled in the text
    a = {k: Ab[i - 1, j - 1] for k, (i, j) in pos.items()}
    A13, A14, A31, A34, A41, A43 = (ol[k] for k in ("A13", "A14", "A31", "A34", "A41", "A43"))
    p = closed_loop_polynomial(Ab, unicycle)
    assert p[1] == pytest.approx(-(a["A11"] + a["A33"] + a["A44"]), rel=1e-9)
    c4 = (
        a["A11"] * a["A33"]
        + a["A11"] * a["A44"]
        - A13 * A31
        - A14 * A41
        + a["A33"] * a["A44"]
        - A34 * A43
        - a["A17"]
        - a["A39"]
        - a["A48"]
    )
    assert p[2] == pytest.approx(c4, rel=1e-9)
    c1 = -(a["A11"] * a["A39"] * a["A48"] + a["A17"] * a["A33"] * a["A48"] + a["A17"] * a["A39"] * a["A44"])
    assert p[5] == pytest.approx(c1, rel=1e-9)
    assert p[6] == pytest.approx(-a["A17"] * a["A39"] * a["A48"], rel=1e-9)


def test_pole_placement_round_trips(unicycle):
    Ab = closed_loop_matrix(unicycle, PD(), speed=5.0)
    poles = closed_loop_eigenvalues(Ab, unicycle)
    sols = pd_from_poles(unicycle, poles, speed=5.0)
    assert any(np.allclose(s.gains, PD(model=unicycle).gains, rtol=1e-6) for s in sols)
    back = place_pd(unicycle, poles, speed=5.0, near=PD(14, 14, 29, 14, 14, 14))
    np.testing.assert_allclose(back.gains, PD(model=unicycle).gains, rtol=1e-6)
    request = [-2.0, -3.0, -4.0 + 1.0j, -4.0 - 1.0j, -6.0, -8.0]
    pd = place_pd(unicycle, request, speed=5.0)
    got = closed_loop_eigenvalues(closed_loop_matrix(unicycle, pd, speed=5.0), unicycle)
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(np.array(request)), atol=1e-6)
    # also with spinning flywheels
    pd = place_pd(unicycle, request, speed=3.0, omega_b=20.0, omega_s=15.0)
    got = closed_loop_eigenvalues(closed_loop_matrix(unicycle, pd, 3.0, 20.0, 15.0), unicycle)
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(np.array(request)), atol=1e-6)


def test_margin_and_unreachable_poles(unicycle):
    pd = place_pd(unicycle, margin=1.0, speed=5.0)
    lam = closed_loop_eigenvalues(closed_loop_matrix(unicycle, pd, speed=5.0), unicycle)
    assert np.max(lam.real) <= -1.0 + 1e-6
    # a conjugate pair split from its partner cannot be placed with real gains
    with pytest.raises(InvalidInputError, match="conjugate"):
        place_pd(unicycle, [-1 + 1j, -2, -3, -4, -5, -6], speed=5.0)
    with pytest.raises(InvalidInputError, match="6"):
        place_pd(unicycle, [-1, -2, -3], speed=5.0)
    # repeated poles are placed too (verified on the coefficients of p(lambda))
    pd = place_pd(unicycle, [-3.0] * 6, speed=5.0)
    p = closed_loop_polynomial(closed_loop_matrix(unicycle, pd, speed=5.0), unicycle)
    np.testing.assert_allclose(p, np.poly([-3.0] * 6), rtol=1e-7)


class _NoSteeringMotor(Unicycle):
    """The unicycle with a failed steering motor: M_s has no effect."""

    def jacobian(self, x, u=None):
        A, B = super().jacobian(x, u)
        B[:, 2] = 0.0
        return A, B


def test_unreachable_poles_are_reported():
    model = _NoSteeringMotor()
    with pytest.raises(PolePlacementError, match="cannot reach"):
        pd_from_poles(model, [-1, -2, -3, -4, -5, -6], speed=5.0, starts=8)


def test_full_state_feedback_on_controllable_part(unicycle):
    d = lqr_full_state(unicycle, speed=5.0)
    assert d.controllable_rank == 11 and len(d.uncontrollable_eigenvalues) == 3
    stable = d.closed_loop_eigenvalues[np.abs(d.closed_loop_eigenvalues) > 1e-5]
    assert len(stable) == 11 and np.all(stable.real < 0)
    poles = -np.arange(1.0, 12.0)
    d2 = place_full_state(unicycle, poles, speed=5.0)
    got = np.sort(d2.closed_loop_eigenvalues[np.abs(d2.closed_loop_eigenvalues) > 1e-5].real)
    np.testing.assert_allclose(got, np.sort(poles), rtol=1e-6)
    with pytest.raises(InvalidInputError, match="11"):
        place_full_state(unicycle, -np.arange(1.0, 15.0), speed=5.0)


def test_bad_gains():
    with pytest.raises(InvalidInputError, match="p_w"):
        PD(p_w=float("nan"))
    with pytest.raises(InvalidInputError, match="d_s"):
        PD(d_s="fast")  # type: ignore[arg-type]
