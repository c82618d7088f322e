"""The video of a run: :func:`write_video` (GIF through Pillow, MP4 through ffmpeg).

The primitives of the model's scene drawn as wireframes with matplotlib (``mplot3d``),
resampled at the frame rate. matplotlib is imported only inside :func:`write_video`.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_path
from appell.errors import InvalidInputError
from appell.models.base import Model
from appell.models.geometry import Scene
from appell.viz.clip import _PALETTE, SLIP_COLOR, _check_fps, _Clip, _prepare

__all__ = ["VIDEO_FORMATS", "ffmpeg_path", "write_video"]

#: Formats :func:`write_video` writes.
VIDEO_FORMATS = ("gif", "mp4")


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
