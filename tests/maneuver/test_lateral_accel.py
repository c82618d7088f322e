"""The lateral acceleration a path run reports is the mass centre's (issue #22, item 12)."""

from __future__ import annotations

import numpy as np
import pytest

from appell.maneuver import lateral_acceleration
from appell.scenario import load_scenario


@pytest.fixture(scope="module")
def figure_eight():
    sc = load_scenario("figure-eight")
    model, _, _ = sc.build()
    sol = sc.run()
    return model, sol, sc.reference()


def _mass_centre_positions(model, x: np.ndarray) -> np.ndarray:
    """Independent: the mass centre sum(m_i r_i) / M of the bodies of the symbolic model (sympy)."""
    import sympy as sm
    import sympy.physics.mechanics as me

    from appell.models.unicycle import unicycle_mechanics

    psyms = {p.name: sm.Symbol(p.name) for p in model.parameters} | {"g": sm.Symbol("g")}
    mech = unicycle_mechanics(psyms)
    total = sum(b.mass for b in mech.bodies)
    r = sum((b.mass * b.masscenter.pos_from(mech.origin) for b in mech.bodies), me.Vector(0)) / total
    q = list(mech.q)
    subs = {psyms[k]: v for k, v in model.params.items() if k in psyms}
    exprs = [r.dot(mech.F0.x).subs(subs), r.dot(mech.F0.y).subs(subs)]
    f = sm.lambdify(q, exprs, "numpy")
    names = list(model.state_names)
    cols = [np.asarray(x)[:, names.index(str(s).replace("(t)", ""))] for s in q]
    return np.stack(f(*cols), axis=-1)


def _lateral_acceleration_from_positions(sol, pos: np.ndarray) -> np.ndarray:
    """Independent estimate: second differences of saved positions (every 1 ms)."""
    t = np.asarray(sol.t)
    vx, vy = np.gradient(pos[:, 0], t), np.gradient(pos[:, 1], t)
    ax, ay = np.gradient(vx, t), np.gradient(vy, t)
    return (vx * ay - vy * ax) / np.hypot(vx, vy)


def test_steady_circle_agrees_with_v2_over_rho(figure_eight):
    model, sol, _ = figure_eight
    t = np.asarray(sol.t)
    a = lateral_acceleration(model, np.asarray(sol.x), np.asarray(sol.u))
    # first circle (radius 5 m, 3 m/s, turning left) after the start-up, before the crossing
    steady = (t > 3.0) & (t < 9.0)
    assert np.all(np.abs(a[steady] - 3.0**2 / 5.0) < 0.02 * 1.8)
    pm = sol.meta["path_metrics"]
    assert pm["max_path_lateral_accel"] == pytest.approx(3.0**2 / 5.0, rel=1e-9)


def test_reported_peak_is_the_mass_centre_acceleration(figure_eight):
    model, sol, _ = figure_eight
    pm = sol.meta["path_metrics"]
    independent = _lateral_acceleration_from_positions(sol, _mass_centre_positions(model, np.asarray(sol.x)))[2:-2]
    assert pm["max_lateral_accel"] == pytest.approx(np.max(np.abs(independent)), rel=0.02)
    # the wheel centre G swings more than the mass centre in the transients (issue #22 review)
    names = list(sol.state_names)
    g_pos = np.asarray(sol.x)[:, [names.index("x_G"), names.index("y_G")]]
    wheel_centre = _lateral_acceleration_from_positions(sol, g_pos)[2:-2]
    assert np.max(np.abs(wheel_centre)) > 1.3 * pm["max_lateral_accel"]
    # speed times yaw rate (what was reported before) is not an acceleration in the transient
    f = model.rhs(np.asarray(sol.x), np.asarray(sol.u))
    names = list(sol.state_names)
    v_psi = np.hypot(f[:, names.index("x_G")], f[:, names.index("y_G")]) * f[:, names.index("psi")]
    assert np.max(np.abs(v_psi)) > 1.5 * pm["max_lateral_accel"]


def test_independent_of_the_sampling(figure_eight):
    model, sol, _ = figure_eight
    x, u = np.asarray(sol.x), np.asarray(sol.u)
    every = lateral_acceleration(model, x, u)
    tenth = lateral_acceleration(model, x[::10], u[::10])
    np.testing.assert_allclose(tenth, every[::10], rtol=1e-6, atol=1e-6)


def test_mass_centre_acceleration_is_the_tyre_force_over_the_mass():
    """Newton for the whole system: M a_C = F_x x1 + F_y y1, the tyre model's own contact force."""
    from appell.control.pd import PD
    from appell.maneuver.metrics import mass_centre_acceleration
    from appell.models.tyre_unicycle import MagicFormulaTyreUnicycle
    from appell.simulate import simulate

    model = MagicFormulaTyreUnicycle()
    x0 = model.operating_point(speed=3.0)
    for name, deg in (("theta", 6.0), ("gamma", 4.0), ("psi", 5.0)):
        x0[model.state_index(name)] = np.radians(deg)
    sol = simulate(model, x0, 1.0, 1e-3, controller=PD())
    x, u = np.asarray(sol.x), np.asarray(sol.u)
    acc = mass_centre_acceleration(model, x, u)
    cols = model.derived_columns(x, u)
    psi = x[:, model.state_index("psi")]
    force = np.stack(
        [cols["F_x"] * np.cos(psi) - cols["F_y"] * np.sin(psi), cols["F_x"] * np.sin(psi) + cols["F_y"] * np.cos(psi)],
        axis=-1,
    )
    mass = sum(model.params[k] for k in ("m_w", "m", "m_b", "m_s"))
    assert np.max(np.abs(force)) > 1.0  # the run turns and brakes: the check is not of zeros
    np.testing.assert_allclose(mass * acc, force, atol=1e-5 * np.max(np.abs(force)))
