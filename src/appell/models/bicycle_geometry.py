"""Where the four bodies of the Whipple bicycle are, and how the viewer draws them.

:func:`bicycle_points` places the rear wheel R, the rear frame B (with the rider), the
front frame H (fork and handlebar) and the front wheel F of the benchmark (Meijaard,
Papadopoulos, Ruina, Schwab 2007, Fig. 1 and Table 1) from the state; :func:`bicycle_scene`
declares them as viewer primitives (:mod:`appell.models.geometry`) for
``WhippleBicycle.geometry()``.

Pure numpy, vectorized over time. The kinematics are those of
:meth:`appell.models.bicycle.WhippleBicycle.build` (benchmark axes: x forward, y right,
z down): the yaw ``psi`` about the vertical, the lean ``phi``, the rear-frame pitch
``pitch``, the steer axis tilted back by ``lam`` from the vertical, the steer ``delta``
about it and the wheel rotations ``theta_R``, ``theta_F``. The rear wheel centre is
``rR`` above the rear contact point ``(x, y)``; the steer axis passes ``w + c`` ahead of the
rear contact at zero lean and steer; the front wheel centre is ``rR``-to-``rF`` consistent with
the front contact on the ground when ``pitch`` solves the holonomic constraint
(:meth:`~appell.models.base.Model.complete_configuration`).

The viewer's ground frame has z up: a benchmark vector ``(x, y, z)`` is drawn as
``(x, -y, -z)`` (a half turn about x, so handedness is kept), and a rotation ``R`` as
``D R D`` with ``D = diag(1, -1, -1)``; body-frame primitives are given in the same
z-up body axes. Lengths in metres, angles in radians.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from appell.errors import InvalidParameterError
from appell.models.geometry import Body, Box, Rod, Scene, Sphere, Torus, TracedPoint, rotation_x, rotation_y, rotation_z

__all__ = ["GEOMETRY_STATES", "bicycle_points", "bicycle_scene"]

#: The states the pose depends on.
GEOMETRY_STATES = ("phi", "delta", "psi", "theta_R", "theta_F", "x", "y", "pitch")

_D = np.diag([1.0, -1.0, -1.0])

FloatArray = np.ndarray


def _col(s: Mapping[str, Any], name: str) -> FloatArray:
    return np.atleast_1d(np.asarray(s[name], dtype=float))


def _frames(s: Mapping[str, Any], lam: float) -> dict[str, FloatArray]:
    """Rotation matrices (benchmark axes, columns = body unit vectors in ground components)."""
    A = rotation_z(_col(s, "psi"))
    B = A @ rotation_x(_col(s, "phi"))
    C = B @ rotation_y(_col(s, "pitch"))
    S = C @ rotation_y(np.full_like(_col(s, "phi"), lam))
    E = S @ rotation_z(_col(s, "delta"))
    return {
        "A": A,
        "B": B,
        "C": C,
        "D": C @ rotation_y(_col(s, "theta_R")),
        "S": S,
        "E": E,
        "F": E @ rotation_y(_col(s, "theta_F")),
    }


def _steer_geometry(p: Mapping[str, float]) -> tuple[float, float, float]:
    """``(s_x, d_z, offset)``: the front wheel centre from the rear one in steer-axis coordinates."""
    w, c, lam, rR, rF = (float(p[k]) for k in ("w", "c", "lam", "rR", "rF"))
    sl, cl = math.sin(lam), math.cos(lam)
    s_x = (w + c) * cl - rR * sl
    d_z = w * sl + (rR - rF) * cl
    offset = rF * sl - c * cl
    return s_x, d_z, offset


def bicycle_points(states: Mapping[str, Any], params: Mapping[str, float]) -> dict[str, FloatArray]:
    """Points and rotations of the bicycle in the benchmark's ground axes (z down).

    Parameters
    ----------
    states : mapping
        Each of :data:`GEOMETRY_STATES` to an array of shape (N,) (``pitch`` completed by the
        holonomic constraint, e.g. by :meth:`~appell.models.base.Model.complete_configuration`).
    params : mapping
        Table 1 of Meijaard 2007 (at least ``w c lam rR rF xB zB``).

    Returns
    -------
    dict of str to ndarray
        Points (N, 3): ``P`` rear contact, ``Do`` rear wheel centre, ``Eo`` the point of the
        steer axis from which the fork offset reaches ``Fo`` (front wheel centre), ``Bo`` the
        rear body mass centre, ``Q`` the front contact; rotations (N, 3, 3): ``A`` (yaw),
        ``B`` (yaw, lean), ``C`` (rear frame), ``D`` (rear wheel), ``S`` (steer axis frame),
        ``E`` (front frame), ``F`` (front wheel).
    """
    for key in ("w", "rR", "rF"):
        if not float(params[key]) > 0:
            raise InvalidParameterError(f"parameter {key}={params[key]} must be positive to draw the bicycle.")
    R = _frames(states, float(params["lam"]))
    rR, rF = float(params["rR"]), float(params["rF"])
    s_x, d_z, offset = _steer_geometry(params)
    x, y = _col(states, "x"), _col(states, "y")
    P = np.stack([x, y, np.zeros_like(x)], axis=-1)
    Do = P - rR * R["B"][..., :, 2]
    Eo = Do + s_x * R["S"][..., :, 0] + d_z * R["S"][..., :, 2]
    Fo = Eo + offset * R["E"][..., :, 0]
    Bo = Do + float(params["xB"]) * R["C"][..., :, 0] + (float(params["zB"]) + rR) * R["C"][..., :, 2]
    ey = R["E"][..., :, 1]
    down = np.array([0.0, 0.0, 1.0]) - ey[..., 2:3] * ey
    Q = Fo + rF * down / np.linalg.norm(down, axis=-1, keepdims=True)
    return {"P": P, "Do": Do, "Eo": Eo, "Fo": Fo, "Bo": Bo, "Q": Q, **R}


def _up(v: FloatArray) -> FloatArray:
    """Benchmark (z down) vectors to the viewer's z-up axes."""
    return np.asarray(v) @ _D


