"""`appell simulate` and `appell study` on the tyre-contact unicycle (issue #14)."""

from __future__ import annotations

from pathlib import Path

import pytest

from appell.cli import main
from appell.scenario import shipped_scenarios
from appell.simulate import Solution


def run(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _short(tmp_path: Path, name: str, t_final: float = 0.5) -> Path:
    text = Path(shipped_scenarios()[name]).read_text()
    text = text.replace("dt = 1e-3", "dt = 2e-3").replace("t_final = 20.0", f"t_final = {t_final}")
    f = tmp_path / f"{name}.toml"
    f.write_text(text.replace(f'name = "{name}"', 'name = "short"'))
    return f


def test_simulate_ice_reports_slipping(capsys, tmp_path):
    code, out, err = run(capsys, "simulate", str(_short(tmp_path, "table3-set3-ice")), "--out", str(tmp_path / "o"))
    assert code == 0, err
    text = " ".join(out.split())
    assert "tyre (magic_formula, mu = 0.1): peak friction use" in text
    assert "slips: first at t = " in text and "min normal force" in text
    sol = Solution.load(tmp_path / "o" / "short.npz")
    ty = sol.meta["tyre"]
    assert ty["slipped"] and ty["max_friction_use"] >= ty["threshold"]
    assert f"first at t = {ty['slip_onset_time']:.3f} s" in text
    assert sol.x.shape[1] == 16


def test_simulate_asphalt_reports_no_slip(capsys, tmp_path):
    code, out, err = run(capsys, "simulate", str(_short(tmp_path, "table3-set3-asphalt")), "--out", str(tmp_path / "o"))
    assert code == 0, err
    text = " ".join(out.split())
    assert "tyre (magic_formula, mu = 0.8)" in text and "no slip" in text and "slips:" not in text


def test_simulate_without_tyre_prints_no_tyre_line(capsys, tmp_path):
    code, out, err = run(capsys, "simulate", str(_short(tmp_path, "table3-set3")), "--out", str(tmp_path / "o"))
    assert code == 0, err
    assert "friction use" not in out


@pytest.mark.parametrize(
    ("section", "needle"),
    [
        ('[tyre]\nlaw = "brush"\n', "tyre.law: law='brush' is unknown"),
        ("[tyre]\ngrip = 0.3\n", "tyre.grip: key 'grip' is unknown"),
        ("[tyre]\nmu = -0.5\n", "tyre.mu: mu=-0.5 must be positive"),
        ('[tyre]\nmu = "wet"\n', "tyre.mu: mu='wet' is not a number"),
    ],
)
def test_bad_tyre_key_is_one_line_exit_2(capsys, tmp_path, section, needle):
    f = tmp_path / "bad.toml"
    f.write_text('[model]\nname = "unicycle"\n' + section + "[solver]\nt_final = 1.0\n")
    code, _, err = run(capsys, "simulate", str(f), "--out", str(tmp_path / "o"))
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and needle in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_study_tyre_friction_from_the_command_line(capsys, tmp_path, monkeypatch):
    import appell.papers.cao2024.tyre_studies as ts

    monkeypatch.setattr(ts, "DEFAULT_MUS", (0.1, 0.8))
    monkeypatch.setattr(ts, "DEFAULT_SPEEDS", (5.0,))
    code, out, err = run(
        capsys, "study", "tyre-friction", "--out", str(tmp_path / "s"), "--workers", "1", "--no-progress"
    )
    assert code == 0, err
    text = " ".join(out.split())
    assert "2 runs over mu 0.1-0.8" in text and "1 slid (mu = 0.1)" in text and "0 fell" in text
    assert (tmp_path / "s" / "tyre_friction.png").exists()
