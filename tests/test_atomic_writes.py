"""Issue #22, item 6: every file appell writes is atomic and never written through a link.

:mod:`appell._atomic` writes to a temporary name in the destination's folder and renames it
over the destination; the sweeps' and studies' lock file ``DIR/.lock`` is created
exclusively. Tested here: the helpers themselves; a symbolic link planted at the lock path
and at the outputs (CSV, Parquet, PNG, SVG, JSON, HTML, NPZ) of real writers leaves the
file it points to untouched and leaves a regular file; a writer that raises leaves the
previous file and no temporary file; a writer killed (SIGKILL) in the middle of a PNG
leaves the previous PNG; and a scan of ``src/appell`` finds no raw writer outside the helper.
"""

from __future__ import annotations

import ast
import json
import os
import signal
import stat
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

from appell import _atomic
from appell._atomic import (
    LockBusyError,
    atomic_open,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    exclusive_lock,
    is_temp_name,
    remove_stale_temps,
)
from appell.cli import main
from appell.sweep import SweepError
from appell.sweep.run import _sweep_lock

SRC = Path(__file__).resolve().parent.parent / "src"
PRECIOUS = "precious data that no appell output may touch\n"


def _plant(link: Path, victim: Path) -> None:
    """A symbolic link at ``link`` to ``victim`` (a file holding :data:`PRECIOUS`)."""
    victim.write_text(PRECIOUS)
    link.parent.mkdir(parents=True, exist_ok=True)
    os.symlink(victim, link)


def _regular(path: Path) -> bool:
    return stat.S_ISREG(os.lstat(path).st_mode)


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if is_temp_name(p.name))


# ----------------------------------------------------------------------------- the helpers
def test_atomic_writes_replace_a_link_and_never_follow_it(tmp_path):
    for k, write in enumerate(
        [
            lambda p: atomic_write_text(p, "new text"),
            lambda p: atomic_write_bytes(p, b"new text"),
            lambda p: _via_open(p),
            lambda p: _via_path(p),
        ]
    ):
        link = tmp_path / f"out{k}.csv"
        victim = tmp_path / f"victim{k}.txt"
        _plant(link, victim)
        write(link)
        assert victim.read_text() == PRECIOUS
        assert _regular(link) and link.read_text() == "new text"
    assert _temps(tmp_path) == []


def _via_open(path: Path) -> None:
    with atomic_open(path, "w") as fh:
        fh.write("new ")
        fh.write("text")


def _via_path(path: Path) -> None:
    with atomic_path(path, suffix=".csv") as tmp:
        assert tmp.parent == path.parent and tmp.suffix == ".csv" and tmp.exists()
        tmp.write_text("new text")


def test_a_dangling_link_is_replaced_too(tmp_path):
    link = tmp_path / "summary.json"
    os.symlink(tmp_path / "nowhere" / "file", link)
    atomic_write_text(link, "{}")
    assert _regular(link) and link.read_text() == "{}"
    assert not (tmp_path / "nowhere").exists()


@pytest.mark.parametrize("how", ["open", "path", "rename"])
def test_a_writer_that_raises_leaves_the_previous_file_and_no_temporary(tmp_path, monkeypatch, how):
    path = tmp_path / "rows.csv"
    path.write_text("the previous, complete file")
    with pytest.raises(OSError, match="No space left"):
        if how == "open":
            with atomic_open(path, "w") as fh:
                fh.write("half of the ")
                raise OSError(28, "No space left on device")
        elif how == "path":
            with atomic_path(path) as tmp:
                tmp.write_text("half of the ")
                raise OSError(28, "No space left on device")
        else:

            def full(src, dst):
                raise OSError(28, "No space left on device")

            monkeypatch.setattr(os, "replace", full)  # the rename itself fails
            atomic_write_text(path, "the new file")
    monkeypatch.undo()
    assert path.read_text() == "the previous, complete file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rows.csv"]


