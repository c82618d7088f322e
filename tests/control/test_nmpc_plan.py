"""The NMPC tracking a Plan of appell.optimal (issue #25, item 3: "tracking ... a Plan")."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from appell.control import NMPC
from appell.errors import InvalidInputError
from appell.optimal import Problem, plan
from appell.simulate import simulate

#: The issue's lane change: 3.5 m at 5 m/s over 6 s, |M| <= 5 N m, minimum effort.
LANE = {"t_final": 6.0, "start": {"speed": 5.0}, "end": {"y_G": 3.5, "speed": 5.0}, "limits": {"torque_Nm": 5.0}}


@pytest.fixture(scope="module")
def lane_plan(unicycle):
    return plan(unicycle, Problem(**LANE))


def _distance_from_plan(model, sol, p):
    """Largest distance (m) of the run's contact point from the plan's, at the plan's times."""
    ix, iy = model.state_index("x_G"), model.state_index("y_G")
    xs = np.interp(p.t, sol.t, sol.x[:, ix])
    ys = np.interp(p.t, sol.t, sol.x[:, iy])
    return np.hypot(xs - p.x[:, ix], ys - p.x[:, iy])


def test_the_nmpc_tracks_the_lane_change_plan_within_a_millimetre(unicycle, lane_plan):
    p = lane_plan
    # one second past the plan's end: the reference then holds its final straight running
    sol = simulate(unicycle, p.x[0], 7.0, 1e-3, NMPC(unicycle, limits=5.0, reference=p), method="rk4")
    assert sol.status == "finished"
    # measured 0.05 mm: the NMPC samples at 50 Hz on the plan's 0.1 s intervals and applies the
    # plan's inputs as its feed-forward, so only the integration differences are corrected;
    # 1 mm is 20 times that (a straight-run reference would stay at y = 0, 3.5 m off)
    assert _distance_from_plan(unicycle, sol, p).max() < 1e-3
    assert np.all(np.abs(sol.u) <= 5.0 + 1e-9)
    assert sol.meta["nmpc"]["status_counts"] == {"success": 351}
    # after the plan: straight on at y = 3.5 m, heading as it started, upright
    iy, ipsi, ith = (unicycle.state_index(n) for n in ("y_G", "psi", "theta"))
    assert abs(sol.x[-1, iy] - 3.5) < 1e-3
    assert abs(sol.x[-1, ipsi]) < math.radians(0.05) and abs(sol.x[-1, ith]) < math.radians(0.05)
    ix = unicycle.state_index("x_G")
    assert sol.x[-1, ix] - p.x[-1, ix] == pytest.approx(5.0, abs=0.01)  # 1 s more at 5 m/s


def test_a_perturbed_start_is_brought_back_onto_the_plan(unicycle, lane_plan):
    p = lane_plan
    x0 = p.x[0].copy()
    x0[unicycle.state_index("theta")] = math.radians(2.0)
    x0[unicycle.state_index("y_G")] = 0.05
    sol = simulate(unicycle, x0, 6.0, 1e-3, NMPC(unicycle, limits=5.0, reference=p), method="rk4")
    assert sol.status == "finished"
    d = _distance_from_plan(unicycle, sol, p)
    # 5 cm and 2 deg off: measured 2.1 mm off from 3 s on, 0.3 mm at the end; every torque within 5 N m
    assert d[p.t >= 3.0].max() < 5e-3 and d[-1] < 1e-3
    assert np.all(np.abs(sol.u) <= 5.0 + 1e-9)


def test_a_plan_of_another_model_is_refused(unicycle, lane_plan):
    from dataclasses import replace

    other = replace(lane_plan, meta={**lane_plan.meta, "model_name": "tyre-unicycle"})
    with pytest.raises(InvalidInputError, match="the plan is of model 'tyre-unicycle'"):
        NMPC(unicycle, reference=other)
    heavier = replace(lane_plan, meta={**lane_plan.meta, "params": {**lane_plan.meta["params"], "m_w": 99.0}})
    with pytest.raises(InvalidInputError, match="m_w = 99"):
        NMPC(unicycle, reference=heavier)
    with pytest.raises(InvalidInputError, match="neither operating-point keywords"):
        NMPC(unicycle, reference=3.0)


def test_a_scenario_tracks_the_plan_file_of_appell_plan(unicycle, lane_plan, tmp_path, monkeypatch, capsys):
    from appell.cli import main
    from appell.scenario import load_scenario

    monkeypatch.chdir(tmp_path)
    lane_plan.to_solution().to_npz(tmp_path / "plan.npz")
    body = (
        '[operating_point]\nspeed = 5.0\n[controller]\ntype = "nmpc"\nplan = "{plan}"\n[limits]\ntorque_Nm = 5.0\n'
        '[solver]\nmethod = "rk4"\nt_final = 0.1\n[output]\nname = "n"\nfigures = false\n'
    )
    (tmp_path / "track.toml").write_text(body.format(plan="plan.npz"))
    _, _, law = load_scenario(tmp_path / "track.toml").build()
    assert isinstance(law, NMPC) and law.plan is not None and law.plan.t_final == 6.0
    # a plan of another model: one line, exit 2
    from dataclasses import replace

    replace(lane_plan, meta={**lane_plan.meta, "model_name": "other"}).to_solution().to_npz(tmp_path / "other.npz")
    (tmp_path / "bad.toml").write_text(body.format(plan="other.npz"))
    with pytest.raises(SystemExit) as exc:
        main(["simulate", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "out")])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.plan: other.npz: NMPC reference: the plan is of model 'other'" in err[0]
