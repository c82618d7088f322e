"""The rough edges of issue #17: help screens, --version, bare ``appell``, progress when piped, wording."""

from __future__ import annotations

import io
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from appell.cli import main
from appell.progress import PlainProgress, make_progress

ROOT = Path(__file__).resolve().parent.parent


def run(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_bare_appell_prints_the_help_and_no_error(capsys):
    code, out, err = run(capsys)
    assert code == 0 and err == ""
    assert "Usage: appell [OPTIONS] COMMAND" in out and "report" in out and "error" not in out


@pytest.mark.parametrize("command", [(), ("report",), ("animate",), ("simulate",), ("sweep",), ("study",)])
def test_help_screens_show_no_type_after_flags(capsys, command):
    code, out, _ = run(capsys, *command, "--help")
    assert code == 0
    assert "<bool>" not in out
    assert re.search(r"--help\s+Show this message", out), out


def test_report_help_offers_a_light_file(capsys):
    code, out, _ = run(capsys, "report", "--help")
    assert code == 0 and "--no-animations" in out and "report.html" in out


def test_version(capsys):
    from appell import __version__

    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.strip() == f"appell {__version__}"


def test_shell_completion_is_offered(capsys):
    _, out, _ = run(capsys, "--help")
    assert "--install-completion" in out and "--show-completion" in out
    assert "--install-completion" in (ROOT / "README.md").read_text()


def test_plain_progress_prints_lines_when_not_a_terminal():
    buf = io.StringIO()
    console = Console(file=buf, width=100)
    assert not console.is_terminal
    with make_progress(console) as p:
        assert isinstance(p, PlainProgress)
        task = p.add_task("frames", total=100)
        for _ in range(100):
            p.advance(task)
        p.update(task, description="writing")
    lines = buf.getvalue().splitlines()
    # the first line, one line per tenth, the description change: not one per frame, not only the last
    assert lines[0].startswith("frames: 0/100 (") and lines[-1].startswith("writing: 100/100 (")
    assert 10 <= len(lines) <= 13, lines
    assert [ln.split(" (")[0] for ln in lines[1:3]] == ["frames: 10/100", "frames: 20/100"]


def test_report_progress_is_printed_when_piped(tmp_path):
    from appell.report import ReportPart, Section, write_report

    def build(out, progress):
        for k in range(3):
            progress.describe(f"step {k}")
            progress.advance()
        yield Section("s", "S")

    buf = io.StringIO()
    write_report(tmp_path, sections=[ReportPart("t", "h", "i", 3, build)], console=Console(file=buf, width=100))
    lines = [ln.split(" (")[0] for ln in buf.getvalue().splitlines()]
    # each step is announced as it starts, and the last line counts all steps done
    assert lines[0] == "report: 0/3" and lines[-2:] == ["step 2: 3/3", "writing report.html: 3/3"]
    assert [ln for ln in lines if ln.startswith("step") and ln.endswith(f"{ln[5]}/3")] == [
        "step 0: 0/3",
        "step 1: 1/3",
        "step 2: 2/3",
    ]


def test_animate_gif_shows_progress_when_piped(capsys, tmp_path, monkeypatch):
    sys.path.insert(0, str(ROOT / "tests" / "viz"))
    from test_animation import synthetic_run  # tests/viz/test_animation.py

    run_file = tmp_path / "run.npz"
    synthetic_run(1.0).to_npz(run_file)
    from appell.cli import commands  # where the animate command finds its console

    monkeypatch.setattr(commands, "console", Console(file=io.StringIO(), width=100))
    code, _, err = run(capsys, "animate", str(run_file), "--gif", "--fps", "10")
    assert code == 0, err
    lines = commands.console.file.getvalue().splitlines()
    frames = [ln for ln in lines if ln.startswith("rendering run.gif frames:")]
    assert frames and frames[-1].startswith("rendering run.gif frames: 11/11"), lines
    assert lines[-1].startswith("written: ") and (tmp_path / "run.gif").exists()


def test_basin_study_output_names_the_set_and_the_angle(capsys, monkeypatch, tmp_path):
    from appell.papers.cao2024 import studies

    def fake(target, **kw):
        summary = {
            "maps": {"theta-gamma": {"runs": 36, "success_fraction": 0.5}},
            "table3": [
                {"angles_deg": 1.0, "status": "finished", "settle_time": 3.2, "success": True},
                {"angles_deg": 8.0, "status": "finished", "settle_time": 6.5, "success": True},
                {"angles_deg": 15.0, "status": "fell", "settle_time": None, "success": False},
            ],
        }
        return studies.StudyResult("basin", Path(target), {}, [], summary)

    import appell.papers

    real = appell.papers.all_studies
    monkeypatch.setattr(appell.papers, "all_studies", lambda: {**real(), "basin": fake})
    code, out, err = run(capsys, "study", "basin", "--out", str(tmp_path / "b"))
    assert code == 0, err
    assert "Table 3 set 1 (θ0 = γ0 = ψ0 = 1 deg): finished, settled after 3.20 s" in out
    assert "Table 3 set 3 (θ0 = γ0 = ψ0 = 15 deg): fell, not settled" in out
    assert "set 1 deg" not in out


def test_basin_legend_names_only_outcomes_that_occur():
    from appell.papers.cao2024.studies import _outcome_legend

    labels = [h.get_label() for h in _outcome_legend(np.array([[0.0, 1.0], [0.0, np.nan]]))]
    assert "fell" not in labels and "upright, not settled" in labels and "Table 3 sets" in labels
    labels = [h.get_label() for h in _outcome_legend(np.array([[2.0, 0.0]]))]
    assert "fell" in labels and "upright, not settled" not in labels


def test_appell_entry_point_without_arguments_exits_0():
    res = subprocess.run(
        [sys.executable, "-c", "from appell.cli import main; main()"],
        capture_output=True,
        text=True,
        check=False,
        env={"PYTHONPATH": str(ROOT / "src"), "PATH": "/usr/bin:/bin", "COLUMNS": "100"},
    )
    assert res.returncode == 0 and res.stderr == "" and "Usage: appell" in res.stdout


def test_analyze_prints_units_and_no_minus_zero(capsys):
    code, out, err = run(capsys, "analyze", "--speed", "5")
    assert code == 0, err
    assert "-0.0000" not in out and "0.0000 + 14.5776i" in out
    assert re.search(r"trace\(A\) = \S+ 1/s; sum of nonzero eigenvalues = \S+ 1/s", out)
    assert "1.5092 m/s" in out and "eigenvalue [1/s]" in out and "frequency [Hz]" in out
