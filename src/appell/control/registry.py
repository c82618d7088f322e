"""Controllers by name: what a scenario's ``[controller] type`` names beyond the built-in laws.

The one controller registry is :mod:`appell.registry` (low in the stack, so that a model
names its default controller without importing :mod:`appell.control`); this module
re-exports its scenario-facing part under the names the how-to uses. The built-in types
(``"pd"``, a registered factory, and the scenario keywords ``"default"``, ``"none"``,
``"path"``) are resolved by :mod:`appell.scenario`; further ones come from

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

from appell.registry import BUILTIN_CONTROLLERS as BUILTIN_TYPES
from appell.registry import CONTROLLER_ENTRY_POINT_GROUP as ENTRY_POINT_GROUP
from appell.registry import CONTROLLERS as _registered  # noqa: F401 - the registry's own dict (tests pop from it)
from appell.registry import ControllerFactory, available_controllers, controller_factory
from appell.registry import register_controller as register

__all__ = [
    "BUILTIN_TYPES",
    "ENTRY_POINT_GROUP",
    "ControllerFactory",
    "available_controllers",
    "controller_factory",
    "register",
]
