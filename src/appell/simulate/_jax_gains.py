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

__all__ = ["gain_layout", "unwrapped"]

#: (model, controller source, gains) -> the indices of g its kernel reads as integers and those it writes.
_layout_reads: dict[tuple[Any, ...], tuple[tuple[int, ...], frozenset[int]]] = {}


class _Gains:
    """A controller's run-time array ``g`` while tracing, with the values its integers take.

    A wrapper controller (``Saturated``) stores the layout of its array in it (the offset of
    its limits, read as ``int(g[-1])``) and slices it for the law it wraps; that layout is the
    same for every run of a batch. ``int(g[i])`` reads ``static`` at trace time (where it is
    known: :func:`_integer_reads` finds the indices first) and records the index in ``reads``;
    everything else is the traced array.

    A kernel with memory (``Sampled``: its sample counter, held command and delay line) writes
    ``g``: ``g[i] = v`` is ``g.at[i].set(v)`` here, recorded in ``written`` (indices of the
    whole array); an integer read at an index in ``dirty`` (the ones the kernel writes at
    fixed indices, found before) is the run-time value, converted.
    """

    def __init__(
        self,
        traced: Any,
        static: np.ndarray,
        reads: set[int],
        offset: int = 0,
        dirty: frozenset[int] = frozenset(),
        written: set[int] | None = None,
    ) -> None:
        self.traced = traced
        self.static = static
        self.reads = reads
        self.offset = offset
        self.dirty = dirty
        self.written: set[int] = set() if written is None else written

    def like(self, traced: Any) -> _Gains:
        """The same array's bookkeeping around other values (a loop's carry, a select)."""
        return _Gains(traced, self.static, self.reads, self.offset, self.dirty, self.written)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.traced.shape)

    def __len__(self) -> int:
        return int(self.traced.shape[0])

    def __getitem__(self, idx: Any) -> Any:
        if isinstance(idx, slice) and all(isinstance(v, (int, type(None))) for v in (idx.start, idx.stop, idx.step)):
            start, _, step = idx.indices(self.static.shape[0])
            if step == 1:
                return _Gains(
                    self.traced[idx], self.static[idx], self.reads, self.offset + start, self.dirty, self.written
                )
        return self.traced[idx]

    @property
    def at(self) -> _GainsAt:
        return _GainsAt(self)

    @staticmethod
    def select(jnp: Any, c: Any, a: Any, b: Any) -> _Gains:
        """``where(c, a, b)`` of two versions of the array (the values either branch left)."""
        ref = a if isinstance(a, _Gains) else b
        values = [v.traced if isinstance(v, _Gains) else v for v in (a, b)]
        return ref.like(jnp.where(c, values[0], values[1]))

    def integer(self, idx: Any) -> Any:
        if not isinstance(idx, (int, np.integer)):
            return _converted(self.traced[idx])  # at a run-time index: a run-time value
        i = int(idx) % self.static.shape[0]
        if self.offset + i in self.dirty:  # memory the kernel writes: its run-time value
            return _converted(self.traced[i])
        self.reads.add(self.offset + i)
        value = self.static[i]
        if not math.isfinite(value):
            raise _IntegerUnknown(self.offset + i)
        return int(value)


class _GainsAt:
    """``g.at[idx]`` of :class:`_Gains`: ``.set(v)`` records the indices written."""

    def __init__(self, gains: _Gains) -> None:
        self._gains = gains

    def __getitem__(self, idx: Any) -> Any:
        gains = self._gains
        n = gains.static.shape[0]
        indices: list[int] = []
        if isinstance(idx, (int, np.integer)):
            indices = [gains.offset + int(idx) % n]
        elif isinstance(idx, slice) and all(isinstance(v, (int, type(None))) for v in (idx.start, idx.stop)):
            indices = [gains.offset + i for i in range(*idx.indices(n))]
        # a run-time index: the final check of the run (unchanged outside the written part) covers it
        return _GainsSet(gains, gains.traced.at[idx], indices)


