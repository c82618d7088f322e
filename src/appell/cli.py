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
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console
from rich.table import Table

from appell.errors import AppellError, InvalidInputError

__all__ = ["app", "main"]

app = typer.Typer(
    add_completion=True,
    no_args_is_help=True,
    help=(
        "Gibbs–Appell dynamics of nonholonomic vehicles: derive, analyse, control, simulate. "
        "`appell report` reproduces the seed paper (Cao, Bui, Takács, Orosz) as one HTML file."
    ),
)
console = Console()
err_console = Console(stderr=True)


def _hide_flag_types() -> None:
    """Show no ``<bool>`` type after flags such as ``--help`` or ``--gif`` in the help screens.

    Typer's rich help prints the value type of every option, flags included, as if they
    took a value; a flag takes none.
    """
    from typer import core

    original = core.TyperOption.display_type_rich
    if getattr(original, "_appell_flags", False):
        return

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        if getattr(self, "is_flag", False) or getattr(self, "count", False):
            return None
        return original(self, ctx)

    display_type_rich._appell_flags = True  # type: ignore[attr-defined]
    core.TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


_hide_flag_types()


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("appell")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        from appell import __version__

        return __version__


def _print_version(value: bool) -> None:
    if value:
        console.print(f"appell {_version()}", highlight=False)
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_print_version, is_eager=True, help="Print the version and exit."),
    ] = False,
) -> None:
    """Gibbs–Appell dynamics of nonholonomic vehicles: derive, analyse, control, simulate.

    `appell report` reproduces the seed paper (Cao, Bui, Takács, Orosz) as one HTML file.
    Shell completion: `appell --install-completion` (bash, zsh, fish, PowerShell).
    """


class _Fail(Exception):
    """A user error to be reported as one line with exit code 2."""


def _check_target(path: Path) -> None:
    """Refuse an output file target that cannot be replaced (a folder, or below a file)."""
    if path.is_dir() and not path.is_symlink():
        raise InvalidInputError(f"{path}: is a folder, cannot write the file there; remove or rename it.")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InvalidInputError(f"{path}: {parent} is a file, not a folder; choose another --out.")
            break


