"""The bicycle benchmark's linear analysis as printed by ``appell analyze`` and ``appell locus``.

For the Whipple bicycle (Meijaard et al. 2007, section 6 and Fig. 3): the four lean/steer
eigenvalues of eq. 5.3 at the given speed labelled weave, capsize and castering, the weave
and capsize speeds bounding the self-stable range (4.29238 and 6.02426 m/s for Table 1),
and the eigenvalues against speed of Fig. 3. Registered with
:func:`appell.analysis.summary.register_analysis`; the run figure (lean, steer and speed
against time) with :func:`appell.viz.figures.register_run_figures`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_open
from appell.analysis.bicycle import bicycle_eigen_analysis, bicycle_eigenvalues, self_stable_speeds
from appell.analysis.summary import LinearSummary, register_analysis
from appell.errors import InvalidInputError
from appell.models.base import Model
from appell.viz.figures import register_run_figures

__all__ = ["BicycleLocus", "linear_summary", "run_figures", "speed_locus", "stable_range"]

MODEL = "whipple"
#: Highest speed (m/s) scanned for the self-stable range (Fig. 3 spans 0 to 10 m/s).
V_MAX = 10.0


def stable_range(model: Model, v_max: float = 10.0) -> tuple[float, float]:
    """``(weave speed, capsize speed)`` in m/s, or ``(nan, nan)`` when no speed up to ``v_max`` is stable.

    The self-stable range of Meijaard 2007, section 6 (:func:`appell.analysis.self_stable_speeds`).

    Parameters
    ----------
    model : Model
        The Whipple bicycle.
    v_max : float, optional
        Highest speed scanned (m/s).
    """
    try:
        return self_stable_speeds(model, v_max=v_max)
    except InvalidInputError:
        return float("nan"), float("nan")


def linear_summary(model: Model, controller: Any = None, **op: float) -> LinearSummary:
    """The lean/steer eigenvalues at the speed with mode names, and the self-stable range.

    Meijaard 2007, eq. 5.3 (the linearized equations, here from the engine's exact
    linearization of the nonlinear model), section 6 (weave, capsize and castering modes,
    weave speed 4.29238 and capsize speed 6.02426 m/s for Table 1).

    Parameters
    ----------
    model : WhippleBicycle
    controller : None
        The bicycle declares no feedback law; a controller is an error.
    **op : float
        The operating-point keyword ``speed`` (m/s).

    Raises
    ------
    InvalidInputError
        For a controller (the uncontrolled bicycle is the benchmark).
    """
    if controller is not None:
        raise InvalidInputError("the Whipple bicycle declares no PD law: analyze it uncontrolled (drop --gains).")
    speed = model.operating_point_values(**op)["speed"]
    ea = bicycle_eigen_analysis(model, speed)
    weave, capsize = stable_range(model, v_max=V_MAX)
    quantities: list[tuple[str, float, str]] = []
    if np.isfinite(weave):
        quantities.append(("weave speed (weave pair stable above it, section 6)", weave, "m/s"))
    if np.isfinite(capsize):
        quantities.append(("capsize speed (capsize mode unstable above it, section 6)", capsize, "m/s"))
    if np.isfinite(weave) and np.isfinite(capsize):
        note = f"self-stable for v in ({weave:.4f}, {capsize:.4f}) m/s (benchmark: 4.29238 to 6.02426 m/s)"
    elif np.isfinite(weave):
        note = f"self-stable for v > {weave:.4f} m/s (no capsize speed up to {V_MAX:g} m/s)"
    else:
        note = f"no self-stable speed range up to {V_MAX:g} m/s for these parameters"
    return LinearSummary(
        title=f"Whipple bicycle: lean/steer eigenvalues at v = {speed:g} m/s (Meijaard et al. 2007, eq. 5.3)",
        eigenvalues=tuple((mode, complex(z)) for mode, z in zip(ea.modes, ea.eigenvalues)),
        quantities=tuple(quantities),
        notes=(note,),
    )


@dataclass
class BicycleLocus:
    """Fig. 3 of Meijaard 2007 for ``appell locus``: eigenvalues against speed.

    Attributes
    ----------
    speeds : ndarray, shape (K,)
        Forward speeds (m/s).
    eigenvalues : ndarray, shape (K, 4)
        Lean/steer eigenvalues at each speed, by decreasing real part (1/s).
    weave, capsize : float
        The weave and capsize speeds (m/s; NaN when there is no stable range).
    """

    speeds: np.ndarray
    eigenvalues: np.ndarray
    weave: float
    capsize: float

    @property
    def stem(self) -> str:
        """File name stem ``locus_whipple``."""
        return "locus_whipple"

    def headline(self) -> str:
        """The self-stable range."""
        if not np.isfinite(self.weave):
            return f"no self-stable speed range up to {V_MAX:g} m/s"
        if not np.isfinite(self.capsize):
            return f"self-stable for v > {self.weave:.4f} m/s (no capsize speed up to {V_MAX:g} m/s)"
        return f"self-stable for v in ({self.weave:.4f}, {self.capsize:.4f}) m/s"

    def to_csv(self, path: str | Path) -> Path:
        """Columns ``speed, re_1..re_4, im_1..im_4`` (eigenvalues by decreasing real part)."""
        path = Path(path)
        header = ["speed"] + [f"re_{k}" for k in range(1, 5)] + [f"im_{k}" for k in range(1, 5)]
        data = np.column_stack([self.speeds, self.eigenvalues.real, self.eigenvalues.imag])
        with atomic_open(path) as fh:
            np.savetxt(fh, data, delimiter=",", header=",".join(header), comments="")
        return path

    def figure(self) -> Any:
        """Fig. 3 style (:func:`appell.papers.meijaard2007.figures.eigenvalue_figure`)."""
        from appell.papers.meijaard2007.figures import eigenvalue_figure

        return eigenvalue_figure(self.speeds, self.eigenvalues, self.weave, self.capsize)


def speed_locus(model: Model, v_max: float, n: int, **op: float) -> BicycleLocus:
    """Fig. 3 of Meijaard 2007 over ``[0, v_max]`` with ``n`` speeds.

    Parameters
    ----------
    model : Model
        The Whipple bicycle.
    v_max : float
        Highest speed (m/s).
    n : int
        Number of speeds.
    **op : float
        Operating-point keywords (the bicycle declares only ``speed``; any other is refused).
    """
    model.operating_point_values(**op)  # no keyword but speed: an unknown one is an error
    speeds = np.linspace(0.0, v_max, n)
    weave, capsize = stable_range(model, v_max=V_MAX)
    return BicycleLocus(speeds, bicycle_eigenvalues(model, speeds), weave, capsize)


def run_figures(solutions: Any, labels: Any = None) -> dict[str, Any]:
    """Lean, steer and speed of a run of the bicycle: ``{"run": figure}``.

    Parameters
    ----------
    solutions : sequence of Solution
        Runs of the bicycle.
    labels : sequence of str, optional
        Legend entry of each run.
    """
    from appell.papers.meijaard2007.figures import run_figure

    return {"run": run_figure(solutions, labels)}


register_analysis(MODEL, summary=linear_summary, locus=speed_locus)
register_run_figures(MODEL, run_figures)
