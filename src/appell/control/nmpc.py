r"""Nonlinear model predictive control on the model's own equations (CasADi, compiled C, HPIPM).

:class:`NMPC` is a sampled-data controller: every ``1 / rate_hz`` seconds it measures the
state, solves a finite-horizon optimal control problem on the nonlinear model and applies the
first input, held until the next sample (a zero-order hold; the solvers call it once per
step with ``hold_input``). The problem, over ``horizon_s`` seconds in ``intervals`` shooting
intervals of length ``h``:

.. math::

    \min \sum_{k=0}^{N-1} \|x_k - x^*\|_Q^2 + \|u_k\|_R^2 + \|x_N - x^*\|_P^2
    \quad \text{s.t.}\quad x_{k+1} = F(x_k, u_k),\; x_0 = x(t),\; |u_{k,i}| \le M_i,\; |r_i(x_k)| \le W_i

* ``F`` is one RK4 interval of the model (:func:`appell.optimal.interval_integrator`) on the
  states that matter: the cyclic coordinates drop out of the right-hand side, so they are
  left out except the monitored ones (the unicycle keeps its six speeds, pitch, tilt and
  heading). ``F`` with its Jacobians is one function, generated as C, compiled once per model
  and cached on disk (:func:`appell.optimal.compiled.compiled_functions`), and evaluated at all
  ``N`` nodes in one call (``casadi.Function.map``).
* Multiple shooting, Gauss–Newton SQP: the quadratic program of each iteration keeps the
  stage structure and is solved by HPIPM (a Riccati-based interior point method, through
  CasADi's ``conic`` interface). Measured on the unicycle (N = 50), the condensed dense
  alternatives (DAQP, qpOASES, qrqp on 150 inputs) spend 5–10 ms in the condensing and the
  dense QP alone; HPIPM solves the sparse QP in about a millisecond.
* ``mode="rti"``: the real-time iteration — one SQP iteration per sample from the shifted
  previous solution (the linearization is one sample old, the feedback immediate).
  ``mode="converged"``: SQP iterations until the largest input step is below ``tol`` (or
  ``max_iter``).
* ``x*`` is the model's operating point (``reference``: its keywords, e.g. ``{"speed": 5.0}``)
  and ``P`` the cost-to-go of a five-second discrete Riccati recursion at it, so that the
  one-second horizon does not settle for slow convergence.

Each run records ``Solution.meta["nmpc"]``: the solve time of every control step
(``solve_time_s``), the SQP iterations per step, the QP statuses counted
(``status_counts``) and the settings.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.control.base import Controller
from appell.control.limits import limits_arrays
from appell.control.nmpc_reference import PlanReference, check_plan_fits, split_reference
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["MODES", "NMPC", "nmpc_factory"]

#: The schemes of :class:`NMPC`: one SQP iteration per sample, or iterations to convergence.
MODES = ("rti", "converged")

#: Largest number of shooting intervals (the QP grows linearly, the compile time does not).
MAX_INTERVALS = 400

_INF = 1e8  # what HPIPM takes for an absent bound


def _positive(name: str, value: Any, upper: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise InvalidInputError(f"NMPC {name}={value!r} is not a number; give a positive number.")
    v = float(value)
    if not (math.isfinite(v) and 0 < v <= upper):
        bound = f" at most {upper:g}" if math.isfinite(upper) else ""
        raise InvalidInputError(f"NMPC {name}={value!r} must be positive and finite{bound}.")
    return v


def _limits(model: Model, limits: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Torque limits, flywheel rate limits and their flags per input (:func:`limits_arrays`)."""
    if limits is None:
        return limits_arrays(model)
    if isinstance(limits, Mapping):
        unknown = [k for k in limits if k not in ("torque", "flywheel_rate")]
        if unknown:
            raise InvalidInputError(
                f"NMPC limits key {unknown[0]!r} is not known; give 'torque' (N m) and/or 'flywheel_rate' (rad/s)."
            )
        return limits_arrays(model, limits.get("torque"), limits.get("flywheel_rate"))
    return limits_arrays(model, limits)


