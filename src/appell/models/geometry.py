"""What a model looks like: primitives in body frames, placed from the state.

A model declares its viewer geometry by returning a :class:`Scene` from
:meth:`appell.models.base.Model.geometry`. The scene lists rigid :class:`Body` objects,
each a group of primitives (:class:`Cylinder`, :class:`Box`, :class:`Sphere`,
:class:`Rod`, :class:`Torus`) given in the body's own axes, and a pose function that
turns the state history into positions and rotation matrices of every body in the ground
frame F0 (z up), vectorized over time. :class:`TracedPoint` objects name points whose
path is drawn on the ground (e.g. the wheel-ground contact point P of eq. 8 of the seed
paper). The viewer (:mod:`appell.viz`) draws whatever the scene declares; nothing here
imports it.

Conventions follow the seed paper, sections 2.2-2.3: a *rotation matrix* ``C`` has the
body's unit vectors, in F0 components, as its columns (``C_{0j} = T_{0,j}^T`` of eq. 3),
so a body-fixed point ``p`` is at ``position + C @ p`` in F0. Pure numpy; lengths in
metres, angles in radians.

Examples
--------
A box that slides along x0 (the state is its position ``x``):

>>> import numpy as np
>>> box = Body("cart", (Box("hull", size=(0.4, 0.2, 0.1), color="#1f77b4"),))
>>> def pose(s, p):
...     n = len(s["x"])
...     pos = np.column_stack([s["x"], np.zeros(n), np.full(n, 0.05)])
...     return {"cart": (pos, np.broadcast_to(np.eye(3), (n, 3, 3)))}
>>> scene = Scene((box,), ("x",), pose)
>>> pos, rot = scene.poses(np.array([[0.0], [1.0]]), {})["cart"]
>>> pos.tolist()
[[0.0, 0.0, 0.05], [1.0, 0.0, 0.05]]
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.rotations import (
    FloatArray,
    frame_rotations,
    rotation_to_quaternion,
    rotation_x,
    rotation_y,
    rotation_z,
    sign_continuous,
)

__all__ = [
    "Body",
    "Box",
    "Cylinder",
    "Decoration",
    "Pose",
    "PoseFunction",
    "Primitive",
    "Rod",
    "Scene",
    "Sphere",
    "Torus",
    "TracedPoint",
    "frame_rotations",
    "rotation_to_quaternion",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "sign_continuous",
]

#: Position (N, 3) and rotation matrices (N, 3, 3) of one body at N times.
Pose = tuple[FloatArray, FloatArray]
#: ``pose(states, params) -> {body name: (position, rotation)}``; ``states`` maps each
#: state name to its (N,) column.
PoseFunction = Callable[[Mapping[str, FloatArray], Mapping[str, float]], Mapping[str, Pose]]
#: ``point(states, params) -> (N, 3)`` positions in F0.
PointFunction = Callable[[Mapping[str, FloatArray], Mapping[str, float]], ArrayLike]

_COLOR = re.compile(r"^#[0-9a-fA-F]{6}$")
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


# ---------------------------------------------------------------- validation helpers
def _name(value: Any, what: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InvalidInputError(f"{what} name {value!r} must be a non-empty string (e.g. 'wheel').")
    return value


def _color(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _COLOR.match(value):
        raise InvalidInputError(f"{where}: color={value!r} is not a '#rrggbb' hex colour; write e.g. '#1f77b4'.")
    return value.lower()


def _positive(value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{what}={value!r} is not a number (a length in m).") from None
    if not math.isfinite(v) or v <= 0:
        raise InvalidParameterError(f"{what}={v} must be a positive finite length (m).")
    return v


def _vector(value: Any, what: str) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{what}={value!r} is not a 3-vector of numbers (m).") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{what}={value!r} must be three finite numbers (x, y, z) in the body's axes.")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _axis(value: Any, where: str) -> tuple[float, float, float]:
    if isinstance(value, str):
        if value not in _AXES:
            raise InvalidInputError(f"{where}: axis={value!r} must be 'x', 'y', 'z' or a non-zero 3-vector.")
        return _AXES[value]
    v = np.asarray(_vector(value, f"{where}: axis"))
    n = float(np.linalg.norm(v))
    if n == 0.0:
        raise InvalidInputError(f"{where}: axis={value!r} is the zero vector; give a direction such as 'y'.")
    return (float(v[0] / n), float(v[1] / n), float(v[2] / n))


def _opacity(value: Any, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{where}: opacity={value!r} is not a number in (0, 1].") from None
    if not 0.0 < v <= 1.0:
        raise InvalidInputError(f"{where}: opacity={v} must lie in (0, 1] (1 is opaque).")
    return v


def _circle(radius: float, axis: ArrayLike, centre: ArrayLike, n: int) -> FloatArray:
    """Closed polygon (n + 1, 3) of a circle of ``radius`` about unit ``axis`` at ``centre``."""
    a = np.asarray(axis, dtype=float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    ang = np.linspace(0.0, 2 * np.pi, n + 1)
    return np.asarray(centre) + radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)


# ---------------------------------------------------------------- primitives
@dataclass(frozen=True)
class Primitive:
    """Base of the shapes a body is drawn with (use a subclass).

    Attributes
    ----------
    name : str
        Label of the part (unique within its body).
    color : str
        ``'#rrggbb'``.
    opacity : float
        In (0, 1]; below 1 the part is drawn translucent.
    """

    name: str
    color: str = field(default="#888888", kw_only=True)
    opacity: float = field(default=1.0, kw_only=True)

    #: The type tag written for the viewer.
    kind = "primitive"

    def __post_init__(self) -> None:
        where = f"{type(self).__name__} {self.name!r}"
        _name(self.name, type(self).__name__)
        object.__setattr__(self, "color", _color(self.color, where))
        object.__setattr__(self, "opacity", _opacity(self.opacity, where))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (``kind`` plus the fields) for the viewer."""
        out: dict[str, Any] = {"kind": self.kind}
        for key, value in self.__dict__.items():
            out[key] = list(value) if isinstance(value, tuple) else value
        return out

    def outline(self, n: int = 24) -> list[FloatArray]:  # pragma: no cover - abstract
        """Polylines (each (M, 3), body axes) that sketch the shape for a wireframe video."""
        raise NotImplementedError

    def extent(self) -> float:  # pragma: no cover - abstract
        """Largest distance of the shape from the body origin (m), for framing the view."""
        raise NotImplementedError


