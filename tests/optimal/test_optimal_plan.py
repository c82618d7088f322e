"""Optimal maneuvers: plan(), the Plan, the TV-LQR replay, refusals (issue #25, item 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from appell.errors import InvalidInputError
from appell.models.registry import create_model
from appell.optimal import Plan, PlanInfeasibleError, PlanTracker, Problem, plan, replay
from appell.simulate import Solution

LANE = {"t_final": 6.0, "start": {"speed": 5.0}, "end": {"y_G": 3.5, "speed": 5.0}}


@pytest.fixture(scope="module")
def unicycle():
    return create_model("unicycle")


@pytest.fixture(scope="module")
def effort_plan(unicycle):
    """The issue's lane change: 3.5 m at 5 m/s, |M| <= 5 N m, minimum effort over 6 s."""
    return plan(unicycle, Problem(**LANE, limits={"torque_Nm": 5.0}))


def test_lane_change_plans_with_minimum_effort(unicycle, effort_plan):
    p = effort_plan
    assert p.status == "Solve_Succeeded"
    assert p.t_final == 6.0 and len(p.t) == 60 * 4 + 1
    iy, ipsi, ith = (unicycle.state_index(n) for n in ("y_G", "psi", "theta"))
    assert p.x[0, iy] == 0.0 and p.x[-1, iy] == pytest.approx(3.5, abs=1e-6)
    # ends upright, heading as it started, at speed (R phi' = 5 m/s)
    assert abs(p.x[-1, ipsi]) < 1e-6 and abs(p.x[-1, ith]) < 1e-6
    assert unicycle.derived_columns(p.x[-1:], p.u[-1:])["speed"][0] == pytest.approx(5.0, abs=1e-5)
    assert np.all(np.abs(p.u) <= 5.0 + 1e-6)
    # the objective is the effort of the inputs it returns
    assert p.objective == pytest.approx(float(np.sum(p.u_intervals**2) * p.interval), rel=1e-9)
    # the program's nodes agree with the model's own rhs integrated from them
    assert p.stats["node_defect"] < 1e-6
    assert p.stats["cpu_time_s"] > 0 and p.stats["iterations"] > 0


def test_replay_stays_within_5_mm_of_the_plan(unicycle, effort_plan):
    sol = replay(unicycle, effort_plan)  # on a grid twice as fine as the plan's
    assert sol.status == "finished" and sol.meta["backend"] == "compiled"
    err = sol.meta["replay_error"]
    assert err["t_compared"] == pytest.approx(6.0)
    assert err["position_m"] < 5e-3
    fine = replay(unicycle, effort_plan, dt=effort_plan.interval / effort_plan.substeps / 5)
    assert fine.meta["replay_error"]["position_m"] < 5e-3


def test_the_tracking_law_corrects_a_perturbed_start(unicycle, effort_plan):
    x0 = effort_plan.x[0].copy()
    x0[unicycle.state_index("theta")] = math.radians(2.0)
    x0[unicycle.state_index("y_G")] = 0.05
    tracked = replay(unicycle, effort_plan, x0=x0)
    assert tracked.status == "finished"
    iy = unicycle.state_index("y_G")
    assert abs(tracked.x[-1, iy] - 3.5) < 0.01  # 5 cm and 2 degrees off at the start, under 1 cm at the end
    n = 2 * (len(effort_plan.t) - 1) + 1  # the replay's grid: half the plan's substep
    untracked = replay(unicycle, effort_plan, x0=x0, gains=np.zeros((n, 3, 14)))
    assert untracked.status == "fell" or abs(untracked.x[-1, iy] - 3.5) > 0.1


def test_the_compiled_law_is_the_reference_law(unicycle, effort_plan):
    tracker = PlanTracker(unicycle, effort_plan, dt=effort_plan.t[1] / 2)  # the replay's default grid
    x0 = effort_plan.x[0].copy()
    x0[unicycle.state_index("theta")] = math.radians(1.0)
    sol = replay(unicycle, effort_plan, x0=x0)
    for k in range(0, len(sol.t) - 1, 37):
        assert np.allclose(sol.u[k], tracker.law(sol.t[k], sol.x[k]), rtol=1e-12, atol=1e-12)


def test_a_plan_round_trips_through_solution_load(effort_plan, tmp_path):
    path = effort_plan.to_solution().to_npz(tmp_path / "plan.npz")
    sol = Solution.load(path)
    back = Plan.from_solution(sol)
    assert np.array_equal(back.x, effort_plan.x) and np.array_equal(back.u, effort_plan.u)
    assert back.objective == effort_plan.objective and back.intervals == 60 and back.substeps == 4
    assert back.limits == {"torque_Nm": 5.0}


