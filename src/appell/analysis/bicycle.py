"""Linear analysis of the Whipple bicycle: eigenvalues against speed, modes, self-stability.

Meijaard, Papadopoulos, Ruina & Schwab (2007), section 6 and Fig. 3: the lean and steer
equations ``M q'' + v C1 q' + (g K0 + v^2 K2) q = 0`` (eq. 5.3) have, above a small speed,
a complex pair (*weave*), a real eigenvalue close to zero (*capsize*) and a large negative
real one (*castering*). The bicycle is self-stable between the weave speed (the weave pair
crosses into the left half plane) and the capsize speed (the capsize eigenvalue becomes
positive): 4.29238 and 6.02426 m/s for the benchmark (section 6). Everything here is computed
from the engine's linearization of the nonlinear model (``model.linearize(speed)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover - types only (no import cycle at run time)
    from appell.models.base import Model

__all__ = [
    "LEAN_STEER",
    "BicycleEigenAnalysis",
    "bicycle_eigen_analysis",
    "bicycle_eigenvalues",
    "bicycle_linear_metrics",
    "plot_bicycle_eigenvalues",
    "self_stable_speeds",
]

#: The lean/steer states of the benchmark's linear equations (eq. 5.3).
LEAN_STEER = ("phi", "delta", "phi_dot", "delta_dot")


@dataclass(frozen=True)
class BicycleEigenAnalysis:
    """Eigenvalues of the lean/steer dynamics at one speed with their mode names.

    Attributes
    ----------
    speed : float
        Forward speed (m/s).
    eigenvalues : ndarray, shape (4,)
        Sorted by decreasing real part (ties: positive imaginary part first).
    modes : tuple of str
        ``"weave"`` (complex pair), ``"capsize"`` (the real eigenvalue nearest to zero above the
        weave bifurcation), ``"castering"`` (the most negative real one), or ``"real"`` for the
        further real eigenvalues below the weave bifurcation (where all four are real).
    stable : bool
        All real parts negative.
    """

    speed: float
    eigenvalues: np.ndarray
    modes: tuple[str, ...]
    stable: bool

    def of(self, mode: str) -> np.ndarray:
        """The eigenvalues labelled ``mode``."""
        return self.eigenvalues[[i for i, m in enumerate(self.modes) if m == mode]]


def _lean_steer(model: Model, A: np.ndarray) -> np.ndarray:
    idx = [model.state_index(n) for n in LEAN_STEER]
    return A[np.ix_(idx, idx)]


def bicycle_eigenvalues(model: Model, speeds: Any) -> np.ndarray:
    """Lean/steer eigenvalues at each speed, shape ``(len(speeds), 4)`` (decreasing real part).

    Parameters
    ----------
    model : Model
        A bicycle model with lean and steer states (e.g. the Whipple bicycle).
    speeds : array_like
        Forward speeds, a finite 1-d sequence (m/s).
    """
    vs = np.atleast_1d(np.asarray(speeds, dtype=float))
    if vs.ndim != 1 or not np.all(np.isfinite(vs)):
        raise InvalidInputError(f"speeds={speeds!r} must be a finite 1-d sequence of speeds (m/s).")
    out = np.empty((len(vs), 4), dtype=complex)
    for k, v in enumerate(vs):
        ev = np.linalg.eigvals(_lean_steer(model, model.linearize(float(v))[0]))
        out[k] = ev[np.lexsort((-ev.imag, -ev.real))]
    return out


def _label(ev: np.ndarray) -> tuple[str, ...]:
    tol = 1e-9 * max(1.0, float(np.max(np.abs(ev))))
    labels = ["real"] * len(ev)
    cplx = [i for i, e in enumerate(ev) if abs(e.imag) > tol]
    for i in cplx:
        labels[i] = "weave"
    real = [i for i, e in enumerate(ev) if abs(e.imag) <= tol]
    if real:
        labels[min(real, key=lambda i: ev[i].real)] = "castering"
        rest = [i for i in real if labels[i] == "real"]
        if cplx and rest:
            labels[min(rest, key=lambda i: abs(ev[i].real))] = "capsize"
        elif rest:  # below the weave bifurcation: the largest real eigenvalue capsizes
            labels[max(rest, key=lambda i: ev[i].real)] = "capsize"
    return tuple(labels)


def bicycle_eigen_analysis(model: Model, speed: float) -> BicycleEigenAnalysis:
    """Eigenvalues and mode names of the upright straight run at ``speed`` (Meijaard 2007, Fig. 3).

    Parameters
    ----------
    model : WhippleBicycle
    speed : float
        Forward speed (m/s).
    """
    ev = bicycle_eigenvalues(model, [speed])[0]
    return BicycleEigenAnalysis(float(speed), ev, _label(ev), bool(np.all(ev.real < 0)))


def _max_real(model: Model, v: float) -> float:
    return float(np.max(bicycle_eigenvalues(model, [v])[0].real))


def self_stable_speeds(
    model: Model, v_max: float = 10.0, step: float = 0.05, xtol: float = 1e-12
) -> tuple[float, float]:
    """``(weave speed, capsize speed)``: the speed range of self-stability (Meijaard 2007, section 6).

    The largest real part of the lean/steer eigenvalues is scanned over ``[step, v_max]``; the
    first change of sign from unstable to stable is the weave speed, the next change back is the
    capsize speed; both are refined by Brent's method to ``xtol``.

    Parameters
    ----------
    model : Model
        A bicycle model with lean and steer states (e.g. the Whipple bicycle).
    v_max : float, optional
        Highest speed of the scan (m/s), positive.
    step : float, optional
        Speed step of the scan (m/s), positive.
    xtol : float, optional
        Absolute tolerance of Brent's refinement of each speed (m/s).

    Raises
    ------
    InvalidInputError
        When the scan finds no stable speed range.
    """
    from scipy.optimize import brentq

    if not (v_max > 0 and step > 0):
        raise InvalidInputError(f"v_max={v_max} and step={step} must be positive (m/s).")
    grid = np.arange(step, v_max + 0.5 * step, step)
    h = np.max(bicycle_eigenvalues(model, grid).real, axis=1)
    down = [k for k in range(len(grid) - 1) if h[k] > 0 >= h[k + 1]]
    if not down:
        raise InvalidInputError(
            f"no self-stable speed range in (0, {v_max}] m/s for {model!r}; raise v_max or check the parameters."
        )
    k = down[0]
    weave = brentq(lambda v: _max_real(model, v), grid[k], grid[k + 1], xtol=xtol)
    up = [j for j in range(k + 1, len(grid) - 1) if h[j] <= 0 < h[j + 1]]
    if not up:
        return float(weave), float("inf")
    j = up[0]
    capsize = brentq(lambda v: _max_real(model, v), grid[j], grid[j + 1], xtol=xtol)
    return float(weave), float(capsize)


def plot_bicycle_eigenvalues(model: Model, speeds: Any = None, ax: Any = None) -> Any:
    """Eigenvalues against speed (Meijaard 2007, Fig. 3): real parts solid, imaginary dashed.

    Parameters
    ----------
    model : WhippleBicycle
    speeds : array_like, optional
        Default ``linspace(0, 10, 201)`` m/s.
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    vs = np.linspace(0.0, 10.0, 201) if speeds is None else np.asarray(speeds, dtype=float)
    ev = bicycle_eigenvalues(model, vs)
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 4.8))
    else:
        fig = ax.figure
    ax.plot(vs, ev.real, "k.", markersize=2)
    im = np.abs(ev.imag)
    ax.plot(vs, np.where(im > 1e-9, im, np.nan), ".", color="0.5", markersize=2)
    ax.plot([], [], "k.", label="Re(λ)")
    ax.plot([], [], ".", color="0.5", label="|Im(λ)|")
    try:
        vw, vc = self_stable_speeds(model, v_max=float(vs.max()))
        ax.axvspan(vw, vc, color="tab:green", alpha=0.15, label=f"self-stable {vw:.3f}–{vc:.3f} m/s")
    except InvalidInputError:
        pass
    ax.axhline(0.0, color="0.7", linewidth=0.8)
    ax.set_ylim(-10, 10)
    ax.set_xlim(vs.min(), vs.max())
    ax.set_xlabel("forward speed v (m/s)")
    ax.set_ylabel("eigenvalue λ (1/s)")
    ax.set_title("Whipple bicycle: lean/steer eigenvalues (cf. Meijaard 2007, Fig. 3)")
    ax.legend(loc="lower left", fontsize="small")
    return fig


