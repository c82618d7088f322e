"""Time integrators, one module per method (tableau, Python reference, numba kernel).

* :class:`ExplicitRungeKutta` (:mod:`.tableau`) — an explicit Runge–Kutta method given by
  its Butcher tableau (fixed step, or adaptive for an embedded pair), on loops written once
  and generated for the tableau; register an instance with :func:`register`.
* :class:`RK4` (:mod:`.rk4`) — the paper's fixed-step classical Runge–Kutta (section 4.3),
  the classical tableau.
* :class:`DOP853` (:mod:`.dop853`) — adaptive Dormand–Prince 8(5,3) as scipy's: its tableau on
  the shared adaptive loop, with its own error norm and dense output.
* :class:`Radau` (:mod:`.radau`) — implicit Radau IIA of order 5 (RADAU5, as scipy's
  ``Radau``) for stiff models such as the tyre-contact unicycle.

Method names (:data:`METHODS`, ``simulate(method=...)``): ``"<name>"`` runs compiled where
the model and controller allow it, else the reference; ``"<name>-compiled"`` always
compiled; ``"rk4-python"`` / ``"dop853-scipy"`` / ``"radau-scipy"`` the references. A new solver is a
tableau (an :class:`ExplicitRungeKutta` passed to :func:`register`) or one module with a
:class:`Solver` subclass decorated by :func:`register` (see :mod:`.base`); installed packages add
solvers through the entry-point group ``appell.solvers``.
"""

from __future__ import annotations

from appell.simulate.solvers.base import (
    METHODS,
    SOLVERS,
    Solver,
    VectorField,
    get_solver,
    load_plugins,
    method_names,
    register,
)
from appell.simulate.solvers.dop853 import DOP853
from appell.simulate.solvers.radau import Radau
from appell.simulate.solvers.rk4 import RK4
from appell.simulate.solvers.tableau import ExplicitRungeKutta

__all__ = [
    "DOP853",
    "METHODS",
    "RK4",
    "SOLVERS",
    "ExplicitRungeKutta",
    "Radau",
    "Solver",
    "VectorField",
    "get_solver",
    "load_plugins",
    "method_names",
    "register",
]
