"""Steady turns of the unicycle and the rolling disc (issue #13, item 1).

The lean angles are checked against an independent Newton–Euler moment balance about
the contact point, derived by hand below (not from the Appell equations), and the
rolling disc against the classical thin-disc relation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from appell.control import PD
from appell.errors import InvalidInputError
from appell.maneuver import (
    TurnSpec,
    lean_figure,
    reduced_linearization,
    reduced_state_names,
    steady_turn,
    trim_family,
    turn_spec,
    turn_stability,
)
from appell.models.rolling_disc import RollingDisc
from appell.models.unicycle import TABLE_2


@pytest.fixture(scope="module")
def disc():
    model = RollingDisc()
    model.rhs(model.operating_point(1.0))
    return model


def roll_balance_lean(p: dict[str, float], v: float, rho: float, omega_s: float = 0.0) -> float:
    """Lean theta* of the unicycle's steady turn from the moment balance about the contact point.

    Newton–Euler for a steady motion, independent of the Appell equations: with the pitch
    gamma = 0 and the flywheels at rest relative to the body (except the steering
    flywheel spin ``omega_s``), every body's angular momentum ``H_i`` about its centre is
    constant in the yawing frame F1, so ``dH_i/dt = Omega z1 x H_i``; every mass centre at
    distance ``d_i`` from the contact point P along the wheel plane's axis
    ``z2 = (0, -sin theta, cos theta)`` (in F1) moves on a horizontal circle about the
    centre C = G + rho y1 with acceleration ``Omega^2 (rho + (d_i - R) sin theta) y1``.
    The contact force has no moment about P, so the x1 (roll) component of

        sum_i (r_i - P) x m_i g_vec = sum_i [(r_i - P) x m_i a_i + Omega z1 x H_i]

    reads ``sum m_i g d_i s = -sum m_i d_i c Omega^2 (rho + (d_i - R) s) - Omega H_y1``
    with ``s, c = sin, cos theta`` and ``H_y1 = c H_y2 - s H_z2`` (components in F2).
    """
    R, h, g = p["R"], p["h"], p["g"]
    m_top = p["m"] + p["m_b"] + p["m_s"]
    omega = v / rho
    I_wa, I_wd = p["m_w"] * R**2 / 2, p["m_w"] * R**2 / 4
    I_b4 = p["m_b"] * p["r_b"] ** 2 / 4
    I_s4, I_s2 = p["m_s"] * p["r_s"] ** 2 / 4, p["m_s"] * p["r_s"] ** 2 / 2

    def balance(theta: float) -> float:
        s, c = math.sin(theta), math.cos(theta)
        # angular momenta in F2 (y2, z2 components); the x2 components vanish
        wheel = (I_wa * v / R, I_wd * omega * c)  # wheel spin v/R about y2 (eq. 19: x_G' = R sigma2)
        body = (p["J_y"] * omega * s, p["J_z"] * omega * c)  # body rotates at Omega z1
        balance_fw = (I_b4 * omega * s, I_b4 * omega * c)  # locked to the body
        steer = (I_s4 * omega * s, I_s2 * (omega_s + omega * c))
        H_y2 = wheel[0] + body[0] + balance_fw[0] + steer[0]
        H_z2 = wheel[1] + body[1] + balance_fw[1] + steer[1]
        H_y1 = c * H_y2 - s * H_z2
        lhs = g * s * (p["m_w"] * R + m_top * (R + h))
        inertial = -c * omega**2 * (p["m_w"] * R * rho + m_top * (R + h) * (rho + h * s))
        return lhs - inertial + omega * H_y1

    sign = -1.0 if rho > 0 else 1.0  # a left turn leans to theta < 0
    return brentq(balance, sign * 1e-9, sign * (math.pi / 2 - 1e-6), xtol=1e-15, rtol=1e-15)


def test_cyclic_coordinates_drop_out(unicycle, disc):
    """sigma' and the non-cyclic kinematic rows do not depend on the cyclic coordinates."""
    rng = np.random.default_rng(7)
    for model in (unicycle, disc):
        cyc = [model.state_index(c) for c in model.cyclic_coordinates]
        nc = [i for i in range(model.n_states) if i not in cyc]
        for _ in range(5):
            x = rng.uniform(-1.0, 1.0, model.n_states)
            u = rng.uniform(-1.0, 1.0, model.n_inputs)
            y = x.copy()
            y[cyc] = rng.uniform(-10.0, 10.0, len(cyc))
            np.testing.assert_allclose(model.rhs(y, u)[nc], model.rhs(x, u)[nc], rtol=1e-12, atol=1e-12)
            A, _ = model.jacobian(x, u)
            assert np.max(np.abs(A[np.ix_(nc, cyc)])) < 1e-12