class _GainsSet:
    def __init__(self, gains: _Gains, at: Any, indices: list[int]) -> None:
        self._gains = gains
        self._at = at
        self._indices = indices

    def set(self, value: Any) -> _Gains:
        if isinstance(value, _Gains) and value.written is self._gains.written:
            # a view stored back after a call wrote it (a wrapper's law on g[:o]): its writes are recorded
            return self._gains.like(self._at.set(value.traced))
        self._gains.written.update(self._indices)
        return self._gains.like(self._at.set(value))


def _converted(value: Any) -> Any:
    """``int(v)`` of a run-time value: toward zero (numba's)."""
    if isinstance(value, (int, float, np.integer, np.floating)):
        return int(value)
    return value.astype("int64")


class _IntegerUnknown(Exception):
    """An integer of ``g`` read at trace time whose value is not yet supplied."""


def _int_of(a: Any, idx: Any) -> Any:
    """``int(a[idx])`` of a kernel: a concrete value, a layout integer of ``g`` (see _Gains), or a run-time one."""
    if isinstance(a, _Gains):
        return a.integer(idx)
    return _converted(a[idx])


def gain_layout(
    model_cls: type[Model], control_source: str, G: np.ndarray
) -> tuple[tuple[tuple[int, float], ...], frozenset[int]]:
    """The integers the kernel reads from ``g`` (a wrapper's offsets) and the indices it writes.

    ``((index, value), ...)``, found by tracing the law abstractly, supplying each integer it
    asks for from the first run's array; every run of the batch must hold the same values
    there (they are the controller's layout, not gains), else the batch is refused. The
    indices the kernel writes at fixed positions (its memory) are not layout: read there,
    an integer is the run's value at run time.
    """
    from appell.simulate.jax_backend import _lock, _model_key

    memo = (*_model_key(model_cls), control_source, G.shape[1])
    with _lock:
        known = _layout_reads.get(memo)
    if known is None:
        known = _layout_reads[memo] = _integer_reads(model_cls, control_source, G[0])
    reads, dirty = known
    layout = tuple((i, float(G[0, i])) for i in reads)
    for i, v in layout:
        if not np.all(G[:, i] == v):
            raise InvalidInputError(
                f"the gain sets differ at g[{i}], which the controller kernel reads as an integer (its layout): "
                "every run of a JAX batch needs the same controller structure; split the batch."
            )
    return layout, dirty


def unwrapped(out: Any) -> Any:
    """A translated kernel's result with its run-time array of gains as the array."""
    if isinstance(out, tuple):
        return tuple(v.traced if isinstance(v, _Gains) else v for v in out)
    return out.traced if isinstance(out, _Gains) else out


def _integer_reads(
    model_cls: type[Model], control_source: str, g0: np.ndarray
) -> tuple[tuple[int, ...], frozenset[int]]:
    """The indices of ``g`` the kernel reads as integers, and those it writes, by abstract tracing with ``g0``.

    Repeated until the written indices are known: an integer read where the kernel writes is
    a run-time value, which may change what the trace reads (and writes) next.
    """
    from appell.simulate.jax_backend import _control_function, _jax

    jax = _jax()
    n, m = len(model_cls.state_names), len(model_cls.input_names)
    k = len(model_cls.parameters)
    control_k, _ = _control_function(model_cls, control_source)
    n_g = g0.shape[0]
    static = np.full(n_g, math.nan)
    dirty: frozenset[int] = frozenset()
    f64 = jax.numpy.float64
    for _ in range(2 * n_g + 4):
        reads: set[int] = set()
        written: set[int] = set()

        def law(
            t: Any,
            x: Any,
            p: Any,
            g: Any,
            reads: set[int] = reads,
            dirty: frozenset[int] = dirty,
            written: set[int] = written,
        ) -> Any:
            gains = _Gains(g, static, reads, dirty=dirty, written=written)
            return unwrapped(control_k(t, x, p, gains, jax.numpy.zeros(m)))

        try:
            jax.eval_shape(law, *(jax.ShapeDtypeStruct(s, f64) for s in ((), (n,), (k,), (max(n_g, 1),))))
        except _IntegerUnknown as exc:
            i = int(exc.args[0])
            static[i] = g0[i]
            continue
        if written <= dirty:
            break
        dirty = frozenset(dirty | written)
    return tuple(sorted(reads - dirty)), dirty
