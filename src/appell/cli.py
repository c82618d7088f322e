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
    help="Gibbs–Appell dynamics of the autonomous unicycle: derive, analyse, control, simulate.",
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


def _model(params: list[str] | None = None) -> Any:
    from appell.models.unicycle import Unicycle

    values: dict[str, float] = {}
    for item in params or []:
        if "=" not in item:
            raise InvalidInputError(f"--param {item!r}: write NAME=VALUE, e.g. --param m_w=2.5")
        k, v = item.split("=", 1)
        try:
            values[k.strip()] = float(v)
        except ValueError:
            raise InvalidInputError(f"--param {item!r}: {v!r} is not a number") from None
    return Unicycle(**values)


def _gains(text: str | None) -> Any:
    from appell.control import PD

    if text is None:
        return None
    parts = [p for p in text.replace(",", " ").split() if p]
    if len(parts) != 6:
        raise InvalidInputError(f"--gains {text!r}: give six numbers p_w,d_w,p_b,d_b,p_s,d_s (e.g. 15,15,30,15,15,15)")
    try:
        return PD(*map(float, parts))
    except ValueError:
        raise InvalidInputError(f"--gains {text!r}: all six gains must be numbers") from None


def _fmt(z: complex) -> str:
    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return f"{z.real:.4f}"
    return f"{z.real:.4f} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.4f}i"


ParamOpt = Annotated[list[str] | None, typer.Option("--param", "-p", help="Parameter NAME=VALUE (Table 1, SI)")]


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
    speed: Annotated[float, typer.Option(help="v* (m/s)")] = 5.0,
    omega_b: Annotated[float, typer.Option("--omega-b", help="balancing flywheel rate (rad/s)")] = 0.0,
    omega_s: Annotated[float, typer.Option("--omega-s", help="steering flywheel rate (rad/s)")] = 0.0,
    gains: Annotated[str | None, typer.Option(help="PD gains p_w,d_w,p_b,d_b,p_s,d_s")] = None,
    param: ParamOpt = None,
) -> None:
    """Open-loop eigenvalues and modes, critical speed, and the closed loop for given gains."""
    from appell.analysis import (
        closed_loop_eigenvalues,
        closed_loop_matrix,
        controllability,
        critical_speed,
        eigen_analysis,
    )

    model = _model(param)
    pd = _gains(gains)
    ea = eigen_analysis(model, speed, omega_b, omega_s)
    table = Table(
        title=f"Open-loop eigenvalues at v* = {speed:g} m/s, ω_b* = {omega_b:g}, ω_s* = {omega_s:g} rad/s (eqs. 62-66)"
    )
    table.add_column("mode")
    table.add_column("eigenvalue [1/s]")
    table.add_column("frequency [Hz]")
    for m in ea.modes:
        table.add_row(m.label, _fmt(m.eigenvalue), f"{m.frequency_hz:.3f}")
    table.add_row("(10 zero eigenvalues)", "0", "")
    console.print(table)
    vcr = critical_speed(model, omega_b, omega_s)
    console.print(f"critical speed v*_cr (tilt stabilizes above it, eq. 64): [bold]{vcr:.4f} m/s[/bold]")
    console.print(
        f"trace(A) = {ea.trace:.3e}; sum of nonzero eigenvalues = {_fmt(complex(sum(ea.nonzero_eigenvalues)))}"
    )
    A, B = model.linearize(speed, omega_b, omega_s)
    ctr = controllability(A, B, model.state_names)
    console.print(f"controllability rank: {ctr.rank} of {ctr.n_states}")
    if pd is not None:
        lam = closed_loop_eigenvalues(closed_loop_matrix(model, pd, speed, omega_b, omega_s), model)
        console.print(f"closed-loop eigenvalues ({pd.describe()}, eq. 71): " + ", ".join(_fmt(z) for z in lam))
        stable = bool(max(z.real for z in lam) < 0)
        console.print("closed loop is " + ("[green]stable[/green]" if stable else "[red]unstable[/red]"))


