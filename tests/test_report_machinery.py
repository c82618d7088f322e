"""The generic report machinery and the index of paper packages (no model named in the layers)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from appell.errors import InvalidInputError
from appell.papers import PAPERS, all_studies, paper, papers_for, shipped_files
from appell.report import ReportPart, ReportProgress, Section, equations_c, equations_text, write_report

SRC = Path(__file__).resolve().parent.parent / "src" / "appell"


def test_papers_for_finds_the_seed_paper_for_the_unicycle_only():
    found = papers_for("unicycle")
    assert [m.__name__ for m in found] == ["appell.papers.cao2024"]
    assert found[0].MODELS == ("unicycle",) and callable(found[0].report_part)
    assert papers_for("rolling_disc") == []
    assert set(PAPERS) == {"cao2024"} and paper("cao2024") is found[0]
    for key, entry in PAPERS.items():  # the index agrees with the packages it names
        assert paper(key).MODELS == entry.models, key
    assert set(all_studies()) == {"stability-map", "basin", "robustness"}
    with pytest.raises(InvalidInputError, match="unknown paper 'nope'"):
        paper("nope")


def test_shipped_files_come_from_the_paper_packages():
    scenarios, sweeps = shipped_files("scenarios"), shipped_files("sweeps")
    assert {"table3-set1", "table3-set2", "table3-set3"} <= set(scenarios)
    assert {"basin-theta-gamma", "basin-theta-psi", "robustness", "stability-map"} <= set(sweeps)
    # the path scenarios of issue #13 are appell's own (appell/scenarios/), the rest the paper's
    own = {"lane-change", "figure-eight", "clothoid-entry", "delivery"}
    assert own <= set(scenarios)
    for name, path in [*scenarios.items(), *sweeps.items()]:
        where = SRC / "scenarios" if name in own else SRC / "papers" / "cao2024" / path.parent.name
        assert path.parent == where, path
        assert 'name = "unicycle"' in path.read_text(), path


def test_write_report_assembles_explicit_sections_and_parts(tmp_path):
    def build(out: Path, progress: ReportProgress):
        progress.describe("writing a file")
        (out / "data.csv").write_text("a,b\n1,2\n")
        progress.advance()
        yield Section("built", "Built <i>part</i>", "<p>from a part</p>", figures=[out / "data.csv"])

    part = ReportPart(title="Fake title", heading="Fake heading", intro="An <b>intro</b>.", steps=1, build=build)
    sections = [
        Section("first", "First section", "<p>alpha</p>", children=[Section("sub", "Sub", "<p>beta</p>")]),
        part,
        Section("last", "Last", "<p>gamma-omega</p>"),
    ]
    index = write_report(tmp_path / "r", model="rolling_disc", sections=sections)
    assert index == tmp_path / "r" / "index.html" and (tmp_path / "r" / "data.csv").exists()
    page = index.read_text()
    assert "<title>Fake title</title>" in page and "<h1>Fake heading</h1>" in page
    assert re.search(r"<p>An <b>intro</b>\. Generated in \d+\.\d s\.</p>", page)
    order = [page.index(s) for s in ('<h2 id="first">', '<h3 id="sub">Sub</h3><p>beta</p>', '<h2 id="built">')]
    assert order == sorted(order) and page.index('<h2 id="built">') < page.index('<h2 id="last">Last</h2>')
    assert "<p>from a part</p>" in page and "<p>gamma-omega</p>" in page
    # only sections: generic title naming the model
    page = write_report(tmp_path / "s", model="rolling_disc", sections=[Section("x", "X", "<p>x</p>")]).read_text()
    assert "<title>appell — rolling_disc</title>" in page and '<h2 id="x">X</h2><p>x</p>' in page


def test_write_report_without_a_paper_for_the_model_is_refused(tmp_path):
    with pytest.raises(InvalidInputError, match="no paper package reports on model 'rolling_disc'"):
        write_report(tmp_path, model="rolling_disc")
    with pytest.raises(InvalidInputError, match="Section or ReportPart"):
        write_report(tmp_path, sections=["<h2>raw</h2>"])
    with pytest.raises(InvalidInputError, match="section id"):
        Section("has space", "t")


def test_equations_are_generic_over_the_model():
    text = equations_text("rolling_disc")
    assert "# Kinematic equations q' = W(q) sigma (eq. 19)" in text and "F[1] = " in text
    assert "M_w" not in text
    c = equations_c("rolling_disc")
    assert "void appell_rolling_disc(const double *x" in c and "appell_unicycle" not in c


def test_moved_figure_styles_keep_their_old_names():
    import appell.viz.figures as generic
    from appell.papers.cao2024 import figures

    assert generic.simulation_figure is figures.simulation_figure
    assert generic.root_locus_figure is figures.root_locus_figure
    assert generic.flywheel_figure is figures.flywheel_figure
    assert generic.__all__ == [
        "new_figure",
        "pyplot",
        "register_run_figures",
        "run_figure",
        "run_figures",
        "save_figure",
    ]
    with pytest.raises(AttributeError):
        _ = generic.no_such_figure


def test_generic_layers_name_no_model():
    """sweep/, the generic figure helpers and the report machinery never name the unicycle."""
    pattern = re.compile(r'Unicycle|theta|gamma|TABLE_2|"R"')
    files = [*sorted((SRC / "sweep").glob("*.py")), SRC / "viz" / "figures.py", SRC / "report.py"]
    hits = [
        f"{path.name}:{n}: {line.strip()}"
        for path in files
        for n, line in enumerate(path.read_text().splitlines(), start=1)
        if pattern.search(line) and ">>>" not in line
    ]
    assert hits == []
