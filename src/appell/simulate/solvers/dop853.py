"""Adaptive Dormand–Prince 8(5,3) with the step control of Hairer's DOP853.

The tableau (``A``, ``B``, ``C``, the error weights ``E3``, ``E5`` and the dense-output
coefficients ``D``) is scipy's (:mod:`scipy.integrate._ivp.dop853_coefficients`). DOP853 is
an :class:`~appell.simulate.solvers.tableau.ExplicitRungeKutta` on the shared adaptive loop
(its 12 stages unrolled from ``A``, ``B``, ``C``), which follows ``scipy.integrate.solve_ivp(
method="DOP853")`` step by step (same step-size rule and initial step); DOP853 brings its own
error norm (``E5`` and ``E3``) and the 7th-order continuous extension (three more stages and
``D``, as constants in the kernel), on which the save grid is filled and the fall event
located by bisection. The reference backend is scipy itself.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from appell._validate import is_checked
from appell.errors import InvalidInputError
from appell.simulate.solution import FELL, FINISHED, NON_FINITE
from appell.simulate.solvers.base import Solver, VectorField, check_tolerance, register
from appell.simulate.solvers.loops import Row, adaptive_kernel, tableau_stages
from appell.simulate.solvers.tableau import ExplicitRungeKutta

if TYPE_CHECKING:  # pragma: no cover
    from appell.simulate.events import FallEvent
    from appell.simulate.saving import SaveAt

__all__ = ["DOP853", "AdaptiveSolver", "scipy_reference_run"]


def _array_literal(name: str, arr: np.ndarray) -> str:
    values = ", ".join(repr(float(v)) for v in np.asarray(arr, dtype=float).ravel())
    return f"{name} = np.array([{values}]).reshape({tuple(np.shape(arr))!r})\n"


@functools.cache
def _coefficients() -> ModuleType:
    """The module ``dop853_coefficients`` of scipy (plain numpy arrays), without importing ``scipy.integrate``.

    The package's ``__init__`` imports all of scipy.integrate and scipy.special (0.3 s, every
    DOP853 run of a fresh process); the module itself needs numpy only. Loaded from its file,
    or by the normal import where that fails (another layout of scipy).
    """
    import importlib.util

    try:
        spec = importlib.util.find_spec("scipy")
        locations = list(spec.submodule_search_locations or []) if spec is not None else []
        path = Path(locations[0], "integrate", "_ivp", "dop853_coefficients.py")
        file_spec = importlib.util.spec_from_file_location("appell._scipy_dop853_coefficients", path)
        if file_spec is None or file_spec.loader is None:
            raise ImportError(path)
        module = importlib.util.module_from_spec(file_spec)
        file_spec.loader.exec_module(module)
        if not all(hasattr(module, name) for name in ("A", "B", "C", "E3", "E5", "D", "N_STAGES")):
            raise ImportError(path)
        return module
    except (ImportError, OSError, IndexError, SyntaxError):
        from scipy.integrate._ivp import dop853_coefficients

        return dop853_coefficients


@functools.cache
def _tableau_source() -> str:
    dc = _coefficients()

    return "".join(
        _array_literal(name, arr)
        for name, arr in (
            ("DOP_A", dc.A),
            ("DOP_B", dc.B),
            ("DOP_C", dc.C),
            ("DOP_E3", dc.E3),
            ("DOP_E5", dc.E5),
            ("DOP_D", dc.D),
        )
    )


_HELPERS = '''

@njit(**(_JIT | _INNER))
def _step_error(Ks, y, ynew, h, atol, rtol):
    """Error norm of the 5th- and 3rd-order estimates (Hairer's DOP853, as scipy)."""
    n = N_STATES
    e5s = 0.0
    e3s = 0.0
    for i in range(n):
        e5 = 0.0
        e3 = 0.0
        for r in range(13):
            e5 += Ks[r, i] * DOP_E5[r]
            e3 += Ks[r, i] * DOP_E3[r]
        sc = atol + max(abs(y[i]), abs(ynew[i])) * rtol
        e5 /= sc
        e3 /= sc
        e5s += e5 * e5
        e3s += e3 * e3
    if e5s == 0.0 and e3s == 0.0:
        return 0.0
    return abs(h) * e5s / sqrt((e5s + 0.01 * e3s) * n)


@njit(**(_JIT | _INNER))
def _dense_eval(Fd, y, s, out):
    for i in range(N_STATES):
        acc = 0.0
        for q in range(6, -1, -1):
            acc += Fd[q, i]
            if (6 - q) % 2 == 0:
                acc *= s
            else:
                acc *= 1 - s
        out[i] = acc + y[i]


@njit(**(_JIT | _INNER))
def _dense_prepare(t, y, ynew, fnew, h, p, g, u, Ks, tmp, Fd):
    """Coefficients of the 7th-order continuous extension over the last step."""
    n = N_STATES
@STAGES@    for i in range(n):
        dy = ynew[i] - y[i]
        Fd[0, i] = dy
        Fd[1, i] = h * Ks[0, i] - dy
        Fd[2, i] = 2 * dy - h * (fnew[i] + Ks[0, i])
        for q in range(4):
            acc = 0.0
            for r in range(16):
                acc += DOP_D[q, r] * Ks[r, i]
            Fd[3 + q, i] = h * acc
'''
_HELPERS = _HELPERS.replace("@STAGES@", tableau_stages("DOP_A", "DOP_C", 13, 16, "h", "    "))


@dataclass(frozen=True)
class AdaptiveSolver(Solver):
    """An adaptive solver with tolerances, a step limit and scipy's ``solve_ivp`` as reference.

    Subclasses set ``scipy_method`` (the ``solve_ivp`` method of the same algorithm), the
    kernel and its constants.
    """

    rtol: float = 1e-10
    atol: float = 1e-12
    max_steps: int = 10_000_000
    adaptive: ClassVar[bool] = True
    reference: ClassVar[str] = "scipy"
    scipy_method: ClassVar[str] = ""

    def __post_init__(self) -> None:
        for name in ("rtol", "atol"):  # unless checked where they entered (a scenario's [solver])
            if not is_checked(name, getattr(self, name)):
                check_tolerance(name, getattr(self, name))
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise InvalidInputError(f"max_steps={self.max_steps!r} must be an integer >= 1.")
        super().__post_init__()

    def kernel_options(self, t_final: float, dt: float) -> np.ndarray:
        """``[rtol, atol, max_steps]``.

        Parameters
        ----------
        t_final : float
            Duration of the run (s).
        dt : float
            Fixed step (s).
        """
        return np.array([self.rtol, self.atol, float(self.max_steps)])

    def reference_run(
        self, field: VectorField, x0: np.ndarray, t_final: float, dt: float, save: SaveAt, event: FallEvent
    ) -> tuple[np.ndarray, np.ndarray, str, str]:
        """``scipy.integrate.solve_ivp(method=scipy_method)`` on the save grid, with the event.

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
        return scipy_reference_run(self.scipy_method, field, x0, t_final, dt, save, event, self.rtol, self.atol)


@functools.cache
def _dop_tableau() -> tuple[Row, tuple[Row, ...], Row, Row]:
    """``(c, a, b, e5)`` of the 12 stages (scipy's coefficients, loaded when first used)."""
    dc = _coefficients()

    n = dc.N_STAGES
    rows = tuple(tuple(float(v) for v in dc.A[i, :i]) for i in range(n))
    return tuple(map(float, dc.C[:n])), rows, tuple(map(float, dc.B)), tuple(map(float, dc.E5[:n]))


@register
@dataclass(frozen=True)
class DOP853(ExplicitRungeKutta):
    """Adaptive Dormand–Prince 8(5,3) with the step control of Hairer's DOP853.

    The tableau on the shared adaptive loop (:func:`~appell.simulate.solvers.loops.adaptive_kernel`),
    with DOP853's own error norm (the 5th- and 3rd-order estimates) and 7th-order dense
    output (three more stages).

    Parameters
    ----------
    name : str
        Method name recorded in the solution.
    rtol, atol : float
        Relative and absolute tolerances.
    backend : {"auto", "compiled", "scipy"}
        Compiled solver when available (``"auto"``), always compiled, or scipy.
    max_steps : int
        Limit on accepted steps of the compiled solver (the run ends ``"non-finite"`` with
        a message when it is reached).
    """

    name: str = "dop853"
    backend: str = "auto"
    rtol: float = 1e-10
    atol: float = 1e-12
    max_steps: int = 10_000_000
    order: int = 8  # type: ignore[misc]  # a field of ExplicitRungeKutta
    error_order: int | None = 7
    adaptive: ClassVar[bool] = True
    reference: ClassVar[str] = "scipy"
    scipy_method: ClassVar[str] = "DOP853"

    def __post_init__(self) -> None:
        if not self.b:  # scipy's tableau (its 5th-order error weights stand for b_error)
            c, a, b, e5 = _dop_tableau()
            for key, value in (("c", c), ("a", a), ("b", b), ("b_error", e5)):
                object.__setattr__(self, key, value)
        super().__post_init__()

    def __repr__(self) -> str:
        return f"DOP853(name={self.name!r}, backend={self.backend!r}, rtol={self.rtol!r}, atol={self.atol!r})"

    def _adaptive_source(self, c: Row, a: tuple[Row, ...], b: Row, b_err: Row, error_order: int) -> str:
        """The shared adaptive loop with scipy's constants and DOP853's error norm and dense output."""
        return adaptive_kernel(
            c, a, b, error_order, _tableau_source() + _HELPERS, k_rows=16, dense_rows=7, dense_fev=3, accumulate=True
        )

    def reference_run(
        self, field: VectorField, x0: np.ndarray, t_final: float, dt: float, save: SaveAt, event: FallEvent
    ) -> tuple[np.ndarray, np.ndarray, str, str]:
        """``scipy.integrate.solve_ivp(method="DOP853")`` on the save grid, with the event.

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
        return scipy_reference_run(self.scipy_method, field, x0, t_final, dt, save, event, self.rtol, self.atol)


def scipy_reference_run(
    method: str,
    field: VectorField,
    x0: np.ndarray,
    t_final: float,
    dt: float,
    save: SaveAt,
    event: FallEvent,
    rtol: float,
    atol: float,
) -> tuple[np.ndarray, np.ndarray, str, str]:
    """``scipy.integrate.solve_ivp(method=method)`` on the save grid with the fall event.

    The reference backend of the adaptive solvers (``"dop853-scipy"``, ``"radau-scipy"``):
    ``(t, x, status, message)`` as :meth:`Solver.reference_run`.

    Parameters
    ----------
    method : str
        The ``solve_ivp`` method (``"DOP853"``, ``"Radau"``).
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
    rtol, atol : float
        Relative and absolute tolerances.
    """
    from scipy.integrate import solve_ivp

    from appell.simulate.events import status_message

    events = []
    if len(event.indices):

        def fell(t: float, x: np.ndarray) -> float:
            return event.distance(x)

        fell.terminal = True  # type: ignore[attr-defined]
        events.append(fell)
    t_eval = save.grid(t_final, dt)
    with np.errstate(all="ignore"):
        try:
            res = solve_ivp(
                field,
                (0.0, t_final),
                x0,
                method=method,
                t_eval=t_eval,
                rtol=rtol,
                atol=atol,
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
        return t, x, FELL, status_message(1, 0, float(t[-1]), t_final, event)
    finite = np.all(np.isfinite(x), axis=1)
    if res.status < 0 or not np.all(finite):
        keep = np.argmin(finite) if not np.all(finite) else len(t)
        return t[:keep], x[:keep], NON_FINITE, f"the adaptive solver failed: {res.message}"
    return t, x, FINISHED, status_message(0, 0, t_final, t_final, event)
