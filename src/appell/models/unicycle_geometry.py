"""Where the parts of the unicycle are, and how the viewer draws them.

:func:`unicycle_geometry` gives the positions and orientations of the wheel, the body and
both flywheels in the ground frame F0; :func:`unicycle_scene` declares the same bodies as
viewer primitives (:mod:`appell.models.geometry`) for ``Unicycle.geometry()``.

Pure numpy, vectorized over time (any leading shape broadcasts). Conventions follow the
seed paper, sections 2.2-2.3:

* F1 is F0 turned by the yaw ``psi`` about z0, F2 is F1 tilted by ``theta`` about x1 and
  F3 is F2 pitched by ``gamma`` about y2 (eqs. 1-2). The paper's transformation matrices
  ``T_{i,j}`` map F_i components to F_j components (eq. 3); here a *rotation matrix*
  ``C_{0j} = T_{0,j}^T`` is used instead, whose columns are the unit vectors
  ``x_j, y_j, z_j`` written in F0 components, so ``r_F0 = C_{0j} @ r_Fj``.
* The wheel turns by ``phi`` about y2 relative to F2, the balancing flywheel by ``alpha``
  about x3 and the steering flywheel by ``beta`` about z3 (both relative to the body F3).
* The wheel centre G is at ``(x_G, y_G, R cos theta)`` (eq. 13), the contact point is
  ``P = G - R z2`` (eq. 8), the body's mass centre is ``B = G + h z3`` (eq. 30), and both
  flywheel centres coincide with B (modelling assumption (iii)).

All lengths in metres, angles in radians.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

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
    frame_rotations,
    rotation_to_quaternion,
    rotation_x,
    rotation_y,
    rotation_z,
    sign_continuous,
)

__all__ = [
    "GEOMETRY_STATES",
    "UnicycleGeometry",
    "frame_rotations",
    "rotation_to_quaternion",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "solution_geometry",
    "unicycle_geometry",
    "unicycle_scene",
]

#: States the geometry needs, in the order of the arguments of :func:`unicycle_geometry`.
GEOMETRY_STATES = ("x_G", "y_G", "psi", "theta", "gamma", "phi", "alpha", "beta")

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class UnicycleGeometry:
    """Positions and orientations of the four bodies of the unicycle in F0.

    Every array has a leading shape ``S`` (usually ``(K,)``, one entry per saved time).

    Attributes
    ----------
    G : ndarray, shape ``S + (3,)``
        Wheel centre (x_G, y_G, R cos theta), eq. 13.
    P : ndarray, shape ``S + (3,)``
        Wheel-ground contact point ``G - R z2`` (eq. 8); its z component is 0.
    B : ndarray, shape ``S + (3,)``
        Body mass centre ``G + h z3`` (eq. 30), also the centre of both flywheels.
    frame2, frame3 : ndarray, shape ``S + (3, 3)``
        ``C02`` and ``C03`` of :func:`frame_rotations` (F3 is the body frame).
    wheel, body, balance, steer : ndarray, shape ``S + (3, 3)``
        Rotation matrices (body axes in F0 components, as columns) of the rolling wheel
        (``C02 Ry(phi)``), the body (``C03``), the balancing flywheel (``C03 Rx(alpha)``)
        and the steering flywheel (``C03 Rz(beta)``).
    R, h : float
        Wheel radius and body height used (Table 1).
    """

    G: FloatArray
    P: FloatArray
    B: FloatArray
    frame2: FloatArray
    frame3: FloatArray
    wheel: FloatArray
    body: FloatArray
    balance: FloatArray
    steer: FloatArray
    R: float
    h: float

    #: Names of the rigid bodies, in drawing order.
    BODIES: ClassVar[tuple[str, ...]] = ("wheel", "body", "balance", "steer")

    def centre(self, name: str) -> FloatArray:
        """Mass centre of a body: G for the wheel, B for the body and both flywheels.

        Parameters
        ----------
        name : {"wheel", "body", "balance", "steer"}

        Returns
        -------
        ndarray, shape ``S + (3,)``
        """
        if name not in self.BODIES:
            raise InvalidInputError(f"unknown body {name!r}; choose one of {self.BODIES}.")
        return self.G if name == "wheel" else self.B

    def rotation(self, name: str) -> FloatArray:
        """Rotation matrix of a body (see the class attributes).

        Parameters
        ----------
        name : {"wheel", "body", "balance", "steer"}

        Returns
        -------
        ndarray, shape ``S + (3, 3)``
        """
        if name not in self.BODIES:
            raise InvalidInputError(f"unknown body {name!r}; choose one of {self.BODIES}.")
        return getattr(self, name)

    def to_world(self, name: str, points: ArrayLike) -> FloatArray:
        """Body-fixed points in F0: ``centre + C @ p`` for every time.

        Parameters
        ----------
        name : {"wheel", "body", "balance", "steer"}
            Body whose frame the points are given in (origin at its centre).
        points : array_like, shape (N, 3)
            Points in the body's own axes (m).

        Returns
        -------
        ndarray, shape ``S + (N, 3)``
        """
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InvalidInputError(f"points must have shape (N, 3); got {p.shape}.")
        rot = self.rotation(name)
        return self.centre(name)[..., None, :] + np.einsum("...ij,nj->...ni", rot, p)

    def quaternions(self) -> dict[str, FloatArray]:
        """Unit quaternions ``(x, y, z, w)`` of the four bodies (three.js order).

        Returns
        -------
        dict of str to ndarray, shape ``S + (4,)``
            Keyed by body name; consecutive quaternions along the first axis are sign-aligned
            (q and -q are the same rotation) so they can be interpolated.
        """
        return {name: sign_continuous(rotation_to_quaternion(self.rotation(name))) for name in self.BODIES}


def _length(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name}={value!r} is not a number (a length in m).") from None
    if not np.isfinite(v) or v <= 0:
        raise InvalidParameterError(f"{name}={v} must be a positive finite length (m).")
    return v


def unicycle_geometry(
    x_G: ArrayLike,
    y_G: ArrayLike,
    psi: ArrayLike,
    theta: ArrayLike,
    gamma: ArrayLike,
    phi: ArrayLike,
    alpha: ArrayLike,
    beta: ArrayLike,
    *,
    R: float,
    h: float,
) -> UnicycleGeometry:
    """Positions and orientations of wheel, body and flywheels in F0.

    Parameters
    ----------
    x_G, y_G : array_like
        Ground-plane coordinates of the wheel centre G (m).
    psi, theta, gamma : array_like
        Yaw, tilt and pitch (rad), eqs. 1-2.
    phi, alpha, beta : array_like
        Rotation of the wheel about y2, of the balancing flywheel about x3 and of the
        steering flywheel about z3 (rad), section 2.2.
    R : float
        Wheel radius (m), Table 2: 0.15.
    h : float
        Distance from G to the body's mass centre B along z3 (m), Table 2: 0.3.

    Returns
    -------
    UnicycleGeometry
        With leading shape the broadcast shape of the eight inputs.

    Examples
    --------
    >>> g = unicycle_geometry(0, 0, 0, 0, 0, 0, 0, 0, R=0.15, h=0.3)
    >>> g.G.round(12).tolist(), g.B.round(12).tolist(), g.P.round(12).tolist()
    ([0.0, 0.0, 0.15], [0.0, 0.0, 0.45], [0.0, 0.0, 0.0])
    """
    R = _length("R", R)
    h = _length("h", h)
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x_G, y_G, psi, theta, gamma, phi, alpha, beta)))
    x_G, y_G, psi, theta, gamma, phi, alpha, beta = arrays
    _, c02, c03 = frame_rotations(psi, theta, gamma)
    G = np.stack([x_G, y_G, R * np.cos(theta)], axis=-1)  # eq. 13
    P = G - R * c02[..., :, 2]  # eq. 8: r_GP = -R z2
    B = G + h * c03[..., :, 2]  # eq. 30: r_GB = h z3
    return UnicycleGeometry(
        G=G,
        P=P,
        B=B,
        frame2=c02,
        frame3=c03,
        wheel=c02 @ rotation_y(phi),
        body=c03,
        balance=c03 @ rotation_x(alpha),
        steer=c03 @ rotation_z(beta),
        R=R,
        h=h,
    )


def solution_geometry(solution: Any, params: Mapping[str, float] | None = None) -> UnicycleGeometry:
    """:func:`unicycle_geometry` at every saved time of a simulated run.

    Parameters
    ----------
    solution : appell.simulate.Solution
        A unicycle run; it must have the columns of :data:`GEOMETRY_STATES`.
    params : mapping, optional
        Needs ``R`` and ``h``; defaults to ``solution.meta["params"]``, then Table 2.

    Returns
    -------
    UnicycleGeometry
        Leading shape ``(K,)``.
    """
    from appell.models.unicycle import TABLE_2

    p = dict(TABLE_2)
    meta = getattr(solution, "meta", None) or {}
    stored = meta.get("params") if isinstance(meta, Mapping) else None
    if isinstance(stored, Mapping):
        p.update({k: v for k, v in stored.items() if k in ("R", "h")})
    if params is not None:
        p.update({k: v for k, v in params.items() if k in ("R", "h")})
    try:
        cols = [np.asarray(solution[name], dtype=float) for name in GEOMETRY_STATES]
    except KeyError as exc:
        raise InvalidInputError(
            f"the solution lacks a state the geometry needs ({exc}); a unicycle run has {GEOMETRY_STATES}."
        ) from None
    return unicycle_geometry(*cols, R=p["R"], h=p["h"])


def _flywheel(radius: float, color: str, axis: str) -> tuple[Torus | Cylinder | Box, ...]:
    """Rim, translucent disc, a marked diameter and its white tip; spin ``axis`` x or z."""
    tube = max(0.06 * radius, 0.004)
    inner = radius - tube
    white = "#ffffff"
    if axis == "x":  # the marked diameter lies along z3
        bar = Box("diameter", size=(0.05 * radius, 0.1 * radius, 2 * inner), color=color)
        tip = Box("tip", size=(0.08 * radius, 0.16 * radius, 0.22 * radius), center=(0, 0, -0.78 * radius), color=white)
    else:  # along x3
        bar = Box("diameter", size=(2 * inner, 0.1 * radius, 0.05 * radius), color=color)
        tip = Box("tip", size=(0.22 * radius, 0.16 * radius, 0.08 * radius), center=(0.78 * radius, 0, 0), color=white)
    return (
        Torus("rim", radius=inner, tube=tube, axis=axis, color=color),
        Cylinder("disc", radius=inner, length=0.02 * radius, axis=axis, color=color, opacity=0.35),
        bar,
        tip,
    )


def unicycle_scene(params: Mapping[str, float]) -> Scene:
    """The unicycle as viewer geometry (Fig. 1 of the seed paper).

    Four bodies, placed by :func:`unicycle_geometry`: the rolling ``wheel`` (origin at the
    wheel centre G, eq. 13, axes ``C02 Ry(phi)``; tyre, hub, eight spokes of which one is
    marked red, and a valve) ; the ``body`` (origin at its mass centre ``B = G + h z3``,
    eq. 30, axes F3; fork down to the axle, crown, mast and a yellow ball at B); the
    ``balance`` flywheel (spin about x3) and the ``steer`` flywheel (spin about z3), both
    centred at B. The contact point ``P = G - R z2`` (eq. 8) is traced on the ground.

    Parameters
    ----------
    params : mapping
        Needs ``R``, ``h``, ``r_b`` and ``r_s`` (Table 1, m).

    Returns
    -------
    Scene
    """
    R = _length("R", params["R"])
    h = _length("h", params["h"])
    r_b = _length("r_b", params["r_b"])
    r_s = _length("r_s", params["r_s"])
    tube = max(0.08 * R, 0.006)
    rim = R - tube
    wheel: list[Any] = [
        Torus("tyre", radius=rim, tube=tube, axis="y", color="#3a3a3a"),
        Cylinder("hub", radius=0.12 * R, length=0.3 * R, axis="y", color="#888888"),
    ]
    for i in range(8):
        a = 2 * np.pi * i / 8
        end = (-rim * np.sin(a), 0.0, -rim * np.cos(a))
        marked = i == 0
        wheel.append(
            Rod(
                "marked spoke" if marked else f"spoke {i}",
                start=(0.0, 0.0, 0.0),
                end=end,
                radius=(0.045 if marked else 0.0175) * R,
                color="#d81b1b" if marked else "#c8c8c8",
            )
        )
    wheel.append(Sphere("valve", radius=1.6 * tube, center=(0.0, 0.0, -rim), color="#d81b1b"))
    # body frame F3 with origin at B: the axle is at z3 = -h
    crown_z = R + 0.25 * (h - R if h > R else R)
    gap = 0.35 * R
    mast_top = h + 0.25 * R
    dark = "#1d1d22"
    body = (
        Box("left fork leg", size=(0.15 * R, 0.07 * R, crown_z), center=(0, -gap, crown_z / 2 - h), color=dark),
        Box("right fork leg", size=(0.15 * R, 0.07 * R, crown_z), center=(0, gap, crown_z / 2 - h), color=dark),
        Box("crown", size=(0.25 * R, 2 * gap + 0.07 * R, 0.12 * R), center=(0, 0, crown_z - h), color=dark),
        Box(
            "mast",
            size=(0.2 * R, 0.2 * R, mast_top - crown_z),
            center=(0, 0, 0.5 * (mast_top + crown_z) - h),
            color=dark,
        ),
        Sphere("mass centre B", radius=0.16 * R, color="#f2c200"),
    )

    def pose(s: Mapping[str, np.ndarray], p: Mapping[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        g = unicycle_geometry(*(s[name] for name in GEOMETRY_STATES), R=p["R"], h=p["h"])
        return {"wheel": (g.G, g.wheel), "body": (g.B, g.body), "balance": (g.B, g.balance), "steer": (g.B, g.steer)}

    def contact(s: Mapping[str, np.ndarray], p: Mapping[str, float]) -> np.ndarray:
        _, c02, _ = frame_rotations(s["psi"], s["theta"], s["gamma"])
        G = np.stack([s["x_G"], s["y_G"], p["R"] * np.cos(s["theta"])], axis=-1)  # eq. 13
        return G - p["R"] * c02[..., :, 2]  # eq. 8

    from appell.models.unicycle import STATE_NAMES

    return Scene(
        bodies=(
            Body("wheel", tuple(wheel)),
            Body("body", body, color=dark),
            Body("balance", _flywheel(r_b, "#d62728", "x"), label="balancing flywheel"),
            Body("steer", _flywheel(r_s, "#2ca02c", "z"), label="steering flywheel"),
        ),
        state_names=STATE_NAMES,
        pose=pose,
        traced=(TracedPoint("contact point P", contact, color="#1f5fbf"),),
        ground=0.0,
        follow="wheel",
        caption="wheel: grey, red spoke · body: black, B yellow · flywheels: balancing red, steering green",
    )
