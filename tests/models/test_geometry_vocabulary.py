"""The viewer-geometry vocabulary of appell.models.geometry, and the rolling disc's scene.

Primitives validate what they are given (naming the bad value), bodies and scenes check
their names, ``Scene.poses`` is vectorized and checks what the pose function returns, and
``RollingDisc().geometry()`` keeps its contact point on the ground (eq. 8) with the centre
at ``R cos(theta)`` (eq. 13).
"""

from __future__ import annotations

import numpy as np
import pytest

from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.geometry import (
    Body,
    Box,
    Cylinder,
    Rod,
    Scene,
    Sphere,
    Torus,
    TracedPoint,
    rotation_to_quaternion,
    rotation_y,
    sign_continuous,
)
from appell.models.rolling_disc import RollingDisc


def _slider_scene(**kwargs: object) -> Scene:
    box = Body("cart", (Box("hull", size=(0.4, 0.2, 0.1), color="#1F77B4"),))

    def pose(s, p):
        n = len(s["x"])
        return {"cart": (np.column_stack([s["x"], np.zeros(n), np.full(n, 0.05)]), np.eye(3))}

    return Scene((box,), ("x",), pose, **kwargs)


def test_primitives_describe_themselves_and_normalise() -> None:
    c = Cylinder("axle", radius=0.1, length=0.2, axis=(0, 2, 0), color="#AABBCC")
    assert c.axis == (0.0, 1.0, 0.0) and c.color == "#aabbcc"
    d = c.to_dict()
    assert d == {
        "kind": "cylinder",
        "name": "axle",
        "color": "#aabbcc",
        "opacity": 1.0,
        "radius": 0.1,
        "length": 0.2,
        "axis": [0.0, 1.0, 0.0],
        "center": [0.0, 0.0, 0.0],
    }
    assert Torus("tyre", radius=0.3, tube=0.02, axis="y").extent() == pytest.approx(0.32)
    assert Box("b", size=(2, 2, 1), center=(0, 0, 1)).extent() == pytest.approx(2.5)
    assert Rod("spoke", start=(0, 0, 0), end=(0, 0, -0.3)).to_dict()["end"] == [0.0, 0.0, -0.3]
    # outlines are body-axes polylines of the right size
    (ring,) = Torus("tyre", radius=0.3, tube=0.02, axis="y").outline()
    np.testing.assert_allclose(np.linalg.norm(ring, axis=1), 0.32)
    np.testing.assert_allclose(ring[:, 1], 0.0, atol=1e-15)  # in the plane normal to y
    edges = Box("b", size=(2, 4, 6)).outline()
    assert np.abs(np.concatenate(edges)).max(axis=0).tolist() == [1.0, 2.0, 3.0]
    for circle in Sphere("s", radius=0.5, center=(1, 0, 0)).outline():
        np.testing.assert_allclose(np.linalg.norm(circle - [1, 0, 0], axis=1), 0.5)


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: Cylinder("c", radius=-1), InvalidParameterError, "radius=-1"),
        (lambda: Cylinder("c", axis="w"), InvalidInputError, "axis='w'"),
        (lambda: Cylinder("c", axis=(0, 0, 0)), InvalidInputError, "zero vector"),
        (lambda: Box("b", size=(1, 0, 1)), InvalidParameterError, "size along y"),
        (lambda: Sphere("s", color="red"), InvalidInputError, "color='red'"),
        (lambda: Sphere("s", opacity=0), InvalidInputError, "opacity=0"),
        (lambda: Torus("t", radius=0.1, tube=0.2), InvalidParameterError, "tube=0.2"),
        (lambda: Rod("r", start=(1, 1, 1), end=(1, 1, 1)), InvalidInputError, "same point"),
        (lambda: Rod("r", start=(1, 1)), InvalidInputError, "three finite numbers"),
        (lambda: Sphere(""), InvalidInputError, "non-empty"),
        (lambda: Body("b", ()), InvalidInputError, "no primitives"),
        (lambda: Body("b", (Sphere("s"), Sphere("s"))), InvalidInputError, r"\['s'\] repeat"),
        (lambda: Body("b", ("sphere",)), InvalidInputError, "not a primitive"),
    ],
)
def test_bad_primitives_and_bodies_are_named(make, error, match) -> None:
    with pytest.raises(error, match=match):
        make()


