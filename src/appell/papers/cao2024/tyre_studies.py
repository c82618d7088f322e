"""Table 3 set 3 on a slipping tyre over friction coefficient x speed, on Dask (issue #14).

The paper's PD law (72), designed for rolling without slipping (eqs. 10-11), is run on the
tyre-contact unicycle (:class:`appell.models.tyre_unicycle.TyreUnicycle`) from the set-3
initial tilt (theta0 = gamma0 = psi0 = 15 deg, eq. 73) at each grid point
``(mu, v*)``. Each run gives one row: the peak friction use
``sqrt(F_x^2 + F_y^2) / (mu N)``, whether and when the contact slid (friction use at or
above :data:`~appell.models.tyre_unicycle.SLIP_THRESHOLD`), the time fraction sliding,
the smallest normal force, and whether the body fell. The map shows the peak friction use
over the grid with the runs that slid or fell marked.

``appell study tyre-friction`` runs it with the small default grid (4 mu x 4 speeds, 3 s
runs); ``--fine`` takes 8 x 8 points and 10 s runs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from appell.errors import InvalidInputError

__all__ = ["DEFAULT_MUS", "DEFAULT_SPEEDS", "friction_point", "tyre_friction", "tyre_friction_figure"]

#: Friction coefficients of the default map: ice, packed snow, wet and dry asphalt.
DEFAULT_MUS = (0.1, 0.3, 0.5, 0.8)
#: Forward speeds v* (m/s) of the default map, around the paper's 5 m/s.
DEFAULT_SPEEDS = (3.0, 4.0, 5.0, 6.0)
_FINE_MUS = tuple(np.round(np.linspace(0.1, 0.8, 8), 3).tolist())
_FINE_SPEEDS = tuple(np.round(np.linspace(2.5, 7.5, 8), 3).tolist())


def friction_point(
    mu: float,
    speed: float,
    *,
    t_final: float = 3.0,
    dt: float = 2e-3,
    angle_deg: float = 15.0,
    law: str = "magic_formula",
    threshold: float | None = None,
) -> dict[str, Any]:
    """One run of the map: set 3 (``angle_deg``) at ``speed`` on a tyre of friction ``mu``.

    Parameters
    ----------
    mu : float
        Friction coefficient of the tyre law.
    speed : float
        Forward speed v* (m/s) of the initial state (eq. 73).
    t_final, dt : float
        Duration and RK4 step (s).
    angle_deg : float
        Initial theta0 = gamma0 = psi0 (deg).
    law : {"magic_formula", "linear"}
        The tyre law (:func:`appell.models.tyre.tyre_from_dict`).
    threshold : float, optional
        Friction use taken as sliding.

    Returns
    -------
    dict
        The row: ``mu``, ``speed``, ``status``, ``fell``, ``t_end``, and the friction
        report of :func:`appell.scenario.tyre_summary` (``max_friction_use``, ``slipped``,
        ``slip_onset_time`` (NaN when it never slid), ``slip_fraction``,
        ``min_normal_force``, ``max_abs_slip_ratio``, ``max_abs_slip_angle``).
    """
    from appell.scenario import Scenario, tyre_summary

    sc = Scenario.model_validate(
        {
            "model": {"name": "unicycle"},
            "tyre": {"law": law, "mu": float(mu)},
            "operating_point": {"speed": float(speed)},
            "initial": {f"{n}_deg": float(angle_deg) for n in ("theta", "gamma", "psi")},
            "controller": {"type": "pd"},
            "solver": {"method": "rk4", "dt": float(dt), "t_final": float(t_final)},
        }
    )
    model, x0, controller = sc.build()
    from appell.simulate import simulate

    sol = simulate(model, x0, t_final, dt, controller=controller, method="rk4", fall_angle=sc.fall_angle())
    rep = tyre_summary(model, sol, threshold)
    onset = rep.pop("slip_onset_time")
    return {
        "mu": float(mu),
        "speed": float(speed),
        "status": str(sol.status),
        "fell": sol.status == "fell",
        "t_end": float(sol.t[-1]),
        **{k: v for k, v in rep.items() if k not in ("law", "mu")},
        "slip_onset_time": math.nan if onset is None else float(onset),
    }


def _grid(values: Sequence[float] | None, default: Sequence[float], name: str, positive_max: float) -> list[float]:
    vals = list(default if values is None else values)
    if not vals:
        raise InvalidInputError(f"{name}: give at least one value.")
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v <= positive_max):
            raise InvalidInputError(f"{name}: {v!r} must be a number in (0, {positive_max:g}].")
    return sorted(float(v) for v in vals)


def tyre_friction(
    out: str | Path,
    *,
    fine: bool = False,
    mus: Sequence[float] | None = None,
    speeds: Sequence[float] | None = None,
    t_final: float | None = None,
    dt: float = 2e-3,
    angle_deg: float = 15.0,
    law: str = "magic_formula",
    scheduler: str | None = None,
    n_workers: int | None = None,
    client: Any = None,
    progress: Any = False,
) -> Any:
    """Map of the peak friction use and of sliding over ``mu x v*`` (one Dask task per run).

    Parameters
    ----------
    out : str or Path
        Output folder: ``rows.csv`` (and ``rows.parquet``), ``tyre_friction.png/.svg``,
        ``summary.json``.
    fine : bool
        8 x 8 grid and 10 s runs instead of the default 4 x 4 and 3 s.
    mus, speeds : sequence of float, optional
        The grid (friction coefficients in (0, 2], speeds in m/s in (0, 20]).
    t_final, dt : float
        Duration of each run (default 3 s, 10 s with ``fine``) and RK4 step (s).
    angle_deg : float
        Initial theta0 = gamma0 = psi0 (deg); 15 is Table 3 set 3.
    law : {"magic_formula", "linear"}
        Tyre law.
    scheduler : str, optional
        Dask scheduler address; default a local cluster.
    n_workers : int, optional
        Workers of the local cluster.
    client : distributed.Client, optional
        Use this client instead.
    progress : bool or rich.console.Console
        Print a line per finished run on this console.

    Returns
    -------
    appell.papers.cao2024.studies.StudyResult
        ``data["rows"]`` (a DataFrame, one row per run, sorted by mu then speed),
        ``summary`` (grid, counts of runs that slid and fell, the headline).
    """
    import pandas as pd

    from appell.papers.cao2024.studies import StudyResult, _write_summary
    from appell.sweep.run import sweep_client

    out = Path(out)
    mu_grid = _grid(mus, _FINE_MUS if fine and mus is None else DEFAULT_MUS, "mus", 2.0)
    v_grid = _grid(speeds, _FINE_SPEEDS if fine and speeds is None else DEFAULT_SPEEDS, "speeds", 20.0)
    duration = float(t_final if t_final is not None else (10.0 if fine else 3.0))
    points = [(m, v) for m in mu_grid for v in v_grid]
    options = {"t_final": duration, "dt": dt, "angle_deg": angle_deg, "law": law}
    from appell.scenario import Scenario

    # validate once here (a bad dt or law is one line before any worker starts)
    Scenario.model_validate(
        {
            "tyre": {"law": law, "mu": mu_grid[0]},
            "initial": {f"{n}_deg": float(angle_deg) for n in ("theta", "gamma", "psi")},
            "solver": {"dt": float(dt), "t_final": duration},
        }
    )
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    with sweep_client(scheduler, n_workers, client) as c:
        futures = [c.submit(friction_point, m, v, **options, pure=False) for m, v in points]
        for done, fut in enumerate(futures, start=1):  # in grid order (the client is not the default one)
            row = fut.result()
            rows.append(row)
            if progress:
                con = progress if hasattr(progress, "print") else None
                text = (
                    f"[{done}/{len(points)}] mu = {row['mu']:g}, v* = {row['speed']:g} m/s: "
                    f"peak friction use {row['max_friction_use']:.3f}, "
                    f"{'slid' if row['slipped'] else 'no slip'}, {row['status']}"
                )
                con.print(text, highlight=False) if con is not None else print(text)
    df = pd.DataFrame(rows).sort_values(["mu", "speed"]).reset_index(drop=True)
    df.to_csv(out / "rows.csv", index=False)
    try:
        df.to_parquet(out / "rows.parquet", index=False)
    except ImportError:  # pragma: no cover - pyarrow is a dependency of the sweeps
        pass
    figures = tyre_friction_figure(df, out / "tyre_friction", t_final=duration, angle_deg=angle_deg)
    n_slid, n_fell = int(df["slipped"].sum()), int(df["fell"].sum())
    slid_mus = sorted(set(df.loc[df["slipped"], "mu"].tolist()))
    headline = (
        f"{len(df)} runs over mu {mu_grid[0]:g}-{mu_grid[-1]:g} x v* {v_grid[0]:g}-{v_grid[-1]:g} m/s "
        f"({duration:g} s, {angle_deg:g} deg, PD (72)): {n_slid} slid"
        + (f" (mu = {', '.join(f'{m:g}' for m in slid_mus)})" if slid_mus else "")
        + f", {n_fell} fell; peak friction use {df['max_friction_use'].min():.3f}-{df['max_friction_use'].max():.3f}"
    )
    summary = {
        "study": "tyre-friction",
        "law": law,
        "mus": mu_grid,
        "speeds": v_grid,
        "t_final": duration,
        "angle_deg": angle_deg,
        "runs": len(df),
        "slipped": n_slid,
        "fell": n_fell,
        "headline": headline,
        "rows": json.loads(df.to_json(orient="records")),
    }
    _write_summary(out, summary)
    return StudyResult("tyre-friction", out, {"rows": df}, figures, summary)


def tyre_friction_figure(df: Any, stem: Path, *, t_final: float, angle_deg: float) -> list[Path]:
    """Map of the peak friction use over (v*, mu); S: slid, X: fell."""
    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    mus = np.array(sorted(df["mu"].unique()))
    speeds = np.array(sorted(df["speed"].unique()))
    use = np.full((len(mus), len(speeds)), np.nan)
    for r in df.itertuples():
        use[np.searchsorted(mus, r.mu), np.searchsorted(speeds, r.speed)] = r.max_friction_use
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    mesh = ax.pcolormesh(_edges(speeds), _edges(mus), use, cmap="viridis", vmin=0.0, vmax=1.0, shading="flat")
    fig.colorbar(mesh, ax=ax, label=r"peak friction use $\sqrt{F_x^2+F_y^2}/(\mu N)$")
    for r in df.itertuples():
        mark = "X" if r.fell else ("S" if r.slipped else "")
        if mark:
            ax.text(r.speed, r.mu, mark, ha="center", va="center", color="white", fontsize=12, fontweight="bold")
    ax.set_xlabel("forward speed v* (m/s)")
    ax.set_ylabel("friction coefficient mu")
    ax.set_title(f"Set-3 PD runs ({angle_deg:g} deg, {t_final:g} s) on a slipping tyre: S slid, X fell")
    return save_figure(fig, stem, svg=True)


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around centres ``c`` (a single centre gets a cell of width 10 % of it, at least 0.05)."""
    if len(c) == 1:
        h = max(0.05, 0.1 * abs(c[0]))
        return np.array([c[0] - h, c[0] + h])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])
