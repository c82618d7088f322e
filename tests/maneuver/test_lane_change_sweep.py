"""The lane-change sweep on Dask over (speed, torque limit) (issue #13, item 6)."""

from __future__ import annotations

import numpy as np
import pytest

from appell.control.pathfollow import PathFollower
from appell.maneuver import route
from appell.models.unicycle import Unicycle
from appell.sweep.lane_change import lane_change_chunk, lane_change_sweep


def test_gain_rows_replace_the_torque_limits():
    model = Unicycle()
    rt = route("iso_lane_change")
    ctrl = PathFollower(rt.path, rt.speed, torque_limit=5.0).bind(model)
    rows = ctrl.gain_rows([[1.0, 2.0, 3.0], [np.inf, 4.0, 4.0]])
    assert rows.shape == (2, len(ctrl.kernel().gains))
    o = ctrl._limit_offset
    assert rows[0, o : o + 3].tolist() == [1.0, 2.0, 3.0] and rows[1, o] == 1e300
    assert np.array_equal(np.delete(rows[0], range(o, o + 3)), np.delete(ctrl.kernel().gains, range(o, o + 3)))
    with pytest.raises(Exception, match="torque limits"):
        ctrl.gain_rows([[1.0, 2.0]])


def test_route_at_another_speed():
    rt = route("iso_lane_change", cruise=2.5)
    assert rt.speed.cruise == 2.5 and rt.speed.v_start == 2.5 and rt.speed.v_end == 2.5


@pytest.mark.slow
def test_chunk_success_depends_on_the_torque_limit():
    rows = lane_change_chunk("unicycle", 3.4, [0.3, 5.0], [0.0])
    by_limit = {r["torque_limit"]: r for r in rows}
    assert by_limit[5.0]["success"] and by_limit[5.0]["gates_passed"] == 6
    assert not by_limit[0.3]["success"]  # 0.3 N m cannot balance the lane change
    assert by_limit[0.3]["peak_torque"] <= 0.3 + 1e-12


@pytest.mark.slow
def test_sweep_on_local_cluster(tmp_path):
    from appell.sweep import local_cluster

    with local_cluster(2) as cluster:
        df = lane_change_sweep(tmp_path, [3.0, 3.4], [0.3, 5.0], [0.0], scheduler=cluster.scheduler_address)
    assert len(df) == 4 and set(df["speed"]) == {3.0, 3.4}
    assert df.loc[df["torque_limit"] == 5.0, "success"].all()
    assert not df.loc[df["torque_limit"] == 0.3, "success"].any()
    assert (tmp_path / "lane_change.png").exists() and (tmp_path / "lane_change.csv").exists()


def test_chunk_on_the_lanes_reports_what_the_per_run_kernels_report():
    """A lane-change chunk runs on the lane kernels (saving its samples there): the same rows (issue #27)."""
    args = ("unicycle", 4.0, [1.0, 8.0], [-0.05, 0.05], 1e-3, 10, 300.0)
    on_lanes = lane_change_chunk(*args)
    per_run = lane_change_chunk(*args, lanes=False)
    assert {r["status"] for r in per_run} == {"fell", "finished"}  # runs that fall and runs that pass
    assert len({r["gates_passed"] for r in per_run}) >= 2
    for a, b in zip(on_lanes, per_run, strict=True):
        assert a.keys() == b.keys()
        for key, value in b.items():
            if isinstance(value, float) and not isinstance(value, bool):
                assert abs(a[key] - value) <= 1e-12 * max(1.0, abs(value)), (key, a[key], value)
            else:
                assert a[key] == value, key


def test_chunk_asks_for_the_lanes(monkeypatch):
    import appell.simulate as sim

    seen = []
    real = sim.simulate_batch

    def spy(*args, **kwargs):
        res = real(*args, **kwargs)
        seen.append((kwargs.get("lanes"), res.meta["kernel"]))
        return res

    monkeypatch.setattr(sim, "simulate_batch", spy)
    lane_change_chunk("unicycle", 4.0, [1.0, 8.0], [-0.05, 0.05], 1e-3, 10)
    lane_change_chunk("unicycle", 4.0, [1.0], [0.0], 1e-3, 10)  # one run: the per-run kernel
    assert seen == [(True, "lanes"), (False, "per-run")]
