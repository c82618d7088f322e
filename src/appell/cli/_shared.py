"""What the commands of the ``appell`` command line share: the app, the consoles, the staged output, option parsing.

``app`` (the Typer application) and its root callback (``--version``), the consoles the
commands print to, :func:`staged_output` (a command's files appear together or not at all),
the ``--param`` / ``--op`` / ``--gains`` parsers, the output-format checks and ``_fail``
(one line ``error: ...`` on stderr, exit code 2).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console

from appell.errors import AppellError, InvalidInputError

__all__ = ["app", "console", "err_console", "staged_output"]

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


def _fail(msg: str) -> NoReturn:
    """Print ``error: msg`` (one line, no markup) and exit with code 2."""
    err_console.print(f"error: {msg}", highlight=False, soft_wrap=True, markup=False)
    raise SystemExit(2) from None
