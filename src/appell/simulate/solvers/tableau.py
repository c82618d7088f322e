"""Explicit Runge–Kutta methods declared by their Butcher tableau (the manner of diffrax).

:class:`ExplicitRungeKutta` is a solver made of its tableau ``c``, ``a``, ``b`` (and, for an
embedded pair, the error weights ``b_error = b - b_low``): the integration loops are written
once (:mod:`.loops`) — the fixed-step loop (saving every k-th step, the fall event, the
divergence stop, the run metrics, a held input) and the adaptive loop of an embedded pair
(the error norm and step-size rule of scipy's ``RungeKutta``, saving on the time grid and the
fall located by bisection on a cubic Hermite interpolant) — and numba source is generated
for a given tableau with its stages unrolled, so a tableau solver runs at the speed of a
hand-written kernel. The classical RK4 (:mod:`.rk4`) and DOP853 (:mod:`.dop853`) are this
with their tableaux. The Python references (``"<name>-python"``) take the same steps in NumPy.

A tableau solver from anywhere (a script, or a package through the entry-point group
``appell.solvers``) is registered with :func:`~appell.simulate.solvers.base.register`::

    from appell.simulate import register
    from appell.simulate.solvers import ExplicitRungeKutta

    register(ExplicitRungeKutta(name="ralston", c=(0, 2 / 3), a=((), (2 / 3,)), b=(1 / 4, 3 / 4), order=2))
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from appell._validate import is_checked
from appell.errors import InvalidInputError
from appell.simulate.solution import FELL, FINISHED, NON_FINITE
from appell.simulate.solvers.base import Solver, VectorField, check_tolerance
from appell.simulate.solvers.loops import (
    Row,
    adaptive_kernel,
    embedded_pair_helpers,
    fixed_step_kernel,
    lane_kernel,
    lane_rows,
    rational_weights,
)

if TYPE_CHECKING:  # pragma: no cover
    from appell.simulate.events import FallEvent
    from appell.simulate.saving import SaveAt

__all__ = ["ExplicitRungeKutta"]


def _as_row(name: str, values: Any) -> Row:
    try:
        row = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}={values!r} must be a sequence of numbers.") from None
    for j, v in enumerate(row):
        if not math.isfinite(v):
            raise InvalidInputError(f"{name}[{j}] = {v} must be a finite number.")
    return row


@dataclass(frozen=True)
class ExplicitRungeKutta(Solver):
    """An explicit Runge–Kutta method given by its Butcher tableau.

    Parameters
    ----------
    name : str
        Method name (``simulate(method=name)``, scenario ``[solver] method``).
    c : sequence of float
        Nodes ``c_1 = 0, c_2, ..., c_s``.
    a : sequence of sequences of float
        The strictly lower triangle: row ``i`` holds ``a_i1 .. a_i(i-1)`` (the first row
        empty; full square rows are accepted when zero on and above the diagonal).
    b : sequence of float
        Weights of the solution that is propagated.
    order : int
        Order of accuracy of ``b``.
    b_error : sequence of float, optional
        Error weights ``b - b_low`` of an embedded pair: the method is then adaptive.
    b_low : sequence of float, optional
        The embedded (lower-order) weights instead of ``b_error``.
    error_order : int, optional
        Order of the error estimate (the lower order of the pair; sets the step-size rule's
        exponent ``-1 / (error_order + 1)``). Required with ``b_error`` or ``b_low``.
    backend : {"auto", "compiled", "python"}
        Compiled loop where available (``"auto"``), always compiled, or the NumPy loop.
    rtol, atol : float
        Tolerances of an adaptive pair.
    max_steps : int
        Limit on accepted steps of an adaptive pair.
    """

    name: str = ""
    backend: str = "auto"
    c: Row = ()
    a: tuple[Row, ...] = ()
    b: Row = ()
    order: int = 0  # type: ignore[misc]  # a field here, a class constant of the hand-written solvers
    b_error: Row | None = None
    b_low: Row | None = None
    error_order: int | None = None
    rtol: float = 1e-10
    atol: float = 1e-12
    max_steps: int = 10_000_000
    generates_kernel: ClassVar[bool] = True

    def __post_init__(self) -> None:
        label = f"ExplicitRungeKutta {self.name!r}" if self.name else "ExplicitRungeKutta"
        c, a, b = _as_row("c", self.c), tuple(_as_row(f"a[{i}]", r) for i, r in enumerate(self.a)), _as_row("b", self.b)
        s = len(b)
        if s == 0:
            raise InvalidInputError(f"{label}: b is empty; give the weights of at least one stage.")
        if len(c) != s or len(a) != s:
            raise InvalidInputError(
                f"{label}: c has {len(c)} nodes, a {len(a)} rows and b {s} weights; all three need one per stage."
            )
        lower = []
        for i, row in enumerate(a):
            if len(row) > i and any(v != 0.0 for v in row[i:]):
                raise InvalidInputError(
                    f"{label}: a[{i}] = {row} has a non-zero entry on or above the diagonal; an explicit method "
                    "uses only the earlier stages (row i holds a_i1 .. a_i(i-1))."
                )
            lower.append(tuple(row[:i]) + (0.0,) * max(0, i - len(row)))
            if abs(sum(lower[-1]) - c[i]) > 1e-12 * max(1.0, abs(c[i])):
                raise InvalidInputError(
                    f"{label}: c[{i}] = {c[i]!r} is not the sum of a[{i}] ({sum(lower[-1])!r}); the stage times "
                    "must match the rows of a."
                )
        if not (isinstance(self.order, int) and not isinstance(self.order, bool) and self.order >= 1):
            raise InvalidInputError(f"{label}: order={self.order!r} must be a positive integer.")
        if self.b_error is not None and self.b_low is not None:
            raise InvalidInputError(f"{label}: give b_error or b_low, not both.")
        b_err = None
        if self.b_error is not None:
            b_err = _as_row("b_error", self.b_error)
        elif self.b_low is not None:
            low = _as_row("b_low", self.b_low)
            if len(low) != s:
                raise InvalidInputError(f"{label}: b_low has {len(low)} weights, b has {s}.")
            b_err = tuple(x - y for x, y in zip(b, low))
        if b_err is not None:
            if len(b_err) != s:
                raise InvalidInputError(f"{label}: b_error has {len(b_err)} weights, b has {s}.")
            eo = self.error_order
            if not (isinstance(eo, int) and not isinstance(eo, bool) and eo >= 1):
                raise InvalidInputError(
                    f"{label}: error_order={eo!r} must be a positive integer (the lower order of the pair)."
                )
            for name in ("rtol", "atol"):  # unless checked where they entered (a scenario's [solver])
                if not is_checked(name, getattr(self, name)):
                    check_tolerance(name, getattr(self, name))
            if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
                raise InvalidInputError(f"max_steps={self.max_steps!r} must be an integer >= 1.")
        elif self.error_order is not None:
            raise InvalidInputError(f"{label}: error_order needs b_error or b_low (an embedded pair).")
        # normalised tableau, the adaptivity and the generated kernel (instance constants)
        object.__setattr__(self, "_tableau", (c, tuple(lower), b, b_err))
        object.__setattr__(self, "adaptive", b_err is not None)
        if b_err is None:
            source = fixed_step_kernel(c, tuple(lower), b)
            object.__setattr__(self, "lane_kernel_source", lane_kernel(c, tuple(lower), b))
        else:
            source = self._adaptive_source(c, tuple(lower), b, b_err, int(self.error_order or 1))
        object.__setattr__(self, "kernel_source", source)
        super().__post_init__()

    def _adaptive_source(self, c: Row, a: tuple[Row, ...], b: Row, b_err: Row, error_order: int) -> str:
        """The adaptive kernel: the shared loop with the embedded error and a Hermite dense output."""
        return adaptive_kernel(c, a, b, error_order, embedded_pair_helpers(b_err))

    def lane_rows(self, n: int, m: int) -> tuple[tuple[str, int], ...]:  # type: ignore[override]
        """Block-buffer rows of the lane kernel (state, slopes, new state, lane mask, peaks).

        Parameters
        ----------
        n : int
            Number of states.
        m : int
            Number of inputs.
        """
        return lane_rows(self.stages, n, m)

    @property
    def stages(self) -> int:
        """Number of stages (evaluations of the field per step)."""
        return len(self.b)

    @property
    def holds_input(self) -> bool:
        """Whether a controller may hold its input over each step (fixed-step methods)."""
        return not self.adaptive

    @property
    def backends(self) -> tuple[str, ...]:
        """The backends this solver offers (every tableau has its generated kernel)."""
        return ("auto", "compiled", self.reference)

    def kernel_options(self, t_final: float, dt: float) -> np.ndarray:
        """``[number of fixed steps]``, or ``[rtol, atol, max_steps]`` for an embedded pair.

        Parameters
        ----------
        t_final : float
            Duration of the run (s).
        dt : float
            Fixed step (s).
        """
        if self.adaptive:
            return np.array([self.rtol, self.atol, float(self.max_steps)])
        return super().kernel_options(t_final, dt)

    # ------------------------------------------------------------------ reference
    def step(self, f: VectorField, t: float, x: np.ndarray, dt: float) -> np.ndarray:  # type: ignore[override]
        """One step of size ``dt`` from ``(t, x)``: the kernel's arithmetic in NumPy.

        Parameters
        ----------
        f : VectorField
            The vector field ``f(t, x)``.
        t : float
            Time at the start of the step (s).
        x : ndarray
            State at ``t``.
        dt : float
            Step (s).
        """
        return self._step(f, t, x, dt)[0]

    def _step(
        self, f: VectorField, t: float, x: np.ndarray, dt: float, f0: np.ndarray | None = None
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """The new state and the stages; ``f0`` is ``f(t, x)`` when known (an adaptive step)."""
        c, a, b, _ = self._tableau  # type: ignore[attr-defined]
        ks: list[np.ndarray] = []
        for s in range(len(b)):
            if s == 0 and f0 is not None:
                ks.append(f0)
                continue
            xs = x if s == 0 else x + _np_combination(a[s][:s], ks, dt)
            ks.append(np.asarray(f(t + _np_time(c[s], dt), xs), dtype=float))
        return x + _np_combination(b, ks, dt), ks

    def reference_run(
        self, field: VectorField, x0: np.ndarray, t_final: float, dt: float, save: SaveAt, event: FallEvent
    ) -> tuple[np.ndarray, np.ndarray, str, str]:
        """The fixed-step reference loop (:meth:`Solver.reference_run`) or, for a pair, the adaptive one.

        Parameters
        ----------
        field : VectorField
            The closed-loop vector field ``f(t, x)``.
        x0 : ndarray
            Initial state, shape ``(n,)``.
        t_final : float
            Duration (s).
        dt : float
            Fixed step, or the spacing of the saved samples of an adaptive solver (s).
        save : SaveAt
            Which samples to keep.
        event : FallEvent
            The fall event that ends the run.
        """
        if not self.adaptive:
            return super().reference_run(field, x0, t_final, dt, save, event)
        return _adaptive_reference(self, field, x0, t_final, dt, save, event)


def _np_combination(weights: Row, ks: list[np.ndarray], dt: float) -> Any:
    """``dt sum_j w_j k_j`` with the grouping of the generated kernel (:class:`_Coefficients`)."""
    terms = [(w, k) for w, k in zip(weights, ks) if w != 0.0]
    if not terms:
        return 0.0
    exact = rational_weights(tuple(w for w, _ in terms))
    if exact is None:
        acc = terms[0][0] * terms[0][1]
        for w, k in terms[1:]:
            acc = acc + w * k
        return dt * acc
    d, nums = exact
    factor = dt if d == 1 else dt / d
    acc = None
    for num, (_, k) in zip(nums, terms):
        term = k if abs(num) == 1 else abs(num) * k
        if acc is None:
            acc = term if num > 0 else -term
        else:
            acc = acc + term if num > 0 else acc - term
    return factor * acc


def _np_time(c: float, dt: float) -> float:
    if c == 0.0:
        return 0.0
    exact = rational_weights((c,))
    if exact is None:
        return c * dt
    d, (num,) = exact
    h = dt if d == 1 else dt / d
    return h if num == 1 else num * h


def _adaptive_reference(
    solver: ExplicitRungeKutta,
    field: VectorField,
    x0: np.ndarray,
    t_final: float,
    dt: float,
    save: SaveAt,
    event: FallEvent,
) -> tuple[np.ndarray, np.ndarray, str, str]:
    """The adaptive loop of :func:`adaptive_kernel` in NumPy (same steps, grid samples and fall)."""
    from appell.simulate.events import status_message

    _, _, _, b_err = solver._tableau  # type: ignore[attr-defined]
    rtol, atol, eo = solver.rtol, solver.atol, int(solver.error_order or 1)
    grid = save.grid(t_final, dt)
    n = len(x0)

    def rms(v: np.ndarray, y: np.ndarray) -> float:
        return float(np.sqrt(np.sum((v / (atol + np.abs(y) * rtol)) ** 2) / n))

    def hermite(y: np.ndarray, f: np.ndarray, ynew: np.ndarray, fnew: np.ndarray, h: float, s: float) -> np.ndarray:
        s2 = s * s
        s3 = s2 * s
        return y + (-2 * s3 + 3 * s2) * (ynew - y) + (s3 - 2 * s2 + s) * (h * f) + (s3 - s2) * (h * fnew)

    ts: list[float] = []
    xs: list[np.ndarray] = []
    y = np.array(x0, dtype=float)
    jg = 0
    while jg < len(grid) and grid[jg] <= 0.0:
        ts.append(float(grid[jg]))
        xs.append(y.copy())
        jg += 1
    status = FINISHED
    t = 0.0
    with np.errstate(all="ignore"):
        f = np.asarray(field(0.0, y), dtype=float)
        d0, d1 = rms(y, y), rms(f, y)
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, t_final)
        d2 = rms(np.asarray(field(h0, y + h0 * f)) - f, y) / h0
        h1 = max(1e-6, h0 * 1e-3) if d1 <= 1e-15 and d2 <= 1e-15 else (0.01 / max(d1, d2)) ** (1.0 / (eo + 1))
        h_abs = min(100 * h0, h1, t_final)
        exponent = -1.0 / (eo + 1)
        n_acc = 0
        message = ""
        while t < t_final:
            if n_acc >= solver.max_steps:
                status, message = NON_FINITE, f"the adaptive solver reached max_steps = {solver.max_steps}"
                break
            min_step = 10 * abs(np.nextafter(t, np.inf) - t)
            h_abs = max(h_abs, min_step)
            accepted, rejected = False, False
            h, t_new = 0.0, t
            ynew, fnew = y, f
            while not accepted:
                if h_abs < min_step:
                    break
                t_new = min(t + h_abs, t_final)
                h = t_new - t
                h_abs = abs(h)
                ynew, ks = solver._step(field, t, y, h, f)
                fnew = np.asarray(field(t + h, ynew), dtype=float)
                e = _np_combination(b_err, ks, h) / (atol + np.maximum(np.abs(y), np.abs(ynew)) * rtol)
                err = float(np.sqrt(np.sum(e * e) / n))
                if err < 1.0:
                    factor = 10.0 if err == 0.0 else min(10.0, 0.9 * err**exponent)
                    h_abs *= min(1.0, factor) if rejected else factor
                    accepted = True
                else:  # too large, or NaN (then 0.2, as the kernel's "not (factor > 0.2)")
                    factor = 0.9 * err**exponent
                    h_abs *= factor if factor > 0.2 else 0.2
                    rejected = True
            if not accepted:
                status, message = NON_FINITE, "the adaptive solver's step fell below the smallest step"
                break
            n_acc += 1
            if not np.all(np.isfinite(ynew)):
                status = NON_FINITE
                break
            fell = event.fell(ynew)
            s_ev = 1.0
            if fell:
                lo, hi = 0.0, 1.0
                for _ in range(200):
                    mid = 0.5 * (lo + hi)
                    if mid <= lo or mid >= hi:
                        break
                    if event.fell(hermite(y, f, ynew, fnew, h, mid)):
                        hi = mid
                    else:
                        lo = mid
                s_ev = hi
            t_stop = t + s_ev * h if fell else t_new
            while jg < len(grid) and grid[jg] <= t_stop:
                g = float(grid[jg])
                ts.append(g)
                xs.append(ynew.copy() if g == t_new else hermite(y, f, ynew, fnew, h, (g - t) / h))
                jg += 1
            if fell:
                y = hermite(y, f, ynew, fnew, h, s_ev) if s_ev < 1.0 else ynew
                t = t_stop
                ts.append(t)
                xs.append(y.copy())
                status = FELL
                break
            t, y, f = t_new, ynew, fnew
    if status == FINISHED:
        while jg < len(grid):
            ts.append(float(grid[jg]))
            xs.append(y.copy())
            jg += 1
    if not ts:
        ts, xs = [0.0], [np.array(x0, dtype=float)]
    code = (FINISHED, FELL, NON_FINITE).index(status)
    if not message:
        message = status_message(code, 0, t, t_final, event)
    return np.array(ts), np.array(xs), status, message
