"""Replaying a plan on the nonlinear model with a time-varying LQR tracking law (issue #25, item 2).

The design. Along the plan's RK4 substep grid ``t_j`` (step ``h``) the model's exact
Jacobians ``A_j, B_j = model.jacobian_batch(x_j, u_j)`` are discretised for a zero-order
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

from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError
from appell.simulate.controller import HOLD_INPUT_SOURCE, Controller, ControllerKernel

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.optimal.plan import Plan
    from appell.simulate.solution import Solution

__all__ = ["PlanTracker", "replay", "replay_error", "tracking_gains"]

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


def tracking_gains(model: Model, plan: Plan, Q: np.ndarray | None = None, R: np.ndarray | None = None) -> np.ndarray:
    """The time-varying LQR gains ``K_j`` along the plan's grid (module docstring).

    Parameters
    ----------
    model : Model
        The model the plan is of.
    plan : Plan
        The plan.
    Q, R : ndarray, optional
        State and input weights (default: the module docstring's).

    Returns
    -------
    ndarray, shape (K, m, n)
        ``u = u_plan + K_j (x_plan - x)`` at each grid time.
    """
    from scipy.linalg import expm

    Qd, Rd = _weights(model)
    Q = Qd if Q is None else np.asarray(Q, float)
    R = Rd if R is None else np.asarray(R, float)
    n, m = model.n_states, model.n_inputs
    if Q.shape != (n, n) or R.shape != (m, m):
        raise InvalidInputError(f"Q has shape {Q.shape} and R {R.shape}; expected ({n}, {n}) and ({m}, {m}).")
    A, B = model.jacobian_batch(plan.x, plan.u)
    h = float(plan.t[1] - plan.t[0])
    K = np.zeros((len(plan.t), m, n))
    P = Q.copy()
    block = np.zeros((n + m, n + m))
    for j in range(len(plan.t) - 1, -1, -1):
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
        Gains on the plan's grid (default :func:`tracking_gains`).
    """

    name = "PlanTracker"
    #: sampled and held over each solver step, as the plan holds its inputs
    hold_input = True

    def __init__(self, model: Model, plan: Plan, gains: np.ndarray | None = None) -> None:
        self.plan = plan
        self.gains = tracking_gains(model, plan) if gains is None else np.asarray(gains, float)
        if self.gains.shape != (len(plan.t), model.n_inputs, model.n_states):
            raise InvalidInputError(
                f"gains has shape {self.gains.shape}; expected ({len(plan.t)}, {model.n_inputs}, {model.n_states})."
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
        h = float(p.t[1] - p.t[0])
        s = t / h
        j = int(np.clip(int(s), 0, len(p.t) - 2))
        a = float(np.clip(s - j, 0.0, 1.0))
        k = int(np.clip(int(t / p.interval + 1e-9), 0, p.intervals - 1))
        x_ref = (1 - a) * p.x[j] + a * p.x[j + 1]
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
        head = [len(p.t), float(p.t[1] - p.t[0]), p.intervals, p.interval]
        g = np.concatenate([head, p.x.ravel(), self.gains.ravel(), p.u_intervals.ravel(), self.limit])
        return ControllerKernel(HOLD_INPUT_SOURCE + _KERNEL, np.ascontiguousarray(g, dtype=float), "plantrack")

    def describe(self) -> str:
        """One-line description."""
        return f"PlanTracker({self.plan.objective_name} plan, {len(self.plan.t)} grid points)"


def replay(model: Model, plan: Plan, *, dt: float | None = None, gains: np.ndarray | None = None) -> Solution:
    """The plan replayed on the nonlinear model by :func:`~appell.simulate.simulate` under :class:`PlanTracker`.

    Parameters
    ----------
    model : Model
        The model the plan is of.
    plan : Plan
        The plan.
    dt : float, optional
        Step of the fixed-step RK4 (s); a whole fraction of the plan's interval. Default:
        the plan's substep.
    gains : ndarray, optional
        Tracking gains (default :func:`tracking_gains`).

    Returns
    -------
    Solution
        The tracked run; ``meta["replay_error"]`` is :func:`replay_error`.
    """
    from appell.simulate import simulate

    h = float(plan.t[1] - plan.t[0])
    step = h if dt is None else float(dt)
    ratio = plan.interval / step
    if not (step > 0 and abs(ratio - round(ratio)) < 1e-9 * max(1.0, ratio)):
        raise InvalidInputError(
            f"dt = {dt!r} s does not divide the plan's interval {plan.interval:g} s; give interval / k for a whole k."
        )
    tracker = PlanTracker(model, plan, gains)
    sol = simulate(model, plan.x[0], plan.t_final, dt=step, controller=tracker, method="rk4")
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
