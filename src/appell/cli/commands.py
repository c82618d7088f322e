"""The commands of one model or one run: report, equations, analyze, simulate, locus, animate.

Each parses and validates its options, calls the library and prints a short summary; the
files it writes go through :func:`appell.cli._shared.staged_output`.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from appell.cli._shared import (
    _ANIMATE_FORMATS,
    _EQUATION_FORMATS,
    ModelOpt,
    OpOpt,
    ParamOpt,
    _check_report_model,
    _check_suffix,
    _check_target,
    _fmt,
    _gains,
    _model,
    _operating_point,
    _write_text_atomic,
    app,
    console,
    staged_output,
)
from appell.errors import AppellError, InvalidInputError

__all__ = ["analyze", "animate", "equations", "locus", "report", "simulate"]


@app.command()
def report(
    out: Annotated[Path, typer.Option(help="Output folder (report.html and its data files)")] = Path("report"),
    animations: Annotated[
        bool,
        typer.Option(
            "--animations/--no-animations", help="Embed the 3D animations of the Table 3 runs (--no-animations: light)"
        ),
    ] = True,
    model_name: Annotated[
        str, typer.Option("--model", "-m", help="Model whose papers to report on (unicycle, whipple)")
    ] = "unicycle",
) -> None:
    """Reproduce the whole paper as one self-contained HTML file, report.html (the main job).

    Sections 3–4 and Appendices B–D, Figs. 3–7 and Table 3, each beside the value the
    paper prints; figures, equations (MathML) and animations are embedded; the data
    files (CSV, NPZ, PNG, SVG) are written beside it and linked.
    """
    from appell.report import write_report

    _check_report_model(model_name)
    with staged_output(out) as stage:
        index = write_report(stage, model=model_name, console=console, animations=animations)
    size = (out / index.name).stat().st_size / 1e6
    console.print(f"[green]report written:[/green] {out / index.name} ({size:.1f} MB)", highlight=False)


def _print_sampled(model: Any, pd: Any, rate: float | None, delay: int, values: dict[str, float]) -> None:
    """The sampled loop's spectral radius at ``rate`` (when given) and the lowest stable rate."""
    from appell.analysis.sampled import minimum_sample_rate, sampled_stability
    from appell.control import PD

    law = pd if pd is not None else PD()
    late = f", {delay} sample{'s' if delay != 1 else ''} of delay"
    if rate is not None:
        rho = sampled_stability(model, law, rate, delay, **values)
        verdict = "[green]stable[/green]" if rho < 1.0 else "[red]unstable[/red]"
        console.print(f"sampled at {rate:g} Hz{late}: spectral radius [bold]{rho:.6f}[/bold] ({verdict})")
    try:
        lowest = minimum_sample_rate(model, law, delay, **values)
    except InvalidInputError as exc:  # a continuous loop that is not stable: no rate helps
        console.print(f"minimum sample rate{late}: none ({exc})")
        return
    console.print(f"minimum sample rate{late}: [bold]{lowest:.1f}[/bold] Hz (exact zero-order-hold discretization)")


@app.command()
def equations(
    latex: Annotated[bool, typer.Option("--latex", help="LaTeX")] = False,
    text: Annotated[bool, typer.Option("--text", help="Plain text (default)")] = False,
    c: Annotated[bool, typer.Option("--c", help="Generated C code of the rhs")] = False,
    out: Annotated[
        Path | None, typer.Option(help="Write to this file instead of stdout (.txt, .tex with --latex, .c with --c)")
    ] = None,
    model_name: ModelOpt = None,
) -> None:
    """Print a model's equations of motion: kinematics (eq. 19) and Appell equations (eq. 51).

    A model in implicit form (the Whipple bicycle) prints its kinematic equations, constraints
    and generalized active forces (its mass matrix is assembled numerically).
    """
    from appell.equations import equations_c, equations_latex, equations_text
    from appell.models.registry import model_class

    if sum([latex, text, c]) > 1:
        raise InvalidInputError("choose one of --latex, --text, --c")
    fmt = "latex" if latex else "c" if c else "text"
    if out is not None:
        _check_suffix(out, fmt, _EQUATION_FORMATS, given=latex or c or text, strict=False)
    cls = model_class(model_name) if model_name is not None else None
    body = equations_latex(cls) if latex else equations_c(cls) if c else equations_text(cls)
    if out is not None:
        _check_target(out)
        _write_text_atomic(out, body)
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
    rate: Annotated[
        float | None, typer.Option("--rate", help="Sample rate (Hz) of the law: the sampled loop's spectral radius")
    ] = None,
    delay: Annotated[
        int | None, typer.Option("--delay", help="Samples of delay of the sampled law (default 0 with --rate)")
    ] = None,
) -> None:
    """Eigenvalues and modes of the linearization at a steady motion, and the closed loop for given gains.

    With ``--rate`` and/or ``--delay``: the exactly discretized loop of the law (the PD law with
    ``--gains``, else the model's gains) sampled at ``--rate`` Hz and applied ``--delay`` samples
    late (spectral radius, stable below 1), and the lowest stable sample rate.
    """
    from appell.analysis.summary import linear_summary

    model = _model(param, model_name)
    values = _operating_point(model, {"speed": speed, "omega_b": omega_b, "omega_s": omega_s}, op)
    pd = _gains(gains, model)
    if rate is not None and not (math.isfinite(rate) and rate > 0):
        raise InvalidInputError(f"--rate {rate:g}: give a positive finite sample rate in Hz")
    if delay is not None and not 0 <= delay <= 1000:
        raise InvalidInputError(f"--delay {delay}: give a whole number of samples from 0 to 1000")
    if (rate is not None or delay is not None) and pd is None and not type(model).gain_names():
        raise InvalidInputError(f"--rate/--delay: {type(model).name} declares no PD law to sample; leave them out")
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
    if rate is not None or delay is not None:
        _print_sampled(model, pd, rate, delay or 0, values)