@app.command()
def simulate(
    scenario: Annotated[str, typer.Argument(help="Scenario TOML file or shipped name (table3-set2)")],
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("out"),
    animate: Annotated[bool, typer.Option("--animate", help="Also write an HTML animation")] = False,
) -> None:
    """Run one scenario; write the solution (CSV, NPZ), its figures, and a summary."""
    from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    from appell.papers.cao2024.figures import flywheel_figure, save_figure, simulation_figure
    from appell.scenario import load_scenario

    sc = load_scenario(scenario)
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
            save_figure(simulation_figure([sol], [name]), stage / f"{name}_fig6")
            save_figure(flywheel_figure([sol], [name]), stage / f"{name}_fig7")
        if animate or sc.output.animate:
            from appell.viz.animation import write_html

            write_html(sol, stage / f"{name}.html", params=sol.meta.get("params"))
        progress.update(task, description=f"done: {name}")
    summary = sol.summary()
    console.print(f"status: [bold]{summary['status']}[/bold] — {summary['message']}")
    t = Table(title=f"final state at t = {summary['t_final']:g} s")
    t.add_column("state")
    t.add_column("value")
    for k, v in summary["final_state"].items():
        t.add_row(k, f"{math.degrees(v):.4f} deg" if k in ("theta", "gamma", "psi") else f"{v:.6g}")
    console.print(t)
    console.print("peak |torque| [N m]: " + ", ".join(f"{k} = {v:.4g}" for k, v in summary["peak_inputs"].items()))
    console.print(f"written to {out}/")


@app.command()
def locus(
    omega_b: Annotated[float, typer.Option("--omega-b", help="balancing flywheel rate (rad/s)")] = 0.0,
    omega_s: Annotated[float, typer.Option("--omega-s", help="steering flywheel rate (rad/s)")] = 0.0,
    vmax: Annotated[float, typer.Option(help="highest speed (m/s)")] = 10.0,
    n: Annotated[int, typer.Option(help="number of speeds")] = 401,
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("out"),
    param: ParamOpt = None,
) -> None:
    """Root locus of the open-loop eigenvalues against the speed (Figs. 3–5): figure and CSV."""
    from appell.analysis import root_locus
    from appell.papers.cao2024.figures import root_locus_figure, save_figure

    if not (math.isfinite(vmax) and vmax > 0):
        raise InvalidInputError(f"--vmax {vmax}: must be a positive speed (m/s)")
    if n < 2:
        raise InvalidInputError(f"--n {n}: need at least 2 speeds")
    model = _model(param)
    rl = root_locus(model, omega_b, omega_s, v_max=vmax, n=n)
    stem = f"locus_wb{omega_b:g}_ws{omega_s:g}"
    with staged_output(out) as stage:
        rl.to_csv(stage / f"{stem}.csv")
        save_figure(root_locus_figure(rl), stage / stem, svg=True)
    console.print(f"critical speed: {rl.critical_speed:.4f} m/s; written {out / stem}.png/.svg/.csv")


@app.command()
def animate(
    run: Annotated[Path, typer.Argument(help="A solution file (.npz or .csv) from `appell simulate`")],
    out: Annotated[Path | None, typer.Option(help="Output file (.html, .gif or .mp4)")] = None,
    gif: Annotated[bool, typer.Option("--gif", help="Write an animated GIF")] = False,
    mp4: Annotated[bool, typer.Option("--mp4", help="Write an MP4 (needs ffmpeg)")] = False,
    fps: Annotated[int | None, typer.Option(help="Frames per second")] = None,
) -> None:
    """Animate a simulated run: interactive 3D HTML (default), GIF or MP4."""
    from appell.simulate import Solution
    from appell.viz.animation import write_html, write_video

    if gif and mp4:
        raise InvalidInputError("choose one of --gif and --mp4")
    if fps is not None and fps <= 0:
        raise InvalidInputError(f"--fps {fps}: must be a positive integer")
    sol = Solution.load(run)
    params = sol.meta.get("params") or None
    if gif or mp4:
        fmt = "gif" if gif else "mp4"
        target = out or run.with_suffix(f".{fmt}")
        path = write_video(sol, target, params=params, fps=fps or 20, fmt=fmt)
    else:
        target = out or run.with_suffix(".html")
        path = write_html(sol, target, params=params, fps=fps or 60)
    console.print(f"written: {path}")


@app.command()
def sweep(
    spec: Annotated[str, typer.Argument(help="Sweep TOML file or shipped name (basin-theta-gamma)")],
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
            raise SystemExit(exc.exit_code) from None
        raise
    if isinstance(rc, int) and rc:  # e.g. 130 after Ctrl-C in non-standalone mode
        raise SystemExit(rc)


if __name__ == "__main__":  # pragma: no cover
    main()
