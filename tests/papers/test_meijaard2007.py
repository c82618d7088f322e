"""The bicycle benchmark's paper package (appell.papers.meijaard2007): CLI, scenarios, study, report.

References: Meijaard, Papadopoulos, Ruina, Schwab (2007), Proc. R. Soc. A 463, 1955–1982:
section 6's printed weave and capsize speeds 4.29238 and 6.02426 m/s, eq. A1's matrices.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from appell.analysis import bicycle_eigen_analysis, self_stable_speeds
from appell.cli import main
from appell.models.bicycle import WhippleBicycle
from appell.papers import PAPERS, all_studies, papers_for
from appell.scenario import load_scenario, shipped_scenarios
from appell.simulate import Solution

WEAVE_SPEED = 4.29238
CAPSIZE_SPEED = 6.02426


def run(capsys, *args: str) -> tuple[int, str, str]:
    try:
        main(list(args))
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _fmt(z: complex) -> str:
    """As ``appell analyze`` prints an eigenvalue."""
    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return f"{z.real:.4f}"
    return f"{z.real:.4f} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.4f}i"


@pytest.fixture(scope="module")
def bike() -> WhippleBicycle:
    return WhippleBicycle()


def test_index_names_the_paper():
    assert PAPERS["meijaard2007"].models == ("whipple",)
    assert [p.__name__ for p in papers_for("whipple")] == ["appell.papers.meijaard2007"]
    assert [p.__name__ for p in papers_for("unicycle")] == ["appell.papers.cao2024"]  # unchanged
    assert "self-stable-range" in all_studies()
    assert {"whipple-self-stable", "whipple-weave", "whipple-capsize"} <= set(shipped_scenarios())


def test_analyze_prints_the_four_eigenvalues_and_the_range(capsys, bike):
    code, out, err = run(capsys, "analyze", "--model", "whipple", "--speed", "5")
    assert code == 0, err
    ea = bicycle_eigen_analysis(bike, 5.0)
    for mode, z in zip(ea.modes, ea.eigenvalues):
        assert re.search(rf"{mode}\s*│\s*{re.escape(_fmt(complex(z)))}\s", out), (mode, _fmt(complex(z)))
    assert sorted(ea.modes) == ["capsize", "castering", "weave", "weave"]
    assert "4.2924" in out and "6.0243" in out
    assert "self-stable for v in (4.2924, 6.0243) m/s" in out
    assert "open loop is stable" in out


def test_analyze_below_the_weave_speed_is_unstable(capsys):
    code, out, err = run(capsys, "analyze", "--model", "whipple", "--speed", "3")
    assert code == 0, err
    assert "open loop is unstable" in out and "weave" in out


def test_analyze_without_a_self_stable_range(capsys):
    # a negative trail (the front contact ahead of the steer axis): no speed up to 10 m/s is stable
    code, out, err = run(capsys, "analyze", "--model", "whipple", "--speed", "5", "--param", "c=-0.05")
    assert code == 0, err
    assert "no self-stable speed range up to 10 m/s" in out and "weave speed" not in out


def test_analyze_with_gains_is_a_one_line_error(capsys):
    code, _, err = run(capsys, "analyze", "--model", "whipple", "--speed", "5", "--gains", "1,2")
    assert code == 2 and "declares no PD law" in err


def test_locus_writes_fig3(capsys, tmp_path):
    code, out, err = run(capsys, "locus", "--model", "whipple", "--n", "51", "--out", str(tmp_path))
    assert code == 0, err
    for suffix in (".csv", ".png", ".svg"):
        assert (tmp_path / f"locus_whipple{suffix}").stat().st_size > 1000, suffix
    assert "self-stable for v in (4.2924, 6.0243) m/s" in out
    data = np.loadtxt(tmp_path / "locus_whipple.csv", delimiter=",", skiprows=1)
    assert data.shape == (51, 9)
    # at 5 m/s (row 25 of linspace(0, 10, 51)) every real part is negative
    assert data[25, 0] == pytest.approx(5.0) and np.all(data[25, 1:5] < 0)
    assert np.any(data[15, 1:5] > 0)  # 3 m/s: the weave grows


def _short(name: str, tmp_path: Path, t_final: float) -> Path:
    text = Path(shipped_scenarios()[name]).read_text()
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("t_final = 10.0", f"t_final = {t_final}"))
    return path


def test_initial_state_takes_any_state_and_completes_the_pitch(bike):
    from appell.errors import InvalidInputError

    x = bike.initial_state(speed=4.0, phi=0.1, delta=0.3, psi=0.2, y=1.5, delta_dot=0.4)
    for name, value in (("phi", 0.1), ("delta", 0.3), ("psi", 0.2), ("y", 1.5), ("delta_dot", 0.4)):
        assert x[bike.state_index(name)] == value, name
    assert bike.forward_speed(x) == pytest.approx(4.0)
    assert abs(x[bike.state_index("pitch")]) > 1e-4  # steered and leaned: the rear frame pitches
    assert abs(bike.front_contact_height(x)) < 1e-12
    with pytest.raises(InvalidInputError, match="unknown operating-point keyword 'theta'"):
        bike.initial_state(speed=4.0, theta=0.1)
    with pytest.raises(InvalidInputError, match=r"phi=1\.6 rad must have magnitude below pi/2"):
        bike.initial_state(speed=4.0, phi=1.6)


def test_scenarios_declare_the_benchmark_speeds():
    speeds = {n: load_scenario(n).operating_point.speed for n in ("whipple-weave", "whipple-self-stable")}
    assert speeds["whipple-weave"] < WEAVE_SPEED < speeds["whipple-self-stable"] < CAPSIZE_SPEED
    assert load_scenario("whipple-capsize").operating_point.speed > CAPSIZE_SPEED
    assert load_scenario("whipple-self-stable").controller.type == "none"


@pytest.mark.slow
def test_self_stable_scenario_recovers(capsys, tmp_path):
    code, out, err = run(capsys, "simulate", str(_short("whipple-self-stable", tmp_path, 6.0)), "--out", str(tmp_path))
    assert code == 0, err
    assert "status: finished" in out
    assert (tmp_path / "whipple-self-stable_run.png").exists()
    sol = Solution.load(tmp_path / "whipple-self-stable.npz")
    phi = np.abs(np.asarray(sol["phi"]))
    early, late = phi[sol.t < 2.0].max(), phi[sol.t > 5.0].max()
    assert late < 0.2 * early  # the weave decays at about -0.78 1/s
    assert np.max(np.abs(WhippleBicycle().front_contact_height(sol.x))) < 1e-8  # the front wheel stays down


@pytest.mark.slow
def test_weave_scenario_grows_and_falls(tmp_path):
    sol = load_scenario(_short("whipple-weave", tmp_path, 4.0)).run()
    assert sol.status == "fell"
    assert np.max(np.abs(np.asarray(sol["phi"]))) >= np.radians(60.0)  # the fall limit of the model


@pytest.mark.slow
def test_study_maps_the_self_stable_range(bike, tmp_path):
    from appell.papers.meijaard2007.studies import self_stable_range

    res = self_stable_range(tmp_path, n_mass=3, n_trail=3, n_workers=1, progress=False)
    table = res.data["table"]
    assert len(table) == 9
    assert np.all(np.isfinite(table["weave_speed"])) and np.all(table["weave_speed"] < table["capsize_speed"])
    weave, capsize = self_stable_speeds(bike)
    assert res.summary["benchmark"]["weave_speed"] == pytest.approx(weave, abs=1e-6)
    assert res.summary["benchmark"]["capsize_speed"] == pytest.approx(capsize, abs=1e-6)
    assert abs(weave - WEAVE_SPEED) < 1e-5 and abs(capsize - CAPSIZE_SPEED) < 1e-5
    # a heavier rider raises the weave speed at the benchmark trail (the map is not flat)
    at_c = table[np.isclose(table["c"], 0.08)].sort_values("mB")
    assert np.all(np.diff(at_c["weave_speed"].to_numpy()) > 0)
    for fig in res.figures:
        assert fig.stat().st_size > 1000
    assert (tmp_path / "summary.json").exists() and (tmp_path / "self_stable_range.csv").exists()


@pytest.mark.slow
def test_report_part_renders(capsys, tmp_path):
    code, _, err = run(capsys, "report", "--model", "whipple", "--no-animations", "--out", str(tmp_path))
    assert code == 0, err
    page = (tmp_path / "report.html").read_text()
    assert "The Whipple bicycle (Meijaard et al. 2007)" in page
    assert 'id="canonical-matrices"' in page
    # eq. A1's printed M_12 beside ours, matched
    assert re.search(r"<td>2\.3194133220871</td><td>2\.3194133220871</td><td>[^<]*</td><td><span class=\"ok\">", page)
    assert '<span class="bad">' not in page
    assert "<td>4.29238</td><td>4.29238" in page and "<td>6.02426</td><td>6.02426" in page
    assert page.count("data:image/png;base64,") == 2  # Fig. 3 and the runs
    assert (tmp_path / "meijaard2007_fig3.png").stat().st_size > 10_000
