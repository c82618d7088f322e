"""Code generation for the compiled numerics (numba).

* :mod:`.parse` — parser of the scalar code written by the engine's code generator;
* :mod:`.emit` — emitters of the rhs (sparse LDL^T / dense solve), the input power and
  sympy laws;
* :mod:`.module` — writing, verifying and importing the generated module files (and
  numba's on-disk cache of their machine code).
"""

from __future__ import annotations

__all__: list[str] = []