@pytest.mark.parametrize(
    ("v", "rho", "omega_s"),
    [(5.0, 10.0, 0.0), (5.0, -10.0, 0.0), (2.0, 3.0, 0.0), (8.0, 25.0, 0.0), (5.0, 10.0, 60.0), (5.0, 10.0, -60.0)],
)
def test_lean_matches_moment_balance(unicycle, v, rho, omega_s):
    trim = steady_turn(unicycle, v, rho, omega_s)
    expected = roll_balance_lean(TABLE_2, v, rho, omega_s)
    assert math.degrees(abs(trim.lean - expected)) < 1e-6
    assert trim.residual < 1e-9
    # the turn is held by the lean alone: no torque, no pitch (eq. 52)
    assert np.max(np.abs(trim.inputs)) < 1e-9
    assert abs(trim.pitch) < 1e-9
    R = TABLE_2["R"]
    s = trim.state
    assert s[1] == pytest.approx(v / R, rel=1e-12)  # speed of G is R sigma2 (eq. 19)
    assert s[2] == pytest.approx(v / rho * math.cos(trim.lean), rel=1e-10)  # psi' = sigma3 / cos(theta)
    assert s[3] == pytest.approx(v / rho * math.sin(trim.lean), rel=1e-10)  # gamma' = 0
    assert trim.yaw_rate == pytest.approx(v / rho, rel=1e-12)
    assert trim.radius == pytest.approx(rho, rel=1e-12)


@pytest.mark.parametrize(("v", "rho", "omega_s"), [(5.0, 10.0, 0.0), (3.0, -4.0, 40.0)])
def test_lean_matches_the_symbolic_balance(unicycle, v, rho, omega_s):
    """Second check: the Appell equations (51) from ``Unicycle.symbolic()`` at the steady turn.

    With ``sigma' = 0`` the equations ``M sigma' = F`` reduce to ``F = 0``; substituting
    sigma1 = sigma5 = 0, sigma2 = v/R, sigma3 = Omega cos(theta), sigma4 = Omega sin(theta),
    sigma6 = omega_s + Omega cos(theta), gamma = 0 and zero torques leaves scalar equations
    in theta, solved at 30 digits with sympy/mpmath.
    """
    import sympy as sm

    sym = unicycle.symbolic()
    p = {sym.symbol(k): val for k, val in TABLE_2.items()}
    th = sym.symbol("theta")
    omega = v / rho
    subs = {
        sym.symbol("sigma1"): 0,
        sym.symbol("sigma2"): sm.Float(v) / sm.Float(TABLE_2["R"]),
        sym.symbol("sigma3"): omega * sm.cos(th),
        sym.symbol("sigma4"): omega * sm.sin(th),
        sym.symbol("sigma5"): 0,
        sym.symbol("sigma6"): omega_s + omega * sm.cos(th),
        sym.symbol("gamma"): 0,
        **{u: 0 for u in sym.inputs},
        **p,
    }
    F = [sm.sympify(sm.sympify(f).xreplace(subs)) for f in sym.forcing]
    assert all(f.free_symbols <= {th} for f in F)
    roll = F[0]  # the sigma1 (= theta') equation: the roll balance
    guess = steady_turn(unicycle, v, rho, omega_s).lean
    theta = float(sm.nsolve(roll, th, guess, prec=30))
    for f in F:  # gamma = 0 and zero torques balance every equation
        assert abs(float(f.subs(th, theta))) < 1e-12
    assert math.degrees(abs(theta - guess)) < 1e-6
    assert math.degrees(abs(theta - roll_balance_lean(TABLE_2, v, rho, omega_s))) < 1e-6


