"""Figures and animation of simulated runs.

:func:`write_html` writes an offline three.js page of a run, :func:`write_video` a GIF or
MP4 (matplotlib, imported only when called); :mod:`appell.viz.geometry` gives the poses of
the wheel, body and flywheels in the ground frame (eqs. 1-4, 8, 13, 30 of the seed paper).
"""

from __future__ import annotations

from appell.viz.animation import VIDEO_FORMATS, frame_times, write_html, write_video
from appell.viz.geometry import (
    GEOMETRY_STATES,
    UnicycleGeometry,
    frame_rotations,
    resolve_params,
    rotation_to_quaternion,
    rotation_x,
    rotation_y,
    rotation_z,
    solution_geometry,
    unicycle_geometry,
)

__all__ = [
    "GEOMETRY_STATES",
    "VIDEO_FORMATS",
    "UnicycleGeometry",
    "frame_rotations",
    "frame_times",
    "resolve_params",
    "rotation_to_quaternion",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "solution_geometry",
    "unicycle_geometry",
    "write_html",
    "write_video",
]
