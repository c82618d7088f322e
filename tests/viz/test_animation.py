"""The offline HTML viewer and the GIF/MP4 export of appell.viz.animation (no browser).

The real-browser checks of the page are in ``test_browser_animation.py``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from appell.errors import InvalidInputError
from appell.models.unicycle import INPUT_NAMES, STATE_NAMES, TABLE_2
from appell.simulate import Solution
from appell.viz import frame_times, write_html, write_video

R = TABLE_2["R"]


def synthetic_run(t_final: float = 1.0, dt: float = 1e-3, *, status: str = "finished", speed: float = 2.0) -> Solution:
    """A cheap, smooth unicycle-shaped run (no simulation): a gently weaving roll.

    Kinematically consistent for the drawing (x_G' = R phi' cos psi, y_G' = R phi' sin psi),
    with wobbling tilt and pitch, spinning flywheels and sinusoidal torques.
    """
    t = np.arange(0.0, t_final + 0.5 * dt, dt)
    t[-1] = t_final
    n = len(t)
    x = np.zeros((n, len(STATE_NAMES)))
    col = {name: i for i, name in enumerate(STATE_NAMES)}
    psi = 0.4 * np.sin(0.5 * t)
    phi = speed / R * t
    x[:, col["theta"]] = 0.12 * np.sin(2.0 * t) * np.exp(-0.1 * t)
    x[:, col["gamma"]] = 0.08 * np.cos(1.3 * t)
    x[:, col["psi"]] = psi
    steps = np.diff(phi) * R
    x[1:, col["x_G"]] = np.cumsum(steps * np.cos(psi[1:]))
    x[1:, col["y_G"]] = np.cumsum(steps * np.sin(psi[1:]))
    x[:, col["phi"]] = phi
    x[:, col["alpha"]] = 30.0 * t
    x[:, col["beta"]] = -20.0 * t
    x[:, col["sigma2"]] = speed / R
    u = np.column_stack([np.sin(t), 2 * np.cos(3 * t), 0.5 * np.sin(5 * t)])
    message = {
        "finished": f"reached t_final = {t_final:g} s",
        "fell": f"fell: |tilt| or |pitch| reached 80 deg at t = {t_final:.6g} s",
        "non-finite": "the state became non-finite",
    }[status]
    return Solution(
        t,
        x,
        u,
        status,
        message,
        STATE_NAMES,
        INPUT_NAMES,
        {"model": "Unicycle", "params": dict(TABLE_2), "controller": "synthetic"},
    )


def viewer_data(path: Path) -> dict[str, Any]:
    """The JSON payload embedded in a page written by write_html."""
    text = path.read_text(encoding="utf-8")
    m = re.search(r'<script type="application/json" id="appell-data">(.*?)</script>', text, re.S)
    assert m, "no appell-data script in the page"
    return json.loads(m.group(1))


# ---------------------------------------------------------------- frames
def test_frame_times_grid_and_end() -> None:
    np.testing.assert_allclose(frame_times([0.0, 1.0], 10), np.linspace(0, 1, 11))
    ft = frame_times([0.0, 0.5, 0.73], 10)
    assert len(ft) == 9 and ft[-1] == 0.73 and ft[-2] == pytest.approx(0.7)
    assert len(frame_times(np.linspace(0, 20, 20001), 20)) == 401
    assert len(frame_times(np.linspace(0, 20, 20001), 60)) == 1201
    np.testing.assert_array_equal(frame_times([3.0], 60), [3.0])
    with pytest.raises(InvalidInputError, match="non-empty"):
        frame_times([], 10)


# ---------------------------------------------------------------- HTML
def test_html_is_self_contained_and_small(tmp_path: Path) -> None:
    sol = synthetic_run(20.0)
    out = write_html(sol, tmp_path / "sub" / "run.html")
    assert out == tmp_path / "sub" / "run.html" and out.is_file()
    size = out.stat().st_size
    assert size < 20e6, f"HTML of a 20 s run at 60 fps is {size / 1e6:.1f} MB"
    text = out.read_text(encoding="utf-8")
    # nothing to fetch: no external script/style/image references
    assert not re.search(r"<script[^>]+\bsrc=", text)
    assert not re.search(r"""(?:src|href)=["']?(?:https?:)?//""", text)
    assert "<link" not in text.replace('<link rel="icon" href="data:,">', "")
    assert 'id="src-three"' in text and 'id="src-orbit"' in text and "OrbitControls" in text
    data = viewer_data(out)
    assert data["fps"] == 60
    assert len(data["frames"]["t"]) == 1201
    assert data["end_text"] == "" and data["status"] == "finished"
    assert data["t_end_text"] == "t = 20.000 s"


