"""Regression tests of issue #16 "Hardening" (the items outside ``appell.simulate``).

Each test fails on the code before the fix: numbered by the issue's items.
"""

from __future__ import annotations

import errno
import json
import math
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from appell.cli import main, staged_output
from appell.errors import (
    InvalidInputError,
    InvalidParameterError,
    ScenarioError,
    SingularKinematicsError,
)
from appell.simulate import Solution
from appell.sweep import SweepError, check_chunks, chunk_path, evaluate, load, read_manifest, spec_from_dict
from appell.sweep.run import _sweep_lock
from appell.sweep.store import _prepare, _write_chunk

SRC = Path(__file__).resolve().parent.parent / "src"

SHORT = """
[operating_point]
speed = 5.0
[initial]
theta_deg = 5.0
[solver]
t_final = 0.05
[output]
name = "run"
figures = false
"""


def run(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def one_line_error(code: int, err: str, fragment: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    assert fragment in lines[0], lines[0]


def tiny_run(tmp_path: Path, name: str = "r.npz", meta: dict | None = None) -> Path:
    t = np.linspace(0.0, 0.5, 51)
    from appell.models.unicycle import INPUT_NAMES, STATE_NAMES, TABLE_2

    x = np.zeros((len(t), len(STATE_NAMES)))
    x[:, STATE_NAMES.index("theta")] = 0.05 * np.sin(t)
    x[:, STATE_NAMES.index("sigma2")] = 10.0
    sol = Solution(
        t,
        x,
        np.zeros((len(t), 3)),
        "finished",
        "ok",
        STATE_NAMES,
        INPUT_NAMES,
        meta or {"model": "Unicycle", "params": dict(TABLE_2), "controller": "none"},
    )
    path = tmp_path / name
    if name.endswith(".csv"):
        sol.to_csv(path)
    else:
        with open(path, "wb") as fh:  # Solution.to_npz appends .npz; write under any name
            np.savez(
                fh,
                t=sol.t,
                x=sol.x,
                u=sol.u,
                status=sol.status,
                message=sol.message,
                state_names=np.array(sol.state_names),
                input_names=np.array(sol.input_names),
                meta=json.dumps(sol.meta),
            )
    return path


# ----------------------------------------------------------------------------- 3. animate
def test_animate_refuses_to_overwrite_its_input(capsys, tmp_path):
    src = tiny_run(tmp_path)
    before = src.read_bytes()
    code, _, err = run(capsys, "animate", str(src), "--out", str(src))
    one_line_error(code, err, "is the input run itself")
    assert src.read_bytes() == before
    # the same file under another spelling, and an NPZ named .html without --out
    code, _, err = run(capsys, "animate", str(src), "--out", str(tmp_path / "." / "r.npz"))
    one_line_error(code, err, "is the input run itself")
    html_named = tiny_run(tmp_path, "r.html")
    before = html_named.read_bytes()
    code, _, err = run(capsys, "animate", str(html_named))
    one_line_error(code, err, "is the input run itself")
    assert html_named.read_bytes() == before


def test_animate_writes_next_to_the_input(capsys, tmp_path):
    src = tiny_run(tmp_path)
    code, out, err = run(capsys, "animate", str(src))
    assert code == 0, err
    assert (tmp_path / "r.html").is_file() and "written" in out


# ----------------------------------------------------------------------------- 4. sweep axes
@pytest.mark.parametrize(
    "axes",
    [
        {"initial.theta": {"values": [0.1]}, "initial.theta_deg": {"values": [20.0]}},
        {"initial.theta_deg": {"values": [20.0]}, "initial.theta": {"values": [0.1]}},
        {"initial.theta": {"values": [0.1], "link": ["initial.theta_deg"]}},
        {"initial.gamma_deg": {"values": [1.0], "link": ["initial.gamma"]}},
    ],
)
def test_two_axes_on_one_quantity_are_refused(axes):
    with pytest.raises(ScenarioError, match="same quantity"):
        spec_from_dict({"axes": axes})


def test_an_axis_replaces_the_base_angle_in_the_other_unit():
    spec = spec_from_dict({"base": {"initial": {"theta_deg": 20.0}}, "axes": {"initial.theta": {"values": [0.1]}}})
    sc = spec.scenario(0)
    assert sc.initial.values() == {"theta": 0.1}
    assert sc.build()[1][spec.model_class.state_names.index("theta")] == pytest.approx(0.1)


# ----------------------------------------------------------------------------- 5. chunk identity
def _linear_spec(**over):
    data = {
        "name": "lin",
        "kind": "linear",
        "chunk_size": 2,
        "axes": {"operating_point.speed": {"values": [1.0, 2.0, 3.0, 4.0]}},
    }
    data.update(over)
    return spec_from_dict(data)


def _write_all(out: Path, spec) -> None:
    _prepare(out, spec)
    for k in range(spec.n_chunks):
        _write_chunk(out, k, evaluate(spec, spec.chunk_range(k)), spec.spec_hash())


def test_chunks_carry_their_identity(tmp_path):
    import pyarrow.parquet as pq

    spec = _linear_spec()
    _write_all(tmp_path, spec)
    meta = pq.read_metadata(chunk_path(tmp_path, 1)).metadata
    assert meta[b"appell.spec_hash"].decode() == spec.spec_hash() and meta[b"appell.chunk"] == b"1"
    assert check_chunks(tmp_path, spec) == ({0, 1}, {})
    assert load(tmp_path, require_complete=True)["run_id"].tolist() == [0, 1, 2, 3]


def test_a_chunk_of_another_sweep_is_not_loaded(tmp_path):
    spec = _linear_spec()
    other = _linear_spec(axes={"operating_point.speed": {"values": [5.0, 6.0, 7.0, 8.0]}})
    a, b = tmp_path / "a", tmp_path / "b"
    _write_all(a, spec)
    _write_all(b, other)
    os.replace(chunk_path(b, 1), chunk_path(a, 1))  # same row count, another spec
    done, rejected = check_chunks(a, spec)
    assert done == {0} and "spec hash" in rejected[1]
    df = load(a)
    assert df["run_id"].tolist() == [0, 1] and not df.attrs["complete"] and 1 in df.attrs["rejected"]
    with pytest.raises(SweepError, match="spec hash"):
        load(a, require_complete=True)


def test_a_chunk_holding_another_chunks_rows_is_rejected(tmp_path):
    spec = _linear_spec()
    _write_all(tmp_path, spec)
    import shutil

    shutil.copy(chunk_path(tmp_path, 0), chunk_path(tmp_path, 1))
    done, rejected = check_chunks(tmp_path, spec)
    assert done == {0} and "chunk id" in rejected[1]
    assert load(tmp_path)["run_id"].tolist() == [0, 1]  # no "duplicate run ids" forever


def test_resume_quarantines_and_recomputes_foreign_chunks(tmp_path):
    from distributed import Client

    from appell.sweep import run_sweep

    spec = _linear_spec()
    _write_all(tmp_path, spec)
    import shutil

    shutil.copy(chunk_path(tmp_path, 0), chunk_path(tmp_path, 1))
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
        res = run_sweep(spec, tmp_path, client=client, progress=False)
    assert res.computed == [1] and res.skipped == [0]
    assert any("quarantine" in n for n in res.notes)
    assert len(list((tmp_path / "quarantine").iterdir())) == 1
    df = load(tmp_path, require_complete=True)
    assert df["run_id"].tolist() == [0, 1, 2, 3] and df.attrs["rejected"] == {}


def test_resume_notes_another_appell_version(tmp_path):
    spec = _linear_spec()
    _write_all(tmp_path, spec)
    m = read_manifest(tmp_path)
    m["appell_version"] = "0.0.1"
    (tmp_path / "manifest.json").write_text(json.dumps(m))
    notes = _prepare(tmp_path, spec)
    assert len(notes) == 1 and "appell 0.0.1" in notes[0]


# ----------------------------------------------------------------------------- 7. atomic outputs
def _old_output(out: Path) -> None:
    out.mkdir()
    (out / "run.csv").write_text("old csv")
    (out / "run.npz").mkdir()  # a folder where a file must go


def test_staged_output_checks_every_target_before_moving(tmp_path):
    out = tmp_path / "out"
    _old_output(out)
    with pytest.raises(InvalidInputError, match="is a folder"):
        with staged_output(out) as stage:
            (stage / "run.csv").write_text("new csv")
            (stage / "run.npz").write_text("new npz")
    assert (out / "run.csv").read_text() == "old csv"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no .out-XXXX left


def test_staged_output_rolls_back_when_a_move_fails(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.csv").write_text("old a")
    (out / "b.csv").write_text("old b")
    real = os.replace

    def failing(src, dst):
        if Path(dst).name == "b.csv" and "previous" not in str(src):
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real(src, dst)

    with pytest.raises(InvalidInputError, match="No space left on device"):
        with staged_output(out) as stage:
            (stage / "a.csv").write_text("new a")
            (stage / "b.csv").write_text("new b")
            monkeypatch.setattr(os, "replace", failing)
    monkeypatch.undo()
    assert (out / "a.csv").read_text() == "old a" and (out / "b.csv").read_text() == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_simulate_leaves_the_old_run_when_a_target_is_a_folder(capsys, tmp_path):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    out = tmp_path / "out"
    _old_output(out)
    code, _, err = run(capsys, "simulate", str(sc), "--out", str(out))
    one_line_error(code, err, "run.npz: is a folder")
    assert (out / "run.csv").read_text() == "old csv"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "short.toml"]


def test_simulate_on_a_full_disk_is_one_line_and_keeps_the_old_run(capsys, tmp_path, monkeypatch):
    sc = tmp_path / "short.toml"
    sc.write_text(SHORT)
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.csv").write_text("old csv")

    def full(self, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(args[0] if args else ""))

    monkeypatch.setattr(Solution, "to_npz", full)
    code, _, err = run(capsys, "simulate", str(sc), "--out", str(out))
    one_line_error(code, err, "No space left on device")
    assert (out / "run.csv").read_text() == "old csv"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "short.toml"]


# ----------------------------------------------------------------------------- 8. sizes
@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        ({"axes": {"initial.theta_deg": {"start": 0.0, "stop": 1.0, "num": 10**9}}}, "GiB of memory"),
        (
            {
                "axes": {
                    "initial.theta_deg": {"start": 0.0, "stop": 1.0, "num": 10**5},
                    "initial.gamma_deg": {"start": 0.0, "stop": 1.0, "num": 10**5},
                }
            },
            "1e+10 runs",
        ),
        (
            {"axes": {"model.m_w": {"distribution": "uniform", "low": 1.0, "high": 2.0}}, "samples": 10**9},
            "GiB of memory",
        ),
    ],
)
def test_huge_sweeps_are_refused_with_an_estimate(data, fragment, monkeypatch):
    monkeypatch.delenv("APPELL_MEMORY_LIMIT", raising=False)
    with pytest.raises(ScenarioError, match=re.escape(fragment)):
        spec_from_dict(data)


