"""Path following (issue #13, items 3-5): the compiled gain-scheduled LQR on the shipped routes.

The done-when checks compute everything from the saved trajectory: the contact point from
the states (eq. 8), the gates by segment crossing, the closure by distance to the start.
"""

from __future__ import annotations

import re
from pathlib import Path as FsPath

import numpy as np
import pytest

from appell.control.pathfollow import PathFollower, limits_arrays, start_state
from appell.errors import InvalidInputError
from appell.maneuver import contact_point, gates_passed, route
from appell.maneuver.follow import follow
from appell.maneuver.metrics import saturation_fractions
from appell.models.unicycle import Unicycle
from appell.simulate import simulate

LIMIT = 5.0  # N m per motor, the torque limit


@pytest.fixture(scope="module")
def model() -> Unicycle:
    return Unicycle()


@pytest.fixture(scope="module")
def lane_change(model):
    return follow(model, "iso_lane_change", torque_limit=LIMIT, flywheel_rate_limit=300.0)


def test_limits_arrays(model):
    tl, rl, flag = limits_arrays(model, {"M_s": 2.0}, 100.0)
    assert tl[2] == 2.0 and np.isinf(tl[0]) and np.isinf(tl[1])
    assert flag.tolist() == [0.0, 1.0, 1.0] and rl[1] == 100.0
    with pytest.raises(InvalidInputError, match="M_x"):
        limits_arrays(model, {"M_x": 1.0})
    with pytest.raises(InvalidInputError, match="positive"):
        limits_arrays(model, -1.0)
    with pytest.raises(InvalidInputError, match="M_w"):
        limits_arrays(model, None, {"M_w": 10.0})  # the wheel motor has no flywheel


def test_saturation_fractions():
    u = np.array([[5.0, 0.0], [-5.0, 1.0], [1.0, 1.0], [0.0, 2.0]])
    assert saturation_fractions(u, [5.0, np.inf]).tolist() == [0.5, 0.0]


def test_start_state_puts_contact_point_on_path(model):
    rt = route("figure_eight")
    x0 = start_state(model, rt.path, 3.0)
    xp, yp = contact_point(model, x0)
    assert abs(xp) < 1e-12 and abs(yp) < 1e-12
    assert x0[model.state_names.index("theta")] < -0.1  # leaning into the left turn


@pytest.mark.slow
def test_kernel_matches_python_reference(model):
    """The compiled kernel and the same source run as Python give the same run."""
    rt = route("figure_eight")
    ctrl = PathFollower(rt.path, rt.speed, torque_limit=LIMIT).bind(model)
    x0 = start_state(model, rt.path, 3.0, lateral=0.05)
    a = simulate(model, x0, 0.2, 1e-3, controller=ctrl, method="rk4")
    b = simulate(model, x0, 0.2, 1e-3, controller=ctrl, method="rk4-python")
    assert a.meta["backend"] != b.meta["backend"]
    assert np.max(np.abs(a.u)) > 0.01  # the lateral offset is being corrected
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a.x[-1], b.x[-1], rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_lane_change_passes_every_gate(model, lane_change):
    sol, metrics = lane_change
    rt = route("iso_lane_change")
    assert sol.status == "finished"
    assert np.max(np.abs(sol.u)) <= LIMIT + 1e-12
    xp, yp = contact_point(model, sol.x)  # from the saved trajectory only
    passed = gates_passed(rt, xp, yp)
    assert len(passed) == 6 and all(passed), passed
    assert metrics["all_gates_passed"]
    # the same run without feedback on the path misses the gates (the check can fail)
    assert not all(gates_passed(rt, xp, yp + 0.5))


@pytest.mark.slow
def test_figure_eight_closes(model):
    sol, metrics = follow(model, "figure_eight", torque_limit=LIMIT, flywheel_rate_limit=300.0)
    rt = route("figure_eight")
    assert sol.status == "finished"
    assert np.max(np.abs(sol.u)) <= LIMIT + 1e-12
    xp, yp = contact_point(model, sol.x)
    late = sol.t >= 0.75 * rt.speed.duration
    closure = np.min(np.hypot(xp[late], yp[late]))  # the path starts and ends at the origin
    assert closure < 0.1
    assert metrics["closure_error"] == pytest.approx(closure)
    assert metrics["max_cross_track"] < 0.5


@pytest.mark.slow
def test_delivery_route_finishes(model):
    sol, metrics = follow(model, "delivery", torque_limit=LIMIT, flywheel_rate_limit=300.0)
    assert sol.status == "finished"
    assert np.max(np.abs(sol.u)) <= LIMIT + 1e-12
    xp, yp = contact_point(model, sol.x)
    end = route("delivery").path.pose(route("delivery").path.length)
    closest = np.min(np.hypot(xp - end[0], yp - end[1]))
    assert closest < 0.5, closest  # it got to the last stop
    assert set(metrics["saturation_fraction"]) == {"M_w", "M_b", "M_s"}


@pytest.mark.slow
def test_flywheel_speed_limit_holds(model, lane_change):
    _sol_free, met_free = lane_change
    limit = 4.0
    assert max(met_free["peak_flywheel_rate"].values()) > 2 * limit
    sol, _met = follow(model, "iso_lane_change", torque_limit=LIMIT, flywheel_rate_limit=limit)
    rates = model.rhs(sol.x, sol.u)[:, [model.state_names.index("alpha"), model.state_names.index("beta")]]
    torques = sol.u[:, 1:]  # M_b, M_s drive alpha, beta
    at_top = np.abs(rates) >= limit
    assert at_top.any()  # the limit was reached
    # a motor at its top speed never pushes its flywheel further (the body may still drive it)
    assert np.all(torques[at_top] * np.sign(rates[at_top]) <= 1e-12)
    assert np.max(np.abs(rates)) < max(met_free["peak_flywheel_rate"].values())
    assert sol.status == "finished"


def test_control_layer_has_no_model_names():
    """The issue #11 rule: no unicycle names in the control layer's path follower."""
    src = (FsPath(__file__).parents[2] / "src/appell/control/pathfollow.py").read_text()
    for word in ("Unicycle", "theta", "gamma", "TABLE_2", '"R"', "alpha", "beta"):
        assert not re.search(rf"\b{re.escape(word)}\b" if word[0].isalpha() else re.escape(word), src), word


@pytest.mark.slow
def test_clothoid_entry_finishes(model):
    sol, metrics = follow(model, "clothoid_entry", torque_limit=LIMIT, flywheel_rate_limit=300.0)
    assert sol.status == "finished"
    assert np.max(np.abs(sol.u)) <= LIMIT + 1e-12
    assert metrics["max_cross_track"] < 0.5
    # in the steady turn the lean is that of the trim (about 15 degrees into the turn)
    end = route("clothoid_entry").speed.duration  # then the run-out continues straight
    late = (sol.t > end - 3.0) & (sol.t < end - 0.5)
    theta = sol.x[late, model.state_names.index("theta")]
    assert np.degrees(np.mean(theta)) == pytest.approx(-15.0, abs=2.0)
