"""Controllers by name: what a scenario's ``[controller] type`` names beyond the built-in laws.

The built-in types (``"pd"``, ``"default"``, ``"none"``, ``"path"``) are resolved by
:mod:`appell.scenario`; further ones come from

1. installed packages, through the entry-point group ``appell.controllers`` — a package adds
   a controller with, in its ``pyproject.toml``::

       [project.entry-points."appell.controllers"]
       saturated_pd = "my_package.laws:saturated_pd"

2. :func:`register` at run time (e.g. a controller written in a script).

The registered object is a factory ``factory(model, gains)``: it gets the scenario's model
and the ``[controller] gains`` (a tuple of floats, or ``None`` when the file gives none) and
returns a controller (an :class:`appell.control.Controller`, e.g. a
:class:`~appell.control.CompiledFunction`, or any callable ``k(x)``). A scenario file then
runs it with ``[controller] type = "<name>"``, and sweeps over such scenarios too.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from appell.errors import InvalidInputError

__all__ = ["BUILTIN_TYPES", "ENTRY_POINT_GROUP", "available_controllers", "controller_factory", "register"]

#: Entry-point group through which installed packages add controllers.
ENTRY_POINT_GROUP = "appell.controllers"

#: The ``[controller] type`` values appell resolves itself.
BUILTIN_TYPES = ("pd", "default", "none", "path")

ControllerFactory = Callable[[Any, "tuple[float, ...] | None"], Any]

_registered: dict[str, ControllerFactory] = {}
_loaded: dict[str, ControllerFactory] = {}


@functools.cache
def _entry_points() -> dict[str, Any]:
    # read once per process (scanning the installed distributions costs tens of ms)
    from importlib.metadata import entry_points

    try:
        return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # pragma: no cover - broken metadata of some other package
        return {}


def register(name: str, factory: ControllerFactory) -> ControllerFactory:
    """Make ``factory`` available as ``[controller] type = name``.

    Parameters
    ----------
    name : str
        The controller type (a word; not one of :data:`BUILTIN_TYPES`).
    factory : callable
        ``factory(model, gains)`` returning the controller (see the module docstring).

    Returns
    -------
    callable
        ``factory`` (so that ``register`` can be used in one line).
    """
    if not (isinstance(name, str) and name and name.replace("_", "").replace("-", "").isalnum()):
        raise InvalidInputError(f"controller name {name!r} must be a non-empty word (letters, digits, '_' or '-').")
    if name in BUILTIN_TYPES:
        raise InvalidInputError(f"controller name {name!r} is a built-in type; choose another name.")
    if not callable(factory):
        raise InvalidInputError(
            f"register({name!r}, {factory!r}): the factory must be callable as factory(model, gains)."
        )
    _registered[name] = factory
    return factory


def available_controllers() -> list[str]:
    """Every ``[controller] type`` a scenario accepts: the built-in ones, then the others sorted."""
    extra = sorted((set(_entry_points()) | set(_registered)) - set(BUILTIN_TYPES))
    return [*BUILTIN_TYPES, *extra]


def controller_factory(name: str) -> ControllerFactory:
    """The factory registered as ``name`` (at run time or by an installed package).

    Raises
    ------
    InvalidInputError
        For an unknown name (listing the available ones) or a plug-in that does not load.
    """
    if name in _registered:
        return _registered[name]
    if name in _loaded:
        return _loaded[name]
    ep = _entry_points().get(name)
    if ep is None:
        raise InvalidInputError(
            f"controller type {name!r} is not known; choose one of {', '.join(available_controllers())}."
        )
    try:
        factory = ep.load()
    except Exception as exc:
        raise InvalidInputError(
            f"the controller plug-in {name!r} ({ep.value}) does not load: {type(exc).__name__}: {exc}"
        ) from exc
    if not callable(factory):
        raise InvalidInputError(
            f"the controller plug-in {name!r} ({ep.value}) is not callable as factory(model, gains)."
        )
    _loaded[name] = factory
    return factory
