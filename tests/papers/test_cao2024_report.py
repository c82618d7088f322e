"""``appell report`` with the seed paper's sections (appell.papers.cao2024.report): printed values, figures."""

from __future__ import annotations

import re

import pytest

from appell.cli import main

FIGURES = (
    "fig3_root_locus",
    "fig4_root_locus",
    "fig5_root_locus",
    "fig6_simulation",
    "fig7_flywheels",
)


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    try:
        main(["report", "--out", str(out)])
    except SystemExit as exc:  # pragma: no cover - a failure shows the exit code
        assert exc.code in (0, None)
    return out


@pytest.mark.slow
def test_report_writes_html_and_every_figure(report_dir):
    html = (report_dir / "report.html").read_text()
    assert not (report_dir / "index.html").exists()
    for stem in FIGURES:
        assert (report_dir / f"{stem}.png").stat().st_size > 10_000
        assert (report_dir / f"{stem}.svg").exists()
    # our critical speeds beside the paper's 1.51, 1.34, 0
    for ours, paper in (("1.5092", "1.51"), ("1.3415", "1.34"), ("0.0000", "0")):
        assert re.search(rf"<td>{ours}</td><td>{paper}</td><td><span class=\"ok\">", html), ours
    # closed-loop eigenvalues for gains (72) beside the paper's
    for ours, paper in (
        ("-0.3504", "-0.35"),
        ("-0.5667", "-0.57"),
        ("-0.9287", "-0.93"),
        ("-13.0934", "-13.09"),
        ("-119.9691", "-119.97"),
        ("-405.1799", "-405.18"),
    ):
        assert f"<td>{ours}</td><td>{paper}</td>" in html, ours
    assert "7.2494" in html and "14.5776" in html
    assert html.count('class="bad">✗') == 0
    assert "Fig. 6" in html and "Fig. 7" in html and "Appendix B" in html
    for k in (1, 2, 3):
        assert (report_dir / f"table3-set{k}.csv").exists()
        # the data files are linked; the viewer is embedded (srcdoc) and linked
        for suffix in ("csv", "npz", "html"):
            assert f'<a href="table3-set{k}.{suffix}"' in html, (k, suffix)
    for stem in FIGURES:
        assert f'<a href="{stem}.svg">' in html and f'<a href="{stem}.png">' in html
    assert html.count("<iframe") == 3 and html.count("srcdoc=") == 3 and " src='table3" not in html
    # figures inline as SVG, each with a caption naming the paper's figure and its printed value
    assert html.count("<figure><svg") == 5
    for n, paper in ((3, "1.51"), (4, "1.34"), (5, "0")):
        assert re.search(rf"<b>Fig\. {n}</b>.*?\(paper: {paper} m/s\)", html), n
        assert f"Reproduce this: <code>appell locus --omega-b {(0, 0, 0, 0, 30, 100)[n]}" in html
    # Table 3's initial conditions, beside the paper's 1, 8, 15 degrees
    for k, a in ((1, 1), (2, 8), (3, 15)):
        assert f"<tr><td>set {k}</td><td>{a}°</td><td>{a}°</td><td>{a}°</td><td>{a}°, {a}°, {a}°</td></tr>" in html
    # no minus zero anywhere in the tables
    assert not re.search(r"<td>-0(\.0+)?</td>", html) and "-0.0000" not in html
    # the zero transfer functions: "0" in the G(s) column, nothing in poles or zeros
    zero = "<td><math {}><mrow><mn>0</mn></mrow></math></td><td>—</td><td>—</td><td>—</td><td>0</td></tr>"
    assert html.count(zero.format('xmlns="http://www.w3.org/1998/Math/MathML" display="inline"')) == 4
    assert "<td>0</td><td></td><td></td>" not in html
    # equations are MathML, never raw LaTeX in <pre>
    assert "<pre>" not in html and "\\frac" not in html and "\\left" not in html
    assert html.count("<math ") > 60
    # the paper's sections, in the paper's order, each with an anchor
    ids = re.findall(r'<h2 id="([^"]+)">', html)
    toc = re.findall(r'<a href="#([^"]+)">', html)
    assert set(ids) <= set(toc) and all(f'id="{t}"' in html for t in toc)
    assert ids == [
        "parameters",
        "equations",
        "linearization",
        "eigenvalues",
        "critical-speeds",
        "root-loci",
        "transfer-functions",
        "controllability",
        "closed-loop",
        "table3",
        "animations",
        "maneuvering",
    ]
    # the maneuvering section: every shipped path scenario, figure and lane-change animation
    for name in ("lane-change", "figure-eight", "clothoid-entry", "delivery"):
        assert f"<td>{name}</td><td>finished</td>" in html, name
    assert (report_dir / "maneuvering.png").exists() and (report_dir / "lane_change.html").exists()


