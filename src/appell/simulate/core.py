"""``simulate``: integrate a model's closed loop ``x' = f(x, k(x))`` (eq. 59)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from appell.errors import InvalidInputError, InvalidStateError
from appell.simulate.solution import FELL, FINISHED, NON_FINITE, Solution
from appell.simulate.solvers import DOP853, RK4, Solver, get_solver

__all__ = ["DEFAULT_FALL_ANGLE", "closed_loop_field", "simulate"]

#: Largest amount of saved data one run may hold (bytes).
MAX_SAVED_BYTES = 2e9

#: Default fall limit on |theta| and |gamma|: 80 degrees, before the singularity of eq. 18.
DEFAULT_FALL_ANGLE = math.radians(80.0)


def _positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}={value!r} is not a number.") from None
    if not math.isfinite(v) or v <= 0:
        raise InvalidInputError(f"{name}={v} must be a positive finite number (seconds).")
    return v


def closed_loop_field(
    model: Any, controller: Callable[[np.ndarray], np.ndarray] | None, u: Any = None
) -> tuple[Callable[[float, np.ndarray], np.ndarray], Callable[[float, np.ndarray], np.ndarray]]:
    """Vector field ``f(t, x)`` of the closed loop and the input law ``u(t, x)``.

    ``controller`` maps states to inputs (eq. 58). Without one, ``u`` is a constant
    input vector, a callable ``u(t, x)``, or zero.
    """
    n_u = model.n_inputs
    if controller is not None:
        if not callable(controller):
            raise InvalidInputError(f"controller={controller!r} is not callable (u = k(x)).")

        def law(t: float, x: np.ndarray) -> np.ndarray:
            return np.asarray(controller(x), dtype=float)

    elif callable(u):

        def law(t: float, x: np.ndarray) -> np.ndarray:
            return np.asarray(u(t, x), dtype=float)

    else:
        u_const = np.zeros(n_u) if u is None else np.asarray(u, dtype=float)
        if u_const.shape != (n_u,) or not np.all(np.isfinite(u_const)):
            raise InvalidInputError(
                f"u has shape {u_const.shape}; expected ({n_u},) finite inputs {model.input_names}."
            )

        def law(t: float, x: np.ndarray) -> np.ndarray:
            return u_const

    rhs = model._rhs_unchecked

    def field(t: float, x: np.ndarray) -> np.ndarray:
        return rhs(x, law(t, x))

    return field, law


def _fall_indices(model: Any) -> list[int]:
    fall = getattr(model, "fall", None)
    return fall.indices(model.state_names) if fall is not None else []


def simulate(
    model: Any,
    x0: Any,
    t_final: float,
    dt: float = 1e-3,
    controller: Callable[[np.ndarray], np.ndarray] | None = None,
    method: str | Solver = "rk4",
    *,
    u: Any = None,
    fall_angle: float = DEFAULT_FALL_ANGLE,
    save_every: int = 1,
    rtol: float | None = None,
    atol: float | None = None,
) -> Solution:
    """Simulate the nonlinear (closed-loop) model from ``x0``.

    Parameters
    ----------
    model : Model
        E.g. :class:`appell.models.unicycle.Unicycle`.
    x0 : array_like, shape (n,)
        Initial state (eq. 73 via ``model.initial_state``).
    t_final : float
        Duration (s), > 0.
    dt : float
        Step of the fixed-step solver and spacing of the saved samples (s), > 0.
    controller : callable, optional
        Feedback law ``u = k(x)`` (e.g. :class:`appell.control.PD`).
    method : str or Solver
        ``"rk4"`` — fixed-step classical RK4 (the paper's choice, section 4.3);
        ``"dop853"`` — adaptive Dormand–Prince 8(5,3) with ``rtol``/``atol``, saving at
        multiples of ``dt * save_every`` by its 7th-order continuous extension.
        Both run compiled (numba; :mod:`appell.simulate.compiled`: rhs, controller and
        fall event in machine code) when the model and the controller have a compiled
        form — an :class:`~appell.models.base.Model` with no controller and a constant
        input, :class:`~appell.control.PD` or :class:`~appell.control.StateFeedback` —
        and fall back to the Python reference otherwise. ``"rk4-python"`` (NumPy loop
        over ``Model.rhs``) and ``"dop853-scipy"`` (``scipy.integrate.solve_ivp``) force
        the references; ``"rk4-compiled"`` and ``"dop853-compiled"`` force the compiled
        solvers (an error says why when they are unavailable). ``solution.meta["backend"]``
        records which one ran.
    u : array_like or callable, optional
        Open-loop input (constant or ``u(t, x)``) when no controller is given.
    fall_angle : float
        The run stops with status ``"fell"`` once |theta| or |gamma| reaches this
        angle (rad); must be in (0, pi/2) to stay clear of the singularity of eq. 18.
    save_every : int
        Keep every ``save_every``-th step.
    rtol, atol : float, optional
        Tolerances of the adaptive solver (defaults 1e-10, 1e-12).

    Returns
    -------
    Solution
    """
    t_final = _positive("t_final", t_final)
    dt = _positive("dt", dt)
    if dt > t_final:
        raise InvalidInputError(f"dt={dt} is larger than t_final={t_final}; choose dt <= t_final.")
    if not (isinstance(save_every, int) and save_every >= 1):
        raise InvalidInputError(f"save_every={save_every!r} must be an integer >= 1.")
    n_steps = t_final / dt
    if abs(n_steps - round(n_steps)) > 1e-9 * max(1.0, n_steps):
        raise InvalidInputError(
            f"t_final={t_final:g} s is not a whole number of steps dt={dt:g} s; choose t_final as a "
            "multiple of dt so that every solver ends exactly at t_final."
        )
    n_saved = round(n_steps) // save_every + 2
    if n_saved * (model.n_states + model.n_inputs + 1) * 8 > MAX_SAVED_BYTES:
        raise InvalidInputError(
            f"t_final={t_final:g} s at dt={dt:g} s saves {n_saved:,} samples, more than "
            f"{MAX_SAVED_BYTES / 1e9:g} GB; raise save_every or dt, or use simulate_batch(save='final')."
        )
    fall = float(fall_angle)
    if not (0 < fall < math.pi / 2):
        raise InvalidInputError(
            f"fall_angle={fall_angle!r} rad must lie in (0, pi/2): the kinematics (eq. 18) are singular at 90 degrees."
        )
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (model.n_states,):
        raise InvalidStateError(
            f"x0 has shape {x0.shape}; expected ({model.n_states},) in the order {model.state_names}."
        )
    model._check_state(x0, "x0")
    fall_idx = _fall_indices(model)
    over = [i for i in fall_idx if abs(x0[i]) >= fall]
    if over:
        name = model.state_names[over[0]]
        raise InvalidStateError(
            f"x0 has |{name}| = {abs(x0[over[0]]):.4g} rad >= fall_angle={fall:.4g} rad; start inside the limit."
        )
    solver = get_solver(method, rtol=rtol, atol=atol)
    if not isinstance(solver, (RK4, DOP853)):
        raise InvalidInputError(f"solver {solver!r} is not supported by simulate.")
    field, law = closed_loop_field(model, controller, u)
    backend, reason = _backend(solver, model, controller, u)
    extra: dict[str, Any] = {}
    if backend == "compiled":
        t, x, inputs, status, message, extra, wall = _run_compiled(
            solver, model, x0, controller, u, t_final, dt, save_every, fall_idx, fall
        )
    else:
        started = time.perf_counter()
        if isinstance(solver, RK4):
            t, x, status, message = _run_rk4(field, x0, t_final, dt, fall_idx, fall, save_every)
        else:
            t, x, status, message = _run_scipy(solver, field, x0, t_final, dt * save_every, fall_idx, fall)
        wall = time.perf_counter() - started
        inputs = np.array([law(ti, xi) for ti, xi in zip(t, x)]).reshape(len(t), model.n_inputs)
    meta = {
        "model": type(model).__name__,
        "params": dict(getattr(model, "params", {})),
        "controller": controller.describe() if hasattr(controller, "describe") else repr(controller),
        "method": solver.name,
        "backend": backend,
        "dt": dt,
        "t_final": t_final,
        "fall_angle": fall,
        "wall_time": wall,
        **extra,
    }
    if reason:
        meta["backend_reason"] = reason
    sol = Solution(t, x, inputs, status, message, tuple(model.state_names), tuple(model.input_names), meta)
    if hasattr(model, "derived_columns") and len(t):
        sol.meta["derived"] = model.derived_columns(x, inputs)
    return sol


def _backend(solver: Solver, model: Any, controller: Any, u: Any) -> tuple[str, str]:
    """Which implementation runs: ``"compiled"``, ``"python"`` or ``"scipy"``, and why."""
    reference = "python" if isinstance(solver, RK4) else "scipy"
    if solver.backend == reference:
        return reference, ""
    from appell.simulate import compiled

    reason = compiled.supports(model, controller, u)
    if reason is None:
        return "compiled", ""
    if solver.backend == "compiled":
        raise InvalidInputError(
            f"method={solver.name!r} needs the compiled solver, which cannot run this case: "
            f"{reason}. Use method={solver.name.split('-')[0]!r} to fall back to Python."
        )
    return reference, reason


def _run_compiled(
    solver: Solver,
    model: Any,
    x0: np.ndarray,
    controller: Any,
    u: Any,
    t_final: float,
    dt: float,
    save_every: int,
    fall_idx: list[int],
    fall: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, str, dict[str, Any], float]:
    from appell.simulate import compiled

    ctrl = compiled.controller_arguments(model, controller, u)
    assert not isinstance(ctrl, str)
    compiled.kernels(model)  # build / load outside the timed part
    started = time.perf_counter()
    if isinstance(solver, RK4):
        out = compiled.run_rk4(model, x0, ctrl, t_final, dt, save_every=save_every, fall_idx=fall_idx, fall=fall)
    else:
        assert isinstance(solver, DOP853)
        out = compiled.run_dop853(
            model,
            x0,
            ctrl,
            t_final,
            dt * save_every,
            rtol=solver.rtol,
            atol=solver.atol,
            max_steps=solver.max_steps,
            fall_idx=fall_idx,
            fall=fall,
        )
    wall = time.perf_counter() - started
    extra = {"n_steps": out.n_steps, "n_rejected": out.n_rejected, "n_fev": out.n_fev}
    return out.t, out.x, out.u, out.status, out.message, extra, wall


def _run_rk4(
    field: Callable[[float, np.ndarray], np.ndarray],
    x0: np.ndarray,
    t_final: float,
    dt: float,
    fall_idx: list[int],
    fall: float,
    save_every: int,
) -> tuple[np.ndarray, np.ndarray, str, str]:
    n_steps = int(round(t_final / dt))
    if abs(n_steps * dt - t_final) > 1e-9 * t_final:
        n_steps = math.ceil(t_final / dt)
    ts = [0.0]
    xs = [x0.copy()]
    x = x0.copy()
    status, message = FINISHED, f"reached t_final = {t_final:g} s"
    step = RK4.step
    for k in range(1, n_steps + 1):
        t_prev = (k - 1) * dt
        with np.errstate(all="ignore"):
            try:
                x_new = step(field, t_prev, x, dt)
            except (FloatingPointError, ValueError, ZeroDivisionError, np.linalg.LinAlgError):
                x_new = np.full_like(x, np.nan)
        t_new = k * dt
        if not np.all(np.isfinite(x_new)):
            status = NON_FINITE
            message = f"the state became non-finite at t = {t_new:.6g} s; data kept up to {t_prev:.6g} s"
            if ts[-1] != t_prev:
                ts.append(t_prev)
                xs.append(x.copy())
            break
        x = x_new
        if fall_idx and np.any(np.abs(x[fall_idx]) >= fall):
            status = FELL
            message = f"fell: |tilt| or |pitch| reached {math.degrees(fall):.4g} deg at t = {t_new:.6g} s"
            ts.append(t_new)
            xs.append(x.copy())
            break
        if k % save_every == 0 or k == n_steps:
            ts.append(t_new)
            xs.append(x.copy())
    return np.array(ts), np.array(xs), status, message


def _run_scipy(
    solver: DOP853,
    field: Callable[[float, np.ndarray], np.ndarray],
    x0: np.ndarray,
    t_final: float,
    save_dt: float,
    fall_idx: list[int],
    fall: float,
) -> tuple[np.ndarray, np.ndarray, str, str]:
    from scipy.integrate import solve_ivp

    events = []
    if fall_idx:

        def fell(t: float, x: np.ndarray) -> float:
            return fall - float(np.max(np.abs(x[fall_idx])))

        fell.terminal = True  # type: ignore[attr-defined]
        events.append(fell)
    n = int(round(t_final / save_dt))
    t_eval = np.linspace(0.0, n * save_dt, n + 1)
    t_eval = t_eval[t_eval <= t_final + 1e-12]
    if t_final - t_eval[-1] > 1e-9 * max(1.0, t_final):  # end on t_final, as RK4 does
        t_eval = np.append(t_eval, t_final)
    t_eval = np.minimum(t_eval, t_final)
    with np.errstate(all="ignore"):
        try:
            res = solve_ivp(
                field,
                (0.0, t_final),
                x0,
                method="DOP853",
                t_eval=t_eval,
                rtol=solver.rtol,
                atol=solver.atol,
                events=events or None,
            )
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
            return np.array([0.0]), x0[None, :].copy(), NON_FINITE, f"the adaptive solver failed: {exc}"
    t = np.asarray(res.t, dtype=float)
    y = np.asarray(res.y, dtype=float)
    x = y.T if y.ndim == 2 and y.size else np.empty((0, len(x0)))
    if len(t) == 0:  # failed before the first saved point: keep the initial state
        t, x = np.array([0.0]), x0[None, :].copy()
    if res.status == 1:
        te, xe = res.t_events[0], res.y_events[0]
        if len(te):
            t = np.append(t, te[0])
            x = np.vstack([x, xe[0]])
        return t, x, FELL, f"fell: |tilt| or |pitch| reached {math.degrees(fall):.4g} deg at t = {t[-1]:.6g} s"
    finite = np.all(np.isfinite(x), axis=1)
    if res.status < 0 or not np.all(finite):
        keep = np.argmin(finite) if not np.all(finite) else len(t)
        return t[:keep], x[:keep], NON_FINITE, f"the adaptive solver failed: {res.message}"
    return t, x, FINISHED, f"reached t_final = {t_final:g} s"
