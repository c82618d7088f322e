"""One registry of models: scenario files, sweeps and the CLI name a model, this resolves it.

Models come from three places, later ones overriding earlier ones:

1. appell's own (``unicycle``, ``rolling_disc``, ``whipple``, ``tyre_unicycle``,
   ``tyre_unicycle_mf``, ``tyre_unicycle_lag``, ``tyre_unicycle_mf_lag``);
2. installed packages, through the entry-point group ``appell.models`` — a package adds
   a model with, in its ``pyproject.toml``::

       [project.entry-points."appell.models"]
       sleigh = "my_package.sleigh:ChaplyginSleigh"

3. :func:`register` at run time (e.g. a model written in a script).
"""

from __future__ import annotations

import functools
import importlib
from typing import Any

from appell.errors import InvalidInputError
from appell.models.base import Model

__all__ = [
    "DEFAULT_MODEL",
    "ENTRY_POINT_GROUP",
    "available_models",
    "create_model",
    "model_class",
    "register",
    "runtime_registered",
]

#: The model of a scenario or sweep file that names none (the seed paper's unicycle).
DEFAULT_MODEL = "unicycle"

#: Entry-point group through which installed packages add models.
ENTRY_POINT_GROUP = "appell.models"

_BUILTIN: dict[str, str] = {
    "unicycle": "appell.models.unicycle:Unicycle",
    "rolling_disc": "appell.models.rolling_disc:RollingDisc",
    "whipple": "appell.models.bicycle:WhippleBicycle",
    "tyre_unicycle": "appell.models.tyre_unicycle:TyreUnicycle",
    "tyre_unicycle_mf": "appell.models.tyre_unicycle:MagicFormulaTyreUnicycle",
    "tyre_unicycle_lag": "appell.models.tyre_unicycle:LaggedTyreUnicycle",
    "tyre_unicycle_mf_lag": "appell.models.tyre_unicycle:LaggedMagicFormulaTyreUnicycle",
}
_registered: dict[str, type[Model]] = {}
_resolved: dict[str, type[Model]] = {}


@functools.cache
def _entry_points() -> dict[str, Any]:
    # read once per process: scanning the installed distributions costs ~45 ms, and sweeps
    # look a model up several times per run
    from importlib.metadata import entry_points

    try:
        return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # pragma: no cover - broken metadata of some other package
        return {}


def register(name: str, cls: type[Model]) -> type[Model]:
    """Make ``cls`` available as ``name`` (scenario ``[model] name``, ``--model``).

    Parameters
    ----------
    name : str
        Registry name.
    cls : type
        A :class:`~appell.models.base.Model` subclass.

    Returns
    -------
    type
        ``cls`` (so that ``register`` can be used as ``register("x", X)`` in one line).
    """
    if not (isinstance(cls, type) and issubclass(cls, Model)):
        raise InvalidInputError(
            f"register({name!r}, {cls!r}): the model must be a subclass of appell.models.base.Model."
        )
    if not name or not name.replace("_", "").replace("-", "").isalnum():
        raise InvalidInputError(f"model name {name!r} must be a non-empty word (letters, digits, '_' or '-').")
    _registered[name] = cls
    return cls


def runtime_registered(name: str) -> type[Model] | None:
    """The class registered as ``name`` with :func:`register` in this process, if any.

    Sweeps send such a class to their workers, which cannot import it by name.
    """
    return _registered.get(name)


def available_models() -> list[str]:
    """Names of every model that can be resolved, sorted."""
    return sorted(set(_BUILTIN) | set(_entry_points()) | set(_registered))


def model_class(name: str) -> type[Model]:
    """The model class registered as ``name``.

    Raises
    ------
    InvalidInputError
        For an unknown name (listing the available ones) or a registration that does not
        import.
    """
    if name in _registered:
        return _registered[name]
    known = _resolved.get(name)
    if known is not None:
        return known
    eps = _entry_points()
    try:
        if name in eps:
            cls = eps[name].load()
        elif name in _BUILTIN:
            module, _, attr = _BUILTIN[name].partition(":")
            cls = getattr(importlib.import_module(module), attr)
        else:
            raise InvalidInputError(f"unknown model {name!r}; available models: {', '.join(available_models())}.")
    except InvalidInputError:
        raise
    except (ImportError, AttributeError) as exc:
        raise InvalidInputError(f"model {name!r} is registered but cannot be imported: {exc}.") from None
    if not (isinstance(cls, type) and issubclass(cls, Model)):
        raise InvalidInputError(f"model {name!r} resolves to {cls!r}, which is not an appell Model subclass.")
    _resolved[name] = cls  # an entry point is loaded once per process (sweeps resolve it per run)
    return cls


def create_model(name: str, **params: float) -> Model:
    """An instance of the model ``name`` with the given parameters (SI units).

    Parameters
    ----------
    name : str
        A registered model name (:func:`available_models`).
    **params : float
        Parameter values by name (SI units); the others keep their defaults.
    """
    return model_class(name)(**params)
