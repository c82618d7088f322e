"""The pieces of a planar path, each in its own frame: lines, arcs, clothoids, waypoint splines.

:class:`Line`, :class:`Arc`, :class:`Clothoid` and :class:`Waypoints`:
a segment starts at the origin with heading 0 and is parametrised by its arc length
``s``; :meth:`Segment.local` gives position, heading and curvature along it and
:meth:`Segment.end` its end pose, from which :class:`appell.motion.paths.Path` places the
next segment. Conventions of :mod:`appell.motion.paths` (SI units, radians; heading from
``x0`` counter-clockwise, curvature positive for a left turn). :class:`PathError` is the
refusal of a bad path or speed-profile argument.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import fresnel

from appell.errors import ScenarioError

__all__ = ["Arc", "Clothoid", "Line", "PathError", "Segment", "Waypoints", "wrap_angle"]


class PathError(ScenarioError):
    """A ``[path]`` table or a path/speed-profile argument is invalid."""


def wrap_angle(a: Any) -> Any:
    """Angle(s) wrapped to ``(-pi, pi]``."""
    w = np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2 * np.pi)
    return float(w) if np.ndim(w) == 0 else w


def _is_number(value: Any) -> bool:
    """Whether ``value`` is a real number, strictly: ``true`` and ``"5"`` are not."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _positive(name: str, value: Any, unit: str = "m") -> float:
    if not _is_number(value):
        raise PathError(f"{name} = {value!r} is not a number; give a positive value in {unit}.")
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise PathError(f"{name} = {value!r} must be a finite positive number ({unit}); give a positive value.")
    return v


def _finite(name: str, value: Any, unit: str = "") -> float:
    if not _is_number(value):
        raise PathError(f"{name} = {value!r} is not a number; give a finite value{unit}.")
    v = float(value)
    if not math.isfinite(v):
        raise PathError(f"{name} = {value!r} is not finite; give a finite value{unit}.")
    return v


def _flag(name: str, value: Any) -> bool:
    """``value`` if it is a boolean, else an error naming ``name`` (``"false"`` is not false)."""
    if not isinstance(value, (bool, np.bool_)):
        raise PathError(f"{name} = {value!r} is not a boolean; write true or false (without quotes).")
    return bool(value)


# ----------------------------------------------------------------------------- segments
class Segment:
    """A piece of path in its own frame: starts at the origin with heading 0.

    Subclasses give :attr:`length` and :meth:`local` (position, heading and curvature
    at local arc lengths ``0 <= s <= length``).
    """

    kind: str = "segment"
    length: float

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
        """``(x, y, heading, curvature)`` at local arc lengths ``s`` (m)."""
        raise NotImplementedError

    def end(self) -> tuple[float, float, float]:
        """Local end pose ``(x, y, heading)``."""
        x, y, h, _ = self.local(np.array([self.length]))
        return float(x[0]), float(y[0]), float(h[0])


@dataclass(frozen=True)
class Line(Segment):
    """A straight segment of ``length`` (m); curvature 0."""

    length: float
    kind = "line"

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", _positive("line length", self.length))

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position ``(x, y)``, heading and curvature at arc length ``s`` in the segment's own frame."""
        s = np.asarray(s, dtype=float)
        z = np.zeros_like(s)
        return s.copy(), z, z.copy(), z.copy()


@dataclass(frozen=True)
class Arc(Segment):
    """A circular arc of signed ``radius`` (m, ``> 0`` turns left) and ``length`` (m).

    Use :meth:`from_angle` for an arc given by its swept angle.
    """

    radius: float
    length: float
    kind = "arc"

    def __post_init__(self) -> None:
        r = _finite("arc radius", self.radius, " in metres (positive to the left)")
        if r == 0.0:
            raise PathError("arc radius = 0 is not a circle; give a nonzero radius (m), positive for a left turn.")
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "length", _positive("arc length", self.length))

    @classmethod
    def from_angle(cls, radius: float, angle: float) -> Arc:
        """Arc of ``radius`` (m) sweeping ``angle`` (rad, > 0) in the direction of the radius' sign.

        Parameters
        ----------
        radius : float
            Signed radius (m): positive turns left, negative right.
        angle : float
            Angle swept (rad), positive.
        """
        a = _positive("arc angle", angle, "rad")
        return cls(radius, abs(_finite("arc radius", radius, " in metres (positive to the left)")) * a)

    @property
    def angle(self) -> float:
        """Signed heading change (rad)."""
        return self.length / self.radius

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position ``(x, y)``, heading and curvature at arc length ``s`` in the segment's own frame."""
        s = np.asarray(s, dtype=float)
        r = self.radius
        h = s / r
        return r * np.sin(h), r * (1.0 - np.cos(h)), h, np.full_like(s, 1.0 / r)


