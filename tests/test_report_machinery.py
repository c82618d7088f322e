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
    assert set(PAPERS) == {"cao2024", "meijaard2007"} and paper("cao2024") is found[0]
    assert [m.__name__ for m in papers_for("whipple")] == ["appell.papers.meijaard2007"]
    for key, entry in PAPERS.items():  # the index agrees with the packages it names
        assert paper(key).MODELS == entry.models, key
    assert set(all_studies()) == {
        "stability-map", "basin", "robustness", "tyre-friction", "sample-rate", "self-stable-range"
    }  # fmt: skip
    with pytest.raises(InvalidInputError, match="unknown paper 'nope'"):
        paper("nope")


def test_shipped_files_come_from_the_paper_packages():
    scenarios, sweeps = shipped_files("scenarios"), shipped_files("sweeps")
    assert {"table3-set1", "table3-set2", "table3-set3"} <= set(scenarios)
    assert {"basin-theta-gamma", "basin-theta-psi", "robustness", "stability-map"} <= set(sweeps)
    assert {"whipple-self-stable", "whipple-weave", "whipple-capsize"} <= set(scenarios)
    assert "self-stable-range" in sweeps
    # the path scenarios of issue #13 are appell's own (appell/scenarios/), the rest a paper's
    own = {"lane-change", "figure-eight", "clothoid-entry", "delivery", "tyre-lane-change"}
    assert own <= set(scenarios)
    for name, path in [*scenarios.items(), *sweeps.items()]:
        if name in own:
            assert path.parent == SRC / "scenarios", path
            assert 'name = "unicycle"' in path.read_text(), path
            continue
        key = path.parent.parent.name
        assert path.parent.parent == SRC / "papers" / key and key in PAPERS, path
        (model,) = PAPERS[key].models
        assert f'name = "{model}"' in path.read_text(), path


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
    assert index == tmp_path / "r" / "report.html" and (tmp_path / "r" / "data.csv").exists()
    page = index.read_text()
    assert "<title>Fake title</title>" in page and "<h1>Fake heading</h1>" in page
    assert re.search(r"<p>An <b>intro</b>\. Generated in \d+\.\d s\.</p>", page)
    no = '<span class="secno">{}</span> '
    order = [
        page.index(s)
        for s in (
            f'<h2 id="first">{no.format(1)}First section</h2>',
            f'<h3 id="sub">{no.format("1.1")}Sub</h3><p>beta</p>',
            f'<h2 id="built">{no.format(2)}Built <i>part</i></h2>',
            f'<h2 id="last">{no.format(3)}Last</h2>',
        )
    ]
    assert order == sorted(order)
    assert "<p>from a part</p>" in page and "<p>gamma-omega</p>" in page
    # the table of contents links every section and sub-section, numbered, before the first section
    toc = page[page.index('<nav class="toc"') : page.index("</nav>")]
    assert re.findall(r'<a href="#([^"]+)">', toc) == ["first", "sub", "built", "last"]
    assert f'<a href="#sub">{no.format("1.1")}Sub</a>' in toc and page.index("</nav>") < order[0]
    # only sections: generic title naming the model
    page = write_report(tmp_path / "s", model="rolling_disc", sections=[Section("x", "X", "<p>x</p>")]).read_text()
    assert "<title>appell — rolling_disc</title>" in page and f'<h2 id="x">{no.format(1)}X</h2><p>x</p>' in page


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
        "STYLE",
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


def test_math_is_mathml_and_long_sums_break_between_terms():
    import sympy as sm

    from appell.report import equation, math

    assert math(r"\frac{a}{b}").startswith('<math xmlns="http://www.w3.org/1998/Math/MathML" display="inline">')
    assert "<mfrac>" in math(r"\frac{a}{b}") and 'display="block"' in math("x", display=True)
    x = sm.symbols("x1:30")
    long = equation("F_{1}", sum(sm.cos(s) for s in x), width=60)
    assert long.count("<mtr>") >= 5 and "\\" not in long  # one row per line, no LaTeX left
    assert equation("F", sm.Symbol("a") + 1).count("<mtr>") == 0


