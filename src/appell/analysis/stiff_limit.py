"""The no-slip unicycle as the stiff limit of the tyre-contact unicycle (issue #14, item 3).

As the tyre stiffnesses grow the slip velocities of :class:`~appell.models.tyre_unicycle.TyreUnicycle`
relax ever faster and its slow dynamics approach those of
:class:`~appell.models.unicycle.Unicycle` (rolling without slipping, seed paper eqs. 10–11):
the 14 slow eigenvalues of the straight-running linearization (eqs. 60–61) converge to the
no-slip ones (two fast tyre modes, ``~ -K / (m V)``, are added), and closed-loop runs converge
to the no-slip runs. :func:`stiff_limit_table` measures both; :func:`stiff_limit_figure` plots them.

The stiff runs use :func:`stiff_reference`, scipy's Radau IIA with the model's exact Jacobian
(the closed-loop one ``A + B dk/dx`` under a feedback law).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from appell.errors import InvalidInputError

__all__ = ["slow_eigenvalue_error", "stiff_limit_figure", "stiff_limit_table", "stiff_reference"]

#: Table 3, set 2 of the seed paper: theta0 = gamma0 = psi0 = 8 deg at 5 m/s with the PD gains (72).
SET2 = {"speed": 5.0, "theta": np.radians(8.0), "gamma": np.radians(8.0), "psi": np.radians(8.0)}


def stiff_reference(
    model: Any,
    x0: Any,
    t_final: float,
    controller: Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    u: Any = None,
    t_eval: Any = None,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    method: str = "Radau",
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate ``x' = f(x, k(x))`` with an implicit scipy method and the exact Jacobian.

    Parameters
    ----------
    model : Model
        Any model with ``rhs`` and ``jacobian`` (e.g. a stiff tyre unicycle).
    x0 : array_like, shape (n,)
    t_final : float
        Duration (s), > 0.
    controller : callable, optional
        ``u = k(x)`` with a ``jacobian(x)`` method (e.g. :class:`appell.control.PD`).
    u : array_like, optional
        Constant input when there is no controller.
    t_eval : array_like, optional
        Output times (default: 501 points).
    rtol, atol : float
        Tolerances.
    method : {"Radau", "BDF"}
        scipy's implicit method.

    Returns
    -------
    t : ndarray, shape (K,)
    x : ndarray, shape (K, n)
    """
    from scipy.integrate import solve_ivp

    if controller is not None and hasattr(controller, "bind"):
        controller = controller.bind(model)  # PD: its channels and kinematics come from the model
    if not (np.isfinite(t_final) and t_final > 0):
        raise InvalidInputError(f"t_final={t_final!r} must be a positive number of seconds.")
    if method not in ("Radau", "BDF"):
        raise InvalidInputError(f"method={method!r} is not an implicit scipy method; use 'Radau' or 'BDF'.")
    u_const = np.zeros(model.n_inputs) if u is None else np.asarray(u, dtype=float)

    def field(_t: float, x: np.ndarray) -> np.ndarray:
        uu = controller(x) if controller is not None else u_const
        return model.rhs(x, uu)

    def jac(_t: float, x: np.ndarray) -> np.ndarray:
        uu = controller(x) if controller is not None else u_const
        A, B = model.jacobian(x, uu)
        if controller is not None:
            K = np.asarray(controller.jacobian(x), dtype=np.float64)  # type: ignore[attr-defined]
            A = A + B @ K
        return A

    t_eval = np.linspace(0.0, t_final, 501) if t_eval is None else np.asarray(t_eval, dtype=float)
    sol = solve_ivp(
        field, (0.0, t_final), np.asarray(x0, float), method=method, jac=jac, t_eval=t_eval, rtol=rtol, atol=atol
    )
    if not sol.success:
        raise InvalidInputError(f"the stiff reference integration failed: {sol.message}; loosen rtol/atol.")
    return sol.t, sol.y.T


def slow_eigenvalue_error(slipping: np.ndarray, no_slip: np.ndarray) -> tuple[float, np.ndarray]:
    """Largest distance of each no-slip eigenvalue to its partner among the slipping ones.

    The ``len(no_slip)`` slowest slipping eigenvalues are paired with the no-slip ones by
    an optimal assignment; the rest are the fast tyre modes.

    Parameters
    ----------
    slipping : ndarray
        Eigenvalues of the slipping (tyre) model (1/s).
    no_slip : ndarray
        Eigenvalues of the no-slip model, fewer than ``slipping`` (1/s).

    Returns
    -------
    error : float
        ``max |lambda_slip - lambda_no_slip| / max(1, |lambda_no_slip|)``.
    fast : ndarray
        The unpaired (fast) eigenvalues.
    """
    from scipy.optimize import linear_sum_assignment

    w = np.asarray(slipping, complex)
    w0 = np.asarray(no_slip, complex)
    order = np.argsort(np.abs(w))
    slow, fast = w[order[: len(w0)]], w[order[len(w0) :]]
    cost = np.abs(slow[:, None] - w0[None, :]) / np.maximum(1.0, np.abs(w0))[None, :]
    rows, cols = linear_sum_assignment(cost)
    return float(np.max(cost[rows, cols])), fast


