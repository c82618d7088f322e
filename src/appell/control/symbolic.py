"""Laws written as sympy expressions of the model's states, compiled for both paths.

:class:`SymbolicController` takes one expression per input in the model's state symbols
(matched by name: ``sympy.Symbol("<state name>")``), its parameters, named gains and
optionally the time ``t``. Binding it to a model emits, once, the numba kernel
``control(t, x, p, g, u)`` and a vectorised NumPy reference with the exact Jacobian
``du/dx`` (by :mod:`appell.codegen.emit`); the gains are the run-time array ``g``, so
another gain set compiles nothing. The generated sources are cached on disk with the
model's derivation (:func:`law_sources`), so a warm process imports no sympy to run a
compiled law. The PD law of eq. 67 (:class:`~appell.control.pd.PD`) is built this way.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypeGuard

import numpy as np

from appell.codegen.emit import allocates, sympy_kernel, sympy_numpy
from appell.control.base import Controller, ControllerKernel, check_gain
from appell.errors import InvalidInputError
from appell.mechanics import cache, shipped

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["SymbolicController", "law_shipped_key", "law_sources", "laws_made"]


_LAW_FORMAT = "1"
_memo: dict[str, tuple[str, str]] = {}
_by_identity: dict[tuple[type, str], tuple[str, str]] = {}
_functions: dict[str, Any] = {}
_emitter_fingerprint: dict[str, str] = {}


def law_shipped_key(model_cls: type[Model], identity: str) -> str:
    """Portable key of a law's shipped sources (:mod:`appell.mechanics.shipped`).

    Parameters
    ----------
    model_cls : type of Model
        The model (its :func:`~appell.models.parts.derivation.shipped_key` is part of the key).
    identity : str
        What determines the expressions (as for :func:`law_sources`).
    """
    from pathlib import Path

    from appell.codegen import emit
    from appell.models.parts.derivation import shipped_key, source_fingerprint

    # the emitter's source too: a shipped law is the emitter's output, served to every user
    emitter = _emitter_fingerprint.get("")
    if emitter is None:
        here = Path(emit.__file__)
        emitter = _emitter_fingerprint[""] = source_fingerprint([here, here.with_name("parse.py")])
    return cache.digest("appell-law", _LAW_FORMAT, shipped_key(model_cls), identity, emitter)


def laws_made() -> list[tuple[type[Model], str, tuple[str, str]]]:
    """``(model class, identity, sources)`` of every law this process has made or loaded."""
    return [(cls, identity, sources) for (cls, identity), sources in _by_identity.items()]


def _law_entry(stored: Any) -> TypeGuard[tuple[str, str]]:
    return isinstance(stored, tuple) and len(stored) == 2 and all(isinstance(s, str) for s in stored)


def law_sources(
    model_cls: type[Model],
    identity: str,
    build: Callable[[], tuple[Sequence[Any], Sequence[Any], Any]],
    *,
    linearized: bool = True,
) -> tuple[str, str]:
    """``(kernel source, numpy source)`` of a law, cached on disk by model and ``identity``.

    Parameters
    ----------
    model_cls : type of Model
        The model (its :meth:`~appell.models.base.Model.cache_key` is part of the key).
    identity : str
        What determines the expressions (e.g. the PD channels, or ``srepr`` of them).
    build : callable
        ``() -> (expressions, gain symbols, time symbol or None)`` in the model's plain
        symbols; called only when the sources are not cached.
    linearized : bool, optional
        The numpy source also returns the law's Jacobian ``K = du/dx`` (the default); without
        it, for expressions that have none everywhere (the bounds of ``abs`` terms). Not part
        of the cache key: an ``identity`` is made with one setting.
    """
    known = _by_identity.get((model_cls, identity))
    if known is not None:  # the digest below costs ~5 us a call: once per process
        return known
    key = cache.digest("appell-law", _LAW_FORMAT, model_cls.cache_key(), identity, sympy_kernel.__doc__ or "")
    hit = _memo.get(key)
    if hit is not None:
        _by_identity[(model_cls, identity)] = hit
        return hit
    stored = cache.load_pickle(key, "law")
    if not _law_entry(stored):  # the shipped sources, if the model's sources are these
        stored = shipped.load_pickle(law_shipped_key(model_cls, identity), "law")
    if _law_entry(stored):
        _memo[key] = _by_identity[(model_cls, identity)] = stored
        return stored
    import sympy as sm

    exprs, gains, time = build()
    sym = model_cls.symbolic()
    args = {"x": sym.state, "p": sym.params, "g": list(gains)}
    U = sm.Matrix(list(exprs))
    kernel = sympy_kernel("control", list(exprs), args, time=time)
    outputs = {"u": U, "K": U.jacobian(sm.Matrix(sym.state))} if linearized else {"u": U}
    numpy_src = sympy_numpy("law", outputs, args, time=time)
    out = (kernel, numpy_src)
    try:
        cache.store_pickle(key, "law", out)
    except OSError:  # a read-only cache must not stop the work
        pass
    _memo[key] = _by_identity[(model_cls, identity)] = out
    return out


class CompiledLaw(Controller):
    """A law bound to a model with its kernel and NumPy sources (see :func:`law_sources`)."""

    def __init__(
        self,
        model: Model,
        sources: tuple[str, str],
        gains: np.ndarray,
        gain_names: tuple[str, ...],
        tag: str,
        timed: bool,
        label: str,
    ) -> None:
        self.model = model
        self.sources = sources
        self.gains = np.ascontiguousarray(gains, dtype=float)
        self.gain_names = gain_names
        self.tag = tag
        self.timed = timed
        self.label = label
        self._fn: Any = None
        self._allocation_free: bool | None = None  # (a scan of the source, asked at every run)

    def _numpy(self) -> Any:
        if self._fn is None:
            fn = _functions.get(self.sources[1])
            if fn is None:
                from appell.mechanics.codegen import compile_source

                fn = _functions[self.sources[1]] = compile_source(self.sources[1], "law")
            self._fn = fn
        return self._fn

    def evaluate(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inputs and Jacobian ``du/dx`` at the state(s) ``x`` and time ``t``."""
        x = np.asarray(x, dtype=float)
        args = [x, self.model.p, self.gains] + ([np.array([float(t)])] if self.timed else [])
        with np.errstate(all="ignore"):
            u, K = self._numpy()(*args)
        return np.asarray(u, dtype=float), np.asarray(K, dtype=float)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.evaluate(0.0, x)[0]

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        return self.evaluate(t, x)[0]

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        return self.evaluate(0.0, x)[1]

    def kernel(self) -> ControllerKernel:
        # sympy's printed law: scalar assignments; free of allocations unless a call creates an array
        source = self.sources[0]
        if self._allocation_free is None:
            self._allocation_free = not allocates(source)  # see allocation_free
        return ControllerKernel(source, self.gains, self.tag, self._allocation_free)

    def describe(self) -> str:
        return self.label


