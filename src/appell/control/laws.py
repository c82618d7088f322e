"""Feedback laws as small objects mapping state to inputs, ``u = k(x)`` (eq. 58)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from appell._validate import finite
from appell.errors import InvalidInputError

__all__ = ["PD", "Controller", "StateFeedback"]


@runtime_checkable
class Controller(Protocol):
    """Anything that maps a state (``(n,)`` or ``(N, n)``) to inputs (``(m,)`` or ``(N, m)``)."""

    def __call__(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - protocol
        """Inputs ``u = k(x)`` for the state(s) ``x``."""
        ...

    def jacobian(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - protocol
        """``du/dx`` at the state ``x`` (shape ``(m, n)``)."""
        ...


def _gain(name: str, value: float) -> float:
    return finite(f"gain {name}", value)


@dataclass(frozen=True)
class PD:
    """The paper's PD law on pitch, tilt and yaw (eqs. 67–68) for the unicycle.

    ``M_w = p_w gamma + d_w gamma'``, ``M_b = p_b theta + d_b theta'``,
    ``M_s = p_s psi + d_s psi'`` with the angle rates from eq. 19:
    ``gamma' = sigma4 - sigma3 tan(theta)``, ``theta' = sigma1``,
    ``psi' = sigma3 / cos(theta)``.

    Parameters
    ----------
    p_w, d_w, p_b, d_b, p_s, d_s : float
        Gains; the defaults are the paper's (72) = (15, 15, 30, 15, 15, 15)
        (N m/rad and N m s/rad).
    """

    p_w: float = 15.0
    d_w: float = 15.0
    p_b: float = 30.0
    d_b: float = 15.0
    p_s: float = 15.0
    d_s: float = 15.0
    name: str = field(default="PD", compare=False)

    def __post_init__(self) -> None:
        for key in ("p_w", "d_w", "p_b", "d_b", "p_s", "d_s"):
            object.__setattr__(self, key, _gain(key, getattr(self, key)))

    @property
    def gains(self) -> tuple[float, float, float, float, float, float]:
        """``(p_w, d_w, p_b, d_b, p_s, d_s)``."""
        return (self.p_w, self.d_w, self.p_b, self.d_b, self.p_s, self.d_s)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Torques ``(M_w, M_b, M_s)`` of eq. 68 for the state(s) ``x`` (eq. 54 order)."""
        x = np.asarray(x, dtype=float)
        s1, s3, s4 = x[..., 0], x[..., 2], x[..., 3]
        theta, gamma, psi = x[..., 6], x[..., 7], x[..., 8]
        cth = np.cos(theta)
        m_w = self.p_w * gamma + self.d_w * (s4 - s3 * np.sin(theta) / cth)
        m_b = self.p_b * theta + self.d_b * s1
        m_s = self.p_s * psi + self.d_s * s3 / cth
        return np.stack([m_w, m_b, m_s], axis=-1)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Exact ``du/dx`` (3 x 14) of eq. 68 at one state."""
        x = np.asarray(x, dtype=float)
        s3, theta = x[2], x[6]
        c, t = math.cos(theta), math.tan(theta)
        K = np.zeros((3, x.shape[-1]))
        K[0, 3] = self.d_w
        K[0, 2] = -self.d_w * t
        K[0, 6] = -self.d_w * s3 / c**2
        K[0, 7] = self.p_w
        K[1, 0] = self.d_b
        K[1, 6] = self.p_b
        K[2, 2] = self.d_s / c
        K[2, 6] = self.d_s * s3 * t / c
        K[2, 8] = self.p_s
        return K

    def describe(self) -> str:
        """One-line description of the law and its gains."""
        return "PD(p_w={:g}, d_w={:g}, p_b={:g}, d_b={:g}, p_s={:g}, d_s={:g})".format(*self.gains)


@dataclass(frozen=True)
class StateFeedback:
    """Full-state feedback ``u = u* - K (x - x*)`` about an operating point.

    The cyclic coordinates (position, wheel and flywheel angles) are usually left out
    of the feedback by zero columns of ``K``; ``x*`` is then only used for the others.

    Parameters
    ----------
    K : array_like, shape (m, n)
        Gain matrix.
    x_ref : array_like, shape (n,)
        Operating point ``x*``.
    u_ref : array_like, shape (m,), optional
        Input at the operating point (zero by default).
    """

    K: Any
    x_ref: Any
    u_ref: Any = None
    name: str = field(default="StateFeedback", compare=False)

    def __post_init__(self) -> None:
        K = np.atleast_2d(np.asarray(self.K, dtype=float))
        x_ref = np.asarray(self.x_ref, dtype=float)
        if x_ref.ndim != 1 or K.shape[1] != x_ref.shape[0]:
            raise InvalidInputError(
                f"K has shape {K.shape} but x_ref has shape {x_ref.shape}; K must be (m, n) "
                "for a reference state of length n."
            )
        u_ref = np.zeros(K.shape[0]) if self.u_ref is None else np.asarray(self.u_ref, float)
        if u_ref.shape != (K.shape[0],):
            raise InvalidInputError(f"u_ref has shape {u_ref.shape}; expected ({K.shape[0]},).")
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(x_ref))):
            raise InvalidInputError("K and x_ref must be finite.")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "x_ref", x_ref)
        object.__setattr__(self, "u_ref", u_ref)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs for the state(s) ``x``."""
        x = np.asarray(x, dtype=float)
        return self.u_ref - (x - self.x_ref) @ self.K.T

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx = -K``."""
        return -self.K

    def describe(self) -> str:
        """One-line description."""
        return f"StateFeedback(K of shape {self.K.shape})"
