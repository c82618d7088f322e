"""The controller protocol, defined in :mod:`appell.simulate.controller` (the layer that runs it).

This path re-exports it: ``from appell.control.base import Controller`` keeps working.
"""

from __future__ import annotations

from appell.simulate.controller import (
    HOLD_INPUT_SOURCE,
    PYTHON_NOTE,
    Controller,
    ControllerKernel,
    OpenLoop,
    PythonLaw,
    as_controller,
    check_gain,
)

__all__ = [
    "HOLD_INPUT_SOURCE",
    "PYTHON_NOTE",
    "Controller",
    "ControllerKernel",
    "OpenLoop",
    "PythonLaw",
    "as_controller",
    "check_gain",
]