def test_memory_budget_is_configurable(monkeypatch):
    data = {"axes": {"initial.theta_deg": {"start": 0.0, "stop": 1.0, "num": 1000}}}
    monkeypatch.setenv("APPELL_MEMORY_LIMIT", "10K")
    with pytest.raises(ScenarioError, match=re.escape("above the budget of 9.77 KiB")):
        spec_from_dict(data)
    monkeypatch.setenv("APPELL_MEMORY_LIMIT", "1G")
    assert spec_from_dict(data).n_runs == 1000


def test_long_runs_are_refused_with_an_estimate(tmp_path, monkeypatch):
    monkeypatch.delenv("APPELL_MEMORY_LIMIT", raising=False)
    p = tmp_path / "long.toml"
    p.write_text("[solver]\ndt = 1e-5\nt_final = 50000.0\n")
    with pytest.raises(ScenarioError, match=r"solver: .*TiB of memory"):
        from appell.scenario import load_scenario

        load_scenario(p)


# ----------------------------------------------------------------------------- 10. models
@pytest.mark.parametrize("params", [{"J_z": 0.5}, {"J_x": 1.0}, {"J_y": 1.0}, {"J_x": 0.01, "J_y": 0.01, "J_z": 0.03}])
def test_inertias_must_satisfy_the_triangle_inequality(params):
    from appell.models.unicycle import Unicycle

    with pytest.raises(InvalidParameterError, match="no rigid body"):
        Unicycle(**params)


