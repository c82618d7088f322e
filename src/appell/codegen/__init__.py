"""Kernel sources, below the models: numba source of the equations and laws, from the derivation.

* :mod:`.parse` — parser of the scalar code written by the engine's code generator
  (:func:`appell.mechanics.codegen.generate_source`);
* :mod:`.emit` — emitters of the rhs (sparse LDL^T / dense solve), the input power and
  sympy laws.

The models (:meth:`appell.models.base.Model.rhs_kernel_source`) and the controllers
(:class:`appell.control.SymbolicController`) emit their kernel sources here; the solvers'
module writer (:mod:`appell.simulate.jit.module`) assembles them into one compiled module.
This package imports only :mod:`appell.mechanics`: it sits below :mod:`appell.models`.
"""

from __future__ import annotations

__all__: list[str] = []
