"""Control design: pole placement for the structured PD law, full-state place/LQR.

The PD law (eqs. 67–68) makes the closed-loop matrix affine in the six gains,
``A_bar(g) = A + B sum_k g_k K_k``. Pole placement matches the coefficients of
p(lambda) (eq. 71) to those of the requested poles by Newton iterations (scipy's
``root``) from many starting points; every solution is verified by ``eig(A_bar)``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.analysis.linear import (
    CLOSED_LOOP_BLOCK,
    closed_loop_matrix,
    controllability,
)
from appell.control.laws import StateFeedback
from appell.control.pd import PD
from appell.errors import AppellError, InvalidInputError

if TYPE_CHECKING:  # pragma: no cover - types only (no import cycle at run time)
    from appell.models.base import Model

__all__ = [
    "FullStateDesign",
    "PolePlacementError",
    "lqr_full_state",
    "pd_from_poles",
    "place_full_state",
    "place_pd",
]


class PolePlacementError(AppellError, ValueError):
    """The requested closed-loop poles cannot be reached by the controller's gains."""


def _poles(poles: Sequence[complex], n: int) -> np.ndarray:
    arr = np.asarray(poles, dtype=complex).ravel()
    if arr.shape != (n,):
        raise InvalidInputError(f"give exactly {n} desired poles; got {arr.shape[0]}.")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError("desired poles must be finite.")
    coeffs = np.poly(arr)
    if np.max(np.abs(coeffs.imag)) > 1e-9 * np.max(np.abs(coeffs)):
        raise InvalidInputError("complex desired poles must come in conjugate pairs (the gains are real).")
    return arr


def _pd_basis(
    model: Model, speed: float, omega_b: float, omega_s: float
) -> tuple[np.ndarray, list[np.ndarray], list[int]]:
    A0 = closed_loop_matrix(model, PD(0, 0, 0, 0, 0, 0), speed, omega_b, omega_s)
    cols = []
    for k in range(6):
        g = [0.0] * 6
        g[k] = 1.0
        cols.append(closed_loop_matrix(model, PD(*g), speed, omega_b, omega_s) - A0)
    idx = [model.state_index(n) for n in CLOSED_LOOP_BLOCK]
    return A0, cols, idx


def pd_from_poles(
    model: Model,
    poles: Sequence[complex],
    speed: float = 0.0,
    omega_b: float = 0.0,
    omega_s: float = 0.0,
    *,
    starts: int = 48,
    seed: int = 0,
    tol: float = 1e-8,
) -> list[PD]:
    """Every set of PD gains found that places the six closed-loop poles at ``poles``.

    Parameters
    ----------
    model : Model
    poles : sequence of 6 complex
        Desired roots of p(lambda) (eq. 71); complex ones in conjugate pairs.
    speed, omega_b, omega_s : float
        Operating point (eq. 57).
    starts : int
        Number of starting points of the Newton solver.
    seed : int
        Seed of the starting points.
    tol : float
        Tolerance on the coefficients of p(lambda), relative to the requested ones.

    Returns
    -------
    list of PD
        Distinct solutions, smallest gain norm first.

    Raises
    ------
    PolePlacementError
        When no gains reach the poles (the structured law cannot place them).
    """
    from scipy.optimize import root

    target_poles = _poles(poles, 6)
    target = np.real(np.poly(target_poles))[1:]
    scale = np.maximum(np.abs(target), 1.0)
    A0, cols, idx = _pd_basis(model, speed, omega_b, omega_s)
    sub0 = A0[np.ix_(idx, idx)]
    subs = [c[np.ix_(idx, idx)] for c in cols]

    def residual(g: np.ndarray) -> np.ndarray:
        Ab = sub0 + sum(gk * ck for gk, ck in zip(g, subs))
        return (np.real(np.poly(Ab))[1:] - target) / scale

    rng = np.random.default_rng(seed)
    magnitude = max(1.0, float(np.max(np.abs(target_poles))))
    guesses = [np.array(PD().bind(model).gains)]
    for _ in range(starts - 1):
        guesses.append(rng.uniform(-1, 1, 6) * 10 ** rng.uniform(0, math.log10(10 * magnitude) + 1, 6))
    found: list[np.ndarray] = []
    for g0 in guesses:
        sol = root(residual, g0, method="hybr", options={"xtol": 1e-13})
        g = sol.x
        if not np.all(np.isfinite(g)):
            continue
        # verify on the coefficients: eigenvalues of repeated poles are ill-conditioned
        if np.max(np.abs(residual(g))) < tol:
            if not any(np.allclose(g, f, rtol=1e-6, atol=1e-8) for f in found):
                found.append(g)
    if not found:
        raise PolePlacementError(
            f"no PD gains place the closed-loop poles at {np.round(target_poles, 6).tolist()} "
            f"at speed={speed} m/s, omega_b={omega_b}, omega_s={omega_s} rad/s; the structured "
            "PD law cannot reach them (try other poles, or full-state feedback)."
        )
    found.sort(key=lambda g: float(np.linalg.norm(g)))
    return [PD(*map(float, g), model=model) for g in found]


