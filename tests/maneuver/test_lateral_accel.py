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


def _g_lateral_acceleration_from_positions(sol) -> np.ndarray:
    """Independent estimate: second differences of the saved x_G, y_G (every 1 ms)."""
    t = np.asarray(sol.t)
    names = list(sol.state_names)
    xg, yg = (np.asarray(sol.x)[:, names.index(k)] for k in ("x_G", "y_G"))
    vx, vy = np.gradient(xg, t), np.gradient(yg, t)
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
    independent = _g_lateral_acceleration_from_positions(sol)[2:-2]
    assert pm["max_lateral_accel"] == pytest.approx(np.max(np.abs(independent)), rel=0.02)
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