@dataclass(frozen=True, kw_only=True)
class Cylinder(Primitive):
    """A solid cylinder (a disc when ``length`` is small) about ``axis`` through ``center``.

    Parameters
    ----------
    name : str
    radius, length : float
        Radius and length along the axis (m).
    axis : {"x", "y", "z"} or 3-vector
        Symmetry axis in the body's axes.
    center : 3-vector
        Centre in the body's axes (m).
    color : str
    opacity : float
    """

    radius: float = 0.1
    length: float = 0.01
    axis: Any = "z"
    center: Any = (0.0, 0.0, 0.0)

    kind = "cylinder"

    def __post_init__(self) -> None:
        super().__post_init__()
        where = f"Cylinder {self.name!r}"
        object.__setattr__(self, "radius", _positive(self.radius, f"{where}: radius"))
        object.__setattr__(self, "length", _positive(self.length, f"{where}: length"))
        object.__setattr__(self, "axis", _axis(self.axis, where))
        object.__setattr__(self, "center", _vector(self.center, f"{where}: center"))

    def outline(self, n: int = 24) -> list[FloatArray]:
        """Both end circles and four generators."""
        a, c = np.asarray(self.axis), np.asarray(self.center)
        half = 0.5 * self.length * a
        ends = [_circle(self.radius, a, c + s * half, n) for s in (-1.0, 1.0)]
        k = np.linspace(0, n, 5, dtype=int)[:-1]
        gens = [np.stack([ends[0][i], ends[1][i]]) for i in k]
        return ends + gens

    def extent(self) -> float:
        """Centre distance plus the half-diagonal."""
        return float(np.linalg.norm(self.center) + math.hypot(self.radius, 0.5 * self.length))


