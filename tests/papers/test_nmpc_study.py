"""``appell study nmpc-basin`` (issue #25, item 4): the basins under limits and the lane change."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("casadi")

from appell.errors import InvalidInputError
from appell.papers.cao2024.nmpc_study import CONTROLLERS, nmpc_basin
from appell.papers.cao2024.studies import STUDIES


def test_registered_as_a_study():
    assert STUDIES["nmpc-basin"] is nmpc_basin


def test_a_tiny_grid_writes_the_figure_the_table_and_the_summary(tmp_path):
    # 2 x 2 starts at +-12 deg, 2 s runs, under 5 N m; no lane change (empty limits)
    res = nmpc_basin(tmp_path, n=2, angle_max_deg=12.0, t_final=2.0, lane_limits=())
    s = json.loads((tmp_path / "summary.json").read_text())
    assert set(s["basin"]) == set(CONTROLLERS)
    for name in CONTROLLERS:
        b = s["basin"][name]
        assert b["runs"] == 4 and 0 <= b["recovered"] <= 4
        assert b["area_deg2"] == pytest.approx(b["recovered"] * 24.0**2)
    # the NMPC knows the limits as constraints; the saturated PD only clips: from 12 deg it falls
    assert s["basin"]["NMPC"]["recovered"] > s["basin"]["saturated PD"]["recovered"]
    assert s["nmpc_basin_at_least_pd"] is True
    assert (tmp_path / "nmpc_basin.png").stat().st_size > 0 and (tmp_path / "nmpc_basin.svg").exists()
    table = (tmp_path / "table.md").read_text()
    assert "| NMPC |" in table and "recovered area" in table
    assert len((tmp_path / "basin.csv").read_text().splitlines()) == 1 + 3 * 4
    assert res.summary == s


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"n_workers": 2}, "in this process"),
        ({"scheduler": "tcp://x:1"}, "in this process"),
        ({"n": 1}, "n = 1"),
        ({"torque_limit": 0.0}, "torque_limit"),
        ({"t_final": 0.5}, "t_final"),
        ({"lane_limits": (1.0, -1.0)}, "lane_limits"),
    ],
)
def test_bad_options(tmp_path, kwargs, fragment):
    with pytest.raises(InvalidInputError, match=fragment):
        nmpc_basin(tmp_path, **kwargs)


@pytest.mark.slow
def test_default_study_nmpc_basin_no_smaller_than_the_saturated_pd(tmp_path):
    s = nmpc_basin(tmp_path, lane_limits=(1.0, 0.25)).summary
    assert s["basin"]["NMPC"]["recovered"] >= s["basin"]["saturated PD"]["recovered"]
    assert s["lane_change"]["success"]["NMPC"]["1"] is True