def place_pd(
    model: Model,
    poles: Sequence[complex] | None = None,
    speed: float = 0.0,
    omega_b: float = 0.0,
    omega_s: float = 0.0,
    *,
    margin: float | None = None,
    near: PD | None = None,
) -> PD:
    """PD gains that place the six closed-loop poles (or meet a stability margin).

    Parameters
    ----------
    model : Model
    poles : sequence of 6 complex, optional
        Desired closed-loop poles.
    speed, omega_b, omega_s : float
        Operating point.
    margin : float, optional
        Instead of ``poles``: place the poles at ``-margin * (1, 1.5, 2, 2.5, 3, 3.5)``,
        so that every mode decays at least as fast as ``exp(-margin t)``.
    near : PD, optional
        Among several solutions return the one closest to these gains (default: the
        smallest gains).
    """
    if (poles is None) == (margin is None):
        raise InvalidInputError("give either poles (6 values) or margin (a positive decay rate).")
    if margin is not None:
        m = float(margin)
        if not (math.isfinite(m) and m > 0):
            raise InvalidInputError(f"margin={margin!r} must be a positive finite decay rate (1/s).")
        poles = [-m * f for f in (1.0, 1.5, 2.0, 2.5, 3.0, 3.5)]
    assert poles is not None
    sols = pd_from_poles(model, poles, speed, omega_b, omega_s)
    if near is None:
        return sols[0]
    ref = np.array(near.bind(model).gains)
    return min(sols, key=lambda c: float(np.linalg.norm(np.array(c.gains) - ref)))


@dataclass(frozen=True)
class FullStateDesign:
    """A full-state feedback design on the controllable part of the linearization.

    Attributes
    ----------
    controller : StateFeedback
        The law ``u = u* - K (x - x*)``.
    K : ndarray, shape (m, n)
        Gains in the model's full state order (zero columns for states not fed back).
    closed_loop_eigenvalues : ndarray, shape (n,)
        Eigenvalues of ``A - B K`` (the full state, zeros of the left-out coordinates included).
    controllable_rank : int
        Dimension of the controllable subspace of the system the design was done on.
    uncontrollable_eigenvalues : ndarray
        Eigenvalues of its uncontrollable part (no feedback moves them).
    feedback_states : tuple of str
        The states whose columns of ``K`` may be nonzero (the design's reduced system).
    """

    controller: StateFeedback
    K: np.ndarray
    closed_loop_eigenvalues: np.ndarray
    controllable_rank: int
    uncontrollable_eigenvalues: np.ndarray
    feedback_states: tuple[str, ...] = ()


def _controllable_part(model: Model, speed: float, omega_b: float, omega_s: float) -> tuple[Any, ...]:
    x = model.operating_point(speed, omega_b, omega_s)
    A, B = model.linearize(speed, omega_b, omega_s)
    ctr = controllability(A, B, tuple(model.state_names))
    T = ctr.basis
    return x, A, B, T, ctr


