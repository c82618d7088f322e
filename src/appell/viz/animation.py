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
"""

from __future__ import annotations

import html
import json
import math
import re
import shutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from appell._atomic import atomic_path, atomic_write_text
from appell.errors import InvalidInputError
from appell.models.base import Model
from appell.models.geometry import Scene, rotation_to_quaternion, sign_continuous

__all__ = ["VIDEO_FORMATS", "ffmpeg_path", "frame_times", "model_for", "scene_for", "write_html", "write_video"]

#: Formats :func:`write_video` writes.
VIDEO_FORMATS = ("gif", "mp4")

_PALETTE = ("#1f77b4", "#9467bd", "#17becf", "#d62728", "#2ca02c", "#ff7f0e", "#8c564b", "#e377c2", "#555555")
_MAX_PLOT_POINTS = 2000
_FPS_RANGE = {"html": (1.0, 240.0), "video": (1.0, 120.0)}


# ---------------------------------------------------------------- resampling
def frame_times(t: ArrayLike, fps: float) -> NDArray[np.float64]:
    """Times of the animation frames of a run saved at times ``t``.

    Frames are spaced ``1/fps`` from ``t[0]``; the run's last time is always the last frame
    (so a run that fell ends on the fall).

    Parameters
    ----------
    t : array_like, shape (K,)
        Saved times, non-decreasing.
    fps : float
        Frames per second (of simulated time at playback speed 1).

    Returns
    -------
    ndarray, shape (n,)
        ``n = floor((t[-1] - t[0]) fps) + 1``, plus one if ``t[-1]`` is not on the grid.

    Examples
    --------
    >>> frame_times([0.0, 0.5, 1.0], 10).size
    11
    >>> frame_times([0.0, 1.04], 10)[-2:].round(2).tolist()
    [1.0, 1.04]
    """
    ts = np.asarray(t, dtype=float)
    if ts.ndim != 1 or ts.size == 0:
        raise InvalidInputError(f"t must be a non-empty 1-D array of times; got shape {ts.shape}.")
    fps = float(fps)
    t0, t1 = float(ts[0]), float(ts[-1])
    span = t1 - t0
    n = int(math.floor(span * fps + 1e-9))
    times = t0 + np.arange(n + 1) / fps
    if t1 - times[-1] > 1e-9 * max(1.0, abs(t1)):
        times = np.append(times, t1)
    else:
        times[-1] = t1
    return times


def _check_fps(fps: Any, kind: str) -> float:
    lo, hi = _FPS_RANGE[kind]
    try:
        v = float(fps)
    except (TypeError, ValueError):
        raise InvalidInputError(f"fps={fps!r} is not a number (frames per second).") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise InvalidInputError(f"fps={fps!r} must lie in [{lo:g}, {hi:g}] frames per second.")
    return v


# ---------------------------------------------------------------- which model, which scene
def _check_solution(solution: Any) -> None:
    for attr in ("t", "x", "status"):
        if not hasattr(solution, attr):
            raise InvalidInputError(
                f"{type(solution).__name__} object is not a Solution (no {attr!r}); pass the "
                "result of appell.simulate.simulate or Solution.load(path)."
            )


def _meta(solution: Any) -> dict[str, Any]:
    meta = getattr(solution, "meta", None) or {}
    return dict(meta) if isinstance(meta, Mapping) else {}


def _class_by_name(name: str) -> type[Model]:
    """A model class from a registry name (``unicycle``) or a class name (``Unicycle``)."""
    from appell.models.registry import available_models, model_class

    try:
        return model_class(name)
    except InvalidInputError as first:
        for key in available_models():
            try:
                cls = model_class(key)
            except InvalidInputError:
                continue
            if name in (cls.__name__, cls.name) or name.lower() == cls.__name__.lower():
                return cls
        raise InvalidInputError(
            f"the run's model {name!r} is not a registered model ({first}); register it with "
            "appell.models.register(name, cls) or pass model=... to draw it."
        ) from None


def model_for(
    solution: Any, model: Model | type[Model] | str | None = None, params: Mapping[str, float] | None = None
) -> Model:
    """The model instance that produced a run, with the run's parameters.

    Parameters
    ----------
    solution : appell.simulate.Solution
        Its ``meta["model"]`` names the model (registry or class name) and
        ``meta["params"]`` holds the parameters (e.g. Table 2 of the seed paper).
    model : Model, Model subclass or str, optional
        Overrides ``meta["model"]``; an instance keeps its own parameters.
    params : mapping, optional
        Parameter overrides (SI units); unknown names are an error naming the valid ones.

    Returns
    -------
    Model

    Raises
    ------
    InvalidInputError
        When the run names no model and none is given, or the name is not registered.
    """
    meta = _meta(solution)
    if params is not None and not isinstance(params, Mapping):
        raise InvalidInputError(f"params={params!r} must be a mapping such as {{'R': 0.15}}.")
    if isinstance(model, Model):
        return type(model)(**{**model.params, **(params or {})}) if params else model
    if isinstance(model, type) and issubclass(model, Model):
        cls = model
    elif isinstance(model, str):
        cls = _class_by_name(model)
    elif model is None:
        name = meta.get("model")
        if not name:
            from appell.models.registry import available_models

            raise InvalidInputError(
                "the run does not say which model produced it (no meta['model']); pass model=NAME "
                f"(one of {', '.join(available_models())}), a Model, or scene=... to draw it."
            )
        cls = _class_by_name(str(name))
    else:
        raise InvalidInputError(f"model={model!r} is not a model, a model class or a registered model name.")
    names = {p.name for p in cls.parameters}
    stored = meta.get("params")
    values: dict[str, float] = {}
    if isinstance(stored, Mapping):
        values.update({k: v for k, v in stored.items() if k in names})
    values.update(params or {})
    return cls(**values)


def scene_for(
    solution: Any,
    *,
    model: Model | type[Model] | str | None = None,
    params: Mapping[str, float] | None = None,
) -> tuple[Scene, dict[str, float], Model]:
    """The viewer geometry of a run: its model's :meth:`~appell.models.base.Model.geometry`.

    Parameters
    ----------
    solution : appell.simulate.Solution
    model, params
        See :func:`model_for`.

    Returns
    -------
    scene : Scene
    params : dict of str to float
        The parameters the scene is placed with (the model's).
    model : Model

    Raises
    ------
    InvalidInputError
        ``model X declares no viewer geometry`` when ``geometry()`` returns ``None``.
    """
    m = model_for(solution, model, params)
    scene = m.geometry()
    if scene is None:
        raise InvalidInputError(
            f"model {m.name!r} ({type(m).__name__}) declares no viewer geometry: its geometry() returns None. "
            "Give the model a geometry() that returns an appell.models.geometry.Scene (see docs/viewer.md) "
            "to animate its runs."
        )
    if not isinstance(scene, Scene):
        raise InvalidInputError(
            f"model {m.name!r}: geometry() returned {type(scene).__name__}, not an appell.models.geometry.Scene."
        )
    return scene, dict(m.params), m


def _display(values: np.ndarray, unit: str) -> tuple[np.ndarray, str]:
    """Values and unit as plotted: angles in degrees, everything else as given."""
    if unit == "rad":
        return np.degrees(values), "deg"
    return values, unit


def _plot_columns(solution: Any, scene: Scene, model: Model | None) -> list[tuple[str, list[str]]]:
    """Panels of the time plots: (unit key, columns), generic over models.

    With a model: its :meth:`~appell.models.base.Model.reported_states` (non-cyclic ones and
    cyclic ones in separate panels), then its inputs, each grouped by unit. Without one:
    the scene's states, then the run's inputs.
    """
    have = set(getattr(solution, "state_names", ())) | set(getattr(solution, "input_names", ()))
    if model is not None:
        states = [s for s in model.reported_states() if s in have]
        groups = [
            [s for s in states if s not in model.cyclic_coordinates],
            [s for s in states if s in model.cyclic_coordinates],
            [u for u in model.input_names if u in have],
        ]
        unit = model.unit
    else:
        groups = [[s for s in scene.state_names if s in have], list(getattr(solution, "input_names", ()))]

        def unit(name: str) -> str:
            return ""

    panels: list[tuple[str, list[str]]] = []
    for cols in groups:
        by_unit: dict[str, list[str]] = {}
        for c in cols:
            by_unit.setdefault(unit(c), []).append(c)
        panels.extend((u, names) for u, names in by_unit.items())
    return panels


@dataclass(frozen=True)
class _Clip:
    """A run resampled for drawing: frames, poses, traces, plot series and how it ended."""

    t: NDArray[np.float64]  # frame times (n,)
    scene: Scene
    poses: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]  # at the frame times
    traces: dict[str, NDArray[np.float64]]
    params: dict[str, float]
    plot_t: NDArray[np.float64]  # times of the plot samples
    plot: dict[str, NDArray[np.float64]]  # column -> displayed values (angles in deg)
    panels: list[tuple[str, list[str]]]  # (displayed unit, columns)
    status: str
    message: str
    t_end: float
    title: str
    #: per frame: whether the contact slid since the previous frame (tyre models), else None
    slip: NDArray[np.bool_] | None = None

    @property
    def end_text(self) -> str:
        """Banner at the last frame: the fall (or the non-finite stop); empty otherwise."""
        if self.status == "fell":
            return f"FELL at t = {self.t_end:.3f} s"
        if self.status == "non-finite":
            return f"STOPPED (non-finite state) at t = {self.t_end:.3f} s"
        return ""

    @property
    def time_text_end(self) -> str:
        """Time read-out of the last frame (the run's exact final time)."""
        return f"t = {self.t_end:.3f} s"

    def size(self) -> float:
        """Characteristic size of the drawing (m): height span of the bodies plus their extent."""
        z = np.concatenate([pos[:1, 2] for pos, _ in self.poses.values()])
        return float(z.max() - z.min() + 2 * self.scene.extent())

    def target_z(self) -> float:
        """Height the camera looks at: the middle of the bodies' origins at the first frame."""
        z = np.concatenate([pos[:1, 2] for pos, _ in self.poses.values()])
        return float(0.5 * (z.max() + z.min()))


def _prepare(
    solution: Any,
    *,
    model: Model | type[Model] | str | None,
    scene: Scene | None,
    params: Mapping[str, float] | None,
    fps: float,
) -> _Clip:
    _check_solution(solution)
    meta = _meta(solution)
    m: Model | None
    if scene is not None:
        if not isinstance(scene, Scene):
            raise InvalidInputError(f"scene={scene!r} is not an appell.models.geometry.Scene.")
        m = model_for(solution, model, params) if model is not None else None
        p = dict(m.params) if m is not None else {**(meta.get("params") or {}), **(params or {})}
    else:
        scene, p, m = scene_for(solution, model=model, params=params)
    t = np.asarray(solution.t, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise InvalidInputError(f"the solution has no saved times (t has shape {t.shape}).")
    owner = f"model {m.name!r}" if m is not None else "scene"
    try:
        states = {name: np.asarray(solution[name], dtype=float) for name in scene.state_names}
    except KeyError as exc:
        raise InvalidInputError(
            f"the solution lacks a state the geometry of {owner} needs ({exc}); it needs {scene.state_names}."
        ) from None
    panels = _plot_columns(solution, scene, m)
    plotted = [c for _, cols in panels for c in cols]
    cols = {**states, **{c: np.asarray(solution[c], dtype=float) for c in plotted if c not in states}}
    finite = np.isfinite(t)
    for v in cols.values():
        finite &= np.isfinite(v)
    if not finite.any():
        raise InvalidInputError("the solution has no finite sample to animate.")
    keep = np.flatnonzero(finite)
    t = t[keep]
    cols = {k: v[keep] for k, v in cols.items()}
    if np.any(np.diff(t) < 0):
        raise InvalidInputError("the solution's times are not increasing; cannot animate it.")
    # frames: interpolate the (continuous, unwrapped) states at the frame times
    tf = frame_times(t, fps)
    if t.size == 1:
        x = np.column_stack([np.full(tf.shape, cols[name][0]) for name in scene.state_names])
    else:
        x = np.column_stack([np.interp(tf, t, cols[name]) for name in scene.state_names])
    poses = scene.poses(x, p)
    traces = scene.traces(x, p)
    slip = _slip_frames(solution, m, keep, t, tf)
    # plots: the saved samples themselves (strided to at most _MAX_PLOT_POINTS, last kept)
    stride = max(1, math.ceil(t.size / _MAX_PLOT_POINTS))
    idx = np.arange(0, t.size, stride)
    if idx[-1] != t.size - 1:
        idx = np.append(idx, t.size - 1)
    plot: dict[str, np.ndarray] = {}
    shown: list[tuple[str, list[str]]] = []
    for unit, names in panels:
        disp = unit
        for c in names:
            plot[c], disp = _display(cols[c][idx], unit)
        shown.append((disp, names))
    controller = str(meta.get("controller") or "")
    name = str(meta.get("model") or (type(m).__name__ if m is not None else "scene"))
    title = f"{name} run — " + (controller if controller not in ("", "None") else "open loop")
    return _Clip(
        t=tf,
        scene=scene,
        poses=poses,
        traces=traces,
        params=p,
        plot_t=t[idx],
        plot=plot,
        panels=shown,
        status=str(solution.status),
        message=str(getattr(solution, "message", "")),
        t_end=float(t[-1]),
        title=title,
        slip=slip,
    )


#: Colour of the contact trace where the tyre slides.
SLIP_COLOR = "#e8000b"


def _slip_frames(
    solution: Any, model: Model | None, keep: np.ndarray, t: np.ndarray, tf: np.ndarray
) -> NDArray[np.bool_] | None:
    """Per frame, whether any saved sample since the previous frame slid (the contact's ``slip_flags``).

    ``None`` for a model whose declared contact cannot slide (rolling without slipping,
    :mod:`appell.models.components`) or a run without the inputs the contact forces need.
    """
    if model is None:
        return None
    from appell.models.components import contact_of

    contact = contact_of(model)
    if not contact.can_slide:
        return None
    x = np.asarray(solution.x, dtype=float)
    u = np.asarray(getattr(solution, "u", np.zeros((len(x), 0))), dtype=float)
    if x.ndim != 2 or x.shape[1] != model.n_states or u.ndim != 2 or u.shape != (len(x), model.n_inputs):
        return None
    flags = np.asarray(contact.slip_flags(model, x[keep], u[keep]), dtype=bool)
    # samples in (tf[k-1], tf[k]] belong to frame k (frame 0: those up to tf[0])
    last = np.searchsorted(t, tf, side="right")
    count = np.concatenate([[0], np.cumsum(flags)])
    first = np.concatenate([[0], last[:-1]])
    return np.asarray(count[last] - count[first] > 0, dtype=bool)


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


# ---------------------------------------------------------------- video
def _video_format(path: Path, fmt: str | None) -> str:
    if fmt is None:
        suffix = path.suffix.lower().lstrip(".")
        if suffix not in VIDEO_FORMATS:
            raise InvalidInputError(
                f"cannot tell the video format from {str(path)!r}; use a .gif or .mp4 file "
                "name or pass fmt='gif' / fmt='mp4'."
            )
        return suffix
    f = str(fmt).lower().lstrip(".")
    if f not in VIDEO_FORMATS:
        raise InvalidInputError(f"fmt={fmt!r} is not a video format; choose 'gif' or 'mp4'.")
    return f


def _video_color(color: str) -> str:
    """Primitive colour on the white video background (near-white parts become grey)."""
    r, g, b = (int(color[i : i + 2], 16) for i in (1, 3, 5))
    return "#8a8a8a" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 225 else color


_LINE_WIDTH = {"torus": 2.4, "rod": 1.6, "box": 1.3, "cylinder": 1.0, "sphere": 1.2}


class _VideoScene:
    """matplotlib artists of one video frame, updated in place (no re-creation).

    Every primitive of every body is drawn as its outline polylines (body axes, from
    :meth:`appell.models.geometry.Primitive.outline`) moved by the body's pose.
    """

    GRID = 0.25  # ground grid spacing (m)

    def __init__(self, fig: Any, clip: _Clip) -> None:
        from matplotlib.colors import to_rgba
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        self.clip = clip
        scene = clip.scene
        # body-fixed polylines, moved to every frame at once: world[body] has shape (n, M, 3)
        self.lines: list[tuple[np.ndarray, np.ndarray]] = []  # (world points (n, M, 3), split offsets)
        colors: list[Any] = []
        widths: list[float] = []
        z_top = -np.inf
        for body in scene.bodies:
            pos, rot = clip.poses[body.name]
            outline = body.outline()
            pts = np.concatenate([line for line, _ in outline], axis=0)
            world = pos[:, None, :] + np.einsum("kij,mj->kmi", rot, pts)
            offsets = np.cumsum([len(line) for line, _ in outline])[:-1]
            self.lines.append((world, offsets))
            z_top = max(z_top, float(world[..., 2].max()))
            for _, prim in outline:
                colors.append(to_rgba(_video_color(prim.color), alpha=max(0.35, prim.opacity)))
                widths.append(_LINE_WIDTH.get(prim.kind, 1.2))
        size = clip.size()
        self.half = max(0.3, 0.6 * size)
        self.ground = scene.ground if scene.ground is not None else float(min(w[..., 2].min() for w, _ in self.lines))
        self.top = max(z_top, self.ground + 1e-3) + 0.05 * size
        ax = fig.add_axes((-0.05, -0.04, 0.66, 1.04), projection="3d")
        ax.set_axis_off()
        ax.set_box_aspect((1.0, 1.0, (self.top - self.ground) / (2 * self.half)), zoom=1.35)
        ax.view_init(elev=18, azim=-60)
        ax.set_zlim(self.ground, self.top)
        self.ax = ax
        self.follow = clip.poses[scene.follow][0]
        self.grid = Line3DCollection([], colors="#c3cbc3", linewidths=0.6)
        if scene.ground is not None:
            ax.add_collection3d(self.grid, autolim=False)
        self.traces = []
        for tp in scene.traced:
            (ln,) = ax.plot([0, 0], [0, 0], [0, 0], color=tp.color, lw=1.4)
            self.traces.append((ln, clip.traces[tp.name]))
        if clip.slip is not None and scene.traced:
            # the segments into slipping frames, drawn over the contact trace (as in the page)
            shown = clip.slip | np.append(clip.slip[1:], False)
            hot = clip.traces[scene.traced[0].name].copy()
            hot[~shown] = np.nan
            (ln,) = ax.plot([0, 0], [0, 0], [0, 0], color=SLIP_COLOR, lw=2.2)
            self.traces.append((ln, hot))
        self.parts = Line3DCollection([], colors=colors, linewidths=widths)
        ax.add_collection3d(self.parts, autolim=False)
        self.time_text = fig.text(0.02, 0.94, "", fontsize=11, weight="bold", family="monospace")
        self.banner = fig.text(
            0.29,
            0.86,
            clip.end_text,
            fontsize=13,
            weight="bold",
            color="white",
            ha="center",
            bbox={"facecolor": "#be1414", "edgecolor": "none", "pad": 4},
        )
        self.banner.set_visible(False)
        self.cursors = self._static_plots(fig)

    def _caption(self) -> str:
        scene = self.clip.scene
        if scene.caption:
            text = scene.caption
        else:
            text = " · ".join(b.label for b in scene.bodies)
        if scene.traced:
            text += " · traces: " + ", ".join(tp.name for tp in scene.traced)
            if self.clip.slip is not None:
                text += " (red where the tyre slides)"
        return text

    def _static_plots(self, fig: Any) -> list[Any]:
        """Draw the time plots once into an image on ``fig``; return the cursor lines.

        The plots never change, so they are rendered by a separate figure and pasted as
        pixels (``figimage``); each frame only moves the cursors. This keeps the per-frame
        cost to the 3D view (ticks and legends are the expensive part of a matplotlib draw).
        """
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D

        clip = self.clip
        panels = clip.panels
        n = len(panels)
        x0, w, y_top, y_bot, gap = 0.64, 0.34, 0.95, 0.09, 0.05
        hgt = (y_top - y_bot - gap * (n - 1)) / max(n, 1)
        t_lo, t_hi = float(clip.plot_t[0]), float(clip.plot_t[-1])
        if t_hi <= t_lo:
            t_hi = t_lo + 1.0
        bg = Figure(figsize=fig.get_size_inches(), dpi=fig.dpi)
        canvas = FigureCanvasAgg(bg)
        boxes = []
        k = 0
        for i, (unit, names) in enumerate(panels):
            box = (x0, y_top - (i + 1) * hgt - i * gap, w, hgt)
            boxes.append(box)
            pax = bg.add_axes(box)
            for col in names:
                pax.plot(clip.plot_t, clip.plot[col], color=_PALETTE[k % len(_PALETTE)], lw=1.1, label=col)
                k += 1
            pax.set_xlim(t_lo, t_hi)
            pax.set_ylabel(unit, fontsize=8)
            pax.tick_params(labelsize=7, length=2)
            pax.grid(True, lw=0.4, color="#e0e0e0")
            pax.legend(
                fontsize=6.5, loc="upper right", frameon=False, ncol=len(names), handlelength=1.2, columnspacing=0.8
            )
            if i < n - 1:
                pax.tick_params(labelbottom=False)
            else:
                pax.set_xlabel("t (s)", fontsize=8)
        bg.text(0.01, 0.015, self._caption(), fontsize=6.5, color="#444444")
        canvas.draw()
        pixels = np.asarray(canvas.buffer_rgba())
        # paste the right-hand plots and the bottom caption strip
        height_px, width_px = pixels.shape[:2]
        left = int(0.575 * width_px)
        strip = int(0.045 * height_px)
        fig.figimage(pixels[:, left:], xo=left, yo=0, origin="upper", zorder=1)
        fig.figimage(pixels[height_px - strip :, :left], xo=0, yo=0, origin="upper", zorder=1)
        self._cursor_map = (x0, w, t_lo, t_hi)
        cursors = []
        for bx, by, _bw, bh in boxes:
            ln = Line2D([bx, bx], [by, by + bh], transform=fig.transFigure, color="#e0115f", lw=1.1, zorder=2)
            fig.add_artist(ln)
            cursors.append(ln)
        return cursors

    def update(self, k: int) -> None:
        """Move every artist to frame ``k``."""
        half, s, z0 = self.half, self.GRID, self.ground
        cx, cy = float(self.follow[k, 0]), float(self.follow[k, 1])
        ax = self.ax
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
        xs = np.arange(math.ceil((cx - half) / s), math.floor((cx + half) / s) + 1) * s
        ys = np.arange(math.ceil((cy - half) / s), math.floor((cy + half) / s) + 1) * s
        segs = [[(x, cy - half, z0), (x, cy + half, z0)] for x in xs]
        segs += [[(cx - half, y, z0), (cx + half, y, z0)] for y in ys]
        self.grid.set_segments(segs)
        # traces so far, on the ground and inside the box only
        for ln, path in self.traces:
            trace = path[: k + 1].copy()
            trace[:, 2] = z0
            out = (np.abs(trace[:, 0] - cx) > half) | (np.abs(trace[:, 1] - cy) > half)
            trace[out] = np.nan
            if len(trace) == 1:
                trace = np.repeat(trace, 2, axis=0)
            ln.set_data_3d(trace[:, 0], trace[:, 1], trace[:, 2])
        segments: list[np.ndarray] = []
        for world, offsets in self.lines:
            segments.extend(np.split(world[k], offsets))
        self.parts.set_segments(segments)
        last = k == len(self.clip.t) - 1
        t = self.clip.t_end if last else float(self.clip.t[k])
        self.time_text.set_text(f"t = {t:.3f} s")
        self.banner.set_visible(bool(self.clip.end_text) and last)
        x0, w, t_lo, t_hi = self._cursor_map
        xf = x0 + w * (min(max(t, t_lo), t_hi) - t_lo) / (t_hi - t_lo)
        for c in self.cursors:
            c.set_xdata([xf, xf])


def ffmpeg_path() -> str | None:
    """The ffmpeg executable: on ``PATH``, else the one of the ``imageio-ffmpeg`` package."""
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except (RuntimeError, OSError):
        return None


def write_video(
    solution: Any,
    path: str | Path,
    *,
    model: Model | type[Model] | str | None = None,
    scene: Scene | None = None,
    params: Mapping[str, float] | None = None,
    fps: float = 20,
    fmt: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Render a run as a GIF (Pillow) or MP4 (ffmpeg) with matplotlib.

    Each frame shows a 3D view (mplot3d) that follows the scene's ``follow`` body — ground
    grid, the traces on the ground, and every primitive of every body as a wireframe in
    its colour — next to the time plots of the model's reported states and inputs with a
    cursor at the current time. A run that fell ends on a ``FELL at t = ... s`` banner.

    Parameters
    ----------
    solution : appell.simulate.Solution
    path : str or Path
        Output file; parent folders are created.
    model, scene, params
        As for :func:`write_html`.
    fps : float
        Frames per second of simulated time, in [1, 120]; one frame per ``1/fps`` s
        (see :func:`frame_times`).
    fmt : {"gif", "mp4"}, optional
        Default: from the suffix of ``path``. MP4 needs ``ffmpeg`` on ``PATH``.
    progress : callable, optional
        ``progress(done, total)`` after each frame (``appell animate`` shows a bar with it).

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    appell.errors.InvalidInputError
        For an unknown format, a bad ``fps``, MP4 without ffmpeg, or a model without geometry.
    """
    out = Path(path)
    kind = _video_format(out, fmt)
    fps = _check_fps(fps, "video")
    ffmpeg = ffmpeg_path() if kind == "mp4" else None
    if kind == "mp4" and ffmpeg is None:
        raise InvalidInputError(
            "MP4 export needs ffmpeg, which was not found on PATH. Install ffmpeg "
            "(e.g. apt-get install ffmpeg, or pip install imageio-ffmpeg) or write a GIF instead: "
            "`appell animate RUN --gif` or write_video(..., fmt='gif')."
        )
    clip = _prepare(solution, model=model, scene=scene, params=params, fps=fps)

    from matplotlib import animation
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 4.5), dpi=80)
    FigureCanvasAgg(fig)
    drawing = _VideoScene(fig, clip)
    if kind == "gif":
        writer: Any = animation.PillowWriter(fps=fps)  # type: ignore[arg-type]  # a float rate works
    else:
        import matplotlib

        matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])  # type: ignore[arg-type]
    out.parent.mkdir(parents=True, exist_ok=True)
    # write next to the target with the format's own suffix (the writers pick the container
    # from it), then move into place: no half-written file is left on failure
    with atomic_path(out, suffix=f".{kind}") as tmp:
        with writer.saving(fig, str(tmp), dpi=fig.dpi):
            n_frames = len(clip.t)
            for k in range(n_frames):
                drawing.update(k)
                writer.grab_frame()
                if progress is not None:
                    progress(k + 1, n_frames)
    return out
