"""A run made ready to draw: the frames, the model and scene of a saved run, the poses and plots.

Shared by the offline web page (:mod:`appell.viz.viewer`) and the video export
(:mod:`appell.viz.video`): :func:`frame_times` resamples a run at the frame rate,
:func:`model_for` and :func:`scene_for` find what a saved run shows from its metadata, and
``_prepare`` computes the poses, traces, plot columns and slip markers of every frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from appell.errors import InvalidInputError
from appell.models.base import Model
from appell.models.geometry import Scene

__all__ = ["SLIP_COLOR", "frame_times", "model_for", "scene_for"]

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