def test_scene_poses_are_vectorized_and_checked() -> None:
    scene = _slider_scene(
        traced=(TracedPoint("centre", lambda s, p: np.column_stack([s["x"], 0 * s["x"], 0 * s["x"]])),)
    )
    x = np.linspace(0, 1, 5)[:, None]
    pos, rot = scene.poses(x, {})["cart"]
    assert pos.shape == (5, 3) and rot.shape == (5, 3, 3)  # a constant rotation is broadcast
    np.testing.assert_allclose(pos[:, 0], x[:, 0])
    np.testing.assert_allclose(scene.traces(x, {})["centre"][:, 0], x[:, 0])
    assert scene.follow == "cart" and scene.to_dict()["bodies"][0]["color"] == "#1f77b4"
    with pytest.raises(InvalidInputError, match=r"expected \(N, 1\)"):
        scene.poses(np.zeros((5, 2)), {})
    bad = Scene(scene.bodies, ("x",), lambda s, p: {})
    with pytest.raises(InvalidInputError, match="no pose for body 'cart'"):
        bad.poses(x, {})
    shapes = Scene(scene.bodies, ("x",), lambda s, p: {"cart": (np.zeros((2, 3)), np.eye(3))})
    with pytest.raises(InvalidInputError, match=r"pose of body 'cart' has shapes \(2, 3\)"):
        shapes.poses(x, {})
    scaled = Scene(scene.bodies, ("x",), lambda s, p: {"cart": (np.zeros(3), 2 * np.eye(3))})
    with pytest.raises(InvalidInputError, match="rotation of body 'cart' at row 0 is not a rotation matrix"):
        scaled.poses(x, {})
    with pytest.raises(InvalidInputError, match="follow='wheel'"):
        _slider_scene(follow="wheel")
    with pytest.raises(InvalidInputError, match=r"\['cart'\] repeat"):
        Scene(scene.bodies * 2, ("x",), scene.pose)
    wrong = _slider_scene(traced=(TracedPoint("p", lambda s, p: np.zeros((2, 2))),))
    with pytest.raises(InvalidInputError, match="traced point 'p' has shape"):
        wrong.traces(x, {})


def test_quaternions_of_a_spin_are_sign_continuous() -> None:
    phi = np.linspace(0, 6 * np.pi, 300)
    q = rotation_to_quaternion(rotation_y(phi))
    assert np.any(np.sum(q[1:] * q[:-1], axis=1) < 0)  # the raw w >= 0 choice jumps ...
    q = sign_continuous(q)
    assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)  # ... the aligned one does not


def test_rolling_disc_scene_rolls_on_the_ground() -> None:
    disc = RollingDisc(R=0.25)
    scene = disc.geometry()
    assert scene.body_names == ("disc",) and scene.state_names == disc.state_names
    rng = np.random.default_rng(3)
    x = rng.normal(size=(40, disc.n_states))
    col = {n: x[:, i] for i, n in enumerate(disc.state_names)}
    (G, rot) = scene.poses(x, disc.params)["disc"]
    np.testing.assert_allclose(G[:, 2], 0.25 * np.cos(col["theta"]), atol=1e-15)  # eq. 13
    np.testing.assert_allclose(G[:, :2], np.column_stack([col["x"], col["y"]]))
    (P,) = scene.traces(x, disc.params).values()
    np.testing.assert_allclose(P[:, 2], 0.0, atol=1e-14)  # eq. 8: on the ground
    np.testing.assert_allclose(np.linalg.norm(P - G, axis=1), 0.25)
    # the disc's axle (its body y axis) is perpendicular to G -> P
    np.testing.assert_allclose(np.einsum("ki,ki->k", P - G, rot[:, :, 1]), 0.0, atol=1e-14)
    rim = next(p for p in scene.body("disc").primitives if p.name == "rim")
    assert rim.radius + rim.tube == pytest.approx(0.25)
