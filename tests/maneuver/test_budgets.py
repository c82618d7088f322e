"""Sizes refused before anything runs, with the estimate and the key to change (issue #22, item 8)."""

from __future__ import annotations

import pytest

from appell._validate import check_budget
from appell.errors import InvalidInputError
from appell.motion.paths import MAX_PROFILE_DURATION, Line, Path, PathError, SpeedProfile


def test_check_budget_states_the_count_the_memory_and_the_fix(monkeypatch):
    monkeypatch.setenv("APPELL_MEMORY_LIMIT", "1M")
    with pytest.raises(InvalidInputError, match=r"the job has 3e\+03 runs \(about .*\), more than 1e\+03; use less"):
        check_budget("the job", 3000, 1000, "runs", "use less", need=8.0 * 3000)
    with pytest.raises(InvalidInputError, match=r"the job with 500 runs needs about 3.81 MiB of memory.*; use less"):
        check_budget("the job", 500, 1000, "runs", "use less", need=4e6)
    with pytest.raises(InvalidInputError, match="nan runs"):
        check_budget("the job", float("nan"), 1000, "runs", "use less")
    check_budget("the job", 500, 1000, "runs", "use less", need=1e3)  # within both


def test_speed_profile_refuses_a_grid_too_fine_or_a_path_too_long():
    with pytest.raises(PathError, match=r"speed spacing = 1e-09 m on a path of 20 m: .* 2e\+10 grid points"):
        SpeedProfile(20.0, 2.0, 0.5, 0.8, spacing=1e-9)
    with pytest.raises(PathError, match=r"on a path of 1e\+09 m: the speed profile has 1e\+11 grid points"):
        SpeedProfile(1e9, 2.0, 0.5, 0.8)


def test_speed_profile_refuses_a_duration_beyond_the_reference_table():
    with pytest.raises(PathError, match=r"speed accel = 1e-12 m/s\^2.*lasts 6.3\de\+06 s, more than 200000 s"):
        SpeedProfile(20.0, 2.0, 1e-12, 0.8)
    # the duration is 2 sqrt(L / a) for a triangle profile: just inside and just outside the limit
    sp = SpeedProfile(20.0, 1e3, 1e-8, 1e-8)
    assert sp.duration == pytest.approx(2 * (20.0 / 1e-8) ** 0.5, rel=1e-3)
    assert sp.duration < MAX_PROFILE_DURATION
    with pytest.raises(PathError, match="lasts"):
        SpeedProfile(20.0, 1e3, 1e-9, 1e-9)


def test_path_follower_refuses_tables_too_large_before_designing():
    from appell.control.pathfollow import PathFollower
    from appell.models.registry import create_model

    path = Path([Line(20.0)])
    speed = SpeedProfile(20.0, 2.0, 0.5, 0.8, v_start=2.0, v_end=2.0)
    model = create_model("unicycle")
    with pytest.raises(InvalidInputError, match=r"reference table .* t_pad = 1e\+06 s.*5e\+07 samples.*than 1e\+07"):
        PathFollower(path, speed, t_pad=1e6, spacing=1.0).bind(model)
    with pytest.raises(InvalidInputError, match=r"path table .*2e\+09 m of run-out.*shorten the path or t_pad"):
        PathFollower(path, speed, t_pad=1e9).bind(model)
    with pytest.raises(InvalidInputError, match=r"path table .* spacing = 1e-09 m.*raise spacing"):
        PathFollower(path, speed, spacing=1e-9).bind(model)
    with pytest.raises(InvalidInputError, match=r"spacing=0 must be positive"):
        PathFollower(path, speed, spacing=0.0)  # refused where it enters, before any bind


def test_lane_change_study_too_large_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    from appell.sweep.lane_change import lane_change_grid, lane_change_sweep

    monkeypatch.setenv("APPELL_MEMORY_LIMIT", "4G")
    with pytest.raises(InvalidInputError, match=r"4e\+06 runs needs about 7.45 GiB.*--grid or grid=, now 2000"):
        lane_change_grid(grid=2000)
    with pytest.raises(InvalidInputError, match=r"3.6e\+10 runs .*more than 1e\+09.*offsets=, now 1000000000"):
        lane_change_grid(offsets=1_000_000_000)
    monkeypatch.setenv("APPELL_MEMORY_LIMIT", "1M")
    out = tmp_path / "lc"
    with pytest.raises(InvalidInputError, match=r"2 speeds x 2 torque limits x 1000 offsets.*fewer speeds"):
        lane_change_sweep(out, [3.0, 3.4], [1.0, 5.0], [0.001 * k for k in range(1000)])
    assert not out.exists()
    # one task's trajectories: 50 runs x 1,100 samples x 18 numbers
    monkeypatch.setenv("APPELL_MEMORY_LIMIT", "5M")
    with pytest.raises(InvalidInputError, match=r"one task of the lane-change study \(50 runs"):
        lane_change_sweep(out, [3.0], [1.0 + k for k in range(50)], [0.0])
    assert not out.exists()


def test_a_preview_longer_than_the_profile_is_refused():
    """Issue #22 review: preview = 1e9 s ran, leaning 7 deg on a straight start."""
    from appell.control.pathfollow import PathFollower

    path = Path([Line(20.0)])
    speed = SpeedProfile(20.0, 2.0, 0.5, 0.8, v_start=2.0, v_end=2.0)
    with pytest.raises(InvalidInputError, match=r"preview=1e\+09 s is longer than the speed profile"):
        PathFollower(path, speed, preview=1e9)
    assert PathFollower(path, speed, preview=0.5).preview == 0.5
