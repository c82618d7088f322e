"""Batched closed-loop runs on all cores: many initial states, parameter sets or gain sets.

:func:`simulate_batch` integrates ``N`` runs of the closed loop ``x' = f(x, k(x))``
(eq. 59) with the compiled solvers of :mod:`appell.simulate.compiled`, one run per
numba ``prange`` iteration (dynamically scheduled over the threads), and returns a
:class:`BatchResult` with per-run status, final states and summary metrics. With
``save="final"`` the memory used is ``O(N)`` (about 0.7 kB per run), so ten thousand
runs need a few megabytes; ``save="all"`` also keeps every saved sample.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from appell.control.laws import PD, StateFeedback
from appell.errors import InvalidInputError, InvalidParameterError, InvalidStateError
from appell.simulate import compiled
from appell.simulate.core import DEFAULT_FALL_ANGLE, _fall_indices, _positive
from appell.simulate.solution import Solution
from appell.simulate.solvers import DOP853, RK4, Solver, get_solver

__all__ = ["DEFAULT_MEMORY_LIMIT", "BatchResult", "simulate_batch"]

#: Default limit (bytes) on the trajectories kept by ``save="all"``.
DEFAULT_MEMORY_LIMIT = 1_000_000_000

_DEFAULT_PD = PD()


@dataclass
class BatchResult:
    """Outcome of :func:`simulate_batch`: one row per run.

    Attributes
    ----------
    status_code : ndarray of int8, shape (N,)
        0 ``"finished"``, 1 ``"fell"`` (|theta| or |gamma| reached ``fall_angle``),
        2 ``"non-finite"`` (NaN/inf, or the adaptive solver gave up).
    t_end : ndarray, shape (N,)
        Time at which each run ended (s): ``t_final``, the fall time or the last finite step.
    x_final, u_final, xdot_final : ndarray, shapes (N, n), (N, m), (N, n)
        State, input ``k(x)`` and state derivative at ``t_end``.
    peak_abs_x, peak_abs_u : ndarray, shapes (N, n), (N, m)
        Largest ``|x_i|`` and ``|u_j|`` over the integration points (every RK4 step; every
        accepted step of the adaptive solver).
    energy_abs, energy_net : ndarray, shape (N,)
        Motor energy used (J). With the power of motor ``j``, ``P_j = u_j dP/du_j`` (for
        the unicycle ``M_w (phi' - gamma')``, ``M_b alpha'``, ``M_s beta'``),
        ``energy_abs = int sum_j |P_j| dt`` (no regeneration: every joule a motor moves
        counts) and ``energy_net = int sum_j P_j dt`` (the net work, equal to the change of
        the total energy ``T + V`` for ideal rolling), both by the trapezoidal rule over
        the integration points.
    n_steps, n_rejected, n_fev : ndarray of int64, shape (N,)
        Accepted steps, rejected steps (adaptive) and vector-field evaluations.
    state_names, input_names : tuple of str
    t, x, u : ndarray or None
        With ``save="all"``: saved times ``(N, K)``, states ``(N, K, n)`` and inputs
        ``(N, K, m)``; samples after a run's end are NaN. ``None`` with ``save="final"``.
    n_saved : ndarray of int64 or None
        Number of valid samples of each run (``save="all"``).
    reason_code : ndarray of int8 or None
        Why an adaptive run ended ``"non-finite"``: 1 step size too small, 2 ``max_steps``
        reached (0 otherwise).
    meta : dict
        Model, method, step, tolerances, threads, wall time, parameter and gain arrays.
    """

    status_code: np.ndarray
    t_end: np.ndarray
    x_final: np.ndarray
    u_final: np.ndarray
    xdot_final: np.ndarray
    peak_abs_x: np.ndarray
    peak_abs_u: np.ndarray
    energy_abs: np.ndarray
    energy_net: np.ndarray
    n_steps: np.ndarray
    n_rejected: np.ndarray
    n_fev: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    t: np.ndarray | None = None
    x: np.ndarray | None = None
    u: np.ndarray | None = None
    n_saved: np.ndarray | None = None
    reason_code: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        """Number of runs ``N``."""
        return int(self.status_code.shape[0])

    @property
    def status(self) -> np.ndarray:
        """Status strings, shape (N,): ``"finished"``, ``"fell"`` or ``"non-finite"``."""
        return np.asarray(compiled.STATUS_NAMES, dtype=object)[self.status_code]

    def counts(self) -> dict[str, int]:
        """Number of runs per status."""
        return {
            name: int(np.count_nonzero(self.status_code == code)) for code, name in enumerate(compiled.STATUS_NAMES)
        }

    def _state(self, name: str) -> int | None:
        return self.state_names.index(name) if name in self.state_names else None

    def metrics(self) -> dict[str, np.ndarray]:
        """Summary metrics per run, shape (N,) each.

        ``peak_abs_<angle>`` for theta, gamma and psi (rad), ``peak_abs_<input>`` for each
        input (N m), ``final_speed`` = ``R phi'`` at ``t_end`` (m/s, the forward speed of
        Fig. 6(h)), ``final_<flywheel>_dot`` for alpha and beta (rad/s, relative to the
        body, Fig. 7), ``motor_energy_abs`` and ``motor_energy_net`` (J, see the class
        docstring), ``t_end`` (s).
        """
        out: dict[str, np.ndarray] = {}
        for name in ("theta", "gamma", "psi"):
            i = self._state(name)
            if i is not None:
                out[f"peak_abs_{name}"] = self.peak_abs_x[:, i]
        for j, name in enumerate(self.input_names):
            out[f"peak_abs_{name}"] = self.peak_abs_u[:, j]
        phi = self._state("phi")
        radius = self.meta.get("radius")
        if phi is not None and radius is not None:
            out["final_speed"] = np.asarray(radius) * self.xdot_final[:, phi]
        for name in ("alpha", "beta"):
            i = self._state(name)
            if i is not None:
                out[f"final_{name}_dot"] = self.xdot_final[:, i]
        out["motor_energy_abs"] = self.energy_abs
        out["motor_energy_net"] = self.energy_net
        out["t_end"] = self.t_end
        return out

    def summary(self) -> dict[str, Any]:
        """Counts per status, wall time and the range of each metric."""
        rows = {}
        for key, values in self.metrics().items():
            v = np.asarray(values, dtype=float)
            finite = v[np.isfinite(v)]
            rows[key] = (
                {"min": float(finite.min()), "max": float(finite.max()), "mean": float(finite.mean())}
                if finite.size
                else {"min": math.nan, "max": math.nan, "mean": math.nan}
            )
        return {
            "n_runs": self.n_runs,
            "counts": self.counts(),
            "wall_time": self.meta.get("wall_time"),
            "metrics": rows,
        }

    def solution(self, i: int) -> Solution:
        """Run ``i`` as a :class:`~appell.simulate.Solution` (needs ``save="all"``)."""
        if self.t is None or self.x is None or self.u is None or self.n_saved is None:
            raise InvalidInputError(
                "this batch kept final states only; run simulate_batch(..., save='all') to get whole trajectories."
            )
        if not 0 <= i < self.n_runs:
            raise InvalidInputError(f"run index {i} is outside 0..{self.n_runs - 1}.")
        k = int(self.n_saved[i])
        code = int(self.status_code[i])
        reason = 0 if self.reason_code is None else int(self.reason_code[i])
        message = compiled.status_message(
            code,
            reason,
            float(self.t_end[i]),
            float(self.meta["t_final"]),
            float(self.meta["fall_angle"]),
        )
        meta = {key: v for key, v in self.meta.items() if key not in ("params", "gains")}
        meta["run"] = i
        return Solution(
            self.t[i, :k].copy(),
            self.x[i, :k].copy(),
            self.u[i, :k].copy(),
            compiled.STATUS_NAMES[code],
            message,
            self.state_names,
            self.input_names,
            meta,
        )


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


def _param_rows(model: Any, params: Any) -> np.ndarray:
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
        if not np.all(np.isfinite(col)):
            raise InvalidParameterError(f"parameter {p.name} has a non-finite value in params.")
        if p.positive and np.any(col <= 0):
            i = int(np.argmax(col <= 0))
            raise InvalidParameterError(f"parameter {p.name}={col[i]} (row {i}) must be positive ({p.description}).")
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
    model: Any,
    X0: Any,
    t_final: float = 20.0,
    dt: float = 1e-3,
    controller: Any = _DEFAULT_PD,
    method: str | Solver = "rk4",
    save: str = "final",
    *,
    params: Any = None,
    gains: Any = None,
    u: Any = None,
    fall_angle: float = DEFAULT_FALL_ANGLE,
    save_every: int = 1,
    rtol: float | None = None,
    atol: float | None = None,
    memory_limit: float = DEFAULT_MEMORY_LIMIT,
    threads: int | None = None,
    chunksize: int = 4,
) -> BatchResult:
    """Simulate ``N`` closed-loop runs in parallel with the compiled solvers.

    Parameters
    ----------
    model : Model
        E.g. :class:`appell.models.unicycle.Unicycle`; its parameters are the default set.
    X0 : array_like, shape (N, n) or (n,)
        Initial states (one row is shared by all runs).
    t_final : float
        Duration of every run (s).
    dt : float
        RK4 step, and spacing of the saved samples (s).
    controller : PD, StateFeedback or None
        Feedback law (eq. 58); the paper's PD law with gains (72) by default. ``None``
        runs open loop with the constant input ``u``.
    method : {"rk4", "dop853"} or Solver
        Compiled fixed-step RK4 or adaptive DOP853 (``rtol``/``atol``).
    save : {"final", "all"}
        Keep only final states and metrics (memory ``O(N)``), or also the trajectories
        (``N * K * (1 + n + m) * 8`` bytes for ``K`` samples per run).
    params : array_like (N, k) or (k,), or mapping of name to values, optional
        Parameter sets in the model's parameter order (``model.parameters``); a mapping
        overrides some parameters and keeps the model's others.
    gains : array_like (N, 6) or (6,), optional
        PD gain sets ``(p_w, d_w, p_b, d_b, p_s, d_s)`` (replace those of ``controller``,
        which must be a :class:`~appell.control.PD`).
    u : array_like, shape (m,), optional
        Constant open-loop input when ``controller`` is ``None``.
    fall_angle : float
        Runs stop with status ``"fell"`` once |theta| or |gamma| reaches it (rad).
    save_every : int
        With ``save="all"``, keep every ``save_every``-th step.
    rtol, atol : float, optional
        Tolerances of ``"dop853"`` (defaults 1e-10, 1e-12).
    memory_limit : float
        Refuse ``save="all"`` when the trajectories would need more bytes than this.
    threads : int, optional
        Number of threads (default: numba's, i.e. all cores).
    chunksize : int
        Runs handed to a thread at a time (dynamic scheduling balances runs that fall early).

    Returns
    -------
    BatchResult

    Raises
    ------
    InvalidInputError
        Bad shapes or options, an unsupported controller, or ``save="all"`` above
        ``memory_limit``.
    """
    t_final = _positive("t_final", t_final)
    dt = _positive("dt", dt)
    if dt > t_final:
        raise InvalidInputError(f"dt={dt} is larger than t_final={t_final}; choose dt <= t_final.")
    if save not in ("final", "all"):
        raise InvalidInputError(f"save={save!r} must be 'final' or 'all'.")
    if not (isinstance(save_every, int) and save_every >= 1):
        raise InvalidInputError(f"save_every={save_every!r} must be an integer >= 1.")
    if not (isinstance(chunksize, int) and chunksize >= 1):
        raise InvalidInputError(f"chunksize={chunksize!r} must be an integer >= 1.")
    fall = float(fall_angle)
    if not (0 < fall < math.pi / 2):
        raise InvalidInputError(
            f"fall_angle={fall_angle!r} rad must lie in (0, pi/2): the kinematics (eq. 18) are singular at 90 degrees."
        )
    solver = get_solver(method, rtol=rtol, atol=atol)
    if not isinstance(solver, (RK4, DOP853)) or solver.backend not in ("auto", "compiled"):
        raise InvalidInputError(f"method={method!r}: batched runs use the compiled solvers; choose 'rk4' or 'dop853'.")
    if gains is not None and type(controller) is not PD:
        raise InvalidInputError("gains= gives PD gain sets (p_w, d_w, p_b, d_b, p_s, d_s); pass controller=PD().")
    reason = compiled.supports(model, controller, u)
    if reason is not None:
        raise InvalidInputError(f"simulate_batch cannot compile this case: {reason}.")
    ctrl = compiled.controller_arguments(model, controller, u)
    assert not isinstance(ctrl, str)

    n, m = model.n_states, model.n_inputs
    try:
        X = _rows("X0", X0, n)
    except InvalidInputError as exc:
        raise InvalidStateError(str(exc)) from None
    P = _param_rows(model, params)
    G = _rows("gains", gains, 6) if gains is not None else ctrl.gains[None, :].copy()
    N = _n_runs(X0=X, params=P, gains=G)
    fall_idx = _fall_indices(model)
    if fall_idx:
        over = np.abs(X[:, fall_idx]) >= fall
        if np.any(over):
            i = int(np.argwhere(over)[0, 0])
            raise InvalidStateError(f"X0 row {i} already has |angle| >= fall_angle={fall:.4g} rad; start inside.")

    if isinstance(solver, RK4):
        n_steps = compiled.rk4_steps(t_final, dt)
        capacity = compiled.rk4_capacity(n_steps, save_every)
        grid = None
    else:
        grid = compiled.save_grid(t_final, dt * save_every if save == "all" else t_final)
        capacity = len(grid) + 1
    store = save == "all"
    if store:
        need = float(N) * capacity * (1 + n + m) * 8
        if need > memory_limit:
            raise InvalidInputError(
                f"save='all' would keep {N} runs x {capacity} samples x {1 + n + m} values "
                f"= {need / 1e9:.3g} GB, above memory_limit={memory_limit / 1e9:.3g} GB; use "
                "save='final', a larger save_every, fewer runs, or raise memory_limit."
            )
        T = np.full((N, capacity), np.nan)
        XS = np.full((N, capacity, n), np.nan)
        US = np.full((N, capacity, m), np.nan)
    else:
        T, XS, US = np.empty((1, 1)), np.empty((1, 1, n)), np.empty((1, 1, m))
    NS = np.zeros(N, dtype=np.int64)
    XF, UF, XDF = np.empty((N, n)), np.empty((N, m)), np.empty((N, n))
    IST = np.zeros((N, 5), dtype=np.int64)
    FST = np.zeros((N, 4))
    PEAK = np.zeros((N, n + m))
    fidx = np.asarray(fall_idx, dtype=np.int64)

    import numba

    if threads is not None and not (isinstance(threads, int) and 1 <= threads <= numba.config.NUMBA_NUM_THREADS):
        raise InvalidInputError(
            f"threads={threads!r} must be an integer in 1..{numba.config.NUMBA_NUM_THREADS} "
            "(numba's thread pool size, NUMBA_NUM_THREADS)."
        )
    mod = compiled.kernels(model)
    previous = numba.get_num_threads()
    started = time.perf_counter()
    try:
        if threads is not None:
            numba.set_num_threads(int(threads))
        with numba.parallel_chunksize(chunksize):
            if isinstance(solver, RK4):
                compiled._call(
                    mod,
                    compiled.kernel_name("rk4_batch", ctrl),
                    X,
                    P,
                    G,
                    ctrl.K,
                    ctrl.x_ref,
                    ctrl.u_ref,
                    float(dt),
                    int(n_steps),
                    int(save_every),
                    fidx,
                    fall,
                    store,
                    T,
                    XS,
                    US,
                    NS,
                    XF,
                    UF,
                    XDF,
                    IST,
                    FST,
                    PEAK,
                    True,
                )
            else:
                assert grid is not None and isinstance(solver, DOP853)
                compiled._call(
                    mod,
                    compiled.kernel_name("dop853_batch", ctrl),
                    X,
                    P,
                    G,
                    ctrl.K,
                    ctrl.x_ref,
                    ctrl.u_ref,
                    float(t_final),
                    grid,
                    float(solver.rtol),
                    float(solver.atol),
                    int(solver.max_steps),
                    fidx,
                    fall,
                    store,
                    T,
                    XS,
                    US,
                    NS,
                    XF,
                    UF,
                    XDF,
                    IST,
                    FST,
                    PEAK,
                    True,
                )
    finally:
        numba.set_num_threads(previous)
    wall = time.perf_counter() - started

    names = [p.name for p in model.parameters]
    radius = P[:, names.index("R")] if "R" in names else None
    meta: dict[str, Any] = {
        "model": type(model).__name__,
        "method": solver.name,
        "backend": "compiled",
        "controller": controller.describe() if hasattr(controller, "describe") else repr(controller),
        "dt": dt,
        "t_final": t_final,
        "fall_angle": fall,
        "save": save,
        "save_every": save_every,
        "threads": int(threads) if threads is not None else numba.get_num_threads(),
        "wall_time": wall,
        "params": P,
        "parameter_names": tuple(names),
        "gains": G if type(controller) is PD else None,
        "radius": None if radius is None else (radius if len(radius) > 1 else float(radius[0])),
    }
    if isinstance(solver, DOP853):
        meta.update(rtol=solver.rtol, atol=solver.atol)
    if isinstance(controller, StateFeedback):
        meta["controller"] = controller.describe()
    return BatchResult(
        status_code=IST[:, 0].astype(np.int8),
        t_end=FST[:, 0].copy(),
        x_final=XF,
        u_final=UF,
        xdot_final=XDF,
        peak_abs_x=np.ascontiguousarray(PEAK[:, :n]),
        peak_abs_u=np.ascontiguousarray(PEAK[:, n:]),
        energy_abs=FST[:, 1].copy(),
        energy_net=FST[:, 2].copy(),
        n_steps=IST[:, 1].copy(),
        n_rejected=IST[:, 2].copy(),
        n_fev=IST[:, 3].copy(),
        state_names=tuple(model.state_names),
        input_names=tuple(model.input_names),
        t=T if store else None,
        x=XS if store else None,
        u=US if store else None,
        n_saved=NS if store else None,
        reason_code=IST[:, 4].astype(np.int8),
        meta=meta,
    )
