"""Code generation for the compiled numerics (numba).

* the kernel sources it compiles come from :mod:`appell.codegen` (the parser and the
  emitters of the rhs, the input power and sympy laws; ``.parse`` and ``.emit`` here are
  their old import paths);
* :mod:`.module` — writing, verifying and importing the generated module files (and
  numba's on-disk cache of their machine code).
"""

from __future__ import annotations

__all__: list[str] = []
