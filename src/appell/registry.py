"""Plug-in groups, low in the stack: paper packages and controllers, named, imported when asked for.

The layers above (analysis, viz, the report, scenario and sweep files) find what a paper
package contributes through this module, never by importing :mod:`appell.papers`: the
index below names each package by its import path, and :func:`paper` imports it on first
use — as an entry point names its object (``"package.module:attribute"``). The same holds
for the controllers a model declares as its default (:func:`controller`), so that
:mod:`appell.models` does not import :mod:`appell.control`. The models' own registry is
:mod:`appell.models.registry` (entry-point group ``appell.models``).

Paper packages
--------------
Each paper package (``appell.papers.<key>``) provides, at module level:

``MODELS`` : tuple of str
    Registry names (:mod:`appell.models.registry`) of the models it reports on.
``report_part(*, model, animations)`` : callable
    Its contribution to the report, an :class:`appell.report.ReportPart`.
``STUDIES`` : dict of str to callable, optional
    Named studies (``appell study NAME``).

and optionally a ``plugins`` module that registers its model-specific analysis summary and
run figures on import (:func:`load_plugins`).

Examples
--------
>>> from appell.registry import controller, papers_for
>>> [p.__name__ for p in papers_for("unicycle")]
['appell.papers.cao2024']
>>> type(controller("pd")).__name__
'PD'
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

from appell.errors import InvalidInputError

__all__ = [
    "CONTROLLERS",
    "PAPERS",
    "PaperEntry",
    "all_studies",
    "controller",
    "load_plugins",
    "paper",
    "papers_for",
    "register_controller",
    "shipped_files",
]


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


#: Controllers by name: the ``"module:attribute"`` path of a factory (a class, or a function
#: returning a controller), or the factory itself. A model declares its default controller
#: by one of these names (:meth:`appell.models.base.Model.default_controller`).
CONTROLLERS: dict[str, str | Callable[..., Any]] = {
    "pd": "appell.control.pd:PD",
}


def register_controller(name: str, factory: str | Callable[..., Any]) -> None:
    """Add (or replace) the controller factory ``name``: a ``"module:attribute"`` path or a callable.

    Parameters
    ----------
    name : str
        The name models and files use.
    factory : str or callable
        What :func:`controller` calls.
    """
    if not isinstance(name, str) or not name:
        raise InvalidInputError(f"a controller name must be a non-empty string, got {name!r}.")
    CONTROLLERS[name] = factory


def controller(name: str, *args: Any, **kwargs: Any) -> Any:
    """A new controller from the factory registered as ``name``, called with ``args``, ``kwargs``.

    Parameters
    ----------
    name : str
        A key of :data:`CONTROLLERS` (e.g. ``"pd"``).
    *args, **kwargs
        Passed to the factory.

    Raises
    ------
    InvalidInputError
        For a name that is not registered.
    """
    try:
        factory = CONTROLLERS[name]
    except KeyError:
        raise InvalidInputError(
            f"unknown controller {name!r}; registered controllers: {', '.join(sorted(CONTROLLERS))}."
        ) from None
    if isinstance(factory, str):
        module, _, attribute = factory.partition(":")
        factory = getattr(importlib.import_module(module), attribute)
    return factory(*args, **kwargs)
