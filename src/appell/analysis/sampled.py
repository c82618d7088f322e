"""Sampled-data stability: the exact discretization of the closed loop with a hold and a delay.

The continuous closed loop ``x' = A x + B u``, ``u = K x`` (eqs. 69–70, linearized at a steady
motion) becomes, with the law evaluated at ``t_k = k T`` (``T = 1 / rate``), its command held
over each sample (zero-order hold) and applied ``D`` samples late,

    x_{k+1} = Phi x_k + Gamma c_{k-D},   c_k = K x_k,

with ``[[Phi, Gamma], [0, I]] = expm([[A, B], [0, 0]] T)`` (the matrix exponential of the
augmented matrix: exact for the linear system, no approximation of the hold). The loop is
stable when the spectral radius of its companion matrix over ``(x_k, c_{k-1}, ..., c_{k-D})``
is below one. This is what :class:`appell.control.Sampled` runs in the nonlinear model.

Neutral modes are left out: states that neither the dynamics nor the law reads (the cyclic
coordinates a law does not feed back, and the rates that drive only those) are pure
integrators, eigenvalue 1 at every rate. They are removed one by one — a state whose column
of ``A`` (over the states kept) and of ``K`` is zero — which leaves an exact subsystem; for the
unicycle with the PD law it is the closed block of eq. 71 (sigma1, sigma3, sigma4, theta,
gamma, psi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "SampledLoop",
    "minimum_sample_rate",
    "sampled_loop",
    "sampled_stability",
]

#: Relative size below which an entry of ``A`` or ``K`` counts as zero (structure, not values).
_ZERO = 1e-12
#: Relative width of the bracket :func:`minimum_sample_rate` bisects to.
_RATE_RTOL = 1e-7


@dataclass(frozen=True)
class SampledLoop:
    """The linearized closed loop of a law, reduced to its modes that are not neutral.

    Attributes
    ----------
    A, B, K : ndarray
        The reduced open-loop matrices and the law's gain ``du/dx`` on the kept states.
    states : tuple of str
        The kept states (the neutral ones left out).
    continuous_eigenvalues : ndarray
        Eigenvalues of ``A + B K`` (1/s).
    """

    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    states: tuple[str, ...]
    continuous_eigenvalues: np.ndarray

    def discrete_matrix(self, rate_hz: float, delay_samples: int = 0) -> np.ndarray:
        """The companion matrix of the sampled loop over ``(x_k, c_{k-1}, ..., c_{k-D})``.

        Parameters
        ----------
        rate_hz : float
            Sample rate (Hz).
        delay_samples : int, optional
            Samples of delay ``D``.
        """
        from scipy.linalg import expm

        n, m = self.B.shape
        T = 1.0 / rate_hz
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = self.A
        aug[:n, n:] = self.B
        E = expm(aug * T)
        Phi, Gamma = E[:n, :n], E[:n, n:]
        if delay_samples == 0:
            return Phi + Gamma @ self.K
        d = delay_samples
        size = n + d * m
        M = np.zeros((size, size))
        M[:n, :n] = Phi
        M[:n, n + (d - 1) * m :] = Gamma  # the oldest command, c_{k-D}, is applied
        M[n : n + m, :n] = self.K  # the new command c_k enters the line
        for j in range(1, d):  # and the others move one place along
            M[n + j * m : n + (j + 1) * m, n + (j - 1) * m : n + j * m] = np.eye(m)
        return M

    def spectral_radius(self, rate_hz: float, delay_samples: int = 0) -> float:
        """Largest eigenvalue magnitude of :meth:`discrete_matrix` (stable below 1).

        Parameters
        ----------
        rate_hz : float
            Sample rate (Hz).
        delay_samples : int, optional
            Samples of delay.
        """
        with np.errstate(all="ignore"):
            M = self.discrete_matrix(rate_hz, delay_samples)
        if not np.all(np.isfinite(M)):  # a rate so low that expm overflows: far from stable
            return math.inf
        return float(np.max(np.abs(np.linalg.eigvals(M))))


def _rate(rate_hz: Any) -> float:
    if isinstance(rate_hz, (bool, np.bool_)) or not isinstance(rate_hz, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"rate_hz={rate_hz!r} is not a number; give the sample rate in Hz (> 0).")
    v = float(rate_hz)
    if not (math.isfinite(v) and v > 0):
        raise InvalidInputError(f"rate_hz={v} must be a positive finite sample rate in Hz.")
    return v


def _delay(delay_samples: Any) -> int:
    if isinstance(delay_samples, (bool, np.bool_)) or not isinstance(delay_samples, (int, np.integer)):
        raise InvalidInputError(f"delay_samples={delay_samples!r} is not an integer; give a whole number >= 0.")
    if delay_samples < 0:
        raise InvalidInputError(f"delay_samples={delay_samples} is negative; give 0 (no delay) or more.")
    if delay_samples > 1000:
        raise InvalidInputError(f"delay_samples={delay_samples} is above 1000; give a delay of at most 1000 samples.")
    return int(delay_samples)


def sampled_loop(model: Model, controller: Any, **operating_point: float) -> SampledLoop:
    """The linearized closed loop of ``controller`` at a steady motion, its neutral modes left out.

    Parameters
    ----------
    model : Model
        The model.
    controller : Controller
        A law with ``jacobian(x)`` (``PD()``, a ``Sampled`` law: its inner law's); bound here.
    **operating_point : float
        The model's operating-point keywords (``speed=5.0``, ...).

    Raises
    ------
    InvalidInputError
        A controller that is not a feedback law, or unknown operating-point keywords.
    """
    if not callable(controller) or not hasattr(controller, "jacobian"):
        raise InvalidInputError(
            f"controller={controller!r} is not a feedback law with a jacobian; pass e.g. appell.control.PD()."
        )
    if hasattr(controller, "bind"):
        controller = controller.bind(model)
    values = model.operating_point_values(**operating_point)
    x = model.operating_point(**values)
    u0 = np.asarray(controller(x), dtype=float)
    A, B = model.jacobian(x, u0)
    K = np.asarray(controller.jacobian(x), dtype=float)
    keep = list(range(model.n_states))
    a_scale = _ZERO * max(1.0, float(np.max(np.abs(A))))
    k_scale = _ZERO * max(1.0, float(np.max(np.abs(K)))) if K.size else 0.0
    changed = True
    while changed:  # drop a state nothing kept reads: an integrator, eigenvalue 0 (1 when sampled)
        changed = False
        for j in list(keep):
            if np.all(np.abs(A[keep, j]) <= a_scale) and np.all(np.abs(K[:, j]) <= k_scale):
                keep.remove(j)
                changed = True
    Ar, Br, Kr = A[np.ix_(keep, keep)], B[keep, :], K[:, keep]
    lam = np.linalg.eigvals(Ar + Br @ Kr)
    states = tuple(model.state_names[i] for i in keep)
    return SampledLoop(Ar, Br, Kr, states, lam[np.lexsort((lam.imag, lam.real))])


def sampled_stability(
    model: Model, controller: Any, rate_hz: float, delay_samples: int = 0, **operating_point: float
) -> float:
    """Spectral radius of the exactly discretized closed loop (stable below 1).

    The law is evaluated every ``1 / rate_hz`` seconds on the state, its command held over the
    sample and applied ``delay_samples`` samples late (:class:`appell.control.Sampled`); the
    discretization is the matrix exponential (module docstring), over the modes that are not
    neutral.

    Parameters
    ----------
    model : Model
        The model.
    controller : Controller
        The law (e.g. ``PD()``).
    rate_hz : float
        Sample rate (Hz), > 0.
    delay_samples : int, optional
        Samples of computation delay, >= 0.
    **operating_point : float
        The steady motion (``speed=5.0`` for the unicycle).

    Examples
    --------
    >>> from appell.control import PD
    >>> from appell.models.unicycle import Unicycle
    >>> sampled_stability(Unicycle(), PD(), 500.0, speed=5.0) < 1.0
    True
    """
    rate = _rate(rate_hz)
    delay = _delay(delay_samples)
    return sampled_loop(model, controller, **operating_point).spectral_radius(rate, delay)


def minimum_sample_rate(model: Model, controller: Any, delay_samples: int = 0, **operating_point: float) -> float:
    """The lowest sample rate (Hz) above which the sampled closed loop is stable.

    Scans rates on a geometric grid from far below to far above the fastest closed-loop mode,
    finds the highest unstable one, and bisects between it and the next (stable) rate to a
    relative 1e-7: every rate above the result is stable on the grid.

    Parameters
    ----------
    model : Model
        The model.
    controller : Controller
        The law (e.g. ``PD()``).
    delay_samples : int, optional
        Samples of computation delay, >= 0.
    **operating_point : float
        The steady motion (``speed=5.0`` for the unicycle).

    Raises
    ------
    InvalidInputError
        A continuous closed loop that is not stable (no rate makes the sampled one stable),
        or one with no mode left after the neutral ones.
    """
    delay = _delay(delay_samples)
    loop = sampled_loop(model, controller, **operating_point)
    lam = loop.continuous_eigenvalues
    if not len(lam):
        raise InvalidInputError(f"the closed loop of {model.name} has no mode that is not neutral; nothing to sample.")
    if float(np.max(lam.real)) >= 0.0:
        raise InvalidInputError(
            f"the continuous closed loop is not stable (largest real part {float(np.max(lam.real)):.4g} 1/s); "
            "no sample rate makes the sampled loop stable: choose stabilizing gains first."
        )
    fastest = float(np.max(np.abs(lam))) / (2 * math.pi)
    grid = np.geomspace(1e-3 * fastest, 1e4 * fastest * (1 + delay), 600)
    stable = np.array([loop.spectral_radius(f, delay) < 1.0 for f in grid])
    if not stable[-1]:  # pragma: no cover - a stable continuous loop is stable at a fast enough rate
        raise InvalidInputError(f"the sampled loop is not stable even at {grid[-1]:.4g} Hz.")
    unstable = np.flatnonzero(~stable)
    if not len(unstable):
        return float(grid[0])
    lo, hi = float(grid[unstable[-1]]), float(grid[unstable[-1] + 1])
    while hi - lo > _RATE_RTOL * hi:
        mid = 0.5 * (lo + hi)
        if loop.spectral_radius(mid, delay) < 1.0:
            hi = mid
        else:
            lo = mid
    return hi
