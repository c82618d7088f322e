"""Sweeps on Dask: specification, equality with single runs, fault tolerance, resume.

The seed paper's studies built on sweeps are tested in ``tests/papers/test_cao2024_studies.py``.
"""

from __future__ import annotations

import io
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from appell.cli import main
from appell.errors import ScenarioError
from appell.sweep import (
    SweepError,
    SweepSpec,
    chunk_path,
    evaluate,
    load,
    load_sweep,
    local_cluster,
    metrics_from_solution,
    read_manifest,
    run_sweep,
    shipped_sweeps,
    spec_from_dict,
)

SRC = Path(__file__).resolve().parents[2] / "src"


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


def _basin_toml(path: Path, *, num: int = 4, chunk: int = 5, t_final: float = 2.0) -> Path:
    """A small (theta0, gamma0) sweep file: ``num`` x 3 runs of ``t_final`` seconds."""
    path.write_text(
        f"""
name = "small"
base = "table3-set2"
chunk_size = {chunk}

[axes."initial.theta_deg"]
start = -20.0
stop = 20.0
num = {num}

[axes."initial.gamma_deg"]
values = [-5.0, 5.0, 30.0]

[axes."solver.t_final"]
values = [{t_final}]
"""
    )
    return path


# ----------------------------------------------------------------------------- specification
BAD = {
    "unknown-axis": ('[axes."initial.theta_dg"]\nvalues = [1.0]\n', "axes.initial.theta_dg", "unknown axis"),
    "unknown-section": ('[axes."modle.m_w"]\nvalues = [1.0]\n', "axes.modle.m_w", "unknown axis"),
    "bad-gain-index": ('[axes."controller.gains[6]"]\nvalues = [1.0]\n', "axes.controller.gains[6]", "unknown axis"),
    "empty-num": ('[axes."initial.theta_deg"]\nstart = 0.0\nstop = 1.0\nnum = 0\n', "axes.initial.theta_deg.num", ""),
    "empty-values": ('[axes."initial.theta_deg"]\nvalues = []\n', "axes.initial.theta_deg.values", ""),
    "empty-uniform": (
        '[axes."model.m_w"]\ndistribution = "uniform"\nlow = 2.0\nhigh = 2.0\n',
        "axes.model.m_w",
        "empty range",
    ),
    "negative-samples": (
        'samples = -3\n[axes."model.m_w"]\ndistribution = "uniform"\nlow = 1.0\nhigh = 2.0\n',
        "samples",
        "greater than or equal to 1",
    ),
    "no-samples": ('[axes."model.m_w"]\ndistribution = "normal"\nmean = 2.0\nstd = 0.1\n', "samples", "need samples"),
    "singular-angle": ('[axes."initial.theta_deg"]\nvalues = [10.0, 95.0]\n', "axes.initial.theta_deg", "95"),
    "unknown-metric": ('metrics = ["peak_spin"]\n[axes."initial.theta_deg"]\nvalues = [1.0]\n', "metrics[0]", ""),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_sweep_files_give_one_line_and_exit_2(capsys, tmp_path, case):
    body, key, words = BAD[case]
    head, _, rest = body.partition("[axes")
    path = tmp_path / f"{case}.toml"
    path.write_text(f'name = "bad"\n{head}\n[axes{rest}')
    with pytest.raises(ScenarioError) as info:
        load_sweep(path)
    assert f": {key}:" in str(info.value) and words in str(info.value)
    code, _, err = run_cli(capsys, "sweep", str(path), "--out", str(tmp_path / "o"), "--no-progress")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and key in lines[0], err
    assert not (tmp_path / "o").exists()


def test_design_grid_random_relative_link_and_hash():
    spec = spec_from_dict(
        {
            "base": "table3-set2",
            "chunk_size": 4,
            "samples": 3,
            "seed": 5,
            "axes": {
                "initial.theta_deg": {"values": [1.0, 8.0]},
                "controller.p_b": {"start": 10.0, "stop": 30.0, "num": 3, "link": ["controller.gains[4]"]},
                "model.m_w": {"distribution": "uniform", "low": 0.8, "high": 1.2, "relative": True},
            },
        }
    )
    assert spec.n_runs == 2 * 3 * 3 and spec.n_chunks == 5 and list(spec.chunk_range(4)) == [16, 17]
    d = spec.design()
    # first grid axis slowest, random draws innermost and shared by every grid point
    assert list(d["initial.theta_deg"][:9]) == [1.0] * 9 and d["initial.theta_deg"][9] == 8.0
    assert list(d["controller.p_b"][:6]) == [10.0, 10.0, 10.0, 20.0, 20.0, 20.0]
    draws = d["model.m_w"][:3]
    assert np.all(d["model.m_w"].reshape(-1, 3) == draws) and np.all((draws >= 1.6) & (draws <= 2.4))
    sc = spec.scenario(4)  # theta 1, p_b 20, second draw
    assert sc.controller.gains[2] == sc.controller.gains[4] == 20.0
    assert sc.model.m_w == pytest.approx(draws[1]) and sc.initial.theta_deg == 1.0
    assert sc.initial.gamma_deg == 8.0  # from the base
    # the same file gives the same draws; the hash ignores name and chunking, not the design
    again = spec.with_overrides(name="other", chunk_size=7)
    assert again.spec_hash() == spec.spec_hash() and np.all(again.design()["model.m_w"] == d["model.m_w"])
    assert spec.with_overrides(seed=6).spec_hash() != spec.spec_hash()
    with pytest.raises(ScenarioError, match=r"axes\.controller\.gains\[2\]: controller\.gains\[2\] is already swept"):
        spec_from_dict({"axes": {"controller.p_b": {"values": [1.0]}, "controller.gains[2]": {"values": [2.0]}}})
    with pytest.raises(ScenarioError, match=r"axes\.initial\.theta_deg: .*linearization"):
        spec_from_dict({"kind": "linear", "axes": {"initial.theta_deg": {"values": [1.0]}}})
    # an axis in degrees replaces a base angle given in radians
    rad = spec_from_dict(
        {"base": {"initial": {"theta": 0.1}}, "axes": {"initial.theta_deg": {"values": [3.0]}}}
    ).scenario(0)
    assert rad.initial.theta is None and rad.initial.radians("theta") == pytest.approx(math.radians(3.0))


def test_shipped_sweep_files_are_valid():
    names = shipped_sweeps()
    assert {"stability-map", "basin-theta-gamma", "basin-theta-psi", "robustness"} <= set(names)
    for name in names:
        spec = load_sweep(name)
        assert spec.n_runs > 10_000, name
    rob = load_sweep("robustness")
    assert rob.base.controller.gains == (15.0, 15.0, 30.0, 15.0, 15.0, 15.0)
    uncertain = [t for p, a in rob.axes.items() for t in (p, *a.link) if t.startswith("model.")]
    assert len(uncertain) == 11 and len([p for p in rob.axes if p.startswith("model.")]) == 10


# ----------------------------------------------------------------------------- correctness
def test_sweep_equals_single_runs(tmp_path, cluster):
    spec = spec_from_dict(
        {
            "name": "equal",
            "base": "table3-set2",
            "chunk_size": 3,
            "samples": 2,
            "seed": 11,
            "axes": {
                "initial.theta_deg": {"values": [3.0, 12.0]},
                "controller.p_b": {"values": [20.0, 30.0]},
                "model.h": {"distribution": "uniform", "low": 0.9, "high": 1.1, "relative": True},
                "solver.t_final": {"values": [2.0]},
            },
        }
    )
    from rich.console import Console

    shown = io.StringIO()
    res = run_sweep(spec, tmp_path / "eq", scheduler=cluster.scheduler_address, progress=Console(file=shown, width=120))
    assert sorted(res.computed) == list(range(spec.n_chunks)) and not res.skipped
    # a console that is not a terminal gets plain progress lines (a log stays readable)
    assert "equal: 8/8" in shown.getvalue() and "\x1b[" not in shown.getvalue()
    assert res.status_counts == {"finished": 8}
    df = load(tmp_path / "eq", require_complete=True)
    assert list(df["run_id"]) == list(range(spec.n_runs)) and df.attrs["complete"]
    assert set(spec.axes) | set(spec.metric_columns) <= set(df.columns)
    for i, row in df.iterrows():
        sc = spec.scenario(i)
        assert row["model.h"] == sc.model.h and row["controller.p_b"] == sc.controller.gains[2]
        ref = metrics_from_solution(sc.run(), spec)
        for key, value in ref.items():
            if key == "status":
                assert row[key] == value
            else:
                assert row[key] == pytest.approx(value, rel=1e-9, abs=1e-9, nan_ok=True), (i, key)


def test_open_loop_runs_fall_like_single_runs():
    spec = spec_from_dict(
        {
            "base": {"controller": {"type": "none"}, "solver": {"t_final": 3.0}},
            "axes": {"initial.gamma_deg": {"values": [2.0, 10.0]}, "model.m": {"values": [2.0, 4.0]}},
        }
    )
    df = evaluate(spec, threads=1)
    assert set(df["status"]) == {"fell"} and np.all(df["t_end"] < 3.0) and df["settle_time"].isna().all()
    for i, row in df.iterrows():
        ref = metrics_from_solution(spec.scenario(i).run(), spec)
        assert row["status"] == ref["status"]
        assert row["t_end"] == pytest.approx(ref["t_end"], abs=1e-12)
        assert row["peak_gamma_deg"] == pytest.approx(ref["peak_gamma_deg"], rel=1e-9)
        assert row["energy"] == pytest.approx(ref["energy"], rel=1e-9, abs=1e-12)


# ----------------------------------------------------------------------------- storage, resume
def test_resume_skips_done_chunks_and_refuses_another_spec(capsys, tmp_path, cluster):
    path = _basin_toml(tmp_path / "small.toml")
    out = tmp_path / "out"
    addr = cluster.scheduler_address
    code, _, err = run_cli(capsys, "sweep", str(path), "--out", str(out), "--scheduler", addr, "--no-progress")
    assert code == 0, err
    spec = load_sweep(path)
    m = read_manifest(out)
    assert m["spec_hash"] == spec.spec_hash() and m["chunk_size"] == 5 and m["total_runs"] == 12
    assert m["chunk_ids"] == [0, 1, 2] and m["axes"] == list(spec.axes)
    files = sorted((out / "runs").iterdir())
    assert [f.name for f in files] == [chunk_path(out, k).name for k in range(3)]
    before = {f.name: (f.stat().st_ino, f.stat().st_mtime_ns) for f in files}
    # a chunk lost since: only it is computed again
    chunk_path(out, 1).unlink()
    res = run_sweep(path, out, scheduler=addr, progress=False)
    assert res.computed == [1] and res.skipped == [0, 2]
    for name in (chunk_path(out, 0).name, chunk_path(out, 2).name):
        f = out / "runs" / name
        assert (f.stat().st_ino, f.stat().st_mtime_ns) == before[name]
    df = load(out, require_complete=True)
    assert list(df["run_id"]) == list(range(12))
    # nothing left to do: no cluster needed
    assert run_sweep(path, out, progress=False).computed == []
    # another spec, or another chunk size, into the same folder is refused in one line
    other = _basin_toml(tmp_path / "other.toml", num=5)
    code, _, err = run_cli(capsys, "sweep", str(other), "--out", str(out), "--scheduler", addr)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "different sweep" in err
    code, _, err = run_cli(capsys, "sweep", str(path), "--out", str(out), "--chunk-size", "4")
    assert code == 2 and "chunk_size = 5" in err
    with pytest.raises(SweepError, match="different sweep"):
        run_sweep(load_sweep(other), out, progress=False)


@pytest.mark.slow
def test_killed_worker_mid_sweep_every_run_exactly_once(tmp_path):
    path = _basin_toml(tmp_path / "kill.toml", num=100, chunk=20, t_final=5.0)  # 15 chunks of 20 runs of 5 s
    spec = load_sweep(path)
    out = tmp_path / "kill"
    from distributed import Client

    with local_cluster(2) as lc, Client(lc, set_as_default=False) as client:
        pids = list(client.run(os.getpid).values())
        killed: list[int] = []

        def killer() -> None:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not list((out / "runs").glob("chunk-*.parquet")):
                time.sleep(0.01)
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])

        thread = threading.Thread(target=killer, daemon=True)
        thread.start()
        res = run_sweep(spec, out, client=client, progress=False)
        thread.join(timeout=30)
        assert killed == [pids[0]]
        # the nanny restarted the killed worker; the sweep went on
        assert pids[0] not in client.run(os.getpid).values()
    assert len(res.computed) == spec.n_chunks and len(set(res.computed)) == spec.n_chunks
    df = load(out, require_complete=True)
    assert len(df) == spec.n_runs and list(df["run_id"]) == list(range(spec.n_runs))
    ref = evaluate(spec, range(0, 3), threads=1)
    assert np.allclose(df.loc[:2, "peak_theta_deg"], ref["peak_theta_deg"], rtol=1e-12)


