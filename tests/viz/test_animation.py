"""The offline HTML viewer and the GIF/MP4 export of appell.viz.animation (no browser).

The viewer draws whatever ``Scene`` the run's model declares (``model.geometry()``, found
from ``Solution.meta``), or a scene given directly: checked here with the unicycle, the
rolling disc and a model-free sliding box. The real-browser checks of the page are in
``test_browser_animation.py``.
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
from appell.models.base import Model
from appell.models.geometry import Body, Box, Scene, Sphere, TracedPoint
from appell.models.rolling_disc import RollingDisc
from appell.models.unicycle import INPUT_NAMES, STATE_NAMES, TABLE_2, Unicycle
from appell.simulate import Solution
from appell.viz import frame_times, scene_for, write_html, write_video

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


def box_scene() -> Scene:
    """A model-free scene: a box (with a ball on top) sliding along x0, its centre traced."""
    cart = Body(
        "cart",
        (
            Box("hull", size=(0.6, 0.3, 0.2), color="#1f77b4"),
            Sphere("lamp", radius=0.06, center=(0.25, 0.0, 0.13), color="#d62728"),
        ),
    )

    def pose(s: Any, p: Any) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        n = len(s["x"])
        return {"cart": (np.column_stack([s["x"], np.zeros(n), np.full(n, 0.1)]), np.eye(3))}

    def centre(s: Any, p: Any) -> np.ndarray:
        return np.column_stack([s["x"], np.zeros_like(s["x"]), np.zeros_like(s["x"])])

    return Scene((cart,), ("x",), pose, traced=(TracedPoint("centre", centre, color="#2ca02c"),))


def box_run(t_final: float = 3.0) -> Solution:
    """The box slides 1.5 m forward and back (no model, no inputs)."""
    t = np.linspace(0.0, t_final, 301)
    x = 1.5 * np.sin(np.pi * t / t_final)[:, None]
    return Solution(t, x, np.zeros((len(t), 0)), "finished", "slid", ("x",), (), {})


def disc_run(t_final: float = 2.0, speed: float = 1.5) -> Solution:
    """A cheap rolling-disc-shaped run: rolling along a gentle curve with a wobbling lean."""
    R = 0.3
    t = np.linspace(0.0, t_final, 401)
    names = RollingDisc.state_names
    x = np.zeros((len(t), len(names)))
    col = {n: i for i, n in enumerate(names)}
    psi = 0.3 * t
    x[:, col["theta"]] = 0.1 * np.sin(3 * t)
    x[:, col["psi"]] = psi
    x[:, col["phi"]] = speed / R * t
    x[:, col["x"]] = speed / 0.3 * np.sin(psi)
    x[:, col["y"]] = speed / 0.3 * (1 - np.cos(psi))
    meta = {"model": "RollingDisc", "params": {"m": 1.0, "R": R, "g": 9.81}, "controller": "None"}
    return Solution(t, x, np.zeros((len(t), 0)), "finished", "rolled", names, (), meta)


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
    from scipy.spatial.transform import Rotation

    from appell.models.unicycle_geometry import solution_geometry

    sol = synthetic_run(2.0, dt=0.05)  # saved exactly on the 20 fps frame grid
    data = viewer_data(write_html(sol, tmp_path / "run.html", fps=20))
    fr = data["frames"]
    n = len(fr["t"])
    assert n == 41
    np.testing.assert_allclose(fr["t"], sol.t, atol=1e-6)
    g = solution_geometry(sol)
    # the scene is the model's, body by body and primitive by primitive
    assert data["scene"] == Unicycle().geometry().to_dict()
    assert [b["name"] for b in fr["bodies"]] == ["wheel", "body", "balance", "steer"]
    for body in fr["bodies"]:
        name = body["name"]
        np.testing.assert_allclose(np.reshape(body["p"], (n, 3)), g.centre(name), atol=1e-4)
        q = np.reshape(body["q"], (n, 4))
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=5e-5)
        np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), g.rotation(name), atol=1e-4)
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)  # sign-continuous for interpolation
    (trace,) = fr["traces"]
    assert trace["name"] == "contact point P"
    np.testing.assert_allclose(np.reshape(trace["points"], (n, 3)), g.P, atol=1e-4)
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
    assert {k: data["params"][k] for k in ("R", "h", "r_b", "r_s")} == {"R": 0.2, "h": 0.3, "r_b": 0.1, "r_s": 0.15}
    assert data["scene"] == Unicycle(R=0.2, r_b=0.1).geometry().to_dict()
    # G sits at R cos(theta) with the drawing radius
    G = np.reshape(data["frames"]["bodies"][0]["p"], (-1, 3))
    assert G[0, 2] == pytest.approx(0.2 * np.cos(sol["theta"][0]), abs=1e-4)
    csv = sol.to_csv(tmp_path / "run.csv")
    assert write_html(Solution.load(csv), tmp_path / "b.html").is_file()


def test_html_rejects_bad_input(tmp_path: Path) -> None:
    sol = synthetic_run(0.2)
    with pytest.raises(InvalidInputError, match="fps=0"):
        write_html(sol, tmp_path / "x.html", fps=0)
    with pytest.raises(InvalidInputError, match="not a Solution"):
        write_html(object(), tmp_path / "x.html")
    with pytest.raises(ValueError, match="unknown parameter 'radius'"):
        write_html(sol, tmp_path / "x.html", params={"radius": 1.0})
    bare = Solution(sol.t, sol.x[:, :6], sol.u, "finished", "", STATE_NAMES[:6], INPUT_NAMES, dict(sol.meta))
    with pytest.raises(InvalidInputError, match="lacks a state the geometry of model 'unicycle' needs"):
        write_html(bare, tmp_path / "x.html")
    anonymous = Solution(sol.t, sol.x, sol.u, "finished", "", STATE_NAMES, INPUT_NAMES)
    with pytest.raises(InvalidInputError, match=r"does not say which model.*pass model=NAME \(one of .*unicycle"):
        write_html(anonymous, tmp_path / "x.html")
    assert write_html(anonymous, tmp_path / "named.html", model="unicycle").is_file()
    with pytest.raises(InvalidInputError, match="'sleigh' is not a registered model"):
        write_html(anonymous, tmp_path / "x.html", model="sleigh")
    assert not (tmp_path / "x.html").exists()


def test_html_without_inputs_still_plots_angles(tmp_path: Path) -> None:
    sol = synthetic_run(0.3)
    no_u = Solution(sol.t, sol.x, np.zeros((len(sol.t), 0)), "finished", "", STATE_NAMES, (), dict(sol.meta))
    data = viewer_data(write_html(no_u, tmp_path / "x.html"))
    # the unicycle's reported states: non-cyclic angles, then the cyclic yaw (in degrees)
    assert [g["label"] for g in data["plots"]["groups"]] == ["theta, gamma (deg)", "psi (deg)"]


def test_html_plots_are_chosen_from_the_model(tmp_path: Path) -> None:
    """Reported states and inputs with the model's units; angles shown in degrees."""
    data = viewer_data(write_html(synthetic_run(0.3), tmp_path / "x.html"))
    groups = data["plots"]["groups"]
    assert [[s["name"] for s in g["series"]] for g in groups] == [["theta", "gamma"], ["psi"], list(INPUT_NAMES)]
    assert [g["unit"] for g in groups] == ["deg", "deg", Unicycle.unit("M_w")]
    assert groups[2]["label"] == "M_w, M_b, M_s (N m)"