@dataclass(frozen=True, kw_only=True)
class Torus(Primitive):
    """A ring (a tyre, a flywheel rim) of centre-line ``radius`` and ``tube`` radius.

    Parameters
    ----------
    name : str
    radius : float
        Radius of the tube's centre line (m).
    tube : float
        Radius of the tube (m), less than ``radius``.
    axis : {"x", "y", "z"} or 3-vector
        Axis of the ring (its normal) in the body's axes.
    center : 3-vector
    color : str
    opacity : float
    """

    radius: float = 0.1
    tube: float = 0.01
    axis: Any = "z"
    center: Any = (0.0, 0.0, 0.0)

    kind = "torus"

    def __post_init__(self) -> None:
        super().__post_init__()
        where = f"Torus {self.name!r}"
        object.__setattr__(self, "radius", _positive(self.radius, f"{where}: radius"))
        object.__setattr__(self, "tube", _positive(self.tube, f"{where}: tube"))
        if self.tube >= self.radius:
            raise InvalidParameterError(
                f"{where}: tube={self.tube} must be smaller than radius={self.radius} (a ring, not a ball)."
            )
        object.__setattr__(self, "axis", _axis(self.axis, where))
        object.__setattr__(self, "center", _vector(self.center, f"{where}: center"))

    def outline(self, n: int = 24) -> list[FloatArray]:
        """The outer circle (radius + tube), as seen along the axis."""
        return [_circle(self.radius + self.tube, self.axis, self.center, 2 * n)]

    def extent(self) -> float:
        """Centre distance plus the outer radius."""
        return float(np.linalg.norm(self.center) + self.radius + self.tube)


@dataclass(frozen=True, kw_only=True)
class Box(Primitive):
    """A rectangular box with edges along the body's axes.

    Parameters
    ----------
    name : str
    size : 3-vector
        Edge lengths along x, y, z of the body (m).
    center : 3-vector
    color : str
    opacity : float
    """

    size: Any = (0.1, 0.1, 0.1)
    center: Any = (0.0, 0.0, 0.0)

    kind = "box"

    def __post_init__(self) -> None:
        super().__post_init__()
        where = f"Box {self.name!r}"
        size = _vector(self.size, f"{where}: size")
        for axis, v in zip("xyz", size):
            _positive(v, f"{where}: size along {axis}")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "center", _vector(self.center, f"{where}: center"))

    def outline(self, n: int = 24) -> list[FloatArray]:
        """The twelve edges as two closed rectangles and four verticals."""
        c, h = np.asarray(self.center), 0.5 * np.asarray(self.size)
        sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]], dtype=float)
        lines = []
        for s in (-1.0, 1.0):
            lines.append(c + np.column_stack([sq[:, 0] * h[0], sq[:, 1] * h[1], np.full(5, s * h[2])]))
        for x, y in sq[:4]:
            lines.append(c + np.array([[x * h[0], y * h[1], -h[2]], [x * h[0], y * h[1], h[2]]]))
        return lines

    def extent(self) -> float:
        """Centre distance plus the half-diagonal."""
        return float(np.linalg.norm(self.center) + 0.5 * np.linalg.norm(self.size))


@dataclass(frozen=True, kw_only=True)
class Sphere(Primitive):
    """A ball of ``radius`` at ``center``.

    Parameters
    ----------
    name : str
    radius : float
    center : 3-vector
    color : str
    opacity : float
    """

    radius: float = 0.05
    center: Any = (0.0, 0.0, 0.0)

    kind = "sphere"

    def __post_init__(self) -> None:
        super().__post_init__()
        where = f"Sphere {self.name!r}"
        object.__setattr__(self, "radius", _positive(self.radius, f"{where}: radius"))
        object.__setattr__(self, "center", _vector(self.center, f"{where}: center"))

    def outline(self, n: int = 24) -> list[FloatArray]:
        """Three great circles."""
        return [_circle(self.radius, _AXES[a], self.center, n) for a in "xyz"]

    def extent(self) -> float:
        """Centre distance plus the radius."""
        return float(np.linalg.norm(self.center) + self.radius)


