"""The ``appell`` command line: report, equations, analyze, simulate, locus, animate.

A thin layer: it parses and validates, calls library functions, and turns every
domain error into one line on stderr with exit code 2.
"""

from __future__ import annotations

import math
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from appell.errors import AppellError, InvalidInputError

__all__ = ["app", "main"]

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Gibbs–Appell dynamics of nonholonomic vehicles: derive, analyse, control, simulate.",
)
console = Console()
err_console = Console(stderr=True)


class _Fail(Exception):
    """A user error to be reported as one line with exit code 2."""


@contextmanager
def staged_output(out: Path) -> Iterator[Path]:
    """Write into a temporary folder and move the files into ``out`` only on success.

    An existing output is never overwritten by a run that fails.
    """
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"--out {out}: exists and is not a folder; give a folder to write into.")
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    out.mkdir(parents=True, exist_ok=True)
    for path in sorted(stage.rglob("*")):
        target = out / path.relative_to(stage)
        if path.is_dir():
            target.mkdir(parents=True, exist_ok=True)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, target)
    shutil.rmtree(stage, ignore_errors=True)


def _pairs(items: list[str] | None, option: str, example: str) -> dict[str, float]:
    values: dict[str, float] = {}
    for item in items or []:
        if "=" not in item:
            raise InvalidInputError(f"{option} {item!r}: write NAME=VALUE, e.g. {option} {example}")
        k, v = item.split("=", 1)
        try:
            values[k.strip()] = float(v)
        except ValueError:
            raise InvalidInputError(f"{option} {item!r}: {v!r} is not a number") from None
    return values


def _model(params: list[str] | None = None, name: str | None = None) -> Any:
    """The model ``name`` (the registry's default when None) with ``--param`` values."""
    from appell.models.registry import DEFAULT_MODEL, model_class

    cls = model_class(name or DEFAULT_MODEL)
    example = f"{cls.parameters[0].name}=1.0" if cls.parameters else "NAME=1.0"
    values = _pairs(params, "--param", example)
    for key, value in values.items():
        try:
            cls.parameter(key).check(value)
        except AppellError as exc:
            raise InvalidInputError(f"--param {key}={value:g}: {str(exc).rstrip('.')}") from None
    return cls(**values)


def _operating_point(model: Any, given: dict[str, float | None], ops: list[str] | None) -> dict[str, float]:
    """Operating-point keywords from the dedicated options and ``--op KEY=VALUE``."""
    declared = {p.name: p for p in type(model).operating_point_parameters}
    values = {k: v for k, v in given.items() if v is not None}
    values.update(_pairs(ops, "--op", f"{next(iter(declared), 'speed')}=1.0"))
    for key, value in values.items():
        if key not in declared:
            names = ", ".join(declared) or "none"
            option = "--" + key.replace("_", "-") if key in given else f"--op {key}"
            raise InvalidInputError(f"{option}: {type(model).name} has no operating-point keyword {key!r} ({names})")
        try:
            declared[key].check(value, error=InvalidInputError)
        except InvalidInputError as exc:
            option = "--" + key.replace("_", "-") if key in given else f"--op {key}"
            raise InvalidInputError(f"{option} {value:g}: {str(exc).rstrip('.')}") from None
    return values


def _gains(text: str | None, model: Any) -> Any:
    from appell.control import PD

    if text is None:
        return None
    names = type(model).gain_names()
    if not names:
        raise InvalidInputError(f"--gains: {type(model).name} declares no PD law")
    defaults = ",".join(f"{g:g}" for g in type(model).pd_default_gains)
    parts = [p for p in text.replace(",", " ").split() if p]
    if len(parts) != len(names):
        raise InvalidInputError(
            f"--gains {text!r}: give {len(names)} numbers {','.join(names)} (e.g. {defaults or '...'})"
        )
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InvalidInputError(f"--gains {text!r}: all {len(names)} gains must be numbers") from None
    for name, value in zip(names, values):
        if not math.isfinite(value) or abs(value) > 1e12:
            raise InvalidInputError(f"--gains: {name} = {value!r} must be a finite number of magnitude <= 1e12")
    return PD(*values)


def _fmt(z: complex) -> str:
    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return f"{z.real:.4f}"
    return f"{z.real:.4f} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.4f}i"


ModelOpt = Annotated[str | None, typer.Option("--model", "-m", help="Model name (appell.models.registry)")]
OpOpt = Annotated[list[str] | None, typer.Option("--op", help="Operating-point keyword KEY=VALUE (SI units)")]
ParamOpt = Annotated[list[str] | None, typer.Option("--param", "-p", help="Model parameter NAME=VALUE (SI units)")]