def test_a_flat_body_is_a_rigid_body():
    from appell.models.unicycle import Unicycle

    assert Unicycle(J_x=0.1, J_y=0.1, J_z=0.2).params["J_z"] == 0.2


def test_rhs_and_jacobian_refuse_the_singular_configuration(unicycle):
    x = unicycle.initial_state(5.0, theta=0.1)
    for name in ("theta", "gamma"):
        y = x.copy()
        y[unicycle.state_index(name)] = math.pi / 2
        with pytest.raises(SingularKinematicsError, match="singular configuration"):
            unicycle.rhs(y)
        with pytest.raises(SingularKinematicsError):
            unicycle.jacobian(y)
        with pytest.raises(SingularKinematicsError, match=r"x\[1\]"):
            unicycle.rhs(np.stack([x, y]))
    assert unicycle.singular(x) is not True and not np.any(unicycle.singular(x))
    assert np.all(np.isfinite(unicycle.rhs(x)))


def test_non_finite_analysis_results_are_an_error(capsys):
    code, out, err = run(capsys, "analyze", "--param", "m_w=1e308")
    one_line_error(code, err, "non-finite")
    assert "nan" not in out


def test_linalg_failures_of_the_analysis_are_one_line(capsys):
    code, _, err = run(capsys, "analyze", "--param", "J_x=1e308", "--param", "J_y=1e308", "--param", "J_z=1e308")
    one_line_error(code, err, "")


