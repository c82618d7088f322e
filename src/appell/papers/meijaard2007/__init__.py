"""The bicycle benchmark: Meijaard, Papadopoulos, Ruina, Schwab (2007), Proc. R. Soc. A 463:1955–1982.

*Linearized dynamics equations for the balance and steer of a bicycle: a benchmark and
review.* Everything specific to it, built only on appell's public API, for the Whipple
bicycle (:class:`appell.models.bicycle.WhippleBicycle`, registry name ``whipple``):

* :mod:`~appell.papers.meijaard2007.plugins` — ``appell analyze --model whipple`` (the
  lean/steer eigenvalues of eq. 5.3 named weave, capsize, castering; the weave and capsize
  speeds of section 6) and ``appell locus --model whipple`` (Fig. 3);
* ``scenarios/whipple-{self-stable,weave,capsize}.toml`` — uncontrolled nonlinear runs at
  5, 3 and 8 m/s (``appell simulate whipple-self-stable``);
* ``sweeps/self-stable-range.toml`` and :mod:`~appell.papers.meijaard2007.studies` — the
  self-stable speed range over the rear body mass and the trail (``appell study
  self-stable-range``);
* :mod:`~appell.papers.meijaard2007.figures` — Fig. 3, the run figure and the range maps;
* :mod:`~appell.papers.meijaard2007.report` — the report's bicycle part
  (``appell report --model whipple``).

Importing this package is cheap; the modules above are imported when used.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["CITATION", "MODELS", "STUDIES", "report_part"]

#: Registry names of the models this paper reports on.
MODELS: tuple[str, ...] = ("whipple",)

#: The publication.
CITATION = (
    "Meijaard, Papadopoulos, Ruina, Schwab (2007): Linearized dynamics equations for the balance and steer "
    "of a bicycle: a benchmark and review, Proc. R. Soc. A 463, 1955-1982."
)


def report_part(*, model: str = "whipple", animations: bool = True) -> Any:
    """This paper's part of the report (:func:`appell.papers.meijaard2007.report.report_part`).

    Parameters
    ----------
    model : str, optional
        Registered name of the model reported on.
    animations : bool, optional
        Embed the 3D animations of the runs (``False``: a lighter page).
    """
    module = importlib.import_module("appell.papers.meijaard2007.report")
    return module.report_part(model=model, animations=animations)


def __getattr__(name: str) -> Any:
    # STUDIES imports the sweep machinery (Dask) only when asked for
    if name == "STUDIES":
        return importlib.import_module("appell.papers.meijaard2007.studies").STUDIES
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
