"""See it move: a simulated unicycle run as an offline 3D web page or as a video.

:func:`write_html` writes ONE self-contained HTML file: a three.js scene (vendored in
``appell/viz/assets`` and inlined, so the page fetches nothing from the network) with the
ground, the trace of the contact point, the wheel, the body and both flywheels, playback
controls and linked time plots of the tilt, pitch and yaw angles and the three motor
torques. :func:`write_video` renders the same motion with matplotlib (``mplot3d``) to a GIF
(Pillow) or an MP4 (ffmpeg). Poses come from :mod:`appell.viz.geometry` (eqs. 1-4, 8, 13, 30
of the seed paper); the run is resampled at the frame rate.

matplotlib is imported only inside :func:`write_video`.
"""

from __future__ import annotations

import html
import json
import math
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from appell.errors import InvalidInputError
from appell.viz.geometry import (
    GEOMETRY_STATES,
    UnicycleGeometry,
    resolve_params,
    unicycle_geometry,
)

__all__ = ["VIDEO_FORMATS", "ffmpeg_path", "frame_times", "write_html", "write_video"]

#: Formats :func:`write_video` writes.
VIDEO_FORMATS = ("gif", "mp4")

#: The time series shown next to the animation: (panel label, [(column, label, colour)]).
_PLOT_PANELS: tuple[tuple[str, str, tuple[tuple[str, str, str], ...]], ...] = (
    ("deg", "tilt, pitch (deg)", (("theta", "θ tilt", "#1f77b4"), ("gamma", "γ pitch", "#9467bd"))),
    ("deg", "yaw (deg)", (("psi", "ψ yaw", "#17becf"),)),
    (
        "N m",
        "torque (N m)",
        (("M_w", "M_w wheel", "#555555"), ("M_b", "M_b balance", "#d62728"), ("M_s", "M_s steer", "#2ca02c")),
    ),
)
_ANGLES = {"theta", "gamma", "psi"}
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


@dataclass(frozen=True)
class _Clip:
    """A run resampled for drawing: frames, poses, plot series and how it ended."""

    t: NDArray[np.float64]  # frame times (n,)
    geometry: UnicycleGeometry  # poses at the frame times
    params: dict[str, float]
    plot_t: NDArray[np.float64]  # times of the plot samples
    plot: dict[str, NDArray[np.float64]]  # column -> values (angles in deg)
    status: str
    message: str
    t_end: float
    title: str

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


