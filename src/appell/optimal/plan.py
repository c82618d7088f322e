"""Optimal maneuvers by multiple shooting: :func:`plan` and its :class:`Plan` (issue #25, item 2).

The nonlinear program. The horizon is cut into ``N`` intervals with a constant input over
each; the states at the ``N + 1`` nodes and the ``N`` inputs are the decision variables (and
the duration ``T`` for a free-time objective). The dynamics enter as ``N`` calls of ONE
interval function (RK4 substeps of :func:`appell.optimal.bridge.casadi_rhs`, mapped over the
intervals), so CasADi differentiates a small graph exactly and IPOPT (bundled with CasADi)
gets exact first and second derivatives. Limits are bounds on the variables (torques, lean
and fall angles) and, for flywheel speeds, on the coordinate's rate at each node; the end
conditions are bounds on the last node. The objective is ``w_T T + w_E sum_k |u_k|^2 h``.

When IPOPT fails, :func:`plan` solves the elastic problem (the end conditions relaxed by
slacks whose sum is minimised under the same limits) and raises
:class:`PlanInfeasibleError` naming the end conditions that cannot be met, how close the
limits let the maneuver come, and the limits that bind (those at their bound over the
horizon) — never a traceback.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError
from appell.optimal.problem import Problem, ResolvedProblem

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.simulate.solution import Solution

__all__ = ["Plan", "PlanInfeasibleError", "plan"]

#: IPOPT's statuses that are a solution.
_SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: A limit counts as binding over an interval when within this fraction of it.
_AT_LIMIT = 0.99


class PlanInfeasibleError(InvalidInputError):
    """The problem has no solution under its limits (the message says which constraint binds)."""


@dataclass
class Plan:
    """An optimal maneuver: the trajectory, its inputs, its objective and the solver's account.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Times of the RK4 substeps (s), ``K = intervals * substeps + 1``.
    x : ndarray, shape (K, n)
        States along the plan, integrated from the nodes by the model's own ``rhs``.
    u : ndarray, shape (K, m)
        The input held from each time on (constant over each interval; the last repeats).
    objective : float
        The optimal value of the objective.
    objective_name : str
        ``"effort"``, ``"time"`` or ``"weighted"``.
    status : str
        IPOPT's return status.
    intervals, substeps : int
        The discretisation.
    stats : dict
        ``iterations``, ``cpu_time_s`` (build and solve, CPU seconds of this process),
        ``solve_cpu_time_s``, ``wall_time_s``, ``solver``.
    state_names, input_names : tuple of str
    limits : dict
        The limits it was planned under (JSON-ready).
    meta : dict
        Model name and parameters.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    objective: float
    objective_name: str
    status: str
    intervals: int
    substeps: int
    stats: dict[str, Any]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    limits: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def t_final(self) -> float:
        """The plan's duration (s)."""
        return float(self.t[-1])

    @property
    def interval(self) -> float:
        """Length of one shooting interval (s)."""
        return self.t_final / self.intervals

    @property
    def u_intervals(self) -> np.ndarray:
        """The input of each interval, shape ``(intervals, m)``."""
        return self.u[: -1 : self.substeps]

    def __getitem__(self, name: str) -> np.ndarray:
        """Column by name: ``t``, a state or an input."""
        if name == "t":
            return self.t
        if name in self.state_names:
            return self.x[:, self.state_names.index(name)]
        if name in self.input_names:
            return self.u[:, self.input_names.index(name)]
        raise KeyError(
            f"{name!r} is not a column of this plan; available: t, {', '.join(self.state_names + self.input_names)}"
        )

    def to_solution(self) -> Solution:
        """The plan as a :class:`~appell.simulate.Solution` (``meta["plan"]`` holds the rest)."""
        from appell.simulate.solution import Solution

        meta = dict(self.meta)
        meta["plan"] = {
            "objective": self.objective,
            "objective_name": self.objective_name,
            "status": self.status,
            "intervals": self.intervals,
            "substeps": self.substeps,
            "stats": self.stats,
            "limits": self.limits,
        }
        return Solution(
            t=self.t.copy(),
            x=self.x.copy(),
            u=self.u.copy(),
            status="finished",
            message=f"optimal plan ({self.objective_name}, IPOPT: {self.status})",
            state_names=self.state_names,
            input_names=self.input_names,
            meta=meta,
        )

    @classmethod
    def from_solution(cls, sol: Solution) -> Plan:
        """The plan a :meth:`to_solution` (e.g. ``Solution.load("plan.npz")``) holds.

        Parameters
        ----------
        sol : Solution
            A solution written from a plan.

        Raises
        ------
        InvalidInputError
            A solution that is not a plan (no ``meta["plan"]``, or a grid that does not fit it).
        """
        info = sol.meta.get("plan")
        if not isinstance(info, dict) or not {"intervals", "substeps", "objective"} <= set(info):
            raise InvalidInputError(
                "this solution is not a plan (its metadata has no 'plan' entry); give the plan.npz of `appell plan`."
            )
        intervals, substeps = int(info["intervals"]), int(info["substeps"])
        if len(sol.t) != intervals * substeps + 1:
            raise InvalidInputError(
                f"the plan says {intervals} intervals of {substeps} substeps, but it has {len(sol.t)} samples, "
                f"not {intervals * substeps + 1}; the file is damaged."
            )
        meta = {k: v for k, v in sol.meta.items() if k not in ("plan", "derived")}
        return cls(
            t=np.asarray(sol.t, float),
            x=np.asarray(sol.x, float),
            u=np.asarray(sol.u, float),
            objective=float(info["objective"]),
            objective_name=str(info.get("objective_name", "effort")),
            status=str(info.get("status", "")),
            intervals=intervals,
            substeps=substeps,
            stats=dict(info.get("stats", {})),
            state_names=tuple(sol.state_names),
            input_names=tuple(sol.input_names),
            limits=dict(info.get("limits", {})),
            meta=meta,
        )

    def summary(self) -> dict[str, Any]:
        """Objective, status, duration, peak inputs and the solver's statistics (JSON-ready)."""
        return {
            "objective_name": self.objective_name,
            "objective": self.objective,
            "status": self.status,
            "t_final": self.t_final,
            "intervals": self.intervals,
            "substeps": self.substeps,
            "peak_inputs": {n: float(np.max(np.abs(self[n]))) for n in self.input_names},
            "limits": self.limits,
            **{k: v for k, v in self.stats.items()},
        }


