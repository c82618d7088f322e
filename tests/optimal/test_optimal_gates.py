"""Plans through gates (issue #25, item 2: "a path with gates/cones"): [[plan.gates]] as node constraints."""

from __future__ import annotations

import pytest

pytest.importorskip("casadi")

from appell.maneuver.routes import UNICYCLE_WIDTH, gates_passed, route
from appell.motion.trim import contact_point
from appell.optimal import PlanGate, Problem, plan, replay


@pytest.fixture(scope="module")
def lane_change():
    """The shipped scaled ISO 3888-1 route: its cones, start and speed (3.40 m/s)."""
    return route("iso_lane_change")


def _problem(rt, gates=True):
    x0, y0 = rt.data["start"]
    v = rt.speed.v_start
    half = UNICYCLE_WIDTH / 2  # the contact point's window: the cones less the vehicle's half-width
    windows = [{"x": g.left[0], "y_min": g.right[1] + half, "y_max": g.left[1] - half} for g in rt.gates]
    return Problem(
        t_final=6.4,  # the route's 21.8 m at 3.40 m/s
        intervals=64,
        start={"speed": v, "x_G": x0, "y_G": y0},
        end={"y_G": rt.gates[-1].left[1] / 2, "speed": v},  # the centre of the last lane
        gates=windows if gates else [],
        limits={"torque_Nm": 5.0},
    )


def test_a_plan_through_the_lane_change_gates_passes_every_gate(unicycle, lane_change):
    p = plan(unicycle, _problem(lane_change))
    assert p.status == "Solve_Succeeded"
    assert gates_passed(lane_change, *contact_point(unicycle, p.x)) == [True] * 6
    run = replay(unicycle, p)  # the tracked nonlinear replay, checked by the maneuver module's own test
    assert run.status == "finished" and run.meta["replay_error"]["position_m"] < 5e-3
    assert gates_passed(lane_change, *contact_point(unicycle, run.x)) == [True] * 6
    assert p.meta["gates"][2] == _problem(lane_change).gates[2].model_dump()
    # without the gates the same start and end cut the middle lane: the gates are what bend it
    free = plan(unicycle, _problem(lane_change, gates=False))
    assert not all(gates_passed(lane_change, *contact_point(unicycle, free.x)))


def test_plan_gates_come_from_the_plan_file(tmp_path):
    from appell.cli.planning import load_plan_file

    body = (
        '[model]\nname = "unicycle"\n[plan]\nt_final = 6.0\n[plan.start]\nspeed = 5.0\n[plan.end]\ny_G = 3.5\n'
        "[[plan.gates]]\nx = 15.0\ny_min = 1.0\ny_max = 2.5\n[[plan.gates]]\nx = 25.0\ny_min = 3.0\ny_max = 4.0\n"
    )
    (tmp_path / "gates.toml").write_text(body)
    _, spec = load_plan_file(tmp_path / "gates.toml")
    assert spec.problem().gates == [PlanGate(x=15.0, y_min=1.0, y_max=2.5), PlanGate(x=25.0, y_min=3.0, y_max=4.0)]
