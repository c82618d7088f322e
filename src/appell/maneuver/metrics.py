"""Metrics of a path-following run, computed from the saved trajectory alone.

Nothing here reads the controller's own bookkeeping: the contact point is recomputed
from the saved states (eq. 8, :func:`~appell.motion.trim.contact_point`), the Frenet
errors by :func:`~appell.motion.paths.frenet` (searched near the reference arc length
``s_ref(t)`` of the speed profile, which disambiguates self-crossing paths), the gates by
:func:`~appell.maneuver.routes.gates_passed` on the contact trace, and the saturation
from the saved inputs against the limits.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.motion.paths import Path, SpeedProfile, frenet
from appell.motion.trim import contact_point, turn_spec
from appell.simulate.settle import SATURATION_RTOL

if TYPE_CHECKING:  # pragma: no cover
    from appell.maneuver.routes import Route
    from appell.models.base import Model
    from appell.simulate.solution import Solution

__all__ = [
    "actuator_metrics",
    "closure_error",
    "flywheel_rates",
    "lateral_acceleration",
    "mass_centre_acceleration",
    "path_metrics",
    "saturation_fractions",
]


def saturation_fractions(u: np.ndarray, limits: Any, rtol: float = SATURATION_RTOL) -> np.ndarray:
    """Fraction of the saved samples at which each input sits at its limit.

    Parameters
    ----------
    u : ndarray, shape (K, m)
        Saved inputs (N m).
    limits : array_like, shape (m,)
        Torque limits (N m), ``inf`` where none.
    rtol : float
        Relative tolerance of "at the limit".
    """
    U = np.abs(np.asarray(u, dtype=float))
    L = np.asarray(limits, dtype=float)
    if not len(U):
        return np.zeros(len(L))
    limited = np.isfinite(L)
    threshold = np.where(limited, L * (1.0 - rtol), np.inf)
    return ((U >= threshold) & limited).mean(axis=0)


def flywheel_rates(
    model: Model, x: np.ndarray, u: np.ndarray | None = None, f: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Flywheel speed of every motor the model declares one for, at each sample (rad/s).

    The rate, relative to the body, of the coordinate ``model.motor_coordinates[input]``,
    read from the kinematic equations ``q' = W(q) sigma`` (eq. 19) of the model's
    right-hand side.

    Parameters
    ----------
    model : Model
    x : ndarray, shape (K, n)
        Saved states.
    u : ndarray, shape (K, m), optional
        Saved inputs (zeros by default: the kinematic rows do not depend on them).
    f : ndarray, shape (K, n), optional
        ``model.rhs(x, u)`` when the caller has it already.

    Returns
    -------
    dict of str to ndarray, shape (K,)
        By input name (e.g. ``M_b``, ``M_s`` for the unicycle); empty for a model without
        ``motor_coordinates``.
    """
    from appell.control.limits import motor_coordinates

    coords = motor_coordinates(model)
    names = tuple(model.state_names)
    X = np.asarray(x, dtype=float)
    if not coords:
        return {}
    if f is not None:
        return {inp: np.asarray(f[:, names.index(c)], dtype=float) for inp, c in coords.items() if c in names}
    # the motor-rate rows of the limits' kernel (eq. 19), evaluated on all samples at once:
    # a fraction of the cost of the full right-hand side (no mass-matrix solve)
    rate = _motor_rate_function(model)
    XT = X.T
    with np.errstate(all="ignore"):  # a run that ended non-finite may hold huge states
        return {
            inp: np.broadcast_to(np.asarray(rate(0.0, XT, model.p, i), dtype=float), (len(X),)).copy()
            for i, inp in enumerate(model.input_names)
            if inp in coords and coords[inp] in names
        }


_RATE_FUNCTIONS: dict[tuple[Any, ...], Any] = {}


def _motor_rate_function(model: Model) -> Any:
    """``_motor_rate(t, x, p, k)`` of :func:`appell.control.limits.motor_rates_source` as NumPy code.

    The kernel source run as Python on ``x`` of shape ``(n, K)`` (one column per sample)
    with NumPy's functions; cached per model class and motor coordinates.
    """
    from appell.control.limits import PyJit, motor_coordinates, motor_rates_source
    from appell.mechanics._runtime import namespace_source

    key = (type(model), type(model).cache_key(), tuple(sorted(motor_coordinates(model).items())))
    fn = _RATE_FUNCTIONS.get(key)
    if fn is None:
        ns: dict[str, Any] = {"np": np, "math": math, "njit": PyJit(), "_JIT": {}}
        src = namespace_source(False) + motor_rates_source(model)
        exec(compile(src, "<appell motor rates>", "exec"), ns)
        fn = _RATE_FUNCTIONS[key] = ns["_motor_rate"]
    return fn


