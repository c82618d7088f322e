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
    html = (report_dir / "index.html").read_text()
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
        assert f"table3-set{k}.html" in html
    # the paper's sections, in the paper's order, each with an anchor
    ids = re.findall(r'<h2 id="([^"]+)">', html)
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
    """Headless Chromium opens the report: no console errors, every image loads."""
    from browser import launch  # tests/browser.py

    with launch() as session:
        page = session.page
        page.goto((report_dir / "index.html").as_uri())
        page.wait_for_load_state("load")
        images = page.eval_on_selector_all("img", "els => els.map(e => [e.complete, e.naturalWidth, e.alt])")
        assert len(images) >= 5
        assert all(ok and width > 0 for ok, width, _ in images), images
        assert page.locator("h1").inner_text().startswith("Autonomous unicycle")
        # the embedded animations load too, offline
        frames = page.locator("iframe")
        assert frames.count() == 3
        assert session.console_errors() == []
        assert session.external_requests() == []
