"""The seed paper's studies on top of sweeps: stability map, basin of attraction, robustness.

Each study is a function ``study(out, ...)`` that runs one or more sweeps with
:func:`~appell.sweep.run_sweep` (resumable: running it again into the same folder computes
only what is missing), writes figures and a ``summary.json``, and returns a
:class:`StudyResult`. The defaults finish in a few minutes on a laptop; ``fine=True`` runs
the shipped sweep files (``appell/papers/cao2024/sweeps/*.toml``) unchanged, which are
sized for a cluster. Built only on appell's public API (:mod:`appell.sweep`,
:mod:`appell.analysis`, :mod:`appell.viz.figures`).

* :func:`stability_map` — open-loop eigenvalues over (v*, omega_b* = omega_s*), the
  generalization of Figs. 3–5, with the critical-speed curve of
  :func:`appell.analysis.critical_speed` overlaid.
* :func:`basin` — outcome of 20 s runs of the PD law (72) at v* = 5 m/s over
  (theta0, gamma0) at psi0 = 0 and over (theta0, psi0) at gamma0 = 0, with a direct check
  of the Table 3 sets.
* :func:`tyre_friction` — set 3 on the slipping-tyre unicycle (issue #14) over friction
  coefficient x speed: peak friction use, sliding and falls
  (:mod:`appell.papers.cao2024.tyre_studies`).
* :func:`robustness` — Monte Carlo over +-20 % uniform uncertainty of the Table 1
  parameters, from the Table 3 sets: success rate and worst cases.
* :func:`sample_rate` — the law sampled (issue #24) over (rate, delay samples, sensor-noise
  scale): success, settling time and the linear minimum rate
  (:mod:`appell.papers.cao2024.sampling_study`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np

from appell._atomic import atomic_open, atomic_write_text
from appell.errors import InvalidInputError
from appell.papers.cao2024.sampling_study import sample_rate
from appell.sweep import SweepSpec, load, load_sweep, run_sweep

__all__ = [
    "STUDIES",
    "TABLE3_SETS_DEG",
    "StudyResult",
    "basin",
    "basin_specs",
    "boundary",
    "robustness",
    "robustness_spec",
    "run_study",
    "sample_rate",
    "stability_map",
    "stability_map_spec",
    "success",
    "table3_spec",
    "tyre_friction",
]

#: Initial angles theta0 = gamma0 = psi0 (deg) of the paper's Table 3, sets 1-3.
TABLE3_SETS_DEG = (1.0, 8.0, 15.0)


@dataclass
class StudyResult:
    """What a study produced.

    Attributes
    ----------
    name : str
        ``"stability-map"``, ``"basin"`` or ``"robustness"``.
    out : Path
        Output folder (sweep datasets in sub-folders, figures, ``summary.json``).
    data : dict of str to pandas.DataFrame
        The sweeps' results by sub-folder name.
    figures : list of Path
    summary : dict
        The numbers written to ``summary.json``.
    """

    name: str
    out: Path
    data: dict[str, Any] = field(default_factory=dict)
    figures: list[Path] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)


def success(df: Any) -> Any:
    """Boolean Series: the run finished upright and settled within the band (``settle_time`` finite)."""
    return (df["status"] == "finished") & df["settle_time"].notna()


def _grid_override(spec: SweepSpec, nums: dict[str, int]) -> SweepSpec:
    axes = {}
    for path, axis in spec.axes.items():
        axes[path] = axis.model_copy(update={"num": nums[path]}) if path in nums else axis
    return spec.with_overrides(axes=axes)


def _write_summary(out: Path, summary: dict[str, Any]) -> Path:
    path = out / "summary.json"
    atomic_write_text(path, json.dumps(summary, indent=2, default=float) + "\n")
    return path


def _run(spec: SweepSpec, out: Path, options: dict[str, Any]) -> Any:
    run_sweep(spec, out, **options)
    return load(out, require_complete=True)


# ============================================================================ stability map
def stability_map_spec(*, fine: bool = False, n_speed: int = 201, n_omega: int = 51) -> SweepSpec:
    """The stability-map sweep: the shipped ``stability-map.toml`` (``fine``) or a coarser grid.

    Parameters
    ----------
    fine : bool, optional
        Return the shipped file (201 x 1001 points).
    n_speed, n_omega : int, optional
        Points of the coarse grid in speed and in the flywheel rate.
    """
    spec = load_sweep("stability-map")
    if fine:
        return spec
    return _grid_override(spec, {"operating_point.speed": n_speed, "operating_point.omega_b": n_omega})


def stability_map(
    out: str | Path,
    *,
    spec: SweepSpec | None = None,
    fine: bool = False,
    n_speed: int = 201,
    n_omega: int = 51,
    **options: Any,
) -> StudyResult:
    """Open-loop stability map over (v*, omega_b* = omega_s*) with the critical-speed curve.

    Parameters
    ----------
    out : str or Path
        Output folder: ``sweep/`` (the dataset), ``stability_map.png/.svg``,
        ``critical_speed.csv``, ``summary.json``.
    spec : SweepSpec, optional
        A ``kind = "linear"`` sweep whose axes are ``operating_point.omega_b`` (linked to
        ``omega_s``) and ``operating_point.speed``; :func:`stability_map_spec` by default.
    fine : bool
        Use the shipped file's grid (201 x 1001 points).
    n_speed, n_omega : int
        Grid of the default (coarse) map.
    **options
        Passed to :func:`~appell.sweep.run_sweep` (``scheduler``, ``n_workers``, ``progress``).

    Returns
    -------
    StudyResult
        ``summary["boundary"]`` lists, per flywheel rate, the critical speed and the grid
        speeds that bracket the last unstable-to-stable change of the tilt pair.
    """
    from appell.analysis import critical_speed
    from appell.models.unicycle import Unicycle

    out = Path(out)
    spec = spec or stability_map_spec(fine=fine, n_speed=n_speed, n_omega=n_omega)
    df = _run(spec, out / "sweep", options)
    model = Unicycle(**spec.base.model.params())
    bounds = boundary(df)
    omegas = np.array(sorted(df["operating_point.omega_b"].unique()))
    # the curve on the grid's rates and midway between them
    fine_omegas = np.linspace(omegas[0], omegas[-1], max(41, 2 * len(omegas) - 1))
    vcr = np.array([critical_speed(model, w, w) for w in fine_omegas])
    known = dict(zip(fine_omegas.tolist(), vcr.tolist()))
    rows = []
    for w, (lo, hi) in bounds.items():
        v = known[w] if w in known else critical_speed(model, w, w)
        rows.append({"omega": w, "critical_speed": v, "grid_below": lo, "grid_above": hi})
    with atomic_open(out / "critical_speed.csv") as fh:
        np.savetxt(
            fh,
            np.column_stack([fine_omegas, vcr]),
            delimiter=",",
            header="omega_b=omega_s [rad/s],v_cr [m/s]",
            comments="",
        )
    figures = _stability_figure(df, fine_omegas, vcr, out / "stability_map")
    summary = {
        "study": "stability-map",
        "points": len(df),
        "speeds": [float(df["operating_point.speed"].min()), float(df["operating_point.speed"].max())],
        "omegas": [float(omegas[0]), float(omegas[-1])],
        "critical_speed_at": {f"{w:g}": float(critical_speed(model, w, w)) for w in (0.0, 30.0, 100.0)},
        "boundary": rows,
    }
    _write_summary(out, summary)
    return StudyResult("stability-map", out, {"sweep": df}, figures, summary)


def boundary(df: Any) -> dict[float, tuple[float, float]]:
    """Per flywheel rate, the grid speeds around the last change of the tilt pair to stable.

    Returns ``{omega: (v_below, v_above)}``: the largest grid speed at which the tilt pair
    is unstable and the next grid speed (``(nan, v_min)`` when it is stable at every grid
    speed). :func:`~appell.analysis.critical_speed` lies in ``(v_below, v_above]``.
    """
    out: dict[float, tuple[float, float]] = {}
    for w, g in df.groupby("operating_point.omega_b"):
        g = g.sort_values("operating_point.speed")
        v = g["operating_point.speed"].to_numpy()
        stable = g["tilt_stable"].to_numpy(dtype=bool)
        unstable = np.nonzero(~stable)[0]
        if len(unstable) == 0:
            out[float(w)] = (math.nan, float(v[0]))
        elif unstable[-1] == len(v) - 1:
            out[float(w)] = (float(v[-1]), math.inf)
        else:
            out[float(w)] = (float(v[unstable[-1]]), float(v[unstable[-1] + 1]))
    return out


def _stability_figure(df: Any, omegas: np.ndarray, vcr: np.ndarray, stem: Path) -> list[Path]:
    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    piv = df.pivot_table(index="operating_point.omega_b", columns="operating_point.speed", values="tilt_max_re")
    v = piv.columns.to_numpy(dtype=float)
    w = piv.index.to_numpy(dtype=float)
    re = piv.to_numpy(dtype=float)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12.5, 4.6), constrained_layout=True)
    lim = float(np.nanmax(np.abs(re))) or 1.0
    mesh = ax1.pcolormesh(v, w, re, shading="nearest", cmap="RdBu_r", vmin=-lim, vmax=lim)
    fig.colorbar(mesh, ax=ax1, label="tilt: Re of the 2nd most unstable root [1/s]")
    stable = df.pivot_table(index="operating_point.omega_b", columns="operating_point.speed", values="tilt_stable")
    if len(v) > 1 and len(w) > 1:
        ax1.contour(v, w, stable.to_numpy(dtype=float), levels=[0.5], colors="k", linewidths=0.8)
    ax1.plot(vcr, omegas, color="gold", lw=2.0, ls="--", label="$v^*_{cr}$ (critical_speed)")
    for wp, vp in ((0.0, 1.51), (30.0, 1.34), (100.0, 0.0)):
        if w[0] <= wp <= w[-1]:
            ax1.plot([vp], [wp], "o", mfc="none", mec="k", ms=7)
    ax1.set_xlabel("$v^*$ [m/s]")
    ax1.set_ylabel("$\\omega_b^* = \\omega_s^*$ [rad/s]")
    ax1.set_title("(a) tilt pair: unstable (red) / stable (blue); o: paper's values")
    ax1.legend(loc="upper right", fontsize=8)
    nu = df.pivot_table(index="operating_point.omega_b", columns="operating_point.speed", values="n_unstable")
    top = max(2, int(np.nanmax(nu.to_numpy(dtype=float))))
    mesh2 = ax2.pcolormesh(
        v, w, nu.to_numpy(dtype=float), shading="nearest", cmap=plt.get_cmap("Reds", top + 1), vmin=-0.5, vmax=top + 0.5
    )
    fig.colorbar(mesh2, ax=ax2, label="unstable open-loop eigenvalues", ticks=range(top + 1))
    ax2.plot(vcr, omegas, color="gold", lw=1.5, ls="--")
    ax2.set_xlabel("$v^*$ [m/s]")
    ax2.set_ylabel("$\\omega_b^* = \\omega_s^*$ [rad/s]")
    ax2.set_title("(b) number of unstable eigenvalues (no mode labels)")
    fig.suptitle("Open-loop stability of straight running (generalizes Figs. 3–5); pitch is always unstable")
    return save_figure(fig, stem, svg=True)


# ============================================================================ basin
def basin_specs(*, fine: bool = False, n: int = 41, t_final: float = 20.0) -> dict[str, SweepSpec]:
    """The basin sweeps ``theta-gamma`` (psi0 = 0) and ``theta-psi`` (gamma0 = 0).

    ``fine`` returns the shipped files; otherwise ``n`` points per axis and ``t_final``.

    Parameters
    ----------
    fine : bool, optional
        Return the shipped files' grids.
    n : int, optional
        Points per axis of the coarse grids.
    t_final : float, optional
        Duration of each run of the coarse grids (s).
    """
    out = {}
    for key in ("theta-gamma", "theta-psi"):
        spec = load_sweep(f"basin-{key}")
        if not fine:
            spec = _grid_override(spec, {p: n for p in spec.axes})
            if t_final != spec.base.solver.t_final:
                solver = spec.base.solver.model_copy(update={"t_final": float(t_final)})
                spec = spec.with_overrides(base=spec.base.model_copy(update={"solver": solver}))
        out[key] = spec
    return out


def table3_spec(base: SweepSpec) -> SweepSpec:
    """The three Table 3 sets (theta0 = gamma0 = psi0 = 1, 8, 15 deg) on the basin's base scenario."""
    return base.with_overrides(
        name="table3",
        axes={"initial.theta_deg": {"values": TABLE3_SETS_DEG, "link": ["initial.gamma_deg", "initial.psi_deg"]}},
        samples=None,
        chunk_size=len(TABLE3_SETS_DEG),
    )


