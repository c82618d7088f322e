"""``appell plan FILE.toml --out DIR``: the issue's minimal file as written (issue #25, item 2)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("casadi")

from appell.cli import main
from appell.optimal import Plan
from appell.simulate import Solution

#: The minimal file of issue #25, verbatim.
MINIMAL = """\
[model]
name = "unicycle"
[plan]
objective = "effort"   # or "time"
t_final = 6.0          # fixed horizon for "effort"; an upper bound for "time"
[plan.start]
speed = 5.0            # straight running, as [operating_point]
[plan.end]
y_G = 3.5              # states fixed at the end (m, rad, SI); the rest free, upright and at speed
speed = 5.0
[limits]
torque_Nm = 5.0
lean_deg = 20.0
"""


def test_the_minimal_plan_file_works_as_written(tmp_path, capsys):
    (tmp_path / "lane.toml").write_text(MINIMAL)
    main(["plan", str(tmp_path / "lane.toml"), "--out", str(tmp_path / "out")])
    printed = capsys.readouterr().out
    assert "Solve_Succeeded" in printed and "written to" in printed
    out = tmp_path / "out"
    assert {p.name for p in out.iterdir()} == {
        "plan.npz",
        "replay.npz",
        "plan.json",
        "path.png",
        "angles.png",
        "torques.png",
    }
    summary = json.loads((out / "plan.json").read_text())
    assert summary["status"] == "Solve_Succeeded" and summary["objective_name"] == "effort"
    assert summary["cpu_time_s"] > 0 and summary["objective"] > 0
    assert summary["limits"] == {"torque_Nm": 5.0, "lean_deg": 20.0}
    assert summary["replay"]["status"] == "finished" and summary["replay"]["position_m"] < 5e-3
    plan = Plan.from_solution(Solution.load(out / "plan.npz"))
    assert plan.x[-1, plan.state_names.index("y_G")] == pytest.approx(3.5, abs=1e-6)
    assert plan.objective == pytest.approx(summary["objective"])
    replay = Solution.load(out / "replay.npz")
    assert replay.t[-1] == pytest.approx(6.0) and replay.status == "finished"
