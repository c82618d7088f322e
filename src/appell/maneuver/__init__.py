"""Maneuvering along a path: steady turns, paths and shipped routes (issue #13).

* :mod:`appell.motion.trim` — steady turns as equilibria of the reduced system of the
  non-cyclic states (:func:`steady_turn`, :func:`trim_family`), their linearization
  and stability, the lean figure;
* :mod:`appell.motion.paths` — lines, arcs, clothoids, waypoint splines, Frenet
  errors, speed profiles and parsing of a ``[path]`` table;
* :mod:`appell.maneuver.routes` — route data (ISO 3888-1 lane change scaled to the
  unicycle, figure-eight, clothoid entry, a delivery route) and gate passing.

The paths and the steady turns live in :mod:`appell.motion`, below the controllers (the
path follower uses them); ``appell.maneuver.paths`` and ``appell.maneuver.trim`` still
import them. The lane-change study is :mod:`appell.sweep.lane_change`.
"""

from __future__ import annotations

import sys

from appell.maneuver.follow import follow, follower_for
from appell.maneuver.metrics import closure_error, lateral_acceleration, path_metrics, saturation_fractions
from appell.maneuver.routes import ROUTES, Gate, Route, gates_passed, route, route_decorations
from appell.motion import paths, trim
from appell.motion.paths import (
    Arc,
    Clothoid,
    Line,
    Path,
    PathError,
    SpeedProfile,
    Waypoints,
    frenet,
    path_from_dict,
    speed_profile_from_dict,
)
from appell.motion.trim import (
    Trim,
    TrimFamily,
    TurnSpec,
    contact_point,
    lean_figure,
    reduced_linearization,
    reduced_state_names,
    steady_turn,
    trim_family,
    turn_spec,
    turn_stability,
)

# the former import paths of the two modules (``from appell.maneuver.trim import steady_turn``)
sys.modules[f"{__name__}.paths"] = paths
sys.modules[f"{__name__}.trim"] = trim

__all__ = [
    "ROUTES",
    "Arc",
    "Clothoid",
    "Gate",
    "Line",
    "Path",
    "PathError",
    "Route",
    "SpeedProfile",
    "Trim",
    "TrimFamily",
    "TurnSpec",
    "Waypoints",
    "closure_error",
    "contact_point",
    "follow",
    "follower_for",
    "frenet",
    "gates_passed",
    "lateral_acceleration",
    "lean_figure",
    "path_from_dict",
    "path_metrics",
    "reduced_linearization",
    "reduced_state_names",
    "route",
    "route_decorations",
    "saturation_fractions",
    "speed_profile_from_dict",
    "steady_turn",
    "trim_family",
    "turn_spec",
    "turn_stability",
]