def basin(
    out: str | Path,
    *,
    specs: dict[str, SweepSpec] | None = None,
    fine: bool = False,
    n: int = 41,
    t_final: float = 20.0,
    torque_limit: float | None = None,
    flywheel_rate_limit: float | None = None,
    **options: Any,
) -> StudyResult:
    """Basin of attraction of the PD law (72) at v* = 5 m/s over (theta0, gamma0) and (theta0, psi0).

    With ``torque_limit`` (N m per motor) and ``flywheel_rate_limit`` (rad/s) the runs use
    the actuators as they are (issue #13, :class:`appell.control.limits.Saturated`): the
    basin is then a real region of attraction, bounded by runs that fall;
    ``summary["maps"][key]["recovered"]``/``["fell"]`` count both outcomes.

    A run is a *success* when it finishes (never reaches the fall angle, stays finite)
    and ends settled: |theta|, |gamma| and |psi| stay within ``settle_band_deg`` from
    ``settle_time`` on.

    Parameters
    ----------
    out : str or Path
        Output folder: ``theta-gamma/``, ``theta-psi/``, ``table3/`` (datasets),
        ``basin.png/.svg``, ``summary.json``.
    specs : dict, optional
        Sweeps by name (``"theta-gamma"``, ``"theta-psi"``); :func:`basin_specs` by default.
    fine : bool
        Use the shipped files (0.5 degree grids).
    n : int
        Points per axis of the default grids (-78..78 deg; psi -180..180 deg).
    t_final : float
        Duration of each run (s) of the default grids.
    torque_limit : float, optional
        Torque saturation of every motor (N m); ``None``: not limited.
    flywheel_rate_limit : float, optional
        Top flywheel speed relative to the body (rad/s); ``None``: not limited.
    **options
        Passed to :func:`~appell.sweep.run_sweep`.

    Returns
    -------
    StudyResult
        ``summary["table3"]`` gives the outcome of each Table 3 set (direct runs with
        psi0) and ``summary["maps"]`` the success fraction of each map.
    """
    out = Path(out)
    specs = specs or basin_specs(fine=fine, n=n, t_final=t_final)
    limits = {"torque_Nm": torque_limit, "flywheel_rate": flywheel_rate_limit}
    if torque_limit is not None or flywheel_rate_limit is not None:
        specs = {key: _with_limits(spec, limits) for key, spec in specs.items()}
    data = {key: _run(spec, out / key, options) for key, spec in specs.items()}
    first = next(iter(specs.values()))
    t3 = _run(table3_spec(first), out / "table3", options)
    data["table3"] = t3
    summary: dict[str, Any] = {"study": "basin", "maps": {}, "table3": [], "limits": limits}
    for key, df in data.items():
        if key == "table3":
            continue
        ok = success(df)
        summary["maps"][key] = {
            "runs": len(df),
            "success_fraction": float(ok.mean()),
            "status": {str(k): int(v) for k, v in df["status"].value_counts().items()},
            "recovered": int(ok.sum()),
            "fell": int((df["status"] == "fell").sum()),
        }
    for _, row in t3.iterrows():
        summary["table3"].append(
            {
                "angles_deg": float(row["initial.theta_deg"]),
                "status": row["status"],
                "settle_time": None if math.isnan(row["settle_time"]) else float(row["settle_time"]),
                "success": bool(row["status"] == "finished" and not math.isnan(row["settle_time"])),
            }
        )
    figures = _basin_figure(data, specs, out / "basin", limits if any(v is not None for v in limits.values()) else None)
    _write_summary(out, summary)
    return StudyResult("basin", out, data, figures, summary)