def place_full_state(
    model: Model,
    poles: Sequence[complex],
    speed: float = 0.0,
    omega_b: float = 0.0,
    omega_s: float = 0.0,
) -> FullStateDesign:
    """Full-state pole placement (python-control ``place``) on the controllable subspace.

    ``poles`` must have as many entries as the controllable subspace has dimensions;
    the uncontrollable modes (which no feedback moves) are reported.

    Parameters
    ----------
    model : Model
        The model to stabilise (linearised at its operating point).
    poles : sequence of complex
        Closed-loop poles (1/s), as many as the controllable subspace has dimensions; complex
        ones in conjugate pairs.
    speed : float, optional
        Forward speed of the operating point (m/s).
    omega_b, omega_s : float, optional
        Steady rates of the balance and steering flywheels (rad/s).
    """
    import control

    x, A, B, T, ctr = _controllable_part(model, speed, omega_b, omega_s)
    p = _poles(poles, ctr.rank)
    Ac, Bc = T.T @ A @ T, T.T @ B
    with warnings.catch_warnings():
        # the YT iteration only optimizes robustness; the poles are verified below
        warnings.filterwarnings("ignore", message="Convergence was not reached")
        Kc = control.place(Ac, Bc, p)
    K = Kc @ T.T
    got = np.linalg.eigvals(Ac - Bc @ Kc)
    if np.max(np.abs(np.sort_complex(got) - np.sort_complex(p))) > 1e-6 * max(1.0, np.max(np.abs(p))):
        raise PolePlacementError(f"full-state placement missed the poles: got {np.sort_complex(got)}.")
    Acl = A - B @ K
    return FullStateDesign(
        StateFeedback(K, x),
        K,
        np.linalg.eigvals(Acl),
        ctr.rank,
        ctr.uncontrollable_eigenvalues,
        tuple(model.state_names),
    )


def _fed_back(model: Model, include_cyclic: bool | Sequence[str]) -> list[int]:
    """Indices of the states an LQR feeds back: all but the cyclic coordinates not opted in."""
    cyclic = tuple(c for c in type(model).cyclic_coordinates if c in model.state_names)
    if isinstance(include_cyclic, bool):
        included = cyclic if include_cyclic else ()
    elif isinstance(include_cyclic, str) or not all(isinstance(c, str) for c in include_cyclic):
        raise InvalidInputError(
            f"include_cyclic={include_cyclic!r} must be True, False or a sequence of names of cyclic "
            f"coordinates ({', '.join(cyclic) or 'none'})."
        )
    else:
        included = tuple(include_cyclic)
        unknown = [c for c in included if c not in cyclic]
        if unknown:
            raise InvalidInputError(
                f"include_cyclic names {unknown[0]!r}, which is not a cyclic coordinate of {model.name}; "
                f"choose from {', '.join(cyclic) or 'none'}."
            )
    return [i for i, n in enumerate(model.state_names) if n not in cyclic or n in included]


