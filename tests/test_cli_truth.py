"""What the command line tells the user is true (issue #22, item 12): per-study help, the
equations of every model, and which models have reports."""

from __future__ import annotations

import pytest

from appell.cli import main


def run(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_lane_change_help_lists_its_own_options_and_defaults(capsys):
    code, out, err = run(capsys, "study", "lane-change", "--help")
    assert code == 0, err
    assert out.startswith("Usage: appell study lane-change [OPTIONS]")
    assert "--grid INTEGER" in out and "(default 6; 10 with --fine)" in out
    assert "--offsets INTEGER" in out and "(default 1, i.e. 0 m; 10 with --fine)" in out
    assert "--flywheel-rate-limit FLOAT" in out and "default studies/lane-change" in out
    assert "--torque-limit FLOAT" not in out and "does not take --torque-limit (refused)" in out


@pytest.mark.parametrize(
    ("name", "offered", "refused"),
    [
        ("basin", ["--grid INTEGER", "(default 41)", "--torque-limit FLOAT"], ["--offsets"]),
        ("robustness", [], ["--grid", "--offsets", "--torque-limit", "--flywheel-rate-limit"]),
        ("self-stable-range", [], ["--grid", "--offsets", "--torque-limit", "--flywheel-rate-limit"]),
    ],
)
def test_each_study_offers_only_the_options_it_takes(capsys, name, offered, refused):
    code, out, err = run(capsys, "study", name, "--help")
    assert code == 0, err
    for text in offered:
        assert text in out
    options = out.split("Options:")[1].split("\n\n")[0]
    for flag in refused:
        assert flag not in options
    if refused:
        assert f"{name} does not take {', '.join(refused)} (refused)." in out


def test_a_study_refuses_an_option_it_does_not_take(capsys, tmp_path):
    code, _, err = run(capsys, "study", "robustness", "--grid", "3", "--out", str(tmp_path / "r"))
    assert code == 2 and err.strip() == "error: --grid: the study 'robustness' does not take this option; leave it out"
    assert not (tmp_path / "r").exists()


def test_the_general_study_help_still_works(capsys):
    code, out, _ = run(capsys, "study", "--help")
    assert code == 0 and "lists that study's own options" in " ".join(out.split())


def test_equations_of_the_whipple_bicycle(capsys):
    code, out, err = run(capsys, "equations", "--model", "whipple")
    assert code == 0, err
    assert out.startswith("# whipple: implicit form.")
    assert "dx/dt = (psi_dot*rR*sin(phi) - rR*(pitch_dot + psi_dot*sin(phi) + theta_R_dot))*cos(psi)" in out
    assert "# Velocity constraints A_c(q) u = 0" in out and out.count("\n0 = ") == 3 + 1  # 3 speeds, 1 pitch
    assert "f[delta_dot] = T_delta + " in out and "f[theta_R_dot] = T_R\n" in out
    code, tex, err = run(capsys, "equations", "--model", "whipple", "--latex")
    assert code == 0, err
    assert r"\dot{x} &= " in tex and r"A_c(q) = \left[" in tex


def test_equations_of_the_default_and_an_explicit_model(capsys):
    from appell.report import equations_text

    code, out, _ = run(capsys, "equations")
    assert code == 0 and out == equations_text("unicycle")
    code, out, _ = run(capsys, "equations", "--model", "rolling_disc")
    assert code == 0 and out == equations_text("rolling_disc") and "F[1] = " in out


@pytest.mark.parametrize("name", ["tyre_unicycle_lag", "tyre_unicycle_mf_lag"])
def test_equations_of_a_model_with_lag_states(capsys, name):
    code, out, err = run(capsys, "equations", "--model", name)
    assert code == 0, err
    assert "\ndkappa_lag/dt = " in out and "\nds_y_lag/dt = " in out and "\ndbeta/dt = " in out
    code, tex, err = run(capsys, "equations", "--model", name, "--latex")
    assert code == 0 and r"\dot{\kappa_{lag}} &= " in tex, err


def test_equations_c_of_an_implicit_model_says_what_works(capsys):
    code, out, err = run(capsys, "equations", "--model", "whipple", "--c")
    assert code == 2 and not out
    assert err.strip().startswith("error: whipple's equations are in implicit form")
    assert "use --text or --latex" in err and len(err.strip().splitlines()) == 1


def test_report_for_a_model_without_one_names_those_with_reports(capsys, tmp_path):
    code, _, err = run(capsys, "report", "--model", "rolling_disc", "--out", str(tmp_path / "r"))
    assert code == 2
    (line,) = err.strip().splitlines()
    assert line.startswith("error: --model rolling_disc: no report for this model")
    assert "reports on unicycle (cao2024), whipple (meijaard2007)" in line
    assert "appell analyze, locus or equations --model rolling_disc" in line
    assert not (tmp_path / "r").exists()
