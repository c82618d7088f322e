"""Where the parts of the unicycle are: positions and orientations in the ground frame F0.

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

__all__ = [
    "GEOMETRY_STATES",
    "UnicycleGeometry",
    "frame_rotations",
    "resolve_params",
    "rotation_to_quaternion",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "solution_geometry",
    "unicycle_geometry",
]

#: States the geometry needs, in the order of the arguments of :func:`unicycle_geometry`.
GEOMETRY_STATES = ("x_G", "y_G", "psi", "theta", "gamma", "phi", "alpha", "beta")

FloatArray = NDArray[np.float64]


def _elementary(angle: ArrayLike, axis: int) -> FloatArray:
    """Rotation by ``angle`` about coordinate axis ``axis`` (0, 1, 2); shape (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*a.shape, 3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rotation_x(angle: ArrayLike) -> FloatArray:
    """Rotation matrix of a right-handed turn by ``angle`` about x.

    Parameters
    ----------
    angle : array_like
        Angle (rad), any shape ``S``.

    Returns
    -------
    ndarray, shape ``S + (3, 3)``
        ``C`` with ``r_old = C @ r_new``; it is the transpose of ``T_{1,2}`` of eq. 1.
    """
    return _elementary(angle, 0)


def rotation_y(angle: ArrayLike) -> FloatArray:
    """Rotation matrix of a right-handed turn by ``angle`` about y (``T_{2,3}^T`` of eq. 1).

    Parameters
    ----------
    angle : array_like
        Angle (rad), any shape ``S``.

    Returns
    -------
    ndarray, shape ``S + (3, 3)``
    """
    return _elementary(angle, 1)


def rotation_z(angle: ArrayLike) -> FloatArray:
    """Rotation matrix of a right-handed turn by ``angle`` about z (``T_{0,1}^T`` of eq. 1).

    Parameters
    ----------
    angle : array_like
        Angle (rad), any shape ``S``.

    Returns
    -------
    ndarray, shape ``S + (3, 3)``
    """
    return _elementary(angle, 2)


def frame_rotations(psi: ArrayLike, theta: ArrayLike, gamma: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Orientations of the frames F1, F2, F3 in the ground frame F0 (eqs. 1-2).

    Parameters
    ----------
    psi, theta, gamma : array_like
        Yaw, tilt and pitch (rad); broadcast together to a shape ``S``.

    Returns
    -------
    C01, C02, C03 : ndarray, shape ``S + (3, 3)``
        ``C0j = T_{0,j}^T``: column k is the k-th unit vector of F_j in F0 components.
    """
    psi, theta, gamma = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (psi, theta, gamma)))
    c01 = rotation_z(psi)
    c02 = c01 @ rotation_x(theta)
    c03 = c02 @ rotation_y(gamma)
    return c01, c02, c03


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
        return {name: _sign_continuous(rotation_to_quaternion(self.rotation(name))) for name in self.BODIES}


def _sign_continuous(q: FloatArray) -> FloatArray:
    """Flip quaternions along axis 0 so that consecutive ones have a non-negative dot."""
    if q.ndim < 2 or q.shape[0] < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([np.zeros((1, *dots.shape[1:]), dtype=bool), dots < 0], axis=0)
    sign = np.where(np.cumsum(flips, axis=0) % 2 == 1, -1.0, 1.0)
    return q * sign[..., None]


def rotation_to_quaternion(rot: ArrayLike) -> FloatArray:
    """Unit quaternions ``(x, y, z, w)`` of rotation matrices (Shepperd's method).

    Parameters
    ----------
    rot : array_like, shape ``S + (3, 3)``
        Proper rotation matrices.

    Returns
    -------
    ndarray, shape ``S + (4,)``
        Quaternion with ``w >= 0`` per matrix (before any sign alignment).
    """
    m = np.asarray(rot, dtype=float)
    if m.shape[-2:] != (3, 3):
        raise InvalidInputError(f"rotation matrices must have shape (..., 3, 3); got {m.shape}.")
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    trace = m00 + m11 + m22
    # four candidate formulas; pick the numerically largest denominator per matrix
    cand = np.stack([trace, m00, m11, m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty((*m.shape[:-2], 4))
    with np.errstate(invalid="ignore", divide="ignore"):
        s0 = 2.0 * np.sqrt(np.maximum(1.0 + trace, 0.0))
        s1 = 2.0 * np.sqrt(np.maximum(1.0 + m00 - m11 - m22, 0.0))
        s2 = 2.0 * np.sqrt(np.maximum(1.0 - m00 + m11 - m22, 0.0))
        s3 = 2.0 * np.sqrt(np.maximum(1.0 - m00 - m11 + m22, 0.0))
        options = [
            np.stack(
                [
                    (m[..., 2, 1] - m[..., 1, 2]) / s0,
                    (m[..., 0, 2] - m[..., 2, 0]) / s0,
                    (m[..., 1, 0] - m[..., 0, 1]) / s0,
                    0.25 * s0,
                ],
                axis=-1,
            ),
            np.stack(
                [
                    0.25 * s1,
                    (m[..., 0, 1] + m[..., 1, 0]) / s1,
                    (m[..., 0, 2] + m[..., 2, 0]) / s1,
                    (m[..., 2, 1] - m[..., 1, 2]) / s1,
                ],
                axis=-1,
            ),
            np.stack(
                [
                    (m[..., 0, 1] + m[..., 1, 0]) / s2,
                    0.25 * s2,
                    (m[..., 1, 2] + m[..., 2, 1]) / s2,
                    (m[..., 0, 2] - m[..., 2, 0]) / s2,
                ],
                axis=-1,
            ),
            np.stack(
                [
                    (m[..., 0, 2] + m[..., 2, 0]) / s3,
                    (m[..., 1, 2] + m[..., 2, 1]) / s3,
                    0.25 * s3,
                    (m[..., 1, 0] - m[..., 0, 1]) / s3,
                ],
                axis=-1,
            ),
        ]
    for i, opt in enumerate(options):
        sel = k == i
        q[sel] = opt[sel]
    q *= np.where(q[..., 3:] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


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
    >>> g.G.tolist(), g.B.tolist(), g.P.tolist()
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
    p = resolve_params(solution, params)
    try:
        cols = [np.asarray(solution[name], dtype=float) for name in GEOMETRY_STATES]
    except KeyError as exc:
        raise InvalidInputError(
            f"the solution lacks a state the geometry needs ({exc}); a unicycle run has {GEOMETRY_STATES}."
        ) from None
    return unicycle_geometry(*cols, R=p["R"], h=p["h"])


def resolve_params(solution: Any, params: Mapping[str, float] | None = None) -> dict[str, float]:
    """Parameters for drawing: ``params``, else ``solution.meta["params"]``, else Table 2.

    Parameters
    ----------
    solution : appell.simulate.Solution or None
    params : mapping, optional
        Overrides (any of Table 1's names).

    Returns
    -------
    dict of str to float
        Table 2 completed with the run's and the given values.
    """
    from appell.models.unicycle import TABLE_2

    out = dict(TABLE_2)
    meta = getattr(solution, "meta", None) or {}
    stored = meta.get("params") if isinstance(meta, Mapping) else None
    if isinstance(stored, Mapping):
        out.update({k: float(v) for k, v in stored.items() if k in TABLE_2})
    if params is not None:
        if not isinstance(params, Mapping):
            raise InvalidParameterError(f"params={params!r} must be a mapping such as {{'R': 0.15, 'h': 0.3}}.")
        unknown = sorted(set(params) - set(TABLE_2))
        if unknown:
            raise InvalidParameterError(f"unknown parameter(s) {unknown}; known: {sorted(TABLE_2)}.")
        out.update({k: float(v) for k, v in params.items()})
    for name in ("R", "h", "r_b", "r_s"):
        out[name] = _length(name, out[name])
    return out
