"""``appell export c SCENARIO --out DIR`` (issue #26): the files, and one line with exit 2 for what cannot export."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from appell.cli import main
from appell.export import HEADER, SOURCE

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


def _run(argv, capsys):
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr()


def test_export_c_of_a_shipped_scenario_writes_the_two_files(tmp_path, capsys):
    out = tmp_path / "board"
    code, io = _run(["export", "c", "table3-set2", "--out", str(out)], capsys)
    assert code == 0, io.err
    assert "y[14] -> u[3]" in io.out
    header = (out / HEADER).read_text()
    assert "from scenario table3-set2" in header and "PD(p_w=15, d_w=15, p_b=30" in header
    done = subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", SOURCE], cwd=out, capture_output=True
    )
    assert done.returncode == 0, done.stderr


def test_a_plain_python_law_does_not_export_one_line_exit_2(tmp_path, capsys, monkeypatch):
    from appell import registry

    monkeypatch.setitem(registry.CONTROLLERS, "python-law", lambda model, gains: lambda x: np.zeros(3))
    scenario = tmp_path / "py.toml"
    scenario.write_text('[controller]\ntype = "python-law"\n[solver]\nt_final = 0.05\n')
    code, io = _run(["export", "c", str(scenario), "--out", str(tmp_path / "x")], capsys)
    lines = io.err.strip().splitlines()
    assert code == 2 and len(lines) == 1, io.err
    assert lines[0].startswith("error: cannot export controller") and "no compiled form" in lines[0]
    assert not (tmp_path / "x").exists()


def test_a_sampled_scenario_exports_with_its_rate_and_delay(tmp_path, capsys):
    scenario = tmp_path / "sampled.toml"
    scenario.write_text(
        '[operating_point]\nspeed = 5.0\n[initial]\ntheta_deg = 8.0\n[controller]\ntype = "pd"\n'
        "[limits]\ntorque_Nm = 20.0\n[sampling]\nrate_hz = 500.0\ndelay_samples = 1\n"
        '[solver]\nmethod = "rk4"\nt_final = 1.0\n'
    )
    code, io = _run(["export", "c", str(scenario), "--out", str(tmp_path / "board")], capsys)
    assert code == 0, io.err
    header = (tmp_path / "board" / HEADER).read_text()
    assert "#define APPELL_SAMPLE_RATE_HZ 500.0" in header and "delay 1 sample(s)" in header
    assert "|M_b| <= 20.0 N m" in header and "Sampled(" in header


def test_export_c_of_the_ekf_scenario_takes_the_readings(tmp_path, capsys):
    out = tmp_path / "board"
    code, io = _run(["export", "c", "table3-set2-ekf", "--out", str(out)], capsys)
    assert code == 0, io.err
    assert "y[9] -> u[3]" in io.out
    header = (out / HEADER).read_text()
    assert "y[6] enc_wheel (rad)" in header and "estimator=EKF" in header
    # the scenario's initial state (8 degrees of lean) is the filter's initial estimate
    x0 = (out / SOURCE).read_text().split("appell_ekf_x0[14] = {")[1].split("}")[0]
    assert float(x0.split(",")[6]) == pytest.approx(np.radians(8.0), rel=1e-15)
    done = subprocess.run(
        ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", SOURCE], cwd=out, capture_output=True
    )
    assert done.returncode == 0, done.stderr