def _gauss_heading_integral(theta0: float, k0: float, c: float, s: np.ndarray, n: int = 48) -> np.ndarray:
    """``int_0^s exp(i (theta0 + k0 t + c t^2 / 2)) dt`` by composite Gauss–Legendre (fallback)."""
    nodes, weights = np.polynomial.legendre.leggauss(n)
    s = np.asarray(s, dtype=float)
    pieces = max(1, int(math.ceil(np.max(np.abs(s)) * (abs(k0) + abs(c) * np.max(np.abs(s))) / 2.0)) + 1)
    out = np.zeros(s.shape, dtype=complex)
    for j in range(pieces):
        a = s * j / pieces
        b = s * (j + 1) / pieces
        t = 0.5 * (b - a)[..., None] * nodes + 0.5 * (b + a)[..., None]
        out += 0.5 * (b - a) * np.sum(weights * np.exp(1j * (theta0 + k0 * t + 0.5 * c * t**2)), axis=-1)
    return out


def _clothoid_integral(k0: float, c: float, s: np.ndarray) -> np.ndarray:
    """``int_0^s exp(i (k0 t + c t^2 / 2)) dt`` for ``c != 0`` by Fresnel integrals.

    Completing the square, ``k0 t + c t^2/2 = phi0 + (pi/2) tau^2`` with
    ``tau = (t + k0/c) sqrt(c/pi)``; for ``c < 0`` the mirror image is taken.
    """
    if c < 0:
        return np.conj(_clothoid_integral(-k0, -c, s))
    scale = math.sqrt(math.pi / c)
    t0 = k0 / c / scale
    if abs(t0) > 30.0:  # large offsets cancel in C(t1) - C(t0): integrate directly
        return _gauss_heading_integral(0.0, k0, c, s)
    phi0 = -(k0**2) / (2 * c)
    S1, C1 = fresnel(t0 + np.asarray(s, dtype=float) / scale)
    S0, C0 = fresnel(t0)
    return scale * np.exp(1j * phi0) * ((C1 - C0) + 1j * (S1 - S0))


@dataclass(frozen=True)
class Clothoid(Segment):
    """An Euler spiral: curvature linear in arc length from ``curvature_start`` to ``curvature_end``.

    ``kappa(s) = k0 + (k1 - k0) s / L``, heading ``k0 s + (k1 - k0) s^2 / (2 L)``; the
    position is evaluated with the Fresnel integrals (``scipy.special.fresnel``), e.g. a
    clothoid from ``k0 = 0`` with sharpness ``c`` ends at ``sqrt(pi/c) (C(t), S(t))``,
    ``t = L sqrt(c/pi)``.

    Parameters
    ----------
    length : float
        m, > 0.
    curvature_start, curvature_end : float
        1/m, positive to the left.
    """

    length: float
    curvature_start: float = 0.0
    curvature_end: float = 0.0
    kind = "clothoid"

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", _positive("clothoid length", self.length))
        object.__setattr__(self, "curvature_start", _finite("clothoid curvature_start", self.curvature_start, " (1/m)"))
        object.__setattr__(self, "curvature_end", _finite("clothoid curvature_end", self.curvature_end, " (1/m)"))

    @property
    def sharpness(self) -> float:
        """``d kappa / ds`` (1/m^2)."""
        return (self.curvature_end - self.curvature_start) / self.length

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position ``(x, y)``, heading and curvature at arc length ``s`` in the segment's own frame."""
        s = np.asarray(s, dtype=float)
        k0, c = self.curvature_start, self.sharpness
        h = k0 * s + 0.5 * c * s**2
        if c == 0.0:
            if k0 == 0.0:
                z = np.zeros_like(s)
                return s.copy(), z, z.copy(), z.copy()
            return np.sin(h) / k0, (1.0 - np.cos(h)) / k0, h, np.full_like(s, k0)
        w = _clothoid_integral(k0, c, s)
        return w.real, w.imag, h, k0 + c * s