def test_the_temporary_name_is_created_exclusively(tmp_path, monkeypatch):
    """A link planted at the (guessed) temporary name is refused, not written through."""
    victim = tmp_path / "victim.txt"
    monkeypatch.setattr(_atomic.secrets, "token_hex", lambda n: "deadbeef")
    guessed = _atomic._temp_path(tmp_path / "out.png")
    _plant(guessed, victim)
    with pytest.raises(FileExistsError):
        atomic_write_bytes(tmp_path / "out.png", b"\x89PNG")
    assert victim.read_text() == PRECIOUS and not (tmp_path / "out.png").exists()


def test_permissions_are_those_of_open_or_of_the_file_replaced(tmp_path):
    umask = os.umask(0o022)
    try:
        fresh = atomic_write_text(tmp_path / "fresh.txt", "x")
        assert stat.S_IMODE(fresh.stat().st_mode) == 0o644
        private = tmp_path / "private.txt"
        private.write_text("old")
        private.chmod(0o600)
        atomic_write_text(private, "new")
        assert stat.S_IMODE(private.stat().st_mode) == 0o600 and private.read_text() == "new"
        forced = atomic_write_bytes(tmp_path / "cache.bin", b"x", permissions=0o600)
        assert stat.S_IMODE(forced.stat().st_mode) == 0o600
    finally:
        os.umask(umask)


def test_atomic_open_takes_only_write_modes(tmp_path):
    for mode in ("r", "a", "w+", "rb"):
        with pytest.raises(ValueError, match="is not one of"):
            with atomic_open(tmp_path / "x", mode):
                pass
    assert list(tmp_path.iterdir()) == []


def test_stale_temporaries_are_recognised_and_removed(tmp_path):
    stale = [
        ".lane_change.png.123.0a1b2c3d.tmp",
        ".chunk-000003.parquet.9.ffffffff.tmp",
        ".run.gif.77.12345678.tmp.gif",
    ]
    kept = ["lane_change.png", ".lock", "data.tmp", ".x.12.nothex00.tmp", ".hidden"]
    for name in stale + kept:
        (tmp_path / name).write_text("x")
    (tmp_path / ".folder.1.00000000.tmp").mkdir()
    assert sorted(p.name for p in remove_stale_temps(tmp_path)) == sorted(stale)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*kept, ".folder.1.00000000.tmp"])
    assert remove_stale_temps(tmp_path / "missing") == []
    assert is_temp_name(_atomic._temp_path(tmp_path / "a.csv").name)
    assert is_temp_name(_atomic._temp_path(tmp_path / "a.mp4", ".mp4").name)


# ----------------------------------------------------------------------------- the lock
def test_a_link_planted_at_the_lock_leaves_its_target_untouched(tmp_path):
    out = tmp_path / "lc"
    victim = tmp_path / "file"
    _plant(out / ".lock", victim)
    with _sweep_lock(out):
        assert _regular(out / ".lock")
        assert (out / ".lock").read_text() == f"{os.getpid()}\n"
    assert victim.read_text() == PRECIOUS
    assert not os.path.lexists(out / ".lock")  # removed on release


def test_a_stale_lock_file_is_taken_over(tmp_path):
    (tmp_path / ".lock").write_text("999999999\n")  # left by a client that died
    with _sweep_lock(tmp_path):
        assert (tmp_path / ".lock").read_text() == f"{os.getpid()}\n"
    assert not (tmp_path / ".lock").exists()


def test_a_lock_path_that_is_a_folder_is_refused(tmp_path):
    (tmp_path / ".lock").mkdir()
    with pytest.raises(SweepError, match=r"\.lock: cannot create the lock file"):
        with _sweep_lock(tmp_path):
            pass
    assert (tmp_path / ".lock").is_dir()


def test_the_lock_is_exclusive_and_names_its_holder(tmp_path):
    path = tmp_path / ".lock"
    with exclusive_lock(path) as fd:
        assert fd >= 0
        with pytest.raises(LockBusyError) as info:
            with exclusive_lock(path):
                pass  # pragma: no cover
        assert info.value.holder == str(os.getpid())
    with exclusive_lock(path):  # free again
        pass


