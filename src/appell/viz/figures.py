"""Generic Matplotlib helpers: a headless pyplot and saving a figure as PNG and SVG.

The figure styles of a paper live in its package, e.g. the root loci (Figs. 3–5) and
runs (Figs. 6–7) of the seed paper in :mod:`appell.papers.cao2024.figures`; their old
names here (``root_locus_figure``, ``simulation_figure``, ``flywheel_figure``) still
resolve, to those functions.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_open
from appell.registry import load_plugins

__all__ = ["STYLE", "new_figure", "pyplot", "register_run_figures", "run_figure", "run_figures", "save_figure"]

#: The one figure style of appell (the report's and the CLI's figures alike): font sizes,
#: math text (``$...$`` with the DejaVu fonts, no LaTeX install needed), line widths, a
#: light grid, deterministic SVG ids. Applied by :func:`pyplot` (hence by :func:`new_figure`).
STYLE: dict[str, Any] = {
    "font.family": ["DejaVu Sans"],
    "mathtext.fontset": "dejavusans",
    "font.size": 10.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 10.0,
    "xtick.labelsize": 9.0,
    "ytick.labelsize": 9.0,
    "legend.fontsize": 8.5,
    "figure.titlesize": 11.5,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.3,
    "legend.framealpha": 0.9,
    "svg.fonttype": "path",
    "svg.hashsalt": "appell",
    "savefig.bbox": None,
}

#: Names that moved to a paper package, and where they live now.
_MOVED = {
    "root_locus_figure": "appell.papers.cao2024.figures",
    "simulation_figure": "appell.papers.cao2024.figures",
    "flywheel_figure": "appell.papers.cao2024.figures",
}


def pyplot() -> Any:
    """``matplotlib.pyplot`` on the non-interactive Agg backend (unless one is already chosen).

    Returns
    -------
    module
        ``matplotlib.pyplot``, imported on first use.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    matplotlib.rcParams.update(STYLE)  # type: ignore[arg-type]  # rc keys are checked by matplotlib
    return plt


def new_figure(nrows: int = 1, ncols: int = 1, **kwargs: Any) -> tuple[Any, Any]:
    """A figure and its axes (``pyplot().subplots``) in appell's :data:`STYLE`.

    Every figure of the report and of the CLI is made here, so fonts and sizes agree.

    Parameters
    ----------
    nrows, ncols : int, optional
        Grid of axes.
    **kwargs
        Other arguments of ``matplotlib.pyplot.subplots`` (``figsize`` in inches, ...).
    """
    return pyplot().subplots(nrows, ncols, **kwargs)


_RUN_FIGURES: dict[str, Any] = {}


def register_run_figures(model_name: str, function: Any) -> None:
    """Register the figures of a run for one model (a paper's figure styles).

    ``function(solutions, labels) -> {file suffix: figure}``; :func:`run_figures` uses it
    instead of the generic :func:`run_figure` for runs of ``model_name``.

    Parameters
    ----------
    model_name : str
        Registered name of the model whose runs get these figures.
    function : callable
        ``function(solutions, labels) -> {file suffix: figure}``.
    """
    _RUN_FIGURES[model_name] = function


def run_figure(solutions: Sequence[Any], labels: Sequence[str] | None = None) -> Any:
    """Time histories of the model's reported states and inputs, one panel per unit.

    Generic over models: the panels come from the run's model declaration (its
    ``reported_states()`` and inputs; angles in degrees).

    Parameters
    ----------
    solutions : sequence of Solution
        Runs of one model, drawn on shared axes.
    labels : sequence of str, optional
        Legend entry of each run (default ``run 1``, ``run 2``, ...).
    """
    from appell.viz.animation import model_for

    model = model_for(solutions[0])
    cls = type(model)
    labels = list(labels or [f"run {i + 1}" for i in range(len(solutions))])
    groups: dict[str, list[str]] = {}
    for name in (*cls.reported_states(), *cls.input_names):
        groups.setdefault(cls.unit(name) or "-", []).append(name)
    fig, axes = new_figure(len(groups) or 1, 1, figsize=(7.0, 2.4 * max(1, len(groups))), squeeze=False)
    for ax, (unit, names) in zip(axes[:, 0], groups.items()):
        for sol, lab in zip(solutions, labels):
            for name in names:
                y = np.asarray(sol[name], dtype=float)
                ax.plot(sol.t, np.degrees(y) if unit == "rad" else y, lw=1.1, label=f"{name} ({lab})")
        shown = "deg" if unit == "rad" else unit
        ax.set_ylabel(f"[{shown}]")
        ax.legend(fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(f"{cls.__name__}: run")
    fig.tight_layout()
    return fig


def run_figures(solutions: Sequence[Any], labels: Sequence[str] | None = None) -> dict[str, Any]:
    """The figures of a run: a paper's styles where registered for its model, else :func:`run_figure`.

    Parameters
    ----------
    solutions : sequence of Solution
        Runs of one model, drawn on shared axes.
    labels : sequence of str, optional
        Legend entry of each run (default ``run 1``, ``run 2``, ...).
    """
    from appell.viz.animation import model_for

    name = type(model_for(solutions[0])).name
    load_plugins(name)
    fn = _RUN_FIGURES.get(name)
    if fn is not None:
        return dict(fn(solutions, labels))
    return {"run": run_figure(solutions, labels)}


def save_figure(fig: Any, path: str | Path, *, svg: bool = False, dpi: int = 110) -> list[Path]:
    """Save as PNG (and SVG when asked), close the figure, return the paths.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure (closed afterwards).
    path : str or Path
        File stem; the suffix is replaced by ``.png`` and ``.svg``.
    svg : bool
        Also write an SVG.
    dpi : int
        Resolution of the PNG.

    Returns
    -------
    list of Path
        The PNG, then the SVG when written.
    """
    plt = pyplot()
    path = Path(path)
    out = [path.with_suffix(".png")]
    # each file complete or absent (a temporary file renamed into place), links replaced
    with atomic_open(out[0], "wb") as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    if svg:
        out.append(path.with_suffix(".svg"))
        with atomic_open(out[1], "wb") as fh:
            fig.savefig(fh, format="svg")
    plt.close(fig)
    return out


def __getattr__(name: str) -> Any:
    # backward-compatible names of figure styles that moved to a paper package
    if name in _MOVED:
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
