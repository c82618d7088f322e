"""Open-loop transfer functions from the torques to pitch, tilt and yaw (Appendix D)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - types only (no import cycle at run time)
    from appell.models.base import Model

__all__ = ["PAIRS", "TransferFunctionInfo", "transfer_functions", "transfer_functions_closed_form"]

#: (input, output) pairs of Appendix D.
PAIRS = (
    ("M_w", "gamma"),
    ("M_b", "theta"),
    ("M_s", "psi"),
    ("M_b", "psi"),
    ("M_s", "theta"),
    ("M_w", "theta"),
    ("M_b", "gamma"),
    ("M_s", "gamma"),
    ("M_w", "psi"),
)


@dataclass(frozen=True)
class TransferFunctionInfo:
    """One transfer function with its poles, zeros and phase classification."""

    input: str
    output: str
    tf: Any  # control.TransferFunction
    poles: np.ndarray
    zeros: np.ndarray

    @property
    def is_zero(self) -> bool:
        """Whether the transfer function vanishes identically."""
        return bool(np.all(np.abs(self.tf.num[0][0]) < 1e-12))

    @property
    def non_minimum_phase(self) -> bool:
        """Whether a zero lies in the open right half-plane."""
        return bool(np.any(self.zeros.real > 1e-9))

    @property
    def name(self) -> str:
        """``T_{input -> output}``."""
        return f"T_{self.input}->{self.output}"


def _info(inp: str, out: str, tf: Any) -> TransferFunctionInfo:
    import control

    if np.all(np.abs(tf.num[0][0]) < 1e-12):
        return TransferFunctionInfo(inp, out, control.tf([0.0], [1.0]), np.array([]), np.array([]))
    return TransferFunctionInfo(inp, out, tf, np.asarray(control.poles(tf)), np.asarray(control.zeros(tf)))


def _minimal_tf(A: np.ndarray, B: np.ndarray, C: np.ndarray, tol: float) -> Any:
    """SISO transfer function of the controllable and observable part (Kalman decomposition).

    Removing the uncontrollable/unobservable states first (orthogonal Krylov bases)
    cancels the pole-zero pairs at the origin exactly, without slycot.
    """
    import control
    from scipy.signal import ss2tf

    from appell.analysis.linear import controllability

    V = controllability(A, B, tol=tol).basis
    Ac, Bc, Cc = V.T @ A @ V, V.T @ B, C @ V
    if Ac.shape[0] == 0:
        return control.tf([0.0], [1.0])
    W = controllability(Ac.T, Cc.T, tol=tol).basis
    Ao, Bo, Co = W.T @ Ac @ W, W.T @ Bc, Cc @ W
    if Ao.shape[0] == 0:
        return control.tf([0.0], [1.0])
    num, den = ss2tf(Ao, Bo, Co, np.zeros((1, 1)))
    num = np.trim_zeros(np.where(np.abs(num[0]) < 1e-10 * np.max(np.abs(num[0])), 0.0, num[0]), "f")
    return control.tf(num if num.size else [0.0], den)


def transfer_functions(
    model: Model, speed: float = 0.0, omega_b: float = 0.0, omega_s: float = 0.0, *, tol: float = 1e-7
) -> dict[tuple[str, str], TransferFunctionInfo]:
    """Transfer functions of Appendix D from the state space, with cancellations removed.

    Returns a dict keyed by ``(input, output)``.

    Parameters
    ----------
    model : Model
        The unicycle model.
    speed : float, optional
        Forward speed of the steady motion (m/s).
    omega_b, omega_s : float, optional
        Steady rates of the balance and steering flywheels (rad/s).
    tol : float, optional
        Relative distance below which a pole and a zero cancel (dimensionless).
    """
    import control

    A, B = model.linearize(speed, omega_b, omega_s)
    out: dict[tuple[str, str], TransferFunctionInfo] = {}
    for inp, outp in PAIRS:
        j = model.input_names.index(inp)
        i = model.state_index(outp)
        C = np.zeros((1, A.shape[0]))
        C[0, i] = 1.0
        tf = _minimal_tf(A, B[:, [j]], C, tol)
        num = np.atleast_1d(np.squeeze(tf.num[0][0]))
        scale = np.max(np.abs(num)) if num.size else 0.0
        if scale < 1e-12:
            tf = control.tf([0.0], [1.0])
        out[(inp, outp)] = _info(inp, outp, tf)
    return out


def transfer_functions_closed_form(model: Model, speed: float = 0.0) -> dict[tuple[str, str], TransferFunctionInfo]:
    """Appendix D's closed forms (non-spinning flywheels) with the entries A_ij, B_ij.

    Parameters
    ----------
    model : Model
        The unicycle model.
    speed : float, optional
        Forward speed of the straight run (m/s).
    """
    import control

    A, B = model.linearize(speed, 0.0, 0.0)
    a = lambda i, j: A[i - 1, j - 1]  # noqa: E731 - 1-based like the paper
    b = lambda i, j: B[i - 1, j - 1]  # noqa: E731
    tilt = a(1, 3) * a(3, 1) + a(1, 7)
    zero = control.tf([0.0], [1.0])
    forms = {
        ("M_w", "gamma"): control.tf([b(4, 1)], [1.0, 0.0, -a(4, 8)]),
        ("M_b", "theta"): control.tf([b(1, 2)], [1.0, 0.0, -tilt]),
        ("M_s", "psi"): control.tf([b(3, 3), 0.0, -b(3, 3) * a(1, 7)], [1.0, 0.0, -tilt, 0.0, 0.0]),
        ("M_b", "psi"): control.tf([a(3, 1) * b(1, 2)], [1.0, 0.0, -tilt, 0.0]),
        ("M_s", "theta"): control.tf([a(1, 3) * b(3, 3)], [1.0, 0.0, -tilt, 0.0]),
        ("M_w", "theta"): zero,
        ("M_b", "gamma"): zero,
        ("M_s", "gamma"): zero,
        ("M_w", "psi"): zero,
    }
    return {k: _info(*k, tf) for k, tf in forms.items()}
