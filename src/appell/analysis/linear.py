"""Linear analysis of straight running (paper section 4.1, Appendices B–D).

Everything here works on the numeric linearization ``(A, B)`` that the engine
computes exactly at an operating point (``Model.jacobian``), so it holds for any
parameters, speed and flywheel rates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._validate import finite
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover - types only (no import cycle at run time)
    from appell.models.base import Model

__all__ = [
    "CLOSED_LOOP_BLOCK",
    "LATERAL_LONGITUDINAL",
    "Controllability",
    "EigenAnalysis",
    "Mode",
    "closed_loop_eigenvalues",
    "closed_loop_matrix",
    "closed_loop_polynomial",
    "controllability",
    "eigen_analysis",
    "open_loop_polynomial",
]

#: States of the unicycle's closed 5x5 block whose spectrum is the nonzero open-loop one.
LATERAL_LONGITUDINAL = ("sigma1", "sigma3", "sigma4", "theta", "gamma")
#: States of the 6x6 block whose characteristic polynomial is p(lambda) of eq. 71.
CLOSED_LOOP_BLOCK = ("sigma1", "sigma3", "sigma4", "theta", "gamma", "psi")


_finite = finite


def _block(model: Model, names: tuple[str, ...]) -> list[int]:
    return [model.state_index(n) for n in names]


@dataclass(frozen=True)
class Mode:
    """One eigenvalue with its eigenvector and a label (``"pitch"`` or ``"tilt/yaw"``)."""

    eigenvalue: complex
    eigenvector: np.ndarray
    label: str

    @property
    def frequency_hz(self) -> float:
        """Oscillation frequency |Im(lambda)| / (2 pi)."""
        return abs(self.eigenvalue.imag) / (2 * math.pi)


@dataclass(frozen=True)
class EigenAnalysis:
    """Eigenvalues and modes of the linearization (section 4.1, Appendix C)."""

    A: np.ndarray
    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    modes: tuple[Mode, ...]
    polynomial: np.ndarray
    trace: float

    def by_label(self, label: str) -> list[Mode]:
        """Modes whose label is ``label``."""
        return [m for m in self.modes if m.label == label]

    @property
    def nonzero_eigenvalues(self) -> np.ndarray:
        """The four nonzero eigenvalues (roots of the quartic of eqs. 62/66)."""
        return np.array([m.eigenvalue for m in self.modes])


def _label_modes(
    model: Model,
    A: np.ndarray,
    roots: np.ndarray,
    block: list[int],
    pitch_name: str,
    tilt_names: tuple[str, ...],
) -> list[Mode]:
    """Eigenvectors of the full A for the block's roots, labelled by which angle dominates."""
    n = A.shape[0]
    pitch_i = model.state_index(pitch_name)
    tilt_i = [model.state_index(k) for k in tilt_names]
    modes = []
    scores = []
    for lam in roots:
        # eigenvector: null vector of (A - lam I) from the SVD (robust for repeated roots)
        _, _, vh = np.linalg.svd(A - lam * np.eye(n))
        v = vh[-1].conj()
        v = v / v[np.argmax(np.abs(v))]
        pitch = abs(v[pitch_i])
        tilt = sum(abs(v[i]) for i in tilt_i)
        scores.append(pitch / (pitch + tilt + 1e-300))
        modes.append(v)
    order = np.argsort(scores)[::-1]
    labels = ["tilt/yaw"] * len(roots)
    for k in order[:2]:
        labels[k] = "pitch"
    del block
    return [Mode(complex(r), v, lab) for r, v, lab in zip(roots, modes, labels)]


def open_loop_polynomial(A: np.ndarray, model: Model) -> np.ndarray:
    """Coefficients of the quartic of eqs. 62/66 (highest power first).

    ``det(lambda I - A) = quartic(lambda) lambda^10``; the quartic is the
    characteristic polynomial of the closed block (sigma1, sigma3, sigma4, theta,
    gamma) divided by its one zero root.
    """
    idx = _block(model, LATERAL_LONGITUDINAL)
    c = np.real(np.poly(A[np.ix_(idx, idx)]))
    return c[:-1]


def eigen_analysis(model: Model, speed: float = 0.0, omega_b: float = 0.0, omega_s: float = 0.0) -> EigenAnalysis:
    """Eigenvalues and labelled modes of the open loop at straight running (eq. 57).

    Parameters
    ----------
    model : Unicycle
    speed : float
        v* (m/s).
    omega_b, omega_s : float
        Flywheel spin rates (rad/s).
    """
    speed, omega_b, omega_s = (_finite(k, v) for k, v in (("speed", speed), ("omega_b", omega_b), ("omega_s", omega_s)))
    A, _ = model.linearize(speed=speed, omega_b=omega_b, omega_s=omega_s)
    w, V = np.linalg.eig(A)
    poly = open_loop_polynomial(A, model)
    roots = np.roots(poly)
    modes = _label_modes(model, A, roots, _block(model, LATERAL_LONGITUDINAL), "gamma", ("theta", "psi"))
    return EigenAnalysis(A, w, V, tuple(modes), poly, float(np.trace(A)))


