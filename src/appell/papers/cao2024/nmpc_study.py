"""The NMPC against the linear laws under torque limits (issue #25, item 4: ``appell study nmpc-basin``).

Two comparisons on the unicycle, built on appell's public API:

* **Basin of attraction of straight running** at v* = 5 m/s under ``|M| <= torque_limit``
  (5 N m by default), over (theta0, gamma0) at psi0 = 0, for three controllers: the saturated
  PD law (72) (:class:`~appell.control.limits.Saturated` around :class:`~appell.control.PD`),
  the path follower's LQR (:class:`~appell.control.PathFollower` on a straight path at
  5 m/s, which clips its torques) and the :class:`~appell.control.NMPC` (RTI, 50 Hz, 1 s
  horizon, the limits as constraints). A run is *recovered* when it finishes upright and
  |theta|, |gamma|, |psi| stay below ``band_deg`` over its last second; the recovered
  *area* is the number of recovered grid points times the cell (deg^2).
* **The lane change under tightening torque limits**: the scaled ISO 3888-1 route at
  ``lane_speed`` for the path follower and the NMPC tracking the same path, success (finished,
  every gate passed) against the limit.

The NMPC runs at Python level (a solve per control sample on the reference solver, a few
seconds a run), so the grid is small by default: ``n = 7`` points per angle over
+-``angle_max_deg`` = 42 deg (14 deg apart; 49 runs a controller, about 6 minutes in all on
a loaded 2-core machine, most of it the NMPC's); ``fine=True`` takes 15. The runs are made
in this process (no Dask): ``scheduler`` and ``n_workers`` are refused.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_open, atomic_write_text
from appell.errors import InvalidInputError

__all__ = ["CONTROLLERS", "nmpc_basin"]

#: The basin's controllers, in the figure's order.
CONTROLLERS = ("saturated PD", "path follower LQR", "NMPC")

_SPEED = 5.0


def _basin_controllers(model: Any, limit: float, t_final: float) -> dict[str, Any]:
    from appell.control import NMPC, PD, PathFollower
    from appell.control.limits import Saturated
    from appell.motion.paths import Path as PathOf
    from appell.motion.paths import SpeedProfile
    from appell.motion.segments import Line

    # a straight path from the start, long enough for the run, at 5 m/s from the start on
    length = _SPEED * (t_final + 20.0) + 10.0
    line = PathOf([Line(length)])
    profile = SpeedProfile(length, _SPEED, 1.0, 1.0, v_start=_SPEED, v_end=_SPEED)
    return {
        "saturated PD": Saturated(PD(), torque_limit=limit),
        "path follower LQR": PathFollower(line, profile, torque_limit=limit),
        "NMPC": NMPC(model, 1.0, 50, 50.0, limits=limit, reference={"speed": _SPEED}),
    }


def _recovered(model: Any, sol: Any, t_final: float, band_deg: float) -> tuple[bool, float]:
    t, x = np.asarray(sol.t), np.asarray(sol.x)
    idx = [model.state_names.index(s) for s in ("theta", "gamma", "psi")]
    late = t >= t_final - 1.0 - 1e-9
    if sol.status != "finished" or not late.any():
        return False, math.nan
    peak = float(np.degrees(np.abs(x[late][:, idx]).max()))
    return bool(peak <= band_deg), peak


def _lane_rows(model: Any, speed: float, limits: tuple[float, ...]) -> list[dict[str, Any]]:
    from appell.control import NMPC, PathFollower
    from appell.control.pathfollow import start_state
    from appell.maneuver.routes import gates_passed, route
    from appell.motion.trim import contact_point
    from appell.simulate import simulate

    rt = route("iso_lane_change", cruise=speed)
    x0 = start_state(model, rt.path, rt.speed.v_start)
    t_final = math.ceil((rt.speed.duration + 2.0) / 0.01) * 0.01
    rows = []
    for limit in limits:
        for name in ("path follower", "NMPC"):
            if name == "NMPC":
                ctrl: Any = NMPC(model, 1.0, 50, 50.0, limits=limit, path=rt.path, speed=rt.speed)
            else:
                ctrl = PathFollower(rt.path, rt.speed, torque_limit=limit)
            sol = simulate(model, x0, t_final, 1e-3, ctrl, method="rk4", save_every=10)
            x = np.asarray(sol.x)
            passed = gates_passed(rt, *contact_point(model, x)) if len(x) >= 2 else [False] * len(rt.gates)
            rows.append(
                {
                    "controller": name,
                    "torque_limit": float(limit),
                    "status": sol.status,
                    "gates_passed": int(sum(passed)),
                    "n_gates": len(passed),
                    "success": bool(sol.status == "finished" and all(passed)),
                    "peak_torque": float(np.abs(np.asarray(sol.u)).max()) if len(x) else math.nan,
                }
            )
    return rows


def nmpc_basin(
    out: str | Path,
    *,
    fine: bool = False,
    n: int = 7,
    angle_max_deg: float = 42.0,
    t_final: float = 5.0,
    torque_limit: float = 5.0,
    band_deg: float = 1.0,
    lane_speed: float = 4.0,
    lane_limits: tuple[float, ...] = (8.0, 4.0, 2.0, 1.0, 0.5, 0.25, 0.12, 0.06),
    scheduler: str | None = None,
    n_workers: int | None = None,
    progress: Any = False,
) -> Any:
    """Basin of straight running under torque limits (saturated PD, path follower's LQR, NMPC) and the lane change.

    Parameters
    ----------
    out : str or Path
        Output folder: ``basin.csv``, ``lane_change.csv``, ``nmpc_basin.png/.svg``, ``table.md``,
        ``summary.json``.
    fine : bool
        15 points per angle instead of ``n``.
    n : int
        Points per angle of the (theta0, gamma0) grid (default 7: the NMPC runs are Python-level).
    angle_max_deg : float
        The grid spans +-this (deg).
    t_final : float
        Duration of each basin run (s).
    torque_limit : float
        Torque limit of every motor in the basin runs (N m).
    band_deg : float
        A run is recovered when |theta|, |gamma|, |psi| stay below this over its last second (deg).
    lane_speed : float
        Cruise speed of the lane change (m/s).
    lane_limits : tuple of float
        The tightening torque limits of the lane change (N m); empty: no lane change.
    scheduler, n_workers : optional
        Refused: the study runs in this process.
    progress : rich Console or bool
        Where to print one line per finished controller (``False``: nowhere).

    Returns
    -------
    StudyResult
        ``summary["basin"][controller]`` (``recovered``, ``runs``, ``area_deg2``),
        ``summary["lane_change"]`` (the rows) and ``summary["nmpc_basin_at_least_pd"]``.

    Raises
    ------
    InvalidInputError
        For a Dask option, or a grid, duration, band or limit out of range.
    """
    from appell.models.unicycle import Unicycle
    from appell.papers.cao2024.studies import StudyResult
    from appell.simulate import simulate

    if scheduler is not None or n_workers is not None:
        raise InvalidInputError(
            "the nmpc-basin study runs its (Python-level NMPC) runs in this process: leave --scheduler and "
            "--workers out."
        )
    n = 15 if fine else n
    if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= 101:
        raise InvalidInputError(f"nmpc-basin: n = {n!r} points per angle; give a whole number from 2 to 101.")
    for name, value, top in (
        ("angle_max_deg", angle_max_deg, 60.0),
        ("t_final", t_final, 60.0),
        ("torque_limit", torque_limit, 1e3),
        ("band_deg", band_deg, 45.0),
        ("lane_speed", lane_speed, 10.0),
    ):
        if not (isinstance(value, int | float) and math.isfinite(value) and 0 < value <= top):
            raise InvalidInputError(f"nmpc-basin: {name} = {value!r} must be positive and at most {top:g}.")
    if t_final < 1.0 or abs(t_final / 1e-3 - round(t_final / 1e-3)) > 1e-6:
        raise InvalidInputError(f"nmpc-basin: t_final = {t_final!r} s must be at least 1 s, a whole number of ms.")
    limits = tuple(float(v) for v in lane_limits)
    if any(not (math.isfinite(v) and v > 0) for v in limits):
        raise InvalidInputError(f"nmpc-basin: lane_limits = {lane_limits!r} must be positive torques (N m).")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = Unicycle()
    grid = np.linspace(-angle_max_deg, angle_max_deg, n)
    cell = (grid[1] - grid[0]) ** 2
    rows: list[dict[str, Any]] = []
    for name, ctrl in _basin_controllers(model, torque_limit, t_final).items():
        for th in grid:
            for ga in grid:
                x0 = model.initial_state(speed=_SPEED, theta=math.radians(th), gamma=math.radians(ga))
                sol = simulate(model, x0, t_final, 1e-3, ctrl, method="rk4", save_every=10)
                ok, peak = _recovered(model, sol, t_final, band_deg)
                rows.append(
                    {
                        "controller": name,
                        "theta0_deg": float(th),
                        "gamma0_deg": float(ga),
                        "status": sol.status,
                        "recovered": ok,
                        "peak_last_second_deg": peak,
                    }
                )
        if progress:
            done = [r for r in rows if r["controller"] == name]
            progress.print(f"{name}: {sum(r['recovered'] for r in done)} of {len(done)} runs recovered")
    lane = _lane_rows(model, lane_speed, limits) if limits else []
    summary = _summary(rows, lane, cell, n, angle_max_deg, torque_limit, t_final, band_deg, lane_speed)
    _write_csv(out / "basin.csv", rows)
    _write_csv(out / "lane_change.csv", lane)
    atomic_write_text(out / "table.md", _table(summary) + "\n")
    figures = _figure(rows, lane, grid, summary, out / "nmpc_basin")
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, default=float) + "\n")
    return StudyResult("nmpc-basin", out, {}, figures, summary)


def _summary(
    rows: list[dict[str, Any]],
    lane: list[dict[str, Any]],
    cell: float,
    n: int,
    angle_max: float,
    limit: float,
    t_final: float,
    band: float,
    lane_speed: float,
) -> dict[str, Any]:
    basin = {}
    for name in CONTROLLERS:
        mine = [r for r in rows if r["controller"] == name]
        k = sum(bool(r["recovered"]) for r in mine)
        basin[name] = {"runs": len(mine), "recovered": k, "fell": sum(r["status"] == "fell" for r in mine)}
        basin[name]["area_deg2"] = float(k * cell)
    lanes: dict[str, Any] = {}
    for r in lane:
        lanes.setdefault(r["controller"], {})[f"{r['torque_limit']:g}"] = bool(r["success"])
    tightest = {name: min((float(k) for k, ok in table.items() if ok), default=None) for name, table in lanes.items()}
    at_least = basin["NMPC"]["recovered"] >= basin["saturated PD"]["recovered"]
    headline = (
        f"recovered area under {limit:g} N m: "
        + ", ".join(f"{name} {basin[name]['area_deg2']:.0f} deg^2" for name in CONTROLLERS)
        + (
            "; lane change, tightest limit passed: "
            + ", ".join(f"{k} {v:g} N m" if v is not None else f"{k} none" for k, v in tightest.items())
            if lanes
            else ""
        )
    )
    return {
        "study": "nmpc-basin",
        "grid": {"n": n, "angle_max_deg": angle_max, "psi0_deg": 0.0, "cell_deg2": cell},
        "torque_limit": limit,
        "t_final": t_final,
        "band_deg": band,
        "basin": basin,
        "nmpc_basin_at_least_pd": bool(at_least),
        "lane_change": {"speed": lane_speed, "success": lanes, "tightest_limit_passed": tightest, "runs": lane},
        "headline": headline,
    }


def _table(summary: dict[str, Any]) -> str:
    g = summary["grid"]
    lines = [
        f"Basin of straight running at 5 m/s under |M| <= {summary['torque_limit']:g} N m, over (theta0, gamma0) in "
        f"+-{g['angle_max_deg']:g} deg ({g['n']} x {g['n']} runs of {summary['t_final']:g} s, psi0 = 0)",
        "",
        "| controller | recovered | fell | recovered area (deg^2) |",
        "| --- | --- | --- | --- |",
    ]
    for name, b in summary["basin"].items():
        lines.append(f"| {name} | {b['recovered']} / {b['runs']} | {b['fell']} | {b['area_deg2']:.0f} |")
    lane = summary["lane_change"]
    if lane["success"]:
        limits = sorted({r["torque_limit"] for r in lane["runs"]}, reverse=True)
        lines += ["", f"Lane change (ISO 3888-1 scaled) at {lane['speed']:g} m/s: every gate passed?", ""]
        lines.append("| controller | " + " | ".join(f"{v:g} N m" for v in limits) + " |")
        lines.append("| --- |" + " --- |" * len(limits))
        for name, table in lane["success"].items():
            lines.append(f"| {name} | " + " | ".join("yes" if table[f"{v:g}"] else "no" for v in limits) + " |")
    return "\n".join(lines)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    import csv

    with atomic_open(path, "w", newline="") as fh:
        if not rows:
            fh.write("")
            return
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _figure(
    rows: list[dict[str, Any]], lane: list[dict[str, Any]], grid: np.ndarray, summary: dict[str, Any], stem: Path
) -> list[Path]:
    from matplotlib.colors import ListedColormap

    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    panels = len(CONTROLLERS) + (1 if lane else 0)
    fig, axes = plt.subplots(1, panels, figsize=(4.3 * panels, 4.2), constrained_layout=True, squeeze=False)
    cmap = ListedColormap(["#2ca02c", "#d0d0d0", "#d62728"])
    step = grid[1] - grid[0]
    edges = np.concatenate([grid - step / 2, [grid[-1] + step / 2]])
    for ax, name in zip(axes[0], CONTROLLERS):
        code = np.zeros((len(grid), len(grid)))
        for r in rows:
            if r["controller"] != name:
                continue
            i = int(np.argmin(np.abs(grid - r["gamma0_deg"])))
            j = int(np.argmin(np.abs(grid - r["theta0_deg"])))
            code[i, j] = 0 if r["recovered"] else (2 if r["status"] == "fell" else 1)
        ax.pcolormesh(edges, edges, code, cmap=cmap, vmin=0, vmax=2)
        b = summary["basin"][name]
        ax.set_title(f"{name}\n{b['recovered']}/{b['runs']} recovered, {b['area_deg2']:.0f} deg²")
        ax.set_xlabel("θ0 (deg)")
        ax.set_ylabel("γ0 (deg)")
        ax.set_aspect("equal")
    if lane:
        ax = axes[0][-1]
        for name, marker in (("path follower", "o"), ("NMPC", "s")):
            mine = [r for r in lane if r["controller"] == name]
            ax.plot(
                [r["torque_limit"] for r in mine],
                [r["gates_passed"] / max(r["n_gates"], 1) for r in mine],
                marker=marker,
                label=name,
            )
        ax.set_xscale("log")
        ax.set_xlabel("torque limit (N m)")
        ax.set_ylabel("fraction of gates passed")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"lane change at {summary['lane_change']['speed']:g} m/s")
        ax.legend()
    fig.suptitle(
        f"Straight running under |M| ≤ {summary['torque_limit']:g} N m (green: recovered, grey: upright, red: fell)"
    )
    return save_figure(fig, stem, svg=True)