def test_the_lock_never_has_two_holders(tmp_path):
    """Threads taking and releasing the lock at once (the file is created and removed each time)."""
    path = tmp_path / ".lock"
    holders, most, taken = [0], [0], [0]
    guard = threading.Lock()

    def worker() -> None:
        mine = 0
        for _ in range(100_000):  # a bound, not a timing: each thread takes the lock 50 times
            if mine == 50:
                return
            try:
                with exclusive_lock(path):
                    with guard:
                        holders[0] += 1
                        most[0] = max(most[0], holders[0])
                        taken[0] += 1
                    mine += 1
                    with guard:
                        holders[0] -= 1
            except LockBusyError:
                pass

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert most[0] == 1 and taken[0] == 200
    assert not path.exists()


# ----------------------------------------------------------------------------- real writers
def _fake_rows(speed: float, limit: float, offset: float, status: str) -> list[dict]:
    ok = status == "finished"
    return [
        {
            "speed": speed,
            "torque_limit": limit,
            "offset": offset,
            "status": status,
            "gates_passed": 5 if ok else 2,
            "n_gates": 5,
            "success": ok,
            "peak_torque": limit,
            "saturated_fraction_M_b": 0.25,
            "peak_alpha_dot": 12.0,
        }
    ]


def _prepared_study(out: Path) -> tuple[list[float], list[float]]:
    """A lane-change folder whose every task is already done (no cluster is started)."""
    from appell.sweep.lane_change import CHUNK_DIR, _chunk_key, _store_chunk

    speeds, limits = [3.0, 3.4], [5.0]
    (out / CHUNK_DIR).mkdir(parents=True)
    for v, status in zip(speeds, ["finished", "fell"]):
        key = _chunk_key("unicycle", v, limits, [0.0], 1e-3, None)
        _store_chunk(out / CHUNK_DIR, key, _fake_rows(v, limits[0], 0.0, status))
    return speeds, limits


def test_a_study_replaces_planted_links_and_writes_through_none(tmp_path):
    from appell.sweep.lane_change import lane_change_sweep

    out = tmp_path / "lc"
    speeds, limits = _prepared_study(out)
    names = ["lane_change.csv", "lane_change.parquet", "lane_change.png", "lane_change.svg", "summary.json", ".lock"]
    for name in names:
        _plant(out / name, tmp_path / f"victim-{name}")
    df = lane_change_sweep(out, speeds, limits)
    assert len(df) == 2 and df.attrs["resumed_runs"] == 2
    for name in names:
        assert (tmp_path / f"victim-{name}").read_text() == PRECIOUS, name
    for name in names[:-1]:
        assert _regular(out / name), name
    assert not os.path.lexists(out / ".lock")
    assert json.loads((out / "summary.json").read_text())["runs"] == 2
    assert (out / "lane_change.csv").read_text().splitlines()[0].startswith("speed,torque_limit,offset,status")
    assert (out / "lane_change.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert _temps(out) == [] and _temps(out / "chunks") == []


def test_a_study_that_fails_mid_write_keeps_the_previous_outputs(tmp_path, monkeypatch):
    import pandas as pd

    from appell.sweep.lane_change import lane_change_sweep

    out = tmp_path / "lc"
    speeds, limits = _prepared_study(out)
    lane_change_sweep(out, speeds, limits)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}

    def half_then_fail(self, target, **kw):
        fh = open(target, "wb") if isinstance(target, (str, Path)) else target
        fh.write(b"PAR1 half a file")
        fh.flush()
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pd.DataFrame, "to_parquet", half_then_fail)
    with pytest.raises(OSError, match="No space left"):
        lane_change_sweep(out, speeds, limits)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after["lane_change.parquet"] == before["lane_change.parquet"]
    assert after["summary.json"] == before["summary.json"]
    assert _temps(out) == [] and not (out / ".lock").exists()