@app.command()
def simulate(
    scenario: Annotated[str, typer.Argument(help="Scenario TOML file or shipped name (table3-set2)")],
    out: Annotated[Path, typer.Option(help="Output folder")] = Path("out"),
    animate: Annotated[bool, typer.Option("--animate", help="Also write an HTML animation")] = False,
) -> None:
    """Run one scenario; write the solution (CSV, NPZ), its figures, and a summary."""
    from rich.progress import SpinnerColumn, TextColumn, TimeElapsedColumn

    from appell.progress import make_progress
    from appell.scenario import load_scenario
    from appell.viz.figures import run_figures, save_figure

    sc = load_scenario(scenario)
    model = sc.model_class()
    name = sc.output.name
    with (
        staged_output(out) as stage,
        make_progress(console, SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn()) as progress,
    ):
        task = progress.add_task(f"simulating {name} ({sc.solver.method}, {sc.solver.t_final:g} s)")
        sol = sc.run()
        progress.update(task, description=f"writing {name}")
        if sc.output.csv:
            sol.to_csv(stage / f"{name}.csv")
        if sc.output.npz:
            sol.to_npz(stage / f"{name}.npz")
        if sc.motors and sc.output.csv:
            from appell.actuators import write_motor_csv

            write_motor_csv(sol, stage / f"{name}_motors.csv")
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
    summary = sc.summary(sol)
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
    _print_actuators_and_path(sol, cls)
    sampled = summary.get("sampling")
    if sampled:
        d = sampled["delay_samples"]
        console.print(
            f"controller sampled at {sampled['rate_hz']:g} Hz, {d} sample{'s' if d != 1 else ''} of delay "
            "(held commands: the <input>_cmd columns)"
        )
    if summary.get("estimator"):
        from appell.estimation import estimator_summary_line

        console.print(estimator_summary_line(summary["estimator"]), highlight=False)
    _print_components(model, summary)
    if summary.get("motors"):
        from appell.actuators import motor_summary_line

        for motor, entry in summary["motors"].items():
            console.print(motor_summary_line(motor, entry), highlight=False)
    console.print(f"written to {out}/")


def _print_components(model: Any, summary: dict[str, Any]) -> None:
    """The summary line of each component the model declares (a tyre run's friction use)."""
    from appell.models.components import components_of

    for component in components_of(model):
        line = component.summary_line(summary.get(component.section)) if component.section else None
        if line:
            console.print(line, highlight=False)