def _prepare(solution: Any, params: Mapping[str, float] | None, fps: float) -> _Clip:
    for attr in ("t", "x", "status"):
        if not hasattr(solution, attr):
            raise InvalidInputError(
                f"{type(solution).__name__} object is not a Solution (no {attr!r}); pass the "
                "result of appell.simulate.simulate or Solution.load(path)."
            )
    p = resolve_params(solution, params)
    t = np.asarray(solution.t, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise InvalidInputError(f"the solution has no saved times (t has shape {t.shape}).")
    try:
        states = {name: np.asarray(solution[name], dtype=float) for name in GEOMETRY_STATES}
    except KeyError as exc:
        raise InvalidInputError(
            f"the solution lacks a state the animation needs ({exc}); a unicycle run has {GEOMETRY_STATES}."
        ) from None
    inputs: dict[str, np.ndarray] = {}
    for _, _, series in _PLOT_PANELS:
        for col, _, _ in series:
            if col not in states:
                try:
                    inputs[col] = np.asarray(solution[col], dtype=float)
                except KeyError:
                    continue
    cols = {**states, **inputs}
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
        at = {k: np.full(tf.shape, v[0]) for k, v in cols.items()}
    else:
        at = {k: np.interp(tf, t, v) for k, v in cols.items()}
    geom = unicycle_geometry(*(at[name] for name in GEOMETRY_STATES), R=p["R"], h=p["h"])
    # plots: the saved samples themselves (strided to at most _MAX_PLOT_POINTS, last kept)
    stride = max(1, math.ceil(t.size / _MAX_PLOT_POINTS))
    idx = np.arange(0, t.size, stride)
    if idx[-1] != t.size - 1:
        idx = np.append(idx, t.size - 1)
    plotted = {col for _, _, series in _PLOT_PANELS for col, _, _ in series}
    plot = {k: (np.degrees(v[idx]) if k in _ANGLES else v[idx]) for k, v in cols.items() if k in plotted}
    meta = getattr(solution, "meta", None) or {}
    meta = meta if isinstance(meta, Mapping) else {}
    controller = str(meta.get("controller") or "")
    model = str(meta.get("model") or "Unicycle")
    title = f"{model} run — " + (controller if controller not in ("", "None") else "open loop")
    return _Clip(
        t=tf,
        geometry=geom,
        params=p,
        plot_t=t[idx],
        plot=plot,
        status=str(solution.status),
        message=str(getattr(solution, "message", "")),
        t_end=float(t[-1]),
        title=title,
    )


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
    g = clip.geometry
    quats = g.quaternions()
    P = g.P
    pad = 2.0
    bounds = {
        "xmin": float(P[:, 0].min() - pad),
        "xmax": float(P[:, 0].max() + pad),
        "ymin": float(P[:, 1].min() - pad),
        "ymax": float(P[:, 1].max() + pad),
    }
    groups = []
    for _unit, label, series in _PLOT_PANELS:
        present = [
            {"name": col, "label": lab, "color": color, "values": _num(clip.plot[col], 4)}
            for col, lab, color in series
            if col in clip.plot
        ]
        if present:
            groups.append({"label": label, "series": present})
    status_line = clip.end_text or f"{clip.status}"
    if clip.message:
        status_line += f" — {clip.message}"
    return {
        "title": clip.title,
        "status": clip.status,
        "status_line": status_line,
        "end_text": clip.end_text,
        "t_end_text": clip.time_text_end,
        "fps": None,  # set by write_html
        "params": {k: clip.params[k] for k in ("R", "h", "r_b", "r_s")},
        "bounds": bounds,
        "frames": {
            "t": _num(clip.t, 6),
            "G": _num(g.G, 4),
            "B": _num(g.B, 4),
            "P": _num(P, 4),
            **{f"q_{name}": _num(q, 5) for name, q in quats.items()},
        },
        "plots": {"t": _num(clip.plot_t, 4), "groups": groups},
    }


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
    <div id="legend3d"><span style="background:#3a3a3a"></span>wheel<span
      style="background:#1d1d22"></span>body<span style="background:#f2c200"></span>B<span
      style="background:#d62728"></span>balancing flywheel<span
      style="background:#2ca02c"></span>steering flywheel<span
      style="background:#1f5fbf"></span>contact trace</div>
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
    params: Mapping[str, float] | None = None,
    fps: float = 60,
) -> Path:
    """Write a self-contained, offline 3D animation of a run as one HTML file.

    The page shows the ground grid, the trace of the contact point P, the rolling wheel
    (spokes and a red marked spoke, so rolling is visible), the body (fork, mast, mass
    centre B) and the balancing and steering flywheels (with marked diameters); play/pause,
    a time slider, the playback speed, orbit/zoom (OrbitControls), a follow-camera toggle,
    and linked time plots of theta, gamma, psi and the torques M_w, M_b, M_s with a cursor at
    the current time (click or drag in the plots to seek). A run with status ``"fell"``
    ends on the fall and shows ``FELL at t = ... s``. Without WebGL the plots still work
    and a message says why the 3D view is off.

    Parameters
    ----------
    solution : appell.simulate.Solution
        A unicycle run (``simulate(...)`` or ``Solution.load(path)``).
    path : str or Path
        Output file (conventionally ``.html``); parent folders are created.
    params : mapping, optional
        Sizes to draw with (``R``, ``h``, ``r_b``, ``r_s``); default: the run's
        ``meta["params"]``, then Table 2.
    fps : float
        Frames per second of simulated time, in [1, 240]; the run is resampled to it.

    Returns
    -------
    Path
        The written file.
    """
    fps = _check_fps(fps, "html")
    clip = _prepare(solution, params, fps)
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
    page = _PAGE
    for key, value in text_parts.items():
        page = page.replace(key, value)
    # the large raw parts last, one pass each, so their content is never re-scanned
    pieces = [page]
    for key, value in parts.items():
        head, sep, tail = pieces[-1].partition(key)
        if not sep:  # pragma: no cover - template and keys are fixed
            raise RuntimeError(f"template placeholder {key} missing")
        pieces[-1:] = [head, value, tail]
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("".join(pieces), encoding="utf-8")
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


