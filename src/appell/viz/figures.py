"""Generic Matplotlib helpers: a headless pyplot and saving a figure as PNG and SVG.

The figure styles of a paper live in its package, e.g. the root loci (Figs. 3–5) and
runs (Figs. 6–7) of the seed paper in :mod:`appell.papers.cao2024.figures`; their old
names here (``root_locus_figure``, ``simulation_figure``, ``flywheel_figure``) still
resolve, to those functions.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

__all__ = ["pyplot", "save_figure"]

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

    return plt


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
    fig.savefig(out[0], dpi=dpi)
    if svg:
        out.append(path.with_suffix(".svg"))
        fig.savefig(out[1])
    plt.close(fig)
    return out


def __getattr__(name: str) -> Any:
    # backward-compatible names of figure styles that moved to a paper package
    if name in _MOVED:
        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
