"""The lane-change study on Dask: success over (speed, torque limit[, lateral offset]).

:func:`lane_change_sweep` runs the scaled ISO 3888-1 lane change
(:func:`~appell.maneuver.routes.route`) with the compiled path follower over a grid of
cruise speeds, per-motor torque limits and initial lateral offsets of the contact point.
One Dask task per (speed, chunk of runs): it designs the
:class:`~appell.control.pathfollow.PathFollower` for that speed once and runs its runs as
one :func:`~appell.simulate.simulate_batch` call, the torque limits being the controller's
run-time gains. A run *succeeds* when it finishes (never falls) and its contact trace,
recomputed from the saved states (eq. 8), passes between the cones of every gate
(:func:`~appell.maneuver.routes.gates_passed`). Every row also carries the actuator use of
issue #13 (:func:`appell.sweep.actuator_row`: ``saturated_fraction_<input>`` and
``peak_<coordinate>_dot``), read from the samples every 0.01 s.

:func:`lane_change_study` is the shipped study (``appell study lane-change``): its default
grid, the results as Parquet and CSV, the success map and a summary; it resumes from the
rows of the tasks an interrupted call finished (``chunks/``). The sweep cannot be a
sweep file of :mod:`appell.sweep`: its axis ``cruise`` is a parameter of the route, not a
numeric scenario field, and its outcome (every gate passed) is a path metric; the study's
defaults are :data:`DEFAULT_GRID` (documented in ``docs/maneuver.md``).
"""

from __future__ import annotations

import json
import math
import numbers
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_open, atomic_write_text, remove_stale_temps
from appell.errors import InvalidInputError

__all__ = [
    "DEFAULT_GRID",
    "STUDIES",
    "LaneChangeStudy",
    "lane_change_chunk",
    "lane_change_figure",
    "lane_change_grid",
    "lane_change_study",
    "lane_change_sweep",
]

#: The study's grid: cruise speeds (m/s) and torque limits per motor (N m) from ``low`` to
#: ``high``, and lateral offsets of the contact point at the start (m, to the left) in
#: ``[-offset, offset]``; ``fine`` is the 1,000-run sweep (10 x 10 x 10).
DEFAULT_GRID: dict[str, Any] = {
    "speed": (2.0, 4.5),
    "torque_limit": (1.0, 8.0),
    "offset": 0.05,
    "coarse": {"n": 6, "offsets": 1},
    "fine": {"n": 10, "offsets": 10},
}


def lane_change_chunk(
    model_name: str,
    speed: float,
    torque_limits: Sequence[float],
    offsets: Sequence[float],
    dt: float = 1e-3,
    save_every: int = 10,
    flywheel_rate_limit: float | None = None,
    lanes: bool = True,
) -> list[dict[str, Any]]:
    """Run one speed's runs (every torque limit x offset) and return one row per run.

    Parameters
    ----------
    model_name : str
        Registry name of the model.
    speed : float
        Cruise speed of the route (m/s).
    torque_limits : sequence of float
        Torque limit of every motor (N m), one value per run group.
    offsets : sequence of float
        Initial lateral offsets of the contact point (m).
    dt : float
        Solver step (s).
    save_every : int
        Steps between saved samples (the gates and the actuator columns are read from them).
    flywheel_rate_limit : float, optional
        Top flywheel speed (rad/s) of the motors with a flywheel.
    lanes : bool
        Run the batch on the lane kernels (blocks of runs, saving the samples in the kernel) where
        they apply (:func:`~appell.simulate.simulate_batch`, ``lanes=True``); ``False`` runs
        the per-run kernels (the reference: the same rows, to ~1e-15 in the trajectories).

    Returns
    -------
    list of dict
        ``speed``, ``torque_limit``, ``offset``, ``status``, ``gates_passed``, ``n_gates``,
        ``success``, ``peak_torque`` and the actuator columns.
    """
    from appell.control.pathfollow import PathFollower, start_state
    from appell.maneuver.routes import gates_passed, route
    from appell.models.registry import create_model
    from appell.motion.trim import contact_point
    from appell.simulate import simulate_batch
    from appell.simulate.api import LANE_MIN_RUNS
    from appell.sweep import actuator_row

    model = create_model(model_name)
    rt = route("iso_lane_change", cruise=speed)
    ctrl = PathFollower(rt.path, rt.speed, flywheel_rate_limit=flywheel_rate_limit).bind(model)
    pairs = [(float(L), float(o)) for L in torque_limits for o in offsets]
    X0 = np.stack([start_state(model, rt.path, rt.speed.v_start, lateral=o) for _, o in pairs])
    G = np.array([[L] * model.n_inputs for L, _ in pairs])
    t_final = math.ceil((rt.speed.duration + 2.0) / (dt * save_every)) * dt * save_every
    res = simulate_batch(
        model, X0, t_final, dt, controller=ctrl, gains=G, save="all", save_every=save_every, memory_limit=math.inf,
        lanes=lanes and len(pairs) >= LANE_MIN_RUNS,
    )  # fmt: skip
    rows = []
    for i, (L, o) in enumerate(pairs):
        k = int(res.n_saved[i]) if res.n_saved is not None else 0
        x = res.x[i, :k] if res.x is not None else np.zeros((0, model.n_states))
        u = res.u[i, :k] if res.u is not None else np.zeros((0, model.n_inputs))
        status = str(res.status[i])
        passed = gates_passed(rt, *contact_point(model, x)) if k >= 2 else [False] * len(rt.gates)
        rows.append(
            {
                "speed": float(speed),
                "torque_limit": L,
                "offset": o,
                "status": status,
                "gates_passed": int(sum(passed)),
                "n_gates": len(passed),
                "success": bool(status == "finished" and all(passed)),
                "peak_torque": float(np.max(res.peak_abs_u[i])),
                **actuator_row(model, x, u, np.full(model.n_inputs, L)),
            }
        )
    return rows


