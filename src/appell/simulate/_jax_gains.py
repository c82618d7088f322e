"""The layout integers of a controller's run-time array on the JAX backend.

A wrapper controller (:class:`~appell.control.limits.Saturated`) stores the offset of its
limits in its array ``g`` and reads it back as ``int(g[-1])`` to slice ``g`` for the law it
wraps. Under :func:`jax.vmap` ``g`` is traced, so that integer is not known to Python; it
is, though, the same for every run of a batch (the controller's structure, not a gain).
The translator rewrites ``int(g[i])`` into :func:`_int_of`, which reads it from the first
run's array at trace time (:class:`_Gains`), and :func:`gain_layout` finds those indices
once per kernel and checks that every run agrees there.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["gain_layout"]

#: (model, controller source, gains) -> the indices of g its kernel reads as integers (gain_layout).
_layout_reads: dict[tuple[Any, ...], tuple[int, ...]] = {}


class _Gains:
    """A controller's run-time array ``g`` while tracing, with the values its integers take.

    A wrapper controller (``Saturated``) stores the layout of its array in it (the offset of
    its limits, read as ``int(g[-1])``) and slices it for the law it wraps; that layout is the
    same for every run of a batch. ``int(g[i])`` reads ``static`` at trace time (where it is
    known: :func:`_integer_reads` finds the indices first) and records the index in ``reads``;
    everything else is the traced array.
    """

    def __init__(self, traced: Any, static: np.ndarray, reads: set[int], offset: int = 0) -> None:
        self.traced = traced
        self.static = static
        self.reads = reads
        self.offset = offset

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.traced.shape)

    def __len__(self) -> int:
        return int(self.traced.shape[0])

    def __getitem__(self, idx: Any) -> Any:
        if isinstance(idx, slice) and all(isinstance(v, (int, type(None))) for v in (idx.start, idx.stop, idx.step)):
            start, _, step = idx.indices(self.static.shape[0])
            if step == 1:
                return _Gains(self.traced[idx], self.static[idx], self.reads, self.offset + start)
        return self.traced[idx]

    def integer(self, idx: Any) -> int:
        if not isinstance(idx, (int, np.integer)):
            raise InvalidInputError("a kernel reads an integer from g at a run-time index")
        i = int(idx) % self.static.shape[0]
        self.reads.add(self.offset + i)
        value = self.static[i]
        if not math.isfinite(value):
            raise _IntegerUnknown(self.offset + i)
        return int(value)


class _IntegerUnknown(Exception):
    """An integer of ``g`` read at trace time whose value is not yet supplied."""


def _int_of(a: Any, idx: Any) -> int:
    """``int(a[idx])`` of a kernel: a concrete value, or a layout integer of ``g`` (see _Gains)."""
    if isinstance(a, _Gains):
        return a.integer(idx)
    return int(a[idx])


def gain_layout(model_cls: type[Model], control_source: str, G: np.ndarray) -> tuple[tuple[int, float], ...]:
    """The integers the kernel reads from ``g`` (a wrapper's offsets): ``((index, value), ...)``.

    Found by tracing the law abstractly, supplying each integer it asks for from the first
    run's array; every run of the batch must hold the same values there (they are the
    controller's layout, not gains), else the batch is refused.
    """
    from appell.simulate.jax_backend import _lock, _model_key

    memo = (*_model_key(model_cls), control_source, G.shape[1])
    with _lock:
        known = _layout_reads.get(memo)
    if known is None:
        known = _layout_reads[memo] = _integer_reads(model_cls, control_source, G[0])
    layout = tuple((i, float(G[0, i])) for i in known)
    for i, v in layout:
        if not np.all(G[:, i] == v):
            raise InvalidInputError(
                f"the gain sets differ at g[{i}], which the controller kernel reads as an integer (its layout): "
                "every run of a JAX batch needs the same controller structure; split the batch."
            )
    return layout


def _integer_reads(model_cls: type[Model], control_source: str, g0: np.ndarray) -> tuple[int, ...]:
    """The indices of ``g`` the kernel reads as integers, found by abstract tracing with ``g0``."""
    from appell.simulate.jax_backend import _control_function, _jax

    jax = _jax()
    n, m = len(model_cls.state_names), len(model_cls.input_names)
    k = len(model_cls.parameters)
    control_k = _control_function(model_cls, control_source)
    n_g = g0.shape[0]
    static = np.full(n_g, math.nan)
    reads: set[int] = set()
    f64 = jax.numpy.float64
    for _ in range(n_g + 1):

        def law(t: Any, x: Any, p: Any, g: Any) -> Any:
            return control_k(t, x, p, _Gains(g, static, reads), jax.numpy.zeros(m))

        try:
            jax.eval_shape(law, *(jax.ShapeDtypeStruct(s, f64) for s in ((), (n,), (k,), (max(n_g, 1),))))
            break
        except _IntegerUnknown as exc:
            i = int(exc.args[0])
            static[i] = g0[i]
    return tuple(sorted(reads))
