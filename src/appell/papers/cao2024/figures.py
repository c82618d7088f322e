"""Figure styles of the seed paper: root loci (Figs. 3–5) and closed-loop runs (Figs. 6–7).

Cao, Bui, Takács, Orosz (2024), sections 4.1 and 4.3. Built on the generic helpers of
:mod:`appell.viz.figures` (:func:`~appell.viz.figures.pyplot`,
:func:`~appell.viz.figures.save_figure`, re-exported here).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from appell.viz.figures import pyplot, save_figure

__all__ = ["flywheel_figure", "root_locus_figure", "save_figure", "simulation_figure"]


def root_locus_figure(locus: Any, title: str | None = None) -> Any:
    """Figs. 3–5: the open-loop eigenvalues of the linearization (eqs. 62–66) against v*.

    Panels: (a) the four nonzero eigenvalues in the complex plane as v* varies, (b) their
    real and (c) imaginary parts against v*, with the critical speed (eq. 64) marked.

    Parameters
    ----------
    locus : appell.analysis.RootLocus
        From :func:`appell.analysis.root_locus` (``pitch``, ``tilt``, ``speeds``,
        ``critical_speed``, ``omega_b``, ``omega_s``).
    title : str, optional
        Figure title (default: the flywheel rates).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.0), constrained_layout=True)
    ax_c, ax_re, ax_im = axes
    colors = {"pitch": "tab:blue", "tilt": "tab:red"}
    for label, arr in (("pitch", locus.pitch), ("tilt", locus.tilt)):
        for j in range(2):
            ax_c.plot(
                arr[:, j].real,
                arr[:, j].imag,
                ".",
                ms=2.5,
                color=colors[label],
                label=f"{label} $\\lambda_{{{1 + 2 * (label == 'tilt') + j}}}$" if j == 0 else None,
            )
            ax_re.plot(locus.speeds, arr[:, j].real, color=colors[label], lw=1.5)
            ax_im.plot(locus.speeds, arr[:, j].imag, color=colors[label], lw=1.5)
    ax_c.axhline(0, color="0.6", lw=0.6)
    ax_c.axvline(0, color="0.6", lw=0.6)
    ax_c.set_xlabel("Re $\\lambda$ [1/s]")
    ax_c.set_ylabel("Im $\\lambda$ [1/s]")
    ax_c.set_title(f"(a) root locus, $v^*$: {locus.speeds[0]:.3g} → {locus.speeds[-1]:.3g} m/s")
    ax_c.legend(loc="best", fontsize=8)
    vcr = locus.critical_speed
    for ax, name in ((ax_re, "(b) Re $\\lambda$"), (ax_im, "(c) Im $\\lambda$")):
        ax.axhline(0, color="0.6", lw=0.6)
        if np.isfinite(vcr) and vcr > 0:
            ax.axvline(vcr, color="k", ls="--", lw=1)
            ax.annotate(
                f"$v^*_{{cr}}$ = {vcr:.3g} m/s",
                (vcr, 0),
                xytext=(6, 8),
                textcoords="offset points",
                fontsize=8,
            )
        ax.set_xlabel("$v^*$ [m/s]")
        ax.set_title(name)
    fig.suptitle(
        title or (f"Open-loop eigenvalues, $\\omega_b^*$ = {locus.omega_b:g}, $\\omega_s^*$ = {locus.omega_s:g} rad/s")
    )
    return fig


def simulation_figure(solutions: Sequence[Any], labels: Sequence[str] | None = None) -> Any:
    """Fig. 6 (section 4.3): tilt, pitch, yaw, the three torques, the path of G and the speed R phi'.

    Parameters
    ----------
    solutions : sequence of appell.simulate.Solution
        Runs of the unicycle (columns ``theta``, ``gamma``, ``psi``, ``M_w``, ``M_b``,
        ``M_s``, ``x_G``, ``y_G``, ``speed``).
    labels : sequence of str, optional
        Legend entries (default ``run 1``, ``run 2``, ...).

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, axes = plt.subplots(4, 2, figsize=(11, 11), constrained_layout=True)
    labels = list(labels or [f"run {i + 1}" for i in range(len(solutions))])
    panels = [
        ("theta", "(a) tilt $\\theta$ [deg]", True),
        ("M_b", "(b) balancing torque $M_b$ [N m]", False),
        ("gamma", "(c) pitch $\\gamma$ [deg]", True),
        ("M_w", "(d) driving torque $M_w$ [N m]", False),
        ("psi", "(e) yaw $\\psi$ [deg]", True),
        ("M_s", "(f) steering torque $M_s$ [N m]", False),
    ]
    flat = axes.ravel()
    for k, (col, title, deg) in enumerate(panels):
        ax = flat[k]
        for sol, lab in zip(solutions, labels):
            y = sol[col]
            ax.plot(sol.t, np.degrees(y) if deg else y, lw=1.2, label=lab)
        ax.set_title(title)
        ax.set_xlabel("t [s]")
    flat[0].legend(fontsize=8)
    ax = flat[6]
    for sol, lab in zip(solutions, labels):
        ax.plot(sol["x_G"], sol["y_G"], lw=1.2, label=lab)
    ax.set_title("(g) trajectory of G")
    ax.set_xlabel("$x_G$ [m]")
    ax.set_ylabel("$y_G$ [m]")
    ax = flat[7]
    for sol, lab in zip(solutions, labels):
        ax.plot(sol.t, sol["speed"], lw=1.2, label=lab)
    ax.set_title("(h) speed $R\\dot\\phi$ [m/s]")
    ax.set_xlabel("t [s]")
    for sol in solutions:
        if sol.status != "finished":
            flat[0].annotate(sol.message, (0.02, 0.02), xycoords="axes fraction", fontsize=7, color="r")
    return fig


def flywheel_figure(solutions: Sequence[Any], labels: Sequence[str] | None = None) -> Any:
    """Fig. 7 (section 4.3): rotational speeds alpha' and beta' of the flywheels.

    Parameters
    ----------
    solutions : sequence of appell.simulate.Solution
        Runs of the unicycle (columns ``alpha_dot``, ``beta_dot``).
    labels : sequence of str, optional
        Legend entries.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), constrained_layout=True)
    labels = list(labels or [f"run {i + 1}" for i in range(len(solutions))])
    for col, ax, title in (
        ("alpha_dot", axes[0], "(a) balancing flywheel $\\dot\\alpha$ [rad/s]"),
        ("beta_dot", axes[1], "(b) steering flywheel $\\dot\\beta$ [rad/s]"),
    ):
        for sol, lab in zip(solutions, labels):
            ax.plot(sol.t, sol[col], lw=1.2, label=lab)
        ax.set_title(title)
        ax.set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    return fig
