"""Planar reference paths parametrised by arc length, Frenet errors and speed profiles.

A :class:`Path` is a chain of segments (:class:`Line`, :class:`Arc`, :class:`Clothoid`,
:class:`Waypoints`), each described in its own frame (start at the origin, heading 0)
and placed at the end pose of the previous one, so position and heading are continuous
at every join by construction. Curvature is continuous where the segments are chosen to
match (a clothoid between a line and an arc); a line directly followed by an arc jumps.

Conventions (SI units, angles in radians): the path lies in the ground plane of ``F0``
(``x0, y0``; seed paper, eq. 1); heading is measured from ``x0`` counter-clockwise, like
the yaw ``psi``; curvature ``kappa = d heading / ds`` is positive for a left turn; the
lateral offset ``e_y`` is positive to the left of the path and the heading error is
``e_psi = heading - path heading`` wrapped to ``(-pi, pi]``.

The Frenet errors are those of whatever point is handed to :func:`frenet`; for the
unicycle the issue asks for the wheel's contact point (the point that rolls on the
path), obtained from a state by :func:`appell.maneuver.trim.contact_point`.

The segments themselves live in :mod:`appell.motion.segments` (re-exported here).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from appell.motion.segments import (
    Arc,
    Clothoid,
    Line,
    PathError,
    Segment,
    Waypoints,
    _finite,
    _flag,
    _positive,
    wrap_angle,
)

__all__ = [
    "MAX_PROFILE_DURATION",
    "MAX_PROFILE_POINTS",
    "Arc",
    "Clothoid",
    "Line",
    "Path",
    "PathError",
    "Segment",
    "SpeedProfile",
    "Waypoints",
    "frenet",
    "path_from_dict",
    "speed_profile_from_dict",
    "wrap_angle",
]


# ----------------------------------------------------------------------------- the path
class Path:
    """A chain of segments parametrised by arc length ``s`` from ``0`` to :attr:`length`.

    Parameters
    ----------
    segments : sequence of Segment
    start : (float, float)
        Start point in ``F0`` (m).
    heading : float
        Start heading (rad from ``x0``).

    Notes
    -----
    Heading is continuous along the path (no wrapping): after a full circle it is
    ``2 pi`` more. Evaluations outside ``[0, length]`` are clamped to the ends.
    """

    def __init__(self, segments: Sequence[Segment], start: Sequence[float] = (0.0, 0.0), heading: float = 0.0) -> None:
        segs = list(segments)
        if not segs:
            raise PathError("a path needs at least one segment; give e.g. [Line(10.0)].")
        for i, seg in enumerate(segs):
            if not isinstance(seg, Segment):
                raise PathError(f"segment {i} is {seg!r}, not a Line, Arc, Clothoid or Waypoints.")
        self.segments = segs
        x0 = _finite("path start x", start[0], " (m)")
        y0 = _finite("path start y", start[1], " (m)")
        h0 = _finite("path heading", heading, " (rad)")
        poses = [(x0, y0, h0)]
        for seg in segs:
            X, Y, H = poses[-1]
            ex, ey, eh = seg.end()
            c, s = math.cos(H), math.sin(H)
            poses.append((X + c * ex - s * ey, Y + s * ex + c * ey, H + eh))
        self.poses = poses
        self.boundaries = np.concatenate([[0.0], np.cumsum([seg.length for seg in segs])])
        self.length = float(self.boundaries[-1])
        self._cache: tuple[float, np.ndarray, np.ndarray] | None = None

    @classmethod
    def from_waypoints(cls, points: Any, **options: Any) -> Path:
        """A path of one :class:`Waypoints` segment, placed at its own first point.

        Parameters
        ----------
        points : array_like
            The waypoints ``[[x, y], ...]`` in ``F0`` (m).
        **options
            The other arguments of :class:`~appell.motion.segments.Waypoints` (``closed``,
            ``heading_start``, ``heading_end``, ...).
        """
        wp = Waypoints(points, **options)
        x, y, h = wp.start_pose
        return cls([wp], (x, y), h)

    def __repr__(self) -> str:
        kinds = ", ".join(seg.kind for seg in self.segments)
        return f"Path([{kinds}], length={self.length:.3f} m)"

    def evaluate(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(x, y, heading, curvature)`` at arc lengths ``s`` (m), vectorized."""
        s = np.asarray(s, dtype=float)
        flat = np.clip(s.ravel(), 0.0, self.length)
        idx = np.clip(np.searchsorted(self.boundaries, flat, side="right") - 1, 0, len(self.segments) - 1)
        out = np.zeros((4, flat.size))
        for i in np.unique(idx):
            sel = idx == i
            X, Y, H = self.poses[i]
            lx, ly, lh, lk = self.segments[i].local(flat[sel] - self.boundaries[i])
            c, sn = math.cos(H), math.sin(H)
            out[0, sel] = X + c * lx - sn * ly
            out[1, sel] = Y + sn * lx + c * ly
            out[2, sel] = H + lh
            out[3, sel] = lk
        x, y, h, k = (a.reshape(s.shape) for a in out)
        if s.ndim == 0:
            return float(x), float(y), float(h), float(k)  # type: ignore[return-value]
        return x, y, h, k

    def position(self, s: Any) -> tuple[Any, Any]:
        """``(x, y)`` at arc length(s) ``s`` (m)."""
        x, y, _, _ = self.evaluate(s)
        return x, y

    def heading(self, s: Any) -> Any:
        """Heading (rad from ``x0``) at ``s``."""
        return self.evaluate(s)[2]

    def curvature(self, s: Any) -> Any:
        """Curvature ``kappa(s)`` (1/m), positive to the left."""
        return self.evaluate(s)[3]

    def pose(self, s: Any) -> tuple[Any, Any, Any]:
        """``(x, y, heading)`` at ``s``."""
        x, y, h, _ = self.evaluate(s)
        return x, y, h

    def sample(self, spacing: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(s, x, y)`` at about ``spacing`` (m), including every join and both ends."""
        spacing = _positive("sample spacing", spacing)
        parts = [
            np.linspace(a, b, max(2, int(math.ceil((b - a) / spacing)) + 1))[:-1]
            for a, b in zip(self.boundaries[:-1], self.boundaries[1:])
        ]
        s = np.concatenate([*parts, [self.length]])
        x, y = self.position(s)
        return s, x, y

    @property
    def is_closed(self) -> bool:
        """End pose equals start pose (position to 1e-9 m, heading modulo 2 pi to 1e-9 rad)."""
        x0, y0, h0 = self.poses[0]
        x1, y1, h1 = self.poses[-1]
        return math.hypot(x1 - x0, y1 - y0) < 1e-9 and abs(wrap_angle(h1 - h0)) < 1e-9

    def _polyline(self) -> tuple[np.ndarray, np.ndarray]:
        if self._cache is None:
            kmax = max(1e-9, float(np.max(np.abs(self.curvature(np.linspace(0, self.length, 2001))))))
            spacing = max(min(self.length / 200.0, 0.05 / math.sqrt(kmax)), self.length / 20000.0)
            s, x, y = self.sample(spacing)
            self._cache = (spacing, s, np.stack([x, y], axis=-1))
        return self._cache[1], self._cache[2]


def frenet(
    path: Path,
    x: Any,
    y: Any,
    heading: Any = None,
    *,
    s_guess: Any = None,
    window: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frenet coordinates of points with respect to a path: nearest-point projection.

    For every point the nearest point of the path is found on a dense polyline (chunked,
    vectorized over the points) and refined by Newton's method on
    ``(r(s) - p) . t(s) = 0`` (derivative ``1 - kappa e_y``).

    Parameters
    ----------
    path : Path
    x, y : array_like
        Coordinates of the points in ``F0`` (m); for the unicycle the issue's choice is
        the wheel's contact point (:func:`appell.maneuver.trim.contact_point`).
    heading : array_like, optional
        Headings of the vehicle (rad); ``e_psi`` is ``nan`` without them.
    s_guess : array_like, optional
        Expected arc lengths (e.g. the previous sample's); with ``window`` the search is
        limited to ``|s - s_guess| <= window``, which disambiguates a path that crosses
        itself (the figure-eight).
    window : float, optional
        Half-width of that search window (m).

    Returns
    -------
    s : ndarray
        Arc length of the nearest point (m), in ``[0, length]``.
    e_y : ndarray
        Lateral offset (m), positive to the left of the path.
    e_psi : ndarray
        ``heading - path heading`` wrapped to ``(-pi, pi]`` (rad).
    """
    X = np.asarray(x, dtype=float)
    Y = np.asarray(y, dtype=float)
    shape = np.broadcast(X, Y).shape
    P = np.stack([np.broadcast_to(X, shape).ravel(), np.broadcast_to(Y, shape).ravel()], axis=-1)
    if not np.all(np.isfinite(P)):
        raise PathError("frenet got a non-finite point; give finite coordinates (m).")
    s_poly, poly = path._polyline()
    a, b = poly[:-1], poly[1:]
    d = b - a
    dd = np.maximum(np.sum(d * d, axis=-1), 1e-300)
    n = len(P)
    s0 = np.empty(n)
    if s_guess is not None:
        guess = np.broadcast_to(np.asarray(s_guess, dtype=float), shape).ravel()
        w = math.inf if window is None else _positive("frenet window", window)
    chunk = max(1, int(1_000_000 // max(1, len(a))))
    for i in range(0, n, chunk):
        p = P[i : i + chunk]
        t = np.clip(np.einsum("pmk,mk->pm", p[:, None, :] - a[None], d) / dd, 0.0, 1.0)
        q = a[None] + t[..., None] * d[None]
        dist = np.sum((p[:, None, :] - q) ** 2, axis=-1)
        sq = s_poly[:-1][None] + t * (s_poly[1:] - s_poly[:-1])[None]
        if s_guess is not None:
            dist = np.where(np.abs(sq - guess[i : i + chunk, None]) <= w, dist, np.inf)
            none = ~np.isfinite(np.min(dist, axis=1))
            if np.any(none):  # no candidate in the window: fall back to the whole path
                dist[none] = np.sum((p[none, None, :] - q[none]) ** 2, axis=-1)
        j = np.argmin(dist, axis=1)
        s0[i : i + chunk] = sq[np.arange(len(p)), j]
    s = s0
    lo, hi = np.maximum(s0 - 2 * path._cache[0], 0.0), np.minimum(s0 + 2 * path._cache[0], path.length)  # type: ignore[index]
    for _ in range(8):
        px, py, h, k = path.evaluate(s)
        tx, ty = np.cos(h), np.sin(h)
        rx, ry = P[:, 0] - px, P[:, 1] - py
        along = rx * tx + ry * ty
        ey = -rx * ty + ry * tx
        denom = 1.0 - k * ey
        step = along / np.where(np.abs(denom) > 0.1, denom, 0.1)
        s = np.clip(s + step, lo, hi)
        if np.max(np.abs(step), initial=0.0) < 1e-13 * max(1.0, path.length):
            break
    px, py, h, _ = path.evaluate(s)
    e_y = -(P[:, 0] - px) * np.sin(h) + (P[:, 1] - py) * np.cos(h)
    if heading is None:
        e_psi = np.full(n, np.nan)
    else:
        e_psi = wrap_angle(np.broadcast_to(np.asarray(heading, dtype=float), shape).ravel() - h)
    return s.reshape(shape), e_y.reshape(shape), np.asarray(e_psi).reshape(shape)


# ----------------------------------------------------------------------------- speed profile
#: Most grid points of a :class:`SpeedProfile` (its two passes run point by point, about
#: 5 microseconds a point: 2e6 points take about 10 s); the default spacing (0.01 m) allows a 20 km path.
MAX_PROFILE_POINTS = 2_000_000
#: Longest :class:`SpeedProfile` (s): the path follower tabulates the reference every 0.02 s
#: (1e7 samples, 80 MB an array).
MAX_PROFILE_DURATION = 2.0e5


def _check_table(key: str, what: str, count: float, limit: float, unit: str, fix: str) -> None:
    """:func:`appell._validate.check_budget` (8 bytes a point) as a :class:`PathError` led by ``key``."""
    from appell._validate import check_budget
    from appell.errors import InvalidInputError

    try:
        check_budget(what, count, limit, unit, fix, need=8.0 * count)
    except InvalidInputError as exc:
        raise PathError(f"{key}: {str(exc).rstrip('.')}.") from None


class SpeedProfile:
    """A speed schedule along the path: accelerate, cruise, brake, stop.

    The speed is the largest one that respects the cruise speed, the optional lateral
    acceleration limit ``v^2 |kappa(s)| <= lateral_accel``, the stops (``v = 0``) and the
    acceleration and deceleration limits; it is computed on a grid by a forward pass
    (``v_{i+1}^2 <= v_i^2 + 2 a ds``) and a backward pass (``v_i^2 <= v_{i+1}^2 + 2 d ds``),
    and ``v^2`` is linear in ``s`` between grid points, i.e. the acceleration is piecewise
    constant and the times follow exactly.

    Parameters
    ----------
    length : float
        Path length (m).
    cruise : float
        Cruise speed (m/s), > 0.
    accel, decel : float
        Largest acceleration and deceleration (m/s^2), > 0.
    stops : sequence of float
        Arc lengths (m) where the vehicle stops (besides the ends).
    v_start, v_end : float
        Speeds at the ends (m/s); 0 by default (start and end at rest).
    dwell : float
        Time spent at each intermediate stop (s).
    path : Path, optional
        Needed for ``lateral_accel``.
    lateral_accel : float, optional
        Largest lateral acceleration ``v^2 kappa`` (m/s^2).
    spacing : float
        Grid spacing (m).

    Raises
    ------
    PathError
        A bad value, or a profile too large to build: more than :data:`MAX_PROFILE_POINTS`
        grid points or longer than :data:`MAX_PROFILE_DURATION` (refused before it is built,
        with the estimate).
    """

    def __init__(
        self,
        length: float,
        cruise: float,
        accel: float,
        decel: float,
        stops: Sequence[float] = (),
        *,
        v_start: float = 0.0,
        v_end: float = 0.0,
        dwell: float = 0.0,
        path: Path | None = None,
        lateral_accel: float | None = None,
        spacing: float = 0.01,
    ) -> None:
        self.length = _positive("speed profile length", length)
        self.cruise = _positive("speed cruise", cruise, "m/s")
        self.accel = _positive("speed accel", accel, "m/s^2")
        self.decel = _positive("speed decel", decel, "m/s^2")
        self.v_start = _finite("speed v_start", v_start, " (m/s)")
        self.v_end = _finite("speed v_end", v_end, " (m/s)")
        for name, v in (("v_start", self.v_start), ("v_end", self.v_end)):
            if not 0.0 <= v <= self.cruise:
                raise PathError(f"speed {name} = {v} m/s must lie in [0, cruise = {self.cruise}]; lower it.")
        self.dwell = _finite("speed dwell", dwell, " (s)")
        if self.dwell < 0:
            raise PathError(f"speed dwell = {dwell} s is negative; give a dwell time >= 0 s.")
        if isinstance(stops, (str, bytes, Mapping)) or not isinstance(stops, (Sequence, np.ndarray)):
            raise PathError(f"speed stops = {stops!r} is not a list; give arc lengths in metres, e.g. stops = [5.0].")
        stops_arr = np.array([_finite(f"speed stops[{i}]", s, " (m)") for i, s in enumerate(stops)], dtype=float)
        for i, s in enumerate(stops_arr):
            if not 0.0 < s < self.length:
                raise PathError(
                    f"speed stops[{i}] = {s} m is outside the path (0, {self.length:g}) m; give a stop on the path."
                )
        self.stops = np.sort(stops_arr)
        spacing = _positive("speed spacing", spacing)
        points = self.length / spacing + 1
        _check_table(
            f"speed spacing = {spacing:g} m on a path of {self.length:g} m",
            "the speed profile",
            points,
            MAX_PROFILE_POINTS,
            "grid points",
            "raise spacing or shorten the path",
        )
        n = max(2, int(math.ceil(self.length / spacing)) + 1)
        grid = np.unique(np.concatenate([np.linspace(0.0, self.length, n), self.stops]))
        vmax = np.full(grid.shape, self.cruise)
        if lateral_accel is not None:
            if path is None:
                raise PathError("speed lateral_accel needs the path; pass path= to SpeedProfile.")
            a_lat = _positive("speed lateral_accel", lateral_accel, "m/s^2")
            kappa = np.abs(path.curvature(grid))
            vmax = np.minimum(vmax, np.sqrt(a_lat / np.maximum(kappa, 1e-300)))
        vmax[0], vmax[-1] = min(vmax[0], self.v_start), min(vmax[-1], self.v_end)
        self._stop_idx = np.searchsorted(grid, self.stops)
        vmax[self._stop_idx] = 0.0
        v2 = vmax**2
        ds = np.diff(grid)
        for i in range(len(grid) - 1):
            v2[i + 1] = min(v2[i + 1], v2[i] + 2 * self.accel * ds[i])
        for i in range(len(grid) - 2, -1, -1):
            v2[i] = min(v2[i], v2[i + 1] + 2 * self.decel * ds[i])
        self.s = grid
        self.v = np.sqrt(v2)
        vsum = self.v[:-1] + self.v[1:]
        if np.any(vsum <= 0):
            i = int(np.flatnonzero(vsum <= 0)[0])
            raise PathError(
                f"the speed profile stays at rest between s = {grid[i]:g} m and {grid[i + 1]:g} m "
                "(stops too close together for the grid, or v_start = 0 with no room to accelerate); "
                "move the stops apart or refine spacing."
            )
        dt = 2 * ds / vsum  # constant acceleration on each interval
        t = np.concatenate([[0.0], np.cumsum(dt)])
        dwell_before = np.zeros(len(grid))
        dwell_before[self._stop_idx] = self.dwell
        self._arrive = t + np.cumsum(dwell_before) - dwell_before
        self._depart = self._arrive + dwell_before
        self.duration = float(self._depart[-1])
        if not self.duration <= MAX_PROFILE_DURATION:
            raise PathError(
                f"speed accel = {self.accel:g} m/s^2, decel = {self.decel:g} m/s^2, cruise = {self.cruise:g} m/s "
                f"and dwell = {self.dwell:g} s on a path of {self.length:g} m: the profile lasts "
                f"{self.duration:.3g} s, more than {MAX_PROFILE_DURATION:g} s (the path follower tabulates the "
                "reference every 0.02 s); raise accel, decel or cruise, shorten the dwell or the path."
            )

    def speed(self, s: Any) -> Any:
        """Speed (m/s) at arc length(s) ``s``."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        out = np.sqrt(np.maximum(np.interp(s, self.s, self.v**2), 0.0))
        return float(out) if out.ndim == 0 else out

    def acceleration(self, s: Any) -> Any:
        """Tangential acceleration ``v dv/ds`` (m/s^2) at ``s`` (that of the interval holding ``s``)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        a = np.diff(self.v**2) / (2 * np.diff(self.s))
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(a) - 1)
        out = a[i]
        return float(out) if np.ndim(out) == 0 else out

    def time(self, s: Any) -> Any:
        """Time (s) at which ``s`` is first reached (dwell at earlier stops included)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self.s) - 2)
        ds = s - self.s[i]
        v0 = self.v[i]
        v = np.sqrt(np.maximum(v0**2 + (self.v[i + 1] ** 2 - v0**2) * ds / np.diff(self.s)[i], 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            dt = np.where(ds > 0, 2 * ds / (v0 + v), 0.0)
        out = np.where(ds > 0, self._depart[i] + dt, self._arrive[i])
        return float(out) if out.ndim == 0 else out

    def s_at(self, t: Any) -> Any:
        """Arc length (m) reached at time(s) ``t`` (s); at rest during the dwell at a stop."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        i = np.clip(np.searchsorted(self._depart, t, side="right") - 1, 0, len(self.s) - 2)
        tau = np.clip(t - self._depart[i], 0.0, self._arrive[i + 1] - self._depart[i])
        dsi = np.diff(self.s)[i]
        v0 = self.v[i]
        a = (self.v[i + 1] ** 2 - v0**2) / (2 * dsi)
        ds = v0 * tau + 0.5 * a * tau**2
        out = np.minimum(self.s[i] + np.minimum(ds, dsi), self.length)
        return float(out) if out.ndim == 0 else out


# ----------------------------------------------------------------------------- parsing
_SEGMENT_KEYS = {
    "line": {"type", "length"},
    "arc": {"type", "radius", "length", "angle", "angle_deg"},
    "clothoid": {"type", "length", "curvature_start", "curvature_end"},
    "waypoints": {"type", "points", "closed", "heading_start_deg", "heading_end_deg"},
}
_PATH_KEYS = {"start", "heading", "heading_deg", "segments", "waypoints", "closed", "speed"}
_SPEED_KEYS = {"cruise", "accel", "decel", "stops", "v_start", "v_end", "dwell", "lateral_accel", "spacing"}


def _unknown(keys: Any, valid: set[str], where: str) -> None:
    extra = sorted(set(keys) - valid)
    if extra:
        raise PathError(f"unknown key {where}.{extra[0]}; valid keys are {', '.join(sorted(valid))}.")


def _get(table: Mapping[str, Any], key: str, where: str) -> Any:
    if key not in table:
        raise PathError(f"{where}.{key} is missing; give it.")
    return table[key]


def _segment_from_dict(table: Any, where: str) -> Segment:
    if not isinstance(table, Mapping):
        raise PathError(f'{where} = {table!r} is not a table; give e.g. {{ type = "line", length = 10.0 }}.')
    kind = table.get("type")
    if kind not in _SEGMENT_KEYS:
        raise PathError(f"{where}.type = {kind!r} is not one of {', '.join(sorted(_SEGMENT_KEYS))}; give one of them.")
    _unknown(table, _SEGMENT_KEYS[kind], where)
    try:
        if kind == "line":
            return Line(_get(table, "length", where))
        if kind == "arc":
            r = _get(table, "radius", where)
            given = [k for k in ("length", "angle", "angle_deg") if k in table]
            if len(given) != 1:
                raise PathError(f"{where} needs exactly one of length, angle, angle_deg (got {given or 'none'}).")
            if given[0] == "length":
                return Arc(r, table["length"])
            angle = (
                table["angle"]
                if given[0] == "angle"
                else math.radians(_finite(f"{where}.angle_deg", table["angle_deg"]))
            )
            return Arc.from_angle(r, angle)
        if kind == "clothoid":
            return Clothoid(
                _get(table, "length", where), table.get("curvature_start", 0.0), _get(table, "curvature_end", where)
            )
        hs = table.get("heading_start_deg")
        he = table.get("heading_end_deg")
        return Waypoints(
            _get(table, "points", where),
            closed=_flag(f"{where}.closed", table.get("closed", False)),
            heading_start=None if hs is None else math.radians(_finite(f"{where}.heading_start_deg", hs)),
            heading_end=None if he is None else math.radians(_finite(f"{where}.heading_end_deg", he)),
        )
    except PathError as exc:
        msg = str(exc)
        if msg.startswith(where):
            raise
        raise PathError(f"{where}: {msg}") from None


def path_from_dict(table: Mapping[str, Any], where: str = "[path]") -> Path:
    """A :class:`Path` from a ``[path]`` table (e.g. parsed TOML).

    Either ``segments`` (a list of tables with ``type`` = ``line`` (``length``),
    ``arc`` (``radius`` signed, and one of ``length``, ``angle`` (rad), ``angle_deg``),
    ``clothoid`` (``length``, ``curvature_start`` = 0, ``curvature_end``) or
    ``waypoints`` (``points``, ``closed``, ``heading_start_deg``, ``heading_end_deg``))
    placed from ``start = [x, y]`` (m, default the origin) and ``heading_deg`` (or
    ``heading`` in rad, default 0), or ``waypoints = [[x, y], ...]`` (with ``closed``) for
    a spline through points. A ``speed`` sub-table is read by
    :func:`speed_profile_from_dict`, not here.

    Parameters
    ----------
    table : mapping
        The ``[path]`` table.
    where : str, optional
        Where the table was found, for the error messages (e.g. ``"[path]"``).

    Raises
    ------
    PathError
        (a :class:`~appell.errors.ScenarioError`) with one line naming the bad key.
    """
    if not isinstance(table, Mapping):
        raise PathError(f"{where} = {table!r} is not a table; give a [path] table with segments or waypoints.")
    _unknown(table, _PATH_KEYS, where)
    if ("segments" in table) == ("waypoints" in table):
        raise PathError(f"{where} needs exactly one of segments or waypoints; give one of them.")
    if "waypoints" in table:
        if "start" in table or "heading" in table or "heading_deg" in table:
            raise PathError(f"{where}.start/heading do not apply to waypoints (the path starts at the first point).")
        closed = _flag(f"{where}.closed", table.get("closed", False))
        try:
            return Path.from_waypoints(table["waypoints"], closed=closed)
        except PathError as exc:
            raise PathError(f"{where}.waypoints: {exc}") from None
    if "closed" in table:
        raise PathError(f"{where}.closed applies only to waypoints; remove it.")
    segs = table["segments"]
    if not isinstance(segs, Sequence) or isinstance(segs, str) or not segs:
        raise PathError(f"{where}.segments = {segs!r} is not a non-empty list of segment tables.")
    segments = [_segment_from_dict(seg, f"{where}.segments[{i}]") for i, seg in enumerate(segs)]
    start = table.get("start", (0.0, 0.0))
    if not isinstance(start, Sequence) or isinstance(start, str) or len(start) != 2:
        raise PathError(f"{where}.start = {start!r} is not a pair [x, y] in metres.")
    if "heading" in table and "heading_deg" in table:
        raise PathError(f"{where} has both heading and heading_deg; give one.")
    if "heading_deg" in table:
        heading = math.radians(_finite(f"{where}.heading_deg", table["heading_deg"], " (degrees)"))
    else:
        heading = _finite(f"{where}.heading", table.get("heading", 0.0), " (rad)")
    return Path(segments, (_finite(f"{where}.start[0]", start[0]), _finite(f"{where}.start[1]", start[1])), heading)


def speed_profile_from_dict(table: Mapping[str, Any], path: Path, where: str = "[path.speed]") -> SpeedProfile:
    """A :class:`SpeedProfile` along ``path`` from a ``[path.speed]`` table.

    Keys: ``cruise`` (m/s), ``accel``, ``decel`` (m/s^2), ``stops`` (arc lengths, m),
    ``v_start``, ``v_end`` (m/s, default 0), ``dwell`` (s), ``lateral_accel`` (m/s^2),
    ``spacing`` (m).

    Parameters
    ----------
    table : mapping
        The ``[path.speed]`` table.
    path : Path
        The path the profile runs along.
    where : str, optional
        Where the table was found, for the error messages.
    """
    if not isinstance(table, Mapping):
        raise PathError(f"{where} = {table!r} is not a table; give cruise, accel and decel.")
    _unknown(table, _SPEED_KEYS, where)
    for key in ("cruise", "accel", "decel"):
        if key not in table:
            raise PathError(f"{where}.{key} is missing; give it ({'m/s' if key == 'cruise' else 'm/s^2'}).")
    try:
        return SpeedProfile(
            path.length,
            table["cruise"],
            table["accel"],
            table["decel"],
            table.get("stops", ()),
            v_start=table.get("v_start", 0.0),
            v_end=table.get("v_end", 0.0),
            dwell=table.get("dwell", 0.0),
            path=path,
            lateral_accel=table.get("lateral_accel"),
            spacing=table.get("spacing", 0.01),
        )
    except PathError as exc:
        msg = str(exc)
        # "speed cruise = ..." -> "[path.speed].cruise = ..."
        raise PathError(
            msg.replace("speed ", f"{where}.", 1) if msg.startswith("speed ") else f"{where}: {msg}"
        ) from None
