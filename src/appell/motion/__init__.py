"""Paths and steady turns: the geometry and the trims of a motion, below the controllers.

* :mod:`appell.motion.paths` — lines, arcs, clothoids, waypoint splines, Frenet errors,
  speed profiles and parsing of a ``[path]`` table;
* :mod:`appell.motion.trim` — steady turns as equilibria of the reduced system of the
  non-cyclic states (:func:`~appell.motion.trim.steady_turn`,
  :func:`~appell.motion.trim.trim_family`), their linearization and stability.

They read a model's declarations only, so both the path follower
(:class:`appell.control.PathFollower`) and the maneuver layer above it
(:mod:`appell.maneuver`, which re-exports them, also under their former paths
``appell.maneuver.paths`` and ``appell.maneuver.trim``) use them.
"""

from __future__ import annotations

__all__: list[str] = []