def _interval_function(model: Model, problem: Problem, steps: int) -> Any:
    """``F(x, u, p, T) -> (x_next, x_inner)`` over one interval of ``T / N``: ONE function, mapped N times.

    ``x_inner`` holds the states after each substep but the last (``n x (steps - 1)``), so
    that state limits hold between the nodes too, not only at them.
    """
    from appell.optimal.bridge import casadi_rhs, import_casadi, interval_integrator

    ca = import_casadi()

    n, m = model.n_states, model.n_inputs
    n_p = len(model.parameters)
    X, U, P, T = ca.MX.sym("x", n), ca.MX.sym("u", m), ca.MX.sym("p", n_p), ca.MX.sym("T")
    inner = []
    x = X
    if not problem.free_time:  # the bridge's integrator over one substep of the fixed interval
        step = interval_integrator(model, problem.t_final / (problem.intervals * steps), 1)
        for _ in range(steps):
            x = step(x, U, P)
            inner.append(x)
    else:  # the duration is a variable: the same RK4 on the bridge's rhs with h = T / (N steps)
        f = casadi_rhs(model)
        h = T / (problem.intervals * steps)
        for _ in range(steps):
            k1 = f(x, U, P)
            k2 = f(x + h / 2 * k1, U, P)
            k3 = f(x + h / 2 * k2, U, P)
            k4 = f(x + h * k3, U, P)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            inner.append(x)
    x_inner = ca.horzcat(*inner[:-1]) if steps > 1 else ca.MX(n, 0)
    return ca.Function("interval", [X, U, P, T], [x, x_inner])


