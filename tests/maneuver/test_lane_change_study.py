"""The shipped lane-change study (``appell study lane-change``, issue #13).

A small study on a 1-worker local cluster: its rows agree with the same runs simulated
alone (gates from the saved contact trace, saturation from the saved inputs), and it
writes the success map, Parquet and CSV.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from appell.cli import main
from appell.maneuver.metrics import saturation_fractions
from appell.sweep.lane_change import lane_change_grid, lane_change_study, lane_change_sweep


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.mark.slow
def test_small_study_agrees_with_single_runs(tmp_path):
    from appell.control.pathfollow import PathFollower, start_state
    from appell.maneuver import route
    from appell.maneuver.routes import gates_passed
    from appell.models.unicycle import Unicycle
    from appell.motion.trim import contact_point
    from appell.simulate import simulate
    from appell.sweep import local_cluster

    with local_cluster(1) as cluster:
        res = lane_change_study(
            tmp_path, speeds=[2.5, 4.5], torque_limits=[1.0, 8.0], offsets=1, scheduler=cluster.scheduler_address
        )
    df = res.data["runs"]
    assert len(df) == 4 and (tmp_path / "lane_change.png").stat().st_size > 0
    assert pd.read_parquet(tmp_path / "lane_change.parquet").equals(df)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["runs"] == 4 and summary["success"] == int(df["success"].sum())
    assert summary["fell"] == int((df["status"] == "fell").sum())
    assert df["success"].any() and not df["success"].all()  # the map shows both outcomes
    model = Unicycle()
    for _, row in df.iterrows():
        rt = route("iso_lane_change", cruise=row["speed"])
        ctrl = PathFollower(rt.path, rt.speed, torque_limit=row["torque_limit"]).bind(model)
        x0 = start_state(model, rt.path, rt.speed.v_start, lateral=row["offset"])
        t_final = math.ceil((rt.speed.duration + 2.0) / 1e-2) * 1e-2
        sol = simulate(model, x0, t_final, 1e-3, controller=ctrl, save_every=10)
        assert sol.status == row["status"]
        passed = gates_passed(rt, *contact_point(model, sol.x))
        assert row["success"] == (sol.status == "finished" and all(passed))
        assert row["gates_passed"] == sum(passed)
        sat = saturation_fractions(sol.u, np.full(3, row["torque_limit"]))
        for j, n in enumerate(model.input_names):
            assert row[f"saturated_fraction_{n}"] == pytest.approx(sat[j], abs=1e-12)
        assert row["peak_alpha_dot"] == pytest.approx(float(np.max(np.abs(sol["alpha_dot"]))), rel=1e-9)


def test_grid_defaults_and_bad_values():
    g = lane_change_grid()
    assert len(g["speeds"]) == 6 and g["offsets"] == [0.0]
    fine = lane_change_grid(fine=True)
    assert len(fine["speeds"]) * len(fine["torque_limits"]) * len(fine["offsets"]) == 1000
    assert fine["offsets"][0] == -0.05 and fine["offsets"][-1] == 0.05
    from appell.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="grid=0"):
        lane_change_grid(grid=0)
    with pytest.raises(InvalidInputError, match=r"torque_limits value -1\.0"):
        lane_change_sweep("unused", [3.0], [-1.0])


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (("lane-change", "--grid", "0"), "--grid 0: need at least one point per axis"),
        (("basin", "--torque-limit", "-5"), "--torque-limit -5 N m: a limit must be a positive finite number"),
        (("lane-change", "--torque-limit", "5"), "--torque-limit: the study 'lane-change' does not take"),
        (("stability-map", "--offsets", "3"), "--offsets: the study 'stability-map' does not take"),
        (("lane-change", "--flywheel-rate-limit", "0"), "--flywheel-rate-limit 0 rad/s"),
    ],
)
def test_study_bad_options_give_one_line_and_exit_2(capsys, tmp_path, args, expected):
    code, _, err = run_cli(capsys, "study", *args, "--out", str(tmp_path / "s"))
    assert code == 2 and expected in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "s").exists()


@pytest.mark.slow
def test_basin_study_with_a_torque_limit_shows_both_outcomes(capsys, tmp_path):
    """``appell study basin --torque-limit 5``: runs recover and runs fall, and the legend says so."""
    from appell.papers.cao2024.studies import _outcome_codes, _outcome_legend
    from appell.sweep import load

    out = tmp_path / "basin"
    code, text, err = run_cli(
        capsys,
        "study",
        "basin",
        "--torque-limit",
        "5",
        "--grid",
        "3",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(out),
    )
    assert code == 0, err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["limits"]["torque_Nm"] == 5.0
    m = summary["maps"]["theta-gamma"]
    assert m["runs"] == 9 and m["recovered"] > 0 and m["fell"] > 0, m
    df = load(out / "theta-gamma")
    labels = [h.get_label() for h in _outcome_legend(_outcome_codes(df).astype(float))]
    assert "fell" in labels and any(lab.startswith("settled") for lab in labels)
    # the limits hold: no run's torque exceeds 5 N m, and the saturated runs are reported
    assert (df[["peak_M_w", "peak_M_b", "peak_M_s"]].to_numpy() <= 5.0 + 1e-12).all()
    sat = df[["saturated_fraction_M_w", "saturated_fraction_M_b", "saturated_fraction_M_s"]].max(axis=1)
    assert (sat[df["status"] == "fell"] > 0).all()  # every run that fell had a motor at its limit
    assert (out / "basin.png").exists() and "theta-gamma: 9 runs" in text
