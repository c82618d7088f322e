"""Figure styles of the bicycle benchmark: Fig. 3 (eigenvalues against speed) and runs.

Meijaard, Papadopoulos, Ruina & Schwab (2007), section 6 and Fig. 3, plus the figure of
an uncontrolled nonlinear run (lean and steer angles against time) used by
``appell simulate`` and the report. Built on :mod:`appell.viz.figures`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from appell.viz.figures import pyplot

__all__ = ["eigenvalue_figure", "run_figure", "stability_range_figure"]


def eigenvalue_figure(
    speeds: np.ndarray,
    eigenvalues: np.ndarray,
    weave: float | None = None,
    capsize: float | None = None,
    title: str | None = None,
) -> Any:
    """Fig. 3 of Meijaard 2007: lean/steer eigenvalues against the forward speed.

    Real parts solid dots, imaginary parts (magnitude) grey, the self-stable range
    ``(weave, capsize)`` shaded, as in the benchmark's Fig. 3 (v from 0 to 10 m/s,
    lambda from -10 to 10 1/s).

    Parameters
    ----------
    speeds : ndarray, shape (K,)
        Forward speeds (m/s).
    eigenvalues : ndarray, shape (K, 4)
        The lean/steer eigenvalues at each speed (1/s).
    weave, capsize : float, optional
        The weave and capsize speeds (m/s) bounding the self-stable range.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.8), constrained_layout=True)
    ev = np.asarray(eigenvalues)
    ax.plot(speeds, ev.real, "k.", markersize=2)
    im = np.abs(ev.imag)
    ax.plot(speeds, np.where(im > 1e-9, im, np.nan), ".", color="0.55", markersize=2)
    ax.plot([], [], "k.", label=r"Re($\lambda$)")
    ax.plot([], [], ".", color="0.55", label=r"|Im($\lambda$)|")
    if weave is not None and capsize is not None and np.isfinite(capsize):
        ax.axvspan(weave, capsize, color="tab:green", alpha=0.15, label=f"self-stable {weave:.4f}–{capsize:.4f} m/s")
        for v, name in ((weave, r"$v_w$"), (capsize, r"$v_c$")):
            ax.axvline(v, color="tab:green", lw=0.8)
            ax.annotate(name, (v, 9.0), xytext=(3, 0), textcoords="offset points", fontsize="small")
    ax.axhline(0.0, color="0.7", linewidth=0.8)
    ax.set_ylim(-10, 10)
    ax.set_xlim(float(np.min(speeds)), float(np.max(speeds)))
    ax.set_xlabel(r"forward speed $v$ [m/s]")
    ax.set_ylabel(r"eigenvalue $\lambda$ [1/s]")
    ax.set_title(title or "Whipple bicycle: lean/steer eigenvalues (Meijaard et al. 2007, Fig. 3)")
    ax.legend(loc="lower left", fontsize="small")
    return fig


def _speed(sol: Any) -> np.ndarray:
    """The forward speed ``v = -rR theta_R'`` of a run (derived column, or from the run's model)."""
    try:
        return np.asarray(sol["speed"], dtype=float)
    except KeyError:  # a loaded run keeps only states and inputs
        from appell.viz.animation import model_for

        model: Any = model_for(sol)
        return np.asarray(model.forward_speed(sol.x), dtype=float)


def run_figure(solutions: Sequence[Any], labels: Sequence[str] | None = None) -> Any:
    """Lean ``phi`` and steer ``delta`` (degrees) and the forward speed of uncontrolled runs.

    Parameters
    ----------
    solutions : sequence of Solution
        Runs of the Whipple bicycle.
    labels : sequence of str, optional
        Legend entries.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    labels = list(labels or [f"run {i + 1}" for i in range(len(solutions))])
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.6), sharex=True, constrained_layout=True)
    for sol, lab in zip(solutions, labels):
        axes[0].plot(sol.t, np.degrees(np.asarray(sol["phi"], dtype=float)), lw=1.1, label=lab)
        axes[1].plot(sol.t, np.degrees(np.asarray(sol["delta"], dtype=float)), lw=1.1, label=lab)
        axes[2].plot(sol.t, _speed(sol), lw=1.1, label=lab)
    axes[0].set_ylabel(r"lean $\phi$ [deg]")
    axes[1].set_ylabel(r"steer $\delta$ [deg]")
    axes[2].set_ylabel(r"speed $v$ [m/s]")
    axes[2].set_xlabel(r"time $t$ [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="small")
    axes[0].set_title("Whipple bicycle, uncontrolled (Meijaard et al. 2007)")
    return fig


def stability_range_figure(table: Any, x: str = "mB", y: str = "c") -> Any:
    """Maps of the weave speed, the capsize speed and the width of the self-stable range.

    The self-stable range of Meijaard 2007, section 6 (4.29238 to 6.02426 m/s for Table 1),
    over a grid of two parameters.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per parameter set with the columns ``x``, ``y``, ``weave_speed`` and
        ``capsize_speed`` (m/s; NaN where there is no stable range, inf where no capsize).
    x, y : str
        The parameter columns on the horizontal and vertical axes.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    piv = {
        k: table.pivot_table(index=y, columns=x, values=k, aggfunc="first") for k in ("weave_speed", "capsize_speed")
    }
    width = piv["capsize_speed"] - piv["weave_speed"]
    panels = (
        ("weave_speed", piv["weave_speed"], "weave speed $v_w$ [m/s]"),
        ("capsize_speed", piv["capsize_speed"], "capsize speed $v_c$ [m/s]"),
        ("width", width, "width $v_c - v_w$ [m/s]"),
    )
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 4.0), constrained_layout=True)
    for ax, (_, grid, label) in zip(axes, panels):
        z = np.asarray(grid.to_numpy(dtype=float))
        z = np.where(np.isfinite(z), z, np.nan)
        mesh = ax.pcolormesh(grid.columns.to_numpy(float), grid.index.to_numpy(float), z, shading="nearest")
        fig.colorbar(mesh, ax=ax, label=label)
        ax.set_xlabel({"mB": r"rear body mass $m_B$ [kg]", "c": r"trail $c$ [m]"}.get(x, x))
        ax.set_ylabel({"mB": r"rear body mass $m_B$ [kg]", "c": r"trail $c$ [m]"}.get(y, y))
        if (x, y) == ("mB", "c"):  # the benchmark bicycle (Table 1)
            ax.plot([85.0], [0.08], "w*", ms=10, mec="k")
        ax.set_title(label.split(" [")[0])
    fig.suptitle("Self-stable speed range of the Whipple bicycle (Meijaard et al. 2007, section 6)")
    return fig