@pytest.mark.slow
def test_interrupted_client_resumes_only_missing_chunks(tmp_path, cluster):
    path = _basin_toml(tmp_path / "long.toml", num=6, chunk=6, t_final=5.0)  # 40 chunks of 6 runs of 5 s
    text = path.read_text().replace("values = [-5.0, 5.0, 30.0]", "start = -30.0\nstop = 30.0\nnum = 40")
    path.write_text(text)
    spec = load_sweep(path)
    assert spec.n_chunks == 40
    out = tmp_path / "long"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]))
    code = (
        "from appell.cli import main; "
        f"main(['sweep', {str(path)!r}, '--out', {str(out)!r}, '--workers', '2', '--no-progress'])"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        env=env,
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and len(list((out / "runs").glob("chunk-*.parquet"))) < 3:
            assert proc.poll() is None, "the sweep process ended early"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client and its local cluster
        proc.wait(timeout=30)
    done = sorted((out / "runs").glob("chunk-*.parquet"))
    assert 3 <= len(done) < spec.n_chunks
    before = {f.name: (f.stat().st_ino, f.stat().st_mtime_ns, f.stat().st_size) for f in done}
    res = run_sweep(path, out, scheduler=cluster.scheduler_address, progress=False)
    ids = sorted(int(name[6:12]) for name in before)
    assert res.skipped == ids and sorted(res.computed) == sorted(set(range(spec.n_chunks)) - set(ids))
    for name, stat in before.items():
        f = out / "runs" / name
        assert (f.stat().st_ino, f.stat().st_mtime_ns, f.stat().st_size) == stat
    df = load(out, require_complete=True)
    assert len(df) == spec.n_runs and not df["run_id"].duplicated().any()
    assert list(df["run_id"]) == list(range(spec.n_runs))
    assert not list((out / "runs").glob(".*.tmp"))


def test_load_of_a_folder_without_manifest(tmp_path):
    with pytest.raises(SweepError, match="not a sweep folder"):
        load(tmp_path)
    assert isinstance(SweepSpec.model_validate({"axes": {"operating_point.speed": {"values": [1.0]}}}), SweepSpec)
