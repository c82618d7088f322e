"""Critical speed and root loci of straight running (section 4.1, Figs. 3–5)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._atomic import atomic_open
from appell.analysis.linear import LATERAL_LONGITUDINAL, _finite, closed_loop_eigenvalues, closed_loop_matrix
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover - types only (no import cycle at run time)
    from appell.models.base import Model

__all__ = [
    "NEUTRAL_TOLERANCE",
    "RootLocus",
    "critical_speed",
    "critical_speed_closed_form",
    "pitch_tilt_pairs",
    "root_locus",
    "tilt_eigenvalues",
    "tilt_unstable",
    "unicycle_linear_metrics",
]

#: Relative tolerance below which a real part counts as neutral (critical_speed, sweeps).
NEUTRAL_TOLERANCE = 1e-9


def _block_polys(model: Model, speeds: np.ndarray, omega_b: float, omega_s: float) -> np.ndarray:
    """Jacobians of the closed 5x5 block at many speeds at once (batched generated code)."""
    idx = [model.state_index(n) for n in LATERAL_LONGITUDINAL]
    X = np.stack([model.operating_point(float(v), omega_b, omega_s) for v in speeds])
    A = model.jacobian_batch(X)[0]
    return A[:, idx][:, :, idx]


def _split_roots(roots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split the four roots of the quartic (eqs. 62/66) into the pitch and tilt pairs.

    The pitch pair is real with one unstable root (section 4.1): it holds the largest
    real root, and its partner is the most negative other real root; the other two are
    the tilt pair (Figs. 3–5). A complex-conjugate pair is never split: where the
    spinning flywheels make a conjugate pair the most unstable root (e.g. at v* = 0,
    omega* = 50 rad/s), that pair is the pitch pair and the other two are the tilt pair.
    """
    order = np.argsort(-roots.real, kind="stable")
    r = [complex(z) for z in roots[order]]
    tol = 1e-9 * max(1.0, float(np.max(np.abs(roots))))
    top, rest = r[0], r[1:]
    if abs(top.imag) > tol:
        partner = rest.pop(int(np.argmin([abs(z - top.conjugate()) for z in rest])))
        pitch = np.array([top, partner], dtype=complex)
    else:
        # complex roots come in pairs, so with a real top one more real root remains
        reals = [k for k, z in enumerate(rest) if abs(z.imag) <= tol]
        partner = rest.pop(min(reals, key=lambda k: rest[k].real))
        pitch = np.array([partner.real, top.real], dtype=complex)
    tilt = np.asarray(rest, dtype=complex)
    pitch = pitch[np.lexsort((pitch.imag, pitch.real))]
    tilt = tilt[np.lexsort((tilt.imag, tilt.real))]
    return pitch, tilt


