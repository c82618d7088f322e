"""Scenario files with ``[path]`` and actuator ``[limits]`` (issue #13, items 4-6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.control import PD
from appell.control.limits import Saturated
from appell.errors import ScenarioError
from appell.maneuver import contact_point, gates_passed, route
from appell.models.unicycle import Unicycle
from appell.scenario import Scenario, load_scenario, shipped_scenarios
from appell.simulate import simulate

PATH_SCENARIOS = ("lane-change", "figure-eight", "clothoid-entry", "delivery")


def _load(data: dict) -> Scenario:
    return Scenario.model_validate(data)


@pytest.mark.parametrize("name", PATH_SCENARIOS)
def test_shipped_path_scenarios_load(name):
    assert name in shipped_scenarios()
    sc = load_scenario(name)
    assert sc.controller.type == "path" and sc.limits.torque_Nm == 5.0
    path, speed, rt = sc.reference()
    assert rt is not None and path.length > 0 and speed.duration > 0


@pytest.mark.parametrize(
    ("data", "where"),
    [
        ({"controller": {"type": "path"}}, "controller.type"),
        ({"path": {"route": "iso_lane_change"}}, "path"),
        ({"path": {"route": "nowhere"}, "controller": {"type": "path"}}, "nowhere"),
        ({"path": {"segments": [{"type": "line", "length": 5.0}]}, "controller": {"type": "path"}}, "path.speed"),
        ({"limits": {"torque_Nm": {"M_q": 1.0}}}, "M_q"),
        ({"limits": {"torque_Nm": -2.0}}, "positive"),
        ({"limits": {"flywheel_rate": {"M_w": 10.0}}}, "M_w"),
    ],
)
def test_path_and_limits_errors_name_the_key(data, where):
    with pytest.raises(Exception, match=where) as info:
        _load(data)
    assert isinstance(info.value, (ScenarioError, ValueError))


def test_inline_path_table():
    sc = _load(
        {
            "controller": {"type": "path"},
            "path": {
                "segments": [{"type": "line", "length": 10.0}, {"type": "arc", "radius": 10.0, "angle_deg": 90.0}],
                "speed": {"cruise": 2.0, "accel": 1.0, "decel": 1.0, "v_start": 2.0, "v_end": 2.0},
            },
            "limits": {"torque_Nm": {"M_w": 4.0, "M_b": 5.0, "M_s": 5.0}},
        }
    )
    path, _speed, rt = sc.reference()
    assert rt is None and path.length == pytest.approx(10.0 + 10.0 * math.pi / 2)
    _model, _x0, ctrl = sc.build()
    assert ctrl.torque_limits.tolist() == [4.0, 5.0, 5.0]
    assert ctrl.kernel() is not None


def test_pd_with_limits_is_saturated_and_compiled():
    sc = _load({"limits": {"torque_Nm": 5.0, "flywheel_rate": 200.0}})
    model, _x0, ctrl = sc.build()
    assert isinstance(ctrl, Saturated) and ctrl.kernel() is not None
    x = model.initial_state(speed=5.0, theta=math.radians(15), gamma=math.radians(15))
    assert np.max(np.abs(ctrl(x))) == pytest.approx(5.0)
    assert np.max(np.abs(PD().bind(model)(x))) > 5.0


@pytest.mark.slow
def test_saturated_kernel_matches_reference_and_limits_make_table3_set3_fall():
    model = Unicycle()
    ctrl = Saturated(PD(), 5.0, 300.0)
    x0 = model.initial_state(speed=5.0, theta=math.radians(15), gamma=math.radians(15), psi=math.radians(15))
    a = simulate(model, x0, 0.3, 1e-3, controller=ctrl)
    b = simulate(model, x0, 0.3, 1e-3, controller=ctrl, method="rk4-python")
    assert a.meta["backend"] != b.meta["backend"]
    np.testing.assert_allclose(a.x[-1], b.x[-1], rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(a.u)) == pytest.approx(5.0)
    free = simulate(model, x0, 20.0, 1e-3, controller=PD())
    limited = simulate(model, x0, 20.0, 1e-3, controller=ctrl)
    assert free.status == "finished" and limited.status == "fell"  # Table 3 set 3 under 5 N m


@pytest.mark.slow
def test_lane_change_scenario_reports_metrics():
    sc = load_scenario("lane-change")
    sol = sc.run()
    assert sol.status == "finished"
    model = Unicycle()
    xp, yp = contact_point(model, sol.x)
    assert all(gates_passed(route("iso_lane_change"), xp, yp))
    assert sol.meta["path_metrics"]["all_gates_passed"]
    act = sol.meta["actuators"]
    assert set(act["saturation_fraction"]) == {"M_w", "M_b", "M_s"}
    assert set(act["peak_flywheel_rate"]) == {"M_b", "M_s"}
    assert np.max(np.abs(sol.u)) <= 5.0 + 1e-12


@pytest.mark.slow
def test_cli_simulate_with_a_path_section(tmp_path, capsys):
    from appell.cli import main

    try:
        main(["simulate", "lane-change", "--out", str(tmp_path), "--animate"])
    except SystemExit as exc:
        assert exc.code in (0, None)
    text = capsys.readouterr().out
    assert "gates passed: 6 of 6" in text and "time at the torque limit" in text
    page = (tmp_path / "lane-change.html").read_text()
    assert '"name":"cones","kind":"markers"' in page
    assert (tmp_path / "lane-change.npz").exists()