def closed_loop_matrix(
    model: Model, controller: Any, speed: float = 0.0, omega_b: float = 0.0, omega_s: float = 0.0
) -> np.ndarray:
    """Closed-loop matrix ``A_bar = A + B dk/dx`` at straight running (eqs. 69–70).

    Parameters
    ----------
    model : Unicycle
    controller : Controller
        A law ``u = k(x)`` with a ``jacobian(x)`` (e.g. :class:`appell.control.PD`);
        without one, ``dk/dx`` is taken by central differences.
    speed, omega_b, omega_s : float
        The operating point of eq. 57.

    Returns
    -------
    ndarray, shape (14, 14)
    """
    speed, omega_b, omega_s = (_finite(k, v) for k, v in (("speed", speed), ("omega_b", omega_b), ("omega_s", omega_s)))
    if not callable(controller):
        raise InvalidInputError(
            f"controller={controller!r} is not a feedback law u = k(x); pass e.g. appell.control.PD()."
        )
    if hasattr(controller, "bind"):  # e.g. PD takes its channels and default gains from the model
        controller = controller.bind(model)
    x = model.operating_point(speed, omega_b, omega_s)
    u0 = np.asarray(controller(x), dtype=float)
    A, B = model.jacobian(x, u0)
    if hasattr(controller, "jacobian"):
        K = np.asarray(controller.jacobian(x), dtype=float)
    else:
        K = np.zeros((model.n_inputs, model.n_states))
        for j in range(model.n_states):
            h = 1e-6 * max(1.0, abs(x[j]))
            e = np.zeros_like(x)
            e[j] = h
            K[:, j] = (np.asarray(controller(x + e)) - np.asarray(controller(x - e))) / (2 * h)
    return A + B @ K


def closed_loop_polynomial(A_bar: np.ndarray, model: Model) -> np.ndarray:
    """Coefficients of p(lambda) of eq. 71 / (B9).

    ``det(lambda I - A_bar) = p(lambda) lambda^8``.
    """
    idx = _block(model, CLOSED_LOOP_BLOCK)
    return np.real(np.poly(A_bar[np.ix_(idx, idx)]))


def closed_loop_eigenvalues(A_bar: np.ndarray, model: Model) -> np.ndarray:
    """The six nonzero closed-loop eigenvalues (roots of p(lambda)), sorted by real part."""
    idx = _block(model, CLOSED_LOOP_BLOCK)
    w = np.linalg.eigvals(A_bar[np.ix_(idx, idx)])
    return w[np.lexsort((w.imag, w.real))]


@dataclass(frozen=True)
class Controllability:
    """Rank of the controllability matrix and the uncontrollable modes (section 4.2)."""

    rank: int
    n_states: int
    basis: np.ndarray
    uncontrollable_eigenvalues: np.ndarray
    uncontrollable_states: tuple[str, ...]
    uncontrollable_directions: np.ndarray

    def describe_directions(self, state_names: tuple[str, ...], threshold: float = 0.05) -> list[str]:
        """Each uncontrollable direction as a readable combination of states."""
        out = []
        for k in range(self.uncontrollable_directions.shape[1]):
            v = self.uncontrollable_directions[:, k]
            v = v / v[np.argmax(np.abs(v))]
            terms = [f"{c:+.3g} {n}" for c, n in zip(v, state_names) if abs(c) > threshold]
            out.append(" ".join(terms))
        return out

    @property
    def controllable(self) -> bool:
        """Whether the pair (A, B) is controllable."""
        return self.rank == self.n_states


def _orth(M: np.ndarray, tol: float) -> np.ndarray:
    if M.size == 0:
        return M
    u, s, _ = np.linalg.svd(M, full_matrices=False)
    r = int(np.sum(s > tol * max(1.0, s[0] if len(s) else 1.0)))
    return u[:, :r]


def controllability(
    A: np.ndarray, B: np.ndarray, state_names: tuple[str, ...] = (), tol: float = 1e-9
) -> Controllability:
    """Controllable subspace of (A, B) by orthogonal Krylov iteration (stable, unlike ctrb powers).

    Returns its dimension (the rank of the controllability matrix), an orthonormal
    basis, the eigenvalues of the uncontrollable part, and the states that have no
    component in the controllable subspace.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise InvalidInputError(f"controllability needs A (n, n) and B (n, m); got A {A.shape} and B {B.shape}.")
    n = A.shape[0]
    V = _orth(B, tol)
    for _ in range(n + 1):  # each pass that goes on adds a dimension: at most n passes
        W = _orth(np.hstack([V, A @ V]), tol)
        if W.shape[1] == V.shape[1] or W.shape[1] == n:
            V = W
            break
        V = W
    r = V.shape[1]
    if r < n:
        full = np.linalg.svd(V, full_matrices=True)[0]
        U = full[:, r:]
        unc = np.linalg.eigvals(U.T @ A @ U)
    else:
        U = np.zeros((n, 0))
        unc = np.array([], dtype=complex)
    names = state_names or tuple(f"x{i}" for i in range(n))
    proj = np.sum(V**2, axis=1)
    unreachable = tuple(nm for nm, p in zip(names, proj) if p < 1e-12)
    return Controllability(r, n, V, unc, unreachable, U)