@dataclass
class _Program:
    """The nonlinear program of one problem: its symbols, bounds and guess."""

    solver: Any
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    x0: np.ndarray
    n_end_slacks: int = 0


def _layout(model: Model, problem: Problem) -> tuple[int, int, int]:
    return model.n_states, model.n_inputs, problem.intervals


def _guess(model: Model, problem: Problem, rp: ResolvedProblem) -> np.ndarray:
    """Nodes of the initial guess: the start's steady motion, bent smoothly into the end's fixed states."""
    n, m, N = _layout(model, problem)
    s = np.linspace(0.0, 1.0, N + 1)
    blend = 3 * s**2 - 2 * s**3
    T = problem.t_final
    try:
        speed = rp.speed
        kw = {"speed": speed} if speed is not None else {}
        steady = np.array([model.operating_point(**kw, t=T * si) for si in s])  # type: ignore[call-arg]
    except TypeError:  # an operating point without time: hold the start
        steady = np.tile(rp.x_start, (N + 1, 1))
    X = steady.copy()
    for i in range(n):
        if i in rp.end:
            X[:, i] = rp.x_start[i] + (rp.end[i] - rp.x_start[i]) * blend
        elif not np.isfinite(steady[0, i]):
            X[:, i] = rp.x_start[i]
        else:  # the steady motion from the start's own value (a start placed elsewhere, x_G = -1.7)
            X[:, i] += rp.x_start[i] - steady[0, i]
    return np.concatenate([X.T.ravel(order="F"), np.zeros(m * N)])


