"""What ``appell simulate`` prints about the actuators is true (issue #22, item 12).

No "time at the torque limit 0.00 %" for a motor without a limit; the flywheel speeds are
labelled with the rates they are (``alpha_dot``, ``beta_dot``, rad/s), not the torques.
"""

from __future__ import annotations

import re

from appell.cli import main

_SCENARIO = """
[model]
name = "unicycle"
[operating_point]
speed = 5.0
[initial]
theta_deg = 3.0
[controller]
type = "pd"
[solver]
t_final = 0.2
dt = 1e-3
[output]
name = "run"
csv = false
figures = false
"""


def _simulate(capsys, tmp_path, limits: str = "") -> str:
    path = tmp_path / "run.toml"
    path.write_text(_SCENARIO + limits)
    try:
        main(["simulate", str(path), "--out", str(tmp_path / "out")])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return " ".join(cap.out.split())  # rich may wrap long lines


def test_no_torque_limit_is_said_not_shown_as_zero_percent(capsys, tmp_path):
    out = _simulate(capsys, tmp_path)
    assert "time at the torque limit" not in out
    assert "no torque limit" in out


def test_only_limited_motors_are_listed_with_their_limit(capsys, tmp_path):
    out = _simulate(capsys, tmp_path, "[limits]\ntorque_Nm = { M_b = 0.5 }\n")
    line = re.search(r"time at the torque limit: (.*?) peak flywheel", out)
    assert line is not None, out
    assert re.fullmatch(r"M_b \d+\.\d\d % \(limit 0\.5 N m\)", line.group(1)), line.group(1)


def test_flywheel_speeds_are_labelled_with_the_coordinate_rates(capsys, tmp_path):
    out = _simulate(capsys, tmp_path)
    found = re.search(r"peak flywheel speeds: alpha_dot ([0-9.e+-]+) rad/s, beta_dot ([0-9.e+-]+) rad/s", out)
    assert found is not None, out
    assert float(found.group(1)) > 0.0
    assert "peak flywheel speeds: M_b" not in out