@app.command()
def report(
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("report"),
    animations: Annotated[bool, typer.Option(help="Embed 3D animations of the runs")] = True,
) -> None:
    """Reproduce the whole paper as a self-contained HTML report (the main job)."""
    from appell.report import write_report

    with staged_output(out) as stage:
        index = write_report(stage, console=console, animations=animations)
    console.print(f"[green]report written:[/green] {out / index.name}")


@app.command()
def equations(
    latex: Annotated[bool, typer.Option("--latex", help="LaTeX")] = False,
    text: Annotated[bool, typer.Option("--text", help="Plain text (default)")] = False,
    c: Annotated[bool, typer.Option("--c", help="Generated C code of the rhs")] = False,
    out: Annotated[Path | None, typer.Option(help="Write to this file instead of stdout")] = None,
) -> None:
    """Print the equations of motion: kinematics (eq. 19) and Appell equations (eq. 51)."""
    from appell.report import equations_c, equations_latex, equations_text

    if sum([latex, text, c]) > 1:
        raise InvalidInputError("choose one of --latex, --text, --c")
    body = equations_latex() if latex else equations_c() if c else equations_text()
    if out is not None:
        out.write_text(body)
        console.print(f"written: {out}")
    else:
        sys.stdout.write(body)


@app.command()
def analyze(
    model_name: ModelOpt = None,
    speed: Annotated[float | None, typer.Option(help="Operating-point speed (m/s); the model's default")] = None,
    omega_b: Annotated[float | None, typer.Option("--omega-b", help="Keyword omega_b (rad/s), where declared")] = None,
    omega_s: Annotated[float | None, typer.Option("--omega-s", help="Keyword omega_s (rad/s), where declared")] = None,
    op: OpOpt = None,
    gains: Annotated[str | None, typer.Option(help="PD gains, comma-separated, in the model's order")] = None,
    param: ParamOpt = None,
) -> None:
    """Eigenvalues and modes of the linearization at a steady motion, and the closed loop for given gains."""
    from appell.analysis.summary import linear_summary

    model = _model(param, model_name)
    values = _operating_point(model, {"speed": speed, "omega_b": omega_b, "omega_s": omega_s}, op)
    pd = _gains(gains, model)
    summary = linear_summary(model, pd, **values)
    table = Table(title=summary.title)
    table.add_column("mode")
    table.add_column("eigenvalue [1/s]")
    table.add_column("frequency [Hz]")
    for label, z in summary.eigenvalues:
        table.add_row(label, _fmt(z), f"{abs(z.imag) / (2 * math.pi):.3f}")
    console.print(table)
    for name, value, unit in summary.quantities:
        shown = f"{value:.4f}" if value != int(value) else f"{int(value)}"
        console.print(f"{name}: [bold]{shown}[/bold] {unit}".rstrip())
    for line in summary.notes:
        console.print(line)
    console.print("open loop is " + ("[green]stable[/green]" if summary.stable else "[red]unstable[/red]"))
    if pd is not None:
        lam = summary.closed_loop
        console.print(f"closed-loop eigenvalues ({pd.describe()}) [1/s]: " + ", ".join(_fmt(z) for z in lam))
        stable = bool(lam) and max(z.real for z in lam) < 0
        console.print("closed loop is " + ("[green]stable[/green]" if stable else "[red]unstable[/red]"))