def test_lean_at_5_m_s_on_10_m_circle(unicycle):
    trim = steady_turn(unicycle, 5.0, 10.0)
    lean = math.degrees(trim.lean)
    point_mass = math.degrees(math.atan(5.0**2 / (TABLE_2["g"] * 10.0)))
    assert point_mass == pytest.approx(14.30, abs=0.01)
    assert -lean == pytest.approx(15.0, abs=0.05)  # about 15 degrees into the turn
    assert -lean > point_mass + 0.5  # clearly more than the point-mass estimate
    assert trim.lean < 0  # a left turn leans to theta* < 0
    right = steady_turn(unicycle, 5.0, -10.0)
    assert right.lean == pytest.approx(-trim.lean, rel=1e-12)
    assert trim.centre == pytest.approx((0.0, 10.0), abs=1e-9)


def test_spinning_steering_flywheel_changes_the_lean(unicycle):
    base = steady_turn(unicycle, 5.0, 10.0).lean
    plus = steady_turn(unicycle, 5.0, 10.0, omega_s=60.0).lean
    minus = steady_turn(unicycle, 5.0, 10.0, omega_s=-60.0).lean
    assert math.degrees(abs(plus - base)) > 0.05
    assert (plus - base) * (minus - base) < 0  # opposite spins shift it opposite ways


def test_spinning_balancing_flywheel_admits_no_steady_turn(unicycle):
    """Its spin about x3 turns with the yaw: a pitch moment Omega H_x that gravity can only
    balance by moving the mass centre ahead of the contact point, which then needs a yaw
    moment about P that no contact force provides. The straight run still exists."""
    straight = steady_turn(unicycle, 5.0, math.inf, omega_b=20.0)
    assert straight.state[4] == pytest.approx(20.0)
    with pytest.raises(InvalidInputError, match="omega_b=20"):
        steady_turn(unicycle, 5.0, 10.0, omega_b=20.0)


def test_trim_held_open_loop_keeps_g_on_its_circle(unicycle):
    from appell.simulate import simulate

    trim = steady_turn(unicycle, 5.0, 10.0)
    sol = simulate(unicycle, trim.state, 2.0, 1e-3, method="rk4-python", u=trim.inputs)
    ix, iy = unicycle.state_index("x_G"), unicycle.state_index("y_G")
    r = np.hypot(sol.x[:, ix] - trim.centre[0], sol.x[:, iy] - trim.centre[1])
    assert np.max(np.abs(r - 10.0)) < 1e-6
    # it went a fair way round (5 m/s for 2 s on a 10 m circle: 1 rad)
    assert sol.x[-1, unicycle.state_index("psi")] == pytest.approx(1.0, abs=1e-6)
    assert np.max(np.abs(sol.x - trim.state_at(sol.t))) < 1e-6


def test_contact_point_follows_its_circle_with_zero_frenet_errors(unicycle):
    from appell.maneuver import Arc, Path, contact_point, frenet
    from appell.simulate import simulate

    trim = steady_turn(unicycle, 5.0, 10.0)
    R = TABLE_2["R"]
    assert trim.contact_radius == pytest.approx(10.0 - R * math.sin(trim.lean), rel=1e-12)  # outside G's circle
    x0, y0 = contact_point(unicycle, trim.state)
    assert (float(x0), float(y0)) == pytest.approx((0.0, R * math.sin(trim.lean)), abs=1e-15)
    path = Path([Arc(trim.contact_radius, 12.0)], start=(float(x0), float(y0)), heading=0.0)
    sol = simulate(unicycle, trim.state, 2.0, 1e-3, method="rk4-python", u=trim.inputs, save_every=10)
    xp, yp = contact_point(unicycle, sol.x)
    s, e_y, e_psi = frenet(path, xp, yp, sol.x[:, unicycle.state_index("psi")])
    assert np.max(np.abs(e_y)) < 1e-6 and np.max(np.abs(e_psi)) < 1e-6
    np.testing.assert_allclose(s, trim.contact_radius * trim.yaw_rate * sol.t, atol=1e-6)