def test_sweep_chunks_are_written_atomically_past_links(tmp_path):
    import pandas as pd

    from appell.sweep import spec_from_dict
    from appell.sweep.store import _prepare, _write_chunk, chunk_path, read_manifest

    spec = spec_from_dict(
        {"name": "tiny", "kind": "linear", "chunk_size": 2, "axes": {"operating_point.speed": {"values": [1.0, 2.0]}}}
    )
    _prepare(tmp_path, spec)
    assert read_manifest(tmp_path)["total_runs"] == 2 and _regular(tmp_path / "manifest.json")
    _plant(chunk_path(tmp_path, 0), tmp_path / "victim-chunk")
    _write_chunk(tmp_path, 0, pd.DataFrame({"run_id": [0, 1], "x": [1.0, 2.0]}), spec.spec_hash())
    assert (tmp_path / "victim-chunk").read_text() == PRECIOUS
    assert _regular(chunk_path(tmp_path, 0)) and pd.read_parquet(chunk_path(tmp_path, 0))["x"].tolist() == [1.0, 2.0]
    assert _temps(tmp_path / "runs") == []


def _disc_run():
    """A short rolling-disc run built by hand (no simulation): a wobbling roll along a curve."""
    from appell.models.rolling_disc import RollingDisc
    from appell.simulate import Solution

    t = np.linspace(0.0, 0.5, 11)
    names = RollingDisc.state_names
    x = np.zeros((len(t), len(names)))
    col = {n: i for i, n in enumerate(names)}
    x[:, col["theta"]] = 0.1 * np.sin(3 * t)
    x[:, col["psi"]] = 0.3 * t
    x[:, col["phi"]] = 3.0 * t
    meta = {"model": "RollingDisc", "params": {"m": 1.0, "R": 0.3, "g": 9.81}, "controller": "None"}
    return Solution(t, x, np.zeros((len(t), 0)), "finished", "rolled", names, (), meta)


def test_solution_files_replace_links_and_survive_a_failed_write(tmp_path, monkeypatch):
    from appell.simulate import Solution
    from appell.simulate import solution as solution_module

    sol = _disc_run()
    for name in ("run.csv", "run.npz"):
        _plant(tmp_path / name, tmp_path / f"victim-{name}")
    sol.to_csv(tmp_path / "run.csv")
    assert sol.to_npz(tmp_path / "run") == tmp_path / "run.npz"  # numpy's suffix rule kept
    for name in ("run.csv", "run.npz"):
        assert (tmp_path / f"victim-{name}").read_text() == PRECIOUS
        assert _regular(tmp_path / name)
        assert np.array_equal(Solution.load(tmp_path / name).x, sol.x)

    class Failing:
        def __init__(self, fh):
            self.rows = 0

        def writerow(self, row):
            self.rows += 1
            if self.rows > 2:
                raise OSError(5, "Input/output error")

    old = (tmp_path / "run.csv").read_bytes()
    monkeypatch.setattr(solution_module.csv, "writer", Failing)
    with pytest.raises(OSError, match="Input/output"):
        sol.to_csv(tmp_path / "run.csv")
    assert (tmp_path / "run.csv").read_bytes() == old
    assert _temps(tmp_path) == []


