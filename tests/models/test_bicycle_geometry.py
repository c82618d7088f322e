"""The Whipple bicycle's viewer geometry (Meijaard et al. 2007, Fig. 1 and Table 1)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import pytest

from appell.models.bicycle import BENCHMARK, STATE_NAMES, WhippleBicycle
from appell.models.bicycle_geometry import bicycle_points
from appell.models.geometry import Scene


@pytest.fixture(scope="module")
def bike() -> WhippleBicycle:
    return WhippleBicycle()


def _states(x: np.ndarray) -> dict[str, np.ndarray]:
    x = np.atleast_2d(x)
    return {n: x[:, i] for i, n in enumerate(STATE_NAMES)}


def test_scene_declares_the_four_bodies(bike):
    scene = bike.geometry()
    assert isinstance(scene, Scene)
    assert scene.body_names == ("rear_frame", "rear_wheel", "front_frame", "front_wheel")
    assert [t.name for t in scene.traced] == ["rear contact", "front contact"]
    assert "rider" in [p.name for p in scene.body("rear_frame").primitives]
    assert "handlebar" in [p.name for p in scene.body("front_frame").primitives]


def test_upright_wheel_centres_and_wheelbase(bike):
    scene = bike.geometry()
    x = bike.initial_state(speed=5.0)
    poses = scene.poses(x[None], bike.params)
    assert poses["rear_wheel"][0][0] == pytest.approx([0.0, 0.0, BENCHMARK["rR"]], abs=1e-12)
    assert poses["front_wheel"][0][0] == pytest.approx([BENCHMARK["w"], 0.0, BENCHMARK["rF"]], abs=1e-12)
    traces = scene.traces(x[None], bike.params)
    assert traces["front contact"][0] == pytest.approx([BENCHMARK["w"], 0.0, 0.0], abs=1e-12)
    assert traces["rear contact"][0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    # the rider's box sits at the rear body mass centre (xB, -zB) in the z-up viewer
    g = bicycle_points(_states(x), bike.params)
    assert g["Bo"][0] == pytest.approx([BENCHMARK["xB"], 0.0, BENCHMARK["zB"]], abs=1e-12)


def test_steer_axis_meets_the_ground_at_the_trail(bike):
    x = bike.initial_state(speed=5.0)
    g = bicycle_points(_states(x), bike.params)
    axis = g["S"][0][:, 2]  # the steer axis direction, benchmark axes (down and forward)
    assert math.degrees(math.atan2(axis[0], axis[2])) == pytest.approx(18.0, abs=1e-9)
    t = -g["Eo"][0][2] / axis[2]
    ground = g["Eo"][0] + t * axis
    assert ground[0] == pytest.approx(BENCHMARK["w"] + BENCHMARK["c"], abs=1e-12)


def test_contacts_on_the_ground_when_leaned_and_steered(bike):
    rng = np.random.default_rng(3)
    x = np.zeros((40, bike.n_states))
    x[:, 0:2] = rng.uniform(-0.7, 0.7, (40, 2))
    x[:, 2:7] = rng.uniform(-3.0, 3.0, (40, 5))
    x = bike.complete_configuration(x)
    traces = bike.geometry().traces(x, bike.params)
    for name, points in traces.items():
        assert np.max(np.abs(points[:, 2])) < 1e-9, name
    # leaned and steered: the front contact is no longer w straight ahead
    d = np.linalg.norm(traces["front contact"][:, :2] - traces["rear contact"][:, :2], axis=1)
    assert np.max(np.abs(d - BENCHMARK["w"])) > 1e-3
    # and the wheel centres are above the ground by less than the radius when leaned
    poses = bike.geometry().poses(x, bike.params)
    assert np.all(poses["rear_wheel"][0][:, 2] <= BENCHMARK["rR"] + 1e-12)
    assert np.all(poses["rear_wheel"][0][:, 2] > 0.0)


def test_rotations_are_proper(bike):
    rng = np.random.default_rng(5)
    x = np.zeros((10, bike.n_states))
    x[:, 0:7] = rng.uniform(-0.5, 0.5, (10, 7))
    x = bike.complete_configuration(x)
    for name, (_, rot) in bike.geometry().poses(x, bike.params).items():
        assert np.allclose(rot @ np.swapaxes(rot, -1, -2), np.eye(3), atol=1e-12), name
        assert np.allclose(np.linalg.det(rot), 1.0), name


def test_lean_tilts_the_bicycle_to_the_right(bike):
    # benchmark: positive lean phi is to the right (y right, z down); the viewer's y is -y
    x = bike.initial_state(speed=5.0, phi=0.3)
    pos = bike.geometry().poses(x[None], bike.params)["rear_wheel"][0][0]
    assert pos[1] == pytest.approx(-BENCHMARK["rR"] * math.sin(0.3), abs=1e-12)
    assert pos[2] == pytest.approx(BENCHMARK["rR"] * math.cos(0.3), abs=1e-12)


@pytest.mark.browser
def test_viewer_draws_the_bicycle(bike, tmp_path: Path) -> None:
    from PIL import Image

    from appell.simulate import simulate
    from appell.viz import write_html
    from browser import launch

    sol = simulate(bike, bike.initial_state(speed=5.0, phi_dot=0.5), 1.0, 0.01, method="dop853")
    out = write_html(sol, tmp_path / "bike.html", fps=30)
    scene = bike.geometry()
    with launch() as s:
        s.page.goto(out.as_uri())
        s.page.wait_for_function("() => !!(window.appellViewer && window.appellViewer.ready)", timeout=20_000)
        meshes = s.page.evaluate(
            """() => {
              const out = {};
              for (const g of window.appellViewer.three.scene.children) {
                if (g.type === 'Group') out[g.name] = g.children.map((m) => m.name);
              }
              return out;
            }"""
        )
        assert meshes == {b.name: [p.name for p in b.primitives] for b in scene.bodies}
        legend = s.page.text_content("#legend3d")
        for label in ("rear wheel", "front fork and handlebar", "rear frame and rider"):
            assert label in legend
        png = s.page.locator("#scene").screenshot()
        (tmp_path / "bike.png").write_bytes(png)
        img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
        assert img.std() > 5, "the 3D canvas is blank"
        assert not s.console_errors(), s.console_errors()
        assert not s.external_requests(), s.external_requests()