class NMPC(Controller):
    """Nonlinear MPC of straight running or of a path (see the module docstring).

    Parameters
    ----------
    model : Model or None
        The model it controls (also given by :meth:`bind`, which ``simulate`` calls).
    horizon_s : float
        Prediction horizon (s).
    intervals : int
        Shooting intervals of the horizon (each ``horizon_s / intervals`` long).
    rate_hz : float
        Control rate: the problem is solved every ``1 / rate_hz`` s, the input held between.
        Runs should use a solver step that divides the period (1 ms at 50 Hz).
    limits : float, sequence or mapping, optional
        The constraints of the problem: torque limits, one value for every motor (N m), one per
        input, or ``{"torque": ..., "flywheel_rate": ...}`` (each as for
        :func:`~appell.control.limits.limits_arrays`; the flywheel speeds, rad/s, are bounded at
        the nodes 1..N through their linearization).
    mode : {"rti", "converged"}
        One SQP iteration per sample (real-time iteration) or iterations to convergence.
    reference : mapping or Plan, optional
        Operating-point keywords of the straight run to hold (the model's defaults), or a
        :class:`~appell.optimal.Plan` of this model to track: the reference of node ``k`` is
        the plan's state at ``t + k h`` (linear interpolation; the plan's time is the run's
        time) and its input the feed-forward (the cost is ``|u_k - u_plan|_R^2``); after the
        plan's end, its final straight running (the states held, the position carried on at
        the final velocity, the final input). The problem then keeps the position states.
    path, speed : Path and SpeedProfile, optional
        Track a path (:mod:`appell.motion.paths`) with its speed profile instead: the reference
        of node ``k`` is the straight run at the profile's speed, placed at the path's point
        ``s_ref(t + k h)`` with its heading (time-indexed position tracking; past the profile's
        end the path continues straight). The problem then keeps the position states too.
    weights : mapping, optional
        State weights by name (``Q = diag``), for the states the problem keeps; others take the
        defaults: ``1/0.02^2`` on angles, ``1/100^2`` on the flywheel rates, ``1`` on other rates.
    input_weight : float, optional
        ``R = input_weight * I``; default ``1 / M^2`` with ``M`` the smallest finite torque limit
        (``1/25`` without limits).
    substeps : int
        RK4 substeps per interval.
    max_iter : int
        SQP iterations per sample in ``"converged"`` mode.
    tol : float
        Convergence threshold of ``"converged"`` mode on the largest input step of an SQP
        iteration (N m; 0.01 N m is 0.2 % of a 5 N m limit).
    compile : bool
        Generate and compile C for the interval function (the default); ``False`` evaluates
        CasADi's virtual machine (no compiler needed, several times slower).
    """

    name = "NMPC"
    hold_input = True

    def __init__(
        self,
        model: Model | None = None,
        horizon_s: float = 1.0,
        intervals: int = 50,
        rate_hz: float = 50.0,
        limits: Any = None,
        mode: str = "rti",
        *,
        reference: Mapping[str, float] | Any = None,
        path: Any = None,
        speed: Any = None,
        weights: Mapping[str, float] | None = None,
        input_weight: float | None = None,
        substeps: int = 1,
        max_iter: int = 10,
        tol: float = 1e-2,
        compile: bool = True,
    ) -> None:
        self.horizon_s = _positive("horizon_s", horizon_s, 60.0)
        for name, value, top in (
            ("intervals", intervals, MAX_INTERVALS),
            ("substeps", substeps, 20),
            ("max_iter", max_iter, 1000),
        ):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or not 1 <= value <= top:
                raise InvalidInputError(f"NMPC {name}={value!r} must be a whole number from 1 to {top}.")
        self.intervals = int(intervals)
        self.substeps = int(substeps)
        self.max_iter = int(max_iter)
        self.rate_hz = _positive("rate_hz", rate_hz, 1e5)
        if mode not in MODES:
            raise InvalidInputError(f"NMPC mode={mode!r} is not one of {', '.join(map(repr, MODES))}.")
        self.mode = mode
        self.limits = limits
        self.plan, reference = split_reference(reference, path)
        self.reference = dict(reference or {})
        if (path is None) != (speed is None):
            raise InvalidInputError("NMPC: give a path with its speed profile (path=..., speed=...), or neither.")
        if path is not None and reference:
            raise InvalidInputError("NMPC: a path sets the speed (its profile); leave reference out with a path.")
        self.path = path
        self.speed = speed
        self.weights = {str(k): _positive(f"weight {k}", v) for k, v in (weights or {}).items()}
        self.input_weight = None if input_weight is None else _positive("input_weight", input_weight)
        self.tol = _positive("tol", tol)
        self.compile = bool(compile)
        self.model: Model | None = None
        if model is not None:
            self._design(model)

    # ------------------------------------------------------------------ design
    def _options(self) -> dict[str, Any]:
        return {
            "horizon_s": self.horizon_s,
            "intervals": self.intervals,
            "rate_hz": self.rate_hz,
            "limits": self.limits,
            "mode": self.mode,
            "reference": self.plan if self.plan is not None else self.reference,
            "path": self.path,
            "speed": self.speed,
            "weights": self.weights,
            "input_weight": self.input_weight,
            "substeps": self.substeps,
            "max_iter": self.max_iter,
            "tol": self.tol,
            "compile": self.compile,
        }

    def bind(self, model: Model) -> NMPC:
        """A fresh controller for ``model`` (its own run memory; the compiled functions are shared)."""
        out = NMPC(None, **self._options())
        if self.model is model:
            out.__dict__.update({k: v for k, v in self.__dict__.items() if k.startswith("_d_")})
            out.model = model
        else:
            out._design(model)
        out._reset()
        return out

    def _design(self, model: Model) -> None:
        from appell.optimal import import_casadi

        ca = import_casadi()
        names = tuple(model.state_names)
        torque, rate_limit, rate_flag = _limits(model, self.limits)
        cyclic = set(model.cyclic_coordinates)
        monitored = set(model.reported_states())
        tracked: set[str] = set()
        if self.path is not None:
            from appell.motion.trim import turn_spec

            spec = turn_spec(model)
            tracked = {spec.heading, *spec.position}
            self._d_spec = spec
        if self.plan is not None:
            from appell.motion.trim import turn_spec

            check_plan_fits(model, self.plan)
            spec = turn_spec(model)
            tracked = {spec.heading, *spec.position}
            self._d_spec = spec
        keep = [i for i, n in enumerate(names) if n not in cyclic or n in monitored or n in tracked]
        kept = tuple(names[i] for i in keep)
        unknown = [k for k in self.weights if k not in kept]
        if unknown:
            raise InvalidInputError(
                f"NMPC weight {unknown[0]!r} is not a state of the problem; valid: {', '.join(kept)}."
            )
        if self.plan is not None:  # linearized at the plan's start (straight running)
            x_ref_full = np.asarray(self.plan.x[0], dtype=float)
        elif self.path is None:
            x_ref_full = model.operating_point(**self.reference)
        else:
            x_ref_full = _rest_at(model, self.speed.v_start)
        N, nx, nu = self.intervals, len(keep), model.n_inputs
        h = self.horizon_s / N
        fj = _interval_jacobians(model, keep, x_ref_full, h, self.substeps, self.compile)
        q = self._state_weights(model, keep, x_ref_full)
        finite = torque[np.isfinite(torque)]
        rw = (
            self.input_weight
            if self.input_weight is not None
            else 1.0 / (float(finite.min()) ** 2 if len(finite) else 25.0)
        )
        R = np.full(nu, rw)
        # the terminal cost: the cost-to-go of a Riccati recursion over 5 s at the reference
        xr = x_ref_full[keep]
        u_lin = np.asarray(self.plan.u[0], dtype=float) if self.plan is not None else np.zeros(nu)
        _, A, B = (np.asarray(v) for v in fj(xr, u_lin, model.p))
        P = _riccati(A, B, np.diag(q), np.diag(R), max(1, int(round(5.0 / h))))
        self._d_keep = keep
        self._d_xfill = x_ref_full  # the cyclic states' values the interval function fills in
        self._d_kept = kept
        self._d_xref = xr
        self._d_fj = fj
        self._d_map = fj.map(N)
        self._d_q = q
        self._d_R = R
        self._d_P = P
        self._d_torque = torque
        rated = [i for i in range(nu) if rate_flag[i] > 0.5]
        self._d_rate_limit = rate_limit[rated]
        self._d_rates = _flywheel_rates(model, keep, x_ref_full, rated, N)
        self._d_qp = _StagewiseQP(ca, N, nx, nu, q, R, P, len(rated))
        self._d_h = h
        self._d_table = None if self.path is None else _ReferenceTable(model, self.path, self.speed, keep, self._d_spec)
        self._d_plan = None if self.plan is None else PlanReference(model, self.plan, keep, self._d_spec)
        self.torque_limits = torque
        self.model = model

    def _state_weights(self, model: Model, keep: list[int], x_ref: np.ndarray) -> np.ndarray:
        names = tuple(model.state_names)
        flywheel = _flywheel_speeds(model, x_ref)
        out = []
        for i in keep:
            n = names[i]
            if n in self.weights:
                out.append(self.weights[n])
            elif (self.path is not None or self.plan is not None) and n in self._d_spec.position:
                out.append(1.0 / 0.05**2)
            elif self.path is not None and n == self._d_spec.lean:
                out.append(1.0 / 0.2**2)  # a turn leans: the lean follows the path, not zero
            elif n in model.angle_states:
                out.append(1.0 / 0.02**2)
            elif n in flywheel:
                out.append(1.0 / 100.0**2)
            else:
                out.append(1.0)
        return np.asarray(out, dtype=float)

    # ------------------------------------------------------------------ run memory
    def _reset(self) -> None:
        N, nx, nu = self.intervals, len(self._d_keep), self.model.n_inputs if self.model else 0
        self._S = np.zeros((nx, N + 1))
        self._U = np.zeros((nu, N))
        self._started = False
        self._next_sample = 0
        self._t0 = 0.0
        self._last_t = -math.inf
        self._held = np.zeros(nu)
        self._sample_time = 0.0
        self._log_t: list[float] = []
        self._log_u: list[np.ndarray] = []
        self._times: list[float] = []
        self._iters: list[int] = []
        self._status: Counter[str] = Counter()

    def _require(self) -> None:
        if self.model is None:
            raise InvalidInputError("this NMPC is not bound to a model: give NMPC(model, ...) or call bind(model).")

    # ------------------------------------------------------------------ the law
    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The held input at time ``t``; a new solve at each sample time.

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units.
        """
        self._require()
        t = float(t)
        period = 1.0 / self.rate_hz
        if t < self._last_t - 1e-12 and self._log_t:
            # asked again for an earlier time (the solvers read the inputs of the saved samples
            # after the run): what was applied then, not a new solve
            k = int(np.searchsorted(self._log_t, t + 1e-9 * period, side="right")) - 1
            return self._log_u[max(k, 0)].copy()
        self._last_t = t
        if not self._started:
            self._t0, self._started, self._next_sample = t, True, 0
        if t >= self._t0 + self._next_sample * period - 1e-9 * period:
            self._sample_time = t
            self._held = self._sample(np.asarray(x, dtype=float))
            self._log_t.append(t)
            self._log_u.append(self._held.copy())
            self._next_sample = int(math.floor((t - self._t0) / period + 1e-9)) + 1
        return self._held.copy()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The first input of the converged problem from the state(s) ``x`` (no run memory touched)."""
        self._require()
        X = np.asarray(x, dtype=float)
        rows = np.atleast_2d(X)
        out = []
        for row in rows:
            S, U = self._cold(row[self._d_keep])
            S, U, _, _ = self._sqp(
                row[self._d_keep], S, U, self.max_iter, self._reference(0.0), self._input_reference(0.0)
            )
            out.append(np.clip(U[:, 0], -self._d_torque, self._d_torque))
        arr = np.asarray(out)
        return arr[0] if X.ndim == 1 else arr

    def _reference(self, t: float) -> np.ndarray:
        """The reference of the nodes ``t + k h``, shape ``(nx, N + 1)``."""
        if self._d_plan is not None:
            return self._d_plan.states(t + self._d_h * np.arange(self.intervals + 1))
        if self._d_table is None:
            return np.repeat(self._d_xref[:, None], self.intervals + 1, axis=1)
        return np.asarray(self._d_table(t + self._d_h * np.arange(self.intervals + 1)))

    def _input_reference(self, t: float) -> np.ndarray | None:
        """The plan's feed-forward over the intervals ``[t + k h, t + (k + 1) h)``, ``(nu, N)``; None without a plan."""
        if self._d_plan is None:
            return None
        return self._d_plan.inputs(t + self._d_h * (np.arange(self.intervals) + 0.5))

    def _cold(self, xr: np.ndarray, t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        nu = len(self._d_R)
        # the reference run as the first guess, starting from the measured state
        S = self._reference(t)
        S[:, 0] = xr
        u_ref = self._input_reference(t)
        return S, (np.zeros((nu, self.intervals)) if u_ref is None else u_ref)

    def _sample(self, x: np.ndarray) -> np.ndarray:
        xr = x[self._d_keep]
        if not np.all(np.isfinite(xr)):
            self._status["non-finite state"] += 1
            return self._held
        t = self._sample_time
        if not self._log_t:
            self._S, self._U = self._cold(xr, t)
        started = time.perf_counter()
        iters = 1 if self.mode == "rti" else self.max_iter
        S, U, n_iter, status = self._sqp(xr, self._S, self._U, iters, self._reference(t), self._input_reference(t))
        self._times.append(time.perf_counter() - started)
        self._iters.append(n_iter)
        self._status[status] += 1
        if status == "failed":  # keep the previous plan, shifted
            S, U = self._S, self._U
        u = np.clip(U[:, 0], -self._d_torque, self._d_torque)
        # shift by the samples until the next solve (one interval at rate = intervals / horizon)
        shift = max(0, round((1.0 / self.rate_hz) / (self.horizon_s / self.intervals)))
        self._S, self._U = _shift(S, U, shift)
        return u

    def _sqp(
        self,
        xr: np.ndarray,
        S: np.ndarray,
        U: np.ndarray,
        iters: int,
        ref: np.ndarray,
        u_ref: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, int, str]:
        """Gauss–Newton SQP iterations from the guess ``(S, U)`` with ``x_0 = xr``."""
        status = "success"
        assert self.model is not None
        p = self.model.p
        n = 0
        for n in range(1, iters + 1):
            nxt, A, B = self._d_map(S[:, :-1], U, p)
            rates = None
            if self._d_rates is not None:
                r, J = self._d_rates(S, p)
                rates = (np.asarray(r), np.asarray(J), self._d_rate_limit)
            ok, dS, dU, code = self._d_qp.solve(
                np.asarray(A),
                np.asarray(B),
                np.asarray(nxt) - S[:, 1:],
                S - ref,
                U,
                xr - S[:, 0],
                self._d_torque,
                rates,
                u_ref,
            )
            if not ok:
                return S, U, n, "failed"
            if code != "success":
                status = code
            S, U = S + dS, U + dU
            if np.max(np.abs(dU)) < self.tol:
                break
        return S, U, n, status

    # ------------------------------------------------------------------ reporting
    def run_meta(self) -> dict[str, Any] | None:
        """``{"nmpc": {...}}`` for ``Solution.meta``: solve times, iterations, statuses, settings."""
        if self.model is None:
            return None
        times = np.asarray(self._times)
        return {
            "nmpc": {
                "solve_time_s": [float(v) for v in times],
                "median_solve_time_s": float(np.median(times)) if len(times) else None,
                "p99_solve_time_s": float(np.percentile(times, 99)) if len(times) else None,
                "iterations": [int(v) for v in self._iters],
                "status_counts": dict(self._status),
                "mode": self.mode,
                "rate_hz": self.rate_hz,
                "horizon_s": self.horizon_s,
                "intervals": self.intervals,
                "qp_solver": "hpipm",
                "compiled": self.compile,
                "torque_limit": [float(v) if np.isfinite(v) else None for v in self._d_torque],
            }
        }

    def describe(self) -> str:
        """One-line description."""
        return (
            f"NMPC({self.mode}, horizon {self.horizon_s:g} s, {self.intervals} intervals, {self.rate_hz:g} Hz, "
            f"limits={self.limits})"
        )


def _rest_at(model: Model, v: float) -> np.ndarray:
    """The straight run at speed ``v`` (the model's operating point with only its speed set)."""
    return np.asarray(model.operating_point(speed=float(v)), dtype=float)


class _ReferenceTable:
    """Node references of path tracking: the straight run at ``v_ref(t)`` placed on the path at ``s_ref(t)``."""

    def __init__(self, model: Model, path: Any, speed: Any, keep: list[int], spec: Any) -> None:
        names = tuple(model.state_names)
        dt = 0.01
        T = float(speed.duration)
        tt = np.arange(0.0, T + dt, dt)
        s_ref = np.asarray(speed.s_at(tt), dtype=float)
        v_ref = np.asarray(speed.speed(s_ref), dtype=float)
        px, py, ph, _ = (np.asarray(a, dtype=float) for a in path.evaluate(np.clip(s_ref, 0.0, path.length)))
        self.t, self.px, self.py, self.ph, self.v = tt, px, py, np.unwrap(ph), v_ref
        self.T, self.v_end = T, float(speed.v_end)
        # the straight run at a grid of speeds, interpolated (its rates scale with the speed)
        self.v_grid = np.linspace(0.0, max(float(np.max(v_ref)), self.v_end, 1e-3), 9)
        self.rest = np.stack([_rest_at(model, v)[keep] for v in self.v_grid], axis=0)
        kept = [names[i] for i in keep]
        self.i_x, self.i_y = kept.index(spec.position[0]), kept.index(spec.position[1])
        self.i_h = kept.index(spec.heading)

    def __call__(self, times: np.ndarray) -> np.ndarray:
        t = np.asarray(times, dtype=float)
        inside = np.clip(t, 0.0, self.T)
        x = np.interp(inside, self.t, self.px)
        y = np.interp(inside, self.t, self.py)
        h = np.interp(inside, self.t, self.ph)
        v = np.interp(inside, self.t, self.v)
        past = t > self.T  # after the profile: straight on along the end tangent at the end speed
        extra = (t - self.T) * self.v_end
        x = np.where(past, self.px[-1] + extra * math.cos(self.ph[-1]), x)
        y = np.where(past, self.py[-1] + extra * math.sin(self.ph[-1]), y)
        v = np.where(past, self.v_end, v)
        out = np.stack([np.interp(v, self.v_grid, self.rest[:, j]) for j in range(self.rest.shape[1])], axis=0)
        out[self.i_x], out[self.i_y], out[self.i_h] = x, y, h
        return out


def _shift(S: np.ndarray, U: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    if k <= 0:
        return S.copy(), U.copy()
    k = min(k, U.shape[1])
    S = np.concatenate([S[:, k:], np.repeat(S[:, -1:], k, axis=1)], axis=1)
    U = np.concatenate([U[:, k:], np.repeat(U[:, -1:], k, axis=1)], axis=1)
    return S, U


def _riccati(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, steps: int) -> np.ndarray:
    """The cost-to-go ``P`` of ``steps`` backward Riccati steps from ``Q`` (finite: no stabilizability needed)."""
    P = Q.copy()
    for _ in range(steps):
        BP = B.T @ P
        K = np.linalg.solve(R + BP @ B, BP @ A)
        P = Q + A.T @ P @ (A - B @ K)
        P = 0.5 * (P + P.T)
    return P


def _flywheel_speeds(model: Model, x_ref: np.ndarray) -> set[str]:
    """The pseudo-velocities that are the motors' flywheel speeds (the rates of ``motor_coordinates``)."""
    from appell.control.limits import motor_coordinates

    coords = motor_coordinates(model)
    if not coords:
        return set()
    names = tuple(model.state_names)
    A, _ = model.jacobian(x_ref, np.zeros(model.n_inputs))
    out = set()
    sigma = [names.index(s) for s in model.sigma_names]
    for c in coords.values():
        row = np.abs(A[names.index(c), sigma])
        if row.max() > 0:
            out.add(model.sigma_names[int(np.argmax(row))])
    return out


def _interval_jacobians(
    model: Model, keep: list[int], x_fill: np.ndarray, h: float, substeps: int, compile: bool
) -> Any:
    """``FJ(x, u, p) -> (x_next, dx_next/dx, dx_next/du)`` on the kept states, compiled C by default."""
    from appell.optimal import import_casadi, interval_integrator

    ca = import_casadi()
    F = interval_integrator(model, h, substeps)
    nx = len(keep)
    xr = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", model.n_inputs)
    p = ca.SX.sym("p", len(model.p))
    full = ca.SX(model.n_states, 1)
    # the states left out are cyclic: the right-hand side does not read them, so any value does
    for i in range(model.n_states):
        full[i] = float(x_fill[i])
    for k, i in enumerate(keep):
        full[i] = xr[k]
    nxt = F(full, u, p)[keep]
    fj = ca.Function(
        "nmpc_fj",
        [xr, u, p],
        [ca.cse(nxt), ca.cse(ca.jacobian(nxt, xr)), ca.cse(ca.jacobian(nxt, u))],
        ["x", "u", "p"],
        ["x_next", "A", "B"],
    )
    if not compile:
        return fj
    from appell.optimal.compiled import compiled_functions

    return compiled_functions([fj], f"nmpc-{model.name}")["nmpc_fj"]


def _flywheel_rates(model: Model, keep: list[int], x_fill: np.ndarray, rated: list[int], N: int) -> Any:
    """``(r, dr/dx)`` at the ``N + 1`` nodes: the rates of the rate-limited motors' flywheels (eq. 19)."""
    if not rated:
        return None
    from appell.control.limits import motor_coordinates
    from appell.optimal import casadi_rhs, import_casadi

    ca = import_casadi()
    coords = motor_coordinates(model)
    names = tuple(model.state_names)
    xr = ca.SX.sym("x", len(keep))
    p = ca.SX.sym("p", len(model.p))
    full = ca.SX(model.n_states, 1)
    for i in range(model.n_states):
        full[i] = float(x_fill[i])
    for k, i in enumerate(keep):
        full[i] = xr[k]
    # q' = W(q) sigma does not depend on the inputs
    xdot = casadi_rhs(model)(full, ca.DM.zeros(model.n_inputs), p)
    r = ca.vertcat(*[xdot[names.index(coords[model.input_names[i]])] for i in rated])
    return ca.Function("nmpc_rates", [xr, p], [r, ca.jacobian(r, xr)]).map(N + 1)


class _StagewiseQP:
    """The Gauss–Newton QP of multiple shooting in stage order, solved by HPIPM.

    Variables ``[dx_0, du_0, dx_1, du_1, ..., dx_N]``; constraints ``A_k dx_k + B_k du_k - dx_{k+1}
    = -c_k`` (the gaps ``c_k = F(s_k, u_k) - s_{k+1}``); ``dx_0`` fixed to the measured state's
    deviation; box bounds on the inputs.
    """

    def __init__(
        self, ca: Any, N: int, nx: int, nu: int, q: np.ndarray, R: np.ndarray, P: np.ndarray, nr: int = 0
    ) -> None:
        import scipy.sparse as sp

        self.ca, self.N, self.nx, self.nu, self.nr = ca, N, nx, nu, nr
        stride = nx + nu
        self.ix = np.array([k * stride + np.arange(nx) for k in range(N + 1)])
        self.iu = np.array([k * stride + nx + np.arange(nu) for k in range(N)])
        nv = (N + 1) * nx + N * nu
        self.nv = nv
        # rows in HPIPM's order [gap_0, gap_1, rate_1, ..., gap_{N-1}, rate_{N-1}, rate_N]: the
        # flywheel rates of node k (k >= 1; node 0 is the measured state) follow gap_k
        gap_at, rate_at, off = [], [0], 0
        for k in range(N):
            gap_at.append(off)
            off += nx
            if k >= 1:
                rate_at.append(off)
                off += nr
        rate_at.append(off)
        n_rows = off + nr
        self.gap_rows = np.concatenate([g + np.arange(nx) for g in gap_at])
        self.rate_rows = np.concatenate([rate_at[k] + np.arange(nr) for k in range(1, N + 1)]) if nr else None
        rows, cols = [], []
        for k in range(N):
            for i in range(nx):
                rows += [gap_at[k] + i] * (stride + 1)
                cols += [*self.ix[k], *self.iu[k], self.ix[k + 1][i]]
        for k in range(1, N + 1):
            for j in range(nr):
                rows += [rate_at[k] + j] * nx
                cols += list(self.ix[k])
        a = sp.csc_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=(n_rows, nv))
        a.sort_indices()
        # where each entry (in the order above) lands among the CSC nonzeros
        self.a_perm = np.empty(len(rows), dtype=np.int64)
        self.a_perm[a.data.astype(np.int64) - 1] = np.arange(len(rows))
        self.n_rows = n_rows
        self.a_sp = ca.Sparsity(n_rows, nv, a.indptr.tolist(), a.indices.tolist())
        H = np.zeros((nv, nv))
        for k in range(N):
            H[np.ix_(self.ix[k], self.ix[k])] = np.diag(q)
            H[np.ix_(self.iu[k], self.iu[k])] = np.diag(R)
        H[np.ix_(self.ix[N], self.ix[N])] = P
        Hs = sp.csc_matrix(H)
        Hs.sort_indices()
        self.h_sp = ca.Sparsity(nv, nv, Hs.indptr.tolist(), Hs.indices.tolist())
        self.H = ca.DM(self.h_sp, Hs.data)
        self.Hdense = H
        self.q, self.R, self.P = q, R, P
        self.solver = ca.conic(
            "nmpc_qp",
            "hpipm",
            {"h": self.h_sp, "a": self.a_sp},
            {
                "N": N,
                "nx": [nx] * (N + 1),
                "nu": [nu] * N + [0],
                "ng": [0] + [nr] * N,
                "inf": _INF,
                "error_on_fail": False,
                "hpipm": {"iter_max": 30, "mode": "speed_abs"},
            },
        )
        self.minus_one = -np.ones((N, nx, 1))

    def solve(
        self,
        A: np.ndarray,
        B: np.ndarray,
        gaps: np.ndarray,
        dev: np.ndarray,
        U: np.ndarray,
        dx0: np.ndarray,
        torque: np.ndarray,
        rates: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        u_ref: np.ndarray | None = None,
    ) -> tuple[bool, np.ndarray, np.ndarray, str]:
        """One QP: ``(ok, dS, dU, status)``.

        Parameters
        ----------
        A, B : ndarray
            ``nx x (N nx)`` and ``nx x (N nu)``: the interval Jacobians side by side.
        gaps : ndarray
            ``nx x N``: ``F(s_k, u_k) - s_{k+1}``.
        dev : ndarray
            ``nx x (N + 1)``: ``s_k - x*``.
        U : ndarray
            ``nu x N``: the inputs of the guess.
        dx0 : ndarray
            The measured state minus ``s_0``.
        torque : ndarray
            Torque limits (``inf`` where none).
        rates : tuple, optional
            ``(r, J, limit)``: the flywheel rates ``nr x (N + 1)`` at the nodes, their Jacobians
            ``nr x ((N + 1) nx)`` and the limits ``(nr,)``; ``|r + J dx| <= limit`` at nodes 1..N.
        u_ref : ndarray, optional
            ``nu x N``: the feed-forward the inputs are weighed against (zero when absent).
        """
        N, nx, nu = self.N, self.nx, self.nu
        blocks = np.concatenate(
            [A.reshape(nx, N, nx).transpose(1, 0, 2), B.reshape(nx, N, nu).transpose(1, 0, 2), self.minus_one], axis=2
        )
        values = np.empty(self.a_perm.shape[0])
        lba = np.empty(self.n_rows)
        uba = np.empty(self.n_rows)
        lba[self.gap_rows] = uba[self.gap_rows] = -gaps.T.ravel()
        if self.nr:
            assert rates is not None and self.rate_rows is not None
            r, J, limit = rates
            C = J.reshape(self.nr, N + 1, nx).transpose(1, 0, 2)[1:]
            values[self.a_perm] = np.concatenate([blocks.ravel(), C.ravel()])
            lba[self.rate_rows] = (-limit[None, :] - r[:, 1:].T).ravel()
            uba[self.rate_rows] = (limit[None, :] - r[:, 1:].T).ravel()
        else:
            values[self.a_perm] = blocks.ravel()
        g = np.zeros(self.nv)
        g[self.ix[:N].ravel()] = (self.q[None, :] * dev[:, :N].T).ravel()
        g[self.ix[N]] = self.P @ dev[:, N]
        du_ref = U if u_ref is None else U - u_ref
        g[self.iu.ravel()] = (self.R[None, :] * du_ref.T).ravel()
        lbx = np.full(self.nv, -_INF)
        ubx = np.full(self.nv, _INF)
        lbx[self.ix[0]] = ubx[self.ix[0]] = dx0
        lim = np.where(np.isfinite(torque), torque, _INF)
        lbx[self.iu.ravel()] = (-lim[None, :] - U.T).ravel()
        ubx[self.iu.ravel()] = (lim[None, :] - U.T).ravel()
        sol = self.solver(h=self.H, g=g, a=self.ca.DM(self.a_sp, values), lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        z = np.asarray(sol["x"]).ravel()
        stats = self.solver.stats()
        if not np.all(np.isfinite(z)):
            return False, np.zeros(0), np.zeros(0), "failed"
        code = "success" if stats.get("success", False) else str(stats.get("return_status", "failed"))
        return True, z[self.ix].T, z[self.iu].T, code


def nmpc_factory(model: Any, gains: tuple[float, ...] | None) -> NMPC:
    """``[controller] type = "nmpc"`` through the registry: the NMPC with its defaults.

    Parameters
    ----------
    model : Model
        The model.
    gains : tuple or None
        Must be ``None``: the NMPC has weights, not gains.
    """
    if gains is not None:
        raise InvalidInputError(
            "the NMPC takes no gains; leave gains out (its options are horizon_s, intervals, rate_hz, mode)."
        )
    return NMPC(model)