def test_html_frames_carry_the_geometry(tmp_path: Path) -> None:
    from appell.viz.geometry import solution_geometry

    sol = synthetic_run(2.0, dt=0.05)  # saved exactly on the 20 fps frame grid
    data = viewer_data(write_html(sol, tmp_path / "run.html", fps=20))
    fr = data["frames"]
    n = len(fr["t"])
    assert n == 41
    np.testing.assert_allclose(fr["t"], sol.t, atol=1e-6)
    g = solution_geometry(sol)
    np.testing.assert_allclose(np.reshape(fr["G"], (n, 3)), g.G, atol=1e-4)
    np.testing.assert_allclose(np.reshape(fr["B"], (n, 3)), g.B, atol=1e-4)
    np.testing.assert_allclose(np.reshape(fr["P"], (n, 3)), g.P, atol=1e-4)
    for name in ("wheel", "body", "balance", "steer"):
        q = np.reshape(fr[f"q_{name}"], (n, 4))
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=5e-5)
    groups = {s["name"] for grp in data["plots"]["groups"] for s in grp["series"]}
    assert groups == {"theta", "gamma", "psi", "M_w", "M_b", "M_s"}
    theta = next(s for grp in data["plots"]["groups"] for s in grp["series"] if s["name"] == "theta")
    np.testing.assert_allclose(theta["values"], np.degrees(sol["theta"]), atol=1e-4)


def test_html_resamples_long_runs_to_the_frame_rate(tmp_path: Path) -> None:
    sol = synthetic_run(3.0, dt=1e-3)
    data = viewer_data(write_html(sol, tmp_path / "run.html", fps=25))
    assert len(data["frames"]["t"]) == len(frame_times(sol.t, 25)) == 76
    assert len(data["plots"]["t"]) <= 2001


def test_html_fell_status_text(tmp_path: Path) -> None:
    sol = synthetic_run(0.7345, status="fell")
    out = write_html(sol, tmp_path / "fell.html")
    text = out.read_text(encoding="utf-8")
    assert "FELL at t = 0.734 s" in text or "FELL at t = 0.735 s" in text
    data = viewer_data(out)
    assert data["end_text"].startswith("FELL at t = ")
    assert data["frames"]["t"][-1] == pytest.approx(0.7345)
    assert data["status_line"].startswith("FELL at t = ")


def test_html_non_finite_run_keeps_finite_part(tmp_path: Path) -> None:
    sol = synthetic_run(1.0, status="non-finite")
    sol.x[-10:, STATE_NAMES.index("theta")] = np.nan
    data = viewer_data(write_html(sol, tmp_path / "nf.html"))
    assert data["end_text"].startswith("STOPPED (non-finite state) at t = 0.99")
    assert data["frames"]["t"][-1] == pytest.approx(sol.t[-11])


def test_html_params_override_and_loaded_runs(tmp_path: Path) -> None:
    sol = synthetic_run(0.5)
    saved = sol.to_npz(tmp_path / "run.npz")
    loaded = Solution.load(saved)
    data = viewer_data(write_html(loaded, tmp_path / "a.html", params={"R": 0.2, "r_b": 0.1}))
    assert data["params"] == {"R": 0.2, "h": 0.3, "r_b": 0.1, "r_s": 0.15}
    # G sits at R cos(theta) with the drawing radius
    G = np.reshape(data["frames"]["G"], (-1, 3))
    assert G[0, 2] == pytest.approx(0.2 * np.cos(sol["theta"][0]), abs=1e-4)
    csv = sol.to_csv(tmp_path / "run.csv")
    assert write_html(Solution.load(csv), tmp_path / "b.html").is_file()


