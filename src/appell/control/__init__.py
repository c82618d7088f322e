"""Controllers ``u = k(x)`` (eq. 58) and their design.

* :class:`PD` — the paper's PD law on pitch, tilt and yaw (eqs. 67–68), gains (72) by default.
* :class:`StateFeedback` — full-state feedback ``u = -K (x - x*)``.
* :func:`place_pd` — structured pole placement for the PD gains.
* :func:`place_full_state`, :func:`lqr_full_state` — python-control ``place``/``lqr``
  on the controllable part of the linearization.
"""

from __future__ import annotations

from appell.control.design import (
    PolePlacementError,
    lqr_full_state,
    pd_from_poles,
    place_full_state,
    place_pd,
)
from appell.control.laws import PD, Controller, StateFeedback

__all__ = [
    "PD",
    "Controller",
    "PolePlacementError",
    "StateFeedback",
    "lqr_full_state",
    "pd_from_poles",
    "place_full_state",
    "place_pd",
]