def stiff_limit_table(
    factors: Sequence[float] = (1.0, 1e1, 1e2, 1e3, 1e4),
    speeds: Sequence[float] = (2.0, 5.0, 8.0),
    tyre: Any = None,
    *,
    params: dict[str, float] | None = None,
    trajectory: bool = True,
    t_final: float = 5.0,
) -> list[dict[str, float]]:
    """Eigenvalue and trajectory convergence of the tyre model to the no-slip model.

    Parameters
    ----------
    factors : sequence of float
        Multipliers of every ``*stiffness*`` field of the tyre law.
    speeds : sequence of float
        Straight-running speeds (m/s) of the linearizations.
    tyre : TyreLaw, optional
        Base law (default: :class:`~appell.models.tyre.LinearTyre` without rolling
        resistance, which the no-slip model does not have).
    params : dict, optional
        Unicycle parameters (Table 2 by default), used by both models.
    trajectory : bool
        Also run Table 3 set 2 (PD gains 72) for ``t_final`` with :func:`stiff_reference`
        and report the largest difference of theta, gamma, psi from the no-slip run.
    t_final : float
        Duration of the runs (s).

    Returns
    -------
    list of dict
        One row per factor: ``factor``, ``eig_error_v<speed>`` (see
        :func:`slow_eigenvalue_error`), ``fast_mode`` (the fastest eigenvalue's real part at
        the first speed) and ``trajectory_error`` (rad; NaN without ``trajectory``).
    """
    from appell.models.tyre import LinearTyre
    from appell.models.tyre_unicycle import TyreUnicycle
    from appell.models.unicycle import Unicycle

    params = dict(params or {})
    base = tyre if tyre is not None else LinearTyre(rolling_resistance=0.0)
    ref = Unicycle(**params)
    w0 = {v: np.linalg.eigvals(ref.linearize(speed=v)[0]) for v in speeds}
    if trajectory:
        x0 = ref.initial_state(**SET2)
        t_eval = np.linspace(0.0, t_final, 501)
        _, x_ref = stiff_reference(ref, x0, t_final, ref.default_controller(), t_eval=t_eval)  # PD (72)
    rows = []
    for k in factors:
        model = TyreUnicycle(tyre=base.scaled(k), **params)
        row: dict[str, float] = {"factor": float(k)}
        fastest = np.nan
        for i, v in enumerate(speeds):
            err, fast = slow_eigenvalue_error(np.linalg.eigvals(model.linearize(speed=v)[0]), w0[v])
            row[f"eig_error_v{v:g}"] = err
            if i == 0:
                fastest = float(np.min(fast.real)) if len(fast) else np.nan
        row["fast_mode"] = fastest
        row["trajectory_error"] = np.nan
        if trajectory:
            _, x = stiff_reference(model, model.from_no_slip(x0), t_final, model.default_controller(), t_eval=t_eval)
            row["trajectory_error"] = float(np.max(np.abs(x[:, 6:9] - x_ref[:, 6:9])))
        rows.append(row)
    return rows


def stiff_limit_figure(rows: Sequence[dict[str, float]], path: Any = None) -> Any:
    """Log-log plot of a :func:`stiff_limit_table`: eigenvalue and trajectory errors vs. factor.

    Parameters
    ----------
    rows : sequence of dict
        The table.
    path : str or Path, optional
        Where to save the figure (PNG/PDF by suffix).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if not rows:
        raise InvalidInputError("rows is empty; give the output of stiff_limit_table.")
    k = np.array([r["factor"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    for key in rows[0]:
        if key.startswith("eig_error_v"):
            ax1.loglog(k, [r[key] for r in rows], "o-", label=f"v* = {key[len('eig_error_v') :]} m/s")
    ax1.set_xlabel("stiffness factor")
    ax1.set_ylabel("slow eigenvalue error")
    ax1.set_title("(a) straight running, eqs. 60-61")
    ax1.legend()
    traj = np.array([r["trajectory_error"] for r in rows])
    if np.any(np.isfinite(traj)):
        ax2.loglog(k, traj, "s-", color="C3")
    ax2.set_xlabel("stiffness factor")
    ax2.set_ylabel("max |Δθ|, |Δγ|, |Δψ| (rad)")
    ax2.set_title("(b) Table 3 set 2, 5 s")
    for ax in (ax1, ax2):
        ax.grid(True, which="both", alpha=0.3)
    if path is not None:
        from pathlib import Path

        from appell._atomic import atomic_path

        with atomic_path(path, suffix=Path(path).suffix) as tmp:  # matplotlib picks the format from it
            fig.savefig(tmp, dpi=150)
    return fig