def _outcome_codes(df: Any) -> np.ndarray:
    """0 settled, 1 finished but not settled, 2 fell, 3 non-finite."""
    codes = np.where(df["status"] == "fell", 2, np.where(df["status"] == "non-finite", 3, 1))
    return np.where(success(df), 0, codes)


#: Colours and names of the outcomes other than "settled" in the basin maps.
_OUTCOMES = {1: ("#d0d0d0", "upright, not settled"), 2: ("#d62728", "fell"), 3: ("#000000", "non-finite")}


def _outcome_legend(codes: np.ndarray) -> list[Any]:
    """Legend entries for the outcomes that occur in ``codes`` (never one that does not)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    present = {int(v) for v in np.unique(codes[np.isfinite(codes)])}
    handles: list[Any] = [
        Patch(color=_OUTCOMES[k][0], label=_OUTCOMES[k][1]) for k in sorted(present) if k in _OUTCOMES
    ]
    if 0 in present:
        handles.insert(0, Patch(color=_viridis_mid(), label="settled (colour: settling time)"))
    handles.append(Line2D([], [], marker="*", ls="", ms=10, mfc="w", mec="k", label="Table 3 sets"))
    return handles


def _viridis_mid() -> Any:
    """The middle colour of the settling-time colour map."""
    from appell.viz.figures import pyplot

    return pyplot().get_cmap("viridis")(0.5)


def _with_limits(spec: SweepSpec, limits: dict[str, Any]) -> SweepSpec:
    """The sweep with actuator limits in its base scenario's ``[limits]``."""
    lim = spec.base.limits.model_copy(update=limits)
    return spec.with_overrides(base=spec.base.model_copy(update={"limits": lim}))


