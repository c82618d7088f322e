"""The seed paper: Cao, Bui, Takács, Orosz (2024), *Autonomous Unicycle: Modeling, Dynamics, and Control*.

Everything specific to it, built only on appell's public API:

* ``scenarios/table3-set{1,2,3}.toml`` — the closed-loop runs of Table 3 (section 4.3),
  found by name by :func:`appell.scenario.load_scenario` (``appell simulate table3-set2``);
* ``sweeps/*.toml`` — the basin, robustness and stability-map sweeps, found by
  :func:`appell.sweep.load_sweep`;
* :mod:`~appell.papers.cao2024.studies` — the studies built on them (``appell study``);
* :mod:`~appell.papers.cao2024.figures` — the figure styles of Figs. 3–7;
* :mod:`~appell.papers.cao2024.report` — the report's sections mirroring the paper
  (``appell report``).

Importing this package is cheap; the modules above are imported when used.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["CITATION", "MODELS", "STUDIES", "report_part"]

#: Registry names of the models this paper reports on.
MODELS: tuple[str, ...] = ("unicycle",)

#: The publication.
CITATION = "Cao, Bui, Takács, Orosz (2024): Autonomous Unicycle: Modeling, Dynamics, and Control."


def report_part(*, model: str = "unicycle", animations: bool = True) -> Any:
    """This paper's part of the report (:func:`appell.papers.cao2024.report.report_part`).

    Parameters
    ----------
    model : str, optional
        Registered name of the model reported on.
    animations : bool, optional
        Embed the 3D animations of the runs (``False``: a lighter page).
    """
    module = importlib.import_module("appell.papers.cao2024.report")
    return module.report_part(model=model, animations=animations)


def __getattr__(name: str) -> Any:
    # STUDIES imports the sweep machinery (Dask) only when asked for
    if name == "STUDIES":
        return importlib.import_module("appell.papers.cao2024.studies").STUDIES
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
