"""Shipped routes: reference paths, speed schedules and gates, as data.

Each route is a ``[path]`` table in the format read by
:func:`appell.motion.paths.path_from_dict` (with a ``speed`` sub-table for
:func:`~appell.motion.paths.speed_profile_from_dict`) plus, for the lane change, the
gates (pairs of cones) as data, so that a later check can count the gates a
trajectory passes (:func:`gates_passed`). The paths are paths of the wheel's contact
point (the point the Frenet errors use).

Routes
------
``iso_lane_change``
    ISO 3888-1:2018 *Passenger cars — Test track for a severe lane-change manoeuvre —
    Part 1: Double lane-change*, scaled to the unicycle. The standard's track, for a
    vehicle of width ``b``: section 1 (entry lane) 15 m long and ``1.1 b + 0.25`` m wide;
    section 2 (lane change) 30 m; section 3 (side lane) 25 m long and ``b + 1`` m wide,
    offset 3.5 m to the left; section 4 (lane change back) 25 m; section 5 (exit lane)
    15 m long and ``1.3 b + 0.25`` m wide. Here the whole track is scaled geometrically
    by ``k = b / b_ref`` with the unicycle's width ``b = 0.3`` m (wheel plus flywheel
    housing) and a reference passenger car of ``b_ref = 1.8`` m, so ``k = 1/6``: every
    length, the constant margins (0.25 m, 1 m) and the 3.5 m offset are multiplied by
    ``k`` while the ``b`` terms use the unicycle's own width — the track is the car
    track seen at the unicycle's size (sections 2.5, 5, 4.17, 4.17, 2.5 m; lanes
    0.372, 0.467, 0.432 m wide; offset 0.583 m). The speed is scaled by ``sqrt(k)``
    (Froude scaling: equal ``v^2 / (g L)``, so the same lateral acceleration in units of
    ``g`` and the same lean as the car's roll demand): the usual 80 km/h entry speed
    becomes 9.07 m/s, which on the lane centres needs 2.3 g, so the shipped route is
    scaled from 30 km/h (3.40 m/s, 0.32 g peak). A run-in and run-out of 10 m (scaled)
    precede the first and follow the last gate; ``x = 0`` is the entry gate. Layout as
    read here: the right-hand cone rows of sections 1 and 5 lie on ``y = 0``, the
    right-hand row of section 3 at the offset; the reference path runs along the lane
    centres, joined by S-curves of four clothoids (continuous curvature). The
    dimensions are those of the standard's table as commonly reproduced (the standard's
    text was not at hand here); compare with its figure before quantitative claims.
    The contact point's path, not G's, is what the gates check.
``figure_eight``
    Two tangent circles of radius 5 m (left, then right) from their tangent point,
    at 3 m/s; curvature jumps from ``+1/5`` to ``-1/5`` 1/m at the tangent point.
``clothoid_entry``
    10 m straight, a 10 m clothoid from 0 to 1/10 1/m, then 270 degrees of a 10 m
    circle, at 5 m/s: entry into the steady turn of the issue (about 15 degrees lean).
``delivery``
    A spline through six waypoints (:class:`~appell.motion.paths.Waypoints`,
    chord-length natural cubic) with stops of 3 s at the third and fifth points;
    cruise 2 m/s, 0.5 m/s^2 up, 0.8 m/s^2 down, 1 m/s^2 lateral.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from appell.motion.paths import (
    Clothoid,
    Path,
    PathError,
    SpeedProfile,
    path_from_dict,
    speed_profile_from_dict,
)

__all__ = [
    "ISO_3888_1",
    "ROUTES",
    "Gate",
    "Route",
    "gates_passed",
    "iso_lane_change",
    "route",
    "route_decorations",
    "s_curve",
]

#: ISO 3888-1:2018 double lane change for a vehicle of width b (m): section lengths (m),
#: lane widths as (factor of b, constant m), lateral offset of the side lane (m), and
#: the customary entry speed (m/s).
ISO_3888_1: dict[str, Any] = {
    "section_lengths": (15.0, 30.0, 25.0, 25.0, 15.0),
    "lane_width_1": (1.1, 0.25),
    "lane_width_3": (1.0, 1.0),
    "lane_width_5": (1.3, 0.25),
    "offset": 3.5,
    "entry_speed": 80.0 / 3.6,
}

#: Width of the unicycle across the wheel and flywheel housing (m) and of the reference car.
UNICYCLE_WIDTH = 0.3
REFERENCE_CAR_WIDTH = 1.8


@dataclass(frozen=True)
class Gate:
    """A pair of cones the contact point must pass between.

    Attributes
    ----------
    name : str
    left, right : (float, float)
        Cone positions in ``F0`` (m), left and right seen in the direction of travel.
    """

    name: str
    left: tuple[float, float]
    right: tuple[float, float]

    @property
    def width(self) -> float:
        """Distance between the cones (m)."""
        return math.hypot(self.left[0] - self.right[0], self.left[1] - self.right[1])


@dataclass(frozen=True)
class Route:
    """A reference path with its speed schedule and gates.

    Attributes
    ----------
    name, description : str
    path : Path
        Path of the contact point.
    speed : SpeedProfile
    gates : tuple of Gate
    data : dict
        The ``[path]`` table the route was built from (with ``speed`` and ``gates``).
    """

    name: str
    description: str
    path: Path
    speed: SpeedProfile
    gates: tuple[Gate, ...] = ()
    data: Mapping[str, Any] = field(default_factory=dict)

    @property
    def cones(self) -> np.ndarray:
        """All cone positions, shape ``(2 * len(gates), 2)`` (m)."""
        return np.array([c for g in self.gates for c in (g.left, g.right)], dtype=float).reshape(-1, 2)


def s_curve(length: float, shift: float) -> list[dict[str, Any]]:
    """Four equal clothoids (curvature 0 -> k -> 0 -> -k -> 0) that shift a straight path.

    The pieces' common length ``l`` and peak curvature ``k`` are solved (Newton) so that
    the S-curve advances ``length`` (m) along its start heading and ends ``shift`` (m) to
    the left (negative: right) with the start heading and zero curvature.

    Parameters
    ----------
    length : float
        Distance advanced along the start heading (m), positive.
    shift : float
        Lateral shift at the end, to the left (m; negative: to the right).

    Returns
    -------
    list of dict
        Segment tables for :func:`~appell.motion.paths.path_from_dict`.
    """
    from scipy.optimize import fsolve

    if shift == 0.0:
        return [{"type": "line", "length": float(length)}]

    def end(p: np.ndarray) -> np.ndarray:
        ell, k = float(p[0]), float(p[1])
        segs = [Clothoid(ell, 0.0, k), Clothoid(ell, k, 0.0), Clothoid(ell, 0.0, -k), Clothoid(ell, -k, 0.0)]
        x, y, _ = Path(segs).poses[-1]
        return np.array([x - length, y - shift])

    theta = math.atan2(shift, length)  # peak heading about twice the mean slope
    ell0 = length / 4.0
    sol, _, _, msg = fsolve(end, [ell0, 2 * theta / ell0], full_output=True, xtol=1e-13)
    if np.max(np.abs(end(sol))) > 1e-9:  # pragma: no cover - geometric data only
        raise PathError(f"no S-curve of length {length} m and shift {shift} m ({msg}); use a longer section.")
    ell, k = float(sol[0]), float(sol[1])
    return [
        {"type": "clothoid", "length": ell, "curvature_start": 0.0, "curvature_end": k},
        {"type": "clothoid", "length": ell, "curvature_start": k, "curvature_end": 0.0},
        {"type": "clothoid", "length": ell, "curvature_start": 0.0, "curvature_end": -k},
        {"type": "clothoid", "length": ell, "curvature_start": -k, "curvature_end": 0.0},
    ]


def iso_lane_change(
    vehicle_width: float = UNICYCLE_WIDTH,
    reference_width: float = REFERENCE_CAR_WIDTH,
    reference_speed: float = 30.0 / 3.6,
    run: float = 10.0,
) -> dict[str, Any]:
    """The ``[path]`` table (with ``speed`` and ``gates``) of the scaled ISO 3888-1 track.

    Parameters
    ----------
    vehicle_width : float
        Width ``b`` of the vehicle (m).
    reference_width : float
        Width of the car the standard's track is scaled from (m); ``k = b / b_ref``.
    reference_speed : float
        Speed of the car (m/s), scaled by ``sqrt(k)``. The default 30 km/h gives 3.40 m/s
        and a peak lateral acceleration of 0.32 g on the lane centres; the customary
        80 km/h (9.07 m/s scaled) would need 2.3 g there (drivers use the lane widths).
    run : float
        Straight run-in before the first gate and run-out after the last, in the car's
        metres (scaled by ``k`` like the sections).
    """
    b = float(vehicle_width)
    k = b / float(reference_width)
    L = [k * ell for ell in ISO_3888_1["section_lengths"]]
    w1 = ISO_3888_1["lane_width_1"][0] * b + k * ISO_3888_1["lane_width_1"][1]
    w3 = ISO_3888_1["lane_width_3"][0] * b + k * ISO_3888_1["lane_width_3"][1]
    w5 = ISO_3888_1["lane_width_5"][0] * b + k * ISO_3888_1["lane_width_5"][1]
    off = k * ISO_3888_1["offset"]
    y1, y3, y5 = w1 / 2, off + w3 / 2, w5 / 2
    x = np.concatenate([[0.0], np.cumsum(L)])
    run_k = k * float(run)
    segments = [
        {"type": "line", "length": run_k + L[0]},
        *s_curve(L[1], y3 - y1),
        {"type": "line", "length": L[2]},
        *s_curve(L[3], y5 - y3),
        {"type": "line", "length": L[4] + run_k},
    ]
    gates = [
        {"name": "section 1 entry", "left": [x[0], w1], "right": [x[0], 0.0]},
        {"name": "section 1 exit", "left": [x[1], w1], "right": [x[1], 0.0]},
        {"name": "section 3 entry", "left": [x[2], off + w3], "right": [x[2], off]},
        {"name": "section 3 exit", "left": [x[3], off + w3], "right": [x[3], off]},
        {"name": "section 5 entry", "left": [x[4], w5], "right": [x[4], 0.0]},
        {"name": "section 5 exit", "left": [x[5], w5], "right": [x[5], 0.0]},
    ]
    v = float(reference_speed) * math.sqrt(k)
    return {
        "start": [-run_k, y1],
        "heading_deg": 0.0,
        "segments": segments,
        "speed": {"cruise": v, "accel": 1.0, "decel": 1.0, "v_start": v, "v_end": v},
        "gates": gates,
        "scale": k,
    }


#: The shipped routes as data (``[path]`` tables with ``speed`` and ``gates``).
ROUTES: dict[str, dict[str, Any]] = {
    "iso_lane_change": {
        "description": "ISO 3888-1:2018 double lane change scaled by k = 0.3/1.8 (lengths) and sqrt(k) (speed)",
        "table": iso_lane_change(),
    },
    "figure_eight": {
        "description": "two tangent circles of radius 5 m, left then right, at 3 m/s",
        "table": {
            "start": [0.0, 0.0],
            "heading_deg": 0.0,
            "segments": [
                {"type": "arc", "radius": 5.0, "angle_deg": 360.0},
                {"type": "arc", "radius": -5.0, "angle_deg": 360.0},
            ],
            "speed": {"cruise": 3.0, "accel": 1.0, "decel": 1.0, "v_start": 3.0, "v_end": 3.0},
        },
    },
    "clothoid_entry": {
        "description": "10 m straight, 10 m clothoid to 1/10 1/m, 270 deg of a 10 m circle, at 5 m/s",
        "table": {
            "start": [0.0, 0.0],
            "heading_deg": 0.0,
            "segments": [
                {"type": "line", "length": 10.0},
                {"type": "clothoid", "length": 10.0, "curvature_start": 0.0, "curvature_end": 0.1},
                {"type": "arc", "radius": 10.0, "angle_deg": 270.0},
            ],
            "speed": {"cruise": 5.0, "accel": 1.0, "decel": 1.0, "v_start": 5.0, "v_end": 5.0},
        },
    },
    "delivery": {
        "description": "spline through six waypoints with 3 s stops at the third and fifth",
        "table": {
            "waypoints": [[0.0, 0.0], [20.0, 0.0], [30.0, 10.0], [30.0, 25.0], [15.0, 35.0], [0.0, 30.0]],
            "speed": {
                "cruise": 2.0,
                "accel": 0.5,
                "decel": 0.8,
                "dwell": 3.0,
                "lateral_accel": 1.0,
                "stop_points": [2, 4],
            },
        },
    },
}


def _build(name: str, description: str, table: Mapping[str, Any]) -> Route:
    path_table = {k: v for k, v in table.items() if k not in ("speed", "gates", "scale")}
    path = path_from_dict(path_table, where=f"route {name!r} [path]")
    speed_table = dict(table.get("speed", {}))
    stop_points = speed_table.pop("stop_points", None)
    if stop_points is not None:  # stops at given waypoints (index into the points)
        knots = path.segments[0].knot_s  # type: ignore[attr-defined]
        speed_table["stops"] = [float(knots[i]) for i in stop_points]
    speed = speed_profile_from_dict(speed_table, path, where=f"route {name!r} [path.speed]")
    gates = tuple(
        Gate(g["name"], (float(g["left"][0]), float(g["left"][1])), (float(g["right"][0]), float(g["right"][1])))
        for g in table.get("gates", ())
    )
    return Route(name, description, path, speed, gates, dict(table))


def route(name: str, cruise: float | None = None) -> Route:
    """The shipped route called ``name`` (see :data:`ROUTES`).

    Parameters
    ----------
    name : str
    cruise : float, optional
        Another cruise speed (m/s): the profile's cruise speed, and its start and end speeds
        where they equal the cruise speed (a flying start), are replaced.
    """
    if not isinstance(name, str) or name not in ROUTES:
        raise PathError(f"unknown route {name!r}; the shipped routes are {', '.join(ROUTES)}.")
    entry = ROUTES[name]
    table = entry["table"]
    if cruise is not None:
        if isinstance(cruise, bool) or not isinstance(cruise, numbers.Real):
            raise PathError(f"route {name!r}: cruise = {cruise!r} is not a number; give a speed in m/s.")
        v = float(cruise)
        if not (math.isfinite(v) and v > 0):
            raise PathError(f"route {name!r}: cruise = {cruise!r} m/s must be a positive speed.")
        speed = dict(table.get("speed", {}))
        old = speed.get("cruise")
        for key in ("v_start", "v_end"):
            if key in speed and speed[key] == old:
                speed[key] = v
        speed["cruise"] = v
        table = {**table, "speed": speed}
    return _build(name, entry["description"], table)


def _crosses(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether any trajectory segment p[i] -> q[i] crosses the segment a -> b."""

    def cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    d = b - a
    r = q - p
    denom = cross(r, d)
    ok = denom != 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross(a - p, d) / denom  # along the trajectory segment
        u = cross(a - p, r) / denom  # along the gate
    hit = ok & (t >= 0) & (t <= 1) & (u > 0) & (u < 1)
    return bool(np.any(hit))


