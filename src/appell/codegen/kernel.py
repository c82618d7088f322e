"""The kernel source of a model: numba ``rhs(x, u, p, out)`` for the compiled solvers.

The model's numeric code (:func:`appell.models.parts.derivation.numeric_code`) is the input;
the form picks the emitter in one place:

* explicit: the generated ``M``, ``F``, ``q'`` with the unrolled sparse LDL^T solve (symmetric
  ``M``) or a dense pivoting elimination (:func:`appell.codegen.emit.rhs_source`);
* implicit: the numeric assembly of the per-body pieces
  (:func:`appell.mechanics._implicit_runtime.implicit_kernel_source`).

The source uses ``np``, ``njit`` and ``_JIT`` of the module it is pasted into
(:mod:`appell.simulate.jit.module`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from appell.codegen.emit import rhs_source
from appell.mechanics._implicit_runtime import implicit_kernel_source

__all__ = ["KernelSource", "model_kernel"]


@dataclass(frozen=True)
class KernelSource:
    """Numba source of a model's rhs and how it solves for ``sigma'``.

    Attributes
    ----------
    source : str
        ``rhs(x, u, p, out)`` and its helpers.
    variant : str
        ``"ldlt"``, ``"dense"`` or ``"implicit"``.
    """

    source: str
    variant: str


def model_kernel(model_cls: Any) -> KernelSource:
    """The kernel source of a model class (memoized with its derivation's cache key).

    Parameters
    ----------
    model_cls : type
        A subclass of :class:`appell.models.base.Model`.
    """
    key = model_cls.cache_key() + ".kernel"
    memo = model_cls._loaded.get(key)
    if memo is not None:
        return memo  # type: ignore[no-any-return]
    code = model_cls.numeric_code()
    if code.get("form") == "implicit":
        out = KernelSource(implicit_kernel_source(code), "implicit")
    else:
        out = KernelSource(*rhs_source(model_cls))
    model_cls._loaded[key] = out
    return out