def _invariant_projection(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``P = I - V (W^T V)^-1 W^T``: the error with its conserved part moved into momentum storage.

    The left null vectors ``W`` of ``[A B]`` are quantities no input changes (for the
    unicycle the vertical angular momentum, ``w.x`` with tilt, yaw rate and steering
    flywheel rate). A law on the controllable part that drives the whole error to zero
    fights them and settles in a steady turn. ``V`` is ``W`` projected on the states nothing
    depends on (zero columns of ``A``: flywheel rates), equilibria that can hold the
    conserved amount; ``K P`` then lets the loop settle there: upright, straight, the
    flywheel spinning. The identity when there is no invariant or no such state.
    """
    from scipy.linalg import null_space

    n = A.shape[0]
    W = null_space(np.hstack([A, B]).T)
    if W.shape[1] == 0:
        return np.eye(n)
    scale = max(1.0, float(np.max(np.abs(A))))
    free = np.max(np.abs(A), axis=0) <= 1e-12 * scale
    V = W * free[:, None]
    M = W.T @ V
    if np.linalg.cond(M) > 1e8:
        return np.eye(n)
    return np.eye(n) - V @ np.linalg.solve(M, W.T)


def lqr_full_state(
    model: Model,
    Q: Any = None,
    R: Any = None,
    speed: float = 0.0,
    omega_b: float = 0.0,
    omega_s: float = 0.0,
    *,
    include_cyclic: bool | Sequence[str] = False,
) -> FullStateDesign:
    """LQR (python-control ``lqr``) on the controllable subspace, without the cyclic coordinates.

    By default the law does not feed back the model's cyclic coordinates
    (``model.cyclic_coordinates``; for the unicycle the yaw, the contact-point position and
    the wheel and flywheel angles): no sensor measures them, the dynamics of the other states
    do not depend on them, and a law that feeds them back falls or spins in yaw once they
    are left out (dropped, or read as zero); on a running unicycle it would also regulate
    the growing position and wheel angle back to the operating point's. The design is done
    on the reduced system (the other states), and the gains on the cyclic columns of ``K``
    are exactly zero. A quantity that no input changes (a left null vector of ``[A B]``, for
    the unicycle the vertical angular momentum) is left to the states that store it (the
    steering flywheel's rate), so the loop settles upright and straight rather than in a
    turn; the closed-loop eigenvalues are the LQR's on the controllable part.

    Parameters
    ----------
    model : Model
    Q : array_like, shape (n, n), optional
        State weight in the full state order (default identity); the rows and columns
        of the states not fed back are unused.
    R : array_like, shape (m, m), optional
        Input weight (default identity).
    speed, omega_b, omega_s : float
        Operating point (eq. 57).
    include_cyclic : bool or sequence of str
        ``True`` feeds back every cyclic coordinate as well (the design on the whole
        state); a sequence feeds back the named ones (e.g. ``("psi",)`` to hold the
        heading where it is measured). Default ``False``.

    Returns
    -------
    FullStateDesign
        With ``feedback_states`` the states of the reduced system.

    Raises
    ------
    InvalidInputError
        For Q or R of the wrong shape, or ``include_cyclic`` naming a non-cyclic state.
    """
    import control

    x = model.operating_point(speed, omega_b, omega_s)
    A, B = model.linearize(speed, omega_b, omega_s)
    n, m = A.shape[0], B.shape[1]
    Qf = np.eye(n) if Q is None else np.asarray(Q, dtype=float)
    Rm = np.eye(m) if R is None else np.asarray(R, dtype=float)
    if Qf.shape != (n, n) or Rm.shape != (m, m):
        raise InvalidInputError(f"Q must be ({n}, {n}) and R ({m}, {m}); got {Qf.shape}, {Rm.shape}.")
    fed = _fed_back(model, include_cyclic)
    left = [i for i in range(n) if i not in fed]
    if left and np.max(np.abs(A[np.ix_(fed, left)])) > 1e-12 * max(1.0, float(np.max(np.abs(A)))):
        # a coordinate declared cyclic that the other states depend on (never for shipped models)
        raise InvalidInputError(
            f"the dynamics of {model.name} depend on its cyclic coordinates at this operating point; "
            "pass include_cyclic=True to design on the whole state."
        )
    names = tuple(model.state_names[i] for i in fed)
    Ar, Br = A[np.ix_(fed, fed)], B[fed]
    ctr = controllability(Ar, Br, names)
    T = ctr.basis
    Ac, Bc = T.T @ Ar @ T, T.T @ Br
    Kc, _, _ = control.lqr(Ac, Bc, T.T @ Qf[np.ix_(fed, fed)] @ T, Rm)
    K = np.zeros((m, n))
    K[:, fed] = np.asarray(Kc) @ T.T @ _invariant_projection(Ar, Br)
    Acl = A - B @ K
    return FullStateDesign(
        StateFeedback(K, x), K, np.linalg.eigvals(Acl), ctr.rank, ctr.uncontrollable_eigenvalues, names
    )