def test_matrix_of_entries_names_each_entry_and_lists_it_below():
    import sympy as sm

    from appell.report import matrix_of_entries

    a, b, c = sm.symbols("a b c")
    out = matrix_of_entries("M(q)", sm.Matrix([[a, c, 0], [c, b, 0], [0, 0, a + b]]))
    matrix, listed = out.split('<div class="eqlist">')
    # the matrix shows names (M_21 = M_12 by symmetry), zeros, and no expression
    assert matrix.count("<mtr>") == 3 and "<mi>a</mi>" not in matrix and "M<sub>ji</sub>" in matrix
    # below it, one equation per distinct nonzero entry: M_11, M_12, M_22, M_33
    assert listed.count('<div class="eq">') == 4 and "<mi>a</mi>" in listed


def test_numbers_never_show_minus_zero_and_rows_must_fill_the_columns():
    from appell.report import format_complex, format_number, html_table

    assert format_number(-0.00001) == "0.0000" and format_number(-1e-9, 0) == "0"
    assert format_number(-0.0, 6, significant=True) == "0" and format_number(-2.5e-7, 3, significant=True) == "-2.5e-07"
    assert format_number(-1.23456) == "-1.2346"
    assert format_complex(complex(-1e-12, 14.5776)) == "0.0000 + 14.5776i"
    assert format_complex(complex(-3e-7, 0)) == "0.0000"
    with pytest.raises(InvalidInputError, match="2 cells for 3 columns"):
        html_table(["a", "b", "c"], [["1", "2"]])
    t = html_table(["a"], [["1"]], caption="Table 3", command="appell report")
    assert "<caption>Table 3</caption>" in t and "Reproduce this: <code>appell report</code>" in t


def test_figures_and_pages_are_embedded_and_data_linked(tmp_path):
    from appell.report import data_links, embed_figure, embed_page

    svg = tmp_path / "f.svg"
    svg.write_text('<?xml version="1.0"?>\n<!DOCTYPE svg>\n<svg xmlns="http://www.w3.org/2000/svg" width="10"></svg>')
    fig = embed_figure(svg, "<b>Fig. 3</b> caption", files=[svg], command="appell locus")
    assert fig.startswith('<figure><svg role="img" aria-label="Fig. 3 caption" xmlns=') and "<?xml" not in fig
    assert '<a href="f.svg">f.svg</a>' in fig and "Reproduce this: <code>appell locus</code>" in fig
    page = tmp_path / "p.html"
    page.write_text('<html><body><p class="x">"a" & b</p></body></html>')
    frame = embed_page(page, "viewer")
    assert 'srcdoc="&lt;html&gt;&lt;body&gt;&lt;p class=&quot;x&quot;&gt;&quot;a&quot; &amp; b' in frame
    assert "src=" not in frame.replace("srcdoc=", "")
    assert (
        data_links([tmp_path / "run.csv"], "Data") == '<p class="note">Data: <a href="run.csv" download>run.csv</a></p>'
    )


def test_generated_c_code_declares_only_what_it_uses():
    import re as _re

    code = equations_c("unicycle")
    names = _re.findall(r"const double (\w+) = ", code)
    body = code.split("{", 1)[1]
    for name in names:
        assert len(_re.findall(rf"\b{name}\b", body)) >= 2, name  # declared and used
    assert "const double x_G" not in code and "const double alpha " not in code  # cyclic coordinates unused


def test_generated_c_code_compiles_without_warnings(tmp_path):
    import shutil
    import subprocess

    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        pytest.skip("no C compiler on this machine")
    src = tmp_path / "eom.c"
    src.write_text(equations_c("unicycle"))
    res = subprocess.run(
        [gcc, "-Wall", "-Wextra", "-Werror", "-c", str(src), "-o", str(tmp_path / "eom.o")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 0, res.stderr


def test_latex_equations_show_the_mass_matrix_by_named_entries():
    from appell.report import equations_latex

    tex = equations_latex("unicycle")
    (line,) = [ln for ln in tex.splitlines() if ln.startswith("M(q) = ")]
    assert len(line) < 300 and "M_{11} & 0 & M_{13}" in line and "M_{13} & 0 & M_{33}" in line
    assert "\nM_{11} &= " in tex and "\nM_{66} &= " in tex and "\nM_{31} &= " not in tex