def test_continuation_reaches_the_straight_run(unicycle):
    fam = trim_family(unicycle, 5.0, [20.0, 10.0, 5.0], min_radius=4.0)
    assert fam.curvature[0] == 0.0
    assert abs(fam.lean[0]) < 1e-12  # the straight run of eq. 57
    assert np.all(np.diff(fam.curvature) > 0)
    assert np.all(np.diff(fam.lean) < 0)  # leans further as the turn tightens
    assert fam.curvature[-1] >= 1 / 4.0
    for trim, rho in zip(fam.trims, [20.0, 10.0, 5.0]):
        direct = steady_turn(unicycle, 5.0, rho)
        assert trim.radius == pytest.approx(rho, rel=1e-12)
        assert trim.lean == pytest.approx(direct.lean, abs=1e-12)
    right = trim_family(unicycle, 5.0, [-10.0])
    assert right.curvature[-1] < 0 and right.trims[0].lean == pytest.approx(-fam.trims[1].lean, abs=1e-12)
    # towards the straight run the lean vanishes like the curvature
    small = fam.curvature[1:4]
    assert np.all(np.abs(fam.lean[1:4]) < 2.0 * small / fam.curvature[-1] * abs(fam.lean[-1]) + 1e-12)


def test_straight_run_is_the_operating_point(unicycle):
    trim = steady_turn(unicycle, 5.0, math.inf)
    np.testing.assert_allclose(trim.state, unicycle.operating_point(5.0), atol=1e-12)
    assert trim.curvature == 0.0
    assert math.isinf(trim.radius)


def test_pd_with_turn_references_is_unstable(unicycle):
    """The PD law of eq. 68 with references theta* and psi = Omega t, linearized in the turn."""
    trim = steady_turn(unicycle, 5.0, 10.0)
    keep = ("psi",)  # psi - Omega t: the yaw error the law feeds back
    A, B = reduced_linearization(unicycle, trim, keep=keep)
    idx = [unicycle.state_index(s) for s in reduced_state_names(unicycle, keep)]
    K = PD().bind(unicycle).jacobian(trim.state)[:, idx]  # references shift the law, not its Jacobian
    w = np.linalg.eigvals(A + B @ K)
    assert np.min(np.abs(w - (0.29 + 0.80j))) < 0.01
    assert np.min(np.abs(w - (0.29 - 0.80j))) < 0.01
    assert np.max(w.real) > 0.25
    # the same law stabilises the straight run (seed paper, section 4)
    straight = steady_turn(unicycle, 5.0, math.inf)
    A0, B0 = reduced_linearization(unicycle, straight, keep=keep)
    w0 = np.linalg.eigvals(A0 + B0 @ PD().bind(unicycle).jacobian(straight.state)[:, idx])
    w0 = w0[np.abs(w0) > 1e-9]
    assert np.max(w0.real) < 0


def test_open_loop_turn_spectrum(unicycle):
    trim = steady_turn(unicycle, 5.0, 10.0)
    w = turn_stability(unicycle, trim)
    assert w.shape == (8,)
    assert w[0].real > 1.0  # the pitch is unstable without control (as in the straight run)
    assert np.sum(np.abs(w) < 1e-9) >= 2  # flywheel rates sigma5, sigma6 (eq. 52)


@pytest.mark.parametrize("v", [2.0, 5.0])
def test_vertical_angular_momentum_is_not_controllable(unicycle, v):
    """A left null vector of [A B] at the straight run: a linear invariant no torque changes.

    It weighs the yaw rate ``sigma3``, the steering flywheel ``sigma6`` and the lean (whose
    tilt turns the wheel's spin momentum vertical): the vertical angular momentum. In a
    turn the invariant is broken at second order in the curvature.
    """
    A, B = reduced_linearization(unicycle, steady_turn(unicycle, v, math.inf))
    M = np.hstack([A, B])
    s = np.linalg.svd(M, compute_uv=False)
    assert s[-1] < 1e-12 * s[0]
    assert s[-2] > 1e-3 * s[0]  # exactly one invariant
    w = np.linalg.svd(M.T)[2][-1]
    names = reduced_state_names(unicycle)
    for name in ("sigma3", "sigma6", "theta"):
        assert abs(w[names.index(name)]) > 1e-3
    for name in ("sigma1", "sigma2", "sigma4", "sigma5", "gamma"):
        assert abs(w[names.index(name)]) < 1e-9
    A1, B1 = reduced_linearization(unicycle, steady_turn(unicycle, v, 10.0))
    s1 = np.linalg.svd(np.hstack([A1, B1]), compute_uv=False)
    assert s1[-1] > 1e-8 * s1[0]


