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

import functools
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType
from typing import Any, Literal

from appell.errors import InvalidInputError

__all__ = [
    "BUILTIN_CONTROLLERS",
    "CONTROLLERS",
    "CONTROLLER_ENTRY_POINT_GROUP",
    "PAPERS",
    "SCENARIO_CONTROLLER_KEYWORDS",
    "ControllerFactory",
    "PaperEntry",
    "all_studies",
    "available_controllers",
    "controller",
    "controller_factory",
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


#: Entry-point group through which installed packages add controllers.
CONTROLLER_ENTRY_POINT_GROUP = "appell.controllers"

#: The ``[controller] type`` values a scenario resolves itself (they name no factory).
SCENARIO_CONTROLLER_KEYWORDS = ("default", "none", "path")

#: The built-in ``[controller] type`` values: ``"pd"`` (a factory of :data:`CONTROLLERS`)
#: and the scenario's keywords.
BUILTIN_CONTROLLERS = ("pd", *SCENARIO_CONTROLLER_KEYWORDS)

#: A controller factory: ``factory(model, gains)`` gets a model and a tuple of gains (or
#: ``None``: the law's own defaults, as for a model's default controller) and returns a new
#: controller (an :class:`appell.control.Controller` or any callable ``k(x)``).
ControllerFactory = Callable[[Any, "tuple[float, ...] | None"], Any]

#: Controllers by name: the ``"module:attribute"`` path of a factory ``factory(model, gains)``,
#: or the factory itself (:func:`register_controller` adds one). A model declares its default
#: controller by one of these names (:meth:`appell.models.base.Model.default_controller`), a
#: scenario runs one with ``[controller] type = "<name>"``; installed packages add more through
#: the entry-point group ``appell.controllers`` (:func:`controller_factory` reads it).
CONTROLLERS: dict[str, str | ControllerFactory] = {
    "pd": "appell.control.pd:pd_factory",
    "nmpc": "appell.control.nmpc:nmpc_factory",
}

#: Factories imported from a path of :data:`CONTROLLERS` or an entry point, by (name, path).
_loaded: dict[tuple[str, str], ControllerFactory] = {}


@functools.cache
def _controller_entry_points() -> dict[str, Any]:
    # read once per process (scanning the installed distributions costs tens of ms)
    try:
        return {ep.name: ep for ep in entry_points(group=CONTROLLER_ENTRY_POINT_GROUP)}
    except Exception:  # pragma: no cover - broken metadata of some other package
        return {}


def register_controller(name: str, factory: str | ControllerFactory) -> str | ControllerFactory:
    """Add (or replace) the controller factory ``name``: a ``"module:attribute"`` path or a callable.

    Parameters
    ----------
    name : str
        The name models and scenario files use (a word: letters, digits, ``_`` or ``-``; not
        one of the scenario's keywords ``"pd"``, ``"default"``, ``"none"``, ``"path"``).
    factory : str or callable
        ``factory(model, gains)`` returning a new controller, or its ``"module:attribute"``
        path (imported when first asked for).

    Returns
    -------
    str or callable
        ``factory`` (so that registering fits on one line).

    Raises
    ------
    InvalidInputError
        For a name that is not a word or is built in, or a factory that is neither callable nor
        a ``"module:attribute"`` path.
    """
    if not (isinstance(name, str) and name and name.replace("_", "").replace("-", "").isalnum()):
        raise InvalidInputError(
            f"controller name {name!r} must be a non-empty string, a word (letters, digits, '_' or '-')."
        )
    if name in BUILTIN_CONTROLLERS:
        raise InvalidInputError(f"controller name {name!r} is a built-in type; choose another name.")
    is_path = isinstance(factory, str) and ":" in factory
    if not (is_path or callable(factory)):
        raise InvalidInputError(
            f"register_controller({name!r}, {factory!r}): the factory must be callable as factory(model, gains) "
            "or a 'module:attribute' path to one."
        )
    CONTROLLERS[name] = factory
    return factory


def available_controllers() -> list[str]:
    """Every ``[controller] type`` a scenario accepts: the built-in ones, then the others sorted."""
    extra = sorted((set(_controller_entry_points()) | set(CONTROLLERS)) - set(BUILTIN_CONTROLLERS))
    return [*BUILTIN_CONTROLLERS, *extra]


def _find_factory(name: str) -> ControllerFactory | None:
    """The factory ``name`` (registered, or from an installed package), ``None`` when there is none."""
    registered = CONTROLLERS.get(name)
    if callable(registered):
        return registered
    if isinstance(registered, str):
        where, load = registered, lambda: _import_path(registered)
    else:
        ep = _controller_entry_points().get(name)
        if ep is None:
            return None
        where, load = ep.value, ep.load
    if (name, where) in _loaded:
        return _loaded[name, where]
    try:
        factory = load()
    except Exception as exc:
        raise InvalidInputError(
            f"the controller plug-in {name!r} ({where}) does not load: {type(exc).__name__}: {exc}"
        ) from exc
    if not callable(factory):
        raise InvalidInputError(f"the controller plug-in {name!r} ({where}) is not callable as factory(model, gains).")
    _loaded[name, where] = factory
    return factory


def _import_path(path: str) -> Any:
    module, _, attribute = path.partition(":")
    return getattr(importlib.import_module(module), attribute)


def controller_factory(name: str) -> ControllerFactory:
    """The factory ``factory(model, gains)`` registered as ``name`` (here or by an installed package).

    Raises
    ------
    InvalidInputError
        For an unknown name (listing the available ``[controller] type`` values) or a plug-in
        that does not load.
    """
    factory = _find_factory(name)
    if factory is None:
        raise InvalidInputError(
            f"controller type {name!r} is not known; choose one of {', '.join(available_controllers())}."
        )
    return factory


def controller(name: str, model: Any = None, gains: tuple[float, ...] | None = None) -> Any:
    """A new controller from the factory registered as ``name``: ``factory(model, gains)``.

    Parameters
    ----------
    name : str
        A key of :data:`CONTROLLERS` (e.g. ``"pd"``) or an installed package's controller.
    model : Model, optional
        The model it is for (a model's default controller is made for the model itself).
    gains : tuple of float, optional
        ``None`` (the default): the law's own defaults.

    Raises
    ------
    InvalidInputError
        For a name that is not registered.
    """
    factory = _find_factory(name)
    if factory is None:
        registered = sorted(set(CONTROLLERS) | set(_controller_entry_points()))
        raise InvalidInputError(f"unknown controller {name!r}; registered controllers: {', '.join(registered)}.")
    return factory(model, gains)