def _basin_figure(
    data: dict[str, Any], specs: dict[str, SweepSpec], stem: Path, limits: dict[str, Any] | None = None
) -> list[Path]:
    from matplotlib.colors import ListedColormap

    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    maps = [k for k in data if k != "table3"]
    fig, axes = plt.subplots(1, len(maps), figsize=(6.2 * len(maps), 5.0), constrained_layout=True, squeeze=False)
    cmap = plt.get_cmap("viridis").copy()
    outcome = ListedColormap(["#d0d0d0", "#d62728", "#000000"])
    for ax, key in zip(axes[0], maps):
        df = data[key]
        xcol, ycol = list(specs[key].axes)[:2]
        piv = df.pivot_table(index=ycol, columns=xcol, values="settle_time", aggfunc="first", dropna=False)
        codes = df.assign(_c=_outcome_codes(df)).pivot_table(index=ycol, columns=xcol, values="_c", aggfunc="first")
        x = piv.columns.to_numpy(dtype=float)
        y = piv.index.to_numpy(dtype=float)
        c = codes.to_numpy(dtype=float)
        bad = np.ma.masked_where(c == 0, c - 1)
        ax.pcolormesh(x, y, bad, shading="nearest", cmap=outcome, vmin=0, vmax=2)
        mesh = ax.pcolormesh(x, y, np.ma.masked_invalid(piv.to_numpy(dtype=float)), shading="nearest", cmap=cmap)
        fig.colorbar(mesh, ax=ax, label="settling time [s] (within the band)")
        for a in TABLE3_SETS_DEG:
            ax.plot([a], [a], "*", ms=11, mfc="w", mec="k")
        ax.set_xlabel(_label(xcol))
        ax.set_ylabel(_label(ycol))
        share = float(success(df).mean())
        counts = f"{int(success(df).sum())} recover, {int((df['status'] == 'fell').sum())} fall"
        ax.set_title(f"{key}: {100 * share:.1f} % settle, {counts}", fontsize=9)
        ax.legend(handles=_outcome_legend(c), loc="upper left", fontsize=8)
    title = "Basin of attraction of the PD law (72), v* = 5 m/s, 20 s runs; * Table 3 sets (1, 8, 15 deg)"
    if limits is not None:
        shown = ", ".join(f"{k} = {v:g}" for k, v in limits.items() if v is not None)
        title = f"Region of attraction under actuator limits ({shown}): PD law (72), v* = 5 m/s"
    fig.suptitle(title)
    return save_figure(fig, stem, svg=True)


