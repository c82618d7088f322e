"""The controller protocol: a law ``u = k(t, x)`` (eq. 58) with its compiled kernel beside it.

It is defined here, in the layer that drives controllers (the solvers inline their kernels),
so that :mod:`appell.simulate` needs nothing from :mod:`appell.control` above it; the laws
import it from there, and ``appell.control.base`` (its old path) and :mod:`appell.control`
re-export it. Every controller of :mod:`appell.control` is a :class:`Controller`:

* ``controller(x)`` — the inputs for a state ``(n,)`` or states ``(N, n)`` (the reference
  form, NumPy), and :meth:`Controller.law` ``(t, x)`` for the solvers;
* :meth:`Controller.jacobian` — ``du/dx`` at one state (for the closed-loop matrix,
  eqs. 69–70);
* :meth:`Controller.bind` — the controller for one model (PD takes its channels and
  default gains from it); ``simulate`` binds the controller it is given;
* :meth:`Controller.kernel` — a :class:`ControllerKernel`: numba source of
  ``control(t, x, p, g, u)`` writing the inputs into ``u`` from the time, the state, the
  model parameters ``p`` and the run-time array ``g`` (gains, matrices), that array, and a
  readable tag. The solvers inline it into their loops; ``None`` means the controller runs
  on the Python reference solver only.

Wrappers and memory. A law that wraps another (``Saturated``, the sampled, estimated and
motor-driven loops) appends its own block to the inner array: ``g = inner g ++ block ++
[len(inner g)]``; its kernel finds its block at ``g[int(g[-1]) : -1]`` and calls the inner law
(its ``control`` renamed to a name of the wrapper's own, helpers prefixed likewise, so that
wrappers nest) with the view ``g[:int(g[-1])]``. A stateful kernel keeps its memory in its
block: ``solve_batch`` hands each run its own row of ``g`` (a row shared by the runs of a
batch is copied per run; a single run's row is written in place, so the caller can read back
what the kernel logged), and the kernel re-initialises its memory on the first call of a run.

A plain Python callable ``k(x)`` still works: :func:`as_controller` wraps it in
:class:`PythonLaw`, which has no kernel, so the run uses the reference solver — every
step then calls Python, roughly a hundred times slower than the compiled loop (the note is
recorded in ``Solution.meta["backend_reason"]``). To compile a law of your own, use
:class:`~appell.control.custom.CompiledFunction` (a numba-compilable function of
``(t, x, params)``) or :class:`~appell.control.symbolic.SymbolicController` (sympy
expressions of the states).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._validate import finite, is_checked
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "HOLD_INPUT_SOURCE",
    "PYTHON_NOTE",
    "Controller",
    "ControllerKernel",
    "OpenLoop",
    "PythonLaw",
    "as_controller",
    "check_gain",
    "check_gain_rows",
    "without_counting",
]

#: Why a plain Python law is not compiled, and what it costs.
PYTHON_NOTE = (
    "a plain Python callable runs on the reference solver (every step calls Python, roughly "
    "100x slower than the compiled loop); wrap it in appell.control.CompiledFunction or "
    "SymbolicController to compile it"
)


def check_gain_rows(names: Sequence[str], rows: np.ndarray) -> None:
    """Refuse the first non-finite gain of ``rows`` ``(N, k)`` by its name (:func:`check_gain`).

    Parameters
    ----------
    names : sequence of str
        The controller's gain names (the columns).
    rows : ndarray, shape (N, k)
        The gain sets.
    """
    bad = np.argwhere(~np.isfinite(rows))
    if len(bad):
        r, c = (int(v) for v in bad[0])
        check_gain(names[c], rows[r, c])


def check_gain(name: str, value: Any) -> float:
    """A gain as a finite float, else an error naming it (the one check of every gain).

    Parameters
    ----------
    name : str
        The gain's name, for the error message.
    value : float
        The gain.
    """
    return finite(f"gain {name}", value)


#: First line of a controller kernel that holds its input over each fixed step (the run
#: module defines ``HOLD_INPUT = False`` before the controller's source).
HOLD_INPUT_SOURCE = "HOLD_INPUT = True  # zero-order hold: the solver calls control once per step\n"


@dataclass(frozen=True)
class ControllerKernel:
    """The compiled form of a controller.

    Attributes
    ----------
    source : str
        Numba source defining ``control(t, x, p, g, u)`` (decorated ``@njit(**_JIT)``; may use
        ``np``, the math functions and the constants ``N_STATES``, ``N_INPUTS``).
    gains : ndarray
        The run-time array ``g`` (1-D float).
    tag : str
        Readable part of the kernel module's name (its identity is the source's hash).
    allocation_free : bool
        The source (and every law it wraps) creates no array and keeps none beyond a call, so
        a wrapper around it may be compiled without reference counting
        (:data:`appell.simulate.jit.module.NO_REFCOUNT_OPTIONS`). False unless a law says so.
    calls_rhs : bool
        The source calls the model's ``rhs`` (an estimator's prediction): an allocation-free
        law is then compiled without counting only where that rhs creates no array either
        (``RHS_ALLOCATION_FREE`` of the model module, known when the run module loads).
    """

    source: str
    gains: np.ndarray
    tag: str
    allocation_free: bool = False
    calls_rhs: bool = False


def without_counting(body: str, allocation_free: bool, calls_rhs: bool = False) -> str:
    """A wrapper's source compiled without reference counting where the law it wraps allows it.

    Numba compiles the callees with the caller's setting, so the ``@njit(**_JIT)`` functions
    of ``body`` get ``_NORC`` around an allocation-free law (``_NORC_RHS``, the same where the
    model's rhs creates no array, when the law calls the rhs), else stay as they are.

    Parameters
    ----------
    body : str
        The wrapper's own source (its functions decorated ``@njit(**_JIT)``).
    allocation_free, calls_rhs : bool
        :attr:`ControllerKernel.allocation_free` and :attr:`ControllerKernel.calls_rhs` of
        what the wrapper calls.
    """
    if not allocation_free:
        return body
    options = "_NORC_RHS" if calls_rhs else "_NORC"
    return body.replace("@njit(**_JIT)\n", f"@njit(**(_JIT | {options}))\n")


class Controller:
    """Base class of the feedback laws ``u = k(t, x)`` (eq. 58)."""

    name: str = "controller"
    #: Sampled-data control: the input is computed at the start of each fixed step and held
    #: over it (a zero-order hold); the compiled RK4 and its reference skip the stage calls.
    hold_input: bool = False
    #: Names of the run-time gains (the entries of the kernel's ``g`` a batch may vary).
    gain_names: tuple[str, ...] = ()

    def bind(self, model: Model) -> Controller:
        """This controller for ``model`` (checks sizes; the default returns ``self``)."""
        return self

    def __call__(self, x: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        """Inputs for the state(s) ``x`` (``(n,)`` -> ``(m,)``, ``(N, n)`` -> ``(N, m)``)."""
        raise NotImplementedError

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """Inputs at time ``t`` (time-invariant laws ignore it).

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units.
        """
        return np.asarray(self(x), dtype=float)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx`` at one state, shape ``(m, n)`` (default: central differences)."""
        x = np.asarray(x, dtype=float)
        cols = []
        for j in range(x.shape[-1]):
            h = 1e-6 * max(1.0, abs(x[j]))
            e = np.zeros_like(x)
            e[j] = h
            cols.append((np.asarray(self(x + e)) - np.asarray(self(x - e))) / (2 * h))
        return np.stack(cols, axis=-1)

    def kernel(self) -> ControllerKernel | None:
        """The compiled form, or ``None`` (reference solver only)."""
        return None

    def compiled_reason(self) -> str | None:
        """Why this controller has no kernel (``None`` when it has one)."""
        return None if self.kernel() is not None else f"controller {self.describe()} has no compiled form"

    def gain_rows(self, values: Any) -> np.ndarray:
        """Gain sets ``(N, k)`` (or one ``(k,)``) for a batch, checked against :attr:`gain_names`."""
        names = self.gain_names
        if not names:
            raise InvalidInputError(
                f"gains= gives run-time gain sets, but {self.describe()} declares none; pass a controller "
                "with gains (e.g. controller=PD())."
            )
        arr = np.asarray(values, dtype=float)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != len(names):
            raise InvalidInputError(
                f"gains has shape {np.shape(values)}; expected ({len(names)},) or (N, {len(names)}) in the "
                f"order {', '.join(names)}."
            )
        if not is_checked("gains", values):  # a sweep's rows were checked where they entered
            check_gain_rows(names, arr)
        return np.ascontiguousarray(arr)

    def annotate(self, sol: Any) -> None:
        """Add what this controller knows of a finished run (columns, reports) to ``sol``; none by default.

        :func:`~appell.simulate.simulate` calls it on every run it returns; a wrapper calls its
        inner law's first (e.g. :class:`appell.actuators.Actuated` adds its motor columns).
        """
        return None

    def run_meta(self) -> dict[str, Any] | None:
        """What the controller recorded during the last run, merged into ``Solution.meta`` (or ``None``).

        A law with run memory (the NMPC's solve times) reports it here; ``simulate`` asks the
        bound controller after a run on the reference solver.
        """
        return None

    def describe(self) -> str:
        """One-line description."""
        return type(self).__name__


class PythonLaw(Controller):
    """A plain Python law ``k(x)`` (or an open-loop ``u(t, x)``): the reference solver only.

    Parameters
    ----------
    function : callable
        ``k(x) -> u`` or, with ``time_varying``, ``u(t, x) -> u``.
    time_varying : bool
        Whether ``function`` takes ``(t, x)``.
    """

    def __init__(self, function: Callable[..., Any], time_varying: bool = False) -> None:
        self.function = function
        self.time_varying = time_varying
        self.name = getattr(function, "__name__", type(function).__name__)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs ``u = k(x)`` for the state(s) ``x``."""
        if self.time_varying:
            raise InvalidInputError("this open-loop input is a function of (t, x); call law(t, x).")
        return np.asarray(self.function(x), dtype=float)

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """Inputs at time ``t`` and state ``x``, the form the solvers evaluate.

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units.
        """
        return np.asarray(self.function(t, x) if self.time_varying else self.function(x), dtype=float)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx`` at the state ``x``."""
        inner = getattr(self.function, "jacobian", None)
        return np.asarray(inner(x), dtype=float) if inner is not None else super().jacobian(x)

    def compiled_reason(self) -> str:
        """Why this law runs on the reference solvers (it has no compiled form)."""
        if self.time_varying:
            return "a time-varying open-loop input u(t, x) is evaluated in Python; " + PYTHON_NOTE
        return f"controller {self.name} has no compiled form: {PYTHON_NOTE}"

    def describe(self) -> str:
        """One-line description of the law."""
        return repr(self.function)


class OpenLoop(Controller):
    """A constant input ``u*`` (open loop); zero when none is given.

    Parameters
    ----------
    u : array_like, shape (m,), optional
        The input (N m).
    n_inputs : int, optional
        Number of inputs of a zero input before the law is bound to a model (which then
        gives it).
    """

    name = "open loop"

    def __init__(self, u: Sequence[float] | np.ndarray | None = None, n_inputs: int | None = None) -> None:
        self.u = None if u is None else np.asarray(u, dtype=float).reshape(-1)
        self.n_inputs = n_inputs

    def bind(self, model: Model) -> OpenLoop:
        """This law bound to ``model`` (its states, inputs and kinematics)."""
        m = model.n_inputs
        u = np.zeros(m) if self.u is None else self.u
        if u.shape != (m,) or not np.all(np.isfinite(u)):
            raise InvalidInputError(f"u has shape {u.shape}; expected ({m},) finite inputs {tuple(model.input_names)}.")
        return OpenLoop(u, m)

    def _value(self) -> np.ndarray:
        return np.zeros(self.n_inputs or 0) if self.u is None else self.u

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs ``u = k(x)`` for the state(s) ``x``."""
        x = np.asarray(x, dtype=float)
        return np.broadcast_to(self._value(), x.shape[:-1] + self._value().shape).copy()

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx`` at the state ``x``."""
        return np.zeros((len(self._value()), np.asarray(x).shape[-1]))

    def kernel(self) -> ControllerKernel:
        """The compiled form of the law, which the solvers inline (:class:`ControllerKernel`)."""
        src = "@njit(**_JIT)\ndef control(t, x, p, g, u):\n    for i in range(N_INPUTS):\n        u[i] = g[i]\n"
        return ControllerKernel(src, np.ascontiguousarray(self._value(), dtype=float), "ol")

    def describe(self) -> str:
        """One-line description of the law."""
        return "None" if self.u is None else f"OpenLoop(u={self._value().tolist()})"


def as_controller(controller: Any, model: Model, u: Any = None) -> Controller:
    """The bound :class:`Controller` of a run: the one given, a wrapped callable, or ``u``.

    Parameters
    ----------
    controller : Controller, callable or None
        A feedback law; a plain callable ``k(x)`` is wrapped in :class:`PythonLaw`.
    model : Model
        The model it acts on.
    u : array_like or callable, optional
        Without a controller: a constant input, a function ``u(t, x)``, or zero.

    Raises
    ------
    InvalidInputError
        A controller that is not callable, or sizes that do not fit the model.
    """
    if controller is None:
        if callable(u):
            return PythonLaw(u, time_varying=True)
        return OpenLoop(u).bind(model)
    if isinstance(controller, Controller):
        return controller.bind(model)
    if not callable(controller):
        raise InvalidInputError(f"controller={controller!r} is not callable (u = k(x)).")
    return PythonLaw(controller)
