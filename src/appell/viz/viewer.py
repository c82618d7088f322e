"""The offline 3D web page of a run: :func:`write_html`.

ONE self-contained HTML file: a three.js scene (vendored in ``appell/viz/assets`` and
inlined, so the page fetches nothing from the network) that builds a mesh per primitive,
the ground, the trace of every traced point, playback controls and linked time plots of
the model's reported states and its inputs (units from ``model.unit``).
"""

from __future__ import annotations

import html
import json
import re
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_write_text
from appell.errors import InvalidInputError
from appell.models.base import Model
from appell.models.geometry import Scene
from appell.models.rotations import rotation_to_quaternion, sign_continuous
from appell.viz.clip import _PALETTE, SLIP_COLOR, _check_fps, _Clip, _prepare

__all__ = ["write_html"]


# ---------------------------------------------------------------- HTML
def _asset(name: str) -> str:
    return resources.files("appell.viz").joinpath("assets", name).read_text(encoding="utf-8")


def _raw_script(text: str, name: str) -> str:
    """Text that may sit inside a ``<script type="text/plain">`` element unchanged."""
    low = text.lower()
    if "</script" in low or "<!--" in low:  # pragma: no cover - fixed vendored files
        raise InvalidInputError(f"asset {name} contains '</script' or '<!--' and cannot be inlined.")
    return text


def _num(a: np.ndarray, decimals: int) -> list[float]:
    return np.round(np.asarray(a, dtype=float).ravel(), decimals).tolist()


def _viewer_data(clip: _Clip) -> dict[str, Any]:
    """The JSON payload of the page: scene description, per-frame poses, traces, plots."""
    pts = [pos[:, :2] for pos, _ in clip.poses.values()] + [tr[:, :2] for tr in clip.traces.values()]
    xy = np.concatenate(pts, axis=0)
    size = clip.size()
    pad = max(2.0, 3.0 * size)
    bounds = {
        "xmin": float(xy[:, 0].min() - pad),
        "xmax": float(xy[:, 0].max() + pad),
        "ymin": float(xy[:, 1].min() - pad),
        "ymax": float(xy[:, 1].max() + pad),
    }
    groups = []
    k = 0
    for unit, names in clip.panels:
        series = []
        for c in names:
            series.append(
                {"name": c, "label": c, "color": _PALETTE[k % len(_PALETTE)], "values": _num(clip.plot[c], 4)}
            )
            k += 1
        label = ", ".join(names) + (f" ({unit})" if unit else "")
        groups.append({"label": label, "unit": unit, "series": series})
    status_line = clip.end_text or f"{clip.status}"
    if clip.message:
        status_line += f" — {clip.message}"
    scene_dict = clip.scene.to_dict()
    if clip.slip is not None and clip.scene.traced:
        note = f"{clip.scene.traced[0].name} trace: red where the tyre slides"
        scene_dict["caption"] = f"{scene_dict.get('caption') or ''} · {note}".lstrip(" ·")
    bodies = []
    for name, (pos, rot) in clip.poses.items():
        q = sign_continuous(rotation_to_quaternion(rot))
        bodies.append({"name": name, "p": _num(pos, 4), "q": _num(q, 5)})
    return {
        "title": clip.title,
        "status": clip.status,
        "status_line": status_line,
        "end_text": clip.end_text,
        "t_end_text": clip.time_text_end,
        "fps": None,  # set by write_html
        "params": {k: float(v) for k, v in clip.params.items()},
        "scene": scene_dict,
        "view": {"size": size, "target_z": clip.target_z()},
        "bounds": bounds,
        "frames": {
            "t": _num(clip.t, 6),
            "bodies": bodies,
            "traces": [{"name": n, "points": _num(tr, 4)} for n, tr in clip.traces.items()],
        },
        "plots": {"t": _num(clip.plot_t, 4), "groups": groups},
        **(_slip_data(clip) if clip.slip is not None else {}),
    }


def _slip_data(clip: _Clip) -> dict[str, Any]:
    """Slip marking of the page: per-frame flags and the trace they colour (the first traced point)."""
    assert clip.slip is not None
    trace = clip.scene.traced[0].name if clip.scene.traced else ""
    return {
        "slip": {
            "trace": trace,
            "color": SLIP_COLOR,
            "flags": [int(f) for f in clip.slip],
            "frames_slipping": int(np.sum(clip.slip)),
            "label": "red trace: the tyre slides (friction use >= threshold)",
        }
    }


_PLACEHOLDER = re.compile(r"@@[A-Z0-9_]+@@")


_BOOTSTRAP = """
(function () {
  'use strict';
  function fail(text) {
    var m = document.getElementById('webgl-msg');
    m.hidden = false;
    m.textContent = text;
  }
  window.addEventListener('error', function (e) { fail('viewer error: ' + e.message); });
  try {
    var url = function (id) {
      var src = document.getElementById(id).textContent;
      return URL.createObjectURL(new Blob([src], { type: 'text/javascript' }));
    };
    var map = document.createElement('script');
    map.type = 'importmap';
    map.textContent = JSON.stringify({ imports: {
      'three': url('src-three'),
      'three/addons/controls/OrbitControls.js': url('src-orbit')
    } });
    document.head.appendChild(map);
    var app = document.createElement('script');
    app.type = 'module';
    app.src = url('src-viewer');
    app.onerror = function () { fail('the viewer script could not be loaded.'); };
    document.body.appendChild(app);
  } catch (err) {
    fail('this browser cannot run the viewer (' + err.message + ').');
  }
})();
"""


