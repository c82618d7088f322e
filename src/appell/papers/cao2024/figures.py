"""Figure styles of the seed paper: root loci (Figs. 3–5) and closed-loop runs (Figs. 6–7).

Cao, Bui, Takács, Orosz (2024), sections 4.1 and 4.3. Built on the generic helpers of
:mod:`appell.viz.figures` (:func:`~appell.viz.figures.pyplot`,
:func:`~appell.viz.figures.save_figure`, re-exported here).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from appell.viz.figures import new_figure, save_figure

__all__ = ["flywheel_figure", "locus_title", "root_locus_figure", "save_figure", "simulation_figure"]


def locus_title(omega_b: float, omega_s: float, figure_number: int | None = None) -> str:
    r"""Title of a root-locus figure in math text, e.g. ``Fig. 4: $\\omega_b^* = \\omega_s^* = 30$ rad/s``.

    Parameters
    ----------
    omega_b, omega_s : float
        Steady rates of the balance and steering flywheels (rad/s).
    figure_number : int, optional
        The paper's figure number, put in front (``Fig. 4: ...``).
    """
    if omega_b == omega_s:
        rates = f"$\\omega_b^* = \\omega_s^* = {omega_b:g}$ rad/s"
    else:
        rates = f"$\\omega_b^* = {omega_b:g}$ rad/s, $\\omega_s^* = {omega_s:g}$ rad/s"
    head = f"Fig. {figure_number}: open-loop eigenvalues" if figure_number else "Open-loop eigenvalues"
    return f"{head} against $v^*$, {rates}"


def _speed_arrows(ax: Any, z: np.ndarray, color: str) -> None:
    """Arrows along one branch ``z(v*)`` pointing towards increasing v* (at 25 %, 60 % of its length)."""
    pts = np.column_stack([z.real, z.imag])
    step = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(step)])
    if not np.isfinite(s[-1]) or s[-1] <= 1e-9 * (1 + np.abs(pts).max()):
        return
    for frac in (0.25, 0.6):
        k = int(np.searchsorted(s, frac * s[-1]))
        k = min(max(k, 0), len(pts) - 2)
        j = k + 1
        while j < len(pts) - 1 and s[j] - s[k] < 0.04 * s[-1]:
            j += 1
        ax.annotate(
            "",
            xy=tuple(pts[j]),
            xytext=tuple(pts[k]),
            arrowprops={"arrowstyle": "-|>", "color": color, "lw": 1.2, "mutation_scale": 12},
        )


def root_locus_figure(locus: Any, title: str | None = None, *, figure_number: int | None = None) -> Any:
    """Figs. 3–5: the open-loop eigenvalues of the linearization (eqs. 62–66) against v*.

    Panels: (a) the four nonzero eigenvalues in the complex plane as v* varies, with
    arrows pointing towards increasing v*, (b) their real and (c) imaginary parts against
    v*, the critical speed (eq. 64) marked by a dashed line named in the legend (placed
    where it hides no curve). The report and ``appell locus`` draw it with this function.

    Parameters
    ----------
    locus : appell.analysis.RootLocus
        From :func:`appell.analysis.root_locus` (``pitch``, ``tilt``, ``speeds``,
        ``critical_speed``, ``omega_b``, ``omega_s``).
    title : str, optional
        Figure title (default: :func:`locus_title` of the flywheel rates, math text).
    figure_number : int, optional
        The paper's figure number (3, 4 or 5) for the default title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = new_figure(1, 3, figsize=(13, 4.2), constrained_layout=True)
    ax_c, ax_re, ax_im = axes
    colors = {"pitch": "tab:blue", "tilt": "tab:red"}
    names = {"pitch": "pitch $\\lambda_{1,2}$", "tilt": "tilt/yaw $\\lambda_{3,4}$"}
    for label, arr in (("pitch", locus.pitch), ("tilt", locus.tilt)):
        for j in range(2):
            ax_c.plot(
                arr[:, j].real,
                arr[:, j].imag,
                "-",
                lw=1.6,
                color=colors[label],
                label=names[label] if j == 0 else None,
            )
            _speed_arrows(ax_c, arr[:, j], colors[label])
            ax_re.plot(locus.speeds, arr[:, j].real, color=colors[label], lw=1.5)
            ax_im.plot(locus.speeds, arr[:, j].imag, color=colors[label], lw=1.5)
    ax_c.axhline(0, color="0.6", lw=0.6)
    ax_c.axvline(0, color="0.6", lw=0.6)
    ax_c.set_xlabel("Re $\\lambda$ [1/s]")
    ax_c.set_ylabel("Im $\\lambda$ [1/s]")
    ax_c.set_title(f"(a) root locus, $v^*$ = {locus.speeds[0]:.3g} → {locus.speeds[-1]:.3g} m/s")
    vcr = locus.critical_speed
    for ax, name, ylabel in (
        (ax_re, "(b) real parts against $v^*$", "Re $\\lambda$ [1/s]"),
        (ax_im, "(c) imaginary parts against $v^*$", "Im $\\lambda$ [1/s]"),
    ):
        ax.axhline(0, color="0.6", lw=0.6)
        if np.isfinite(vcr) and vcr > 0:
            ax.axvline(vcr, color="k", ls="--", lw=1, label=f"$v^*_{{cr}}$ = {vcr:.3g} m/s")
        ax.set_xlabel("$v^*$ [m/s]")
        ax.set_ylabel(ylabel)
        ax.set_title(name)
    # one legend below the panels: it can hide no curve (arrows in (a): v* increasing)
    handles, labels = ax_c.get_legend_handles_labels()
    extra, extra_labels = ax_re.get_legend_handles_labels()
    from matplotlib.lines import Line2D

    arrow = Line2D([], [], color="0.3", marker=">", ls="-", lw=1.0)
    fig.legend(
        [*handles, *extra, arrow],
        [*labels, *extra_labels, "arrows in (a): direction of increasing $v^*$"],
        loc="outside lower center",
        ncol=4,
        frameon=False,
    )
    fig.suptitle(title or locus_title(locus.omega_b, locus.omega_s, figure_number))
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
    fig, axes = new_figure(4, 2, figsize=(11, 11), constrained_layout=True)
    labels = list(labels or [f"run {i + 1}" for i in range(len(solutions))])
    panels = [
        ("theta", "(a) tilt", "$\\theta$ [deg]", True),
        ("M_b", "(b) balancing torque", "$M_b$ [N m]", False),
        ("gamma", "(c) pitch", "$\\gamma$ [deg]", True),
        ("M_w", "(d) driving torque", "$M_w$ [N m]", False),
        ("psi", "(e) yaw", "$\\psi$ [deg]", True),
        ("M_s", "(f) steering torque", "$M_s$ [N m]", False),
    ]
    flat = axes.ravel()
    for k, (col, title, ylabel, deg) in enumerate(panels):
        ax = flat[k]
        for sol, lab in zip(solutions, labels):
            y = sol[col]
            ax.plot(sol.t, np.degrees(y) if deg else y, lw=1.2, label=lab)
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("$t$ [s]")
    flat[0].legend(fontsize=8)
    ax = flat[6]
    for sol, lab in zip(solutions, labels):
        ax.plot(sol["x_G"], sol["y_G"], lw=1.2, label=lab)
    ax.set_title("(g) trajectory of $G$")
    ax.set_xlabel("$x_G$ [m]")
    ax.set_ylabel("$y_G$ [m]")
    ax = flat[7]
    for sol, lab in zip(solutions, labels):
        ax.plot(sol.t, sol["speed"], lw=1.2, label=lab)
    ax.set_title("(h) speed of $G$")
    ax.set_ylabel("$R\\dot\\phi$ [m/s]")
    ax.set_xlabel("$t$ [s]")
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
    fig, axes = new_figure(1, 2, figsize=(11, 3.8), constrained_layout=True)
    labels = list(labels or [f"run {i + 1}" for i in range(len(solutions))])
    for col, ax, title, ylabel in (
        ("alpha_dot", axes[0], "(a) balancing flywheel", "$\\dot\\alpha$ [rad/s]"),
        ("beta_dot", axes[1], "(b) steering flywheel", "$\\dot\\beta$ [rad/s]"),
    ):
        for sol, lab in zip(solutions, labels):
            ax.plot(sol.t, sol[col], lw=1.2, label=lab)
        ax.set_title(title)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("$t$ [s]")
    axes[0].legend(fontsize=8)
    return fig
