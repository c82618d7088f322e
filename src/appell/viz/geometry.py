"""Rotation helpers for drawing, re-exported from :mod:`appell.models.rotations`.

Models declare what they look like with the vocabulary of :mod:`appell.models.geometry`
(primitives in body frames, a :class:`~appell.models.geometry.Scene` placing them from the
state); the viewer only draws it. This module keeps the generic helpers at their old home.
"""

from __future__ import annotations

from appell.models.rotations import (
    rotation_to_quaternion,
    rotation_x,
    rotation_y,
    rotation_z,
    sign_continuous,
)

__all__ = ["rotation_to_quaternion", "rotation_x", "rotation_y", "rotation_z", "sign_continuous"]