def _up_rot(R: FloatArray) -> FloatArray:
    return _D @ R @ _D


def _b(*xyz: float) -> tuple[float, float, float]:
    """A benchmark body-frame point (z down) in the viewer's body axes."""
    return (float(xyz[0]), -float(xyz[1]), -float(xyz[2]))


def _wheel(name: str, radius: float, color: str) -> tuple[Any, ...]:
    tube = 0.04 * radius + 0.008
    prims: list[Any] = [Torus(f"{name}_tyre", radius=radius, tube=tube, axis="y", color=color)]
    for k in range(3):  # spokes, to see the wheel turn
        a = k * math.pi / 3
        end = (radius * math.cos(a), 0.0, radius * math.sin(a))
        start = (-end[0], 0.0, -end[2])
        prims.append(Rod(f"{name}_spoke{k}", start=start, end=end, radius=0.006, color="#9a9a9a"))
    prims.append(Rod(f"{name}_hub", start=(0.0, -0.05, 0.0), end=(0.0, 0.05, 0.0), radius=0.015, color="#555555"))
    return tuple(prims)


def bicycle_scene(params: Mapping[str, float]) -> Scene:
    """The viewer's picture of the Whipple bicycle (Meijaard 2007, Fig. 1) from Table 1.

    Bodies: ``rear_wheel`` (a tyre of radius ``rR`` with spokes), ``rear_frame`` (tubes from
    the rear axle to the steer axis and to the seat, and the rider as a box at the rear
    body's mass centre ``(xB, zB)``), ``front_frame`` (the head tube along the steer axis, the
    fork to the front axle and the handlebar) and ``front_wheel`` (radius ``rF``); both
    contact points are traced.

    Parameters
    ----------
    params : mapping
        Table 1 of Meijaard 2007 (``w c lam rR rF xB zB`` are used).

    Returns
    -------
    appell.models.geometry.Scene
    """
    rR, rF, lam = float(params["rR"]), float(params["rF"]), float(params["lam"])
    xB, zB = float(params["xB"]), float(params["zB"])
    s_x, d_z, offset = _steer_geometry(params)
    sl, cl = math.sin(lam), math.cos(lam)
    # rear frame, in its own axes C about the rear wheel centre (benchmark, z down)
    X_E, Z_E = s_x * cl + d_z * sl, -s_x * sl + d_z * cl  # Eo
    bx, bz = xB, zB + rR  # rear body mass centre
    head_len = max(0.15, 0.4 * (-zB - rF))  # head tube length along the steer axis, upwards from Eo
    head_bot = (X_E - 0.05 * sl, 0.0, Z_E - 0.05 * cl)
    head_top = (X_E - head_len * sl, 0.0, Z_E - head_len * cl)
    seat = (bx - 0.25 * (X_E - bx), 0.0, min(bz + 0.25, head_top[2]))
    frame_color = "#1f5fbf"
    rear_frame = Body(
        "rear_frame",
        (
            Rod("chain_stay", start=_b(0, 0, 0), end=_b(*head_bot), radius=0.015, color=frame_color),
            Rod("seat_stay", start=_b(0, 0, 0), end=_b(*seat), radius=0.015, color=frame_color),
            Rod("seat_tube", start=_b(*head_bot), end=_b(*seat), radius=0.015, color=frame_color),
            Rod("top_tube", start=_b(*seat), end=_b(*head_top), radius=0.015, color=frame_color),
            Box("rider", size=(0.3, 0.4, 0.55), center=_b(bx, 0, bz), color="#c0504d", opacity=0.85),
            Sphere("rider_head", radius=0.11, center=_b(bx + 0.05, 0, bz - 0.42), color="#e0b090"),
        ),
        label="rear frame and rider (B)",
        color=frame_color,
    )
    # front frame, in its axes E about Eo (E.z is the steer axis, pointing down)
    bar_len = head_len + 0.12
    front_frame = Body(
        "front_frame",
        (
            Rod("steerer", start=_b(0, 0, 0.05), end=_b(0, 0, -bar_len), radius=0.018, color="#2e8b57"),
            Rod("fork", start=_b(0, 0, 0.05), end=_b(offset, 0, 0), radius=0.014, color="#2e8b57"),
            Rod("handlebar", start=_b(0, -0.3, -bar_len), end=_b(0, 0.3, -bar_len), radius=0.015, color="#333333"),
        ),
        label="front fork and handlebar (H)",
        color="#2e8b57",
    )
    bodies = (
        rear_frame,
        Body("rear_wheel", _wheel("rear", rR, "#222222"), label="rear wheel (R)", color="#222222"),
        front_frame,
        Body("front_wheel", _wheel("front", rF, "#222222"), label="front wheel (F)", color="#444444"),
    )

    def pose(s: Mapping[str, np.ndarray], p: Mapping[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        g = bicycle_points(s, p)
        return {
            "rear_frame": (_up(g["Do"]), _up_rot(g["C"])),
            "rear_wheel": (_up(g["Do"]), _up_rot(g["D"])),
            "front_frame": (_up(g["Eo"]), _up_rot(g["E"])),
            "front_wheel": (_up(g["Fo"]), _up_rot(g["F"])),
        }

    from appell.models.bicycle import STATE_NAMES

    return Scene(
        bodies,
        STATE_NAMES,
        pose,
        traced=(
            TracedPoint("rear contact", lambda s, p: _up(bicycle_points(s, p)["P"]), color="#1f5fbf"),
            TracedPoint("front contact", lambda s, p: _up(bicycle_points(s, p)["Q"]), color="#2e8b57"),
        ),
        follow="rear_frame",
        caption="Whipple bicycle (Meijaard et al. 2007, Fig. 1): rear frame and rider blue/red, front frame green; "
        "the rear (blue) and front (green) contact paths are traced.",
    )
