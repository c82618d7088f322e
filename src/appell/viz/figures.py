"""Matplotlib figures reproducing the paper: root loci (Figs. 3–5) and runs (Figs. 6–7)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["flywheel_figure", "new_figure", "pyplot", "root_locus_figure", "save_figure", "simulation_figure"]


def pyplot() -> Any:
    """``matplotlib.pyplot`` with a non-interactive backend (imported on first use)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


_plt = pyplot


def new_figure(nrows: int = 1, ncols: int = 1, **kwargs: Any) -> tuple[Any, Any]:
    """A figure and its axes (``pyplot().subplots``) in the house style."""
    return pyplot().subplots(nrows, ncols, **kwargs)


def root_locus_figure(locus: Any, title: str | None = None) -> Any:
    """Figs. 3–5: (a) nonzero eigenvalues in the complex plane as v* varies,
    (b) real and (c) imaginary parts against v*, with the critical speed marked."""
    plt = _plt()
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
    """Fig. 6: tilt, pitch, yaw, the three torques, the path of G and the speed R phi'."""
    plt = _plt()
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
    """Fig. 7: rotational speeds alpha' and beta' of the flywheels."""
    plt = _plt()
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


def save_figure(fig: Any, path: str | Path, *, svg: bool = False, dpi: int = 110) -> list[Path]:
    """Save as PNG (and SVG when asked), close the figure, return the paths."""
    plt = _plt()
    path = Path(path)
    out = [path.with_suffix(".png")]
    fig.savefig(out[0], dpi=dpi)
    if svg:
        out.append(path.with_suffix(".svg"))
        fig.savefig(out[1])
    plt.close(fig)
    return out
