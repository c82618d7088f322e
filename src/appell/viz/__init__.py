"""Figures and animation of simulated runs, for any model that declares its geometry.

:func:`write_html` writes an offline three.js page of a run, :func:`write_video` a GIF or
MP4 (matplotlib, imported only when called). What is drawn comes from the model:
``model.geometry()`` returns an :class:`appell.models.geometry.Scene` (bodies made of
primitives, placed from the state); :func:`scene_for` finds the scene of a saved run.
"""

from __future__ import annotations

from appell.viz.animation import VIDEO_FORMATS, frame_times, model_for, scene_for, write_html, write_video
from appell.viz.geometry import rotation_to_quaternion, rotation_x, rotation_y, rotation_z, sign_continuous

__all__ = [
    "VIDEO_FORMATS",
    "frame_times",
    "model_for",
    "rotation_to_quaternion",
    "rotation_x",
    "rotation_y",
    "rotation_z",
    "scene_for",
    "sign_continuous",
    "write_html",
    "write_video",
]
