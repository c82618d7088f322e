"""Full-state feedback ``u = u* - K (x - x*)`` about an operating point (eq. 58).

Also re-exports the other laws of :mod:`appell.control` for older imports
(``from appell.control.laws import PD``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from appell.control.base import Controller, ControllerKernel
from appell.control.pd import PD
from appell.errors import InvalidInputError
from appell.simulate.jit.lanes import register_lane_control

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["PD", "Controller", "StateFeedback"]

_KERNEL = """@njit(**_JIT)
def control(t, x, p, g, u):
    \"\"\"Full-state feedback u = u* - K (x - x*); g = (K row-major, x*, u*).\"\"\"
    nk = N_INPUTS * N_STATES
    for i in range(N_INPUTS):
        s = 0.0
        for j in range(N_STATES):
            s += (x[j] - g[nk + j]) * g[i * N_STATES + j]
        u[i] = g[nk + N_STATES + i] - s
"""


#: The kernel's hand-written form on the lanes of a batch (:func:`register_lane_control`).
_LANES = '''@njit(**_JIT)
def control_lanes(t, S):
    """Full-state feedback u = u* - K (x - x*) per lane; g = (K row-major, x*, u*)."""
    nk = N_INPUTS * N_STATES
    for i in range(N_INPUTS):
        for l in range(LANES):
            S[O_W + l] = 0.0
        for j in range(N_STATES):
            for l in range(LANES):
                S[O_W + l] += (S[O_XS + j * LANES + l] - S[O_G + (nk + j) * LANES + l]) * S[
                    O_G + (i * N_STATES + j) * LANES + l
                ]
        for l in range(LANES):
            S[O_U + i * LANES + l] = S[O_G + (nk + N_STATES + i) * LANES + l] - S[O_W + l]
'''

register_lane_control(_KERNEL, _LANES)


class StateFeedback(Controller):
    """Full-state feedback ``u = u* - K (x - x*)`` about an operating point.

    The cyclic coordinates (position, wheel and flywheel angles) are usually left out of
    the feedback by zero columns of ``K``; ``x*`` is then only used for the others.

    Parameters
    ----------
    K : array_like, shape (m, n)
        Gain matrix.
    x_ref : array_like, shape (n,)
        Operating point ``x*``.
    u_ref : array_like, shape (m,), optional
        Input at the operating point (zero by default).
    """

    name = "StateFeedback"

    def __init__(self, K: Any, x_ref: Any, u_ref: Any = None) -> None:
        K = np.atleast_2d(np.asarray(K, dtype=float))
        x_ref = np.asarray(x_ref, dtype=float)
        if x_ref.ndim != 1 or K.shape[1] != x_ref.shape[0]:
            raise InvalidInputError(
                f"K has shape {K.shape} but x_ref has shape {x_ref.shape}; K must be (m, n) "
                "for a reference state of length n."
            )
        u_ref = np.zeros(K.shape[0]) if u_ref is None else np.asarray(u_ref, float)
        if u_ref.shape != (K.shape[0],):
            raise InvalidInputError(f"u_ref has shape {u_ref.shape}; expected ({K.shape[0]},).")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(x_ref)) and np.all(np.isfinite(u_ref))):
            raise InvalidInputError("K, x_ref and u_ref must be finite.")
        self.K = K
        self.x_ref = x_ref
        self.u_ref = u_ref

    def bind(self, model: Model) -> StateFeedback:
        """Check ``K`` against the model's sizes."""
        if self.K.shape != (model.n_inputs, model.n_states):
            raise InvalidInputError(
                f"StateFeedback K has shape {self.K.shape}; {type(model).__name__} needs "
                f"({model.n_inputs}, {model.n_states})."
            )
        return self

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs for the state(s) ``x``."""
        x = np.asarray(x, dtype=float)
        return self.u_ref - (x - self.x_ref) @ self.K.T

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx = -K``."""
        return -self.K

    def kernel(self) -> ControllerKernel:
        """The compiled form of the law, which the solvers inline (:class:`ControllerKernel`)."""
        g = np.concatenate([self.K.ravel(), self.x_ref, self.u_ref])
        return ControllerKernel(_KERNEL, np.ascontiguousarray(g), "sf", allocation_free=True)

    def describe(self) -> str:
        """One-line description."""
        return f"StateFeedback(K of shape {self.K.shape})"
