"""One path-following run: controller, start state, simulation and metrics.

:func:`follow` builds the :class:`~appell.control.pathfollow.PathFollower` for a route (or
a path and speed profile), starts the model in the steady motion at the path's start
(:func:`~appell.control.pathfollow.start_state`), runs the compiled solver and returns the
solution with :func:`~appell.maneuver.metrics.path_metrics` of the saved trajectory.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from appell.maneuver.metrics import path_metrics
from appell.maneuver.routes import Route
from appell.maneuver.routes import route as shipped_route

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.motion.paths import Path, SpeedProfile
    from appell.simulate.solution import Solution

__all__ = ["follow", "follower_for"]


def follower_for(
    model: Model,
    path: Path,
    speed: SpeedProfile,
    *,
    torque_limit: Any = None,
    flywheel_rate_limit: Any = None,
    **options: Any,
) -> Any:
    """The bound :class:`~appell.control.pathfollow.PathFollower` of ``model`` for a reference.

    Parameters
    ----------
    model : Model
        The model to drive.
    path : Path
        The reference path.
    speed : SpeedProfile
        The speed profile along it.
    torque_limit : float, sequence or mapping, optional
        Torque saturation per motor (N m); see :func:`~appell.control.limits.limits_arrays`.
    flywheel_rate_limit : float or mapping, optional
        Top flywheel speeds relative to the body (rad/s).
    **options
        Other options of :class:`~appell.control.pathfollow.PathFollower` (weights, window,
        spacing, projection, ...).
    """
    from appell.control.pathfollow import PathFollower

    return PathFollower(
        path, speed, torque_limit=torque_limit, flywheel_rate_limit=flywheel_rate_limit, **options
    ).bind(model)


def follow(
    model: Model,
    reference: str | Route | tuple[Path, SpeedProfile],
    *,
    torque_limit: Any = None,
    flywheel_rate_limit: Any = None,
    t_final: float | None = None,
    dt: float = 1e-3,
    method: str = "rk4",
    lateral: float = 0.0,
    controller: Any = None,
    **options: Any,
) -> tuple[Solution, dict[str, Any]]:
    """Follow a route (name or :class:`Route`) or ``(path, speed)`` and measure the run.

    Parameters
    ----------
    model : Model
    reference : str, Route or (Path, SpeedProfile)
    torque_limit, flywheel_rate_limit : optional
        Actuator limits (see :func:`appell.control.pathfollow.limits_arrays`).
    t_final : float, optional
        Duration (s); default the speed profile's duration plus 2 s, rounded up to ``dt``.
    dt : float
        Solver step (s).
    method : str
        Compiled solver.
    lateral : float
        Initial lateral offset of the contact point (m, to the left).
    controller : PathFollower, optional
        A bound controller to reuse (skips the design).
    **options
        Further :class:`~appell.control.pathfollow.PathFollower` options.

    Returns
    -------
    solution : Solution
    metrics : dict
        :func:`~appell.maneuver.metrics.path_metrics` of the saved trajectory.
    """
    from appell.control.pathfollow import start_state
    from appell.simulate import simulate

    rt: Route | None = None
    if isinstance(reference, str):
        rt = shipped_route(reference)
    elif isinstance(reference, Route):
        rt = reference
    if rt is not None:
        path, speed = rt.path, rt.speed
    else:
        path, speed = reference  # type: ignore[misc,assignment,str-unpack]
    ctrl = controller or follower_for(
        model, path, speed, torque_limit=torque_limit, flywheel_rate_limit=flywheel_rate_limit, **options
    )
    T = float(t_final) if t_final is not None else math.ceil((speed.duration + 2.0) / dt) * dt
    T = round(T / dt) * dt
    x0 = start_state(model, path, speed.v_start, lateral=lateral)
    sol = simulate(model, x0, T, dt, controller=ctrl, method=method)
    metrics = path_metrics(model, sol, path, speed, route=rt, torque_limits=ctrl.torque_limits)
    sol.meta["path_metrics"] = metrics
    return sol, metrics
