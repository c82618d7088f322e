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
runs); ``--fine`` takes 8 x 8 points and 10 s runs. The grid is the shipped sweep
``tyre-friction`` (``appell sweep tyre-friction`` runs its full 101 x 101 map), run on Dask
in chunks, each one compiled batch (:func:`appell.simulate.simulate_batch`).
:func:`friction_point` is one run made with :func:`appell.simulate.simulate`, the
reference a row is checked against.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_open
from appell.errors import InvalidInputError
from appell.models.tyre_unicycle import SLIP_THRESHOLD

__all__ = [
    "DEFAULT_MUS",
    "DEFAULT_SPEEDS",
    "friction_point",
    "friction_study_result",
    "tyre_friction",
    "tyre_friction_figure",
    "tyre_friction_spec",
]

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


def tyre_friction_spec(
    mus: Sequence[float],
    speeds: Sequence[float],
    *,
    t_final: float = 3.0,
    dt: float = 2e-3,
    angle_deg: float = 15.0,
    law: str = "magic_formula",
    chunk_size: int | None = None,
) -> Any:
    """The shipped ``tyre-friction`` sweep on the grid ``mus x speeds`` (``tyre.mu``, ``operating_point.speed``).

    Parameters
    ----------
    mus, speeds : sequence of float
        Friction coefficients and forward speeds v* (m/s).
    t_final, dt : float
        Duration and RK4 step (s).
    angle_deg : float
        Initial theta0 = gamma0 = psi0 (deg).
    law : {"magic_formula", "linear"}
        The tyre law of the base scenario.
    chunk_size : int, optional
        Runs per Dask task (one compiled batch each); default a quarter of the runs, so a
        small map still spreads over a few workers.

    Returns
    -------
    appell.sweep.SweepSpec
    """
    from appell.sweep import Axis, load_sweep

    spec = load_sweep("tyre-friction")
    base = spec.base.model_dump()
    base["tyre"] = {"law": law, "mu": float(mus[0])}
    base["initial"] = {f"{n}_deg": float(angle_deg) for n in ("theta", "gamma", "psi")}
    base["solver"].update(dt=float(dt), t_final=float(t_final))
    n = len(mus) * len(speeds)
    return spec.with_overrides(
        base=base,
        axes={
            "tyre.mu": Axis(values=tuple(float(m) for m in mus)),
            "operating_point.speed": Axis(values=tuple(float(v) for v in speeds)),
        },
        chunk_size=chunk_size or max(1, math.ceil(n / 4)),
    )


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
    """Map of the peak friction use and of sliding over ``mu x v*``, as a sweep on Dask.

    The grid is the shipped ``tyre-friction`` sweep (:func:`tyre_friction_spec`) run by
    :func:`appell.sweep.run_sweep` into ``out/sweep``: each Dask task runs a chunk of the
    map as one compiled batch (:func:`appell.simulate.simulate_batch`; ``mu`` is a
    run-time parameter of the tyre model's kernel), and its rows carry the friction report
    of :func:`appell.scenario.tyre_summary`. Running again into the same folder resumes.

    Parameters
    ----------
    out : str or Path
        Output folder: ``rows.csv`` (and ``rows.parquet``), ``tyre_friction.png/.svg``,
        ``summary.json``, and the sweep folder ``sweep/``.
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
        Show the sweep's progress bar (on this console).

    Returns
    -------
    appell.papers.cao2024.studies.StudyResult
        ``data["rows"]`` (a DataFrame, one row per run, sorted by mu then speed),
        ``summary`` (grid, counts of runs that slid and fell, the headline).
    """
    from appell.sweep import load, run_sweep

    out = Path(out)
    mu_grid = _grid(mus, _FINE_MUS if fine and mus is None else DEFAULT_MUS, "mus", 2.0)
    v_grid = _grid(speeds, _FINE_SPEEDS if fine and speeds is None else DEFAULT_SPEEDS, "speeds", 20.0)
    duration = float(t_final if t_final is not None else (10.0 if fine else 3.0))
    # validated here: a bad dt or law is one line before any worker starts
    spec = tyre_friction_spec(mu_grid, v_grid, t_final=duration, dt=dt, angle_deg=angle_deg, law=law)
    run_sweep(spec, out / "sweep", scheduler=scheduler, n_workers=n_workers, client=client, progress=progress)
    df = _rows(load(out / "sweep", require_complete=True))
    return friction_study_result(df, out, mu_grid, v_grid, duration, angle_deg, law)


#: Columns of the study's rows (those of :func:`friction_point`), from the sweep's columns.
_ROW_COLUMNS = (
    "mu",
    "speed",
    "status",
    "fell",
    "t_end",
    "max_friction_use",
    "slip_fraction",
    "max_abs_slip_ratio",
    "max_abs_slip_angle",
    "min_normal_force",
    "threshold",
    "slipped",
    "slip_onset_time",
)


def _rows(sweep: Any) -> Any:
    """The study's table from the sweep's: grid columns renamed, ``fell`` added, sorted by mu then speed."""
    df = sweep.rename(columns={"tyre.mu": "mu", "operating_point.speed": "speed"})
    df["fell"] = df["status"] == "fell"
    df["threshold"] = SLIP_THRESHOLD
    df["slipped"] = df["slipped"].astype(bool)
    return df[list(_ROW_COLUMNS)].sort_values(["mu", "speed"]).reset_index(drop=True)


def tyre_friction_figure(df: Any, stem: Path, *, t_final: float, angle_deg: float) -> list[Path]:
    """Map of the peak friction use over (v*, mu); S: slid, X: fell.

    Parameters
    ----------
    df : pandas.DataFrame
        The rows of the sweep (columns ``mu``, ``speed``, the friction use and the status).
    stem : Path
        Path of the figure without suffix (``.png`` and ``.svg`` are written).
    t_final : float
        Duration of each run (s), for the title.
    angle_deg : float
        Initial theta0 = gamma0 = psi0 (deg), for the title.
    """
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


def friction_study_result(
    df: Any, out: Path, mu_grid: list[float], v_grid: list[float], duration: float, angle_deg: float, law: str
) -> Any:
    """Write the rows (CSV, Parquet), the map and ``summary.json`` of a friction study; its result.

    Parameters
    ----------
    df : pandas.DataFrame
        The rows of the sweep (one per run).
    out : Path
        Output folder.
    mu_grid : list of float
        Friction coefficients of the map.
    v_grid : list of float
        Forward speeds of the map (m/s).
    duration : float
        Duration of each run (s).
    angle_deg : float
        Initial theta0 = gamma0 = psi0 (deg).
    law : str
        Name of the tyre law.
    """
    from appell.papers.cao2024.studies import StudyResult, _write_summary

    with atomic_open(out / "rows.csv", newline="") as fh:
        df.to_csv(fh, index=False)
    try:
        with atomic_open(out / "rows.parquet", "wb") as fh:
            df.to_parquet(fh, index=False)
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