def _label(path: str) -> str:
    name = path.split(".")[-1]
    greek = {"theta_deg": "$\\theta_0$ [deg]", "gamma_deg": "$\\gamma_0$ [deg]", "psi_deg": "$\\psi_0$ [deg]"}
    return greek.get(name, path)


# ============================================================================ robustness
def robustness_spec(*, fine: bool = False, samples: int = 200, seed: int | None = None) -> SweepSpec:
    """The robustness sweep: the shipped ``robustness.toml`` (``fine``) or ``samples`` draws.

    Parameters
    ----------
    fine : bool, optional
        Return the shipped file.
    samples : int, optional
        Number of random draws otherwise.
    seed : int, optional
        Seed of the draws; ``None`` keeps the file's.
    """
    spec = load_sweep("robustness")
    if fine:
        return spec
    return spec.with_overrides(samples=samples, seed=spec.seed if seed is None else seed)


def robustness(
    out: str | Path,
    *,
    spec: SweepSpec | None = None,
    fine: bool = False,
    samples: int = 200,
    worst: int = 10,
    **options: Any,
) -> StudyResult:
    """Monte Carlo robustness of the gains (72) under uniform parameter uncertainty.

    Parameters
    ----------
    out : str or Path
        Output folder: ``sweep/``, ``robustness.png/.svg``, ``worst_cases.csv``,
        ``summary.json``.
    spec : SweepSpec, optional
        :func:`robustness_spec` by default (+-20 % on the 11 Table 1 parameters other than
        g, each draw run from the three Table 3 sets).
    fine : bool
        Use the shipped file (20 000 draws).
    samples : int
        Draws of the default sweep.
    worst : int
        Number of worst cases listed (failures first, then the longest settling).
    **options
        Passed to :func:`~appell.sweep.run_sweep`.

    Returns
    -------
    StudyResult
        ``summary["success_rate"]`` overall and per Table 3 set.
    """
    out = Path(out)
    spec = spec or robustness_spec(fine=fine, samples=samples)
    df = _run(spec, out / "sweep", options)
    ok = success(df)
    set_col = "initial.theta_deg" if "initial.theta_deg" in df else None
    per_set: dict[str, Any] = {}
    if set_col is not None:
        for a, g in df.groupby(set_col):
            per_set[f"{a:g}"] = {"runs": len(g), "success_rate": float(success(g).mean())}
    params = [p for p in spec.axes if p.startswith("model.")]
    ranked = df.assign(
        _fail=~ok, _settle=df["settle_time"].fillna(np.inf), _peak=df[["peak_theta_deg", "peak_gamma_deg"]].max(axis=1)
    ).sort_values(["_fail", "_settle", "_peak"], ascending=[False, False, False])
    worst_df = ranked.head(worst).drop(columns=["_fail", "_settle", "_peak"])
    with atomic_open(out / "worst_cases.csv", newline="") as fh:
        worst_df.to_csv(fh, index=False)
    summary = {
        "study": "robustness",
        "runs": len(df),
        "samples": spec.samples,
        "uncertain_parameters": [
            t.removeprefix("model.") for p in params for t in (p, *spec.axes[p].link) if t.startswith("model.")
        ],
        "success_rate": float(ok.mean()),
        "per_set": per_set,
        "status": {str(k): int(v) for k, v in df["status"].value_counts().items()},
        "settle_time_max": float(df["settle_time"].max()) if ok.any() else None,
        "worst_cases": json.loads(worst_df.to_json(orient="records")),
    }
    figures = _robustness_figure(df, spec, params, set_col, out / "robustness")
    _write_summary(out, summary)
    return StudyResult("robustness", out, {"sweep": df}, figures, summary)


