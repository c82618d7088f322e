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
    d = lqr_full_state(unicycle, speed=5.0, include_cyclic=True)  # the whole state, on request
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


# ------------------------------------------- LQR leaves out the cyclic coordinates (issue 22, item 12)
def test_lqr_does_not_feed_back_cyclic_coordinates_by_default(unicycle):
    d = lqr_full_state(unicycle, speed=5.0)
    cyclic = [unicycle.state_index(c) for c in unicycle.cyclic_coordinates]
    assert set(unicycle.cyclic_coordinates) == {"psi", "x_G", "y_G", "phi", "alpha", "beta"}
    assert np.all(d.K[:, cyclic] == 0.0)  # exactly: no sensor measures them
    assert d.feedback_states == ("sigma1", "sigma2", "sigma3", "sigma4", "sigma5", "sigma6", "theta", "gamma")
    # the reduced system (8 states) has a 7-dimensional controllable part; its 8th mode is the
    # conserved vertical angular momentum (tilt, yaw rate and steering flywheel rate), at zero
    assert d.controllable_rank == 7 and np.abs(d.uncontrollable_eigenvalues).max() < 1e-9
    lam = d.closed_loop_eigenvalues
    moving = lam[np.abs(lam) > 1e-6]
    assert len(moving) == 7 and np.all(moving.real < -1.0)
    # the opt-in: every cyclic coordinate, or the named ones
    assert np.any(lqr_full_state(unicycle, speed=5.0, include_cyclic=True).K[:, cyclic] != 0.0)
    heading = lqr_full_state(unicycle, speed=5.0, include_cyclic=("psi",))
    assert heading.feedback_states[-1] == "psi" and np.all(heading.K[:, cyclic[1:]] == 0.0)
    with pytest.raises(InvalidInputError, match="'theta', which is not a cyclic coordinate"):
        lqr_full_state(unicycle, speed=5.0, include_cyclic=("theta",))
    with pytest.raises(InvalidInputError, match="include_cyclic='psi'"):
        lqr_full_state(unicycle, speed=5.0, include_cyclic="psi")  # type: ignore[arg-type]


def test_default_lqr_keeps_table3_set2_up_where_the_whole_state_design_falls(unicycle):
    """From Table 3 set 2 (8 degrees each) the default LQR comes back upright and straight, the
    conserved vertical angular momentum held by the steering flywheel; feeding back the cyclic
    coordinates (the old default) regulates the position and wheel angle of a unicycle running
    at 5 m/s to those of the operating point, and falls within 3 s, spinning in yaw."""
    from appell.scenario import load_scenario
    from appell.simulate import simulate

    _, x0, _ = load_scenario("table3-set2").build()
    design = lqr_full_state(unicycle, speed=5.0)
    sol = simulate(unicycle, x0, 20.0, 1e-3, controller=design.controller, method="rk4")
    assert sol.status == "finished"
    end = sol.x[-1]
    i = unicycle.state_index
    assert abs(end[i("theta")]) < 1e-9 and abs(end[i("gamma")]) < 1e-9
    assert abs(sol.meta["derived"]["psi_dot"][-1]) < 1e-9  # no turn, no spin in yaw
    assert end[i("sigma2")] == pytest.approx(x0[i("sigma2")], rel=1e-6)  # at the operating speed
    # the steering flywheel stores the momentum: linearly w.x is conserved, here 0.14 rad of tilt
    # (and psi) become 8.45 rad/s of flywheel rate
    assert end[i("sigma6")] == pytest.approx(8.45, abs=0.01)
    whole = lqr_full_state(unicycle, speed=5.0, include_cyclic=True).controller
    fell = simulate(unicycle, x0, 8.0, 1e-3, controller=whole, method="rk4")
    assert fell.status == "fell" and fell.t[-1] < 3.0
    assert abs(fell.meta["derived"]["psi_dot"][-1]) > 10.0


def test_readme_placements_in_the_nonlinear_run_from_table3_set2(unicycle):
    """The README's claims: fast flywheel-rate poles stay up from set 2; -6, -8 hold set 1 only."""
    from appell.scenario import load_scenario
    from appell.simulate import simulate

    placed = place_pd(unicycle, [-2, -3, -4 + 1j, -4 - 1j, -100, -400], speed=5.0)
    slow = place_pd(unicycle, [-2, -3, -4 + 1j, -4 - 1j, -6, -8], speed=5.0)
    robust = place_pd(unicycle, margin=1.0, speed=5.0)
    np.testing.assert_allclose(placed.gains, [31.43, 12.69, 51.51, 9.56, 33.35, 14.86], atol=6e-3)
    np.testing.assert_allclose(slow.gains[3:], [-8.55, 0.52, 0.86], atol=6e-3)
    for c in (placed, slow, robust):  # all linearly stable
        assert max(closed_loop_eigenvalues(closed_loop_matrix(unicycle, c, 5.0), unicycle).real) < -0.9
    _, set1, _ = load_scenario("table3-set1").build()
    _, set2, _ = load_scenario("table3-set2").build()
    run = lambda c, x0: simulate(unicycle, x0, 20.0, 1e-3, controller=c, method="rk4")  # noqa: E731
    up = run(placed, set2)
    assert up.status == "finished" and np.max(np.abs(up["theta"][-1000:])) < 1e-6
    assert run(slow, set1).status == "finished"
    down = run(slow, set2)
    assert down.status == "fell" and down.t[-1] < 1.0
    assert run(robust, set2).status == "fell"