@dataclass(frozen=True, kw_only=True)
class Rod(Primitive):
    """A round bar (a spoke, a fork leg, a segment) from ``start`` to ``end``.

    Parameters
    ----------
    name : str
    start, end : 3-vector
        End points in the body's axes (m); distinct.
    radius : float
        Bar radius (m).
    color : str
    opacity : float
    """

    start: Any = (0.0, 0.0, 0.0)
    end: Any = (0.0, 0.0, 0.1)
    radius: float = 0.005

    kind = "rod"

    def __post_init__(self) -> None:
        super().__post_init__()
        where = f"Rod {self.name!r}"
        start = _vector(self.start, f"{where}: start")
        end = _vector(self.end, f"{where}: end")
        if np.allclose(start, end, rtol=0, atol=1e-12):
            raise InvalidInputError(f"{where}: start and end are the same point {start}; give two distinct points.")
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        object.__setattr__(self, "radius", _positive(self.radius, f"{where}: radius"))

    def outline(self, n: int = 24) -> list[FloatArray]:
        """The segment itself."""
        return [np.array([self.start, self.end], dtype=float)]

    def extent(self) -> float:
        """Farther end's distance plus the radius."""
        return float(max(np.linalg.norm(self.start), np.linalg.norm(self.end)) + self.radius)


# ---------------------------------------------------------------- bodies and scene
@dataclass(frozen=True)
class Body:
    """A rigid body drawn as primitives given in its own axes (origin at its pose).

    Parameters
    ----------
    name : str
        Key of the body in the pose function's result.
    primitives : sequence of Primitive
        At least one; names unique within the body.
    label : str, optional
        Legend text (default: ``name``).
    color : str, optional
        Legend colour (default: the first primitive's).
    """

    name: str
    primitives: tuple[Primitive, ...]
    label: str = ""
    color: str = ""

    def __post_init__(self) -> None:
        _name(self.name, "Body")
        prims = tuple(self.primitives)
        if not prims:
            raise InvalidInputError(f"Body {self.name!r} has no primitives; give at least one (e.g. a Box).")
        for p in prims:
            if not isinstance(p, Primitive):
                raise InvalidInputError(
                    f"Body {self.name!r}: {p!r} is not a primitive; use Cylinder, Torus, Box, Sphere or Rod."
                )
        names = [p.name for p in prims]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InvalidInputError(f"Body {self.name!r}: primitive name(s) {dup} repeat; give each part its own name.")
        object.__setattr__(self, "primitives", prims)
        object.__setattr__(self, "label", self.label or self.name)
        object.__setattr__(self, "color", _color(self.color or prims[0].color, f"Body {self.name!r}"))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description for the viewer."""
        return {
            "name": self.name,
            "label": self.label,
            "color": self.color,
            "primitives": [p.to_dict() for p in self.primitives],
        }

    def outline(self, n: int = 24) -> list[tuple[FloatArray, Primitive]]:
        """Wireframe polylines of every primitive (body axes) with the primitive drawn."""
        return [(line, p) for p in self.primitives for line in p.outline(n)]

    def extent(self) -> float:
        """Largest distance of any part from the body origin (m)."""
        return max(p.extent() for p in self.primitives)


@dataclass(frozen=True)
class TracedPoint:
    """A point whose path the viewer draws on the ground (e.g. a contact point, eq. 8).

    Parameters
    ----------
    name : str
    function : callable
        ``function(states, params) -> (N, 3)`` positions in F0 (m); ``states`` maps state
        names to (N,) columns.
    color : str
    """

    name: str
    function: PointFunction
    color: str = "#1f5fbf"

    def __post_init__(self) -> None:
        _name(self.name, "TracedPoint")
        if not callable(self.function):
            raise InvalidInputError(f"TracedPoint {self.name!r}: function={self.function!r} is not callable.")
        object.__setattr__(self, "color", _color(self.color, f"TracedPoint {self.name!r}"))


_DECORATION_KINDS = ("polyline", "markers")


@dataclass(frozen=True)
class Decoration:
    """A static drawing in world coordinates: a polyline (a reference path) or markers (cones).

    Parameters
    ----------
    name : str
    kind : {"polyline", "markers"}
        A line through the points, or a small upright cone at each point.
    points : array_like, shape (K, 3)
        Points in ``F0`` (m).
    color : str
        CSS colour.
    size : float
        Marker radius (m); markers are three radii tall.
    """

    name: str
    kind: str
    points: Any
    color: str = "#444444"
    size: float = 0.03

    def __post_init__(self) -> None:
        if self.kind not in _DECORATION_KINDS:
            raise InvalidInputError(
                f"Decoration {self.name!r}: kind={self.kind!r} is not one of {', '.join(_DECORATION_KINDS)}."
            )
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)) or len(pts) < 1:
            raise InvalidInputError(
                f"Decoration {self.name!r}: points have shape {pts.shape}; give finite (K, 3) world coordinates (m)."
            )
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "color", _color(self.color, f"Decoration {self.name!r}"))
        if not (math.isfinite(float(self.size)) and float(self.size) > 0):
            raise InvalidInputError(f"Decoration {self.name!r}: size={self.size!r} must be a positive length (m).")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (points flattened)."""
        return {
            "name": self.name,
            "kind": self.kind,
            "points": [float(v) for v in np.asarray(self.points).ravel()],
            "color": self.color,
            "size": float(self.size),
        }