# ---------------------------------------------------------------- any model, any scene
def test_a_model_without_geometry_is_a_clear_error(tmp_path: Path) -> None:
    class Sleigh(Model):
        name = "sleigh"
        state_names = ("x",)

    run = Solution(np.array([0.0, 1.0]), np.zeros((2, 1)), np.zeros((2, 0)), "finished", "", ("x",), ())
    with pytest.raises(InvalidInputError, match=r"model 'sleigh' \(Sleigh\) declares no viewer geometry"):
        write_html(run, tmp_path / "x.html", model=Sleigh)
    with pytest.raises(InvalidInputError, match="declares no viewer geometry"):
        write_video(run, tmp_path / "x.gif", model=Sleigh)
    assert not (tmp_path / "x.html").exists() and not (tmp_path / "x.gif").exists()


def test_a_model_free_scene_is_drawn(tmp_path: Path) -> None:
    run = box_run()
    data = viewer_data(write_html(run, tmp_path / "box.html", scene=box_scene(), fps=10))
    assert data["title"] == "scene run — open loop"
    assert [p["kind"] for p in data["scene"]["bodies"][0]["primitives"]] == ["box", "sphere"]
    (body,) = data["frames"]["bodies"]
    p = np.reshape(body["p"], (-1, 3))
    np.testing.assert_allclose(p[:, 0], np.interp(frame_times(run.t, 10), run.t, run["x"]), atol=1e-4)
    np.testing.assert_allclose(np.reshape(body["q"], (-1, 4)), [[0, 0, 0, 1]] * len(p))
    assert data["frames"]["traces"][0]["name"] == "centre"
    assert [g["label"] for g in data["plots"]["groups"]] == ["x"]
    n, size, _ = _gif_frames(write_video(run, tmp_path / "box.gif", scene=box_scene(), fps=5))
    assert n == len(frame_times(run.t, 5)) == 16 and size == (640, 360)