@contextmanager
def staged_output(out: Path) -> Iterator[Path]:
    """Write into a temporary folder and move the files into ``out`` only on success.

    An existing output is never overwritten by a run that fails: every target is
    checked before anything is moved, and if a move fails anyway the files already
    moved are put back (the previous run's files are restored) and the stage is removed.
    """
    _check_out_folder(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=f".{out.name[:40]}-", dir=out.parent))
    except OSError as exc:
        raise InvalidInputError(f"--out {out}: cannot create the output folder ({_os_reason(exc)})") from None
    try:
        yield stage
        _commit_stage(stage, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _check_out_folder(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InvalidInputError(f"--out {out}: exists and is not a folder; give a folder to write into.")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise InvalidInputError(f"--out {out}: {parent} is a file, not a folder; give a folder path.")
            break


def _commit_stage(stage: Path, out: Path) -> None:
    """Move the staged files into ``out``: all targets checked first, rolled back on failure."""
    files = [p for p in sorted(stage.rglob("*")) if not p.is_dir()]
    targets = [out / p.relative_to(stage) for p in files]
    for target in targets:
        _check_target(target)
    backup = stage / ".previous"
    moved: list[tuple[Path, Path | None]] = []  # (target, its backup or None)
    try:
        out.mkdir(parents=True, exist_ok=True)
        for k, (path, target) in enumerate(zip(files, targets)):
            target.parent.mkdir(parents=True, exist_ok=True)
            saved: Path | None = None
            if os.path.lexists(target):  # a link is moved aside as a link (its target is never touched)
                saved = backup / str(k)
                saved.parent.mkdir(parents=True, exist_ok=True)
                os.replace(target, saved)
            moved.append((target, saved))
            os.replace(path, target)
    except OSError as exc:
        for target, saved in reversed(moved):
            try:
                if saved is not None:
                    os.replace(saved, target)
                else:
                    target.unlink(missing_ok=True)
            except OSError:  # pragma: no cover - best effort
                pass
        raise InvalidInputError(
            f"--out {out}: could not move the results into place ({_os_reason(exc)}); the previous files are unchanged"
        ) from None


def _os_reason(exc: OSError) -> str:
    """``strerror: filename`` of an OSError, on one line."""
    reason = exc.strerror or type(exc).__name__
    name = exc.filename if exc.filename is not None else ""
    return f"{reason}: {name}" if name else reason


def _write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in its folder (the old file stays on failure)."""
    from appell._atomic import atomic_write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, text)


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
    """``a`` or ``a ± bi`` with four decimals, never ``-0.0000``."""
    from appell.report import format_number

    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return format_number(z.real)
    return f"{format_number(z.real)} {'+' if z.imag >= 0 else '-'} {abs(z.imag):.4f}i"


ModelOpt = Annotated[str | None, typer.Option("--model", "-m", help="Model name (appell.models.registry)")]
OpOpt = Annotated[list[str] | None, typer.Option("--op", help="Operating-point keyword KEY=VALUE (SI units)")]
ParamOpt = Annotated[list[str] | None, typer.Option("--param", "-p", help="Model parameter NAME=VALUE (SI units)")]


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


@dataclass(frozen=True)
class _Format:
    """An output format of a command: the flag that selects it, what it writes, its file suffixes."""

    flag: str
    what: str
    suffixes: tuple[str, ...]


#: Formats of `appell equations` (plain text is the default).
_EQUATION_FORMATS = {
    "text": _Format("--text", "plain text", (".txt",)),
    "latex": _Format("--latex", "LaTeX", (".tex",)),
    "c": _Format("--c", "C code", (".c", ".h")),
}
#: Formats of `appell animate` (HTML is the default).
_ANIMATE_FORMATS = {
    "html": _Format("", "an HTML page", (".html", ".htm")),
    "gif": _Format("--gif", "a GIF", (".gif",)),
    "mp4": _Format("--mp4", "an MP4 video", (".mp4",)),
}


def _check_suffix(out: Path, fmt: str, formats: dict[str, _Format], *, given: bool, strict: bool) -> None:
    """Refuse an ``--out`` whose suffix names another format than the one the flags chose.

    Writing GIF bytes into ``x.html`` (or LaTeX into ``x.c``) gives a file that nothing
    opens as what its name says; the flag and the suffix must agree, and the error names
    both and the two ways to make them agree.

    Parameters
    ----------
    out : Path
        The ``--out`` file.
    fmt : str
        Key of the chosen format in ``formats``.
    formats : dict
        The command's formats.
    given : bool
        Whether the format's flag was given (else it is the command's default).
    strict : bool
        The suffix must be one of the chosen format's; otherwise only a suffix of another
        format is refused (a plain-text file may be called anything).
    """
    suffix = out.suffix.lower()
    chosen = formats[fmt]
    if suffix in chosen.suffixes:
        return
    writes = f"{chosen.flag} writes" if given else "by default the command writes"
    fix = out.with_suffix(chosen.suffixes[0]).name
    for other in formats.values():
        if suffix not in other.suffixes:
            continue
        if not other.flag:  # the other format is the default one
            switch = f"leave out {chosen.flag}"
        elif given:
            switch = f"give {other.flag} instead of {chosen.flag}"
        else:
            switch = f"add {other.flag}"
        raise InvalidInputError(
            f"--out {out}: the suffix {suffix} is for {other.what}, but {writes} {chosen.what}; "
            f"use --out {fix}, or {switch} to write {other.what}"
        )
    if strict:
        known = ", ".join(f"{'/'.join(f.suffixes)} ({f.flag or 'the default'})" for f in formats.values())
        found = f"the suffix {suffix} is not one of {known}" if suffix else f"no suffix; give one of {known}"
        raise InvalidInputError(f"--out {out}: {found}; {writes} {chosen.what}: use --out {fix}")


def _check_report_model(name: str) -> None:
    """Refuse a model no paper package reports on, naming those that have reports."""
    from appell.models.registry import model_class
    from appell.papers import PAPERS, papers_for

    model_class(name)  # an unknown model: the registry's error, with the known names
    if not papers_for(name):
        have = ", ".join(f"{m} ({key})" for key, entry in PAPERS.items() for m in entry.models)
        raise InvalidInputError(
            f"--model {name}: no report for this model; `appell report` reports on {have}. "
            f"For {name} use appell analyze, locus or equations --model {name}, or appell simulate with a scenario"
        )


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
    from appell.models.registry import model_class
    from appell.report import equations_c, equations_latex, equations_text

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
    _print_components(model, summary)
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
        err_console.print(f"interrupted: {done} of {sw.n_chunks} chunks are saved in {target}; run again to resume")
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
                "stability-map, basin, robustness, tyre-friction, lane-change (cao2024),"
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
    )
    target = out or Path("studies") / name
    _check_out_folder(target)
    try:
        res = STUDIES[name](
            target, fine=fine, scheduler=scheduler, n_workers=workers, progress=console if progress else False, **extra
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
}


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
    others = [o.split()[0] for k, (o, _) in _STUDY_OPTIONS.items() if all(o != r[0] for r in rows)]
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
    }
    for key, value in given.items():
        if value is None:
            continue
        flag = flags[key]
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


def _fail(msg: str) -> NoReturn:
    """Print ``error: msg`` (one line, no markup) and exit with code 2."""
    err_console.print(f"error: {msg}", highlight=False, soft_wrap=True, markup=False)
    raise SystemExit(2) from None


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app, mapping domain errors to one line and exit code 2.

    Without arguments it prints the help and exits with 0.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:
        args = ["--help"]
    if _print_study_help(args):
        return
    try:
        rc = app(args=args, prog_name="appell", standalone_mode=False)
    except AppellError as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        _fail(msg)
    except OSError as exc:  # disk full, name too long, permission denied, not a folder, ...
        _fail(_os_reason(exc))
    except MemoryError:
        _fail("out of memory; reduce the problem size (runs, samples, speeds or duration)")
    except typer.Abort:  # Ctrl-C: the staged output is already removed
        err_console.print("aborted")
        _interrupted_exit(1, argv)
    except SystemExit:
        raise
    except Exception as exc:
        # usage errors: click's ClickException, or the copy typer vendors (typer._click)
        if hasattr(exc, "format_message") and isinstance(getattr(exc, "exit_code", None), int):
            err_console.print(f"error: {exc.format_message()}", highlight=False, soft_wrap=True, markup=False)
            raise SystemExit(getattr(exc, "exit_code", 2)) from None
        raise
    if isinstance(rc, int) and rc:  # e.g. 130 after Ctrl-C in non-standalone mode
        if rc == 130:
            _interrupted_exit(rc, argv)
        raise SystemExit(rc)


def _interrupted_exit(code: int, argv: list[str] | None) -> None:
    """Leave after Ctrl-C (the staged output is already removed).

    From the command line the process ends at once: an abandoned compiled run may still be
    computing in its worker thread, and finalizing the interpreter around it costs a few
    tenths of a second, more on a loaded machine. In-process callers (tests) get SystemExit.
    """
    if argv is None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    raise SystemExit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
