"""Domain exceptions of appell.

Every error names the offending value, says why it is wrong and how to fix it.
They subclass the built-in ``ValueError`` / ``TypeError`` so generic handlers keep
working (the python-control convention).
"""

from __future__ import annotations

__all__ = [
    "AppellError",
    "CacheError",
    "InvalidInputError",
    "InvalidParameterError",
    "InvalidStateError",
    "ModelDefinitionError",
    "ScenarioError",
    "SingularKinematicsError",
]


class AppellError(Exception):
    """Base class of all appell errors."""


class ModelDefinitionError(AppellError, ValueError):
    """The mechanical system handed to :class:`~appell.mechanics.AppellMethod` is inconsistent."""


class InvalidParameterError(AppellError, ValueError):
    """A physical parameter is unknown, non-finite or outside its physical range."""


class InvalidStateError(AppellError, ValueError):
    """A state array has the wrong shape or contains non-finite values."""


class InvalidInputError(AppellError, ValueError):
    """An input (torque) array, an operating point or a solver option is invalid."""


class SingularKinematicsError(AppellError, ValueError):
    """The kinematic system of eq. 18 is singular for the chosen pseudo-velocities."""


class CacheError(AppellError, RuntimeError):
    """A cache entry is corrupted or stale (used internally; the entry is rebuilt)."""


class ScenarioError(AppellError, ValueError):
    """A scenario or sweep file is missing, malformed or has an invalid value."""