def actuator_metrics(
    model: Model, x: np.ndarray, u: np.ndarray, torque_limits: Any = None, f: np.ndarray | None = None
) -> dict[str, dict[str, float]]:
    """Actuator use of one run (issue #13): time at the torque limit and peak flywheel speeds.

    The one implementation behind the run summary of a scenario (``meta["actuators"]``),
    :func:`path_metrics`, the rows of a sweep (``saturated_fraction_<input>``,
    ``peak_<coordinate>_dot``) and the lane-change study.

    Parameters
    ----------
    model : Model
    x, u : ndarray, shapes (K, n) and (K, m)
        Saved states and inputs (the inputs ``k(t, x)`` at the saved states).
    torque_limits : array_like, shape (m,), optional
        Per-input limits (N m), ``inf`` where none (default: none).
    f : ndarray, shape (K, n), optional
        ``model.rhs(x, u)`` if already computed.

    Returns
    -------
    dict
        ``saturation_fraction``: per input name, the fraction of the saved samples with
        ``|u| >= limit`` (:func:`saturation_fractions`; 0 without a limit);
        ``peak_flywheel_rate``: per motor with a flywheel, max |rate| over the saved samples
        (rad/s; NaN without samples).
    """
    U = np.asarray(u, dtype=float)
    limits = np.full(model.n_inputs, np.inf) if torque_limits is None else np.asarray(torque_limits, dtype=float)
    sat = saturation_fractions(U, limits)
    rates = flywheel_rates(model, x, U, f)
    return {
        "saturation_fraction": {n: float(sat[i]) for i, n in enumerate(model.input_names)},
        "peak_flywheel_rate": {k: float(np.max(np.abs(r))) if len(r) else math.nan for k, r in rates.items()},
    }


def mass_centre_acceleration(model: Model, x: np.ndarray, u: np.ndarray, f: np.ndarray | None = None) -> np.ndarray:
    """Horizontal acceleration (K, 2) in ``F0`` of the whole vehicle's mass centre at each sample (m/s^2).

    The exact time derivative along the motion of :meth:`Model.mass_centre_velocity`,
    ``(v(x + h f) - v(x - h f)) / (2 h)`` with ``h = 1e-6`` s, so it does not depend on how
    often the run was sampled. By Newton's second law for the whole system it is the
    horizontal ground (contact) force over the total mass. A model that does not declare its
    mass centre gets the acceleration of its :class:`~appell.motion.trim.TurnSpec` reference
    point instead (the velocity of its ``position`` coordinates).

    Parameters
    ----------
    model : Model
        The run's model.
    x, u : ndarray, shapes (K, n) and (K, m)
        Saved states and inputs.
    f : ndarray, shape (K, n), optional
        ``model.rhs(x, u)`` if already computed.
    """
    X = np.asarray(x, dtype=float)
    U = np.asarray(u, dtype=float)
    F = model.rhs(X, U) if f is None else np.asarray(f, dtype=float)
    h = 1e-6
    with np.errstate(all="ignore"):  # a run that ended non-finite may hold huge states
        ahead, behind = X + h * F, X - h * F
        v_ahead = _horizontal_velocity(model, ahead, model.rhs(ahead, U))
        v_behind = _horizontal_velocity(model, behind, model.rhs(behind, U))
        return (v_ahead - v_behind) / (2 * h)