class Waypoints(Segment):
    """A smooth curve through points: a cubic spline with chord-length parameter.

    The ``x`` and ``y`` coordinates are interpolated by cubic splines
    (``scipy.interpolate.CubicSpline``) in the cumulative chord length ``u``: natural end
    conditions by default, clamped to given end headings, or periodic for a closed
    curve. The curve is C² in ``u`` with a nonzero tangent, so position, heading and
    curvature are continuous (G²) and it passes through every point. Arc length is
    computed by Gauss–Legendre quadrature and inverted by Newton's method.

    Parameters
    ----------
    points : array_like, shape (K, 2)
        At least 2 distinct consecutive points (m), in ``F0``.
    closed : bool
        Periodic spline through the points and back to the first.
    heading_start, heading_end : float, optional
        Clamped end headings (rad); natural ends when omitted.

    Attributes
    ----------
    points : ndarray (K, 2)
    knot_s : ndarray (K,)
        Arc length at each given point (the last one is :attr:`length`).
    """

    kind = "waypoints"
    _SUB = 32  # sub-intervals per knot interval in the arc-length table

    def __init__(
        self,
        points: Any,
        *,
        closed: bool = False,
        heading_start: float | None = None,
        heading_end: float | None = None,
    ) -> None:
        from scipy.interpolate import CubicSpline

        closed = _flag("waypoints closed", closed)
        rows = points if isinstance(points, (list, tuple)) else []
        for i, row in enumerate(rows):
            cells = row.tolist() if isinstance(row, np.ndarray) else row if isinstance(row, (list, tuple)) else [row]
            for c in cells if isinstance(cells, list | tuple) else [cells]:
                if not _is_number(c):
                    raise PathError(f"waypoints[{i}] = {row!r} is not a pair of numbers; give [x, y] in metres.")
        if isinstance(points, np.ndarray) and points.dtype.kind not in "iuf":
            raise PathError(f"waypoints have dtype {points.dtype}; give [x, y] pairs of numbers in metres.")
        try:
            P = np.asarray(points, dtype=float)
        except (TypeError, ValueError):
            raise PathError(f"waypoints = {points!r} are not numbers; give a list of [x, y] pairs in metres.") from None
        if P.ndim != 2 or P.shape[1] != 2 or len(P) < 2:
            raise PathError(
                f"waypoints have shape {P.shape}; give at least two [x, y] pairs (m), e.g. [[0, 0], [10, 0]]."
            )
        if not np.all(np.isfinite(P)):
            raise PathError("waypoints contain a non-finite coordinate; give finite [x, y] pairs (m).")
        if closed and np.hypot(*(P[-1] - P[0])) > 0:
            P = np.vstack([P, P[:1]])
        chords = np.hypot(*np.diff(P, axis=0).T)
        if np.any(chords <= 0):
            i = int(np.flatnonzero(chords <= 0)[0])
            raise PathError(f"waypoints {i} and {i + 1} coincide at {P[i].tolist()}; give distinct consecutive points.")
        u = np.concatenate([[0.0], np.cumsum(chords)])
        if closed:
            bcx: Any = "periodic"
            bcy: Any = "periodic"
        else:
            # clamped ends take the unit tangent (the parameter is about arc length)
            ends = []
            for name, h in (("heading_start", heading_start), ("heading_end", heading_end)):
                if h is None:
                    ends.append(((2, 0.0), (2, 0.0)))  # natural: zero second derivative
                else:
                    hv = _finite(f"waypoints {name}", h, " (rad)")
                    ends.append(((1, math.cos(hv)), (1, math.sin(hv))))
            bcx = (ends[0][0], ends[1][0])
            bcy = (ends[0][1], ends[1][1])
        self._sx = CubicSpline(u, P[:, 0], bc_type=bcx)
        self._sy = CubicSpline(u, P[:, 1], bc_type=bcy)
        self.points = P
        self.closed = closed
        self._u = u
        # arc-length table on a fine grid of u
        grid = np.concatenate([np.linspace(u[i], u[i + 1], self._SUB, endpoint=False) for i in range(len(u) - 1)])
        self._ugrid = np.concatenate([grid, [u[-1]]])
        self._sgrid = np.concatenate([[0.0], np.cumsum(self._speed_integral(self._ugrid[:-1], self._ugrid[1:]))])
        self.length = float(self._sgrid[-1])
        dxg, dyg = self._deriv(self._ugrid, 1)
        self._hgrid = np.unwrap(np.arctan2(dyg, dxg))  # continuous heading at the table nodes
        self.knot_s = self._sgrid[:: self._SUB].copy()
        d = self._deriv(np.array([0.0]), 1)
        self._h0 = math.atan2(d[1][0], d[0][0])
        self._p0 = P[0].copy()

    def __repr__(self) -> str:
        return f"Waypoints({len(self.points)} points, length={self.length:.3f} m, closed={self.closed})"

    @property
    def start_pose(self) -> tuple[float, float, float]:
        """``(x, y, heading)`` of the first point in ``F0``."""
        return float(self._p0[0]), float(self._p0[1]), float(self._h0)

    def _deriv(self, u: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
        return self._sx(u, n), self._sy(u, n)

    def _speed(self, u: np.ndarray) -> np.ndarray:
        dx, dy = self._deriv(u, 1)
        return np.hypot(dx, dy)

    def _speed_integral(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        nodes, weights = np.polynomial.legendre.leggauss(10)
        a, b = np.asarray(a, float), np.asarray(b, float)
        t = 0.5 * (b - a)[..., None] * nodes + 0.5 * (b + a)[..., None]
        return 0.5 * (b - a) * np.sum(weights * self._speed(t), axis=-1)

    def parameter(self, s: Any) -> np.ndarray:
        """Spline parameter ``u`` at arc lengths ``s`` (Newton on the quadrature)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        k = np.clip(np.searchsorted(self._sgrid, s, side="right") - 1, 0, len(self._sgrid) - 2)
        ua, sa = self._ugrid[k], self._sgrid[k]
        ub = self._ugrid[k + 1]
        u = ua + (s - sa) / np.maximum(self._sgrid[k + 1] - sa, 1e-300) * (ub - ua)
        for _ in range(8):
            err = sa + self._speed_integral(ua, u) - s
            u = np.clip(u - err / self._speed(u), ua, ub)
            if np.max(np.abs(err), initial=0.0) < 1e-13 * max(1.0, self.length):
                break
        return u

    def global_(self, s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(x, y, heading, curvature)`` in ``F0`` at arc lengths ``s``."""
        u = self.parameter(s)
        dx, dy = self._deriv(u, 1)
        ddx, ddy = self._deriv(u, 2)
        k = np.clip(np.searchsorted(self._ugrid, u, side="right") - 1, 0, len(self._ugrid) - 1)
        h = self._hgrid[k] + wrap_angle(np.arctan2(dy, dx) - self._hgrid[k])
        kappa = (dx * ddy - dy * ddx) / np.hypot(dx, dy) ** 3
        return self._sx(u), self._sy(u), h, kappa

    def local(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Position ``(x, y)``, heading and curvature at arc length ``s`` in the segment's own frame."""
        s = np.asarray(s, dtype=float)
        x, y, h, k = self.global_(s)
        c, sn = math.cos(self._h0), math.sin(self._h0)
        X, Y = x - self._p0[0], y - self._p0[1]
        return c * X + sn * Y, -sn * X + c * Y, h - self._hgrid[0], k
