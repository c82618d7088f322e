"""The compiled right-hand side of a model: :class:`CompiledModel`.

``rhs(x, u, p, out)`` of the model module (:mod:`appell.simulate.jit.module`) — eqs. 51
and 19 with ``M sigma' = F`` solved in the kernel — called at one state or, in parallel,
at many, with parameters as run-time arguments.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError
from appell.simulate.jit.module import call, model_module, model_reason

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["CompiledModel"]


class CompiledModel:
    """The compiled right-hand side of a model (eqs. 51 and 19 with ``M sigma' = F`` solved).

    Parameters
    ----------
    model : Model
        Its parameter vector ``model.p`` is used unless another is passed to :meth:`rhs`.

    Examples
    --------
    >>> from appell.models.unicycle import Unicycle
    >>> cm = CompiledModel(Unicycle())
    >>> cm.rhs(Unicycle().initial_state(5.0, 0.1)).shape
    (14,)
    """

    def __init__(self, model: Model) -> None:
        reason = model_reason(model)
        if reason is not None:
            raise InvalidInputError(f"cannot compile {model!r}: {reason}.")
        self.model = model
        self.module = model_module(model)

    @property
    def solve_variant(self) -> str:
        """How the kernel solves for sigma'.

        ``"ldlt"`` (unrolled sparse LDL^T, symmetric M), ``"dense"`` (pivoting Gaussian
        elimination) or ``"implicit"`` (the numeric assembly of an implicit model).
        """
        return str(self.module.SOLVE_VARIANT)

    def _params(self, p: Any) -> np.ndarray:
        if p is None:
            return np.ascontiguousarray(self.model.p, dtype=float)
        arr = np.ascontiguousarray(p, dtype=float)
        k = len(self.model.p)
        if arr.shape[-1:] != (k,) or arr.ndim > 2:
            raise InvalidInputError(f"p has shape {arr.shape}; expected ({k},) or (N, {k}).")
        return arr

    def rhs(self, x: Any, u: Any = None, p: Any = None) -> np.ndarray:
        """Time derivative ``x' = f(x, u; p)`` at one state ``(n,)`` or many ``(N, n)``.

        Parameters
        ----------
        x : array_like, shape (n,) or (N, n)
            States in the model's order.
        u : array_like, shape (m,) or (N, m), optional
            Inputs (zero when omitted).
        p : array_like, shape (k,) or (N, k), optional
            Parameter vector(s) in the model's parameter order; ``model.p`` by default.

        Returns
        -------
        ndarray
            Same shape as ``x``.
        """
        model = self.model
        xs = np.ascontiguousarray(model._check_state(x), dtype=float)
        us = np.ascontiguousarray(model._check_input(u, xs), dtype=float)
        ps = self._params(p)
        if xs.ndim == 1 and us.ndim == 1 and ps.ndim == 1:
            out = np.empty(model.n_states)
            call(self.module, "rhs_checked", xs, us, ps, out)
            return out
        X = np.atleast_2d(xs)
        U = np.atleast_2d(us)
        P = np.atleast_2d(ps)
        N = max(X.shape[0], U.shape[0], P.shape[0])
        for name, arr in (("x", X), ("u", U), ("p", P)):
            if arr.shape[0] not in (1, N):
                raise InvalidInputError(f"{name} has {arr.shape[0]} rows; give 1 or {N} (one per state).")
        if X.shape[0] != N:
            X = np.ascontiguousarray(np.broadcast_to(X, (N, X.shape[1])))
        out = np.empty((N, model.n_states))
        call(self.module, "rhs_many", X, U, P, out)
        return out