def test_the_rolling_disc_is_animated_from_its_metadata(tmp_path: Path) -> None:
    run = disc_run()
    scene, params, model = scene_for(run)
    assert isinstance(model, RollingDisc) and params["R"] == 0.3 and scene.body_names == ("disc",)
    data = viewer_data(write_html(run, tmp_path / "disc.html", fps=20))
    assert data["scene"] == RollingDisc(R=0.3).geometry().to_dict()
    (disc,) = data["frames"]["bodies"]
    G = np.reshape(disc["p"], (-1, 3))
    theta = np.interp(frame_times(run.t, 20), run.t, run["theta"])
    np.testing.assert_allclose(G[:, 2], 0.3 * np.cos(theta), atol=1e-4)  # eq. 13
    P = np.reshape(data["frames"]["traces"][0]["points"], (-1, 3))
    np.testing.assert_allclose(P[:, 2], 0.0, atol=1e-4)  # eq. 8
    assert [g["label"] for g in data["plots"]["groups"]] == ["theta (deg)"]
    # the saved run (NPZ and CSV) still knows its model
    for path in (run.to_npz(tmp_path / "disc.npz"), run.to_csv(tmp_path / "disc.csv")):
        again = viewer_data(write_html(Solution.load(path), tmp_path / "again.html", fps=20))
        assert again["scene"] == data["scene"]
    n, _, _ = _gif_frames(write_video(run, tmp_path / "disc.gif", fps=5))
    assert n == 11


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
    import appell.viz.video as video  # where write_video looks ffmpeg up

    monkeypatch.setattr(video, "ffmpeg_path", lambda: None)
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
    """A 20 s run at 5 fps gives 101 frames, the last at 20 s (export time at 20 fps: benchmarks/)."""
    sol = synthetic_run(20.0)
    seen: list[tuple[int, int]] = []
    out = write_video(sol, tmp_path / "run.gif", fps=5, progress=lambda done, total: seen.append((done, total)))
    assert _gif_frames(out)[0] == 101
    assert seen == [(k, 101) for k in range(1, 102)]  # progress after every frame


def test_cli_animate_names_a_model_without_geometry(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`appell animate` resolves the saved run's model; one without geometry is a one-line error."""
    import appell.models.registry as registry
    from appell.cli import main

    class Sleigh(Model):
        name = "sleigh"
        state_names = ("x",)

    run = Solution(np.array([0.0, 1.0]), np.zeros((2, 1)), np.zeros((2, 0)), "finished", "", ("x",), ())
    run.meta["model"] = "sleigh"
    saved = run.to_npz(tmp_path / "sleigh.npz")
    registry.register("sleigh", Sleigh)
    try:
        with pytest.raises(SystemExit) as exc:
            main(["animate", str(saved)])
    finally:
        registry._registered.pop("sleigh", None)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "model 'sleigh' (Sleigh) declares no viewer geometry" in err
    assert not (tmp_path / "sleigh.html").exists()
    # and a disc run saved to a file is animated by the same command
    disc = disc_run(0.5).to_npz(tmp_path / "disc.npz")
    main(["animate", str(disc), "--fps", "10"])
    assert viewer_data(tmp_path / "disc.html")["scene"]["bodies"][0]["name"] == "disc"
