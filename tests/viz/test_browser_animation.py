"""The HTML viewer in a REAL headless Chromium (Debian's, via Playwright; WebGL on SwiftShader).

Opens the page from a file:// URL and checks: no console errors, no network requests (only
the file itself and its inline blob:/data: URLs), the first frame within 3 s, playback
changes the rendered 3D canvas, the slider reaches the final time, a fall shows its banner,
and without WebGL the plots and a clear message remain. The page builds its meshes from the
scene the model declares: checked with the unicycle, the rolling disc and a model-free box.
"""

from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_animation import box_run, box_scene, disc_run, synthetic_run

from appell.viz import write_html
from browser import BrowserSession, launch

pytestmark = pytest.mark.browser

READY = "() => !!(window.appellViewer && window.appellViewer.ready)"


@pytest.fixture(scope="module")
def run_html(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 20 s run at 60 fps: the size the issue budgets for."""
    return write_html(synthetic_run(20.0), tmp_path_factory.mktemp("viewer") / "run.html")


def _open(session: BrowserSession, path: Path) -> float:
    """Load the page and wait for its first frame; return the wall time it took (s)."""
    start = time.perf_counter()
    session.page.goto(path.as_uri())
    session.page.wait_for_function(READY, timeout=10_000)
    return time.perf_counter() - start


def _shot(session: BrowserSession, selector: str) -> np.ndarray:
    png = session.page.locator(selector).screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def test_viewer_offline_plays_and_seeks(run_html: Path) -> None:
    with launch() as s:
        elapsed = _open(s, run_html)
        page = s.page
        state = page.evaluate("() => ({...window.appellViewer})")
        assert state["webgl"] is True, "WebGL (SwiftShader) did not start in headless chromium"
        assert elapsed < 3.0, f"first frame after {elapsed:.2f} s"
        assert state["firstFrameMs"] < 3000
        assert state["nFrames"] == 1201
        assert page.text_content("#time") == "t = 0.000 s"
        assert page.is_hidden("#end-banner")
        assert page.is_hidden("#webgl-msg")

        before = _shot(s, "#scene")
        assert before.std() > 5, "the 3D canvas is blank"
        page.click("#play")
        page.wait_for_function("() => window.appellViewer.frame > 30", timeout=10_000)
        assert page.evaluate("window.appellViewer.playing") is True
        assert page.text_content("#play") == "Pause"
        after = _shot(s, "#scene")
        changed = np.mean(np.any(np.abs(after - before) > 24, axis=-1))
        assert changed > 0.005, f"only {changed:.2%} of the canvas changed while playing"

        page.click("#play")  # pause
        assert page.evaluate("window.appellViewer.playing") is False
        page.locator("#slider").fill("1200")
        assert page.text_content("#time") == "t = 20.000 s"
        assert page.evaluate("window.appellViewer.frame") == 1200
        assert page.is_hidden("#end-banner")  # finished, not fell

        # the playback speed and the follow toggle are live controls
        page.select_option("#speed", "4")
        page.locator("#slider").fill("0")
        page.click("#play")
        page.wait_for_function("() => window.appellViewer.frame >= 240", timeout=20_000)
        page.uncheck("#follow")
        page.click("#play")

        # clicking in the time plots seeks
        box = page.locator("#plots").bounding_box()
        assert box is not None
        page.mouse.click(box["x"] + box["width"] - 13, box["y"] + 40)
        assert page.evaluate("window.appellViewer.frame") > 1100

        assert not s.console_errors(), s.console_errors()
        assert not s.external_requests(), s.external_requests()
        assert any(u.startswith("blob:") for u in s.requests)  # the inlined modules
        assert s.requests[0] == run_html.as_uri()


def test_viewer_shows_the_fall(tmp_path: Path) -> None:
    out = write_html(synthetic_run(0.7345, status="fell"), tmp_path / "fell.html")
    with launch() as s:
        _open(s, out)
        page = s.page
        assert page.is_hidden("#end-banner")
        assert page.text_content("#status").startswith("FELL at t = 0.73")
        n = page.evaluate("window.appellViewer.nFrames")
        page.locator("#slider").fill(str(n - 1))
        assert page.is_visible("#end-banner")
        assert page.text_content("#end-banner").startswith("FELL at t = 0.73")
        assert page.text_content("#time") in ("t = 0.734 s", "t = 0.735 s")
        # playing from the end restarts and runs to the fall, where it stops
        page.click("#play")
        page.wait_for_function("() => !window.appellViewer.playing", timeout=10_000)
        assert page.evaluate("window.appellViewer.frame") == n - 1
        assert page.is_visible("#end-banner")
        assert not s.console_errors(), s.console_errors()
        assert not s.external_requests(), s.external_requests()


def test_viewer_without_webgl_keeps_plots(run_html: Path) -> None:
    with launch(extra_args=["--disable-webgl", "--disable-3d-apis"]) as s:
        _open(s, run_html)
        page = s.page
        assert page.evaluate("window.appellViewer.webgl") is False
        assert page.is_visible("#webgl-msg")
        assert "WebGL is not available" in page.text_content("#webgl-msg")
        plots = _shot(s, "#plots")
        assert plots.std() > 5, "the time plots are blank"
        page.locator("#slider").fill("600")
        assert page.text_content("#time") == "t = 10.000 s"
        assert not s.console_errors(), s.console_errors()
        assert not s.external_requests(), s.external_requests()


def _meshes(session: BrowserSession) -> dict[str, list[str]]:
    """Names of the meshes under each body group of the three.js scene."""
    return session.page.evaluate(
        """() => {
          const out = {};
          for (const g of window.appellViewer.three.scene.children) {
            if (g.type === 'Group') out[g.name] = g.children.map((m) => m.name);
          }
          return out;
        }"""
    )


def _plays(session: BrowserSession, frames: int) -> float:
    """Play from the start until ``frames``; the fraction of the 3D canvas that changed."""
    page = session.page
    before = _shot(session, "#scene")
    assert before.std() > 5, "the 3D canvas is blank"
    page.click("#play")
    page.wait_for_function(f"() => window.appellViewer.frame >= {frames}", timeout=15_000)
    # pause at once: a run that returns to its start (the box) would look unchanged if the
    # screenshot of a slow, loaded machine came at the end of the playback
    page.click("#play")
    after = _shot(session, "#scene")
    return float(np.mean(np.any(np.abs(after - before) > 24, axis=-1)))


def test_viewer_builds_the_declared_primitives(run_html: Path) -> None:
    from appell.models.unicycle import Unicycle

    scene = Unicycle().geometry()
    with launch() as s:
        _open(s, run_html)
        meshes = _meshes(s)
        assert meshes == {b.name: [p.name for p in b.primitives] for b in scene.bodies}
        legend = s.page.text_content("#legend3d")
        for label in ("wheel", "balancing flywheel", "steering flywheel", "contact point P"):
            assert label in legend
        assert not s.console_errors(), s.console_errors()


def test_viewer_draws_a_model_free_scene(tmp_path: Path) -> None:
    """A box sliding along x0 (no model): drawn, played, and its trace on the ground."""
    out = write_html(box_run(), tmp_path / "box.html", scene=box_scene(), fps=30)
    with launch() as s:
        elapsed = _open(s, out)
        assert elapsed < 3.0, f"first frame after {elapsed:.2f} s"
        assert s.page.evaluate("window.appellViewer.webgl") is True
        assert _meshes(s) == {"cart": ["hull", "lamp"]}
        s.page.uncheck("#follow")  # a fixed camera sees the box move
        changed = _plays(s, 30)
        assert changed > 0.005, f"only {changed:.2%} of the canvas changed while the box slid"
        n = s.page.evaluate("window.appellViewer.nFrames")
        s.page.locator("#slider").fill(str(n - 1))
        assert s.page.text_content("#time") == "t = 3.000 s"
        assert not s.console_errors(), s.console_errors()
        assert not s.external_requests(), s.external_requests()


def test_viewer_animates_the_rolling_disc(tmp_path: Path) -> None:
    out = write_html(disc_run(), tmp_path / "disc.html", fps=30)
    with launch() as s:
        _open(s, out)
        assert _meshes(s) == {"disc": ["rim", "face", "marked radius"]}
        changed = _plays(s, 30)
        assert changed > 0.005, f"only {changed:.2%} of the canvas changed while the disc rolled"
        assert "disc" in s.page.text_content("#legend3d")
        assert not s.console_errors(), s.console_errors()
        assert not s.external_requests(), s.external_requests()