def gates_passed(
    route: Route, x_contact: Sequence[float] | np.ndarray, y_contact: Sequence[float] | np.ndarray
) -> list[bool]:
    """Which gates of ``route`` the contact-point trajectory passes between the cones.

    A gate counts as passed when the polyline through the samples
    ``(x_contact[i], y_contact[i])`` crosses the open segment between its two cones
    (touching a cone does not count).

    Parameters
    ----------
    route : Route
    x_contact, y_contact : array_like, shape (N,)
        Contact-point trajectory in ``F0`` (m), N >= 2.

    Returns
    -------
    list of bool
        One per gate, in :attr:`Route.gates` order.
    """
    X = np.asarray(x_contact, dtype=float).ravel()
    Y = np.asarray(y_contact, dtype=float).ravel()
    if X.shape != Y.shape or len(X) < 2:
        raise PathError(
            f"gates_passed got x of shape {X.shape} and y of shape {Y.shape}; give two arrays of the same length >= 2."
        )
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise PathError("gates_passed got a non-finite trajectory sample; give finite coordinates (m).")
    P = np.stack([X, Y], axis=-1)
    return [_crosses(P[:-1], P[1:], np.array(g.left), np.array(g.right)) for g in route.gates]


def route_decorations(path: Path, route: Route | None = None, spacing: float = 0.05) -> list[Any]:
    """Viewer decorations of a reference: the path as a polyline, a route's cones as markers.

    Returns :class:`appell.models.geometry.Decoration` objects in ``F0`` (on the ground,
    ``z = 0``) for :func:`appell.viz.animation.write_html` (``decorations=``).

    Parameters
    ----------
    path : Path
        The reference path.
    route : Route, optional
        A route whose gates' cones are drawn as markers.
    spacing : float, optional
        Sampling step of the polyline along the path (m).
    """
    from appell.models.geometry import Decoration

    _, x, y = path.sample(spacing)
    out = [Decoration("reference path", "polyline", np.stack([x, y, np.zeros_like(x)], axis=-1), color="#2a7ab0")]
    if route is not None and route.gates:
        c = route.cones
        out.append(Decoration("cones", "markers", np.column_stack([c, np.zeros(len(c))]), color="#ff7f0e", size=0.03))
    return out