# ----------------------------------------------------------------------------- 11. concurrent clients
def test_a_second_client_is_refused_with_the_holders_pid(tmp_path):
    out = tmp_path / "sw"
    code = textwrap.dedent(
        f"""
        import sys, time
        from pathlib import Path
        from appell.sweep.run import _sweep_lock
        with _sweep_lock(Path({str(out)!r})):
            print("locked", flush=True)
            sys.stdin.readline()
        """
    )
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    with subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env) as proc:
        try:
            assert proc.stdout.readline().strip() == b"locked"
            with pytest.raises(SweepError, match=f"pid {proc.pid}"):
                with _sweep_lock(out):
                    pass
        finally:
            proc.stdin.close()
            proc.wait(timeout=60)
    with _sweep_lock(out):  # released with its holder
        pass


def test_the_lock_holder_keeps_its_temporary_files(tmp_path):
    """Start-up cleanup runs under the lock: a refused client deletes nothing."""
    spec = _linear_spec()
    _prepare(tmp_path, spec)
    tmp = tmp_path / "runs" / ".chunk-000000.parquet.123.abcdef.tmp"
    tmp.write_bytes(b"in flight")
    from appell.sweep import run_sweep

    with _sweep_lock(tmp_path):
        # fcntl locks are per open file description: a second open in this process conflicts too
        with pytest.raises(SweepError, match="in use by another sweep client"):
            run_sweep(spec, tmp_path, progress=False)
        assert tmp.read_bytes() == b"in flight"


# ----------------------------------------------------------------------------- 12. small ones
def test_a_nan_gain_names_its_value(capsys, tmp_path):
    p = tmp_path / "nan.toml"
    p.write_text("[controller]\ngains = [nan, 15.0, 30.0, 15.0, 15.0, 15.0]\n")
    code, _, err = run(capsys, "simulate", str(p), "--out", str(tmp_path / "o"))
    one_line_error(code, err, "gains[0] = nan")
    assert "(got [nan, 15.0" in err


def test_vmax_error_names_the_option(capsys, tmp_path):
    code, _, err = run(capsys, "locus", "--vmax", "1e300", "--out", str(tmp_path / "o"))
    one_line_error(code, err, "--vmax")


