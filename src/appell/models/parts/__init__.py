"""The parts a :class:`~appell.models.base.Model` is made of, beside its declarations.

* :mod:`.derivation` — the symbolic derivation, the generated code and their disk cache;
* :mod:`.linear` — linear-stability metrics of a model's linearization;
* :mod:`.contact` — what a contact component contributes to the derivation (the wheel-ground
  interface, the contact's terms, the tyre's closing steps).

The numeric equations (:mod:`appell.mechanics.numeric`) sit below, shared with
:class:`~appell.mechanics.AppellMethod`; the kernel sources (:mod:`appell.codegen.kernel`)
sit below the models too.
"""

from __future__ import annotations

__all__: list[str] = []
