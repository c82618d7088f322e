"""The command line end to end (subprocess-free via ``main``), scenario validation, the report."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from appell.cli import main
from appell.scenario import load_scenario, shipped_scenarios
from appell.simulate import Solution


def run(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_shipped_scenarios_are_table_3():
    names = shipped_scenarios()
    assert {"table3-set1", "table3-set2", "table3-set3"} <= set(names)
    for k, angle in ((1, 1.0), (2, 8.0), (3, 15.0)):
        sc = load_scenario(f"table3-set{k}")
        assert sc.initial.theta_deg == sc.initial.gamma_deg == sc.initial.psi_deg == angle
        assert sc.operating_point.speed == 5.0 and sc.controller.gains == (15, 15, 30, 15, 15, 15)


def test_simulate_command_writes_solution_and_figures(capsys, tmp_path):
    sc = tmp_path / "short.toml"
    text = Path(shipped_scenarios()["table3-set2"]).read_text()
    sc.write_text(text.replace("t_final = 20.0", "t_final = 1.0").replace('"table3-set2"', '"short"'))
    code, out, err = run(capsys, "simulate", str(sc), "--out", str(tmp_path / "o"))
    assert code == 0, err
    for f in ("short.csv", "short.npz", "short_fig6.png", "short_fig7.png"):
        assert (tmp_path / "o" / f).exists(), f
    assert "status: finished" in out and "peak |input|: M_w = " in out and " N m" in out
    assert " rad/s" in out and " deg" in out  # every final state with its unit
    sol = Solution.load(tmp_path / "o" / "short.npz")
    assert sol.t[-1] == pytest.approx(1.0) and sol.status == "finished"


def test_analyze_command_prints_paper_values(capsys):
    code, out, err = run(capsys, "analyze", "--speed", "5", "--gains", "15,15,30,15,15,15")
    assert code == 0, err
    assert "7.2494" in out and "14.5776" in out
    assert "1.5092" in out  # eq. 64
    for v in ("-0.3504", "-0.5667", "-0.9287", "-13.0934", "-119.9691", "-405.1799"):
        assert v in out
    code, out, _ = run(capsys, "analyze", "--speed", "3", "--omega-b", "30", "--omega-s", "30")
    assert code == 0 and "1.3415" in out


def test_locus_and_equations_commands(capsys, tmp_path):
    code, out, err = run(
        capsys,
        "locus",
        "--omega-b",
        "30",
        "--omega-s",
        "30",
        "--vmax",
        "10",
        "--out",
        str(tmp_path),
    )
    assert code == 0, err
    assert "1.3415" in out
    data = np.loadtxt(tmp_path / "locus_wb30_ws30.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == 9 and (tmp_path / "locus_wb30_ws30.svg").exists()
    code, out, _ = run(capsys, "equations", "--text")
    assert code == 0 and "dtheta/dt = sigma1" in out and "Pi_2 = M_w" in out
    code, out, _ = run(capsys, "equations", "--latex")
    assert code == 0 and r"\begin{align}" in out
    code, out, _ = run(capsys, "equations", "--c", "--out", str(tmp_path / "eom.c"))
    assert code == 0 and "void appell_unicycle" in (tmp_path / "eom.c").read_text()


BAD = {
    "unknown key": ("[solver]\nmethod = 'rk4'\nstep = 0.1\n", r"solver\.step: unknown key"),
    "wrong type": ("[solver]\ndt = 'small'\n", r"solver\.dt: .*number"),
    "negative mass": ("[model]\nm_w = -2.0\n", r"model\.m_w: .*must be positive"),
    "unknown model": ("[model]\nname = 'tricycle'\n", r"model\.name: unknown model 'tricycle'"),
    "unknown parameter": ("[model]\nm_q = 1.0\n", r"model\.m_q: unknown key"),
    "unknown state": ("[initial]\nomega_deg = 1.0\n", r"initial\.omega_deg: unknown key"),
    "dt <= 0": ("[solver]\ndt = 0.0\n", r"solver\.dt: .*greater than 0"),
    "invalid toml": ("[solver\ndt = 1\n", r"invalid TOML"),
    "angle at singularity": ("[initial]\ntheta_deg = 95.0\n", r"singularity"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_scenarios_give_one_line_and_exit_2(capsys, tmp_path, case):
    text, pattern = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "keep.txt").write_text("precious")
    code, _out, err = run(capsys, "simulate", str(path), "--out", str(out_dir))
    assert code == 2
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert re.search(pattern, err), err
    assert [p.name for p in out_dir.iterdir()] == ["keep.txt"]
    assert (out_dir / "keep.txt").read_text() == "precious"


def test_missing_file_and_bad_options(capsys, tmp_path):
    code, _, err = run(capsys, "simulate", str(tmp_path / "nope.toml"))
    assert code == 2 and "no such scenario" in err
    code, _, err = run(capsys, "analyze", "--speed", "nan")
    assert code == 2 and "speed" in err
    code, _, err = run(capsys, "analyze", "--gains", "1,2,3")
    assert code == 2 and "give 6 numbers p_w,d_w,p_b,d_b,p_s,d_s" in err
    code, _, err = run(capsys, "analyze", "--param", "m_w=-1")
    assert code == 2 and "m_w" in err
    code, _, err = run(capsys, "locus", "--vmax", "-3")
    assert code == 2 and "vmax" in err


def test_failed_run_does_not_overwrite_previous_output(capsys, tmp_path, monkeypatch):
    """A run that fails after starting leaves the existing output untouched."""
    import appell.scenario as scenario_mod

    out_dir = tmp_path / "o"
    out_dir.mkdir()
    (out_dir / "run.csv").write_text("old")

    def boom(self):
        from appell.errors import InvalidInputError

        raise InvalidInputError("simulated failure")

    monkeypatch.setattr(scenario_mod.Scenario, "run", boom)
    sc = tmp_path / "s.toml"
    sc.write_text("[solver]\nt_final = 0.1\n")
    code, _, err = run(capsys, "simulate", str(sc), "--out", str(out_dir))
    assert code == 2 and "simulated failure" in err
    assert (out_dir / "run.csv").read_text() == "old"
    assert sorted(p.name for p in out_dir.parent.iterdir()) == ["o", "s.toml"]


def test_animate_command_and_simulate_animate(capsys, tmp_path):
    sc = tmp_path / "short.toml"
    text = Path(shipped_scenarios()["table3-set3"]).read_text()
    sc.write_text(text.replace("t_final = 20.0", "t_final = 0.5").replace('"table3-set3"', '"s3"'))
    code, _, err = run(capsys, "simulate", str(sc), "--out", str(tmp_path / "o"), "--animate")
    assert code == 0, err
    html = (tmp_path / "o" / "s3.html").read_text()
    assert "OrbitControls" in html and "<script src=" not in html
    code, _, err = run(capsys, "animate", str(tmp_path / "o" / "s3.npz"), "--gif", "--fps", "10")
    assert code == 0, err
    from PIL import Image

    with Image.open(tmp_path / "o" / "s3.gif") as im:
        assert im.n_frames == 6  # 0, 0.1, ..., 0.5 s
    code, _out, err = run(capsys, "animate", str(tmp_path / "o" / "s3.npz"), "--out", str(tmp_path / "v.html"))
    assert code == 0 and (tmp_path / "v.html").exists()
    code, _, err = run(capsys, "animate", str(tmp_path / "missing.npz"))
    assert code == 2 and "does not exist" in err
    code, _, err = run(capsys, "animate", str(tmp_path / "o" / "s3.npz"), "--gif", "--mp4")
    assert code == 2 and "one of" in err


@pytest.mark.parametrize(
    "args",
    [("analyze", "--speed", "abc"), ("analyze", "--bogus"), ("simulate",), ("nosuchcommand",), ("locus", "--n", "x")],
)
def test_usage_errors_are_one_line_exit_2(capsys, args):
    code, _, err = run(capsys, *args)
    assert code == 2
    assert "Traceback" not in err and len([ln for ln in err.splitlines() if ln.strip()]) == 1, err


def test_out_that_is_a_file_is_refused_before_running(capsys, tmp_path):
    target = tmp_path / "afile"
    target.write_text("keep")
    code, _, err = run(capsys, "locus", "--n", "5", "--out", str(target))
    assert code == 2 and "not a folder" in err
    assert target.read_text() == "keep" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


def test_out_of_range_operating_point_and_bad_steps(capsys, tmp_path):
    code, _, err = run(capsys, "analyze", "--speed", "1e300")
    assert code == 2 and "speed" in err
    sc = tmp_path / "s.toml"
    sc.write_text("[solver]\ndt = 1e-3\nt_final = 0.0105\n")
    code, _, err = run(capsys, "simulate", str(sc), "--out", str(tmp_path / "o"))
    assert code == 2 and "multiple of dt" in err
    sc.write_text("[solver]\ndt = 1e-9\nt_final = 100.0\n")
    code, _, err = run(capsys, "simulate", str(sc), "--out", str(tmp_path / "o"))
    assert code == 2 and "1e+11 steps" in err  # refused at validation, before any allocation
    sc.write_text("[solver]\ndt = 1e-7\nt_final = 100.0\n")
    code, _, err = run(capsys, "simulate", str(sc), "--out", str(tmp_path / "o"))
    assert code == 2 and "GiB of memory" in err
    sc.write_text("[initial]\ngamma_deg = 85.0\n")
    code, _, err = run(capsys, "simulate", str(sc), "--out", str(tmp_path / "o"))
    assert code == 2 and "|gamma|" in err


def test_generic_model_options(capsys, tmp_path):
    """analyze and locus work on any registered model through its declared protocol."""
    code, out, err = run(capsys, "analyze", "--model", "rolling_disc", "--speed", "2.0")
    assert code == 0, err
    # the disc's upright rolling is (neutrally) stable above sqrt(gR/3) = 0.99 m/s: two lean/yaw roots
    assert "RollingDisc" in out and "8.9726i" in out and "open loop is stable" in out
    code, out, err = run(capsys, "analyze", "--model", "rolling_disc", "--speed", "0.5")
    assert code == 0 and "open loop is unstable" in out
    code, out, err = run(capsys, "locus", "--model", "rolling_disc", "--vmax", "3", "--n", "61", "--out", str(tmp_path))
    assert code == 0, err
    assert "stable for speeds 1" in out and (tmp_path / "locus_rolling_disc.csv").exists()
    for args, fragment in (
        (("analyze", "--model", "tricycle"), "unknown model 'tricycle'"),
        (("analyze", "--model", "rolling_disc", "--omega-b", "3"), "--omega-b: rolling_disc has no operating-point"),
        (("analyze", "--op", "foo=1"), "--op foo: unicycle has no operating-point keyword 'foo'"),
        (("analyze", "--op", "speed"), "--op 'speed': write NAME=VALUE"),
        (("analyze", "--speed", "1e9"), "--speed 1e+09: speed=1e+09 is above its upper bound"),
        (("analyze", "--param", "m_w=-1"), "--param m_w=-1: m_w=-1.0 must be positive"),
        (("analyze", "--param", "m_q=1"), "unknown parameter 'm_q'"),
        (("analyze", "--model", "rolling_disc", "--gains", "1,2"), "rolling_disc declares no PD law"),
    ):
        code, _, err = run(capsys, *args)
        assert code == 2 and fragment in err, (args, err)
        assert len(err.strip().splitlines()) == 1


def test_simulate_any_model_scenario(capsys, tmp_path):
    """A scenario of another registered model runs through the same command, with generic figures."""
    sc = tmp_path / "disc.toml"
    sc.write_text(
        '[model]\nname = "rolling_disc"\nR = 0.25\n[operating_point]\nspeed = 2.0\n[initial]\ntheta_deg = 5.0\n'
        '[controller]\ntype = "none"\n[solver]\nt_final = 1.0\n[output]\nname = "disc"\n'
    )
    code, out, err = run(capsys, "simulate", str(sc), "--out", str(tmp_path / "o"))
    assert code == 0, err
    assert "status: finished" in out and "theta" in out and " deg" in out
    assert (tmp_path / "o" / "disc_run.png").exists() and (tmp_path / "o" / "disc.npz").exists()
    from appell.simulate import Solution

    sol = Solution.load(tmp_path / "o" / "disc.npz")
    assert sol.state_names[:3] == ("sigma1", "sigma2", "sigma3")
    assert sol.meta["params"]["R"] == 0.25
    # above sqrt(gR/3) = 0.90 m/s the disc keeps rolling: the lean stays bounded, far from falling
    assert sol.status == "finished" and np.max(np.abs(sol["theta"])) < np.radians(20.0)