def test_a_placeholder_in_the_runs_metadata_is_not_substituted(tmp_path):
    from appell.models.unicycle import TABLE_2
    from appell.viz.animation import write_html

    meta = {"model": "Unicycle", "params": dict(TABLE_2), "controller": "@@DATA@@ @@THREE@@", "scenario": "@@CSS@@"}
    sol = Solution.load(tiny_run(tmp_path, meta=meta))
    sol = Solution(sol.t, sol.x, sol.u, sol.status, "@@DATA@@ @@VIEWER@@", sol.state_names, sol.input_names, meta)
    out = write_html(sol, tmp_path / "v.html")
    text = out.read_text(encoding="utf-8")
    assert text.count('<script type="application/json" id="appell-data">') == 1

    payload = re.search(r'id="appell-data">(.*?)</script>', text, re.S).group(1)
    data = json.loads(payload)
    assert "@@DATA@@" in json.dumps(data)  # kept literally in the data
    clean = write_html(Solution.load(tiny_run(tmp_path, "c.npz")), tmp_path / "c.html").read_text(encoding="utf-8")
    assert text.count("OrbitControls") == clean.count("OrbitControls")  # no asset inserted twice
    assert abs(len(text) - len(clean)) < 10_000


def test_an_empty_scenario_is_refused(capsys, tmp_path):
    p = tmp_path / "empty.toml"
    p.write_text("# nothing\n\n")
    code, _, err = run(capsys, "simulate", str(p), "--out", str(tmp_path / "o"))
    one_line_error(code, err, "the scenario file is empty")
    assert not (tmp_path / "o").exists()


def test_a_fifo_scenario_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "s.toml"
    os.mkfifo(fifo)
    proc = subprocess.run(
        [sys.executable, "-m", "appell.cli", "simulate", str(fifo), "--out", str(tmp_path / "o")],
        env={**os.environ, "PYTHONPATH": str(SRC)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "not a regular file" in proc.stderr and "Traceback" not in proc.stderr


def test_load_reads_a_study_folder(tmp_path):
    spec = _linear_spec()
    _write_all(tmp_path / "study" / "a", spec)
    _write_all(tmp_path / "study" / "b", spec)
    (tmp_path / "study" / "summary.json").write_text("{}")
    got = load(tmp_path / "study")
    assert set(got) == {"a", "b"} and got["a"]["run_id"].tolist() == [0, 1, 2, 3]
    with pytest.raises(SweepError, match="not a sweep folder"):
        load(tmp_path)


def test_the_rolling_disc_refuses_lying_flat():
    from appell.models.rolling_disc import RollingDisc

    disc = RollingDisc()
    x = disc.operating_point(2.0)
    assert np.all(np.isfinite(disc.rhs(x)))
    x[disc.state_index("theta")] = -math.pi / 2
    with pytest.raises(SingularKinematicsError, match="lies flat"):
        disc.rhs(x)


def test_a_sweep_whose_random_draws_are_not_rigid_bodies_is_refused_up_front():
    axis = {"distribution": "uniform", "low": 0.8, "high": 1.2, "relative": True}
    with pytest.raises(ScenarioError, match=r"axes: run \d+ .*no rigid body"):
        spec_from_dict({"samples": 50, "axes": {"model.J_x": axis, "model.J_y": axis}})
    # the shipped robustness sweep draws J_x and J_y with one factor: every draw is a rigid body
    from appell.sweep import load_sweep

    spec = load_sweep("robustness")
    assert spec.axes["model.J_x"].link == ("model.J_y",) and "model.J_y" not in spec.axes


def test_chunks_too_large_for_memory_are_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.delenv("APPELL_MEMORY_LIMIT", raising=False)
    axes = {"initial.theta_deg": {"start": 0.0, "stop": 1.0, "num": 10**6}}
    with pytest.raises(ScenarioError, match=r"chunk_size: one chunk .* GiB of memory"):
        spec_from_dict({"chunk_size": 10**6, "axes": axes})
    spec = spec_from_dict({"chunk_size": 100, "axes": axes})
    with pytest.raises(ScenarioError, match="chunk_size: one chunk"):
        spec.with_overrides(chunk_size=10**6)
    p = tmp_path / "s.toml"
    p.write_text('[axes."initial.theta_deg"]\nstart = 0.0\nstop = 1.0\nnum = 1000000\n')
    code, _, err = run(capsys, "sweep", str(p), "--chunk-size", "1000000", "--out", str(tmp_path / "o"))
    one_line_error(code, err, "chunk_size: one chunk")
    assert not (tmp_path / "o").exists()
