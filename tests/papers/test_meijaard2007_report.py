"""The bicycle's report (``appell report --model whipple``) is one self-contained page (issue #22, item 4).

Like the unicycle's report (appell.papers.cao2024.report): moved alone to another folder,
the page loads nothing but itself — figures as data URLs, the 3D animation embedded as
``<iframe srcdoc>`` — while its data files stay linked (``<a href>``, not loaded).
"""

from __future__ import annotations

import shutil
from html.parser import HTMLParser

import pytest

from appell.cli import main

#: Attributes through which a browser loads another resource when the page is shown.
LOADING_ATTRIBUTES: dict[str, tuple[str, ...]] = {
    "iframe": ("src",),
    "frame": ("src",),
    "img": ("src", "srcset"),
    "script": ("src",),
    "link": ("href",),
    "source": ("src", "srcset"),
    "video": ("src", "poster"),
    "audio": ("src",),
    "track": ("src",),
    "embed": ("src",),
    "object": ("data",),
    "input": ("src",),
    "image": ("href", "xlink:href"),
    "use": ("href", "xlink:href"),
    "feimage": ("href", "xlink:href"),
}
#: What a self-contained page may load: inline data, blobs it makes itself, an empty frame,
#: or a fragment of itself.
INLINE = ("data:", "blob:", "about:", "#")


class _Loads(HTMLParser):
    """Every resource a page (and the pages in its ``srcdoc`` frames) would load."""

    def __init__(self) -> None:
        super().__init__()
        self.loads: list[tuple[str, str]] = []  # (where, the URL or text it loads)
        self.frames: list[dict[str, str | None]] = []
        self._in_style = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        for attr in LOADING_ATTRIBUTES.get(tag, ()):
            if values.get(attr):
                self.loads.append((f"<{tag} {attr}>", values[attr] or ""))
        if tag == "iframe":
            self.frames.append(values)
            if values.get("srcdoc"):
                inner = _Loads()
                inner.feed(values["srcdoc"] or "")
                self.loads += [(f"(in srcdoc) {where}", value) for where, value in inner.loads]
        style = values.get("style") or ""
        if "url(" in style:
            self.loads.append((f"<{tag} style>", style))
        self._in_style = tag == "style"

    def handle_data(self, data: str) -> None:
        if self._in_style and "url(" in data:
            self.loads.append(("<style>", data))

    def handle_endtag(self, tag: str) -> None:
        self._in_style = False


def _external(loads: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """The loads that point at a file or a URL (neither inline data nor a fragment)."""
    out = []
    for where, value in loads:
        if where.endswith("style>"):  # CSS: every url(...) must be inline data
            urls = [u.strip(" '\"") for u in value.split("url(")[1:]]
            if all(u.startswith(INLINE) for u in urls):
                continue
        elif value.strip().startswith(INLINE):
            continue
        out.append((where, value[:120]))
    return out


@pytest.fixture(scope="module")
def moved_report(tmp_path_factory):
    """The bicycle report with its animation, written to one folder and copied ALONE to another."""
    out = tmp_path_factory.mktemp("whipple-report")
    try:
        main(["report", "--model", "whipple", "--out", str(out)])
    except SystemExit as exc:  # pragma: no cover - a failure shows the exit code
        assert exc.code in (0, None)
    assert (out / "whipple-self-stable.html").is_file()  # the viewer is still written beside it
    alone = tmp_path_factory.mktemp("moved")
    shutil.copy2(out / "report.html", alone / "report.html")
    assert [p.name for p in alone.iterdir()] == ["report.html"]
    return alone / "report.html"


@pytest.mark.slow
def test_the_moved_report_refers_to_no_file(moved_report):
    html = moved_report.read_text(encoding="utf-8")
    parser = _Loads()
    parser.feed(html)
    assert _external(parser.loads) == []
    # the animation is embedded: one frame, its page inline, no src
    assert len(parser.frames) == 1
    frame = parser.frames[0]
    assert "src" not in frame and 'id="appell-data"' in (frame.get("srcdoc") or "")
    assert "Whipple" in (frame.get("title") or "")
    # Fig. 3 and the runs figure inline as PNG data; the viewer and nothing else linked for download
    assert html.count('src="data:image/png;base64,') == 2
    assert '<a href="whipple-self-stable.html" download>' in html


@pytest.mark.slow
@pytest.mark.browser
def test_the_moved_report_plays_offline_in_a_real_browser(moved_report):
    """Headless Chromium, network off: the embedded viewer starts and plays; the page fetches only itself."""
    from browser import launch  # tests/browser.py

    with launch() as session:
        page = session.page
        page.context.set_offline(True)
        page.goto(moved_report.as_uri())
        page.wait_for_load_state("load")
        frames = page.locator("iframe")
        assert frames.count() == 1
        frames.nth(0).scroll_into_view_if_needed()
        frame = frames.nth(0).element_handle().content_frame()
        frame.wait_for_function("() => !!(window.appellViewer && window.appellViewer.ready)", timeout=30_000)
        assert frame.text_content("#time") == "t = 0.000 s"
        frame.click("#play")
        frame.wait_for_function("() => window.appellViewer.frame > 10", timeout=30_000)
        assert frame.text_content("#time") != "t = 0.000 s"
        for k in range(page.locator("figure img").count()):
            assert page.locator("figure img").nth(k).evaluate("img => img.naturalWidth") > 300, k
        files = [u for u in session.requests if u.startswith("file:")]
        assert set(files) == {moved_report.as_uri()}, files
        assert session.external_requests() == []
        assert session.console_errors() == []