@app.command()
def simulate(
    scenario: Annotated[str, typer.Argument(help="Scenario TOML file or shipped name (table3-set2)")],
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("out"),
    animate: Annotated[bool, typer.Option("--animate", help="Also write an HTML animation")] = False,
) -> None:
    """Run one scenario; write the solution (CSV, NPZ), its figures, and a summary."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from appell.scenario import load_scenario
    from appell.viz.figures import run_figures, save_figure

    sc = load_scenario(scenario)
    model = sc.model_class()
    name = sc.output.name
    with (
        staged_output(out) as stage,
        Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(), console=console) as progress,
    ):
        task = progress.add_task(f"simulating {name} ({sc.solver.method}, {sc.solver.t_final:g} s)")
        sol = sc.run()
        progress.update(task, description=f"writing {name}")
        if sc.output.csv:
            sol.to_csv(stage / f"{name}.csv")
        if sc.output.npz:
            sol.to_npz(stage / f"{name}.npz")
        if sc.output.figures:
            for suffix, fig in run_figures([sol], [name]).items():
                save_figure(fig, stage / f"{name}_{suffix}")
        if animate or sc.output.animate:
            from appell.viz.animation import write_html

            decorations: list[Any] = []
            if sc.path is not None:
                from appell.maneuver.routes import route_decorations

                path, _, rt = sc.reference()
                decorations = route_decorations(path, rt)
            write_html(sol, stage / f"{name}.html", decorations=decorations)
        progress.update(task, description=f"done: {name}")
    summary = sol.summary()
    console.print(f"status: [bold]{summary['status']}[/bold] — {summary['message']}")
    cls = model
    t = Table(title=f"final state at t = {summary['t_final']:g} s")
    t.add_column("state")
    t.add_column("value")
    for k, v in summary["final_state"].items():
        unit = cls.unit(k)
        shown = f"{math.degrees(v):.4f} deg" if unit == "rad" else f"{v:.6g} {unit}".rstrip()
        t.add_row(k, shown)
    console.print(t)
    if summary["peak_inputs"]:
        console.print(
            "peak |input|: "
            + ", ".join(f"{k} = {v:.4g} {cls.unit(k)}".rstrip() for k, v in summary["peak_inputs"].items())
        )
    _print_actuators_and_path(sol)
    console.print(f"written to {out}/")


def _print_actuators_and_path(sol: Any) -> None:
    """Saturation fractions, peak flywheel speeds and, for a path run, its metrics (issue #13)."""
    act = sol.meta.get("actuators")
    if act:
        sat = ", ".join(f"{k} {100 * v:.2f} %" for k, v in act["saturation_fraction"].items())
        console.print(f"time at the torque limit: {sat}")
        if act["peak_flywheel_rate"]:
            rates = ", ".join(f"{k} {v:.4g} rad/s" for k, v in act["peak_flywheel_rate"].items())
            console.print(f"peak flywheel speeds: {rates}")
    pm = sol.meta.get("path_metrics")
    if pm:
        console.print(
            f"cross-track error: max {pm['max_cross_track']:.4g} m, RMS {pm['rms_cross_track']:.4g} m; "
            f"heading error max {pm['max_heading_error']:.4g} rad; speed error max {pm['max_speed_error']:.4g} m/s"
        )
        if "gates_passed" in pm:
            n = sum(pm["gates_passed"])
            console.print(f"gates passed: {n} of {len(pm['gates_passed'])}")
        if "closure_error" in pm:
            console.print(f"closure error: {pm['closure_error']:.4g} m")


@app.command()
def locus(
    model_name: ModelOpt = None,
    omega_b: Annotated[float | None, typer.Option("--omega-b", help="Keyword omega_b (rad/s), where declared")] = None,
    omega_s: Annotated[float | None, typer.Option("--omega-s", help="Keyword omega_s (rad/s), where declared")] = None,
    op: OpOpt = None,
    vmax: Annotated[float, typer.Option(help="highest speed (m/s)")] = 10.0,
    n: Annotated[int, typer.Option(help="number of speeds")] = 401,
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("out"),
    param: ParamOpt = None,
) -> None:
    """Eigenvalues of the linearization against the speed (root locus, e.g. Figs. 3–5): figure and CSV."""
    from appell.analysis.summary import speed_locus
    from appell.viz.figures import save_figure

    if not (math.isfinite(vmax) and 0 < vmax <= 1e4):
        raise InvalidInputError(f"--vmax {vmax}: must be a positive speed of at most 1e4 m/s")
    if not 2 <= n <= 100_000:
        raise InvalidInputError(f"--n {n}: give between 2 and 100000 speeds")
    model = _model(param, model_name)
    values = _operating_point(model, {"omega_b": omega_b, "omega_s": omega_s}, op)
    values.pop("speed", None)
    rl = speed_locus(model, vmax, n, **values)
    suffix = "".join(f"_{k}{v:g}" for k, v in values.items())
    stem = getattr(rl, "stem", None) or f"locus_{type(model).name}{suffix}"
    with staged_output(out) as stage:
        rl.to_csv(stage / f"{stem}.csv")
        save_figure(rl.figure(), stage / stem, svg=True)
    console.print(f"{rl.headline()}; written {out / stem}.png/.svg/.csv")


@app.command()
def animate(
    run: Annotated[Path, typer.Argument(help="A solution file (.npz or .csv) from `appell simulate`")],
    out: Annotated[Path | None, typer.Option(help="Output file (.html, .gif or .mp4)")] = None,
    gif: Annotated[bool, typer.Option("--gif", help="Write an animated GIF")] = False,
    mp4: Annotated[bool, typer.Option("--mp4", help="Write an MP4 (needs ffmpeg)")] = False,
    fps: Annotated[int | None, typer.Option(help="Frames per second")] = None,
) -> None:
    """Animate a simulated run: interactive 3D HTML (default), GIF or MP4.

    The run's model (saved in the file) says what to draw (its geometry()).
    """
    from appell.simulate import Solution
    from appell.viz.animation import write_html, write_video

    if gif and mp4:
        raise InvalidInputError("choose one of --gif and --mp4")
    if fps is not None and fps <= 0:
        raise InvalidInputError(f"--fps {fps}: must be a positive integer")
    sol = Solution.load(run)
    if gif or mp4:
        fmt = "gif" if gif else "mp4"
        target = out or run.with_suffix(f".{fmt}")
        path = write_video(sol, target, fps=fps or 20, fmt=fmt)
    else:
        target = out or run.with_suffix(".html")
        path = write_html(sol, target, fps=fps or 60)
    console.print(f"written: {path}")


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
    sw = load_sweep(spec)
    if chunk_size is not None:
        sw = sw.with_overrides(chunk_size=chunk_size)
    target = out or Path("sweeps") / sw.name
    console.print(
        f"sweep [bold]{sw.name}[/bold]: {sw.n_runs} runs in {sw.n_chunks} chunks of {sw.chunk_size} "
        f"({sw.kind}), output {target}"
    )
    try:
        res = run_sweep(sw, target, scheduler=scheduler, n_workers=workers, progress=console if progress else False)
    except KeyboardInterrupt:
        from appell.sweep import completed_chunks

        done = len(completed_chunks(target, sw)) if (target / "manifest.json").exists() else 0
        err_console.print(f"interrupted: {done} of {sw.n_chunks} chunks are saved in {target}; run again to resume")
        raise SystemExit(130) from None
    counts = ", ".join(f"{k}: {v}" for k, v in sorted(res.status_counts.items())) or "-"
    console.print(
        f"computed {len(res.computed)} chunks, {len(res.skipped)} already done; outcomes of the new runs: "
        f"{counts}; {res.wall_time:.1f} s"
    )
    console.print(f"results: {target}/ (load with appell.sweep.load({str(target)!r}))")


@app.command()
def study(
    name: Annotated[str, typer.Argument(help="stability-map, basin or robustness")],
    out: Annotated[Path | None, typer.Option(help="Output folder (default studies/NAME)")] = None,
    fine: Annotated[
        bool, typer.Option("--fine", help="Use the shipped sweep files' resolution (for a cluster)")
    ] = False,
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler tcp://HOST:PORT (default: a local cluster)")
    ] = None,
    workers: Annotated[int | None, typer.Option(help="Worker processes of the local cluster (default: cores)")] = None,
    progress: Annotated[bool, typer.Option(help="Show progress bars")] = True,
) -> None:
    """Built-in studies with figures: stability-map, basin, robustness (resumable)."""
    from appell.papers.cao2024.studies import STUDIES, run_study

    if name not in STUDIES:
        raise InvalidInputError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}")
    if workers is not None and workers < 1:
        raise InvalidInputError(f"--workers {workers}: need at least one worker")
    target = out or Path("studies") / name
    try:
        res = run_study(
            name, target, fine=fine, scheduler=scheduler, n_workers=workers, progress=console if progress else False
        )
    except KeyboardInterrupt:
        err_console.print(f"interrupted: the finished chunks are kept in {target}; run again to resume")
        raise SystemExit(130) from None
    s = res.summary
    if name == "stability-map":
        vcr = ", ".join(f"{v:.3f} m/s at {w} rad/s" for w, v in s["critical_speed_at"].items())
        console.print(f"{s['points']} grid points; critical speed {vcr}")
    elif name == "basin":
        for key, m in s["maps"].items():
            console.print(f"{key}: {m['runs']} runs, {100 * m['success_fraction']:.1f} % settle")
        for row in s["table3"]:
            console.print(
                f"Table 3 set {row['angles_deg']:g} deg: {row['status']}, "
                + ("settled" if row["success"] else "[red]not settled[/red]")
            )
    else:
        per = ", ".join(f"{k} deg: {100 * v['success_rate']:.1f} %" for k, v in s["per_set"].items())
        console.print(f"{s['runs']} runs; success rate {100 * s['success_rate']:.1f} % ({per})")
    for fig in res.figures:
        console.print(f"written: {fig}")
    console.print(f"summary: {target / 'summary.json'}")


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app, mapping domain errors to one line and exit code 2."""
    try:
        rc = app(args=argv, standalone_mode=False)
    except (AppellError, FileNotFoundError, PermissionError, IsADirectoryError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        err_console.print(f"error: {msg}", highlight=False, soft_wrap=True)
        raise SystemExit(2) from None
    except typer.Abort:
        err_console.print("aborted")
        raise SystemExit(1) from None
    except SystemExit:
        raise
    except Exception as exc:
        # usage errors: click's ClickException, or the copy typer vendors (typer._click)
        if hasattr(exc, "format_message") and isinstance(getattr(exc, "exit_code", None), int):
            err_console.print(f"error: {exc.format_message()}", highlight=False, soft_wrap=True)
            raise SystemExit(getattr(exc, "exit_code", 2)) from None
        raise
    if isinstance(rc, int) and rc:  # e.g. 130 after Ctrl-C in non-standalone mode
        raise SystemExit(rc)


if __name__ == "__main__":  # pragma: no cover
    main()