def _check_values(name: str, values: Sequence[float], *, positive: bool) -> list[float]:
    out = []
    for v in values:
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise InvalidInputError(f"{name} value {v!r} is not a number; give numbers.") from None
        if not math.isfinite(f) or (positive and f <= 0):
            need = "positive finite numbers" if positive else "finite numbers"
            raise InvalidInputError(f"{name} value {v!r} is not allowed; give {need}.")
        out.append(f)
    if not out:
        raise InvalidInputError(f"{name} is empty; give at least one value.")
    return out


def lane_change_sweep(
    out: str | Path,
    speeds: Sequence[float],
    torque_limits: Sequence[float],
    offsets: Sequence[float] = (0.0,),
    *,
    model_name: str = "unicycle",
    scheduler: str | None = None,
    client: Any = None,
    n_workers: int | None = None,
    dt: float = 1e-3,
    chunk_size: int = 50,
    flywheel_rate_limit: float | None = None,
    progress: Any = False,
    fix: str = "",
) -> Any:
    """Lane-change success over (speed, torque limit[, lateral offset]) on Dask.

    Each finished task's rows are written at once to ``out/chunks/<key>.json`` (the key
    digests the task: model, speed, torque limits, offsets, ``dt``, flywheel rate limit);
    a second call on the same folder reuses them, so an interrupted study resumes where it
    stopped. A damaged or foreign chunk file is recomputed. Delete the folder to recompute
    after changing appell itself.

    Parameters
    ----------
    out : str or Path
        Folder for ``lane_change.parquet``/``.csv``, ``lane_change.png/.svg`` and
        ``summary.json``.
    speeds : sequence of float
        Cruise speeds (m/s) of the route (its flying start and end take the same speed).
    torque_limits : sequence of float
        Torque limit of every motor (N m).
    offsets : sequence of float
        Initial lateral offsets of the contact point (m, to the left).
    model_name : str
        Registry name of the model.
    scheduler : str, optional
        Address of a running Dask scheduler; with neither it nor ``client`` a local cluster
        (:func:`appell.sweep.local_cluster`, ``n_workers`` processes) is started and closed.
    client : distributed.Client, optional
    n_workers : int, optional
        Workers of the local cluster (default: the cores).
    dt : float
        Solver step (s).
    chunk_size : int
        Runs per task (a task designs its controller once).
    flywheel_rate_limit : float, optional
        Top flywheel speed (rad/s) of the motors with a flywheel.
    progress : bool or rich.console.Console
        A progress bar of the runs (``True``: on stderr); ``False`` for none.
    fix : str
        What the refusal of a study too large says to change (:func:`lane_change_study`
        names its ``grid`` and ``offsets``).

    Returns
    -------
    pandas.DataFrame
        One row per run: ``speed``, ``torque_limit``, ``offset``, ``status``,
        ``gates_passed``, ``n_gates``, ``success``, ``peak_torque``,
        ``saturated_fraction_<input>``, ``peak_<coordinate>_dot``; ``df.attrs["wall_s"]``
        is the time the runs took (cluster start included when it is started here),
        ``df.attrs["resumed_runs"]`` how many rows came from chunk files of an earlier call.

    Raises
    ------
    InvalidInputError
        A non-positive speed or torque limit, a non-finite offset, an empty grid, a bad
        ``chunk_size``; a study whose rows or one task's trajectories would not fit the memory
        budget, or with more than :data:`appell.sweep.spec.MAX_RUNS` runs (refused before
        anything runs, with the estimate).
    SweepError
        Another client is running a study in ``out`` (its pid is named), or ``out`` is a file.
    """
    import pandas as pd

    from appell.sweep.run import _cancel_outstanding, _sweep_lock, sweep_client
    from appell.sweep.spec import SweepError

    started = time.perf_counter()
    v_all = _check_values("speeds", speeds, positive=True)
    limits = _check_values("torque_limits", torque_limits, positive=True)
    offs = _check_values("offsets", offsets, positive=False)
    if flywheel_rate_limit is not None:
        _check_values("flywheel_rate_limit", [flywheel_rate_limit], positive=True)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, numbers.Integral) or chunk_size < 1:
        raise InvalidInputError(f"chunk_size={chunk_size!r}: give the runs per task as an integer >= 1.")
    chunk_size = int(chunk_size)
    dt = _check_values("dt", [dt], positive=True)[0]
    out = Path(out)
    _check_size(model_name, v_all, limits, offs, dt, chunk_size, fix or _SWEEP_FIX)
    per = max(1, chunk_size // max(1, len(offs)))
    tasks = [(v, limits[i : i + per]) for v in v_all for i in range(0, len(limits), per)]
    with _sweep_lock(out):
        chunks = out / CHUNK_DIR
        try:
            chunks.mkdir(exist_ok=True)
        except OSError as exc:
            raise SweepError(f"{chunks}: cannot create the folder of finished tasks ({exc.strerror or exc})") from None
        # left by a client killed mid-write (we hold the lock) (*.json.tmp<pid>: by an older appell)
        for stale in chunks.glob("*.json.tmp*"):
            stale.unlink(missing_ok=True)
        for folder in (out, chunks):
            remove_stale_temps(folder)
        keys = [_chunk_key(model_name, v, lims, offs, dt, flywheel_rate_limit) for v, lims in tasks]
        found = {k: _load_chunk(chunks, k, len(lims) * len(offs)) for k, (_, lims) in zip(keys, tasks)}
        todo = [(k, v, lims) for k, (v, lims) in zip(keys, tasks) if found[k] is None]
        resumed = sum(len(r) for r in found.values() if r is not None)
        if todo:
            from distributed import as_completed

            with sweep_client(scheduler, n_workers, client) as c, _progress(progress) as bar:
                task = bar.add_task("lane change", total=len(v_all) * len(limits) * len(offs), completed=resumed)
                futures = {
                    c.submit(lane_change_chunk, model_name, v, lims, offs, dt, 10, flywheel_rate_limit, pure=False): k
                    for k, v, lims in todo
                }
                try:
                    for fut in as_completed(futures, loop=c.loop):
                        rows_k = fut.result()
                        _store_chunk(chunks, futures[fut], rows_k)  # kept at once: an interrupted study resumes
                        found[futures[fut]] = rows_k
                        bar.advance(task, len(rows_k))
                except BaseException:
                    _cancel_outstanding(c, list(futures))  # Ctrl-C: no task runs on
                    raise
        rows = [r for k in keys for r in found[k] or ()]
        wall = time.perf_counter() - started
        df = pd.DataFrame(rows).sort_values(["speed", "torque_limit", "offset"]).reset_index(drop=True)
        with atomic_open(out / "lane_change.csv", newline="") as fh:
            df.to_csv(fh, index=False)
        with atomic_open(out / "lane_change.parquet", "wb") as fh:
            df.to_parquet(fh, index=False)
        summary = _summary(df, wall, resumed)
        atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
        lane_change_figure(df, out / "lane_change")
    df.attrs["wall_s"] = wall
    df.attrs["resumed_runs"] = resumed
    return df


_SWEEP_FIX = "use fewer speeds, torque_limits or offsets"

#: Memory a run of the study holds until its tables are written (its row as a dict, in the
#: DataFrame and while sorting: 1.35 kB measured, rounded up for the CSV and Parquet writers).
ROW_BYTES = 2000.0


def _check_size(
    model_name: str,
    speeds: Sequence[float],
    torque_limits: Sequence[float],
    offsets: Sequence[float],
    dt: float,
    chunk_size: int,
    fix: str,
) -> None:
    """Refuse a study too large before anything runs: its runs, its rows and one task's trajectories.

    The estimate (:func:`appell._validate.check_budget`): ``runs * ROW_BYTES`` for the rows,
    and for the largest task (``chunk_size // len(offsets)`` torque limits, at least one, times
    every offset) its saved samples every ``10 dt`` over the slowest speed's route.
    """
    from appell._validate import check_budget
    from appell.maneuver.routes import route
    from appell.models.registry import model_class
    from appell.sweep.spec import MAX_RUNS

    n_runs = float(len(speeds)) * len(torque_limits) * len(offsets)
    shape = f"{len(speeds)} speeds x {len(torque_limits)} torque limits x {len(offsets)} offsets"
    cls = model_class(model_name)
    t_final = route("iso_lane_change", cruise=min(speeds)).speed.duration + 2.0
    steps = n_runs * t_final / dt
    check_budget(
        f"the lane-change study ({shape}, {steps:.3g} solver steps)",
        n_runs,
        MAX_RUNS,
        "runs",
        fix,
        need=n_runs * ROW_BYTES,
    )
    per_task = min(max(1, chunk_size // len(offsets)), len(torque_limits)) * len(offsets)
    samples = t_final / (10 * dt) + 2
    need = per_task * samples * (len(cls.state_names) + len(cls.input_names) + 1) * 8.0
    check_budget(
        f"one task of the lane-change study ({per_task} runs of {samples:.3g} saved samples)",
        per_task,
        MAX_RUNS,
        "runs",
        f"{fix}, or a smaller chunk_size",
        need=need,
    )


#: Folder of the finished tasks' rows inside a study's output folder (one JSON file per task).
CHUNK_DIR = "chunks"
_CHUNK_FORMAT = "1"


def _chunk_key(
    model_name: str,
    speed: float,
    torque_limits: Sequence[float],
    offsets: Sequence[float],
    dt: float,
    flywheel_rate_limit: float | None,
) -> str:
    """Name of a task's chunk file: a digest of everything its rows depend on."""
    from appell.mechanics import cache

    # floats as floats (np.float64(1e-3), 80 and 80.0, -0.0 and 0.0 name the same task)
    def num(v: float) -> float:
        return float(v) + 0.0

    frl = None if flywheel_rate_limit is None else num(flywheel_rate_limit)
    parts = (model_name, num(speed), [num(v) for v in torque_limits], [num(v) for v in offsets], num(dt), frl)
    return cache.digest("appell-lane-change", _CHUNK_FORMAT, repr(parts))[:24]


def _load_chunk(folder: Path, key: str, n_rows: int) -> list[dict[str, Any]] | None:
    """The rows of a finished task, or ``None`` when its file is missing, damaged or not this task's."""
    try:
        data = json.loads((folder / f"{key}.json").read_text())
    except (OSError, ValueError):
        return None
    rows = data.get("rows") if isinstance(data, dict) and data.get("key") == key else None
    if not (isinstance(rows, list) and len(rows) == n_rows and all(isinstance(r, dict) for r in rows)):
        return None
    return rows


def _store_chunk(folder: Path, key: str, rows: list[dict[str, Any]]) -> None:
    """Write a task's rows atomically (a temporary file renamed over the chunk file)."""
    atomic_write_text(folder / f"{key}.json", json.dumps({"key": key, "rows": rows}) + "\n")


def _progress(progress: Any) -> Any:
    """A bar of the runs done (rich on a terminal, plain lines when piped), or nothing for ``False``/``None``."""
    from rich.console import Console

    from appell.progress import make_progress

    if progress is False or progress is None:
        return make_progress(None)
    return make_progress(progress if isinstance(progress, Console) else Console(stderr=True))


def _summary(df: Any, wall: float, resumed: int = 0) -> dict[str, Any]:
    """Counts of the outcomes, the actuator use and the headline of a lane-change sweep."""
    runs = len(df)
    ok = int(df["success"].sum()) if runs else 0
    fell = int((df["status"] == "fell").sum()) if runs else 0
    sat = {c.removeprefix("saturated_fraction_"): float(df[c].mean()) for c in df if c.startswith("saturated_")}
    peaks = {c: float(df[c].max()) for c in df if c.startswith("peak_") and c.endswith("_dot")}
    frac = ok / runs if runs else math.nan
    headline = (
        f"lane change: {runs} runs, {ok} pass every gate ({100 * frac:.1f} %), {fell} fell; {wall:.1f} s on the cluster"
    )
    if resumed:
        headline += f" ({resumed} runs kept from an earlier call)"
    return {
        "study": "lane-change",
        "runs": runs,
        "success": ok,
        "success_fraction": frac,
        "fell": fell,
        "status": {str(k): int(v) for k, v in df["status"].value_counts().items()},
        "speeds": sorted(float(v) for v in df["speed"].unique()),
        "torque_limits": sorted(float(v) for v in df["torque_limit"].unique()),
        "offsets": sorted(float(v) for v in df["offset"].unique()),
        "mean_saturated_fraction": sat,
        "max_peak_flywheel_rate": peaks,
        "wall_s": wall,
        "resumed_runs": resumed,
        "headline": headline,
    }


def lane_change_figure(df: Any, stem: str | Path) -> list[Path]:
    """Success map over (speed, torque limit): the fraction of runs passing every gate, and how many fell.

    Each cell's colour is the fraction of its runs (one per lateral offset) that finish and
    pass every gate; the number written in a cell is how many of its runs fell.

    Parameters
    ----------
    df : pandas.DataFrame
        The rows of the lane-change study (columns ``speed``, ``torque_limit``, ``success``,
        ``status``).
    stem : str or Path
        Path of the figure without suffix (``.png`` and ``.svg`` are written).
    """
    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    piv = df.pivot_table(index="torque_limit", columns="speed", values="success", aggfunc="mean")
    fell = (
        df.assign(f=(df["status"] == "fell").astype(int))
        .pivot_table(index="torque_limit", columns="speed", values="f", aggfunc="sum")
        .reindex(index=piv.index, columns=piv.columns)
        .to_numpy(dtype=float)
    )
    fig, ax = plt.subplots(figsize=(6.8, 4.9), constrained_layout=True)
    x = piv.columns.to_numpy(dtype=float)
    y = piv.index.to_numpy(dtype=float)
    mesh = ax.pcolormesh(x, y, piv.to_numpy(dtype=float), shading="nearest", cmap="RdYlGn", vmin=0, vmax=1)
    fig.colorbar(mesh, ax=ax, label="success fraction (finished, every gate passed)")
    for j, v in enumerate(x):
        for i, L in enumerate(y):
            if fell[i, j] > 0:
                ax.text(v, L, f"{int(fell[i, j])}", ha="center", va="center", fontsize=7, color="k")
    ax.set_xlabel("cruise speed (m/s)")
    ax.set_ylabel("torque limit per motor (N m)")
    n_off = df["offset"].nunique()
    n_fell = int((df["status"] == "fell").sum())
    ax.set_title(
        f"ISO 3888-1 lane change (scaled), path-following LQR: {len(df)} runs, "
        f"{int(df['success'].sum())} pass every gate, {n_fell} fell\n"
        f"{n_off} lateral offset(s) per cell; numbers: runs of the cell that fell",
        fontsize=9,
    )
    return save_figure(fig, Path(stem), svg=True)


@dataclass
class LaneChangeStudy:
    """What :func:`lane_change_study` produced (the attributes of the papers' ``StudyResult``).

    Attributes
    ----------
    name : str
        ``"lane-change"``.
    out : Path
        Output folder.
    data : dict of str to pandas.DataFrame
        ``{"runs": rows}``.
    figures : list of Path
    summary : dict
        The numbers of ``summary.json`` (``headline``: the one-line result).
    """

    name: str
    out: Path
    data: dict[str, Any] = field(default_factory=dict)
    figures: list[Path] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)


def lane_change_grid(
    *, fine: bool = False, grid: int | None = None, offsets: int | None = None
) -> dict[str, list[float]]:
    """The study's speeds, torque limits and offsets (:data:`DEFAULT_GRID`).

    Parameters
    ----------
    fine : bool
        The 1,000-run grid (10 speeds x 10 torque limits x 10 offsets).
    grid : int, optional
        Points of the speed and the torque-limit axes (at least 1).
    offsets : int, optional
        Lateral offsets per cell (at least 1; one offset is 0).

    Raises
    ------
    InvalidInputError
        A grid size below 1.
    """
    size = DEFAULT_GRID["fine" if fine else "coarse"]
    n = size["n"] if grid is None else grid
    k = size["offsets"] if offsets is None else offsets
    for name, value in (("grid", n), ("offsets", k)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InvalidInputError(f"{name}={value!r}: the lane-change grid needs an integer >= 1 points per axis.")
    from appell._validate import check_budget
    from appell.sweep.spec import MAX_RUNS

    runs = float(n) * n * k
    check_budget(
        f"the lane-change study ({n} speeds x {n} torque limits x {k} offsets)",
        runs,
        MAX_RUNS,
        "runs",
        _grid_fix(n, k),
        need=runs * ROW_BYTES,
    )
    half = float(DEFAULT_GRID["offset"])
    (v0, v1), (t0, t1) = DEFAULT_GRID["speed"], DEFAULT_GRID["torque_limit"]
    return {
        "speeds": np.linspace(float(v0), float(v1), int(n)).tolist(),
        "torque_limits": np.linspace(float(t0), float(t1), int(n)).tolist(),
        "offsets": np.linspace(-half, half, k).tolist() if k > 1 else [0.0],
    }


def lane_change_study(
    out: str | Path,
    *,
    fine: bool = False,
    grid: int | None = None,
    offsets: int | None = None,
    speeds: Sequence[float] | None = None,
    torque_limits: Sequence[float] | None = None,
    flywheel_rate_limit: float | None = None,
    scheduler: str | None = None,
    n_workers: int | None = None,
    client: Any = None,
    progress: Any = None,
    **options: Any,
) -> LaneChangeStudy:
    """The scaled ISO 3888-1 lane change over cruise speeds x torque limits x lateral offsets.

    :func:`lane_change_sweep` on the grid of :func:`lane_change_grid`; a run succeeds when it
    finishes and passes every gate.

    Parameters
    ----------
    out : str or Path
        Output folder: ``lane_change.parquet``/``.csv`` (one row per run),
        ``lane_change.png/.svg`` (the success map), ``summary.json``.
    fine : bool
        The 1,000-run grid.
    grid, offsets : int, optional
        Points per speed/torque axis and lateral offsets per cell (see :func:`lane_change_grid`).
    speeds, torque_limits : sequence of float, optional
        Explicit axes instead of the grid's.
    flywheel_rate_limit : float, optional
        Top flywheel speed (rad/s) of the balancing and steering motors.
    scheduler, n_workers, client
        Where to run (default: a local cluster on the cores).
    progress : bool or rich.console.Console
        A progress bar of the runs (``appell study`` passes its console); ``False`` for none.
    **options
        Passed to :func:`lane_change_sweep` (``dt``, ``chunk_size``, ``model_name``).

    Returns
    -------
    LaneChangeStudy
    """
    g = lane_change_grid(fine=fine, grid=grid, offsets=offsets)
    n_grid = len(g["speeds"])
    out = Path(out)
    df = lane_change_sweep(
        out,
        g["speeds"] if speeds is None else speeds,
        g["torque_limits"] if torque_limits is None else torque_limits,
        g["offsets"],
        scheduler=scheduler,
        client=client,
        n_workers=n_workers,
        flywheel_rate_limit=flywheel_rate_limit,
        progress=progress,
        fix=_grid_fix(n_grid, len(g["offsets"])) if speeds is None and torque_limits is None else _SWEEP_FIX,
        **options,
    )
    summary = json.loads((out / "summary.json").read_text())
    figures = [out / "lane_change.png", out / "lane_change.svg"]
    return LaneChangeStudy("lane-change", out, {"runs": df}, figures, summary)


def _grid_fix(grid: int, offsets: int) -> str:
    """What to change when the study's grid is too large: its ``grid`` and ``offsets``."""
    return f"use a smaller grid (--grid or grid=, now {grid}) or fewer offsets (--offsets or offsets=, now {offsets})"


#: The studies of this module by name (``appell study NAME``).
STUDIES: dict[str, Callable[..., LaneChangeStudy]] = {"lane-change": lane_change_study}