def test_html_rejects_bad_input(tmp_path: Path) -> None:
    sol = synthetic_run(0.2)
    with pytest.raises(InvalidInputError, match="fps=0"):
        write_html(sol, tmp_path / "x.html", fps=0)
    with pytest.raises(InvalidInputError, match="not a Solution"):
        write_html(object(), tmp_path / "x.html")
    with pytest.raises(ValueError, match="unknown parameter"):
        write_html(sol, tmp_path / "x.html", params={"radius": 1.0})
    bare = Solution(sol.t, sol.x[:, :6], sol.u, "finished", "", STATE_NAMES[:6], INPUT_NAMES)
    with pytest.raises(InvalidInputError, match="lacks a state"):
        write_html(bare, tmp_path / "x.html")


def test_html_without_inputs_still_plots_angles(tmp_path: Path) -> None:
    sol = synthetic_run(0.3)
    no_u = Solution(sol.t, sol.x, np.zeros((len(sol.t), 0)), "finished", "", STATE_NAMES, ())
    data = viewer_data(write_html(no_u, tmp_path / "x.html"))
    assert [g["label"] for g in data["plots"]["groups"]] == ["tilt, pitch (deg)", "yaw (deg)"]


# ---------------------------------------------------------------- video
def _gif_frames(path: Path) -> tuple[int, tuple[int, int], int]:
    with Image.open(path) as im:
        return im.n_frames, im.size, int(im.info.get("duration", 0))


def test_gif_has_one_frame_per_frame_time(tmp_path: Path) -> None:
    sol = synthetic_run(1.0)
    out = write_video(sol, tmp_path / "run.gif", fps=10)
    n, size, duration = _gif_frames(out)
    assert n == len(frame_times(sol.t, 10)) == 11
    assert size == (640, 360)
    assert duration == 100


def test_gif_of_a_fall_ends_on_the_fall(tmp_path: Path) -> None:
    sol = synthetic_run(0.73, status="fell")
    out = write_video(sol, tmp_path / "fell.anim", fps=10, fmt="gif")
    n, _, _ = _gif_frames(out)
    assert n == 9  # 0, 0.1, ..., 0.7 and the fall at 0.73


def test_mp4_without_ffmpeg_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import appell.viz.animation as animation

    monkeypatch.setattr(animation, "ffmpeg_path", lambda: None)
    with pytest.raises(InvalidInputError, match=r"ffmpeg.*--gif"):
        write_video(synthetic_run(0.2), tmp_path / "run.mp4")
    assert not (tmp_path / "run.mp4").exists()


def test_mp4_with_ffmpeg(tmp_path: Path) -> None:
    """MP4 through ffmpeg (from PATH, or the imageio-ffmpeg test dependency)."""
    out = write_video(synthetic_run(0.5), tmp_path / "run.mp4", fps=10)
    data = out.read_bytes()
    assert len(data) > 1000 and data[4:8] == b"ftyp"  # an MP4 container


def test_video_format_errors(tmp_path: Path) -> None:
    sol = synthetic_run(0.2)
    with pytest.raises(InvalidInputError, match=r"\.gif or \.mp4"):
        write_video(sol, tmp_path / "run.avi")
    with pytest.raises(InvalidInputError, match="fmt='webm'"):
        write_video(sol, tmp_path / "run.gif", fmt="webm")
    with pytest.raises(InvalidInputError, match="fps=-5"):
        write_video(sol, tmp_path / "run.gif", fps=-5)


@pytest.mark.slow
def test_gif_of_a_20s_run_has_every_frame(tmp_path: Path) -> None:
    """A 20 s run at 20 fps gives 401 frames (its export time is measured in benchmarks/)."""
    sol = synthetic_run(20.0)
    out = write_video(sol, tmp_path / "run.gif", fps=20)
    assert _gif_frames(out)[0] == 401
