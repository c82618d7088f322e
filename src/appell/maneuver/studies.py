"""Sweeps of path following on Dask: lane-change success over (speed, torque limit).

:func:`lane_change_sweep` runs the scaled ISO 3888-1 lane change
(:func:`~appell.maneuver.routes.route`) with the compiled path follower over a grid of
cruise speeds, per-motor torque limits and initial lateral offsets of the contact point.
One Dask task per (speed, chunk of runs): it designs the
:class:`~appell.control.pathfollow.PathFollower` for that speed once and runs its runs as
one :func:`~appell.simulate.simulate_batch` call, the torque limits being the controller's
run-time gains. A run *succeeds* when it finishes (never falls) and its contact trace,
recomputed from the saved states (eq. 8), passes between the cones of every gate
(:func:`~appell.maneuver.routes.gates_passed`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["lane_change_chunk", "lane_change_figure", "lane_change_sweep"]


def lane_change_chunk(
    model_name: str,
    speed: float,
    torque_limits: Sequence[float],
    offsets: Sequence[float],
    dt: float = 1e-3,
    save_every: int = 10,
) -> list[dict[str, Any]]:
    """Run one speed's runs (every torque limit x offset) and return one row per run."""
    from appell.control.pathfollow import PathFollower, start_state
    from appell.maneuver.routes import gates_passed, route
    from appell.maneuver.trim import contact_point
    from appell.models.registry import create_model
    from appell.simulate import simulate_batch

    model = create_model(model_name)
    rt = route("iso_lane_change", cruise=speed)
    ctrl = PathFollower(rt.path, rt.speed).bind(model)
    pairs = [(float(L), float(o)) for L in torque_limits for o in offsets]
    X0 = np.stack([start_state(model, rt.path, rt.speed.v_start, lateral=o) for _, o in pairs])
    G = np.array([[L] * model.n_inputs for L, _ in pairs])
    t_final = math.ceil((rt.speed.duration + 2.0) / (dt * save_every)) * dt * save_every
    res = simulate_batch(
        model, X0, t_final, dt, controller=ctrl, gains=G, save="all", save_every=save_every, memory_limit=math.inf
    )
    rows = []
    for i, (L, o) in enumerate(pairs):
        k = int(res.n_saved[i]) if res.n_saved is not None else 0
        x = res.x[i, :k] if res.x is not None else np.zeros((0, model.n_states))
        status = str(res.status[i])
        passed = gates_passed(rt, *contact_point(model, x)) if k >= 2 else [False] * len(rt.gates)
        u = res.peak_abs_u[i]
        rows.append(
            {
                "speed": float(speed),
                "torque_limit": L,
                "offset": o,
                "status": status,
                "gates_passed": int(sum(passed)),
                "n_gates": len(passed),
                "success": bool(status == "finished" and all(passed)),
                "peak_torque": float(np.max(u)),
            }
        )
    return rows


def lane_change_sweep(
    out: str | Path,
    speeds: Sequence[float],
    torque_limits: Sequence[float],
    offsets: Sequence[float] = (0.0,),
    *,
    model_name: str = "unicycle",
    scheduler: str | None = None,
    client: Any = None,
    dt: float = 1e-3,
    chunk_size: int = 50,
) -> Any:
    """Lane-change success over (speed, torque limit[, lateral offset]) on Dask.

    Parameters
    ----------
    out : str or Path
        Folder for ``lane_change.csv``, ``lane_change.png/.svg`` and ``summary.json``.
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
        (:func:`appell.sweep.local_cluster`) is started and closed.
    client : distributed.Client, optional
    dt : float
        Solver step (s).
    chunk_size : int
        Runs per task (a task designs its controller once).

    Returns
    -------
    pandas.DataFrame
        One row per run: ``speed``, ``torque_limit``, ``offset``, ``status``,
        ``gates_passed``, ``n_gates``, ``success``, ``peak_torque``.
    """
    import pandas as pd
    from distributed import Client

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    limits = [float(v) for v in torque_limits]
    offs = [float(v) for v in offsets]
    per = max(1, chunk_size // max(1, len(offs)))
    tasks = [(float(v), limits[i : i + per]) for v in speeds for i in range(0, len(limits), per)]
    own_cluster = None
    if client is None:
        if scheduler is None:
            from appell.sweep import local_cluster

            own_cluster = local_cluster()
            client = Client(own_cluster)
        else:
            client = Client(scheduler)
        own_client = True
    else:
        own_client = False
    try:
        futures = [client.submit(lane_change_chunk, model_name, v, lims, offs, dt, pure=False) for v, lims in tasks]
        rows = [r for f in futures for r in f.result()]
    finally:
        if own_client:
            client.close()
        if own_cluster is not None:
            own_cluster.close()
    df = pd.DataFrame(rows).sort_values(["speed", "torque_limit", "offset"]).reset_index(drop=True)
    df.to_csv(out / "lane_change.csv", index=False)
    summary = {
        "runs": len(df),
        "success_fraction": float(df["success"].mean()) if len(df) else math.nan,
        "status": {str(k): int(v) for k, v in df["status"].value_counts().items()},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lane_change_figure(df, out / "lane_change")
    return df


def lane_change_figure(df: Any, stem: str | Path) -> list[Path]:
    """Success fraction of the lane change over (speed, torque limit), the fraction of offsets."""
    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    piv = df.pivot_table(index="torque_limit", columns="speed", values="success", aggfunc="mean")
    fell = df.assign(f=df["status"] == "fell").pivot_table(index="torque_limit", columns="speed", values="f")
    fig, ax = plt.subplots(figsize=(6.4, 4.6), constrained_layout=True)
    x = piv.columns.to_numpy(dtype=float)
    y = piv.index.to_numpy(dtype=float)
    mesh = ax.pcolormesh(x, y, piv.to_numpy(dtype=float), shading="nearest", cmap="RdYlGn", vmin=0, vmax=1)
    fig.colorbar(mesh, ax=ax, label="success fraction (finished, every gate passed)")
    for j, v in enumerate(x):
        for i, L in enumerate(y):
            if fell.to_numpy()[i, j] > 0:
                ax.plot([v], [L], "kx", ms=5)
    ax.set_xlabel("cruise speed (m/s)")
    ax.set_ylabel("torque limit per motor (N m)")
    n_off = df["offset"].nunique()
    ax.set_title(
        f"ISO 3888-1 lane change (scaled), path-following LQR\n{len(df)} runs, "
        f"{n_off} offset(s) per cell; x: a run fell",
        fontsize=9,
    )
    return save_figure(fig, Path(stem), svg=True)