def _horizontal_velocity(model: Model, x: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The mass centre's horizontal velocity, or the reference point's where no mass centre is declared."""
    v = model.mass_centre_velocity(x, f)
    if v is not None:
        return np.asarray(v, dtype=float)
    spec = turn_spec(model)
    names = tuple(model.state_names)
    return f[:, [names.index(spec.position[0]), names.index(spec.position[1])]]


def lateral_acceleration(model: Model, x: np.ndarray, u: np.ndarray, f: np.ndarray | None = None) -> np.ndarray:
    """Lateral acceleration of the whole vehicle's mass centre at each sample (m/s^2, positive to the left).

    The component of the mass centre's horizontal acceleration
    (:func:`mass_centre_acceleration`) normal to its horizontal velocity,
    ``a_lat = (v_x a_y - v_y a_x) / |v|``: the lateral ground force over the total mass, what
    the tyre must give (for the unicycle the mass centre lies between the wheel centre G and
    the body point B, eqs. 30 and 65). On a steady turn it is ``v^2 / rho`` of the mass
    centre's circle. Speed times yaw rate, ``v psi'``, equals it only in steady motion: in a
    transient the wheel's heading swings faster than the mass centre's path turns; and the
    wheel centre's own acceleration is larger than the mass centre's when the body sways.

    Parameters
    ----------
    model : Model
        The run's model (without a declared mass centre: its reference point, see
        :func:`mass_centre_acceleration`).
    x, u : ndarray, shapes (K, n) and (K, m)
        Saved states and inputs.
    f : ndarray, shape (K, n), optional
        ``model.rhs(x, u)`` if already computed.

    Returns
    -------
    ndarray, shape (K,)
        0 where the mass centre is at rest (speed below 1e-9 m/s).
    """
    X = np.asarray(x, dtype=float)
    U = np.asarray(u, dtype=float)
    F = model.rhs(X, U) if f is None else np.asarray(f, dtype=float)
    acc = mass_centre_acceleration(model, X, U, F)
    with np.errstate(all="ignore"):
        vel = _horizontal_velocity(model, X, F)
        vx, vy = vel[:, 0], vel[:, 1]
        speed = np.hypot(vx, vy)
        return np.where(speed > 1e-9, (vx * acc[:, 1] - vy * acc[:, 0]) / np.maximum(speed, 1e-9), 0.0)


def closure_error(model: Model, solution: Solution, path: Path, speed: SpeedProfile) -> float:
    """How far the contact trace comes back to the start of a closed path (m).

    The smallest distance between the path's start point and the contact point over the
    samples after 75 % of the speed profile's duration (the run's return to its start).

    Parameters
    ----------
    model : Model
        The model of the run (its contact point, eq. 8).
    solution : Solution
        The run.
    path : Path
        The closed reference path.
    speed : SpeedProfile
        The speed profile along it (its duration in s).
    """
    xp, yp = contact_point(model, solution.x)
    x0, y0 = (float(np.asarray(a).reshape(-1)[0]) for a in path.position(np.array([0.0])))
    late = np.asarray(solution.t) >= 0.75 * speed.duration
    if not np.any(late):
        return math.inf
    return float(np.min(np.hypot(xp[late] - x0, yp[late] - y0)))


def path_metrics(
    model: Model,
    solution: Solution,
    path: Path,
    speed: SpeedProfile,
    *,
    route: Route | None = None,
    torque_limits: Any = None,
    window: float = 2.0,
) -> dict[str, Any]:
    """Cross-track, heading and speed errors, torques, flywheel speeds, lateral accelerations, gates.

    Parameters
    ----------
    model : Model
    solution : Solution
        A saved run (all samples).
    path, speed : Path, SpeedProfile
        The reference.
    route : Route, optional
        With gates: ``gates_passed`` and ``all_gates_passed`` are added.
    torque_limits : array_like, shape (m,), optional
        Per-input limits (N m) for the saturation fractions.
    window : float
        Half-width of the Frenet search around ``s_ref(t)`` (m).

    Returns
    -------
    dict
        ``status``, ``max_cross_track``/``rms_cross_track`` (m), ``max_heading_error``/
        ``rms_heading_error`` (rad), ``max_speed_error``/``rms_speed_error`` (m/s, G's speed
        against ``v_ref(t)``), ``peak_torque`` and ``saturation_fraction`` (per input
        name), ``peak_flywheel_rate`` (per motor with a flywheel, rad/s),
        ``max_lateral_accel`` (m/s^2: the largest lateral acceleration of the mass centre,
        :func:`lateral_acceleration`), ``max_path_lateral_accel`` (m/s^2: the largest
        ``v_ref^2 |kappa|`` the reference asks for, speed profile times path curvature at
        ``s_ref(t)``), ``closure_error`` (m, closed paths) and the gates.
    """
    spec = turn_spec(model)
    X = np.asarray(solution.x, dtype=float)
    U = np.asarray(solution.u, dtype=float)
    t = np.asarray(solution.t, dtype=float)
    names = tuple(model.state_names)
    xp, yp = contact_point(model, X)
    s_ref = np.asarray(speed.s_at(t), dtype=float)
    _s, e_y, e_psi = frenet(path, xp, yp, X[:, names.index(spec.heading)], s_guess=s_ref, window=window)
    f = model.rhs(X, U)
    vx, vy = f[:, names.index(spec.position[0])], f[:, names.index(spec.position[1])]
    v = np.hypot(vx, vy)
    v_ref = np.asarray(speed.speed(s_ref), dtype=float)
    v_ref[t > speed.duration] = speed.v_end
    kappa_ref = np.asarray(path.curvature(s_ref), dtype=float)
    kappa_ref[t > speed.duration] = 0.0  # the run-out after the profile is straight
    out: dict[str, Any] = {
        "status": solution.status,
        "max_cross_track": float(np.max(np.abs(e_y))),
        "rms_cross_track": float(np.sqrt(np.mean(e_y**2))),
        "max_heading_error": float(np.max(np.abs(e_psi))),
        "rms_heading_error": float(np.sqrt(np.mean(e_psi**2))),
        "max_speed_error": float(np.max(np.abs(v - v_ref))),
        "rms_speed_error": float(np.sqrt(np.mean((v - v_ref) ** 2))),
        "peak_torque": {n: float(np.max(np.abs(U[:, i]))) for i, n in enumerate(model.input_names)},
        "max_lateral_accel": float(np.max(np.abs(lateral_acceleration(model, X, U, f)))),
        "max_path_lateral_accel": float(np.max(v_ref**2 * np.abs(kappa_ref))),
    }
    out.update(actuator_metrics(model, X, U, torque_limits, f))
    if path.is_closed:
        out["closure_error"] = closure_error(model, solution, path, speed)
    if route is not None and route.gates:
        from appell.maneuver.routes import gates_passed

        passed = gates_passed(route, xp, yp)
        out["gates_passed"] = passed
        out["all_gates_passed"] = bool(all(passed))
    return out
