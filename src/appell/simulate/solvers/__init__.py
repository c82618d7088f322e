"""Time integrators, one module per method (tableau, Python reference, numba kernel).

* :class:`RK4` (:mod:`.rk4`) — the paper's fixed-step classical Runge–Kutta (section 4.3).
* :class:`DOP853` (:mod:`.dop853`) — adaptive Dormand–Prince 8(5,3) as scipy's.
* :class:`Radau` (:mod:`.radau`) — implicit Radau IIA of order 5 (RADAU5, as scipy's
  ``Radau``) for stiff models such as the tyre-contact unicycle.

Method names (:data:`METHODS`, ``simulate(method=...)``): ``"<name>"`` runs compiled where
the model and controller allow it, else the reference; ``"<name>-compiled"`` always
compiled; ``"rk4-python"`` / ``"dop853-scipy"`` / ``"radau-scipy"`` the references. A new solver is one module
with a :class:`Solver` subclass decorated by :func:`register` (see :mod:`.base`).
"""

from __future__ import annotations

from appell.simulate.solvers.base import METHODS, SOLVERS, Solver, VectorField, get_solver, register
from appell.simulate.solvers.dop853 import DOP853
from appell.simulate.solvers.radau import Radau
from appell.simulate.solvers.rk4 import RK4

__all__ = ["DOP853", "METHODS", "RK4", "SOLVERS", "Radau", "Solver", "VectorField", "get_solver", "register"]
