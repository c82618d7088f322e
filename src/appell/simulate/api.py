"""``simulate`` and ``simulate_batch``: one preparation, one validation, one runner.

Both integrate the closed loop ``x' = f(x, k(t, x))`` (eq. 59) of a model and a
controller. :func:`prepare` checks every option once — the times, the solver, the saving,
the model's fall event and the controller (bound to the model) — and decides whether the
compiled kernels can run the case; :mod:`appell.simulate.runner` then runs it. A
:class:`~appell.control.base.PythonLaw` (a plain Python callable) has no kernel, so
``simulate`` falls back to the reference solver (noted in ``meta["backend_reason"]``) and
``simulate_batch`` refuses it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._validate import is_checked
from appell.errors import InvalidInputError, InvalidParameterError, InvalidStateError
from appell.simulate.controller import Controller, as_controller
from appell.simulate.events import (
    Divergence,
    FallEvent,
    divergence_candidates,
    find_divergence,
    status_message,
)
from appell.simulate.runner import compiled_reason, lane_reason_of, run_compiled, run_reference
from appell.simulate.saving import SaveAt, fixed_steps
from appell.simulate.settle import SettleBand, saturated_fractions, settle_time
from appell.simulate.solution import STATUS_NAMES, BatchResult, LazyColumns, Solution
from appell.simulate.solvers import Solver, get_solver

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "DEFAULT_FALL_ANGLE",
    "DEFAULT_MEMORY_LIMIT",
    "LANE_MIN_RUNS",
    "MAX_SAVED_BYTES",
    "Prepared",
    "prepare",
    "simulate",
    "simulate_batch",
]

#: Most fixed steps (t_final / dt) one run may take: bounds the work of a run (and of a
#: kernel abandoned by Ctrl-C) to hours, not centuries.
MAX_STEPS = 1e10

#: Largest amount of saved data one run of :func:`simulate` may hold (bytes).
MAX_SAVED_BYTES = 2e9
#: Default limit (bytes) on the trajectories kept by ``simulate_batch(save="all")``.
DEFAULT_MEMORY_LIMIT = 1_000_000_000
#: The fall limit of the models shipped (80 degrees, before the singularity of eq. 18);
#: a run uses its model's ``model.fall.limit`` unless ``fall_angle`` is given.
DEFAULT_FALL_ANGLE = math.radians(80.0)

_DEFAULT = object()

#: Smallest batch that ``simulate_batch(lanes=None)`` runs on the lane kernels: a block
#: computes all its lanes, so 1-3 runs are faster one at a time.
LANE_MIN_RUNS = 4


def _positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}={value!r} is not a number.") from None
    if not math.isfinite(v) or v <= 0:
        raise InvalidInputError(f"{name}={v} must be a positive finite number (seconds).")
    return v


def _check_times(t_final: Any, dt: Any) -> tuple[float, float]:
    """``t_final`` and ``dt`` as floats, refused unless positive, ``dt <= t_final`` and whole steps.

    A pair checked where it entered (a scenario's ``[solver]`` section, run inside
    :func:`appell._validate.values_checked`) is taken as it is: validate once, at the boundary.
    """
    if is_checked("t_final", t_final) and is_checked("dt", dt):
        return float(t_final), float(dt)
    t_final = _positive("t_final", t_final)
    dt = _positive("dt", dt)
    if dt > t_final:
        raise InvalidInputError(f"dt={dt} is larger than t_final={t_final}; choose dt <= t_final.")
    n_steps = t_final / dt
    if not math.isfinite(n_steps) or n_steps > MAX_STEPS:
        raise InvalidInputError(
            f"t_final / dt = {t_final:g} / {dt:g} = {n_steps:.3g} steps, more than {MAX_STEPS:.0e} per run; "
            "use a larger dt or a shorter t_final."
        )
    if abs(n_steps - round(n_steps)) > 1e-9 * max(1.0, n_steps):
        raise InvalidInputError(
            f"t_final={t_final:g} s is not a whole number of steps dt={dt:g} s; choose t_final as a "
            "multiple of dt so that every solver ends exactly at t_final."
        )
    return t_final, dt


@dataclass(frozen=True)
class Prepared:
    """A checked run description: the bound pieces and the backend that runs them."""

    model: Model
    solver: Solver
    controller: Controller
    event: FallEvent
    save: SaveAt
    t_final: float
    dt: float
    backend: str
    reason: str

    def meta(self) -> dict[str, Any]:
        """Metadata common to single runs and batches."""
        return {
            "model": type(self.model).__name__,
            "model_name": self.model.name,
            "controller": self.controller.describe(),
            "method": self.solver.name,
            "backend": self.backend,
            "dt": self.dt,
            "t_final": self.t_final,
            "fall_angle": self.event.limit,
        }


def prepare(
    model: Model,
    t_final: float,
    dt: float,
    controller: Any,
    method: str | Solver,
    *,
    u: Any = None,
    fall_angle: float | None = None,
    save: SaveAt,
    rtol: float | None = None,
    atol: float | None = None,
    compiled_only: bool = False,
) -> Prepared:
    """Check the options of a run (or batch) once and choose its backend.

    Parameters
    ----------
    model : Model
        The model to run.
    t_final : float
        Duration (s), > 0.
    dt : float
        Step of the fixed-step solver and spacing of the saved samples (s), ``0 < dt <= t_final``.
    controller : Controller or callable or None
        Feedback law (see :func:`simulate`).
    method : str or Solver
        A registered solver's name or a solver.
    u : array_like or callable, optional
        Open-loop input (constant or ``u(t, x)``, N m) when no controller is given.
    fall_angle : float, optional
        Limit of the model's fall condition (rad); ``None``: the model's.
    save : SaveAt
        Which samples to keep.
    rtol, atol : float, optional
        Tolerances of an adaptive solver; ``None``: its defaults.
    compiled_only : bool, optional
        Refuse a case the compiled kernels cannot run (batches).

    Raises
    ------
    InvalidInputError
        Bad times, solver, saving, fall limit or controller; with ``compiled_only`` (batches)
        a case the compiled kernels cannot run.
    """
    t_final, dt = _check_times(t_final, dt)
    event = FallEvent.from_model(model, fall_angle)
    solver = get_solver(method, rtol=rtol, atol=atol)
    ctrl = as_controller(controller, model, u)
    check_run = getattr(ctrl, "check_run", None)  # a loop with its own demands (Sampled: rk4, dt fits)
    if check_run is not None:
        check_run(solver, dt, t_final)
    if getattr(ctrl, "hold_input", False) and not getattr(solver, "holds_input", False):
        raise InvalidInputError(
            f"method={method!r}: {ctrl.describe() if hasattr(ctrl, 'describe') else type(ctrl).__name__} holds its "
            "input over each fixed step (hold_input=True), which needs a fixed-step Runge–Kutta solver; use "
            "method='rk4', or "
            "hold_input=False (scenario files: [controller] hold_input = false) for an adaptive solver."
        )
    reference = solver.reference
    if solver.backend == reference:
        if compiled_only:
            base = solver.name.removesuffix(f"-{reference}")  # the solver's name ("rk4-python" -> "rk4")
            raise InvalidInputError(
                f"method={solver.name!r}: batched runs use the compiled solvers; choose one of "
                f"{base!r} or {base + '-compiled'!r}."
            )
        return Prepared(model, solver, ctrl, event, save, t_final, dt, reference, "")
    reason = compiled_reason(model, solver, ctrl)
    if reason is None:
        return Prepared(model, solver, ctrl, event, save, t_final, dt, "compiled", "")
    if compiled_only:
        raise InvalidInputError(f"simulate_batch cannot compile this case: {reason}.")
    if solver.backend == "compiled":
        raise InvalidInputError(
            f"method={solver.name!r} needs the compiled solver, which cannot run this case: "
            f"{reason}. Use method={solver.name.split('-')[0]!r} to fall back to Python."
        )
    return Prepared(model, solver, ctrl, event, save, t_final, dt, reference, reason)


def simulate(
    model: Model,
    x0: Any,
    t_final: float,
    dt: float = 1e-3,
    controller: Controller | Callable[[np.ndarray], np.ndarray] | None = None,
    method: str | Solver = "rk4",
    *,
    u: Any = None,
    fall_angle: float | None = None,
    save_every: int = 1,
    rtol: float | None = None,
    atol: float | None = None,
    saveat: SaveAt | None = None,
) -> Solution:
    """Simulate the nonlinear (closed-loop) model from ``x0``.

    Parameters
    ----------
    model : Model
        Any :class:`~appell.models.base.Model` (e.g. ``create_model("unicycle")``).
    x0 : array_like, shape (n,)
        Initial state (eq. 73 via ``model.initial_state``).
    t_final : float
        Duration (s), > 0, a whole number of steps ``dt``.
    dt : float
        Step of the fixed-step solver and spacing of the saved samples (s), > 0.
    controller : Controller or callable, optional
        Feedback law ``u = k(x)`` (e.g. :class:`appell.control.PD`, bound to ``model``
        here). A plain Python callable runs on the reference solver, roughly a hundred
        times slower; :class:`appell.control.CompiledFunction` and
        :class:`appell.control.SymbolicController` compile a law of your own.
    method : str or Solver
        ``"rk4"`` — fixed-step classical RK4 (the paper's choice, section 4.3);
        ``"dop853"`` — adaptive Dormand–Prince 8(5,3) with ``rtol``/``atol``, saving at
        multiples of ``dt * save_every`` by its 7th-order continuous extension.
        Both run compiled (rhs, controller and fall event in machine code) when the model
        and the controller have a compiled form and fall back to the Python reference
        otherwise; ``"rk4-python"`` / ``"dop853-scipy"`` force the references,
        ``"rk4-compiled"`` / ``"dop853-compiled"`` the compiled solvers (an error says why
        when they are unavailable). ``solution.meta["backend"]`` records which one ran.
        Any registered solver (:func:`appell.simulate.solvers.register`) is accepted.
    u : array_like or callable, optional
        Open-loop input (constant or ``u(t, x)``) when no controller is given.
    fall_angle : float, optional
        Limit of the model's fall condition (``model.fall``, e.g. the lean angles) in
        rad; the run stops with status ``"fell"`` once it is reached.
        Default: the model's (80 degrees for the unicycle).
    save_every : int
        Keep every ``save_every``-th step.
    rtol, atol : float, optional
        Tolerances of the adaptive solver (defaults 1e-10, 1e-12).
    saveat : SaveAt, optional
        Which samples to keep, in place of ``save_every``: ``SaveAt(every=k)``, or
        ``SaveAt(ts=times)`` (explicit save times; adaptive solvers).

    Returns
    -------
    Solution
    """
    save = SaveAt(every=save_every) if saveat is None else saveat
    if save.final:
        raise InvalidInputError(
            "simulate keeps the trajectory; for final states only use simulate_batch(save='final')."
        )
    run = prepare(model, t_final, dt, controller, method, u=u, fall_angle=fall_angle, save=save, rtol=rtol, atol=atol)
    if save.ts is not None and not run.solver.adaptive:
        raise InvalidInputError(
            f"{type(run.solver).__name__} has a fixed step and saves every k-th step; use SaveAt(every=k) "
            "or an adaptive solver (method='dop853') for explicit save times."
        )
    n_saved = (
        len(save.grid(run.t_final, run.dt))
        if save.ts is not None
        else fixed_steps(run.t_final, run.dt) // save.every + 2
    )
    if n_saved * (model.n_states + model.n_inputs + 1) * 8 > MAX_SAVED_BYTES:
        raise InvalidInputError(
            f"t_final={run.t_final:g} s at dt={run.dt:g} s saves {n_saved:,} samples, more than "
            f"{MAX_SAVED_BYTES / 1e9:g} GB; raise save_every or dt, or use simulate_batch(save='final')."
        )
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (model.n_states,):
        raise InvalidStateError(
            f"x0 has shape {x0.shape}; expected ({model.n_states},) in the order {model.state_names}."
        )
    model._check_state(x0, "x0")
    run.event.check_initial(x0, tuple(model.state_names))
    model.check_configuration(x0, "x0")
    model.check_constraints(x0, "x0")
    extra: dict[str, Any] = {}
    logged: dict[str, np.ndarray] = {}
    if run.backend == "compiled":
        kernel = run.controller.kernel()
        assert kernel is not None
        # a controller that logs (Sampled) gets a row with room for its log, written in place
        logging = getattr(run.controller, "logging_gains", None)
        gains = logging(run.t_final) if logging is not None else kernel.gains
        out = run_compiled(
            model, run.solver, run.controller, run.event, save, run.t_final, run.dt,
            x0[None, :], model.p[None, :], gains[None, :],
        )  # fmt: skip
        k = int(out.n_saved[0])
        code, reason = int(out.istat[0, 0]), int(out.istat[0, 4])
        t, x, inputs = out.T[0, :k], out.X[0, :k], out.U[0, :k]
        status = STATUS_NAMES[code]
        message = status_message(code, reason, float(out.fstat[0, 0]), run.t_final, run.event)
        blown = _divergence(
            run, out.x_final[0], out.xdot_final[0], code, reason, int(out.istat[0, 1]), float(out.fstat[0, 0])
        )
        wall = out.wall
        extra = {"n_steps": int(out.istat[0, 1]), "n_rejected": int(out.istat[0, 2]), "n_fev": int(out.istat[0, 3])}
        if logging is not None:
            logged = run.controller.log_columns(gains, t)  # type: ignore[attr-defined]
    else:
        t, x, inputs, status, message, wall = run_reference(
            model, run.solver, run.controller, run.event, save, run.t_final, run.dt, x0
        )
        blown = None
        # an adaptive reference (scipy) that failed keeps its own account of why
        if len(x) and not (run.solver.adaptive and status == "non-finite"):
            with np.errstate(all="ignore"):
                try:
                    xdot = model._rhs_unchecked(np.asarray(x[-1], float), np.asarray(inputs[-1], float))
                except np.linalg.LinAlgError:
                    xdot = np.full(model.n_states, np.nan)
            steps = None if run.solver.adaptive else int(round(float(t[-1]) / run.dt))
            blown = _divergence(run, x[-1], xdot, STATUS_NAMES.index(status), 0, steps, float(t[-1]))
    if blown is not None:  # a state that blew up did not fall (nor finish): it diverged
        status, message = "non-finite", blown.message()
        extra["divergence"] = blown.as_dict()
    meta = run.meta() | {"params": dict(model.params), "wall_time": wall, **extra}
    if run.reason:
        meta["backend_reason"] = run.reason
    recorded = run.controller.run_meta() if hasattr(run.controller, "run_meta") else None
    if recorded:  # e.g. the NMPC's solve time per control step
        meta.update(recorded)
    sol = Solution(t, x, inputs, status, message, tuple(model.state_names), tuple(model.input_names), meta)
    if len(t):
        sol.meta["derived"] = LazyColumns(lambda: model.derived_columns(x, inputs), known=logged)
        run.controller.annotate(sol)  # e.g. the motor columns of an Actuated law
    return sol


def _divergence(
    run: Prepared, x: np.ndarray, xdot: np.ndarray, code: int, reason: int, steps: int | None, t_end: float
) -> Divergence | None:
    """The divergence of one run (:func:`~appell.simulate.events.find_divergence`), or ``None``.

    An adaptive solver that gave up (``reason``) keeps its own account.
    """
    if code == STATUS_NAMES.index("non-finite") and reason:
        return None
    return find_divergence(
        run.model,
        x,
        xdot,
        code=code,
        steps=steps,
        t_end=t_end,
        dt=None if run.solver.adaptive else run.dt,
        fall_indices=run.event.indices,
    )


def batch_rows(
    model: Model, run: Prepared, X0: Any, params: Any, gains: Any, name: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Checked rows of a batch: initial states, parameter sets, controller arrays and ``N``.

    Shared by :func:`simulate_batch` and the JAX backend; ``name`` is the initial states'
    argument name in the error messages. The initial states are checked against the fall
    limit; rows are not broadcast to ``N`` here.
    """
    kernel = run.controller.kernel()
    assert kernel is not None  # compiled_only refuses a controller without one
    try:
        X = _rows(name, X0, model.n_states)
    except InvalidInputError as exc:
        raise InvalidStateError(str(exc)) from None
    P = _param_rows(model, params)
    G = run.controller.gain_rows(gains) if gains is not None else kernel.gains[None, :].copy()
    N = _n_runs(**{name: X}, params=P, gains=G)
    run.event.check_initial(X, tuple(model.state_names), name)
    model.check_configuration(X, name)
    model.check_constraints(X, name, P)  # each row with its own parameters (e.g. a sweep over rF)
    return X, P, G, N


def _rows(name: str, value: Any, width: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise InvalidInputError(f"{name} has shape {np.shape(value)}; expected ({width},) or (N, {width}).")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise InvalidInputError(f"{name} has a non-finite value at {tuple(int(i) for i in bad)}; give finite numbers.")
    return np.ascontiguousarray(arr)


def _param_rows(model: Model, params: Any) -> np.ndarray:
    names = [p.name for p in model.parameters]
    if params is None:
        return np.ascontiguousarray(model.p[None, :], dtype=float)
    if isinstance(params, Mapping):
        unknown = [k for k in params if k not in names]
        if unknown:
            raise InvalidParameterError(f"unknown parameter {unknown[0]!r}; valid names are {', '.join(names)}.")
        cols = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in params.items()}
        lengths = {len(v) for v in cols.values()} - {1}
        if len(lengths) > 1:
            raise InvalidParameterError(
                f"parameter arrays have different lengths {sorted(lengths)}; give equal lengths."
            )
        n = lengths.pop() if lengths else 1
        P = np.repeat(model.p[None, :], n, axis=0)
        for k, v in cols.items():
            P[:, names.index(k)] = v
    else:
        try:
            P = np.asarray(params, dtype=float)
        except (TypeError, ValueError):
            raise InvalidParameterError(
                f"params must be an (N, {len(names)}) array in the order {', '.join(names)} or a mapping "
                "name -> values; a list of dicts is not accepted (use one mapping of arrays)."
            ) from None
        if P.ndim == 1:
            P = P[None, :]
        if P.ndim != 2 or P.shape[1] != len(names):
            raise InvalidParameterError(
                f"params has shape {np.shape(params)}; expected (N, {len(names)}) in the order "
                f"{', '.join(names)} (or a mapping name -> values)."
            )
    for j, p in enumerate(model.parameters):
        col = P[:, j]
        bad = ~np.isfinite(col) | ((col <= 0) if p.positive else np.zeros(len(col), dtype=bool))
        if np.any(bad):
            i = int(np.argmax(bad))
            try:
                p.check(col[i])
            except InvalidParameterError as exc:
                raise InvalidParameterError(f"{exc} (params row {i})") from None
    for row in np.unique(P, axis=0):
        model._check_parameters(dict(zip(names, map(float, row))))
    return np.ascontiguousarray(P)


def _n_runs(**rows: np.ndarray) -> int:
    counts = {k: v.shape[0] for k, v in rows.items()}
    n = max(counts.values())
    bad = {k: c for k, c in counts.items() if c not in (1, n)}
    if bad:
        raise InvalidInputError(
            f"the batch inputs disagree on the number of runs: {counts}; give each either one "
            f"row or the same number N of rows."
        )
    return n


def simulate_batch(
    model: Model,
    X0: Any,
    t_final: float = 20.0,
    dt: float = 1e-3,
    controller: Controller | object | None = _DEFAULT,
    method: str | Solver = "rk4",
    save: str = "final",
    *,
    params: Any = None,
    gains: Any = None,
    u: Any = None,
    fall_angle: float | None = None,
    save_every: int = 1,
    rtol: float | None = None,
    atol: float | None = None,
    memory_limit: float = DEFAULT_MEMORY_LIMIT,
    threads: int | None = None,
    chunksize: int = 4,
    lanes: bool | None = None,
    settle: SettleBand | None = None,
) -> BatchResult:
    """Simulate ``N`` closed-loop runs in parallel with the compiled solvers.

    Parameters
    ----------
    model : Model
        Any :class:`~appell.models.base.Model`; its parameters are the default set.
    X0 : array_like, shape (N, n) or (n,)
        Initial states (one row is shared by all runs).
    t_final : float
        Duration of every run (s).
    dt : float
        Fixed step, and spacing of the saved samples (s).
    controller : Controller or None
        Feedback law with a compiled form (eq. 58); by default the model's
        ``default_controller()`` (the PD law with gains (72) for the unicycle). ``None``
        runs open loop with the constant input ``u``.
    method : str or Solver
        A compiled solver (``"rk4"``, ``"dop853"``, or any registered one).
    save : {"final", "all"}
        Keep only final states and metrics (memory ``O(N)``), or also the trajectories
        (``N * K * (1 + n + m) * 8`` bytes for ``K`` samples per run).
    params : array_like (N, k) or (k,), or mapping of name to values, optional
        Parameter sets in the model's parameter order (``model.parameters``); a mapping
        overrides some parameters and keeps the model's others.
    gains : array_like (N, k) or (k,), optional
        Run-time gain sets of the controller (``controller.gain_names``; for the unicycle's
        PD ``(p_w, d_w, p_b, d_b, p_s, d_s)``).
    u : array_like, shape (m,), optional
        Constant open-loop input when ``controller`` is ``None``.
    fall_angle : float, optional
        Limit of the model's fall condition (rad); the model's by default.
    save_every : int
        With ``save="all"``, keep every ``save_every``-th step.
    rtol, atol : float, optional
        Tolerances of ``"dop853"`` (defaults 1e-10, 1e-12).
    memory_limit : float
        Refuse ``save="all"`` when the trajectories would need more bytes than this.
    threads : int, optional
        Number of threads (default: numba's, i.e. all cores).
    chunksize : int
        Runs handed to a thread at a time (dynamic scheduling balances runs that fall early);
        on the lane kernels ``chunksize // LANES`` blocks (at least one).
    lanes : bool, optional
        Run on the lane kernels (:mod:`appell.simulate.jit.lanes`): blocks of
        ``LANES`` runs with every expression evaluated for the whole block in SIMD
        registers; they agree with the per-run kernel to an ulp of the trigonometry
        (~3e-15 relative after 20 s, the same statuses and step counts). ``None`` (default) uses them
        whenever they apply — at least :data:`LANE_MIN_RUNS` runs, a fixed-step solver with a
        lane kernel (``"rk4"``),
        ``save="final"``, a model rhs and controller with a lane form (PD, state feedback,
        open loop, symbolic laws) — and the per-run kernel otherwise; ``False`` forces the
        per-run kernel (the path before lanes); ``True`` requires the lanes (an error says
        why they do not apply) and also runs ``save="all"`` on them (the samples of the
        per-run kernel, every ``save_every``-th step, the last, the fall). ``meta["kernel"]``
        records ``"lanes"`` or ``"per-run"``.
    settle : SettleBand, optional
        Also compute each run's settling time (:attr:`BatchResult.settle_time`): the first
        sample time after which ``max |x_i|`` over ``settle.states`` stays within
        ``settle.band``, over the samples at steps ``0, every, 2 every, ...`` and the last
        (:func:`appell.simulate.settle.settle_time`); NaN for runs that did not finish or
        whose last sample is outside. The lane kernels track it while integrating, so a
        final-state batch keeps running on them; the per-run kernels save those samples
        (within ``memory_limit``) and drop them again for ``save="final"``. Both give the
        same times. ``settle.rates`` also gives the peaks of ``|x_i'|`` over those samples
        (:attr:`BatchResult.sample_rate_peak`), ``settle.torque_limits`` the fraction of them
        at each input's limit (:attr:`BatchResult.saturated_fraction`).

    Returns
    -------
    BatchResult

    Raises
    ------
    InvalidInputError
        Bad shapes or options, a controller without a compiled form, or ``save="all"``
        above ``memory_limit``.
    """
    if save not in ("final", "all"):
        raise InvalidInputError(f"save={save!r} must be 'final' or 'all'.")
    if not (isinstance(chunksize, int) and chunksize >= 1):
        raise InvalidInputError(f"chunksize={chunksize!r} must be an integer >= 1.")
    if settle is not None and not isinstance(settle, SettleBand):
        raise InvalidInputError(f"settle={settle!r} must be a SettleBand(states=..., band=..., every=...) or None.")
    if controller is _DEFAULT:
        controller = model.default_controller()
    saving = SaveAt(every=save_every, final=save == "final")
    settle_idx, rate_idx = settle.indices(model) if settle is not None else (None, None)
    thresholds = settle.thresholds(model) if settle is not None and settle.torque_limits else np.zeros(0)
    run = prepare(
        model, t_final, dt, controller, method, u=u, fall_angle=fall_angle, save=saving, rtol=rtol, atol=atol,
        compiled_only=True,
    )  # fmt: skip
    n = model.n_states
    X, P, G, N = batch_rows(model, run, X0, params, gains, "X0")
    if saving.store:
        _check_memory(saving, run, N, memory_limit, "save='all'")
    import numba

    pool = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
    if threads is not None and not (isinstance(threads, int) and 1 <= threads <= pool):
        raise InvalidInputError(
            f"threads={threads!r} must be an integer in 1..{pool} (numba's thread pool size, NUMBA_NUM_THREADS)."
        )
    if lanes not in (None, True, False):
        raise InvalidInputError(f"lanes={lanes!r} must be None (automatic), True or False.")
    if lanes is False:
        lane_why: str | None = "lanes=False"
    elif lanes is None and N < LANE_MIN_RUNS:
        lane_why = f"{N} run(s): below {LANE_MIN_RUNS} the per-run kernel is faster than a block of lanes"
    elif lanes is None and saving.store:
        # the lanes save trajectories too, but agree with the per-run kernels to ~1e-15, not bit for
        # bit: a trajectory batch keeps the per-run kernels unless it asks for the lanes
        lane_why = "save='all' runs on the per-run kernels unless lanes=True"
    else:
        lane_why = lane_reason_of(model, run.solver, run.controller, saving)
    if lanes is True and lane_why is not None:
        raise InvalidInputError(f"lanes=True, but the lane kernels cannot run this batch: {lane_why}.")
    use_lanes = lane_why is None
    if use_lanes:
        from appell.simulate.jit.lanes import LANES

        chunksize = max(1, chunksize // LANES)  # blocks of LANES runs per scheduling chunk
    kept = saving
    lane_settle = None
    if settle is not None and use_lanes:
        assert settle_idx is not None and rate_idx is not None
        lane_settle = (settle_idx, settle.band, settle.every, rate_idx, thresholds)
    elif settle is not None:  # the per-run kernels: save the settling samples too
        every = math.gcd(save_every, settle.every) if saving.store else settle.every
        kept = SaveAt(every=every, final=False)
        if kept != saving:
            _check_memory(kept, run, N, memory_limit, f"settle={settle!r} on the per-run kernels")
    out = run_compiled(
        model, run.solver, run.controller, run.event, kept, run.t_final, run.dt, X, P, G,
        metrics=True, threads=threads, chunksize=chunksize, fill=math.nan, lanes=use_lanes, settle=lane_settle,
    )  # fmt: skip
    codes = out.istat[:, 0].astype(np.int8)
    reasons = out.istat[:, 4].astype(np.int8)
    messages = [
        status_message(int(c), int(r), float(te), run.t_final, run.event)
        for c, r, te in zip(codes, reasons, out.fstat[:, 0])
    ]
    divergence: dict[int, dict[str, Any]] = {}
    dt_rule = None if run.solver.adaptive else run.dt
    for i in divergence_candidates(model, out.x_final, out.xdot_final, codes, reasons, dt_rule, run.event.indices):
        blown = _divergence(
            run, out.x_final[i], out.xdot_final[i], int(codes[i]), 0, int(out.istat[i, 1]), float(out.fstat[i, 0])
        )
        if blown is not None:  # a state that blew up did not fall (nor finish): it diverged
            codes[i] = STATUS_NAMES.index("non-finite")
            messages[i] = blown.message()
            divergence[int(i)] = blown.as_dict()
    from appell.simulate.jit.module import model_module

    has_power = bool(getattr(model_module(model), "HAS_POWER", False))
    energy_abs = out.fstat[:, 1].copy() if has_power else np.full(N, math.nan)
    energy_net = out.fstat[:, 2].copy() if has_power else np.full(N, math.nan)
    meta = run.meta() | {
        "save": save,
        "save_every": save_every,
        "threads": int(threads) if threads is not None else numba.get_num_threads(),
        "wall_time": out.wall,
        "params": P,
        "parameter_names": tuple(p.name for p in model.parameters),
        "gains": G if run.controller.gain_names else None,
        "gain_names": run.controller.gain_names,
        "reported_states": model.reported_states(),
        "messages": messages,
        "divergence": divergence,
        "kernel": "lanes" if use_lanes else "per-run",
    }
    if not use_lanes:
        meta["lanes_reason"] = lane_why
    if settle is not None:
        meta["settle"] = {
            "states": settle.states,
            "band": settle.band,
            "every": settle.every,
            "rates": settle.rates,
            "torque_limits": dict(settle.torque_limits),
        }
    if run.solver.adaptive:
        meta.update({k: getattr(run.solver, k) for k in ("rtol", "atol") if hasattr(run.solver, k)})
    store = saving.store
    settle_times = np.full(N, math.nan)
    rate_peaks = saturated = None
    if settle is not None and out.settle is not None:
        settle_times, rate_peaks, saturated = out.settle, out.rate_peak, out.saturated
    elif settle is not None:
        assert settle_idx is not None and rate_idx is not None
        settle_times, rate_peaks, saturated = _settle_from_samples(
            out, codes, settle, settle_idx, rate_idx, thresholds, P, run
        )
        if store and kept != saving:  # back to the caller's save_every
            _resample(out, saving, run, save_every)
    return BatchResult(
        status_code=codes,
        t_end=out.fstat[:, 0].copy(),
        x_final=out.x_final,
        u_final=out.u_final,
        xdot_final=out.xdot_final,
        peak_abs_x=np.ascontiguousarray(out.peak[:, :n]),
        peak_abs_u=np.ascontiguousarray(out.peak[:, n:]),
        energy_abs=energy_abs,
        energy_net=energy_net,
        n_steps=out.istat[:, 1].copy(),
        n_rejected=out.istat[:, 2].copy(),
        n_fev=out.istat[:, 3].copy(),
        state_names=tuple(model.state_names),
        input_names=tuple(model.input_names),
        t=out.T if store else None,
        x=out.X if store else None,
        u=out.U if store else None,
        n_saved=out.n_saved if store else None,
        reason_code=reasons,
        meta=meta,
        model=model,
        settle_time=settle_times,
        sample_rate_peak=rate_peaks,
        saturated_fraction=saturated,
    )


def _check_memory(saving: SaveAt, run: Prepared, N: int, memory_limit: float, what: str) -> None:
    n, m = run.model.n_states, run.model.n_inputs
    capacity = saving.capacity(run.solver.adaptive, run.t_final, run.dt)
    need = float(N) * capacity * (1 + n + m) * 8
    if need > memory_limit:
        raise InvalidInputError(
            f"{what} would keep {N} runs x {capacity} samples x {1 + n + m} values "
            f"= {need / 1e9:.3g} GB, above memory_limit={memory_limit / 1e9:.3g} GB; use "
            "save='final', a larger save_every, fewer runs, or raise memory_limit."
        )


def _sample_steps(t: np.ndarray, dt: float, every: int) -> np.ndarray:
    """Mask of the samples at steps ``0, every, 2 every, ...`` and the last one."""
    keep = np.rint(t / dt).astype(np.int64) % every == 0
    if len(keep):
        keep[-1] = True
    return keep


def _settle_from_samples(
    out: Any,
    codes: np.ndarray,
    settle: SettleBand,
    idx: np.ndarray,
    rate_idx: np.ndarray,
    thresholds: np.ndarray,
    P: np.ndarray,
    run: Prepared,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Settling times, sampled rate peaks and saturated fractions of a per-run batch's runs from its samples."""
    model = run.model
    got = np.full(len(codes), math.nan)
    peaks = np.full((len(codes), len(rate_idx)), math.nan) if settle.rates else None
    saturated = np.full((len(codes), len(thresholds)), math.nan) if len(thresholds) else None
    names = [p.name for p in model.parameters]
    models: dict[bytes, Any] = {}
    for i in range(len(codes)):
        k = int(out.n_saved[i])
        t = out.T[i, :k]
        keep = _sample_steps(t, run.dt, settle.every)
        got[i] = settle_time(t[keep], out.X[i, :k][keep][:, idx], settle.band, int(codes[i]) == 0)
        if saturated is not None:
            saturated[i] = saturated_fractions(out.U[i, :k][keep], thresholds)
        if peaks is not None and k:
            row = P[i if P.shape[0] > 1 else 0]
            key = row.tobytes()
            if key not in models:
                models[key] = (
                    model if np.array_equal(row, model.p) else type(model)(**dict(zip(names, map(float, row))))
                )
            try:  # a run that ended non-finite may hold huge states
                with np.errstate(all="ignore"):
                    f = np.asarray(models[key]._rhs_unchecked(out.X[i, :k][keep], out.U[i, :k][keep]), dtype=float)
            except np.linalg.LinAlgError:
                continue
            peaks[i] = np.max(np.abs(f[:, rate_idx]), axis=0)
    return got, peaks, saturated


def _resample(out: Any, saving: SaveAt, run: Prepared, every: int) -> None:
    """Keep only the samples a batch saving every ``every``-th step keeps (in place)."""
    N = len(out.n_saved)
    capacity = saving.capacity(run.solver.adaptive, run.t_final, run.dt)
    T = np.full((N, capacity), math.nan)
    X = np.full((N, capacity, out.X.shape[2]), math.nan)
    U = np.full((N, capacity, out.U.shape[2]), math.nan)
    NS = np.zeros(N, dtype=np.int64)
    for i in range(N):
        k = int(out.n_saved[i])
        keep = _sample_steps(out.T[i, :k], run.dt, every)
        j = int(keep.sum())
        T[i, :j], X[i, :j], U[i, :j] = out.T[i, :k][keep], out.X[i, :k][keep], out.U[i, :k][keep]
        NS[i] = j
    out.T, out.X, out.U, out.n_saved = T, X, U, NS