def test_figures_html_and_csv_tables_replace_links(tmp_path):
    from appell.viz.animation import write_html
    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    names = ["fig.png", "fig.svg", "run.html"]
    for name in names:
        _plant(tmp_path / name, tmp_path / f"victim-{name}")
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    assert save_figure(fig, tmp_path / "fig", svg=True) == [tmp_path / "fig.png", tmp_path / "fig.svg"]
    write_html(_disc_run(), tmp_path / "run.html", fps=30)
    for name in names:
        assert (tmp_path / f"victim-{name}").read_text() == PRECIOUS, name
        assert _regular(tmp_path / name), name
    assert (tmp_path / "fig.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (tmp_path / "fig.svg").read_bytes()[:500]
    assert "<html" in (tmp_path / "run.html").read_text()[:200].lower()
    assert _temps(tmp_path) == []


def _cli(*args: str) -> int:
    try:
        main(list(args))
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def test_the_cli_replaces_links_among_its_outputs(capsys, tmp_path):
    eq = tmp_path / "eq.txt"
    _plant(eq, tmp_path / "victim-eq")
    assert _cli("equations", "--out", str(eq)) == 0
    assert (tmp_path / "victim-eq").read_text() == PRECIOUS and _regular(eq) and "theta" in eq.read_text()
    # a run's folder: the link at run.csv is moved aside with the old files, never written through
    sc = tmp_path / "short.toml"
    sc.write_text(
        "[operating_point]\nspeed = 5.0\n[initial]\ntheta_deg = 5.0\n[solver]\nt_final = 0.05\n"
        '[output]\nname = "run"\nfigures = false\n'
    )
    out = tmp_path / "out"
    _plant(out / "run.csv", tmp_path / "victim-run")
    assert _cli("simulate", str(sc), "--out", str(out)) == 0, capsys.readouterr().err
    assert (tmp_path / "victim-run").read_text() == PRECIOUS
    assert _regular(out / "run.csv") and (out / "run.csv").read_text().startswith("# status: finished")


# ----------------------------------------------------------------------------- a kill mid-write
def test_a_writer_killed_mid_png_leaves_the_previous_png(tmp_path):
    """SIGKILL while ``save_figure`` is half-way through the PNG: the old PNG is still whole."""
    png = tmp_path / "lane_change.png"
    old = b"\x89PNG\r\n\x1a\n" + b"the previous complete figure" * 10
    png.write_bytes(old)
    code = textwrap.dedent(
        f"""
        import sys
        from pathlib import Path
        import matplotlib.figure
        from appell.viz.figures import pyplot, save_figure

        def slow_savefig(self, fname, **kw):
            fh = open(fname, "wb") if isinstance(fname, (str, Path)) else fname
            fh.write(b"\\x89PNG half")
            fh.flush()
            print("writing", flush=True)
            sys.stdin.readline()  # killed here

        matplotlib.figure.Figure.savefig = slow_savefig
        fig = pyplot().figure()
        save_figure(fig, Path({str(png)!r}))
        """
    )
    env = {**os.environ, "PYTHONPATH": str(SRC), "MPLBACKEND": "Agg"}
    with subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env) as proc:
        try:
            assert proc.stdout.readline().strip() == b"writing"
            proc.send_signal(signal.SIGKILL)
        finally:
            proc.wait(timeout=60)
            proc.stdin.close()
    assert proc.returncode == -signal.SIGKILL
    assert png.read_bytes() == old
    # the killed writer's temporary file is left (hidden), and removed by the next lock holder
    left = _temps(tmp_path)
    assert len(left) == 1 and (tmp_path / left[0]).read_bytes() == b"\x89PNG half"
    remove_stale_temps(tmp_path)
    assert _temps(tmp_path) == []


# ----------------------------------------------------------------------------- no raw writer
#: Calls that write a file by themselves.
_WRITERS = {
    "write_text",
    "write_bytes",
    "savefig",
    "save",
    "savez",
    "savez_compressed",
    "savetxt",
    "to_csv",
    "to_parquet",
    "to_json",
    "to_html",
    "to_pickle",
    "dump",
    "write_table",
    "saving",
    "mkstemp",
    "NamedTemporaryFile",
    "TemporaryFile",
    "fdopen",
    "copy",
    "copyfile",
    "copy2",
    "move",
    "touch",
}
_OS_WRITERS = {"replace", "rename", "open"}
#: Raw writer calls allowed outside :mod:`appell._atomic`: (file, function, call) -> why.
ALLOWED = {
    ("cli/_shared.py", "_commit_stage", "os.replace"): "moves files that were written atomically into the stage",
    ("sweep/store.py", "quarantine", "os.replace"): "moves a rejected chunk file aside (a new, unique name)",
    ("cli/commands.py", "simulate", "to_csv"): "Solution.to_csv (atomic) into the stage",
    ("cli/commands.py", "locus", "to_csv"): "the locus' to_csv (atomic) into the stage",
    ("analysis/stability.py", "to_csv", "savetxt"): "a file object the caller passed",
    ("papers/cao2024/plugins.py", "to_csv", "to_csv"): "delegates to RootLocus.to_csv (atomic)",
    ("papers/cao2024/report.py", "sections", "to_csv"): "RootLocus / Solution .to_csv (atomic)",
    ("papers/meijaard2007/report.py", "sections", "to_csv"): "SpeedLocus / Solution .to_csv (atomic)",
}