def _robustness_figure(df: Any, spec: SweepSpec, params: list[str], set_col: str | None, stem: Path) -> list[Path]:
    from appell.viz.figures import pyplot, save_figure

    plt = pyplot()
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.4), constrained_layout=True)
    groups = list(df.groupby(set_col)) if set_col else [("all", df)]
    labels = [f"{a:g}°" if set_col else str(a) for a, _ in groups]
    rates = [100 * float(success(g).mean()) for _, g in groups]
    ax1.bar(labels, rates, color="tab:green")
    for i, r in enumerate(rates):
        ax1.annotate(f"{r:.1f} %", (i, r), ha="center", va="bottom", fontsize=9)
    ax1.set_ylim(0, 105)
    ax1.set_xlabel("Table 3 set ($\\theta_0 = \\gamma_0 = \\psi_0$)")
    ax1.set_ylabel("success rate [%]")
    ax1.set_title(f"(a) settled within {spec.settle_band_deg:g}° in {spec.base.solver.t_final:g} s")
    for (_, g), lab in zip(groups, labels):
        st = g["settle_time"].dropna()
        if len(st):
            ax2.hist(st, bins=30, histtype="step", lw=1.5, label=lab)
    ax2.set_xlabel("settling time [s]")
    ax2.set_ylabel("runs")
    ax2.set_title("(b) settling time over the parameter draws")
    ax2.legend(fontsize=8)
    hardest = groups[-1][1]
    st = hardest["settle_time"].to_numpy(dtype=float)
    corr = []
    for p in params:
        x = hardest[p].to_numpy(dtype=float)
        keep = np.isfinite(st)
        corr.append(float(np.corrcoef(x[keep], st[keep])[0, 1]) if keep.sum() > 2 and np.std(x[keep]) > 0 else 0.0)
    names = [p.removeprefix("model.") for p in params]
    ax3.barh(names, corr, color=["tab:red" if c > 0 else "tab:blue" for c in corr])
    ax3.axvline(0, color="0.5", lw=0.6)
    ax3.set_xlabel("correlation with the settling time")
    ax3.set_title(f"(c) sensitivity, set {labels[-1]}")
    fig.suptitle(
        f"PD gains (72) under uniform parameter uncertainty ({len(df)} runs, {spec.samples} draws); v* = 5 m/s"
    )
    return save_figure(fig, stem, svg=True)


