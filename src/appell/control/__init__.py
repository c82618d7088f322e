"""Controllers ``u = k(t, x)`` (eq. 58), each with its compiled kernel, and their design.

* :class:`Controller` — the protocol: reference ``__call__``/``jacobian`` and the numba
  kernel the solvers inline (:mod:`appell.control.base`).
* :class:`PD` — the PD law of eq. 67 on the model's PD channels (eq. 68 for the unicycle),
  gains (72) by default for the unicycle.
* :class:`StateFeedback` — full-state feedback ``u = u* - K (x - x*)``.
* :class:`CompiledFunction` — your numba-compilable ``law(t, x, params)``.
* :class:`SymbolicController` — your sympy expressions of the states.
* :class:`PathFollower` — gain-scheduled LQR path following of the contact point.
* :class:`Sampled` — any compiled law sampled at a rate, held, and applied samples late.
* :func:`place_pd` — structured pole placement for the PD gains.
* :func:`place_full_state`, :func:`lqr_full_state` — python-control ``place``/``lqr``
  on the controllable part of the linearization (the LQR leaves out the cyclic
  coordinates unless ``include_cyclic`` opts in).

A plain Python callable ``k(x)`` also works, on the reference solver only (see
:class:`PythonLaw`).
"""

from __future__ import annotations

from appell.control.base import Controller, ControllerKernel, OpenLoop, PythonLaw, as_controller
from appell.control.custom import CompiledFunction
from appell.control.design import (
    PolePlacementError,
    lqr_full_state,
    pd_from_poles,
    place_full_state,
    place_pd,
)
from appell.control.laws import StateFeedback
from appell.control.pathfollow import PathFollower
from appell.control.pd import PD
from appell.control.sampled import Sampled
from appell.control.symbolic import SymbolicController

__all__ = [
    "PD",
    "CompiledFunction",
    "Controller",
    "ControllerKernel",
    "OpenLoop",
    "PathFollower",
    "PolePlacementError",
    "PythonLaw",
    "Sampled",
    "StateFeedback",
    "SymbolicController",
    "as_controller",
    "lqr_full_state",
    "pd_from_poles",
    "place_full_state",
    "place_pd",
]
