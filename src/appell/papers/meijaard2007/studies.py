"""The bicycle benchmark's study: the self-stable speed range over rider mass and trail.

Meijaard, Papadopoulos, Ruina & Schwab (2007), section 6: the benchmark bicycle (Table 1) is
self-stable between the weave speed 4.29238 m/s and the capsize speed 6.02426 m/s.
:func:`self_stable_range` runs a ``kind = "linear"`` sweep (:func:`appell.sweep.run_sweep`,
on a local Dask cluster unless a scheduler is given; resumable) over the rear body mass
``mB`` and the trail ``c``, whose rows carry each parameter set's weave and capsize speeds
(:func:`appell.analysis.bicycle.bicycle_linear_metrics`), and maps them
(:func:`appell.papers.meijaard2007.figures.stability_range_figure`). Built only on appell's
public API.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_open, atomic_write_text
from appell.errors import InvalidInputError
from appell.sweep import SweepSpec, load, load_sweep, run_sweep

__all__ = ["STUDIES", "StudyResult", "run_study", "self_stable_range", "self_stable_range_spec"]

try:  # the seed paper's result type, so ``appell study`` treats both papers alike
    from appell.papers.cao2024.studies import StudyResult
except ImportError:  # pragma: no cover
    from dataclasses import dataclass, field

    @dataclass
    class StudyResult:  # type: ignore[no-redef]
        """What a study produced (name, out, data, figures, summary)."""

        name: str
        out: Path
        data: dict[str, Any] = field(default_factory=dict)
        figures: list[Path] = field(default_factory=list)
        summary: dict[str, Any] = field(default_factory=dict)


#: Section 6 of Meijaard 2007: the benchmark's weave and capsize speeds (m/s).
PRINTED = {"weave_speed": 4.29238, "capsize_speed": 6.02426}


def self_stable_range_spec(*, fine: bool = False, n_mass: int = 7, n_trail: int = 7) -> SweepSpec:
    """The sweep: the shipped ``self-stable-range.toml`` (``fine``) or an ``n_mass`` x ``n_trail`` grid.

    The coarse grids keep the file's ranges (mB in [40, 130] kg, c in [0.02, 0.14] m); odd
    counts keep the benchmark point (85 kg, 0.08 m) on the grid.

    Parameters
    ----------
    fine : bool, optional
        Return the shipped file.
    n_mass, n_trail : int, optional
        Points of the coarse grid in the rear-frame mass and in the trail, 2 to 1000.
    """
    spec = load_sweep("self-stable-range")
    if fine:
        return spec
    for n, what in ((n_mass, "n_mass"), (n_trail, "n_trail")):
        if not (isinstance(n, int) and 2 <= n <= 1000):
            raise InvalidInputError(f"{what}={n!r}: give an integer grid size between 2 and 1000.")
    axes = dict(spec.axes)
    axes["model.mB"] = axes["model.mB"].model_copy(update={"num": n_mass})
    axes["model.c"] = axes["model.c"].model_copy(update={"num": n_trail})
    return spec.with_overrides(axes=axes)


def self_stable_range(
    out: str | Path,
    *,
    spec: SweepSpec | None = None,
    fine: bool = False,
    n_mass: int = 7,
    n_trail: int = 7,
    **options: Any,
) -> StudyResult:
    """Weave and capsize speeds over (mB, c), mapped (Meijaard 2007, section 6).

    Parameters
    ----------
    out : str or Path
        Output folder: ``sweep/`` (the dataset), ``self_stable_range.png/.svg``,
        ``self_stable_range.csv``, ``summary.json``.
    spec : SweepSpec, optional
        A ``kind = "linear"`` sweep of the ``whipple`` model over ``model.mB`` and
        ``model.c``; :func:`self_stable_range_spec` by default.
    fine : bool
        Use the shipped file's grid (91 x 121 parameter sets, sized for a cluster).
    n_mass, n_trail : int
        Grid of the default (coarse) map.
    **options
        Passed to :func:`~appell.sweep.run_sweep` (``scheduler``, ``n_workers``, ``progress``).

    Returns
    -------
    StudyResult
        ``summary`` holds the grid, the benchmark point's weave and capsize speeds beside the
        printed 4.29238 and 6.02426 m/s when (85 kg, 0.08 m) is on the grid, the number of
        parameter sets without a stable range and the extremes of both speeds.
    """
    from appell.papers.meijaard2007.figures import stability_range_figure
    from appell.viz.figures import save_figure

    out = Path(out)
    spec = spec or self_stable_range_spec(fine=fine, n_mass=n_mass, n_trail=n_trail)
    if set(spec.axes) != {"model.mB", "model.c"}:
        raise InvalidInputError(
            f"the self-stable-range study needs axes model.mB and model.c, got {', '.join(spec.axes)}; "
            "use self_stable_range_spec()."
        )
    run_sweep(spec, out / "sweep", **options)
    df = load(out / "sweep", require_complete=True)
    table = (
        df.rename(columns={"model.mB": "mB", "model.c": "c"})[["mB", "c", "weave_speed", "capsize_speed"]]
        .drop_duplicates(["mB", "c"])
        .sort_values(["c", "mB"])
        .reset_index(drop=True)
    )
    with atomic_open(out / "self_stable_range.csv", newline="") as fh:
        table.to_csv(fh, index=False)
    figures = save_figure(stability_range_figure(table), out / "self_stable_range", svg=True)
    finite = table[np.isfinite(table["weave_speed"])]
    bench = table[np.isclose(table["mB"], 85.0) & np.isclose(table["c"], 0.08)]
    summary: dict[str, Any] = {
        "study": "self-stable-range",
        "parameter_sets": len(table),
        "mB": [float(table["mB"].min()), float(table["mB"].max())],
        "c": [float(table["c"].min()), float(table["c"].max())],
        "without_stable_range": int(len(table) - len(finite)),
        "weave_speed": [float(finite["weave_speed"].min()), float(finite["weave_speed"].max())] if len(finite) else [],
        "capsize_speed": (
            [float(finite["capsize_speed"].min()), float(finite["capsize_speed"].max())] if len(finite) else []
        ),
        "printed": PRINTED,
    }
    if len(bench):
        summary["benchmark"] = {
            "weave_speed": float(bench["weave_speed"].iloc[0]),
            "capsize_speed": float(bench["capsize_speed"].iloc[0]),
        }
    summary["headline"] = describe(summary)
    atomic_write_text(
        out / "summary.json",
        json.dumps(summary, indent=2, default=lambda v: None if not math.isfinite(v) else float(v)) + "\n",
    )
    return StudyResult("self-stable-range", out, {"sweep": df, "table": table}, list(figures), summary)


def describe(summary: dict[str, Any]) -> str:
    """One line for ``appell study self-stable-range``."""
    text = f"{summary['parameter_sets']} parameter sets (mB, c); {summary['without_stable_range']} without stable range"
    if summary.get("weave_speed"):
        w, c = summary["weave_speed"], summary["capsize_speed"]
        text += f"; weave speed {w[0]:.3f}-{w[1]:.3f} m/s, capsize speed {c[0]:.3f}-{c[1]:.3f} m/s"
    if "benchmark" in summary:
        b = summary["benchmark"]
        text += f"; benchmark: {b['weave_speed']:.5f} and {b['capsize_speed']:.5f} m/s (printed 4.29238, 6.02426)"
    return text


#: The studies of this paper (``appell study NAME``).
STUDIES: dict[str, Callable[..., StudyResult]] = {"self-stable-range": self_stable_range}


def run_study(name: str, out: str | Path, **options: Any) -> StudyResult:
    """Run this paper's study by name (``self-stable-range``).

    Parameters
    ----------
    name : str
        The study (``self-stable-range``).
    out : str or Path
        Output folder.
    **options
        The study's keywords (:func:`self_stable_range`).

    Raises
    ------
    InvalidInputError
        For an unknown name.
    """
    try:
        fn = STUDIES[name]
    except KeyError:
        raise InvalidInputError(f"unknown study {name!r}; choose one of {', '.join(STUDIES)}") from None
    return fn(out, **options)