@dataclass(frozen=True)
class Scene:
    """Everything the viewer draws of a model: bodies, how they move, traced points, ground.

    Parameters
    ----------
    bodies : sequence of Body
        Names unique.
    state_names : sequence of str
        Column order of the state arrays given to :meth:`poses` (the model's
        ``state_names``).
    pose : callable
        ``pose(states, params) -> {body name: (position (N, 3), rotation (N, 3, 3))}`` for
        every body; ``states`` maps each state name to its (N,) column.
    traced : sequence of TracedPoint
        Points whose path is drawn on the ground.
    ground : float or None
        Height of the ground plane z0 = ground (m); ``None`` draws no ground.
    follow : str, optional
        Body the camera follows (default: the first).
    """

    bodies: tuple[Body, ...]
    state_names: tuple[str, ...]
    pose: PoseFunction
    traced: tuple[TracedPoint, ...] = ()
    ground: float | None = 0.0
    follow: str = ""
    #: free-form notes for the page (e.g. what the colours mean)
    caption: str = field(default="")
    #: static drawings in world coordinates (a reference path, cones), see :class:`Decoration`
    decorations: tuple[Decoration, ...] = ()

    def __post_init__(self) -> None:
        bodies = tuple(self.bodies)
        if not bodies:
            raise InvalidInputError("Scene has no bodies; give at least one Body.")
        for b in bodies:
            if not isinstance(b, Body):
                raise InvalidInputError(f"Scene: {b!r} is not a Body; wrap primitives in Body(name, primitives).")
        names = [b.name for b in bodies]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InvalidInputError(f"Scene: body name(s) {dup} repeat; give each body its own name.")
        if not callable(self.pose):
            raise InvalidInputError(f"Scene: pose={self.pose!r} is not callable (pose(states, params) -> dict).")
        states = tuple(self.state_names)
        if not states or not all(isinstance(s, str) and s for s in states):
            raise InvalidInputError(f"Scene: state_names={self.state_names!r} must be a non-empty list of names.")
        traced = tuple(self.traced)
        for tp in traced:
            if not isinstance(tp, TracedPoint):
                raise InvalidInputError(f"Scene: {tp!r} is not a TracedPoint.")
        follow = self.follow or names[0]
        if follow not in names:
            raise InvalidInputError(f"Scene: follow={self.follow!r} is not a body; choose one of {names}.")
        if self.ground is not None:
            g = float(self.ground)
            if not math.isfinite(g):
                raise InvalidInputError(f"Scene: ground={self.ground!r} must be a finite height (m) or None.")
            object.__setattr__(self, "ground", g)
        object.__setattr__(self, "bodies", bodies)
        object.__setattr__(self, "state_names", states)
        object.__setattr__(self, "traced", traced)
        object.__setattr__(self, "follow", follow)
        decorations = tuple(self.decorations)
        for d in decorations:
            if not isinstance(d, Decoration):
                raise InvalidInputError(f"Scene: {d!r} is not a Decoration.")
        object.__setattr__(self, "decorations", decorations)

    def with_decorations(self, *decorations: Decoration) -> Scene:
        """This scene with more static decorations (path, cones) drawn."""
        import dataclasses

        return dataclasses.replace(self, decorations=(*self.decorations, *decorations))

    @property
    def body_names(self) -> tuple[str, ...]:
        """Names of the bodies, in drawing order."""
        return tuple(b.name for b in self.bodies)

    def body(self, name: str) -> Body:
        """The body called ``name``."""
        for b in self.bodies:
            if b.name == name:
                return b
        raise InvalidInputError(f"unknown body {name!r}; this scene has {list(self.body_names)}.")

    def _columns(self, x: ArrayLike) -> tuple[dict[str, FloatArray], int]:
        arr = np.asarray(x, dtype=float)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != len(self.state_names):
            raise InvalidInputError(
                f"x has shape {np.shape(x)}; expected (N, {len(self.state_names)}) in the state order "
                f"{self.state_names}."
            )
        return {name: arr[:, i] for i, name in enumerate(self.state_names)}, arr.shape[0]

    def poses(self, x: ArrayLike, params: Mapping[str, float]) -> dict[str, Pose]:
        """Position and rotation matrices of every body at every time.

        Parameters
        ----------
        x : array_like, shape (N, n)
            States in :attr:`state_names` order (one row per time).
        params : mapping
            Model parameters (e.g. Table 2 of the seed paper).

        Returns
        -------
        dict of str to (ndarray (N, 3), ndarray (N, 3, 3))
            Keyed by body name, in :attr:`body_names` order.
        """
        cols, n = self._columns(x)
        raw = self.pose(cols, params)
        if not isinstance(raw, Mapping):
            raise InvalidInputError(f"the scene's pose function returned {type(raw).__name__}, not a dict of poses.")
        missing = [b for b in self.body_names if b not in raw]
        if missing:
            raise InvalidInputError(
                f"the scene's pose function gave no pose for body {missing[0]!r}; it must return every one of "
                f"{list(self.body_names)}."
            )
        out: dict[str, Pose] = {}
        for name in self.body_names:
            try:
                pos, rot = raw[name]
            except (TypeError, ValueError):
                raise InvalidInputError(f"pose of body {name!r} must be a pair (position, rotation).") from None
            pos, rot = np.asarray(pos, dtype=float), np.asarray(rot, dtype=float)
            try:
                pos = np.broadcast_to(pos, (n, 3))
                rot = np.broadcast_to(rot, (n, 3, 3))
            except ValueError:
                raise InvalidInputError(
                    f"pose of body {name!r} has shapes {pos.shape} and {rot.shape}; the pose function must return "
                    f"a position ({n}, 3) and rotation matrices ({n}, 3, 3) for the {n} given states."
                ) from None
            err = np.abs(np.einsum("kij,kil->kjl", rot, rot) - np.eye(3)).max(axis=(1, 2)) if n else np.zeros(0)
            bad = np.flatnonzero(~(err < 1e-6))
            if bad.size:
                raise InvalidInputError(
                    f"the rotation of body {name!r} at row {int(bad[0])} is not a rotation matrix (C^T C differs "
                    f"from the identity by {err[bad[0]]:.3g}); give orthonormal matrices whose columns are the "
                    "body's axes in F0."
                )
            out[name] = (pos, rot)
        return out

    def traces(self, x: ArrayLike, params: Mapping[str, float]) -> dict[str, FloatArray]:
        """Positions of the traced points at every time.

        Parameters
        ----------
        x : array_like, shape (N, n)
        params : mapping

        Returns
        -------
        dict of str to ndarray (N, 3)
        """
        cols, n = self._columns(x)
        out: dict[str, FloatArray] = {}
        for tp in self.traced:
            pts = np.asarray(tp.function(cols, params), dtype=float)
            try:
                out[tp.name] = np.broadcast_to(pts, (n, 3))
            except ValueError:
                raise InvalidInputError(
                    f"traced point {tp.name!r} has shape {pts.shape}; its function must return (N, 3) = ({n}, 3)."
                ) from None
        return out

    def extent(self) -> float:
        """Largest distance of any part of any body from that body's origin (m)."""
        return max(b.extent() for b in self.bodies)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description of the bodies, traced points and ground (no motion)."""
        return {
            "bodies": [b.to_dict() for b in self.bodies],
            "traced": [{"name": tp.name, "color": tp.color} for tp in self.traced],
            "ground": self.ground,
            "follow": self.follow,
            "caption": self.caption,
            "decorations": [d.to_dict() for d in self.decorations],
        }
