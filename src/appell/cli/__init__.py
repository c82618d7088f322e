"""The ``appell`` command line: report, equations, analyze, simulate, locus, animate, plan, sweep, study.

A thin layer: it parses and validates, calls library functions, and turns every
domain error into one line on stderr with exit code 2.

The code lives by concept: :mod:`appell.cli._shared` (the app, the consoles, the staged
output, option parsing), :mod:`appell.cli.commands` (the commands of one model or one run)
and :mod:`appell.cli.sweeps` (sweep and study), :mod:`appell.cli.planning` (plan); this
module holds :func:`main`, the entry point, and re-exports ``app`` and :func:`staged_output`.
"""

from __future__ import annotations

import os
import sys

import typer

# the commands register themselves on ``app`` when imported, in this order (the order of the
# help screen): the single-run commands first, then sweep and study
import appell.cli.commands
import appell.cli.planning
import appell.cli.sweeps  # noqa: F401
from appell.cli._shared import _fail, _os_reason, app, console, err_console, staged_output
from appell.cli.sweeps import _print_study_help
from appell.errors import AppellError

__all__ = ["app", "console", "main", "staged_output"]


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
