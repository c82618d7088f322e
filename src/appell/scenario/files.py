"""Reading scenario files: shipped names, regular files, TOML, one-line validation errors."""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pydantic import (
    ValidationError,
)

from appell.errors import ScenarioError
from appell.scenario.core import Scenario
from appell.scenario.sections import _SectionError

__all__ = ["format_validation_error", "load_scenario", "shipped_scenarios"]


def more_errors(exc: ValidationError) -> str:
    """`` (and 2 more: a.b missing, c unknown key)``: the keys of the errors after the first, for one line.

    Parameters
    ----------
    exc : ValidationError
        pydantic's error, all of whose entries the line should name.
    """
    rest = exc.errors()[1:]
    if not rest:
        return ""
    named = []
    for err in rest[:5]:
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        what = {"missing": "missing", "extra_forbidden": "unknown key"}.get(err["type"], "invalid")
        named.append(f"{loc} {what}")
    tail = ", ..." if len(rest) > 5 else ""
    return f" (and {len(rest)} more: {', '.join(named)}{tail})"


def format_validation_error(exc: ValidationError, source: str) -> str:
    """One line naming the first offending key and the problem, and the keys of the others.

    Parameters
    ----------
    exc : ValidationError
        pydantic's error.
    source : str
        The file (or name) the values came from, said first.
    """
    err = exc.errors()[0]
    inner = (err.get("ctx") or {}).get("error")
    more = more_errors(exc)
    if isinstance(inner, _SectionError):
        return f"{source}: {inner.loc}: {inner.msg}{more}"
    loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
    msg = str(err["msg"]).removeprefix("Value error, ")
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif "input" in err and err["type"] not in ("missing",) and not isinstance(err["input"], dict):
        shown = repr(err["input"])
        msg = f"{msg} (got {shown if len(shown) <= 80 else shown[:77] + '...'})"
    return f"{source}: {loc}: {msg}{more}"


def shipped_scenarios() -> dict[str, Path]:
    """Scenario files shipped with the package, by name.

    Those of ``appell/scenarios/`` and of every paper package's ``scenarios/`` folder
    (:func:`appell.registry.shipped_files`), e.g. ``table3-set2`` of
    :mod:`appell.papers.cao2024`.
    """
    from appell.registry import shipped_files

    return shipped_files("scenarios")


def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except OSError:  # e.g. a name longer than 255 characters
        return False


def resolve_input_file(path: str | Path, shipped: Mapping[str, Path], what: str) -> Path:
    """The regular file ``path`` names, or the shipped file of that name.

    Raises
    ------
    ScenarioError
        If there is neither, the name is too long, or the path is not a regular file
        (a folder, a FIFO, a device: reading one could block forever).
    """
    p = Path(path)
    if not _exists(p):
        if str(path) in shipped:
            return shipped[str(path)]
        too_long = any(len(part.encode()) > 255 for part in p.parts)
        if too_long:
            raise ScenarioError(f"{str(path)[:60]}...: file name longer than 255 bytes; give a shorter path")
        names = ", ".join(sorted(shipped)) or "none"
        raise ScenarioError(f"{path}: no such {what} file (shipped {what}s: {names})")
    if not p.is_file():
        kind = "a folder" if p.is_dir() else "not a regular file (a FIFO, socket or device)"
        raise ScenarioError(f"{p}: is {kind}; give a {what} TOML file")
    return p


def read_toml(p: Path) -> dict[str, Any]:
    """Parse a TOML file, every failure as one-line :class:`ScenarioError`."""
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: invalid TOML: {str(exc).splitlines()[0]}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{p}: not a text file (not UTF-8); give a TOML file") from None
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read: {exc.strerror or exc}") from None
    except RecursionError:
        raise ScenarioError(f"{p}: invalid TOML: nested too deeply") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (or a shipped name such as ``table3-set2``).

    Raises
    ------
    ScenarioError
        One-line message naming the file, the key and the problem.
    """
    p = resolve_input_file(path, shipped_scenarios(), "scenario")
    data = read_toml(p)
    if not data:
        raise ScenarioError(
            f"{p}: the scenario file is empty; write at least one section, e.g. [solver] t_final = 5.0 "
            "(an empty file is refused rather than run with all defaults)"
        )
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(format_validation_error(exc, str(p))) from None