def thin_disc_lean(v: float, rho: float, R: float, g: float) -> float:
    """Classical steady motion of a thin disc (Routh, *Advanced Rigid Dynamics*, art. 244).

    With the centre on a circle of radius ``rho`` at speed ``v`` and the lean ``phi`` from
    the vertical into the turn: ``g tan(phi) = (v^2 / rho) (3/2 + R sin(phi) / (4 rho))``
    (the factor 3/2 = 1 + 1/2 is the centripetal plus the gyroscopic term of the spin
    ``v / R`` with axial inertia ``m R^2 / 2``; the last term is that of the yaw).
    """
    return brentq(
        lambda phi: g * math.tan(phi) - v**2 / rho * (1.5 + R * math.sin(phi) / (4 * rho)),
        0.0,
        math.pi / 2 - 1e-9,
        xtol=1e-15,
        rtol=1e-15,
    )


@pytest.mark.parametrize(("v", "rho"), [(2.0, 3.0), (1.0, 0.5), (3.0, 20.0)])
def test_rolling_disc_matches_thin_disc_formula(disc, v, rho):
    trim = steady_turn(disc, v, rho)
    phi = thin_disc_lean(v, rho, disc.params["R"], disc.params["g"])
    assert math.degrees(abs(-trim.lean - phi)) < 1e-6
    assert trim.residual < 1e-9
    assert math.isnan(trim.pitch)


def test_turn_spec_defaults_and_hooks(unicycle, disc):
    assert turn_spec(unicycle).rates == {"omega_b": "alpha", "omega_s": "beta"}
    assert turn_spec(disc).position == ("x", "y")

    class Hooked(RollingDisc):
        turn_spec = TurnSpec(lean="theta", heading="psi", position=("x", "y"))

    assert turn_spec(Hooked()) is Hooked.turn_spec

    class Renamed(RollingDisc):
        name = "renamed_disc"

    renamed = Renamed()
    spec = turn_spec(renamed)  # generic default from the protocol
    assert (spec.lean, spec.heading, spec.position) == ("theta", "psi", ("x", "y"))
    # and it solves the same steady turn as the shipped table's entry
    assert steady_turn(renamed, 2.0, 3.0).lean == pytest.approx(steady_turn(disc, 2.0, 3.0).lean, abs=1e-12)


def test_domain_errors(unicycle, disc):
    with pytest.raises(InvalidInputError, match="radius=0"):
        steady_turn(unicycle, 5.0, 0.0)
    with pytest.raises(InvalidInputError, match="speed=0"):
        steady_turn(unicycle, 0.0, 10.0)
    with pytest.raises(InvalidInputError, match="omega_s=3"):
        steady_turn(disc, 1.0, 2.0, omega_s=3.0)
    with pytest.raises(InvalidInputError, match="omega_x"):
        steady_turn(unicycle, 5.0, 10.0, omega_x=1.0)
    with pytest.raises(InvalidInputError, match="mix left"):
        trim_family(unicycle, 5.0, [10.0, -10.0])


def test_lean_figure(unicycle):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = lean_figure(unicycle, [1.0, 3.0, 5.0], [10.0, 20.0])
    ax = fig.axes[0]
    assert "m/s" in ax.get_xlabel() and "deg" in ax.get_ylabel()
    y = ax.lines[0].get_ydata()
    assert y[-1] == pytest.approx(-math.degrees(steady_turn(unicycle, 5.0, 10.0).lean), abs=1e-9)
    plt.close(fig)