def _build(model: Model, problem: Problem, rp: ResolvedProblem, *, elastic: bool = False) -> _Program:
    from appell.optimal.bridge import casadi_rhs, import_casadi

    ca = import_casadi()

    n, m, N = _layout(model, problem)
    F = _interval_function(model, problem, problem.substeps).map(N)
    p = np.array([model.params[q.name] for q in model.parameters])
    Xs, Us = ca.MX.sym("X", n, N + 1), ca.MX.sym("U", m, N)
    w = [ca.vec(Xs), ca.vec(Us)]
    T: Any = problem.t_final
    if problem.free_time:
        T = ca.MX.sym("T")
        w.append(T)
    P = ca.repmat(ca.DM(p), 1, N)
    x_next, x_inner = F(Xs[:, :N], Us, P, ca.repmat(T, 1, N))
    g = [ca.vec(x_next - Xs[:, 1:])]
    lbg, ubg = [np.zeros(n * N)], [np.zeros(n * N)]
    bounded = [i for i in range(n) if np.isfinite(rp.state_lower[i]) or np.isfinite(rp.state_upper[i])]
    if bounded and problem.substeps > 1:  # the lean and fall limits between the nodes as well
        k = N * (problem.substeps - 1)
        for i in bounded:
            g.append(x_inner[i, :].T)
            lbg.append(np.full(k, rp.state_lower[i]))
            ubg.append(np.full(k, rp.state_upper[i]))
    if rp.flywheel:  # the flywheel's speed relative to the body, at every node and substep
        f = casadi_rhs(model)
        rates = [f.map(N)(Xs[:, :N], Us, P)]
        inner = problem.substeps - 1
        if inner:
            held = ca.mtimes(Us, ca.DM(np.kron(np.eye(N), np.ones((1, inner)))))
            rates.append(f.map(N * inner)(x_inner, held, ca.repmat(ca.DM(p), 1, N * inner)))
        all_rates = ca.horzcat(*rates)
        for _, j, limit in rp.flywheel:
            g.append(all_rates[j, :].T)
            lbg.append(np.full(all_rates.shape[1], -limit))
            ubg.append(np.full(all_rates.shape[1], limit))
    if rp.friction_use is not None:  # the tyre's |F| / (mu N) at every node and substep
        from appell.optimal.bridge import casadi_friction_use

        use = casadi_friction_use(model, squared=True)  # smooth where the force vanishes (the sqrt is not)
        uses = [use.map(N)(Xs[:, :N], Us, P)]
        inner = problem.substeps - 1
        if inner:
            held = ca.mtimes(Us, ca.DM(np.kron(np.eye(N), np.ones((1, inner)))))
            uses.append(use.map(N * inner)(x_inner, held, ca.repmat(ca.DM(p), 1, N * inner)))
        all_uses = ca.horzcat(*uses)
        g.append(all_uses.T)
        lbg.append(np.full(all_uses.shape[1], -np.inf))
        ubg.append(np.full(all_uses.shape[1], rp.friction_use**2))
    if problem.gates:
        gate_g, gate_lb, gate_ub = _gate_constraints(model, problem, _guess(model, problem, rp), Xs)
        g += gate_g
        lbg += gate_lb
        ubg += gate_ub
    w_t, w_e = problem.weights()
    effort = ca.sumsqr(Us) * T / N
    J = w_t * T + w_e * effort
    lbX = np.tile(rp.state_lower, (N + 1, 1))
    ubX = np.tile(rp.state_upper, (N + 1, 1))
    lbX[0] = ubX[0] = rp.x_start
    n_slack = 0
    if elastic:  # end conditions relaxed: X_N[i] - target = s+ - s-, the slacks' sum minimised
        idx = sorted(rp.end)
        n_slack = len(idx)
        S = ca.MX.sym("S", 2 * n_slack)
        w.append(S)
        target = np.array([rp.end[i] for i in idx])
        g.append(Xs[idx, N] - target - S[:n_slack] + S[n_slack:])
        lbg.append(np.zeros(n_slack))
        ubg.append(np.zeros(n_slack))
        J = ca.sum1(S) + 1e-6 * effort
    else:
        for i, v in rp.end.items():
            lbX[N, i] = ubX[N, i] = v
    lbx = [lbX.ravel(), np.tile(-rp.torque, N)]
    ubx = [ubX.ravel(), np.tile(rp.torque, N)]
    x0 = _guess(model, problem, rp)
    x0 = np.clip(x0, np.concatenate(lbx), np.concatenate(ubx))
    if problem.free_time:
        lbx.append(np.array([problem.t_final * 1e-2]))
        ubx.append(np.array([problem.t_final]))
        x0 = np.append(x0, problem.t_final)
    if elastic:
        lbx.append(np.zeros(2 * n_slack))
        ubx.append(np.full(2 * n_slack, np.inf))
        x0 = np.append(x0, np.zeros(2 * n_slack))
    options: dict[str, Any] = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": 0,
        "ipopt.tol": problem.tolerance,
        "ipopt.max_iter": problem.max_iterations,
    }
    nlp = {"x": ca.vertcat(*w), "f": J, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("plan", "ipopt", nlp, options)
    return _Program(
        solver,
        np.concatenate(lbx),
        np.concatenate(ubx),
        np.concatenate(lbg),
        np.concatenate(ubg),
        x0,
        n_slack,
    )


def _gate_nodes(model: Model, problem: Problem, guess: np.ndarray) -> list[int]:
    """The shooting node of each gate: the one whose initial-guess contact point is nearest the gate's x."""
    from appell.motion.trim import contact_point

    n, _, N = _layout(model, problem)
    X = guess[: n * (N + 1)].reshape(N + 1, n)
    xp, _ = contact_point(model, X)
    step = float(np.max(np.abs(np.diff(xp)))) if N else 0.0
    nodes: list[int] = []
    for j, gate in enumerate(problem.gates):
        if not xp.min() - step / 2 <= gate.x <= xp.max() + step / 2:
            raise InvalidInputError(
                f"plan.gates[{j}]: x = {gate.x:g} m is beyond the run's reach: at the planned pace the contact "
                f"point runs from x = {xp[0]:.4g} m to {xp[-1]:.4g} m over t_final = {problem.t_final:g} s; "
                "move the gate, or lengthen t_final."
            )
        k = int(np.argmin(np.abs(xp - gate.x)))
        if k == 0:
            raise InvalidInputError(
                f"plan.gates[{j}]: x = {gate.x:g} m is at the start (node 0, fixed by plan.start); "
                "place the gate further along."
            )
        if k in nodes:
            raise InvalidInputError(
                f"plan.gates[{j}]: x = {gate.x:g} m falls on the same shooting node as gate {nodes.index(k)} "
                f"(an interval runs about {step:.3g} m); raise plan.intervals or move the gates apart."
            )
        nodes.append(k)
    return nodes


def _gate_constraints(
    model: Model, problem: Problem, guess: np.ndarray, Xs: Any
) -> tuple[list[Any], list[np.ndarray], list[np.ndarray]]:
    """``x_P = x_gate`` and ``y_min <= y_P <= y_max`` of the contact point P (eq. 8) at each gate's node."""
    from appell.motion.trim import turn_spec
    from appell.optimal.bridge import import_casadi

    ca = import_casadi()
    try:
        spec = turn_spec(model)
    except (InvalidInputError, ValueError, AttributeError) as exc:
        raise InvalidInputError(
            f"plan.gates: {model.name!r} has no ground position to pass gates with ({exc}); leave gates out."
        ) from None
    if spec.wheel_radius is None or spec.wheel_radius not in model.params:
        raise InvalidInputError(
            f"plan.gates: {model.name!r} declares no wheel radius, so its contact point is unknown; leave gates out."
        )
    nodes = _gate_nodes(model, problem, guess)
    R = float(model.params[spec.wheel_radius])
    i_lean, i_psi = model.state_index(spec.lean), model.state_index(spec.heading)
    i_x, i_y = (model.state_index(s) for s in spec.position)
    g, lb, ub = [], [], []
    for k, gate in zip(nodes, problem.gates, strict=True):
        lean, psi = Xs[i_lean, k], Xs[i_psi, k]
        g.append(ca.vertcat(Xs[i_x, k] - R * ca.sin(lean) * ca.sin(psi), Xs[i_y, k] + R * ca.sin(lean) * ca.cos(psi)))
        lb.append(np.array([gate.x, gate.y_min]))
        ub.append(np.array([gate.x, gate.y_max]))
    return g, lb, ub


def _solve(program: _Program) -> tuple[np.ndarray, float, dict[str, Any]]:
    r = program.solver(x0=program.x0, lbx=program.lbx, ubx=program.ubx, lbg=program.lbg, ubg=program.ubg)
    return np.asarray(r["x"]).ravel(), float(r["f"]), dict(program.solver.stats())


def plan(model: Model, problem: Problem | dict[str, Any]) -> Plan:
    """Plan the optimal maneuver ``problem`` of ``model`` (multiple shooting, IPOPT).

    Parameters
    ----------
    model : Model
        An explicit model (the unicycle and its kin).
    problem : Problem or dict
        The maneuver; a dict is validated as a :class:`Problem`.

    Returns
    -------
    Plan
        The optimal trajectory on the RK4 substep grid, with ``stats["cpu_time_s"]``.

    Raises
    ------
    PlanInfeasibleError
        No maneuver meets the end conditions under the limits (the message names the end
        conditions missed and the limits that bind), or IPOPT stopped without a solution.
    InvalidInputError
        A problem that does not fit the model.

    Examples
    --------
    >>> from appell.models import Unicycle
    >>> p = plan(Unicycle(), {"t_final": 6.0, "start": {"speed": 5.0}, "end": {"y_G": 3.5},
    ...                        "limits": {"torque_Nm": 5.0}})  # doctest: +SKIP
    """
    if not isinstance(problem, Problem):
        problem = _validated(problem)
    rp = problem.resolve(model)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    program = _build(model, problem, rp)
    cpu_solve0 = time.process_time()
    w, value, stats = _solve(program)
    cpu1, wall1 = time.process_time(), time.perf_counter()
    status = str(stats.get("return_status", "unknown"))
    if not stats.get("success", False) and status not in _SOLVED:
        raise PlanInfeasibleError(_diagnose(model, problem, rp, status))
    n, m, N = _layout(model, problem)
    X = w[: n * (N + 1)].reshape(N + 1, n)
    U = w[n * (N + 1) : n * (N + 1) + m * N].reshape(N, m)
    T = float(w[-1]) if problem.free_time else problem.t_final
    t, x, u = _substeps(model, X, U, T, problem.substeps)
    return Plan(
        t=t,
        x=x,
        u=u,
        objective=value,
        objective_name=problem.objective,
        status=status,
        intervals=N,
        substeps=problem.substeps,
        stats={
            "solver": "ipopt (casadi)",
            "iterations": int(stats.get("iter_count", -1)),
            "cpu_time_s": cpu1 - cpu0,
            "solve_cpu_time_s": cpu1 - cpu_solve0,
            "wall_time_s": wall1 - wall0,
            # the program's nodes against the model's own rhs integrated from them (the bridge's agreement)
            "node_defect": float(np.max(np.abs(x[:: problem.substeps] - X))),
        },
        state_names=tuple(model.state_names),
        input_names=tuple(model.input_names),
        limits=problem.limits.model_dump(exclude_defaults=True),
        meta={
            "model": type(model).__name__,
            "model_name": model.name,
            "params": dict(model.params),
            **({"gates": [gate.model_dump() for gate in problem.gates]} if problem.gates else {}),
        },
    )


def _validated(problem: dict[str, Any]) -> Problem:
    from pydantic import ValidationError

    try:
        return Problem.model_validate(problem)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        msg = "unknown key" if err["type"] == "extra_forbidden" else str(err["msg"]).removeprefix("Value error, ")
        raise InvalidInputError(f"problem: {loc}: {msg}") from None


def _substeps(model: Model, X: np.ndarray, U: np.ndarray, T: float, steps: int) -> tuple[np.ndarray, ...]:
    """The plan on the RK4 substep grid, integrated from each node with the model's own ``rhs``."""
    N, n = U.shape[0], X.shape[1]
    h = T / (N * steps)
    x = np.empty((N * steps + 1, n))
    u = np.empty((N * steps + 1, U.shape[1]))
    x[0] = X[0]
    for k in range(N):
        y = X[k].copy()
        for j in range(steps):
            a = model.rhs(y, U[k])
            b = model.rhs(y + h / 2 * a, U[k])
            c = model.rhs(y + h / 2 * b, U[k])
            d = model.rhs(y + h * c, U[k])
            y = y + h / 6 * (a + 2 * b + 2 * c + d)
            x[k * steps + j + 1] = y
            u[k * steps + j] = U[k]
    u[-1] = U[-1]
    return np.linspace(0.0, T, N * steps + 1), x, u


def _describe_end(model: Model, i: int, value: float) -> str:
    name = model.state_names[i]
    unit = model.unit(name)
    if unit == "rad":
        return f"{name} = {math.degrees(value):.4g} deg"
    return f"{name} = {value:.4g} {unit}".rstrip()


def _diagnose(model: Model, problem: Problem, rp: ResolvedProblem, status: str) -> str:
    """Why there is no plan: the end conditions the limits cannot reach, and the limits that bind."""
    n, m, N = _layout(model, problem)
    horizon = f"t_final = {problem.t_final:g} s"
    try:
        program = _build(model, problem, rp, elastic=True)
        w, _, stats = _solve(program)
        solved = bool(stats.get("success", False))
    except RuntimeError:  # pragma: no cover - IPOPT's own failure
        solved, w = False, np.zeros(0)
    if not solved:
        return (
            f"no plan: IPOPT stopped with {status}, and the relaxed problem failed too; the start may be past "
            f"recovery under the limits: raise the limits, lengthen {horizon} or start closer to the end."
        )
    X = w[: n * (N + 1)].reshape(N + 1, n)
    U = w[n * (N + 1) : n * (N + 1) + m * N].reshape(N, m)
    idx = sorted(rp.end)
    slack = w[-2 * len(idx) :]
    missed = []
    for k, i in enumerate(idx):
        gap = float(slack[k] - slack[len(idx) + k])
        scale = max(1.0, abs(rp.end[i]))
        if abs(gap) > 1e-5 * scale:
            missed.append(
                f"{_describe_end(model, i, rp.end[i])} (closest reached: {_describe_end(model, i, rp.end[i] + gap)})"
            )
    binding = _binding(model, rp, X, U)
    limits = "; binding: " + ", ".join(binding) if binding else "; no limit is at its bound"
    if not missed:
        return (
            f"no plan: IPOPT stopped with {status}, yet the relaxed problem meets every end condition{limits}: "
            "the problem looks feasible, raise max_iterations or intervals, or loosen tolerance."
        )
    return (
        f"the plan is infeasible (IPOPT: {status}): under the limits within {horizon} it cannot reach "
        f"{'; '.join(missed)}{limits}; raise one of these limits, lengthen t_final or ask for less."
    )


def _binding(model: Model, rp: ResolvedProblem, X: np.ndarray, U: np.ndarray) -> list[str]:
    """The limits at their bound over part of the horizon, the most used first."""
    out: list[tuple[float, str]] = []
    for j, name in enumerate(model.input_names):
        limit = rp.torque[j]
        if np.isfinite(limit):
            share = float(np.mean(np.abs(U[:, j]) >= _AT_LIMIT * limit))
            if share > 0:
                out.append((share, f"|{name}| <= {limit:g} N m (at its limit {share:.0%} of the horizon)"))
    for i, name in enumerate(model.state_names):
        lo, hi = rp.state_lower[i], rp.state_upper[i]
        if not (np.isfinite(lo) or np.isfinite(hi)):
            continue
        # within 1 % of the bound (of the half-width of a corridor, of the bound's size when one-sided)
        finite = [abs(b) for b in (lo, hi) if np.isfinite(b)]
        half = (hi - lo) / 2 if len(finite) == 2 else max(finite + [1e-9])
        margin = (1 - _AT_LIMIT) * half
        share = float(np.mean((X[:, i] >= hi - margin) | (X[:, i] <= lo + margin)))
        if share > 0:
            if model.unit(name) == "rad":
                text = f"{math.degrees(lo):.4g} deg <= {name} <= {math.degrees(hi):.4g} deg"
            else:
                text = f"{lo:.4g} <= {name} <= {hi:.4g} {model.unit(name)}"
            out.append((share, f"{text} (at its limit {share:.0%} of the horizon)"))
    if rp.friction_use is not None:
        use = np.asarray(model.friction_use(X[:-1], U))  # type: ignore[attr-defined]
        share = float(np.mean(use >= _AT_LIMIT * rp.friction_use))
        if share > 0:
            out.append((share, f"friction use <= {rp.friction_use:g} (at its limit {share:.0%} of the horizon)"))
    if rp.flywheel:
        rates = np.array([model.rhs(X[k], U[k]) for k in range(len(U))])
        for j, i, limit in rp.flywheel:
            share = float(np.mean(np.abs(rates[:, i]) >= _AT_LIMIT * limit))
            if share > 0:
                out.append((share, f"flywheel rate of {model.input_names[j]} <= {limit:g} rad/s (at it {share:.0%})"))
    return [text for _, text in sorted(out, key=lambda item: -item[0])]
