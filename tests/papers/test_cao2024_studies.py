"""The seed paper's studies on sweeps (appell.papers.cao2024.studies): stability map, basin, robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.cli import main
from appell.papers.cao2024.studies import TABLE3_SETS_DEG, basin, boundary, robustness, stability_map, success
from appell.scenario import Scenario
from appell.sweep import load_sweep, local_cluster


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.fixture(scope="module")
def cluster():
    """A real local Dask cluster (2 worker processes, 1 thread each) shared by the module."""
    with local_cluster(2) as c:
        yield c


@pytest.mark.slow
def test_stability_map_boundary_is_the_critical_speed(tmp_path, cluster):
    from appell.analysis import critical_speed
    from appell.models.unicycle import Unicycle

    # the paper's rates (0, 30, 100 rad/s) and a few between, on a 0.125 m/s speed grid
    spec = load_sweep("stability-map").with_overrides(
        axes={
            "operating_point.omega_b": {"values": [0.0, 10.0, 20.0, 30.0, 100.0], "link": ["operating_point.omega_s"]},
            "operating_point.speed": {"start": 0.0, "stop": 10.0, "num": 81},
        },
        chunk_size=81,
    )
    res = stability_map(tmp_path / "map", spec=spec, scheduler=cluster.scheduler_address, progress=False)
    df = res.data["sweep"]
    assert len(df) == 81 * 5 and (tmp_path / "map" / "stability_map.png").exists()
    model = Unicycle()
    for w, (below, above) in boundary(df).items():
        vcr = critical_speed(model, w, w)
        if vcr == 0.0:
            assert math.isnan(below), w
        else:
            assert below < vcr <= above, (w, below, vcr, above)
    # the paper's values (section 4.1) on the map's grid
    assert boundary(df)[0.0] == (1.5, 1.625) and boundary(df)[30.0] == (1.25, 1.375)
    assert math.isnan(boundary(df)[100.0][0])
    # pitch is always unstable; without mode labels: two unstable roots below v_cr, one above
    assert (df["pitch_max_re"] > 0).all()
    for w in (0.0, 10.0, 20.0, 30.0):
        g = df[df["operating_point.omega_b"] == w]
        vcr = critical_speed(model, w, w)
        assert (g.loc[g["operating_point.speed"] < vcr, "n_unstable"] == 2).all()
        assert (g.loc[g["operating_point.speed"] > vcr, "n_unstable"] == 1).all()


@pytest.mark.slow
def test_basin_recovers_table3(tmp_path, cluster):
    grid = [-15.0, -8.0, -1.0, 1.0, 8.0, 15.0]
    base = load_sweep("basin-theta-gamma")
    specs = {
        "theta-gamma": base.with_overrides(
            axes={"initial.theta_deg": {"values": grid}, "initial.gamma_deg": {"values": grid}}, chunk_size=12
        ),
        "theta-psi": load_sweep("basin-theta-psi").with_overrides(
            axes={"initial.theta_deg": {"values": grid}, "initial.psi_deg": {"values": [-60.0, 1.0, 8.0, 15.0]}},
            chunk_size=12,
        ),
    }
    assert specs["theta-gamma"].base.solver.t_final == 20.0 and specs["theta-gamma"].base.operating_point.speed == 5.0
    res = basin(tmp_path / "basin", specs=specs, scheduler=cluster.scheduler_address, progress=False)
    tg = res.data["theta-gamma"].set_index(["initial.theta_deg", "initial.gamma_deg"])
    ok = success(tg)
    for a in TABLE3_SETS_DEG:
        assert ok[(a, a)], a
        assert tg.loc[(a, a), "status"] == "finished" and tg.loc[(a, a), "settle_time"] < 20.0
    # the full Table 3 sets (psi0 = theta0 = gamma0), run directly
    assert [row["angles_deg"] for row in res.summary["table3"]] == list(TABLE3_SETS_DEG)
    assert all(row["success"] for row in res.summary["table3"])
    t3 = res.data["table3"]
    for a in TABLE3_SETS_DEG:
        sc = Scenario.model_validate({"initial": {"theta_deg": a, "gamma_deg": a, "psi_deg": a}})
        assert t3.loc[t3["initial.theta_deg"] == a, "peak_theta_deg"].item() == pytest.approx(
            math.degrees(np.max(np.abs(sc.run()["theta"]))), rel=1e-9
        )
    assert (tmp_path / "basin" / "basin.png").exists() and (tmp_path / "basin" / "summary.json").exists()


@pytest.mark.slow
def test_robustness_study_small(tmp_path, cluster):
    res = robustness(tmp_path / "rob", samples=6, scheduler=cluster.scheduler_address, progress=False)
    s = res.summary
    assert s["runs"] == 18 and set(s["per_set"]) == {"1", "8", "15"}
    assert 0.0 <= s["success_rate"] <= 1.0 and len(s["uncertain_parameters"]) == 11
    df = res.data["sweep"]
    factors = df["model.m_w"] / 2.0
    assert factors.between(0.8, 1.2).all() and df.groupby("initial.theta_deg")["model.m_w"].nunique().eq(6).all()
    assert (tmp_path / "rob" / "worst_cases.csv").exists() and (tmp_path / "rob" / "robustness.png").exists()


def test_study_command_rejects_unknown_name(capsys, tmp_path):
    code, _, err = run_cli(capsys, "study", "basins", "--out", str(tmp_path / "s"))
    assert code == 2 and "unknown study 'basins'" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_basin_under_torque_limits_has_both_outcomes(tmp_path, cluster):
    """With 5 N m per motor the basin is a real region of attraction: runs recover and runs fall."""
    grid = [-30.0, -15.0, -1.0, 1.0, 15.0, 30.0]
    base = load_sweep("basin-theta-gamma")
    specs = {
        "theta-gamma": base.with_overrides(
            axes={"initial.theta_deg": {"values": grid}, "initial.gamma_deg": {"values": grid}}, chunk_size=12
        )
    }
    res = basin(tmp_path / "basin", specs=specs, torque_limit=5.0, scheduler=cluster.scheduler_address, progress=False)
    m = res.summary["maps"]["theta-gamma"]
    assert m["recovered"] > 0 and m["fell"] > 0, m
    tg = res.data["theta-gamma"].set_index(["initial.theta_deg", "initial.gamma_deg"])
    assert tg.loc[(1.0, 1.0), "status"] == "finished" and tg.loc[(30.0, 30.0), "status"] == "fell"
    # every run that recovered kept its torques within 5 N m (the runs are the limited ones)
    t3 = {row["angles_deg"]: row["status"] for row in res.summary["table3"]}
    assert t3[1.0] == "finished"
    assert res.summary["limits"]["torque_Nm"] == 5.0
    # the fall at (30, 30) is the limits' doing: without them the PD law recovers it
    free = Scenario.model_validate({"operating_point": {"speed": 5.0}, "initial": {"theta_deg": 30, "gamma_deg": 30}})
    assert free.run().status == "finished"
    assert (tmp_path / "basin" / "basin.png").exists()