_PAGE = """<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="appell.viz.animation.write_html">
<title>@@TITLE@@</title>
<link rel="icon" href="data:,">
<style>
@@CSS@@
</style>
</head>
<body>
<header><h1 id="title">@@TITLE@@</h1><span id="status">@@STATUS@@</span></header>
<main>
  <div id="view">
    <div id="end-banner" hidden>@@END_TEXT@@</div>
    <div id="webgl-msg" hidden></div>
    <div id="legend3d"></div>
  </div>
  <div id="side"><canvas id="plots" aria-label="time plots"></canvas></div>
</main>
<div id="controls">
  <button id="play" type="button" aria-pressed="false">Play</button>
  <input id="slider" type="range" min="0" max="0" step="1" value="0" aria-label="time">
  <span id="time">@@T0_TEXT@@</span>
  <label>speed <select id="speed">
    <option value="0.1">0.1×</option><option value="0.25">0.25×</option>
    <option value="0.5">0.5×</option><option value="1" selected>1×</option>
    <option value="2">2×</option><option value="4">4×</option>
  </select></label>
  <label><input id="follow" type="checkbox" checked> follow camera</label>
  <button id="reset-view" type="button">reset view</button>
</div>
<noscript>This viewer needs JavaScript.</noscript>
<script type="application/json" id="appell-data">@@DATA@@</script>
<script type="text/plain" id="src-three">@@THREE@@</script>
<script type="text/plain" id="src-orbit">@@ORBIT@@</script>
<script type="text/plain" id="src-viewer">@@VIEWER@@</script>
<script>@@BOOTSTRAP@@</script>
</body>
</html>
"""


def write_html(
    solution: Any,
    path: str | Path,
    *,
    model: Model | type[Model] | str | None = None,
    scene: Scene | None = None,
    params: Mapping[str, float] | None = None,
    fps: float = 60,
    decorations: Any = (),
) -> Path:
    """Write a self-contained, offline 3D animation of a run as one HTML file.

    The page draws every body of the model's :class:`~appell.models.geometry.Scene` as
    three.js meshes built from its primitives, the ground grid and the path of each traced
    point on the ground (for the unicycle: wheel, body, both flywheels and the contact
    point P, placed by eqs. 1-4, 8, 13, 30 of the seed paper); play/pause, a time slider,
    the playback speed, orbit/zoom (OrbitControls), a follow-camera toggle, and linked
    time plots of the model's reported states and inputs with a cursor at the current time
    (click or drag in the plots to seek). A run with status ``"fell"`` ends on the fall
    and shows ``FELL at t = ... s``. Without WebGL the plots still work and a message says
    why the 3D view is off.

    Parameters
    ----------
    solution : appell.simulate.Solution
        A run (``simulate(...)`` or ``Solution.load(path)``).
    path : str or Path
        Output file (conventionally ``.html``); parent folders are created.
    model : Model, Model subclass or str, optional
        The model to draw; default ``solution.meta["model"]`` resolved by the registry.
    scene : Scene, optional
        Draw this geometry instead of the model's (no model needed; ``params`` and
        ``meta["params"]`` are handed to its pose function).
    params : mapping, optional
        Parameter overrides to draw with; default the run's ``meta["params"]``.
    fps : float
        Frames per second of simulated time, in [1, 240]; the run is resampled to it.
    decorations : sequence of Decoration
        Static drawings added to the scene (e.g. a reference path and its cones,
        :func:`appell.maneuver.route_decorations`).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    appell.errors.InvalidInputError
        For a model that declares no geometry, a run without the states the geometry
        needs, or a bad ``fps``.
    """
    fps = _check_fps(fps, "html")
    clip = _prepare(solution, model=model, scene=scene, params=params, fps=fps)
    if decorations:
        import dataclasses

        clip = dataclasses.replace(clip, scene=clip.scene.with_decorations(*decorations))
    data = _viewer_data(clip)
    data["fps"] = fps
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False, ensure_ascii=False)
    payload = payload.replace("<", "\\u003c").replace(">", "\\u003e")
    parts = {
        "@@CSS@@": _asset("viewer.css"),
        "@@DATA@@": payload,
        "@@THREE@@": _raw_script(_asset("three.module.min.js"), "three.module.min.js"),
        "@@ORBIT@@": _raw_script(_asset("OrbitControls.js"), "OrbitControls.js"),
        "@@VIEWER@@": _raw_script(_asset("viewer.js"), "viewer.js"),
        "@@BOOTSTRAP@@": _BOOTSTRAP,
    }
    text_parts = {
        "@@TITLE@@": html.escape(clip.title),
        "@@STATUS@@": html.escape(data["status_line"]),
        "@@END_TEXT@@": html.escape(clip.end_text),
        "@@T0_TEXT@@": html.escape(f"t = {clip.t[0]:.3f} s"),
    }
    values = {**text_parts, **parts}
    # one pass over the template only: text from the run (a title, a status line, the data)
    # is never scanned again, so a placeholder inside it stays literal text
    page = _PLACEHOLDER.sub(lambda m: values[m.group(0)], _PAGE)
    missing = set(values) - set(_PLACEHOLDER.findall(_PAGE))
    if missing:  # pragma: no cover - template and keys are fixed
        raise RuntimeError(f"template placeholder {sorted(missing)[0]} missing")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, page)
    return out
