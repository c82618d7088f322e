"""Poses of the unicycle's bodies in F0 (appell.models.unicycle_geometry) against the paper's kinematics.

Frames F0-F3 (eqs. 1-2) are rebuilt here from the printed transformation matrices; the
contact point P (eq. 8) must stay on the ground, G sits at R cos(theta) (eq. 13), B is h
above G along z3 (eq. 30), the wheel rolls without slipping (eq. 9) in a simulated run and
one wheel turn carries the centre 2 pi R. ``Unicycle().geometry()`` (the viewer's scene)
places its bodies exactly there.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.geometry import Scene
from appell.models.unicycle import Unicycle
from appell.models.unicycle_geometry import (
    frame_rotations,
    rotation_to_quaternion,
    rotation_x,
    rotation_y,
    rotation_z,
    solution_geometry,
    unicycle_geometry,
)

R, H = 0.15, 0.3


def _paper_T(psi: float, theta: float, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """T_{0,2} and T_{0,3} exactly as printed in eqs. 1-2 (F0 components -> F_j)."""
    c, s = np.cos, np.sin
    T01 = np.array([[c(psi), s(psi), 0], [-s(psi), c(psi), 0], [0, 0, 1]])
    T12 = np.array([[1, 0, 0], [0, c(theta), s(theta)], [0, -s(theta), c(theta)]])
    T23 = np.array([[c(gamma), 0, -s(gamma)], [0, 1, 0], [s(gamma), 0, c(gamma)]])
    return T12 @ T01, T23 @ T12 @ T01


def _random_angles(rng: np.random.Generator, n: int) -> np.ndarray:
    """Columns x_G, y_G, psi, theta, gamma, phi, alpha, beta."""
    a = np.empty((n, 8))
    a[:, 0:2] = rng.uniform(-50, 50, (n, 2))
    a[:, 2] = rng.uniform(-10, 10, n)
    a[:, 3:5] = rng.uniform(-1.5, 1.5, (n, 2))
    a[:, 5:8] = rng.uniform(-100, 100, (n, 3))
    return a


def test_frames_match_the_printed_transformations() -> None:
    rng = np.random.default_rng(1)
    for psi, theta, gamma in rng.uniform(-3, 3, (20, 3)):
        _, c02, c03 = frame_rotations(psi, theta, gamma)
        T02, T03 = _paper_T(psi, theta, gamma)
        np.testing.assert_allclose(c02, T02.T, atol=1e-14)
        np.testing.assert_allclose(c03, T03.T, atol=1e-14)


def test_contact_point_on_ground_and_wheel_centre_height() -> None:
    a = _random_angles(np.random.default_rng(2), 500)
    g = unicycle_geometry(*a.T, R=R, h=H)
    np.testing.assert_allclose(g.P[:, 2], 0.0, atol=1e-14)
    np.testing.assert_allclose(g.G[:, 2], R * np.cos(a[:, 3]), atol=1e-15)  # eq. 13
    np.testing.assert_allclose(g.G[:, :2], a[:, :2])
    np.testing.assert_allclose(np.linalg.norm(g.P - g.G, axis=1), R)
    # P lies below G along -z2, and z2 is the wheel plane's in-plane radial direction
    np.testing.assert_allclose(np.einsum("ki,ki->k", g.P - g.G, g.wheel[:, :, 1]), 0, atol=1e-14)


def test_body_centre_is_h_along_z3() -> None:
    a = _random_angles(np.random.default_rng(3), 200)
    g = unicycle_geometry(*a.T, R=R, h=H)
    for k in range(len(a)):
        _, T03 = _paper_T(a[k, 2], a[k, 3], a[k, 4])
        np.testing.assert_allclose(g.B[k] - g.G[k], H * T03[2], atol=1e-14)  # eq. 30
    np.testing.assert_allclose(np.linalg.norm(g.B - g.G, axis=1), H)
    for name in ("balance", "steer"):
        np.testing.assert_array_equal(g.centre(name), g.B)  # assumption (iii)
    np.testing.assert_array_equal(g.centre("wheel"), g.G)


def test_body_rotations_are_proper_and_spin_about_their_axes() -> None:
    a = _random_angles(np.random.default_rng(4), 100)
    g = unicycle_geometry(*a.T, R=R, h=H)
    eye = np.broadcast_to(np.eye(3), (100, 3, 3))
    for name in g.BODIES:
        rot = g.rotation(name)
        np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), eye, atol=1e-13)
        np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-13)
    # spin axes: wheel y2, balancing flywheel x3, steering flywheel z3
    np.testing.assert_allclose(g.wheel[:, :, 1], g.frame2[:, :, 1], atol=1e-13)
    np.testing.assert_allclose(g.balance[:, :, 0], g.frame3[:, :, 0], atol=1e-13)
    np.testing.assert_allclose(g.steer[:, :, 2], g.frame3[:, :, 2], atol=1e-13)
    np.testing.assert_array_equal(g.body, g.frame3)


def test_elementary_rotations_and_quaternions_agree_with_scipy() -> None:
    angles = np.linspace(-7, 7, 31)
    for fn, axis in ((rotation_x, "x"), (rotation_y, "y"), (rotation_z, "z")):
        np.testing.assert_allclose(fn(angles), Rotation.from_euler(axis, angles[:, None]).as_matrix(), atol=1e-14)
    mats = Rotation.random(2000, random_state=5).as_matrix()
    q = rotation_to_quaternion(mats)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), mats, atol=1e-13)
    # 180-degree turns (trace -1) are the delicate branch
    flips = Rotation.from_rotvec(np.pi * np.eye(3)).as_matrix()
    np.testing.assert_allclose(Rotation.from_quat(rotation_to_quaternion(flips)).as_matrix(), flips, atol=1e-14)


def test_quaternions_are_sign_continuous() -> None:
    phi = np.linspace(0, 6 * np.pi, 400)
    z = np.zeros_like(phi)
    g = unicycle_geometry(z, z, z, z, z, phi, 2 * phi, -3 * phi, R=R, h=H)
    for q in g.quaternions().values():
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)


def test_broadcasting_and_scalars() -> None:
    g = unicycle_geometry(0, 0, 0, 0, 0, 0, 0, 0, R=R, h=H)
    assert g.G.shape == (3,) and g.wheel.shape == (3, 3)
    np.testing.assert_allclose(g.B, [0, 0, R + H])
    g2 = unicycle_geometry(np.zeros((4, 5)), 0, 0.1, 0.2, 0.3, 0, 0, 0, R=R, h=H)
    assert g2.P.shape == (4, 5, 3) and g2.steer.shape == (4, 5, 3, 3)
    pts = g2.to_world("wheel", [[0, 0, -R], [0, 0, R]])
    assert pts.shape == (4, 5, 2, 3)
    np.testing.assert_allclose(pts[..., 0, :], g2.P, atol=1e-15)  # phi = 0: bottom point is P


def test_bad_sizes_and_bodies_are_rejected() -> None:
    with pytest.raises(InvalidParameterError, match="R=-1"):
        unicycle_geometry(0, 0, 0, 0, 0, 0, 0, 0, R=-1, h=H)
    with pytest.raises(InvalidParameterError, match="h=nan"):
        unicycle_geometry(0, 0, 0, 0, 0, 0, 0, 0, R=R, h=float("nan"))
    g = unicycle_geometry(0, 0, 0, 0, 0, 0, 0, 0, R=R, h=H)
    with pytest.raises(InvalidInputError, match="unknown body 'seat'"):
        g.rotation("seat")
    with pytest.raises(InvalidInputError, match=r"shape \(N, 3\)"):
        g.to_world("wheel", [1.0, 2.0])


def test_constructed_straight_roll_one_turn_moves_two_pi_r() -> None:
    """theta = psi = 0: integrate x_G' = R phi' (eq. 19) over phi: 0 -> 2 pi."""
    phi = np.linspace(0.0, 2 * np.pi, 2001)
    x_G = np.concatenate([[0.0], np.cumsum(R * np.diff(phi))])
    z = np.zeros_like(phi)
    g = unicycle_geometry(x_G, z, z, z, z, phi, z, z, R=R, h=H)
    np.testing.assert_allclose(g.G[-1] - g.G[0], [2 * np.pi * R, 0, 0], atol=1e-12)
    # after one full turn the wheel has the orientation it started with ...
    np.testing.assert_allclose(g.wheel[-1], g.wheel[0], atol=1e-12)
    # ... and the material point that touched the ground at the start touches it again
    start = np.array([[0.0, 0.0, -R]])
    path = g.to_world("wheel", start)[:, 0]
    np.testing.assert_allclose(path[-1], g.P[-1], atol=1e-12)
    np.testing.assert_allclose(path[len(phi) // 2], g.G[len(phi) // 2] + [0, 0, R], atol=1e-12)
    # the contact point traces a straight line of length 2 pi R
    trace = np.sum(np.linalg.norm(np.diff(g.P, axis=0), axis=1))
    assert trace == pytest.approx(2 * np.pi * R, rel=1e-9)


@pytest.fixture(scope="module")
def model() -> Unicycle:
    """The compiled unicycle model (loaded from the derivation cache)."""
    return Unicycle()


def test_simulated_straight_roll_one_turn(model: Unicycle) -> None:
    """A simulated upright run at v = 1 m/s: one wheel turn covers 2 pi R = R phi."""
    from appell.simulate import simulate

    v = 1.0
    t_turn = 2 * np.pi * R / v
    dt = t_turn / 400
    sol = simulate(model, model.operating_point(speed=v), t_turn, dt)
    assert sol.status == "finished"
    g = solution_geometry(sol)
    phi = sol["phi"]
    assert phi[-1] == pytest.approx(2 * np.pi, rel=1e-9)
    dist = np.linalg.norm(g.G[-1] - g.G[0])
    assert dist == pytest.approx(2 * np.pi * R, rel=1e-9)
    assert dist == pytest.approx(R * (phi[-1] - phi[0]), rel=1e-9)
    np.testing.assert_allclose(g.wheel[-1], g.wheel[0], atol=1e-9)


def test_simulated_run_rolls_without_slipping(model: Unicycle) -> None:
    """The wheel's material point at P has zero velocity (eq. 9) in a controlled run.

    Follows the wheel-fixed point that is at P at step k to steps k +- 1 with the rendered
    poses; its central-difference velocity must vanish while G moves at ~5 m/s. This ties the
    drawn wheel rotation (phi about y2) to the model's kinematics (eq. 19).
    """
    from appell.control import PD
    from appell.simulate import simulate

    dt = 1e-3
    sol = simulate(model, model.initial_state(5.0, 0.14, 0.14, 0.14), 1.0, dt, controller=PD())
    g = solution_geometry(sol)
    k = np.arange(1, len(sol.t) - 1, 25)
    body_pts = np.einsum("kji,kj->ki", g.wheel[k], g.P[k] - g.G[k])  # C^T (P - G)
    after = g.G[k + 1] + np.einsum("kij,kj->ki", g.wheel[k + 1], body_pts)
    before = g.G[k - 1] + np.einsum("kij,kj->ki", g.wheel[k - 1], body_pts)
    v_material = (after - before) / (2 * dt)
    v_centre = (g.G[k + 1] - g.G[k - 1]) / (2 * dt)
    assert np.min(np.linalg.norm(v_centre, axis=1)) > 4.0
    # central differences leave O(dt^2 v^3 / R^2) ~ 1e-3 m/s; a wrong rolling sign gives 2 v
    assert np.max(np.linalg.norm(v_material, axis=1)) < 5e-3
    # and the contact point itself stays on the ground throughout
    np.testing.assert_allclose(g.P[:, 2], 0.0, atol=1e-14)


# ---------------------------------------------------------------- the declared viewer scene
def test_unicycle_declares_its_scene_placed_as_the_kinematics() -> None:
    """Unicycle.geometry(): wheel at G, body and both flywheels at B, P traced on the ground."""
    model = Unicycle()  # the scene needs only the parameters, not the derivation
    scene = model.geometry()
    assert isinstance(scene, Scene)
    assert scene.body_names == ("wheel", "body", "balance", "steer")
    assert scene.state_names == model.state_names and scene.follow == "wheel"
    rng = np.random.default_rng(7)
    x = rng.normal(size=(60, model.n_states))
    x[:, model.state_index("x_G")] *= 20
    cols = {n: x[:, i] for i, n in enumerate(model.state_names)}
    g = unicycle_geometry(*(cols[n] for n in ("x_G", "y_G", "psi", "theta", "gamma", "phi", "alpha", "beta")), R=R, h=H)
    poses = scene.poses(x, model.params)
    for name, centre in (("wheel", g.G), ("body", g.B), ("balance", g.B), ("steer", g.B)):
        np.testing.assert_allclose(poses[name][0], centre, atol=1e-14)
        np.testing.assert_allclose(poses[name][1], g.rotation(name), atol=1e-14)
    (trace,) = scene.traces(x, model.params).values()
    np.testing.assert_allclose(trace, g.P, atol=1e-14)
    np.testing.assert_allclose(trace[:, 2], 0.0, atol=1e-14)


def test_unicycle_scene_sizes_follow_the_parameters() -> None:
    """The tyre reaches radius R, the mast top is above B, flywheel rims have r_b and r_s."""
    small = Unicycle(R=0.1, h=0.25, r_b=0.12, r_s=0.08).geometry()
    wheel = small.body("wheel")
    tyre = next(p for p in wheel.primitives if p.name == "tyre")
    assert tyre.radius + tyre.tube == pytest.approx(0.1)
    assert tyre.axis == (0.0, 1.0, 0.0)  # the axle is y2
    for body, r, axis in (("balance", 0.12, (1.0, 0.0, 0.0)), ("steer", 0.08, (0.0, 0.0, 1.0))):
        rim = next(p for p in small.body(body).primitives if p.name == "rim")
        assert rim.radius + rim.tube == pytest.approx(r) and rim.axis == axis
    # the fork reaches down to the axle at z3 = -h (the body's origin is B)
    legs = [p for p in small.body("body").primitives if "fork leg" in p.name]
    assert len(legs) == 2
    for leg in legs:
        assert leg.center[2] - leg.size[2] / 2 == pytest.approx(-0.25)
