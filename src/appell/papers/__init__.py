"""Paper packages: what is specific to one publication, built only on appell's public API.

Each paper package (``appell.papers.<key>``) holds the scenario files
(``scenarios/*.toml``) and sweep files (``sweeps/*.toml``) of the paper, the studies
built on them, the figure styles of its figures, and the sections the report
(:func:`appell.report.write_report`) shows for the models it reports on. This module is
the index: it names the packages and the models they report on without importing them;
a package is imported only when it is asked for.

A paper package provides, at module level:

``MODELS`` : tuple of str
    Registry names (:mod:`appell.models.registry`) of the models it reports on.
``report_part(*, model, animations)`` : callable
    Its contribution to the report, an :class:`appell.report.ReportPart`.
``STUDIES`` : dict of str to callable, optional
    Named studies (``appell study NAME``).

Examples
--------
>>> from appell.papers import papers_for
>>> [p.__name__ for p in papers_for("unicycle")]
['appell.papers.cao2024']
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

from appell.errors import InvalidInputError

__all__ = ["PAPERS", "PaperEntry", "all_studies", "load_plugins", "paper", "papers_for", "shipped_files"]


@dataclass(frozen=True)
class PaperEntry:
    """One paper package of the index.

    Attributes
    ----------
    module : str
        Import path of the package.
    models : tuple of str
        Registry names of the models its report sections are about.
    citation : str
        The publication, in one line.
    """

    module: str
    models: tuple[str, ...]
    citation: str = ""


#: The paper packages by key, resolved lazily by :func:`paper`.
PAPERS: dict[str, PaperEntry] = {
    "cao2024": PaperEntry(
        "appell.papers.cao2024",
        ("unicycle",),
        "Cao, Bui, Takács, Orosz (2024): Autonomous Unicycle: Modeling, Dynamics, and Control",
    ),
    "meijaard2007": PaperEntry(
        "appell.papers.meijaard2007",
        ("whipple",),
        "Meijaard, Papadopoulos, Ruina, Schwab (2007): Linearized dynamics equations for the balance and "
        "steer of a bicycle: a benchmark and review",
    ),
}


def paper(key: str) -> ModuleType:
    """The paper package registered as ``key`` (imported on first use).

    Raises
    ------
    InvalidInputError
        For a key that is not in :data:`PAPERS`.
    """
    try:
        entry = PAPERS[key]
    except KeyError:
        raise InvalidInputError(f"unknown paper {key!r}; available papers: {', '.join(sorted(PAPERS))}.") from None
    return importlib.import_module(entry.module)


def papers_for(model_name: str) -> list[ModuleType]:
    """The paper packages that report on the model ``model_name``, in index order.

    Parameters
    ----------
    model_name : str
        A registry name such as ``"unicycle"``.

    Returns
    -------
    list of module
        Empty when no paper reports on that model.
    """
    return [paper(key) for key, entry in PAPERS.items() if model_name in entry.models]


def load_plugins(model_name: str) -> None:
    """Import the ``plugins`` module of every paper about ``model_name``.

    A paper's plug-ins register its model-specific analysis summary and root locus
    (:func:`appell.analysis.summary.register_analysis`) and run figures
    (:func:`appell.viz.figures.register_run_figures`) on import.
    """
    for package in papers_for(model_name):
        try:
            importlib.import_module(f"{package.__name__}.plugins")
        except ModuleNotFoundError as exc:
            if exc.name != f"{package.__name__}.plugins":
                raise


def all_studies() -> dict[str, Any]:
    """Every paper's named studies (``STUDIES``), earlier papers winning on a clash."""
    out: dict[str, Any] = {}
    for key in PAPERS:
        for name, fn in getattr(paper(key), "STUDIES", {}).items():
            out.setdefault(name, fn)
    return out


def shipped_files(kind: Literal["scenarios", "sweeps"]) -> dict[str, Path]:
    """TOML files shipped in ``appell/<kind>/`` and in every ``appell/papers/*/<kind>/``.

    Parameters
    ----------
    kind : {"scenarios", "sweeps"}
        Which folder to look in.

    Returns
    -------
    dict of str to Path
        By file stem; a file of appell's own folder wins over a paper's, and papers are
        read in alphabetical order (the first one wins on a clash).
    """
    roots = [resources.files("appell") / kind]
    papers = resources.files("appell") / "papers"
    if papers.is_dir():
        roots += [d / kind for d in sorted(papers.iterdir(), key=lambda d: d.name) if d.is_dir()]
    out: dict[str, Path] = {}
    for root in roots:
        if not root.is_dir():
            continue
        for p in sorted(root.iterdir(), key=lambda p: p.name):
            if p.name.endswith(".toml"):
                out.setdefault(p.name.removesuffix(".toml"), Path(str(p)))
    return out
