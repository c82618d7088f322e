"""Replaying a plan on the nonlinear model with a time-varying LQR tracking law (issue #25, item 2).

The design. On the law's sampling grid ``t_j`` (step ``h``: the replay's RK4 step, a whole
fraction of the plan's substep; the plan is refined onto it by :func:`reference`) the model's
exact Jacobians ``A_j, B_j = model.jacobian_batch(x_j, u_j)`` are discretised for a zero-order
hold over ``h`` (the matrix exponential of ``[[A, B], [0, 0]] h``), and the discrete Riccati
equation is run backwards from ``P_K = Q``:
``K_j = (R + B_d' P B_d)^-1 B_d' P A_d``, ``P <- Q + A_d' P (A_d - B_d K_j)``. The law is
``u = u_plan(t) + K(t) (x_plan(t) - x)``, sampled and held over each solver step (the plan's
inputs are held over their intervals too), clipped to the plan's torque limits; ``x_plan`` and
``K`` are interpolated linearly between grid points. Weights: ``Q`` is ``1/(0.01)^2`` on
lengths (m) and on the monitored and non-cyclic angles, ``1`` on the rates and ``0`` on the
other cyclic coordinates (wheel and flywheel angles); ``R = I`` (per N^2 m^2).

The law has a compiled kernel, so :func:`replay` runs ``simulate`` on the compiled RK4.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from appell.errors import InvalidInputError
from appell.simulate.controller import HOLD_INPUT_SOURCE, Controller, ControllerKernel

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.optimal.plan import Plan
    from appell.simulate.solution import Solution

__all__ = ["PlanTracker", "reference", "replay", "replay_error", "tracking_gains"]

_KERNEL = """@njit(**_JIT)
def control(t, x, p, g, u):
    \"\"\"u = u_plan(t) + K(t) (x_plan(t) - x), clipped; g = (K_grid, h, N, h_N, x_plan, K, u_plan, limits).\"\"\"
    nk = int(g[0])
    h = g[1]
    ni = int(g[2])
    hi = g[3]
    s = t / h
    j = int(s)
    if j > nk - 2:
        j = nk - 2
    if j < 0:
        j = 0
    a = s - j
    if a > 1.0:
        a = 1.0
    if a < 0.0:
        a = 0.0
    k = int(t / hi + 1e-9)
    if k > ni - 1:
        k = ni - 1
    if k < 0:
        k = 0
    ox = 4
    ok = ox + nk * N_STATES
    ou = ok + nk * N_INPUTS * N_STATES
    om = ou + ni * N_INPUTS
    for i in range(N_INPUTS):
        v = g[ou + k * N_INPUTS + i]
        r0 = ok + (j * N_INPUTS + i) * N_STATES
        r1 = ok + ((j + 1) * N_INPUTS + i) * N_STATES
        for c in range(N_STATES):
            xr = (1.0 - a) * g[ox + j * N_STATES + c] + a * g[ox + (j + 1) * N_STATES + c]
            v += ((1.0 - a) * g[r0 + c] + a * g[r1 + c]) * (xr - x[c])
        lim = g[om + i]
        if v > lim:
            v = lim
        elif v < -lim:
            v = -lim
        u[i] = v
"""


def _weights(model: Model) -> tuple[np.ndarray, np.ndarray]:
    cyclic = set(getattr(model, "cyclic_coordinates", ()))
    monitored = set(getattr(model, "monitored_states", ()))
    q = np.ones(model.n_states)
    for i, name in enumerate(model.state_names):
        unit = model.unit(name)
        if unit == "m" or (unit == "rad" and (name in monitored or name not in cyclic)):
            q[i] = 1e4
        elif name in cyclic:
            q[i] = 0.0
    return np.diag(q), np.eye(model.n_inputs)


def _factor(plan: Plan, dt: float | None) -> int:
    """How many steps ``dt`` make one step of the plan's grid (a whole number, else an error)."""
    h = float(plan.t[1] - plan.t[0])
    if dt is None:
        return 1
    ratio = h / float(dt)
    if not (dt > 0 and round(ratio) >= 1 and abs(ratio - round(ratio)) < 1e-9 * max(1.0, ratio)):
        raise InvalidInputError(
            f"dt = {dt!r} s does not divide the plan's substep {h:g} s (interval {plan.interval:g} s over "
            f"{plan.substeps} substeps); give substep / k for a whole k >= 1."
        )
    return round(ratio)


