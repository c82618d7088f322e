"""Set 3 on a slipping tyre over mu x speed on Dask (appell.papers.cao2024.tyre_studies, issue #14)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.models.tyre_unicycle import SLIP_THRESHOLD
from appell.papers.cao2024.tyre_studies import friction_point, tyre_friction
from appell.sweep import local_cluster


@pytest.fixture(scope="module")
def cluster():
    """A real local Dask cluster (1 worker process) for the module."""
    with local_cluster(1) as c:
        yield c


def test_two_by_two_map_on_dask(tmp_path, cluster):
    res = tyre_friction(
        tmp_path / "tf",
        mus=[0.8, 0.1],
        speeds=[5.0, 4.0],
        t_final=0.5,
        scheduler=cluster.scheduler_address,
        progress=False,
    )
    df = res.data["rows"]
    assert len(df) == 4 and list(df["mu"]) == [0.1, 0.1, 0.8, 0.8] and list(df["speed"]) == [4.0, 5.0, 4.0, 5.0]
    ice, dry = df[df["mu"] == 0.1], df[df["mu"] == 0.8]
    # ice saturates and slides at every speed; asphalt does not
    assert ice["slipped"].all() and (ice["max_friction_use"] >= SLIP_THRESHOLD).all()
    assert (~dry["slipped"]).all() and dry["slip_onset_time"].isna().all()
    assert (dry["max_friction_use"].to_numpy() < ice["max_friction_use"].to_numpy()).all()
    assert (~df["fell"]).all() and (df["t_end"] == 0.5).all()
    # a worker's row equals the same run made here (independent process, same numbers)
    here = friction_point(0.8, 5.0, t_final=0.5)
    row = df[(df["mu"] == 0.8) & (df["speed"] == 5.0)].iloc[0]
    assert row["max_friction_use"] == pytest.approx(here["max_friction_use"], rel=1e-12)
    assert row["min_normal_force"] == pytest.approx(here["min_normal_force"], rel=1e-12)
    out = tmp_path / "tf"
    assert (out / "rows.csv").exists() and (out / "tyre_friction.png").exists() and (out / "tyre_friction.svg").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 4 and summary["slipped"] == 2 and summary["fell"] == 0
    assert "2 slid (mu = 0.1)" in summary["headline"]
    assert len(summary["rows"]) == 4


def test_friction_point_row_is_the_friction_report():
    row = friction_point(0.1, 5.0, t_final=0.2)
    assert row["slipped"] and 0.0 <= row["slip_onset_time"] <= 0.2
    assert row["status"] == "finished" and not row["fell"]
    assert 0.0 < row["slip_fraction"] <= 1.0 and math.isfinite(row["min_normal_force"])


@pytest.mark.parametrize(
    ("options", "needle"),
    [({"mus": []}, "mus: give at least one"), ({"speeds": [-1.0]}, "speeds: -1.0"), ({"mus": [np.nan]}, "mus: nan")],
)
def test_bad_grids_are_named(tmp_path, options, needle):
    with pytest.raises(InvalidInputError, match=needle):
        tyre_friction(tmp_path / "x", **options)