@pytest.mark.slow
@pytest.mark.browser
def test_report_renders_in_a_real_browser(report_dir):
    """Headless Chromium, network off: MathML, contents, figures, playing animations, no errors."""
    from browser import launch  # tests/browser.py

    with launch() as session:
        page = session.page
        page.context.set_offline(True)
        page.goto((report_dir / "report.html").as_uri())
        page.wait_for_load_state("load")
        assert page.locator("h1").inner_text().startswith("Autonomous unicycle")
        # no raw LaTeX in the rendered text; every equation is a MathML element
        text = page.locator("body").inner_text()
        for raw in ("\\left", "\\frac", "\\cos{", "\\begin", "\\sigma", "$"):
            assert raw not in text, raw
        n_math = page.locator("math").count()
        assert n_math > 60
        assert page.locator("div.eq").count() == page.locator("div.eq > math[display=block]").count()
        # MathML is laid out (a MathML box has a size), not shown as plain text
        sizes = page.eval_on_selector_all("div.eq math", "els => els.map(e => e.getBoundingClientRect().height)")
        assert min(sizes) > 5
        # every link of the table of contents lands on a heading
        targets = page.eval_on_selector_all("nav.toc a", "els => els.map(e => e.getAttribute('href'))")
        assert len(targets) >= 11
        for href in targets:
            assert page.locator(f"h2{href}, h3{href}, h4{href}").count() == 1, href
        # every figure is visible with a non-trivial size
        figs = page.locator("figure svg")
        assert figs.count() == 5
        for k in range(figs.count()):
            figs.nth(k).scroll_into_view_if_needed()
            box = figs.nth(k).bounding_box()
            assert box is not None and box["width"] > 300 and box["height"] > 150, k
            assert figs.nth(k).is_visible()
        # the embedded animations load and play offline
        frames = page.locator("iframe")
        assert frames.count() == 3
        for k in range(3):
            frames.nth(k).scroll_into_view_if_needed()
            frame = frames.nth(k).element_handle().content_frame()
            frame.wait_for_function("() => !!(window.appellViewer && window.appellViewer.ready)", timeout=15_000)
            assert frame.text_content("#time") == "t = 0.000 s"
            frame.click("#play")
            frame.wait_for_function("() => window.appellViewer.frame > 10", timeout=15_000)
            assert frame.evaluate("window.appellViewer.playing") is True
            assert frame.text_content("#time") != "t = 0.000 s"
            frame.click("#play")  # pause
        assert session.console_errors() == []
        assert session.external_requests() == []


@pytest.mark.slow
def test_report_without_animations_is_light(tmp_path):
    try:
        main(["report", "--out", str(tmp_path), "--no-animations"])
    except SystemExit as exc:  # pragma: no cover - a failure shows the exit code
        assert exc.code in (0, None)
    html = (tmp_path / "report.html").read_text()
    assert "<iframe" not in html and 'id="animations"' not in html and 'href="#animations"' not in html
    assert html.count("<figure><svg") == 5 and not list(tmp_path.glob("table3-set*.html"))
    assert (tmp_path / "report.html").stat().st_size < 1_500_000