def _print_actuators_and_path(sol: Any, model_cls: Any) -> None:
    """Saturation fractions, peak flywheel speeds and, for a path run, its metrics (issue #13).

    The time at the torque limit is shown for the motors that have one ("no torque limit"
    when none has); the flywheel speeds are labelled with the rates they are, ``alpha_dot``
    (the rate of the coordinate ``model_cls.motor_coordinates`` names), not the motors' torques.
    """
    from appell.control.limits import motor_coordinates

    act = sol.meta.get("actuators")
    if act:
        limits = act.get("torque_limit", {})
        limited = [k for k in act["saturation_fraction"] if math.isfinite(limits.get(k, math.inf))]
        if limited:
            sat = ", ".join(
                f"{k} {100 * act['saturation_fraction'][k]:.2f} % (limit {limits[k]:g} N m)" for k in limited
            )
            console.print(f"time at the torque limit: {sat}")
        else:
            console.print("no torque limit")
        if act["peak_flywheel_rate"]:
            coords = motor_coordinates(model_cls)
            peaks = act["peak_flywheel_rate"].items()
            rates = ", ".join(f"{coords[k] + '_dot' if k in coords else k} {v:.4g} rad/s" for k, v in peaks)
            console.print(f"peak flywheel speeds: {rates}")
    nm = sol.meta.get("nmpc")
    if nm and nm.get("solve_time_s"):
        statuses = ", ".join(f"{k} {v}" for k, v in nm["status_counts"].items())
        console.print(
            f"NMPC ({nm['mode']}, {nm['rate_hz']:g} Hz): {len(nm['solve_time_s'])} control steps, solve time median "
            f"{1e3 * nm['median_solve_time_s']:.2f} ms, 99th percentile {1e3 * nm['p99_solve_time_s']:.2f} ms; "
            f"QP status: {statuses}",
            highlight=False,
        )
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
            closure = pm["closure_error"]
            if math.isfinite(closure):
                console.print(f"closure error: {closure:.4g} m")
            else:  # no sample after 75 % of the profile: the run ended before it came back
                console.print("closure error: none (the run ended before its return to the start)")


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
        from appell._validate import format_bytes

        # per speed: the eigenvalues (complex) and a Jacobian of the largest shipped model (14 states)
        need = format_bytes(max(n, 0) * (14 * 16 + 14 * 14 * 8))
        raise InvalidInputError(f"--n {n}: give between 2 and 100000 speeds ({n} speeds would need about {need})")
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
    out: Annotated[
        Path | None,
        typer.Option(help="Output file: .html, or .gif with --gif, .mp4 with --mp4 (default: RUN with that suffix)"),
    ] = None,
    gif: Annotated[bool, typer.Option("--gif", help="Write an animated GIF")] = False,
    mp4: Annotated[bool, typer.Option("--mp4", help="Write an MP4 (needs ffmpeg)")] = False,
    fps: Annotated[int | None, typer.Option(help="Frames per second")] = None,
) -> None:
    """Animate a simulated run: interactive 3D HTML (default), GIF or MP4.

    The run's model (saved in the file) says what to draw (its geometry()). The suffix of
    --out must match the format: a GIF is not written into x.html.
    """
    from appell.viz.animation import write_html, write_video

    if gif and mp4:
        raise InvalidInputError("choose one of --gif and --mp4")
    if fps is not None and fps <= 0:
        raise InvalidInputError(f"--fps {fps}: must be a positive integer")
    fmt = "gif" if gif else "mp4" if mp4 else "html"
    target = out or run.with_suffix(f".{fmt}")
    _refuse_same_file(run, target)
    if out is not None:
        _check_target(out)
        _check_suffix(out, fmt, _ANIMATE_FORMATS, given=gif or mp4, strict=True)
    sol = _load_solution(run)
    if fmt != "html":
        from appell.progress import make_progress

        with make_progress(console) as progress:
            task = progress.add_task(f"rendering {target.name} frames", total=None)

            def frame(done: int, total: int) -> None:
                progress.update(task, completed=done, total=total)

            path = write_video(sol, target, fps=fps or 20, fmt=fmt, progress=frame)
    else:
        path = write_html(sol, target, fps=fps or 60)
    console.print(f"written: {path}")


def _refuse_same_file(run: Path, target: Path) -> None:
    """Refuse an output that is the input (it would be replaced by the animation)."""
    same = run.resolve() == target.resolve()
    if not same and run.exists() and target.exists():
        try:
            same = os.path.samefile(run, target)
        except OSError:
            same = False
    if same:
        raise InvalidInputError(
            f"--out {target}: is the input run itself and would be overwritten; give another output file "
            "(e.g. --out run.html)"
        )


def _load_solution(run: Path) -> Any:
    """:meth:`Solution.load` with every kind of damaged file as one ``InvalidInputError``."""
    import zipfile

    from appell.simulate import Solution

    if run.exists() and not run.is_file():
        raise InvalidInputError(f"{run}: not a regular file; give a run written by `appell simulate` (.npz or .csv)")
    if run.is_file() and run.suffix != ".csv":
        # check the archive first: numpy leaves the file open when the zip is damaged
        try:
            with zipfile.ZipFile(run) as archive:
                names = set(archive.namelist())
        except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InvalidInputError(
                f"{run}: not a readable solution file ({first[:200]}); give a run written by `appell simulate`"
            ) from None
        wanted = {f"{k}.npy" for k in ("t", "x", "u", "status", "state_names", "meta")}
        if not wanted <= names:
            missing = ", ".join(sorted(k.removesuffix(".npy") for k in wanted - names))
            raise InvalidInputError(f"{run}: not a solution file written by `appell simulate` (no {missing})")
    try:
        return Solution.load(run)
    except AppellError:
        raise
    except (zipfile.BadZipFile, EOFError, UnicodeDecodeError, ValueError, KeyError, TypeError, OSError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InvalidInputError(
            f"{run}: not a readable solution file ({first[:200]}); give a run written by `appell simulate`"
        ) from None
