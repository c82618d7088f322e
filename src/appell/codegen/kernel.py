"""The kernel source of a model: numba ``rhs(x, u, p, out)`` for the compiled solvers.

The model's numeric code (:func:`appell.models.parts.derivation.numeric_code`) is the input;
the form picks the emitter in one place:

* explicit: the generated ``M``, ``F``, ``q'`` with the unrolled sparse LDL^T solve (symmetric
  ``M``) or a dense pivoting elimination (:func:`appell.codegen.emit.rhs_source`);
* implicit: the numeric assembly of the per-body pieces
  (:func:`appell.mechanics._implicit_runtime.implicit_kernel_source`).

An explicit model whose state does not list its pseudo-velocities first (a contact's slip
speeds appended after the coordinates, :func:`appell.mechanics.numeric.state_layout`) gets
the kernel in the solved order ``[sigma'; q']`` wrapped by a copy into its own order
(:func:`in_state_order`).

The source uses ``np``, ``njit`` and ``_JIT`` of the module it is pasted into
(:mod:`appell.simulate.jit.module`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from appell.codegen.emit import rhs_source
from appell.mechanics._implicit_runtime import implicit_kernel_source
from appell.mechanics.numeric import state_layout

__all__ = ["KernelSource", "in_state_order", "model_kernel"]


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
        source, variant = rhs_source(model_cls)
        layout = state_layout(model_cls.state_names, model_cls.sigma_names)
        out = KernelSource(source if layout is None else in_state_order(source, layout), variant)
    model_cls._loaded[key] = out
    return out


def in_state_order(source: str, layout: Any) -> str:
    """``rhs(x, u, p, out)`` that writes ``out[k] = solved[layout[k]]`` around a kernel in solved order.

    Parameters
    ----------
    source : str
        The kernel ``rhs(x, u, p, out)`` writing ``[sigma'; q']``.
    layout : sequence of int
        :func:`appell.mechanics.numeric.state_layout` of the model.
    """
    n = len(layout)
    natural = source.replace("def rhs(x, u, p, out):", "def _rhs_base_order(x, u, p, out):", 1)
    moves = "".join(f"    out[{k}] = buf[{int(j)}]\n" for k, j in enumerate(layout))
    return (
        f"{natural}\n\n@njit(**_JIT)\ndef rhs(x, u, p, out):\n"
        f"    buf = np.empty({n})\n    _rhs_base_order(x, u, p, buf)\n{moves}"
    )
