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
    "MIXED_LABEL",
    "MODE_MIX_THRESHOLD",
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
    """One eigenvalue with its eigenvector and a label.

    The label is ``"pitch"``, ``"tilt/yaw"`` or, when the eigenvector mixes the two
    substantially, ``"pitch+tilt"`` (:data:`MODE_MIX_THRESHOLD`). Both members of a
    complex-conjugate pair always carry the same label.
    """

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


#: Label of a mode whose eigenvector carries both pitch and tilt (see :data:`MODE_MIX_THRESHOLD`).
MIXED_LABEL = "pitch+tilt"
#: A mode is ``"pitch"`` when its pitch share |gamma| / (|gamma| + |theta|) is at least
#: ``1 - MODE_MIX_THRESHOLD``, ``"tilt/yaw"`` when it is at most ``MODE_MIX_THRESHOLD``, and
#: :data:`MIXED_LABEL` in between (the spinning flywheels couple pitch and tilt).
MODE_MIX_THRESHOLD = 0.25


def _null_vector(A: np.ndarray, lam: complex) -> np.ndarray:
    """Eigenvector of ``A`` for ``lam``: null vector of ``A - lam I`` (SVD, robust for repeated roots)."""
    _, _, vh = np.linalg.svd(A - lam * np.eye(A.shape[0]))
    v = vh[-1].conj()
    return v / v[np.argmax(np.abs(v))]


def _label_modes(
    model: Model,
    A: np.ndarray,
    roots: np.ndarray,
    pitch_name: str,
    tilt_name: str,
) -> list[Mode]:
    """Eigenvectors of the full A for the block's roots, labelled by their pitch share.

    One decision per complex-conjugate pair: the eigenvector of the member with
    ``Im > 0`` is computed and labelled, and its partner gets the conjugate vector and
    the same label. The share compares only the pitch and tilt angles: the yaw angle is
    not a state of the block, it integrates the yaw rate, so its amplitude ~ 1/|lambda|
    would make every slow mode look like yaw.
    """
    pitch_i, tilt_i = model.state_index(pitch_name), model.state_index(tilt_name)
    scale = max(1.0, float(np.max(np.abs(roots)))) if len(roots) else 1.0
    remaining = [complex(r) for r in roots]
    modes: list[Mode] = []
    while remaining:
        lam = remaining.pop(0)
        partner = None
        if abs(lam.imag) > 1e-9 * scale:
            # its conjugate partner: the nearest remaining root to conj(lam)
            k = int(np.argmin([abs(r - lam.conjugate()) for r in remaining]))
            partner = remaining.pop(k)
            if lam.imag < 0:
                lam, partner = partner, lam
        v = _null_vector(A, lam)
        pitch, tilt = abs(v[pitch_i]), abs(v[tilt_i])
        share = pitch / (pitch + tilt) if pitch + tilt > 0 else 0.5
        if share >= 1.0 - MODE_MIX_THRESHOLD:
            label = "pitch"
        elif share <= MODE_MIX_THRESHOLD:
            label = "tilt/yaw"
        else:
            label = MIXED_LABEL
        if partner is None:
            modes.append(Mode(lam, v, label))
        else:
            modes += [Mode(lam, v, label), Mode(lam.conjugate(), v.conj(), label)]
    return modes


def open_loop_polynomial(A: np.ndarray, model: Model) -> np.ndarray:
    """Coefficients of the quartic of eqs. 62/66 (highest power first).

    ``det(lambda I - A) = quartic(lambda) lambda^10``; the quartic is the
    characteristic polynomial of the closed block (sigma1, sigma3, sigma4, theta,
    gamma) divided by its one zero root.

    Parameters
    ----------
    A : ndarray
        The open-loop state matrix of the model's full state (1/s entries).
    model : Model
        The model whose lateral/longitudinal block (its state names) is taken from ``A``.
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

    Notes
    -----
    Each mode is labelled by the pitch share of its eigenvector (see :class:`Mode`);
    a complex-conjugate pair is labelled once, so its two members never disagree.
    """
    speed, omega_b, omega_s = (_finite(k, v) for k, v in (("speed", speed), ("omega_b", omega_b), ("omega_s", omega_s)))
    A, _ = model.linearize(speed=speed, omega_b=omega_b, omega_s=omega_s)
    w, V = np.linalg.eig(A)
    poly = open_loop_polynomial(A, model)
    roots = np.roots(poly)
    modes = _label_modes(model, A, roots, "gamma", "theta")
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

    Parameters
    ----------
    A_bar : ndarray
        The closed-loop matrix ``A_bar = A + B dk/dx`` of eqs. 69–70 (:func:`closed_loop_matrix`).
    model : Model
        The model whose closed-loop block (its state names) is taken from ``A_bar``.
    """
    idx = _block(model, CLOSED_LOOP_BLOCK)
    return np.real(np.poly(A_bar[np.ix_(idx, idx)]))


def closed_loop_eigenvalues(A_bar: np.ndarray, model: Model) -> np.ndarray:
    """The six nonzero closed-loop eigenvalues (roots of p(lambda)), sorted by real part.

    Parameters
    ----------
    A_bar : ndarray
        The closed-loop matrix ``A_bar = A + B dk/dx`` of eqs. 69–70 (:func:`closed_loop_matrix`).
    model : Model
        The model whose closed-loop block (its state names) is taken from ``A_bar``.
    """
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
        """Each uncontrollable direction as a readable combination of states.

        Parameters
        ----------
        state_names : tuple of str
            Names of the states, in the order of the rows of the directions.
        threshold : float, optional
            Smallest magnitude of a coefficient that is shown, relative to the largest (which is
            scaled to 1); dimensionless.
        """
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

    Parameters
    ----------
    A : ndarray
        State matrix, shape ``(n, n)``.
    B : ndarray
        Input matrix, shape ``(n, m)``.
    state_names : tuple of str, optional
        Names of the ``n`` states, used to report the states outside the controllable subspace.
    tol : float, optional
        Relative tolerance of the rank decisions of the Krylov iteration (dimensionless).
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