def bicycle_linear_metrics(
    model: Model, speeds: Any, controllers: Any = None, **operating_point: float
) -> dict[str, np.ndarray]:
    """Linear-sweep columns over ``speeds``: the lean/steer modes and the self-stable range.

    ``weave_speed`` and ``capsize_speed`` (m/s) bound the self-stable range of this
    parameter set (Meijaard 2007, section 6; NaN when no speed up to 10 m/s is
    self-stable, inf when the capsize mode stays stable); they do not depend on the row's
    speed. Per speed: ``weave_max_re`` (real part of the weave pair, NaN where all four
    eigenvalues are real), ``capsize_re`` (the capsize eigenvalue), ``lean_steer_stable``,
    and the generic ``open_max_re``, ``n_unstable`` of the four lean/steer eigenvalues of
    eq. 5.3 (the structural zeros of the yaw, wheel, contact and speed coordinates left
    out). The bicycle declares no feedback law: ``closed_max_re`` is NaN. These are the Whipple
    bicycle's columns of :func:`appell.analysis.linear_metrics`.

    Parameters
    ----------
    model : WhippleBicycle
    speeds : array_like, shape (K,)
        Forward speeds (m/s).
    controllers : sequence, optional
        Ignored (the bicycle is analysed uncontrolled).
    **operating_point : float
        No further keywords are declared; an unknown one is an error.
    """
    model.operating_point_values(**operating_point)
    v = np.atleast_1d(np.asarray(speeds, dtype=float))
    try:
        weave, capsize = self_stable_speeds(model, v_max=10.0, step=0.1)
    except InvalidInputError:
        weave, capsize = math.nan, math.nan
    out = {k: np.full(len(v), np.nan) for k in (*model.mode_metric_names, "open_max_re", "n_unstable")}
    out["closed_max_re"] = np.full(len(v), np.nan)
    out["weave_speed"][:] = weave
    out["capsize_speed"][:] = capsize
    for k, speed in enumerate(v):
        ea = bicycle_eigen_analysis(model, float(speed))
        ev = ea.eigenvalues
        scale = max(1.0, float(np.max(np.abs(ev))))
        if len(ea.of("weave")):
            out["weave_max_re"][k] = float(np.max(ea.of("weave").real))
        if len(ea.of("capsize")):
            out["capsize_re"][k] = float(ea.of("capsize")[0].real)
        out["lean_steer_stable"][k] = float(ea.stable)
        out["open_max_re"][k] = float(np.max(ev.real))
        out["n_unstable"][k] = float(np.sum(ev.real > 1e-9 * scale))
    return out