def reference(model: Model, plan: Plan, dt: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plan on a grid ``dt`` (a whole fraction of its substep): ``(t, x, u)``.

    Each step of the plan's grid is cut into steps ``dt`` by RK4 on the model's ``rhs`` from
    its start, with the plan's input held.

    Parameters
    ----------
    model : Model
        The model the plan is of.
    plan : Plan
        The plan.
    dt : float, optional
        The grid's step (default the plan's substep: the plan's own grid).
    """
    r = _factor(plan, dt)
    if r == 1:
        return plan.t, plan.x, plan.u
    h = float(plan.t[1] - plan.t[0]) / r
    K = len(plan.t) - 1
    x = np.empty((K * r + 1, plan.x.shape[1]))
    x[0] = plan.x[0]
    for j in range(K):
        y, u = plan.x[j].copy(), plan.u[j]
        for i in range(r):
            a = model.rhs(y, u)
            b = model.rhs(y + h / 2 * a, u)
            c = model.rhs(y + h / 2 * b, u)
            d = model.rhs(y + h * c, u)
            y = y + h / 6 * (a + 2 * b + 2 * c + d)
            x[j * r + i + 1] = y
    return np.linspace(0.0, plan.t_final, K * r + 1), x, np.repeat(plan.u, r, axis=0)[: K * r + 1]


def tracking_gains(
    model: Model,
    plan: Plan,
    Q: np.ndarray | None = None,
    R: np.ndarray | None = None,
    dt: float | None = None,
) -> np.ndarray:
    """The time-varying LQR gains ``K_j`` along the plan on the grid ``dt`` (module docstring).

    Parameters
    ----------
    model : Model
        The model the plan is of.
    plan : Plan
        The plan.
    Q, R : ndarray, optional
        State and input weights (default: the module docstring's).
    dt : float, optional
        The step the law is sampled at (a whole fraction of the plan's substep; default the
        substep): the Riccati recursion runs on that grid, so the gains fit the sampling.

    Returns
    -------
    ndarray, shape (K, m, n)
        ``u = u_plan + K_j (x_plan - x)`` at each time of :func:`reference`'s grid.
    """
    from scipy.linalg import expm

    Qd, Rd = _weights(model)
    Q = Qd if Q is None else np.asarray(Q, float)
    R = Rd if R is None else np.asarray(R, float)
    n, m = model.n_states, model.n_inputs
    if Q.shape != (n, n) or R.shape != (m, m):
        raise InvalidInputError(f"Q has shape {Q.shape} and R {R.shape}; expected ({n}, {n}) and ({m}, {m}).")
    t, x, u = reference(model, plan, dt)
    A, B = model.jacobian_batch(x, u)
    h = float(t[1] - t[0])
    K = np.zeros((len(t), m, n))
    P = Q.copy()
    block = np.zeros((n + m, n + m))
    for j in range(len(t) - 1, -1, -1):
        block[:n, :n], block[:n, n:] = A[j] * h, B[j] * h
        E = expm(block)
        Ad, Bd = E[:n, :n], E[:n, n:]
        BtP = Bd.T @ P
        K[j] = np.linalg.solve(R + BtP @ Bd, BtP @ Ad)
        P = Q + Ad.T @ P @ (Ad - Bd @ K[j])
        P = 0.5 * (P + P.T)  # keep it symmetric against rounding over hundreds of steps
    return K


class PlanTracker(Controller):
    """The time-varying LQR law that tracks a plan (module docstring); compiled.

    Parameters
    ----------
    model : Model
        The model the plan is of.
    plan : Plan
        The plan to track.
    gains : ndarray, shape (K, m, n), optional
        Gains on the grid ``dt`` (default :func:`tracking_gains`).
    dt : float, optional
        The sampling step of the law (a whole fraction of the plan's substep; default the
        substep).
    """

    name = "PlanTracker"
    #: sampled and held over each solver step, as the plan holds its inputs
    hold_input = True

    def __init__(self, model: Model, plan: Plan, gains: np.ndarray | None = None, dt: float | None = None) -> None:
        self.plan = plan
        self.t_ref, self.x_ref, _ = reference(model, plan, dt)
        self.gains = tracking_gains(model, plan, dt=dt) if gains is None else np.asarray(gains, float)
        if self.gains.shape != (len(self.t_ref), model.n_inputs, model.n_states):
            raise InvalidInputError(
                f"gains has shape {self.gains.shape}; expected ({len(self.t_ref)}, {model.n_inputs}, "
                f"{model.n_states}) on the grid of {len(self.t_ref)} times."
            )
        limit = plan.limits.get("torque_Nm")
        lim = np.full(model.n_inputs, np.inf)
        if isinstance(limit, dict):
            for k, v in limit.items():
                lim[list(model.input_names).index(k)] = float(v)
        elif limit is not None:
            lim[:] = float(limit)
        self.limit = lim
        self.n_states, self.n_inputs = model.n_states, model.n_inputs

    def bind(self, model: Model) -> PlanTracker:
        """This law for ``model`` (the sizes must be the plan's)."""
        if (model.n_states, model.n_inputs) != (self.n_states, self.n_inputs):
            raise InvalidInputError(
                f"this tracker is for {self.n_states} states and {self.n_inputs} inputs; {model.name!r} has "
                f"{model.n_states} and {model.n_inputs}."
            )
        return self

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The inputs at time ``t`` and state ``x`` (the kernel's reference form).

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray, shape (n,)
            State.
        """
        p = self.plan
        h = float(self.t_ref[1] - self.t_ref[0])
        s = t / h
        j = int(np.clip(int(s), 0, len(self.t_ref) - 2))
        a = float(np.clip(s - j, 0.0, 1.0))
        k = int(np.clip(int(t / p.interval + 1e-9), 0, p.intervals - 1))
        x_ref = (1 - a) * self.x_ref[j] + a * self.x_ref[j + 1]
        K = (1 - a) * self.gains[j] + a * self.gains[j + 1]
        return np.clip(p.u_intervals[k] + K @ (x_ref - np.asarray(x, float)), -self.limit, self.limit)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Not defined without a time: the law is ``law(t, x)``."""
        raise InvalidInputError("PlanTracker is time-varying; call law(t, x).")

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx`` at the plan's start (``-K_0``)."""
        return -self.gains[0]

    def kernel(self) -> ControllerKernel:
        """The compiled form (:class:`ControllerKernel`): the plan's tables in ``g``."""
        p = self.plan
        head = [len(self.t_ref), float(self.t_ref[1] - self.t_ref[0]), p.intervals, p.interval]
        g = np.concatenate([head, self.x_ref.ravel(), self.gains.ravel(), p.u_intervals.ravel(), self.limit])
        return ControllerKernel(HOLD_INPUT_SOURCE + _KERNEL, np.ascontiguousarray(g, dtype=float), "plantrack")

    def describe(self) -> str:
        """One-line description."""
        return f"PlanTracker({self.plan.objective_name} plan, {len(self.t_ref)} grid points)"


def replay(
    model: Model,
    plan: Plan,
    *,
    dt: float | None = None,
    gains: np.ndarray | None = None,
    x0: np.ndarray | None = None,
) -> Solution:
    """The plan replayed on the nonlinear model by ``simulate`` (compiled RK4) under :class:`PlanTracker`.

    Parameters
    ----------
    model : Model
        The model the plan is of.
    plan : Plan
        The plan.
    dt : float, optional
        Step of the fixed-step RK4 and of the law (s); a whole fraction of the plan's substep. Default:
        half the plan's substep, so the replay's grid is not the plan's and the comparison
        also checks the plan's own integration.
    gains : ndarray, optional
        Tracking gains on the grid ``dt`` (default :func:`tracking_gains` for that grid).
    x0 : ndarray, optional
        Start of the replay (default the plan's; a perturbed start shows the law at work).

    Returns
    -------
    Solution
        The tracked run; ``meta["replay_error"]`` is :func:`replay_error`.
    """
    from appell.simulate import simulate

    step = float(plan.t[1] - plan.t[0]) / 2 if dt is None else float(dt)
    _factor(plan, step)
    tracker = PlanTracker(model, plan, gains, dt=step)
    start = plan.x[0] if x0 is None else np.asarray(x0, dtype=float)
    sol = simulate(model, start, plan.t_final, dt=step, controller=tracker, method="rk4")
    sol.meta["replay_error"] = replay_error(plan, sol)
    return sol


def replay_error(plan: Plan, sol: Solution) -> dict[str, float]:
    """How far a replay strays from the plan, compared at the plan's grid times.

    Parameters
    ----------
    plan : Plan
        The plan.
    sol : Solution
        Its replay.

    Returns
    -------
    dict
        ``position_m`` (largest distance of ``(x_G, y_G)`` when the model has them, else
        NaN), ``state_max`` (largest state difference) and ``t_compared`` (the last time
        compared, s).
    """
    names = list(sol.state_names)
    t_end = min(sol.t[-1], plan.t[-1])
    times = plan.t[plan.t <= t_end + 1e-12]
    X = np.column_stack([np.interp(times, sol.t, sol.x[:, i]) for i in range(sol.x.shape[1])])
    P = plan.x[: len(times)]
    out = {"state_max": float(np.max(np.abs(X - P))), "t_compared": float(times[-1]), "position_m": float("nan")}
    if "x_G" in names and "y_G" in names:
        i, j = names.index("x_G"), names.index("y_G")
        out["position_m"] = float(np.max(np.hypot(X[:, i] - P[:, i], X[:, j] - P[:, j])))
    return out