# ============================================================================ registry
def tyre_friction(out: str | Path, **options: Any) -> StudyResult:
    """Set 3 on a slipping tyre over mu x v* (issue #14); see :mod:`appell.papers.cao2024.tyre_studies`.

    Parameters
    ----------
    out : str or Path
        Output folder.
    **options
        The keywords of :func:`appell.papers.cao2024.tyre_studies.tyre_friction`.
    """
    from appell.papers.cao2024.tyre_studies import tyre_friction as study

    result: StudyResult = study(out, **options)
    return result


STUDIES: dict[str, Callable[..., StudyResult]] = {
    "stability-map": stability_map,
    "basin": basin,
    "robustness": robustness,
    "tyre-friction": tyre_friction,
    "sample-rate": cast("Callable[..., StudyResult]", sample_rate),
}


def run_study(name: str, out: str | Path, **options: Any) -> StudyResult:
    """Run a built-in study by name (``stability-map``, ``basin``, ``robustness``).

    Parameters
    ----------
    name : str
        The study (``stability-map``, ``basin``, ``robustness``, ``tyre-friction``, ``sample-rate``).
    out : str or Path
        Output folder.
    **options
        The study's keywords (see each study's function).

    Raises
    ------
    InvalidInputError
        For an unknown name.
    """
    try:
        fn = STUDIES[name]
    except KeyError:
        raise InvalidInputError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}") from None
    return fn(out, **options)
