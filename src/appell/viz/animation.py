"""See it move: a simulated run of any model as an offline 3D web page or as a video.

What is drawn comes from the model: ``model.geometry()`` returns an
:class:`appell.models.geometry.Scene` — rigid bodies made of primitives (cylinders, tori,
boxes, spheres, rods) in their own axes, a pose function that places them from the state
(for the seed paper's unicycle: eqs. 1-4, 8, 13, 30) and traced points such as the
wheel-ground contact point. This module only draws that description.

:func:`write_html` writes ONE self-contained HTML file: a three.js scene (vendored in
``appell/viz/assets`` and inlined, so the page fetches nothing from the network) that
builds a mesh per primitive, the ground, the trace of every traced point, playback
controls and linked time plots of the model's reported states and its inputs (units from
``model.unit``). :func:`write_video` renders the same primitives as wireframes with
matplotlib (``mplot3d``) to a GIF (Pillow) or an MP4 (ffmpeg). The run is resampled at the
frame rate. The model of a saved run is found from its metadata (``meta["model"]``,
``meta["params"]``) through :func:`appell.models.registry.model_class`.

matplotlib is imported only inside :func:`write_video`.

This module is the public face; the code lives by concept in :mod:`appell.viz.clip` (the
frames, model, scene and poses of a run), :mod:`appell.viz.viewer` (the web page) and
:mod:`appell.viz.video` (the video export).
"""

from __future__ import annotations

from appell.viz.clip import SLIP_COLOR, frame_times, model_for, scene_for
from appell.viz.video import VIDEO_FORMATS, ffmpeg_path, write_video
from appell.viz.viewer import write_html

__all__ = [
    "SLIP_COLOR",
    "VIDEO_FORMATS",
    "ffmpeg_path",
    "frame_times",
    "model_for",
    "scene_for",
    "write_html",
    "write_video",
]