def _raw_writes(tree: ast.AST) -> list[tuple[str, str, int]]:
    """(enclosing function, call, line) of each write call not inside ``with atomic_open/atomic_path``."""
    found: list[tuple[str, str, int]] = []

    def atomic_with(node: ast.AST) -> bool:
        if not isinstance(node, ast.With):
            return False
        for item in node.items:
            call = item.context_expr
            if isinstance(call, ast.Call):
                name = call.func.attr if isinstance(call.func, ast.Attribute) else getattr(call.func, "id", "")
                if name in ("atomic_open", "atomic_path"):
                    return True
        return False

    def visit(node: ast.AST, func: str, inside: bool) -> None:
        for child in ast.iter_child_nodes(node):
            f = child.name if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)) else func
            here = inside or atomic_with(child)
            if isinstance(child, ast.Call) and not here:
                call = _call_name(child)
                if call is not None:
                    found.append((f, call, child.lineno))
            visit(child, f, here)

    visit(tree, "<module>", False)
    return found


def _call_name(call: ast.Call) -> str | None:
    func = call.func
    if isinstance(func, ast.Name):
        if func.id == "open" and _writes(call, 1):
            return "open"
        return func.id if func.id in {"mkstemp", "NamedTemporaryFile"} else None
    if not isinstance(func, ast.Attribute):
        return None
    owner = func.value.id if isinstance(func.value, ast.Name) else None
    if owner == "os" and func.attr in _OS_WRITERS:
        return f"os.{func.attr}"
    if func.attr == "open":  # Path.open / io.open: only in a write mode
        return "open" if _writes(call, 0 if owner != "io" else 1) else None
    if func.attr == "dump" and owner not in {"json", "pickle", "yaml", "toml", "tomli_w", "marshal"}:
        return None  # model_dump and friends: no file
    if func.attr in {"copy", "move", "copyfile", "copy2"} and owner != "shutil":
        return None
    if func.attr.startswith("to_") and not call.args and not {"path", "path_or_buf", "buf"} & _keywords(call):
        return None  # pandas' df.to_json() / to_csv() without a target: a string, no file
    return func.attr if func.attr in _WRITERS else None


def _keywords(call: ast.Call) -> set[str]:
    return {kw.arg for kw in call.keywords if kw.arg is not None}


def _writes(call: ast.Call, mode_index: int) -> bool:
    mode = call.args[mode_index] if len(call.args) > mode_index else None
    for kw in call.keywords:
        if kw.arg == "mode":
            mode = kw.value
    if mode is None:
        return False
    if isinstance(mode, ast.Constant) and isinstance(mode.value, str):
        return any(c in mode.value for c in "wax+")
    return True  # a computed mode: assume it writes


def test_no_raw_writer_outside_the_atomic_module():
    package = SRC / "appell"
    found = {}
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package).as_posix()
        if rel == "_atomic.py":
            continue
        for func, call, line in _raw_writes(ast.parse(path.read_text(encoding="utf-8"))):
            found.setdefault((rel, func, call), []).append(line)
    unexpected = {k: v for k, v in found.items() if k not in ALLOWED}
    assert not unexpected, (
        "write through appell._atomic (atomic_open / atomic_path / atomic_write_*), or add the call to ALLOWED "
        f"with the reason: {unexpected}"
    )
    stale = set(ALLOWED) - set(found)
    assert not stale, f"ALLOWED lists calls that are gone: {sorted(stale)}"


def test_the_scan_sees_the_writers_it_must_refuse():
    code = textwrap.dedent(
        """
        import json, os
        def f(df, fig, path, fh):
            df.to_csv(path)
            fig.savefig(path)
            path.write_text("x")
            json.dump({}, fh)
            with open(path, "w") as g:
                g.write("x")
            with path.open(mode="wb") as g:
                pass
            os.replace(path, path)
            with atomic_open(path) as fh:
                df.to_csv(fh)
            with open(path) as g:
                g.read()
            spec.model_dump()
            rows = df.to_json(orient="records")
            df.to_json(path_or_buf=path)
        """
    )
    calls = sorted(call for _, call, _ in _raw_writes(ast.parse(code)))
    assert calls == sorted(["to_csv", "savefig", "write_text", "dump", "open", "open", "os.replace", "to_json"])
