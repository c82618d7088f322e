"""Rotation matrices and quaternions of the seed paper's frames, vectorized over time.

Conventions follow the seed paper, sections 2.2-2.3: a *rotation matrix* ``C`` has the
body's unit vectors, in F0 components, as its columns (``C_{0j} = T_{0,j}^T`` of eq. 3),
so a body-fixed point ``p`` is at ``position + C @ p`` in F0. The pose functions of
:class:`appell.models.geometry.Scene` build on these; the viewer turns them into
quaternions (:func:`rotation_to_quaternion`). Pure numpy; angles in radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from appell.errors import InvalidInputError

__all__ = ["frame_rotations", "rotation_to_quaternion", "rotation_x", "rotation_y", "rotation_z", "sign_continuous"]

FloatArray = NDArray[np.float64]


# ---------------------------------------------------------------- rotations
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


def frame_rotations(yaw: ArrayLike, lean: ArrayLike, pitch: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Orientations of the frames F1, F2, F3 in F0 for a z-x-y turn sequence (eqs. 1-2).

    F1 is F0 turned by ``yaw`` about z0, F2 is F1 turned by ``lean`` about x1 and F3 is
    F2 turned by ``pitch`` about y2 (the seed paper's psi, theta, gamma).

    Parameters
    ----------
    yaw, lean, pitch : array_like
        Angles (rad); broadcast together to a shape ``S``.

    Returns
    -------
    C01, C02, C03 : ndarray, shape ``S + (3, 3)``
        ``C0j = T_{0,j}^T``: column k is the k-th unit vector of F_j in F0 components.
    """
    yaw, lean, pitch = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (yaw, lean, pitch)))
    c01 = rotation_z(yaw)
    c02 = c01 @ rotation_x(lean)
    c03 = c02 @ rotation_y(pitch)
    return c01, c02, c03


def sign_continuous(q: ArrayLike) -> FloatArray:
    """Flip quaternions along axis 0 so that consecutive ones have a non-negative dot.

    ``q`` and ``-q`` are the same rotation; aligned signs let a viewer interpolate.

    Parameters
    ----------
    q : array_like, shape (N, ..., 4)

    Returns
    -------
    ndarray, same shape
    """
    q = np.asarray(q, dtype=float)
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
