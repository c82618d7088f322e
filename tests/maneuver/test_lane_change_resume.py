"""The lane-change study keeps each finished task's rows and resumes from them."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.sweep.lane_change import CHUNK_DIR, lane_change_sweep
from appell.sweep.spec import SweepError


def _chunks(out):
    return sorted((out / CHUNK_DIR).glob("*.json"))


@pytest.mark.slow
def test_a_second_call_reuses_the_finished_tasks(tmp_path):
    from rich.console import Console

    from appell.sweep import local_cluster

    args = ([3.4], [0.3, 5.0], [0.0])
    log = io.StringIO()
    with local_cluster(1) as cluster:
        first = lane_change_sweep(
            tmp_path, *args, chunk_size=1, scheduler=cluster.scheduler_address, progress=Console(file=log)
        )
        assert first.attrs["resumed_runs"] == 0 and len(_chunks(tmp_path)) == 2
        assert "lane change" in log.getvalue()
        # everything kept: no task runs, and no cluster is needed; a killed writer's file is removed
        stale = tmp_path / CHUNK_DIR / "0123.json.tmp99"
        stale.write_text("{")
        again = lane_change_sweep(tmp_path, *args, chunk_size=np.int64(1), dt=np.float64(1e-3))
        assert not stale.exists()
        assert again.attrs["resumed_runs"] == 2 and again.equals(first)
        summary = json.loads((tmp_path / "summary.json").read_text())
        assert summary["resumed_runs"] == 2 and summary["runs"] == 2
        # a lost and a damaged chunk file are recomputed, to the same rows
        lost, damaged = _chunks(tmp_path)
        lost.unlink()
        after_loss = lane_change_sweep(tmp_path, *args, chunk_size=1, scheduler=cluster.scheduler_address)
        assert after_loss.attrs["resumed_runs"] == 1 and after_loss.equals(first)
        damaged.write_text('{"key": "')
        after_damage = lane_change_sweep(tmp_path, *args, chunk_size=1, scheduler=cluster.scheduler_address)
        assert after_damage.attrs["resumed_runs"] == 1 and after_damage.equals(first)
        # a larger grid reuses the runs it shares with the first
        wider = lane_change_sweep(
            tmp_path, [3.4, 3.0], [0.3, 5.0], [0.0], chunk_size=1, scheduler=cluster.scheduler_address
        )
    assert wider.attrs["resumed_runs"] == 2 and len(wider) == 4 and len(_chunks(tmp_path)) == 4
    assert wider[wider["speed"] == 3.4].reset_index(drop=True).equals(first)


def test_a_chunk_of_other_runs_is_not_reused(tmp_path):
    from appell.sweep.lane_change import _chunk_key, _load_chunk, _store_chunk

    key = _chunk_key("unicycle", 3.4, [0.3], [0.0], 1e-3, None)
    assert key == _chunk_key("unicycle", np.float64(3.4), [0.3], [-0.0], np.float64(1e-3), None)
    assert _chunk_key("unicycle", 3.4, [1], [0.0], 1e-3, 80) == _chunk_key("unicycle", 3.4, [1.0], [0.0], 1e-3, 80.0)
    assert key != _chunk_key("unicycle", 3.4, [0.3], [0.0], 5e-4, None)
    assert key != _chunk_key("unicycle", 3.4, [0.3], [0.0], 1e-3, 80.0)
    _store_chunk(tmp_path, key, [{"speed": 3.4}])
    assert _load_chunk(tmp_path, key, 1) == [{"speed": 3.4}]
    assert _load_chunk(tmp_path, key, 2) is None  # rows for another grid of offsets
    other = _chunk_key("unicycle", 3.0, [0.3], [0.0], 1e-3, None)
    (tmp_path / f"{other}.json").write_text((tmp_path / f"{key}.json").read_text())
    assert _load_chunk(tmp_path, other, 1) is None  # a file copied under another task's name


def test_a_folder_in_use_or_a_bad_chunk_size_is_refused(tmp_path):
    from appell.sweep.run import _sweep_lock

    with _sweep_lock(tmp_path), pytest.raises(SweepError, match="in use by another sweep client"):
        lane_change_sweep(tmp_path, [3.4], [5.0])
    with pytest.raises(InvalidInputError, match="chunk_size=0"):
        lane_change_sweep(tmp_path, [3.4], [5.0], chunk_size=0)


def test_plain_progress_of_a_resumed_study_counts_from_the_runs_kept():
    from rich.console import Console

    from appell.progress import PlainProgress

    log = io.StringIO()
    bar = PlainProgress(Console(file=log, width=200))
    task = bar.add_task("lane change", total=4, completed=2)
    bar.advance(task, 2)
    assert log.getvalue().splitlines()[-1].startswith("lane change: 4/4")