def _split_modes(model: Model, blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pitch and tilt pairs of each 5x5 block (one structural zero root is dropped)."""
    pitch = np.zeros((len(blocks), 2), complex)
    tilt = np.zeros((len(blocks), 2), complex)
    for k in range(len(blocks)):
        quartic = np.real(np.poly(blocks[k]))[:-1]
        pitch[k], tilt[k] = _split_roots(np.roots(quartic))
    return pitch, tilt


def _tilt_unstable(pitch: np.ndarray, tilt: np.ndarray, tol: float) -> np.ndarray:
    """Whether more than the one pitch root is unstable, at each speed.

    The pitch pair always has exactly one unstable root (section 4.1), so the tilt is
    unstable exactly when two or more roots of the quartic have positive real parts.
    Counting avoids labelling the modes, which mix strongly when the flywheels spin
    fast (then two unstable real roots can both look like pitch).
    """
    roots = np.concatenate([pitch, tilt], axis=1)
    return np.sum(roots.real > tol, axis=1) >= 2


def pitch_tilt_pairs(
    model: Model, speeds: Any, omega_b: float = 0.0, omega_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """The pitch pair lambda_{1,2} and the tilt/yaw pair lambda_{3,4} at many speeds (eqs. 62-66).

    Parameters
    ----------
    model : Unicycle
    speeds : array_like, shape (K,)
        Speeds v* (m/s).
    omega_b, omega_s : float
        Flywheel spin rates (rad/s).

    Returns
    -------
    pitch, tilt : ndarray, shape (K, 2)
    """
    v = np.atleast_1d(np.asarray(speeds, dtype=float))
    return _split_modes(model, _block_polys(model, v, omega_b, omega_s))


def tilt_unstable(pitch: np.ndarray, tilt: np.ndarray, tol: Any = NEUTRAL_TOLERANCE) -> np.ndarray:
    """Whether the tilt is unstable at each speed (more than the one pitch root unstable).

    Parameters
    ----------
    pitch : ndarray
        Pitch eigenvalues at each speed, shape ``(n, 2)`` (1/s).
    tilt : ndarray
        Tilt/yaw eigenvalues at each speed, shape ``(n, 2)`` (1/s).
    tol : float, optional
        Real part (1/s) below which a root counts as stable (the neutral band).
    """
    return _tilt_unstable(pitch, tilt, tol)


def tilt_eigenvalues(model: Model, speed: float, omega_b: float = 0.0, omega_s: float = 0.0) -> np.ndarray:
    """The tilt/yaw pair lambda_{3,4} at one speed.

    Parameters
    ----------
    model : Model
        The unicycle model.
    speed : float
        Forward speed of the straight run (m/s).
    omega_b, omega_s : float, optional
        Steady rates of the balance and steering flywheels (rad/s).
    """
    blocks = _block_polys(model, np.array([_finite("speed", speed)]), omega_b, omega_s)
    return _split_modes(model, blocks)[1][0]


def critical_speed_closed_form(model: Model) -> float:
    """Eq. 64 with the model's parameters (valid for omega_b* = omega_s* = 0)."""
    p = model.params
    mh = p["m"] + p["m_b"] + p["m_s"]
    num = (
        (p["m_w"] * p["R"] ** 2 + p["m_b"] * p["r_b"] ** 2 + 4 * p["J_z"])
        * (p["m_w"] * p["R"] + mh * (p["R"] + p["h"]))
        * p["g"]
    )
    den = (3 * p["m_w"] * p["R"] + 2 * mh * (p["R"] + p["h"])) * p["m_w"] * p["R"]
    return math.sqrt(num / den)


def critical_speed(
    model: Model,
    omega_b: float = 0.0,
    omega_s: float = 0.0,
    *,
    v_max: float = 50.0,
    n_grid: int = 400,
    tol: float = 1e-9,
    closed_form: bool = True,
) -> float:
    """Speed above which the tilt pair stops being unstable (section 4.1).

    For non-spinning flywheels this is eq. 64 in closed form. Otherwise the number of
    unstable roots of the quartic (eq. 66) is scanned (the tilt is unstable while more
    than the one pitch root is) over ``0 <= v <= v_max`` and the last
    unstable-to-stable crossing is refined by bisection. Returns 0 when the tilt is
    stable at every speed (the paper's omega* = 100 rad/s case).

    Parameters
    ----------
    model : Unicycle
    omega_b, omega_s : float
        Flywheel rates (rad/s).
    v_max : float
        Upper end of the scan (m/s).
    n_grid : int
        Scan points.
    tol : float
        Real parts below ``tol * max(1, |pitch|)`` count as stable (neutral).
    closed_form : bool
        Use eq. 64 when both rates are zero (default); ``False`` always scans.

    Raises
    ------
    InvalidInputError
        If the tilt is still unstable at ``v_max``.
    """
    omega_b, omega_s = _finite("omega_b", omega_b), _finite("omega_s", omega_s)
    v_max = _finite("v_max", v_max)
    if v_max <= 0:
        raise InvalidInputError(f"v_max={v_max} must be positive.")
    if closed_form and omega_b == 0.0 and omega_s == 0.0:
        return critical_speed_closed_form(model)
    speeds = np.linspace(0.0, v_max, n_grid)
    pitch, tilt = _split_modes(model, _block_polys(model, speeds, omega_b, omega_s))
    scale = max(1.0, float(np.max(np.abs(pitch))))
    unstable = _tilt_unstable(pitch, tilt, tol * scale)
    if unstable[-1]:
        raise InvalidInputError(
            f"the tilt pair is still unstable at v_max={v_max} m/s for omega_b={omega_b}, "
            f"omega_s={omega_s} rad/s; raise v_max."
        )
    if not np.any(unstable):
        return 0.0
    k = int(np.nonzero(unstable)[0][-1])
    lo, hi = float(speeds[k]), float(speeds[k + 1])
    # refine the bracket on batched grids (each round shrinks it 63-fold)
    for _ in range(6):
        grid = np.linspace(lo, hi, 64)
        pitch_g, tilt_g = _split_modes(model, _block_polys(model, grid, omega_b, omega_s))
        unst = _tilt_unstable(pitch_g, tilt_g, tol * scale)
        if not unst[0]:  # pragma: no cover - bracket lost to round-off
            break
        j = int(np.nonzero(unst)[0][-1])
        if j == len(grid) - 1:  # pragma: no cover
            break
        lo, hi = float(grid[j]), float(grid[j + 1])
        if hi - lo < 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class RootLocus:
    """Nonzero eigenvalues as functions of the speed (Figs. 3–5).

    Attributes
    ----------
    speeds : ndarray (K,)
    pitch : ndarray (K, 2)
        lambda_{1,2}.
    tilt : ndarray (K, 2)
        lambda_{3,4}.
    omega_b, omega_s : float
    critical_speed : float
    """

    speeds: np.ndarray
    pitch: np.ndarray
    tilt: np.ndarray
    omega_b: float
    omega_s: float
    critical_speed: float

    def table(self) -> np.ndarray:
        """Columns: v, Re/Im of lambda_1..4 (pitch then tilt)."""
        cols = [self.speeds]
        for arr in (self.pitch, self.tilt):
            for j in range(2):
                cols += [arr[:, j].real, arr[:, j].imag]
        return np.column_stack(cols)

    def to_csv(self, path: Any) -> Any:
        """Write :meth:`table` with a header."""
        header = "v,re_l1,im_l1,re_l2,im_l2,re_l3,im_l3,re_l4,im_l4"
        if not isinstance(path, (str, os.PathLike)):  # a file object of the caller's
            np.savetxt(path, self.table(), delimiter=",", header=header, comments="")
            return path
        with atomic_open(path) as fh:
            np.savetxt(fh, self.table(), delimiter=",", header=header, comments="")
        return path


def root_locus(
    model: Model,
    omega_b: float = 0.0,
    omega_s: float = 0.0,
    *,
    v_min: float = 0.0,
    v_max: float = 10.0,
    n: int = 201,
) -> RootLocus:
    """Pitch and tilt eigenvalues for ``n`` speeds in ``[v_min, v_max]`` (Figs. 3–5).

    Parameters
    ----------
    model : Model
        The unicycle model (pitch and tilt blocks of eqs. 62/66).
    omega_b, omega_s : float, optional
        Steady rates of the balance and steering flywheels (rad/s).
    v_min, v_max : float, optional
        Range of the forward speed (m/s); ``v_max > v_min``.
    n : int, optional
        Number of speeds, at least 2.
    """
    omega_b, omega_s = _finite("omega_b", omega_b), _finite("omega_s", omega_s)
    v_min, v_max = _finite("v_min", v_min), _finite("v_max", v_max)
    if not (v_max > v_min) or n < 2:
        raise InvalidInputError(f"need v_max > v_min and n >= 2 (got {v_min}, {v_max}, {n}).")
    speeds = np.linspace(v_min, v_max, int(n))
    pitch, tilt = _split_modes(model, _block_polys(model, speeds, omega_b, omega_s))
    try:
        vcr = critical_speed(model, omega_b, omega_s)
    except InvalidInputError:
        vcr = float("nan")
    return RootLocus(speeds, pitch, tilt, omega_b, omega_s, vcr)


def unicycle_linear_metrics(
    model: Model, speeds: Any, controllers: Any = None, omega_b: float = 0.0, omega_s: float = 0.0, **_: float
) -> dict[str, np.ndarray]:
    """Pitch and tilt columns (eqs. 62-66) and the closed loop's spectrum (eq. 71) over ``speeds``.

    The pitch/tilt split and the neutral-stability tolerance are those of
    :func:`appell.analysis.critical_speed`; ``tilt_max_re`` is the largest real part
    once the pitch root (the most unstable) is set aside, so that ``tilt_stable`` is
    exactly ``tilt_max_re <= tolerance`` and no labelling of the modes enters the
    map; ``closed_max_re`` is the largest real part
    of the six roots of p(lambda) for each given controller. These are the unicycle's
    columns of :func:`appell.analysis.linear_metrics`.

    Parameters
    ----------
    model : Unicycle
    speeds : array_like, shape (K,)
        Forward speeds (m/s).
    controllers : sequence, optional
        One controller or ``None`` per speed.
    omega_b, omega_s : float
        Flywheel rates of the operating point (rad/s).
    """
    v = np.atleast_1d(np.asarray(speeds, dtype=float))
    pitch, tilt = pitch_tilt_pairs(model, v, omega_b, omega_s)
    scale = np.maximum(1.0, np.max(np.abs(pitch), axis=1))
    roots = np.concatenate([pitch, tilt], axis=1).real
    out = {
        "pitch_max_re": np.max(pitch.real, axis=1),
        # the largest real part after the pitch root's (the second largest of the four):
        # the quantity tilt_stable thresholds, so the map's colour and its classification
        # agree even where the spinning flywheels mix the modes and a split of the roots
        # into a pitch and a tilt pair would call a stable conjugate pair "tilt"
        "tilt_max_re": np.sort(roots, axis=1)[:, -2],
        "tilt_freq_hz": np.max(np.abs(tilt.imag), axis=1) / (2 * math.pi),
        # the tilt is stable when only the pitch root is unstable (as critical_speed counts)
        "tilt_stable": ~tilt_unstable(pitch, tilt, NEUTRAL_TOLERANCE * scale[:, None]),
        "open_max_re": np.maximum(np.max(pitch.real, axis=1), np.max(tilt.real, axis=1)),
        "n_unstable": np.sum(roots > NEUTRAL_TOLERANCE * scale[:, None], axis=1).astype(float),
        "closed_max_re": np.full(len(v), np.nan),
    }
    for k, ctrl in enumerate(controllers if controllers is not None else [None] * len(v)):
        if ctrl is not None:
            A_bar = closed_loop_matrix(model, ctrl, float(v[k]), omega_b, omega_s)
            out["closed_max_re"][k] = float(np.max(closed_loop_eigenvalues(A_bar, model).real))
    return out
