"""The viewer marks where the tyre slides (issue #14): per-frame slip flags colour the contact trace."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from appell.control import PD
from appell.models.tyre import MagicFormulaTyre
from appell.models.unicycle import TyreUnicycle, Unicycle
from appell.simulate import Solution, simulate
from appell.viz.animation import SLIP_COLOR, write_html


def _page_data(path) -> dict:
    text = path.read_text()
    m = re.search(r'<script type="application/json" id="appell-data">(.*?)</script>', text, re.S)
    assert m is not None
    return json.loads(m.group(1))


def _set3(model):
    x0 = model.initial_state(speed=5.0, theta=np.radians(15), gamma=np.radians(15), psi=np.radians(15))
    return simulate(model, x0, 0.4, 2e-3, controller=PD(), method="rk4")


def test_tyre_run_carries_slip_flags_per_frame_and_no_slip_run_none(tmp_path):
    model = TyreUnicycle(tyre=MagicFormulaTyre(mu=0.1))
    sol = _set3(model)
    sol.to_npz(tmp_path / "ice.npz")
    page = write_html(Solution.load(tmp_path / "ice.npz"), tmp_path / "ice.html", fps=50)
    data = _page_data(page)
    slip = data["slip"]
    flags = np.array(slip["flags"], dtype=bool)
    assert len(flags) == len(data["frames"]["t"])
    assert slip["trace"] == data["scene"]["traced"][0]["name"] == "contact point P"
    assert slip["color"] == SLIP_COLOR and "slides" in data["scene"]["caption"]
    # the flags are the model's own, sample by sample: a frame slides when a sample since the last one did
    use = model.friction_use(sol.x, sol.u)
    t_frames = np.array(data["frames"]["t"])
    for k, tk in enumerate(t_frames):
        lo = t_frames[k - 1] if k else -np.inf
        window = (sol.t > lo + 1e-12) & (sol.t <= tk + 1e-12)
        assert flags[k] == bool(np.any(use[window] >= 0.99)), k
    assert flags.any() and slip["frames_slipping"] == int(flags.sum())
    # the rolling-without-slipping model cannot slide: no flags
    plain = write_html(_set3(Unicycle()), tmp_path / "plain.html", fps=50)
    assert "slip" not in _page_data(plain)


def test_asphalt_run_has_flags_all_clear(tmp_path):
    sol = _set3(TyreUnicycle(tyre=MagicFormulaTyre(mu=0.8)))
    data = _page_data(write_html(sol, tmp_path / "dry.html", fps=50))
    assert len(data["slip"]["flags"]) == len(data["frames"]["t"]) and not any(data["slip"]["flags"])


@pytest.mark.browser
def test_browser_colours_the_contact_trace_where_it_slides(tmp_path):
    """In chromium: the contact trace has per-vertex colours, red exactly on the slipping frames."""
    from browser import launch

    sol = _set3(TyreUnicycle(tyre=MagicFormulaTyre(mu=0.1)))
    page_path = write_html(sol, tmp_path / "ice.html", fps=50)
    flags = _page_data(page_path)["slip"]["flags"]
    with launch() as s:
        s.page.goto(page_path.as_uri())
        s.page.wait_for_function("() => !!(window.appellViewer && window.appellViewer.ready)", timeout=10_000)
        colours = s.page.evaluate(
            """() => {
              const line = window.appellViewer.three.scene.getObjectByName('contact point P');
              const c = line.geometry.getAttribute('color');
              return {vertexColors: line.material.vertexColors, rgb: c ? Array.from(c.array) : null};
            }"""
        )
        assert not s.console_errors(), s.console_errors()
    assert colours["vertexColors"] is True and colours["rgb"] is not None
    rgb = np.array(colours["rgb"]).reshape(-1, 3)
    red = (rgb[:, 0] > 0.5) & (rgb[:, 1] < 0.2) & (rgb[:, 2] < 0.2)
    assert len(rgb) == len(flags) and np.array_equal(red, np.array(flags, dtype=bool))


def test_gif_draws_the_slipping_segments_in_red(tmp_path):
    """The video overlays the slipping part of the contact trace in SLIP_COLOR."""
    from PIL import Image

    from appell.viz.animation import write_video

    def red_pixels(mu: float) -> int:
        gif = write_video(_set3(TyreUnicycle(tyre=MagicFormulaTyre(mu=mu))), tmp_path / f"{mu}.gif", fps=10, fmt="gif")
        with Image.open(gif) as im:
            im.seek(1)  # t = 0.1 s: the frame whose interval holds the slide of the first 10 ms
            rgb = np.asarray(im.convert("RGB"), dtype=int)
        left = rgb[:, : int(0.55 * rgb.shape[1])]  # the 3D view
        # SLIP_COLOR #e8000b; the spoke and the balancing flywheel are red in both runs
        return int(np.sum((left[..., 0] > 180) & (left[..., 1] < 60) & (left[..., 2] < 60)))

    assert red_pixels(0.1) > red_pixels(0.8) + 5
