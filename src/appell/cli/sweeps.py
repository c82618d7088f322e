"""The commands of many runs: sweep (a sweep file on Dask) and study (the built-in studies).

``appell study NAME --help`` lists the keywords of that study (``_print_study_help``, called
by :func:`appell.cli.main` before Typer parses).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from appell.cli._shared import _check_out_folder, app, console, err_console
from appell.errors import InvalidInputError

__all__ = ["study", "sweep"]


def _check_scheduler(scheduler: str | None) -> None:
    if scheduler is None:
        return
    import re

    if not re.fullmatch(r"(tcp|tls|inproc|ws|wss|ucx)://[^\s/:]+(:\d{1,5})?/?", scheduler):
        raise InvalidInputError(
            f"--scheduler {scheduler!r}: not a scheduler address; write tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)"
        )


@app.command()
def sweep(
    spec: Annotated[str, typer.Argument(help="Sweep TOML file or the name of a shipped sweep")],
    out: Annotated[
        Path | None, typer.Option(help="Output folder (default sweeps/NAME); an interrupted sweep resumes")
    ] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler tcp://HOST:PORT (default: a local cluster)")
    ] = None,
    workers: Annotated[int | None, typer.Option(help="Worker processes of the local cluster (default: cores)")] = None,
    chunk_size: Annotated[int | None, typer.Option("--chunk-size", help="Runs per task (overrides the file)")] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar")] = True,
) -> None:
    """Run (or resume) a sweep on Dask: one Parquet file per chunk of runs plus a manifest."""
    from appell.sweep import load_sweep, run_sweep

    if workers is not None and workers < 1:
        raise InvalidInputError(f"--workers {workers}: need at least one worker")
    if chunk_size is not None and chunk_size < 1:
        raise InvalidInputError(f"--chunk-size {chunk_size}: need at least one run per chunk")
    _check_scheduler(scheduler)
    sw = load_sweep(spec)
    if chunk_size is not None:
        sw = sw.with_overrides(chunk_size=chunk_size)
    target = out or Path("sweeps") / sw.name
    _check_out_folder(target)
    console.print(
        f"sweep [bold]{sw.name}[/bold]: {sw.n_runs} runs in {sw.n_chunks} chunks of {sw.chunk_size} "
        f"({sw.kind}), output {target}"
    )
    try:
        res = run_sweep(sw, target, scheduler=scheduler, n_workers=workers, progress=console if progress else False)
    except KeyboardInterrupt:
        from appell.sweep import completed_chunks

        done = len(completed_chunks(target, sw)) if (target / "manifest.json").exists() else 0
        err_console.print(
            f"interrupted: {done} of {sw.n_chunks} chunks are saved in {target}; run again to resume",
            highlight=False,
            soft_wrap=True,  # one line, however long the path
            markup=False,
        )
        raise SystemExit(130) from None
    if not progress:
        for line in res.notes:
            err_console.print(f"note: {line}", markup=False, highlight=False)
    counts = ", ".join(f"{k}: {v}" for k, v in sorted(res.status_counts.items())) or "-"
    console.print(
        f"computed {len(res.computed)} chunks, {len(res.skipped)} already done; outcomes of the new runs: "
        f"{counts}; {res.wall_time:.1f} s"
    )
    console.print(f"results: {target}/ (load with appell.sweep.load({str(target)!r}))")


@app.command()
def study(
    name: Annotated[
        str,
        typer.Argument(
            help=(
                "stability-map, basin, robustness, tyre-friction, sample-rate, lane-change (cao2024),"
                " self-stable-range (meijaard2007)"
            )
        ),
    ],
    out: Annotated[Path | None, typer.Option(help="Output folder (default studies/NAME)")] = None,
    fine: Annotated[
        bool, typer.Option("--fine", help="Use the shipped sweep files' resolution (for a cluster)")
    ] = False,
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler tcp://HOST:PORT (default: a local cluster)")
    ] = None,
    workers: Annotated[int | None, typer.Option(help="Worker processes of the local cluster (default: cores)")] = None,
    progress: Annotated[bool, typer.Option(help="Show progress bars")] = True,
    grid: Annotated[
        int | None,
        typer.Option(help="Points per axis of the default grid (basin: per angle; lane-change: speeds x torques)"),
    ] = None,
    offsets: Annotated[int | None, typer.Option(help="lane-change: lateral offsets per cell (+-5 cm)")] = None,
    torque_limit: Annotated[
        float | None, typer.Option("--torque-limit", help="basin: torque limit of every motor (N m)")
    ] = None,
    flywheel_rate_limit: Annotated[
        float | None,
        typer.Option("--flywheel-rate-limit", help="basin, lane-change: top flywheel speed (rad/s)"),
    ] = None,
    scenario: Annotated[
        str | None, typer.Option(help="sample-rate: scenario file or shipped name (default table3-set2)")
    ] = None,
    delays: Annotated[
        str | None, typer.Option(help="sample-rate: samples of delay, comma-separated (default 0,1,2)")
    ] = None,
    noise_scales: Annotated[
        str | None,
        typer.Option("--noise-scales", help="sample-rate: sensor-noise scales, comma-separated (default 1)"),
    ] = None,
) -> None:
    """Built-in studies with figures (every paper package's, appell.papers.all_studies, and the lane change).

    The paper studies resume; `lane-change` runs the ISO 3888-1 lane change over (speed, torque
    limit, lateral offset) on Dask (appell.sweep.lane_change.lane_change_study).
    `appell study NAME --help` lists that study's own options and their defaults; an option a
    study does not take is refused.
    """
    import inspect

    from appell.papers import all_studies
    from appell.sweep.lane_change import STUDIES as MANEUVER_STUDIES

    STUDIES = {**all_studies(), **MANEUVER_STUDIES}
    if name not in STUDIES:
        raise InvalidInputError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}")
    if workers is not None and workers < 1:
        raise InvalidInputError(f"--workers {workers}: need at least one worker")
    _check_scheduler(scheduler)
    extra = _study_options(
        name,
        inspect.signature(STUDIES[name]).parameters,
        grid=grid,
        offsets=offsets,
        torque_limit=torque_limit,
        flywheel_rate_limit=flywheel_rate_limit,
        scenario=scenario,
        delays=delays,
        noise_scales=noise_scales,
    )
    target = out or Path("studies") / name
    _check_out_folder(target)
    try:
        res = STUDIES[name](
            target, fine=fine, scheduler=scheduler, n_workers=workers, progress=console if progress else False, **extra
        )
    except KeyboardInterrupt:
        err_console.print(
            f"interrupted: the finished chunks are kept in {target}; run again to resume",
            highlight=False,
            soft_wrap=True,  # one line, however long the path
            markup=False,
        )
        raise SystemExit(130) from None
    s = res.summary
    if name == "stability-map":
        vcr = ", ".join(f"{v:.3f} m/s at {w} rad/s" for w, v in s["critical_speed_at"].items())
        console.print(f"{s['points']} grid points; critical speed {vcr}")
    elif name == "basin":
        for key, m in s["maps"].items():
            console.print(f"{key}: {m['runs']} runs, {100 * m['success_fraction']:.1f} % settle")
        for k, row in enumerate(s["table3"], start=1):
            angle = row["angles_deg"]
            settle = row.get("settle_time")
            if not row["success"]:
                outcome = "[red]not settled[/red]"
            elif settle is not None:
                outcome = f"settled after {settle:.2f} s"
            else:
                outcome = "settled"
            console.print(
                f"Table 3 set {k} (θ0 = γ0 = ψ0 = {angle:g} deg): {row['status']}, {outcome}",
                highlight=False,
            )
    elif name == "robustness":
        per = ", ".join(f"{k} deg: {100 * v['success_rate']:.1f} %" for k, v in s["per_set"].items())
        console.print(f"{s['runs']} runs; success rate {100 * s['success_rate']:.1f} % ({per})")
    elif "headline" in s:
        console.print(s["headline"])
    for fig in res.figures:
        console.print(f"written: {fig}")
    console.print(f"summary: {target / 'summary.json'}")


#: Keyword of a study that ``--grid`` sets (points per axis of its default grid).
_GRID_KEYWORDS = ("n", "grid")


#: The study-specific options: keyword -> (option, what it sets).
_STUDY_OPTIONS = {
    "grid": ("--grid INTEGER", "points per axis of the study's default grid"),
    "offsets": ("--offsets INTEGER", "lateral offsets of the contact point per cell, evenly in +-5 cm"),
    "torque_limit": ("--torque-limit FLOAT", "torque limit of every motor (N m)"),
    "flywheel_rate_limit": ("--flywheel-rate-limit FLOAT", "top flywheel speed of the motors with one (rad/s)"),
    "scenario": ("--scenario TEXT", "scenario file or shipped name"),
    "delays": ("--delays TEXT", "samples of delay, comma-separated"),
    "noise_scales": ("--noise-scales TEXT", "sensor-noise scales, comma-separated (1: as the scenario gives)"),
}


#: Options only the sample-rate study takes (not listed as refused in the other studies' help).
_ONE_STUDY_OPTIONS = ("scenario", "delays", "noise_scales")


def _study_help(name: str, study: Any) -> str:
    """The help of one study: what it computes, the options it takes and their defaults."""
    import inspect

    params = inspect.signature(study).parameters
    import re

    doc = (inspect.getdoc(study) or "").split("\n\n")[0].replace("\n", " ")
    doc = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc)  # Sphinx roles as plain names
    rows = [
        ("--out PATH", f"output folder (default studies/{name})"),
        ("--fine", "the shipped sweep files' resolution (for a cluster)"),
        ("--scheduler TEXT", "Dask scheduler tcp://HOST:PORT (default: a local cluster)"),
        ("--workers INTEGER", "worker processes of the local cluster (default: the cores)"),
        ("--progress / --no-progress", "show progress bars (default: show)"),
    ]
    if name == "lane-change":
        from appell.sweep.lane_change import DEFAULT_GRID

        (v0, v1), (t0, t1) = DEFAULT_GRID["speed"], DEFAULT_GRID["torque_limit"]
        coarse, fine = DEFAULT_GRID["coarse"], DEFAULT_GRID["fine"]
        rows[1] = ("--fine", f"the {fine['n']} x {fine['n']} x {fine['offsets']} grid (speeds x limits x offsets)")
        texts = {
            "grid": f"speeds {v0:g}-{v1:g} m/s and torque limits {t0:g}-{t1:g} N m, this many each "
            f"(default {coarse['n']}; {fine['n']} with --fine)",
            "offsets": f"lateral offsets of the contact point per cell, evenly in +-5 cm (default "
            f"{coarse['offsets']}, i.e. 0 m; {fine['offsets']} with --fine)",
        }
    else:
        texts = {}
    for key, (option, text) in _STUDY_OPTIONS.items():
        keyword = next((k for k in _GRID_KEYWORDS if k in params), key) if key == "grid" else key
        if keyword not in params:
            continue
        default = params[keyword].default
        shown = "default: none" if default is None else f"default {default!r}"
        rows.append((option, texts.get(key, f"{text} ({shown})")))
    width = max(len(o) for o, _ in rows) + 2
    # the options of one study only (sample-rate's) are not listed as refused by every other
    others = [
        o.split()[0]
        for k, (o, _) in _STUDY_OPTIONS.items()
        if k not in _ONE_STUDY_OPTIONS and all(o != r[0] for r in rows)
    ]
    lines = [f"Usage: appell study {name} [OPTIONS]", "", doc, "", "Options:"]
    lines += [f"  {o.ljust(width)}{t}" for o, t in rows]
    lines.append(f"  {'--help'.ljust(width)}show this message and exit")
    if others:
        lines += ["", f"{name} does not take {', '.join(others)} (refused)."]
    return "\n".join(lines) + "\n"


def _print_study_help(args: list[str]) -> bool:
    """``appell study NAME --help``: print that study's own help; False when the call is not that."""
    if len(args) < 3 or args[0] != "study" or "--help" not in args[2:]:
        return False
    from appell.papers import all_studies
    from appell.sweep.lane_change import STUDIES as MANEUVER_STUDIES

    studies = {**all_studies(), **MANEUVER_STUDIES}
    if args[1] not in studies:
        return False
    sys.stdout.write(_study_help(args[1], studies[args[1]]))
    return True


def _study_options(name: str, accepted: Any, **given: Any) -> dict[str, Any]:
    """The keywords of ``appell study`` options that were given, checked against the study's signature.

    Raises
    ------
    InvalidInputError
        A value out of range, or an option the study does not take.
    """
    out: dict[str, Any] = {}
    flags = {
        "grid": "--grid",
        "offsets": "--offsets",
        "torque_limit": "--torque-limit",
        "flywheel_rate_limit": "--flywheel-rate-limit",
        "scenario": "--scenario",
        "delays": "--delays",
        "noise_scales": "--noise-scales",
    }
    for key, value in given.items():
        if value is None:
            continue
        flag = flags[key]
        if key in ("delays", "noise_scales"):
            value = _number_list(flag, value, integer=key == "delays")
        if key in ("grid", "offsets") and value < 1:
            raise InvalidInputError(f"{flag} {value}: need at least one point per axis")
        if key in ("torque_limit", "flywheel_rate_limit") and not (math.isfinite(value) and value > 0):
            unit = "N m" if key == "torque_limit" else "rad/s"
            raise InvalidInputError(f"{flag} {value:g} {unit}: a limit must be a positive finite number")
        keyword = key
        if key == "grid":
            keyword = next((k for k in _GRID_KEYWORDS if k in accepted), key)
        if keyword not in accepted:
            raise InvalidInputError(f"{flag}: the study {name!r} does not take this option; leave it out")
        out[keyword] = value
    return out


def _number_list(flag: str, text: str, integer: bool) -> tuple[Any, ...]:
    """``"0,1,2"`` as numbers: whole samples >= 0 (``integer``), else positive finite scales."""
    parts = [p for p in text.replace(",", " ").split() if p]
    if not parts:
        raise InvalidInputError(f"{flag} {text!r}: give at least one value, comma-separated")
    out: list[Any] = []
    for p in parts:
        try:
            value = int(p) if integer else float(p)
        except ValueError:
            what = "whole numbers of samples" if integer else "numbers"
            raise InvalidInputError(f"{flag} {text!r}: {p!r} is not a number; give {what}, comma-separated") from None
        if integer and not 0 <= value <= 1000:
            raise InvalidInputError(f"{flag} {text!r}: {value} is not a delay from 0 to 1000 samples")
        if not integer and not (math.isfinite(value) and value > 0):
            raise InvalidInputError(f"{flag} {text!r}: {p} is not a positive finite scale")
        out.append(value)
    return tuple(out)
