"""Controllers as plain C for the board, and the C run back in the loop (software in the loop).

* :func:`export_c` — a model's compiled controller (PD, state feedback and LQR, ``Saturated``,
  ``Actuated`` motors, the path follower, symbolic laws) as ``appell_controller.h`` and
  ``appell_controller.c``: C99, no dynamic allocation, no global mutable state, only
  ``math.h`` and ``stdint.h`` (:mod:`appell.export.c`); ``appell export c SCENARIO --out DIR``
  from the command line.
* :func:`load_c` — those files built with the system C compiler into a shared library (cached
  by the sources' hash) and wrapped as a :class:`CController` that
  :func:`~appell.simulate.simulate` runs in the loop, one call per step (:mod:`appell.export.build`).
* A sampled loop with an EKF exports too: its ``y`` is then the sensors' readings;
  :func:`simulated_readings` gives load_c the readings of the same seed for software in the loop,
  and :func:`python_twin` the compiled law with the C's rounding, stepped by the same loop.

See docs/export.md.
"""

from __future__ import annotations

from appell.export._ekf import SimulatedReadings, simulated_readings
from appell.export.build import CController, compile_library, load_c
from appell.export.c import HEADER, SOURCE, ExportedC, export_c
from appell.export.twin import PythonTwin, ieee_source, python_twin

__all__ = [
    "HEADER",
    "SOURCE",
    "CController",
    "ExportedC",
    "PythonTwin",
    "SimulatedReadings",
    "compile_library",
    "export_c",
    "ieee_source",
    "load_c",
    "python_twin",
    "simulated_readings",
]
