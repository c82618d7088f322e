"""Paths, Frenet projection, speed profiles and routes (issue #13, items 2-3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.special import fresnel

from appell.errors import ScenarioError
from appell.maneuver.routes import ISO_3888_1, ROUTES, gates_passed, iso_lane_change, route
from appell.motion.paths import (
    Arc,
    Clothoid,
    Line,
    Path,
    PathError,
    SpeedProfile,
    Waypoints,
    frenet,
    path_from_dict,
    speed_profile_from_dict,
    wrap_angle,
)

#: line - clothoid - arc - clothoids - line, continuous curvature, minimum radius 10 m
TRACK = Path(
    [
        Line(10.0),
        Clothoid(8.0, 0.0, 0.1),
        Arc.from_angle(10.0, 1.0),
        Clothoid(8.0, 0.1, -0.05),
        Clothoid(4.0, -0.05, 0.0),
        Line(5.0),
    ],
    start=(1.0, -2.0),
    heading=0.3,
)


def unit_speed(path: Path, s: np.ndarray, h: float = 1e-5) -> np.ndarray:
    x1, y1 = path.position(s - h)
    x2, y2 = path.position(s + h)
    return np.hypot(x2 - x1, y2 - y1) / (2 * h)


def heading_rate(path: Path, s: np.ndarray, h: float = 1e-5) -> np.ndarray:
    return (path.heading(s + h) - path.heading(s - h)) / (2 * h)


@pytest.mark.parametrize(
    "segment",
    [Line(7.0), Arc(4.0, 5.0), Arc(-3.0, 9.0), Clothoid(6.0, 0.0, 0.3), Clothoid(5.0, 0.2, -0.4)],
    ids=["line", "arc-left", "arc-right", "clothoid", "clothoid-reversing"],
)
def test_segments_are_parametrised_by_arc_length(segment):
    path = Path([segment])
    assert path.length == segment.length
    s = np.linspace(1e-3, segment.length - 1e-3, 41)
    np.testing.assert_allclose(unit_speed(path, s), 1.0, atol=1e-8)
    np.testing.assert_allclose(heading_rate(path, s), path.curvature(s), atol=1e-7)
    # the heading is the direction of the tangent
    x1, y1 = path.position(s - 1e-6)
    x2, y2 = path.position(s + 1e-6)
    np.testing.assert_allclose(wrap_angle(np.arctan2(y2 - y1, x2 - x1) - path.heading(s)), 0.0, atol=1e-7)


def test_curvature_of_each_segment_type():
    s = np.linspace(0.0, 6.0, 13)
    assert np.all(Path([Line(6.0)]).curvature(s) == 0.0)
    np.testing.assert_allclose(Path([Arc(-4.0, 6.0)]).curvature(s), -0.25, rtol=0, atol=0)
    np.testing.assert_allclose(Path([Clothoid(6.0, 0.1, 0.4)]).curvature(s), 0.1 + 0.05 * s, atol=1e-15)
    arc = Arc.from_angle(2.0, math.pi / 2)
    assert arc.length == pytest.approx(math.pi)
    x, y, h = Path([arc]).poses[-1]
    assert (x, y, h) == pytest.approx((2.0, 2.0, math.pi / 2), abs=1e-14)
    # every point of an arc is at its radius from the centre
    xs, ys = Path([arc]).position(np.linspace(0, arc.length, 9))
    np.testing.assert_allclose(np.hypot(xs, ys - 2.0), 2.0, atol=1e-14)


@pytest.mark.parametrize(("length", "k1"), [(3.0, 0.5), (10.0, -0.2), (2.0, 2.0)])
def test_clothoid_endpoint_vs_fresnel_integrals(length, k1):
    c = k1 / length
    t = length * math.sqrt(abs(c) / math.pi)
    S, C = fresnel(t)
    expected = (math.sqrt(math.pi / abs(c)) * C, math.copysign(math.sqrt(math.pi / abs(c)) * S, c))
    x, y, h = Path([Clothoid(length, 0.0, k1)]).poses[-1]
    assert (x, y) == pytest.approx(expected, abs=1e-12)
    assert h == pytest.approx(0.5 * k1 * length, abs=1e-14)


@pytest.mark.parametrize(("k0", "k1"), [(0.3, -0.1), (-0.2, 0.05), (1e-3, 1.001e-3), (0.5, 0.5)])
def test_clothoid_with_offset_curvature_vs_quadrature(k0, k1):
    L = 7.0
    c = (k1 - k0) / L
    x_ref = quad(lambda s: math.cos(k0 * s + 0.5 * c * s**2), 0, L, epsabs=1e-13, epsrel=1e-13, limit=200)[0]
    y_ref = quad(lambda s: math.sin(k0 * s + 0.5 * c * s**2), 0, L, epsabs=1e-13, epsrel=1e-13, limit=200)[0]
    x, y, _ = Path([Clothoid(L, k0, k1)]).poses[-1]
    assert (x, y) == pytest.approx((x_ref, y_ref), abs=1e-11)


def test_continuity_at_joins():
    eps = 1e-9
    for sb in TRACK.boundaries[1:-1]:
        before = np.array(TRACK.evaluate(np.array([sb - eps])))[:, 0]
        after = np.array(TRACK.evaluate(np.array([sb + eps])))[:, 0]
        assert np.hypot(*(after[:2] - before[:2])) < 1e-8  # position
        assert abs(after[2] - before[2]) < 1e-8  # heading
        assert abs(after[3] - before[3]) < 1e-8  # curvature (clothoids matched)
    # the first pose is where the path was placed
    assert TRACK.pose(0.0) == pytest.approx((1.0, -2.0, 0.3))


def test_figure_eight_closes():
    path = route("figure_eight").path
    assert path.is_closed
    assert path.length == pytest.approx(4 * math.pi * 5.0)
    assert path.position(path.length / 2) == pytest.approx((0.0, 0.0), abs=1e-12)  # the tangent point
    assert path.heading(path.length / 2) == pytest.approx(2 * math.pi)
    assert path.curvature(path.length / 4) == pytest.approx(0.2)
    assert path.curvature(3 * path.length / 4) == pytest.approx(-0.2)
    _, ys = path.position(np.linspace(0, path.length, 400))
    assert np.max(ys) == pytest.approx(10.0, abs=1e-3) and np.min(ys) == pytest.approx(-10.0, abs=1e-3)


def test_waypoints_spline_passes_through_points_with_continuous_curvature():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [18.0, 6.0], [20.0, 15.0], [12.0, 22.0]])
    path = Path.from_waypoints(pts)
    wp = path.segments[0]
    assert isinstance(wp, Waypoints)
    xs, ys = path.position(wp.knot_s)
    np.testing.assert_allclose(np.stack([xs, ys], -1), pts, atol=1e-9)
    s = np.linspace(0.01, path.length - 0.01, 57)
    np.testing.assert_allclose(unit_speed(path, s), 1.0, atol=1e-7)
    np.testing.assert_allclose(heading_rate(path, s), path.curvature(s), atol=1e-6)
    for sk in wp.knot_s[1:-1]:  # G2 at the interior points
        k = path.curvature(np.array([sk - 1e-7, sk + 1e-7]))
        assert abs(k[1] - k[0]) < 1e-5
    k_end = path.curvature(np.array([0.0, path.length]))
    np.testing.assert_allclose(k_end, 0.0, atol=1e-9)  # natural ends
    clamped = Path.from_waypoints(pts, heading_start=0.5, heading_end=-1.0)
    assert clamped.heading(0.0) == pytest.approx(0.5, abs=1e-12)
    assert wrap_angle(clamped.heading(clamped.length)) == pytest.approx(-1.0, abs=1e-12)


def test_closed_waypoints_are_periodic():
    path = Path.from_waypoints([[10, 0], [0, 10], [-10, 0], [0, -10]], closed=True)
    assert path.is_closed
    assert path.heading(path.length) - path.heading(0.0) == pytest.approx(2 * math.pi)
    k = path.curvature(np.array([0.0, path.length]))
    assert k[0] == pytest.approx(k[1], abs=1e-9)


def test_frenet_of_points_at_known_offsets():
    s = np.array([2.0, 12.0, 20.0, 28.0, 42.0])
    d = np.array([0.5, -1.0, 2.0, -3.0, 0.25])
    x, y, h, _ = TRACK.evaluate(s)
    px, py = x - d * np.sin(h), y + d * np.cos(h)
    s_hat, e_y, e_psi = frenet(TRACK, px, py, h + np.array([0.1, -0.2, 0.0, 3.0, -3.0]))
    np.testing.assert_allclose(s_hat, s, atol=1e-9)
    np.testing.assert_allclose(e_y, d, atol=1e-9)  # positive to the left
    np.testing.assert_allclose(e_psi, [0.1, -0.2, 0.0, 3.0, -3.0], atol=1e-12)
    _, _, nan = frenet(TRACK, px, py)
    assert np.all(np.isnan(nan))
    # wrapped heading error
    _, _, e = frenet(TRACK, px[:1], py[:1], h[:1] + 2 * math.pi + 0.1)
    assert e[0] == pytest.approx(0.1)


def test_frenet_on_a_circle_and_beyond_the_ends():
    circle = Path([Arc.from_angle(5.0, 1.5 * math.pi)])
    # a point outside the circle at angle 1 rad from the start: offset -2 (right, outside a left turn)
    a = 1.0
    px, py = 7.0 * math.sin(a), 5.0 - 7.0 * math.cos(a)
    s, e_y, _ = frenet(circle, px, py)
    assert s == pytest.approx(5.0 * a, abs=1e-10) and e_y == pytest.approx(-2.0, abs=1e-10)
    s, e_y, _ = frenet(Path([Line(10.0)]), [-3.0, 14.0], [1.0, -2.0])
    np.testing.assert_allclose(s, [0.0, 10.0])
    np.testing.assert_allclose(e_y, [1.0, -2.0])


def test_frenet_window_disambiguates_the_figure_eight_crossing():
    path = route("figure_eight").path
    L = path.length
    # just after the tangent point on the second (right) circle, slightly off the path
    s_true = L / 2 + 0.3
    x, y, h, _ = path.evaluate(s_true)
    px, py = x - 0.01 * math.sin(h), y + 0.01 * math.cos(h)
    s, e_y, _ = frenet(path, px, py, s_guess=s_true - 0.1, window=2.0)
    assert s == pytest.approx(s_true, abs=1e-9) and e_y == pytest.approx(0.01, abs=1e-9)
    s_far, _, _ = frenet(path, px, py, s_guess=0.2, window=1.0)  # the first circle's start
    assert abs(s_far - s_true) > 1.0


@settings(max_examples=60, deadline=None)
@given(
    s=st.floats(0.05, TRACK.length - 0.05),
    d=st.floats(-4.0, 4.0),
    dh=st.floats(-3.1, 3.1),
)
def test_projection_property(s, d, dh):
    x, y, h, _ = TRACK.evaluate(s)
    px, py = x - d * math.sin(h), y + d * math.cos(h)
    s_hat, e_y, e_psi = frenet(TRACK, px, py, h + dh)
    assert s_hat == pytest.approx(s, abs=1e-8)
    assert e_y == pytest.approx(d, abs=1e-8)
    assert e_psi == pytest.approx(dh, abs=1e-9)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(st.floats(0.05, TRACK.length - 0.05), st.floats(-4.0, 4.0)), min_size=1, max_size=200))
def test_projection_vectorized_matches_pointwise(samples):
    s = np.array([a for a, _ in samples])
    d = np.array([b for _, b in samples])
    x, y, h, _ = TRACK.evaluate(s)
    px, py = x - d * np.sin(h), y + d * np.cos(h)
    s_hat, e_y, _ = frenet(TRACK, px, py)
    np.testing.assert_allclose(s_hat, s, atol=1e-8)
    np.testing.assert_allclose(e_y, d, atol=1e-8)
    s1, e1, _ = frenet(TRACK, px[0], py[0])
    assert float(s1) == pytest.approx(s_hat[0], abs=1e-12) and float(e1) == pytest.approx(e_y[0], abs=1e-12)


def test_speed_profile_respects_limits_and_reaches_stops():
    path = route("clothoid_entry").path
    sp = SpeedProfile(path.length, 4.0, 1.0, 1.5, stops=[25.0, 40.0], dwell=2.0, path=path, lateral_accel=1.2)
    s = sp.s
    v = sp.v
    assert np.all(v <= 4.0 + 1e-12)
    a = np.diff(v**2) / (2 * np.diff(s))
    assert np.all(a <= 1.0 + 1e-9) and np.all(a >= -1.5 - 1e-9)
    assert np.all(v**2 * np.abs(path.curvature(s)) <= 1.2 + 1e-9)
    assert sp.speed(25.0) == 0.0 and sp.speed(40.0) == 0.0
    assert sp.speed(0.0) == 0.0 and sp.speed(path.length) == 0.0
    # it does cruise where it can, and the limits are active somewhere
    assert np.max(v) == pytest.approx(4.0)
    assert np.max(a) == pytest.approx(1.0) and np.min(a) == pytest.approx(-1.5)
    # the turn (radius 10 m) is taken at sqrt(1.2 * 10) m/s
    assert sp.speed(55.0) == pytest.approx(math.sqrt(12.0), rel=1e-9)
    # time and arc length are inverse; the vehicle dwells at the stops
    ss = np.linspace(0, path.length, 50)
    np.testing.assert_allclose(sp.s_at(sp.time(ss)), ss, atol=1e-8)
    t_stop = sp.time(25.0)
    assert sp.s_at(t_stop + 1.9) == pytest.approx(25.0)
    assert sp.s_at(t_stop + 2.1) > 25.0
    assert sp.s_at(sp.duration) == pytest.approx(path.length)


def test_speed_profile_closed_form_trapezoid():
    sp = SpeedProfile(20.0, 3.0, 1.0, 2.0)
    # accelerate 3 s over 4.5 m, cruise 13.25 m, brake 1.5 s over 2.25 m
    assert sp.duration == pytest.approx(3.0 + 13.25 / 3.0 + 1.5, rel=1e-9)
    assert sp.speed(4.5) == pytest.approx(3.0) and sp.speed(2.0) == pytest.approx(2.0)
    assert sp.acceleration(1.0) == pytest.approx(1.0) and sp.acceleration(19.0) == pytest.approx(-2.0)


def test_path_from_dict_builds_segments():
    table = {
        "start": [1.0, 2.0],
        "heading_deg": 90.0,
        "segments": [
            {"type": "line", "length": 5.0},
            {"type": "clothoid", "length": 4.0, "curvature_end": 0.25},
            {"type": "arc", "radius": 4.0, "angle_deg": 45.0},
            {"type": "arc", "radius": -4.0, "length": 2.0},
        ],
    }
    path = path_from_dict(table)
    assert [seg.kind for seg in path.segments] == ["line", "clothoid", "arc", "arc"]
    assert path.pose(0.0) == pytest.approx((1.0, 2.0, math.pi / 2))
    assert path.length == pytest.approx(5 + 4 + math.pi + 2)
    wp = path_from_dict({"waypoints": [[0, 0], [5, 1], [9, 4]]})
    assert wp.position(0.0) == pytest.approx((0.0, 0.0))
    sp = speed_profile_from_dict({"cruise": 2.0, "accel": 1.0, "decel": 1.0, "stops": [5.0]}, path)
    assert sp.speed(5.0) == 0.0


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"segments": [{"type": "line", "length": -1.0}]}, r"\[path\]\.segments\[0\].*line length = -1"),
        ({"segments": [{"type": "arc", "radius": 0.0, "length": 1.0}]}, r"segments\[0\].*radius = 0"),
        ({"segments": [{"type": "arc", "radius": 3.0}]}, r"segments\[0\] needs exactly one of length"),
        ({"segments": [{"type": "spiral", "length": 1.0}]}, r"segments\[0\]\.type = 'spiral'"),
        (
            {"segments": [{"type": "line", "length": 1.0, "radius": 2.0}]},
            r"unknown key \[path\]\.segments\[0\]\.radius",
        ),
        ({"segments": [{"type": "line", "length": 1.0}], "colour": 1}, r"unknown key \[path\]\.colour"),
        ({}, r"exactly one of segments or waypoints"),
        ({"waypoints": [[0, 0], [0, 0]]}, r"\[path\]\.waypoints: waypoints 0 and 1 coincide"),
        ({"segments": [{"type": "clothoid", "length": 2.0}]}, r"segments\[0\]\.curvature_end is missing"),
        ({"segments": [{"type": "line", "length": 1.0}], "start": [0.0]}, r"\[path\]\.start"),
    ],
)
def test_path_from_dict_errors_name_the_key(table, message):
    with pytest.raises(ScenarioError, match=message) as info:
        path_from_dict(table)
    assert isinstance(info.value, PathError)
    assert "\n" not in str(info.value)


def test_speed_profile_errors_name_the_key():
    path = Path([Line(10.0)])
    with pytest.raises(PathError, match=r"\[path\.speed\]\.stops\[0\] = 12"):
        speed_profile_from_dict({"cruise": 2.0, "accel": 1.0, "decel": 1.0, "stops": [12.0]}, path)
    with pytest.raises(PathError, match=r"\[path\.speed\]\.decel is missing"):
        speed_profile_from_dict({"cruise": 2.0, "accel": 1.0}, path)
    with pytest.raises(PathError, match=r"\[path\.speed\]\.cruise = 0"):
        speed_profile_from_dict({"cruise": 0.0, "accel": 1.0, "decel": 1.0}, path)


# ----------------------------------------------------------------------------- routes
def test_shipped_routes_build():
    for name in ROUTES:
        r = route(name)
        assert r.path.length > 0 and r.speed.duration > 0
    with pytest.raises(PathError, match="unknown route 'nowhere'"):
        route("nowhere")


def test_iso_lane_change_geometry_and_scaling():
    r = route("iso_lane_change")
    k = 0.3 / 1.8
    assert r.data["scale"] == pytest.approx(k)
    g = r.gates
    assert len(g) == 6
    xs = [gate.left[0] for gate in g]
    sections = np.cumsum([0.0, *ISO_3888_1["section_lengths"]]) * k
    np.testing.assert_allclose(xs, sections[[0, 1, 2, 3, 4, 5]], atol=1e-12)
    np.testing.assert_allclose([gate.width for gate in g[:2]], 1.1 * 0.3 + 0.25 * k)
    np.testing.assert_allclose([gate.width for gate in g[2:4]], 0.3 + 1.0 * k)
    np.testing.assert_allclose([gate.width for gate in g[4:]], 1.3 * 0.3 + 0.25 * k)
    assert g[2].right[1] == pytest.approx(3.5 * k)
    assert r.speed.cruise == pytest.approx(30 / 3.6 * math.sqrt(k))
    assert iso_lane_change(reference_speed=80 / 3.6)["speed"]["cruise"] == pytest.approx(9.072, abs=1e-3)
    # the reference path has continuous curvature and runs through the gate centres
    s = np.linspace(0, r.path.length, 4001)
    assert np.max(np.abs(np.diff(r.path.curvature(s)))) < 5e-3
    for gate in g:
        cx, cy = (gate.left[0] + gate.right[0]) / 2, (gate.left[1] + gate.right[1]) / 2
        _, e_y, _ = frenet(r.path, cx, cy)
        assert abs(float(e_y)) < 1e-9


def test_gates_passed():
    r = route("iso_lane_change")
    _, x, y = r.path.sample(0.01)
    assert gates_passed(r, x, y) == [True] * 6
    straight = gates_passed(r, x, np.full_like(y, 0.1))
    assert straight == [True, True, False, False, True, True]
    # a path that misses the side lane to the left
    assert gates_passed(r, x, y + 0.3)[2:4] == [False, False]
    # touching only the cone does not count; a single sample crossing does
    gate = r.gates[0]
    assert gates_passed(r, [gate.left[0] - 1, gate.left[0] + 1], [gate.left[1], gate.left[1]])[0] is False
    with pytest.raises(PathError, match="same length"):
        gates_passed(r, [0.0, 1.0], [0.0])


def test_delivery_route_stops_at_its_waypoints():
    r = route("delivery")
    wp = r.path.segments[0]
    np.testing.assert_allclose(r.speed.stops, wp.knot_s[[2, 4]])
    assert r.speed.speed(r.speed.stops).tolist() == [0.0, 0.0]
    x, y = r.path.position(r.speed.stops)
    np.testing.assert_allclose(np.stack([x, y], -1), [[30.0, 10.0], [15.0, 35.0]], atol=1e-9)
    assert r.speed.dwell == 3.0


def test_clothoid_entry_matches_the_steady_turn():
    r = route("clothoid_entry")
    s = np.array([5.0, 15.0, 40.0])
    np.testing.assert_allclose(r.path.curvature(s), [0.0, 0.05, 0.1], atol=1e-14)
    assert r.speed.speed(40.0) == pytest.approx(5.0)