@pytest.mark.slow
def test_minimum_time_lane_change_with_a_20_degree_lean_limit(unicycle):
    problem = Problem(**{**LANE, "objective": "time"}, intervals=40, limits={"torque_Nm": 5.0, "lean_deg": 20.0})
    p = plan(unicycle, problem)
    assert p.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert p.t_final < 3.0  # far quicker than the 6 s bound: the bound does not bind
    ith = unicycle.state_index("theta")
    assert np.max(np.abs(p.x[:, ith])) <= math.radians(20.0) + 1e-6  # between the nodes too
    assert np.max(np.abs(p.u)) <= 5.0 + 1e-6
    # time-optimal: some torque rides its limit and the lean reaches its bound
    assert np.max(np.abs(p.u)) > 4.9 and np.max(np.abs(p.x[:, ith])) > math.radians(19.9)
    assert p.x[-1, unicycle.state_index("y_G")] == pytest.approx(3.5, abs=1e-6)
    sol = replay(unicycle, p)
    assert sol.status == "finished" and sol.meta["replay_error"]["position_m"] < 5e-3


def test_an_impossible_lane_change_names_the_limits_that_bind(unicycle):
    problem = Problem(**LANE, intervals=12, substeps=2, limits={"torque_Nm": 0.02})
    with pytest.raises(PlanInfeasibleError) as info:
        plan(unicycle, problem)
    msg = str(info.value)
    assert "infeasible" in msg and "binding: |M_" in msg and "<= 0.02 N m" in msg
    assert "closest reached" in msg


@pytest.mark.parametrize(
    ("problem", "fragment"),
    [
        ({**LANE, "horizon": 3.0}, "horizon: unknown key"),
        ({**LANE, "t_final": True}, "t_final"),
        ({**LANE, "t_final": float("nan")}, "t_final"),
        ({**LANE, "intervals": 2}, "intervals"),
        ({**LANE, "objective": "speed"}, "objective"),
        ({**LANE, "end": {"lateral": 3.5}}, "'lateral' is neither an operating-point keyword"),
        ({**LANE, "end": {"y_G_deg": 3.5}}, "'y_G_deg' is neither"),
        ({**LANE, "start": {"speed": "fast"}}, "start.speed"),
        ({**LANE, "limits": {"torque_Nm": -1.0}}, "limits.torque_Nm"),
        ({**LANE, "limits": {"torque_Nm": {"M_x": 1.0}}}, "'M_x' is not one of the inputs"),
        ({**LANE, "limits": {"lean_deg": 90.0}}, "limits.lean_deg"),
        ({**LANE, "start": {"speed": 5.0, "theta_deg": 30.0}, "limits": {"lean_deg": 20.0}}, "outside its bound"),
        ({**LANE, "objective": "weighted", "time_weight": 0.0, "effort_weight": 0.0}, "nothing to minimise"),
        ({**LANE, "limits": {"flywheel_rate": {"M_w": 10.0}}}, "'M_w' is not one of the inputs"),
        ({**LANE, "limits": {"states": {"lateral": [0.0, 1.0]}}}, "'lateral' is not a state"),
        ({**LANE, "limits": {"states": {"y_G": [1.0, 0.0]}}}, "must be below the upper bound"),
        ({**LANE, "limits": {"states": {"y_G": [-1.0, 3.0]}}}, "y_G = 3.5 m lies outside its bounds [-1, 3] m"),
    ],
)
def test_bad_problems_are_refused_before_solving(unicycle, problem, fragment):
    with pytest.raises(InvalidInputError) as info:
        plan(unicycle, problem)
    assert fragment in str(info.value)


@pytest.mark.slow
def test_a_flywheel_speed_limit_holds_along_the_plan(unicycle, effort_plan):
    ibeta = unicycle.state_index("beta")
    free_peak = float(np.max(np.abs(unicycle.rhs(effort_plan.x, effort_plan.u)[:, ibeta])))
    limit = 0.5 * free_peak  # half what the unlimited plan spins the steering flywheel to
    p = plan(unicycle, Problem(**LANE, limits={"torque_Nm": 5.0, "flywheel_rate": {"M_s": limit}}))
    rates = unicycle.rhs(p.x, p.u)[:-1, ibeta]  # at every node and substep (the last input repeats)
    assert np.max(np.abs(rates)) <= limit * (1 + 1e-6)
    assert np.max(np.abs(rates)) > 0.99 * limit  # it binds
    assert p.objective > effort_plan.objective  # and costs effort


def test_a_corridor_holds_along_the_plan(unicycle, effort_plan):
    ix = unicycle.state_index("x_G")
    free_end = float(effort_plan.x[-1, ix])  # the unlimited plan runs about 29.7 m in 6 s
    corridor = {"x_G": [-1.0, free_end - 2.0], "y_G": [-0.05, 3.55]}
    p = plan(unicycle, Problem(**LANE, limits={"torque_Nm": 5.0, "states": corridor}))
    assert np.max(p.x[:, ix]) <= free_end - 2.0 + 1e-6  # between the nodes too
    iy = unicycle.state_index("y_G")
    assert np.min(p.x[:, iy]) >= -0.05 - 1e-6 and np.max(p.x[:, iy]) <= 3.55 + 1e-6
    assert np.max(p.x[:, ix]) > free_end - 2.0 - 1e-3  # it binds: the plan brakes and speeds up again
    assert p.objective > effort_plan.objective