class SymbolicController(Controller):
    """A law ``u_i = e_i(t, x; parameters, gains)`` given as sympy expressions.

    Parameters
    ----------
    expressions : sequence of sympy expressions
        One per input of the model, in its input order, in symbols named like the model's
        states and parameters (``sympy.Symbol("<name>")``), the gains and the time.
    gains : mapping of str to float, optional
        Values of the other symbols (run-time gains: a batch may vary them).
    time : str
        Name of the time symbol (default ``"t"``).

    Examples
    --------
    >>> import sympy as sm
    >>> theta, sigma1 = sm.symbols("theta sigma1")
    >>> law = SymbolicController([0, 30 * theta + 15 * sigma1, 0])  # M_b only
    """

    name = "SymbolicController"

    def __init__(self, expressions: Sequence[Any], *, gains: Mapping[str, float] | None = None, time: str = "t"):
        self.expressions = tuple(expressions)
        self.gain_values = {str(k): check_gain(str(k), v) for k, v in (gains or {}).items()}
        self.gain_names = tuple(self.gain_values)
        self.time = time

    def bind(self, model: Model) -> CompiledLaw:
        """This law bound to ``model`` (its states, inputs and kinematics)."""
        import sympy as sm

        if len(self.expressions) != model.n_inputs:
            raise InvalidInputError(
                f"SymbolicController has {len(self.expressions)} expressions; {type(model).__name__} has "
                f"{model.n_inputs} inputs {tuple(model.input_names)}: give one expression per input."
            )
        sym = type(model).symbolic()
        known = {s.name: s for s in [*sym.state, *sym.params]}
        gain_syms = [sm.Symbol(f"_gain_{n}") for n in self.gain_names]
        gains_by_name = dict(zip(self.gain_names, gain_syms))
        time_sym = sm.Symbol("_time")
        exprs = []
        timed = False
        for e in self.expressions:
            e = sm.sympify(e)
            mapping = {}
            for s in e.free_symbols:
                if s.name in gains_by_name:
                    mapping[s] = gains_by_name[s.name]
                elif s.name in known:
                    mapping[s] = known[s.name]
                elif s.name == self.time:
                    mapping[s] = time_sym
                    timed = True
                else:
                    raise InvalidInputError(
                        f"symbol {s.name!r} of the SymbolicController is neither a state, a parameter of "
                        f"{type(model).__name__}, the time {self.time!r} nor a gain; give its value in gains=."
                    )
            exprs.append(e.xreplace(mapping))
        identity = sm.srepr((tuple(exprs), tuple(gain_syms), timed))
        sources = law_sources(type(model), identity, lambda: (exprs, gain_syms, time_sym if timed else None))
        gains = np.array([self.gain_values[n] for n in self.gain_names], dtype=float)
        return CompiledLaw(model, sources, gains, self.gain_names, "sym", timed, self.describe())

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs ``u = k(x)`` for the state(s) ``x``."""
        raise InvalidInputError("a SymbolicController needs its model: use controller.bind(model)(x).")

    def describe(self) -> str:
        """One-line description of the law."""
        return f"SymbolicController({len(self.expressions)} expressions)"