def _circle(radius: float, axis: int, n: int = 40) -> np.ndarray:
    """Closed polygon of a circle about body axis ``axis`` (0=x, 1=y, 2=z), shape (n+1, 3)."""
    a = np.linspace(0.0, 2 * np.pi, n + 1)
    u, v = radius * np.cos(a), radius * np.sin(a)
    pts = np.zeros((n + 1, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    pts[:, i], pts[:, j] = u, v
    return pts


class _VideoScene:
    """matplotlib artists of one video frame, updated in place (no re-creation)."""

    HALF = 0.55  # half-width of the followed 3D box (m)
    GRID = 0.25  # ground grid spacing (m)

    def __init__(self, fig: Any, clip: _Clip) -> None:
        from mpl_toolkits.mplot3d.art3d import Line3DCollection

        self.clip = clip
        g = clip.geometry
        p = clip.params
        R, h, r_b, r_s = p["R"], p["h"], p["r_b"], p["r_s"]
        self.top = R + h + max(r_b, r_s) + 0.05
        ax = fig.add_axes((-0.05, -0.04, 0.66, 1.04), projection="3d")
        ax.set_axis_off()
        ax.set_box_aspect((1.0, 1.0, self.top / (2 * self.HALF)), zoom=1.35)
        ax.view_init(elev=18, azim=-60)
        ax.set_zlim(0.0, self.top)
        self.ax = ax
        # body-fixed point sets
        self.rim_w = _circle(R, 1)
        spokes = []
        for k in range(8):
            a = 2 * np.pi * k / 8
            spokes.append([[0.0, 0.0, 0.0], [-R * np.sin(a), 0.0, -R * np.cos(a)]])
        self.spokes_w = np.array(spokes[1:]).reshape(-1, 3)
        self.mark_w = np.array(spokes[0])
        self.rim_b = _circle(r_b, 0)
        self.bar_b = np.array([[0.0, -r_b, 0.0], [0.0, r_b, 0.0]])
        self.rim_s = _circle(r_s, 2)
        self.bar_s = np.array([[-r_s, 0.0, 0.0], [r_s, 0.0, 0.0]])
        self.body_pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, h + 0.2 * R]])
        self.P = g.P

        def line(color: str, lw: float, **kw: Any) -> Any:
            (ln,) = ax.plot([0, 0], [0, 0], [0, 0], color=color, lw=lw, **kw)
            return ln

        self.grid = Line3DCollection([], colors="#c3cbc3", linewidths=0.6)
        ax.add_collection3d(self.grid, autolim=False)
        self.trace = line("#1f5fbf", 1.4)
        self.wheel_rim = line("#3a3a3a", 2.6)
        self.wheel_spokes = Line3DCollection([], colors="#9a9a9a", linewidths=0.9)
        ax.add_collection3d(self.wheel_spokes, autolim=False)
        self.wheel_mark = line("#d81b1b", 2.4)
        self.body = line("#1d1d22", 4.0, solid_capstyle="round")
        self.com = line("#f2c200", 0, marker="o", markersize=5)
        self.bal_rim = line("#d62728", 1.8)
        self.bal_bar = line("#d62728", 2.2)
        self.steer_rim = line("#2ca02c", 1.8)
        self.steer_bar = line("#2ca02c", 2.2)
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
        panels = [(label, [s for s in series if s[0] in clip.plot]) for _u, label, series in _PLOT_PANELS]
        panels = [pn for pn in panels if pn[1]]
        n = len(panels)
        x0, w, y_top, y_bot, gap = 0.64, 0.34, 0.95, 0.09, 0.05
        hgt = (y_top - y_bot - gap * (n - 1)) / max(n, 1)
        t_lo, t_hi = float(clip.plot_t[0]), float(clip.plot_t[-1])
        if t_hi <= t_lo:
            t_hi = t_lo + 1.0
        bg = Figure(figsize=fig.get_size_inches(), dpi=fig.dpi)
        canvas = FigureCanvasAgg(bg)
        boxes = []
        for i, (label, series) in enumerate(panels):
            box = (x0, y_top - (i + 1) * hgt - i * gap, w, hgt)
            boxes.append(box)
            pax = bg.add_axes(box)
            for col, lab, color in series:
                pax.plot(clip.plot_t, clip.plot[col], color=color, lw=1.1, label=lab)
            pax.set_xlim(t_lo, t_hi)
            pax.set_ylabel(label, fontsize=8)
            pax.tick_params(labelsize=7, length=2)
            pax.grid(True, lw=0.4, color="#e0e0e0")
            pax.legend(
                fontsize=6.5, loc="upper right", frameon=False, ncol=len(series), handlelength=1.2, columnspacing=0.8
            )
            if i < n - 1:
                pax.tick_params(labelbottom=False)
            else:
                pax.set_xlabel("t (s)", fontsize=8)
        bg.text(
            0.01,
            0.015,
            "wheel: grey, red spoke · body: black, B yellow · flywheels: "
            "balancing red, steering green · contact trace: blue",
            fontsize=6.5,
            color="#444444",
        )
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

    def _world(self, rot: np.ndarray, centre: np.ndarray, pts: np.ndarray) -> np.ndarray:
        return centre + pts @ rot.T

    @staticmethod
    def _set(line: Any, pts: np.ndarray) -> None:
        line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])

    def update(self, k: int) -> None:
        """Move every artist to frame ``k``."""
        g = self.clip.geometry
        G, B = g.G[k], g.B[k]
        half, s = self.HALF, self.GRID
        cx, cy = float(G[0]), float(G[1])
        ax = self.ax
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
        xs = np.arange(math.ceil((cx - half) / s), math.floor((cx + half) / s) + 1) * s
        ys = np.arange(math.ceil((cy - half) / s), math.floor((cy + half) / s) + 1) * s
        segs = [[(x, cy - half, 0.0), (x, cy + half, 0.0)] for x in xs]
        segs += [[(cx - half, y, 0.0), (cx + half, y, 0.0)] for y in ys]
        self.grid.set_segments(segs)
        # trace of P so far, inside the box only
        i_now = int(np.searchsorted(self.clip.t, self.clip.t[k], side="right"))
        trace = self.P[:i_now].copy()
        out = (np.abs(trace[:, 0] - cx) > half) | (np.abs(trace[:, 1] - cy) > half)
        trace[out] = np.nan
        self._set(self.trace, trace if len(trace) > 1 else np.repeat(trace, 2, axis=0))
        wr = g.wheel[k]
        self._set(self.wheel_rim, self._world(wr, G, self.rim_w))
        sp = self._world(wr, G, self.spokes_w).reshape(-1, 2, 3)
        self.wheel_spokes.set_segments(list(sp))
        self._set(self.wheel_mark, self._world(wr, G, self.mark_w))
        self._set(self.body, self._world(g.body[k], G, self.body_pts))
        self._set(self.com, B[None, :])
        self._set(self.bal_rim, self._world(g.balance[k], B, self.rim_b))
        self._set(self.bal_bar, self._world(g.balance[k], B, self.bar_b))
        self._set(self.steer_rim, self._world(g.steer[k], B, self.rim_s))
        self._set(self.steer_bar, self._world(g.steer[k], B, self.bar_s))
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
    params: Mapping[str, float] | None = None,
    fps: float = 20,
    fmt: str | None = None,
) -> Path:
    """Render a run as a GIF (Pillow) or MP4 (ffmpeg) with matplotlib.

    Each frame shows a 3D view (mplot3d) that follows the wheel — ground grid, trace of
    the contact point, the wheel with spokes and a red marked spoke, the body, the mass
    centre B and both flywheels with a marked diameter — next to the time plots of theta,
    gamma, psi and the torques with a cursor at the current time. A run that fell ends on
    a ``FELL at t = ... s`` banner.

    Parameters
    ----------
    solution : appell.simulate.Solution
        A unicycle run.
    path : str or Path
        Output file; parent folders are created.
    params : mapping, optional
        Sizes to draw with; default the run's ``meta["params"]``, then Table 2.
    fps : float
        Frames per second of simulated time, in [1, 120]; one frame per ``1/fps`` s
        (see :func:`frame_times`).
    fmt : {"gif", "mp4"}, optional
        Default: from the suffix of ``path``. MP4 needs ``ffmpeg`` on ``PATH``.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    appell.errors.InvalidInputError
        For an unknown format, a bad ``fps``, or MP4 without ffmpeg.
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
    clip = _prepare(solution, params, fps)

    from matplotlib import animation
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 4.5), dpi=80)
    FigureCanvasAgg(fig)
    scene = _VideoScene(fig, clip)
    if kind == "gif":
        writer: Any = animation.PillowWriter(fps=fps)
    else:
        import matplotlib

        matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    out.parent.mkdir(parents=True, exist_ok=True)
    # write next to the target with the format's own suffix (the writers pick the container
    # from it), then move into place: no half-written file is left on failure
    tmp = out.with_name(f".{out.name}.partial.{kind}")
    try:
        with writer.saving(fig, str(tmp), dpi=fig.dpi):
            for k in range(len(clip.t)):
                scene.update(k)
                writer.grab_frame()
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
