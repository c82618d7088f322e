"""Sampled-data control: a law evaluated at ``t_k = k / rate``, held, and applied late.

:class:`Sampled` wraps any controller with a compiled kernel (PD, state feedback,
``Saturated``, ...): at each sample ``t_k = k / rate_hz`` it evaluates the inner law on what
the controller sees — the true state, or an estimator's estimate — pushes the command into a
delay line of ``delay_samples`` samples, and holds the command that leaves the line (the one
computed ``delay_samples`` samples earlier; zero before the first one arrives) until the next
sample (a zero-order hold). The memory — the last sample index, the held command, the delay
line, the estimator's state and the per-sample log — lives in the wrapper's block of the
run-time array ``g`` (see :mod:`appell.simulate.controller`: each run of a batch has its own
row; a single stored run's row is written in place and read back after the run).

The compiled kernel is the truth: the hold and the delay exist only there. The loop runs on a
fixed-step Runge–Kutta solver (``rk4``) whose step divides the sample period
(``1 / (rate_hz dt)`` an integer); the Python reference solvers refuse it, and batches of
sampled runs run on the per-run kernels (the SIMD lane kernels refuse a controller with
memory). ``Sampled(...)(x)`` is the inner law at a sample instant and
:meth:`Sampled.jacobian` the inner law's, which :func:`appell.analysis.sampled_stability`
discretizes exactly.

Log of a stored run, per sample: ``t_k``, the held command and, with an estimator, what the
law saw (the estimate) and the estimator's measurements; :meth:`Sampled.log_columns` turns it
into the Solution columns ``<input>_cmd`` and, with an estimator, ``<state>_est`` and the
measurement names, on the save grid by zero-order hold.

The hooks :func:`appell.simulate.simulate` and the batch runners look for (duck-typed, so that
:mod:`appell.simulate` imports nothing from here): ``check_run(solver, dt, t_final)`` (refuse a
run the loop cannot take), ``logging_gains(t_final)`` (the row ``g`` of a single stored run,
with room for the log) and ``log_columns(g, t)`` (the columns from that row after the run),
``lanes_refused`` (why the lane kernels do not run it) and ``jax_refused`` (why the JAX backend does
not: an estimator; else ``None``). A wrapper around a ``Sampled``
law (the motors) forwards them: its ``logging_gains`` is the inner's with its own block
appended, its ``log_columns(g, t)`` the inner's of ``g[:int(g[-1])]`` with its own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._validate import is_checked, values_checked
from appell.control.base import HOLD_INPUT_SOURCE, Controller, ControllerKernel
from appell.errors import InvalidInputError
from appell.estimation.ekf import EstimatorKernel  # the one contract of an estimator
from appell.simulate.controller import without_counting
from appell.simulate.solution import GatheredColumns

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.simulate.solvers.base import Solver

__all__ = ["SAMPLED_HEADER", "EstimatorKernel", "Sampled", "divides_period", "step_for_rate"]

#: Slots of the wrapper's block before its arrays: rate, delay, last sample index, log capacity
#: (rows), log rows written, log start, estimator block start (-1: none), logged measurements.
SAMPLED_HEADER = 8

#: Largest step the scenario picks for a sampled run when ``[solver] dt`` is not given (s).
DEFAULT_MAX_STEP = 1e-3

_KERNEL = '''
@njit(**_JIT)
def _sampled_reset(g, b):
    """A new run: no sample taken, nothing held, an empty delay line and log."""
    m = N_INPUTS
    n = N_STATES
    g[b + 2] = -1.0
    g[b + 4] = 0.0
    d = int(g[b + 1])
    a = b + {header}
    for i in range(2 * m + n + d * m):
        g[a + i] = 0.0


@njit(**_JIT)
def _sampled_take(k, x, p, g, o, b, u):
    """Sample k: what the law sees, the inner law on it (into u), the delay line, the log row."""
    m = N_INPUTS
    n = N_STATES
    rate = g[b]
    tk = k / rate
    d = int(g[b + 1])
    a = b + {header}  # the held command
    xs = a + 2 * m  # what the law sees (with an estimator)
    ring = xs + n
    n_log = int(g[b + 7])
    est = int(g[b + 6])
    width = 1 + m + n_log + (n if est >= 0 else 0)  # t_k, the held command, [the estimate, its log]
    cap = int(g[b + 3])
    count = int(g[b + 4])
    row = -1
    if count < cap:
        row = int(g[b + 5]) + count * width
{estimate}
    if d == 0:
        for i in range(m):
            g[a + i] = u[i]
    else:
        s = ring + (k % d) * m  # holds the command of sample k - d (zero before it exists)
        for i in range(m):
            g[a + i] = g[s + i]
            g[s + i] = u[i]
    g[b + 2] = k
    if row >= 0:
        g[row] = tk
        for i in range(m):
            g[row + 1 + i] = g[a + i]
        if est >= 0:
            for i in range(n):
                g[row + 1 + m + i] = g[xs + i]
        g[b + 4] = count + 1


@njit(**_JIT)
def control(t, x, p, g, u):
    """The held command of the sample at or before t (a new sample taken when one is due)."""
    o = int(g[g.shape[0] - 1])
    b = o
    if t == 0.0:  # the first call of every run: its memory starts afresh
        _sampled_reset(g, b)
    k = int(np.floor(t * g[b] + 1e-6))
    if k > int(g[b + 2]):
        _sampled_take(k, x, p, g, o, b, u)
    a = b + {header}
    for i in range(N_INPUTS):
        u[i] = g[a + i]
'''

#: Without an estimator the law sees the true state (and writes its command into u: no views
#: of g but the inner law's own, whose reference counting costs more than the rest of a sample).
_TRUE_STATE = """    _sampled_inner(tk, x, p, g[:o], u)
"""

_ESTIMATE = """    lg = row + 1 + m + n if row >= 0 else -1
    estimate(tk, k, x, p, g, est, g[a : a + m], g[xs : xs + n], lg)
    _sampled_inner(tk, g[xs : xs + n], p, g[:o], u)
"""


def _rate(rate_hz: Any) -> float:
    if isinstance(rate_hz, (bool, np.bool_)) or not isinstance(rate_hz, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"Sampled rate_hz={rate_hz!r} is not a number; give the sample rate in Hz (> 0).")
    v = float(rate_hz)
    if not (math.isfinite(v) and v > 0):
        raise InvalidInputError(f"Sampled rate_hz={v} must be a positive finite sample rate in Hz.")
    return v


def _delay(delay_samples: Any) -> int:
    if isinstance(delay_samples, (bool, np.bool_)) or not isinstance(delay_samples, (int, np.integer)):
        raise InvalidInputError(
            f"Sampled delay_samples={delay_samples!r} is not an integer; give a whole number of samples >= 0."
        )
    if delay_samples < 0:
        raise InvalidInputError(f"Sampled delay_samples={delay_samples} is negative; give 0 (no delay) or more.")
    return int(delay_samples)


def divides_period(rate_hz: float, dt: float) -> bool:
    """Whether the step ``dt`` divides the sample period ``1 / rate_hz`` (a whole number >= 1 of steps).

    Parameters
    ----------
    rate_hz : float
        Sample rate (Hz).
    dt : float
        The run's fixed step (s).
    """
    ratio = 1.0 / (rate_hz * dt)
    return not (abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio) or round(ratio) < 1)


def step_for_rate(rate_hz: float, max_step: float = DEFAULT_MAX_STEP) -> float:
    """The largest step ``<= max_step`` that divides the sample period ``1 / rate_hz``.

    Parameters
    ----------
    rate_hz : float
        Sample rate (Hz).
    max_step : float, optional
        Largest step wanted (s).
    """
    steps = max(1, math.ceil(1.0 / (rate_hz * max_step) - 1e-9))
    return 1.0 / (rate_hz * steps)


class Sampled(Controller):
    """A controller evaluated at ``rate_hz``, held between samples, applied ``delay_samples`` late.

    Parameters
    ----------
    inner : Controller
        Any controller with a compiled kernel (``PD()``, ``Saturated(PD(), ...)``, ...).
    rate_hz : float
        Sample rate (Hz), > 0; the run's fixed step must divide the sample period.
    delay_samples : int, optional
        Samples of computation delay (0: the command of sample ``k`` is applied at ``t_k``;
        1: at ``t_{k+1}``; zero input until the first command arrives).
    estimator : object, optional
        An estimator (e.g. ``appell.estimation.EKF``) whose ``kernel(model, rate_hz)`` gives an
        :class:`EstimatorKernel`; the law then sees its estimate instead of the true state.

    Examples
    --------
    >>> from appell.control import PD
    >>> Sampled(PD(), rate_hz=500.0, delay_samples=1).describe()
    'Sampled(PD(), rate_hz=500, delay_samples=1)'
    """

    name = "Sampled"
    hold_input = True
    #: Why the SIMD lane kernels do not run it (batches use the per-run kernels).
    lanes_refused = (
        "a Sampled controller keeps per-run memory (its samples and delay line), which the lane kernels do not"
    )

    @property
    def jax_refused(self) -> str | None:
        """Why the JAX backend does not run it (an estimator), else ``None`` (its memory is carried there)."""
        if self.estimator is None:
            return None
        return (
            "its estimator draws the sensor noise with numba's random generator inside the kernel, which JAX "
            "cannot reproduce (nor its draws match); Sampled without an estimator runs on JAX"
        )

    def __init__(self, inner: Controller, rate_hz: float, delay_samples: int = 0, estimator: Any = None) -> None:
        if not isinstance(inner, Controller):
            raise InvalidInputError(
                f"Sampled(inner={inner!r}): the inner law must be a Controller with a compiled kernel (e.g. PD())."
            )
        if isinstance(inner, Sampled):  # its kernel would define the same names twice
            raise InvalidInputError("Sampled(Sampled(...)): give one rate and delay to one Sampled around the law.")
        self.inner = inner
        # unless checked where they entered ([sampling], or the Sampled being bound)
        self.rate_hz = float(rate_hz) if is_checked("rate_hz", rate_hz) else _rate(rate_hz)
        self.delay_samples = int(delay_samples) if is_checked("delay_samples", delay_samples) else _delay(delay_samples)
        self.estimator = estimator
        self.model: Model | None = None
        self.gain_names = tuple(inner.gain_names)
        self._estimator_kernel: EstimatorKernel | None = None
        # the kernel's source by the inner law's (a run asks for the kernel three times)
        self._source: tuple[tuple[bool, bool, str], str] | None = None
        self._bound_from: Any = None

    # ------------------------------------------------------------------ binding
    def _binding(self) -> Any:
        """What a binding is made of: the rate, the delay and the estimator's settings (its attributes)."""
        est = self.estimator
        return (self.rate_hz, self.delay_samples, id(est), None if est is None else tuple(sorted(vars(est).items())))

    def bind(self, model: Model) -> Sampled:
        """Bind the inner law (and the estimator's kernel) to ``model``.

        A loop bound to ``model`` already is itself (a run binds its controller again) unless
        its rate, its delay, the estimator's settings or the inner law's binding changed since.
        """
        if self.model is model and self._bound_from is not None:
            try:
                same = bool(self._bound_from == self._binding())
            except (TypeError, ValueError):  # a setting that does not compare (an array): bind anew
                same = False
            if same and self.inner.bind(model) is self.inner:
                return self
        with values_checked(rate_hz=self.rate_hz, delay_samples=self.delay_samples):  # checked by this one
            out = Sampled(self.inner.bind(model), self.rate_hz, self.delay_samples, self.estimator)
        out.model = model
        out.gain_names = tuple(out.inner.gain_names)
        if self.estimator is not None:
            make = getattr(self.estimator, "kernel", None)
            if make is None:
                raise InvalidInputError(
                    f"estimator {self.estimator!r} has no kernel(model, rate_hz); give an estimator such as "
                    "appell.estimation.EKF."
                )
            out._estimator_kernel = make(model, self.rate_hz)
        out._bound_from = out._binding()
        return out

    # ------------------------------------------------------------------ the law at a sample
    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The inner law at a sample instant (the hold and the delay exist in the compiled loop only)."""
        return np.asarray(self.inner(x), dtype=float)

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The inner law at a sample instant ``t`` (stateless: see :meth:`kernel` for the loop).

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``.
        """
        return np.asarray(self.inner.law(t, x), dtype=float)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx`` of the inner law at ``x`` (what the exact discretization holds)."""
        return np.asarray(self.inner.jacobian(x), dtype=float)

    # ------------------------------------------------------------------ checks of a run
    def check_run(self, solver: Solver, dt: float, t_final: float) -> None:
        """Refuse a run this loop cannot take: a solver that is not fixed-step compiled, a step that does not fit.

        Parameters
        ----------
        solver : Solver
            The run's solver.
        dt : float
            Its fixed step (s).
        t_final : float
            Its duration (s).

        Raises
        ------
        InvalidInputError
            An adaptive solver, a Python reference solver, an inner law without a compiled
            kernel, or a step ``dt`` that does not divide the sample period.
        """
        if getattr(solver, "adaptive", False) or not getattr(solver, "holds_input", False):
            raise InvalidInputError(
                f"method={solver.name!r}: {self.describe()} holds its command between samples, which needs a "
                "fixed-step solver; use method='rk4'."
            )
        if solver.backend == solver.reference:
            raise InvalidInputError(
                f"method={solver.name!r}: {self.describe()} keeps memory (samples, delay line) that only the "
                "compiled loop replays; use method='rk4' (compiled)."
            )
        why = self.inner.compiled_reason()
        if why is not None:
            raise InvalidInputError(
                f"{self.describe()} runs compiled only, and {why}; wrap a law with a compiled form (PD, "
                "CompiledFunction, SymbolicController)."
            )
        trusted = is_checked("dt", dt) and is_checked("rate_hz", self.rate_hz)  # a scenario checked the pair
        if not trusted and not divides_period(self.rate_hz, dt):
            ratio = 1.0 / (self.rate_hz * dt)
            raise InvalidInputError(
                f"dt={dt:g} s does not divide the sample period 1/{self.rate_hz:g} Hz = {1.0 / self.rate_hz:g} s "
                f"(1/(rate_hz dt) = {ratio:.6g} is not a whole number of steps); use dt="
                f"{step_for_rate(self.rate_hz, min(dt, DEFAULT_MAX_STEP)):.10g} s."
            )

    # ------------------------------------------------------------------ kernel and memory
    def _block(self) -> np.ndarray:
        """The wrapper's header, its memory zeroed and the estimator's block (the log follows it in ``g``)."""
        assert self.model is not None
        n, m = self.model.n_states, self.model.n_inputs
        est = self._estimator_kernel
        est_block = np.zeros(0) if est is None else np.asarray(est.block, dtype=float).ravel()
        n_log = 0 if est is None else len(est.log_names)
        arrays = 2 * m + n + self.delay_samples * m
        return np.concatenate(
            [
                [self.rate_hz, float(self.delay_samples), -1.0, 0.0, 0.0, 0.0, -1.0, float(n_log)],
                np.zeros(arrays),
                est_block,
            ]
        )

    def _log_width(self) -> int:
        """Floats per logged sample: ``t_k``, the held command, and with an estimator its estimate and log."""
        assert self.model is not None
        n, m = self.model.n_states, self.model.n_inputs
        est = self._estimator_kernel
        return 1 + m + (0 if est is None else n + len(est.log_names))

    def _gains(self, inner_gains: np.ndarray, log_rows: int, tail: np.ndarray | None = None) -> np.ndarray:
        """``inner g ++ block ++ log ++ [len(inner g)]`` with the absolute offsets of the estimator and the log.

        With ``tail``: that row, then ``tail`` and the row's length (a wrapper's own block
        after its inner's row, :class:`appell.actuators.Actuated`), in the same allocation.
        """
        assert self.model is not None
        o = len(inner_gains)
        block = self._block()
        n, m = self.model.n_states, self.model.n_inputs
        start = o + SAMPLED_HEADER + 2 * m + n + self.delay_samples * m
        est = self._estimator_kernel
        if est is not None:
            block[6] = float(start)
            start += len(np.asarray(est.block).ravel())
        block[3] = float(log_rows)
        block[5] = float(start)
        # one zeroed allocation (the log's pages are mapped as the run writes them): a copy of
        # the log's zeros would map each of its pages twice (a millisecond of an EKF run)
        n_row = o + len(block) + log_rows * self._log_width() + 1
        extra = np.zeros(0) if tail is None else np.asarray(tail, dtype=float).ravel()
        out = np.zeros(n_row + (0 if tail is None else len(extra) + 1))
        out[:o] = np.asarray(inner_gains, dtype=float)
        out[o : o + len(block)] = block
        out[n_row - 1] = float(o)
        if tail is not None:
            out[n_row : n_row + len(extra)] = extra
            out[-1] = float(n_row)
        return out

    def _check_bound(self) -> None:
        if self.model is None:
            raise InvalidInputError("this Sampled controller is not bound: use Sampled(...).bind(model).")

    def kernel(self) -> ControllerKernel | None:
        """The inner kernel renamed, wrapped in the sample-and-hold loop (no log: a batch's row)."""
        inner = self.inner.kernel()
        if inner is None or self.model is None:
            return None
        est = self._estimator_kernel
        tag = f"sampled-{inner.tag}" if est is None else f"sampled-{est.tag}-{inner.tag}"
        # no reference counting in the loop (40 % of a sampled run) around an allocation-free law
        # and estimator; the estimator calls the model's rhs (the C tier's never allocates)
        free = inner.allocation_free and (est is None or est.allocation_free)
        calls_rhs = inner.calls_rhs or est is not None
        key = (free, calls_rhs, inner.source)
        if self._source is None or self._source[0] != key:
            body = _KERNEL.format(header=SAMPLED_HEADER, estimate=_TRUE_STATE if est is None else _ESTIMATE)
            inner_src = inner.source.replace("def control(", "def _sampled_inner(", 1)
            parts = [HOLD_INPUT_SOURCE, inner_src]
            if est is not None:
                parts.append(est.source)
            parts.append(without_counting(body, free, calls_rhs))
            self._source = (key, "\n".join(parts))
        return ControllerKernel(self._source[1], self._gains(inner.gains, 0), tag, free, calls_rhs)

    def compiled_reason(self) -> str | None:
        """Why this controller has no kernel (an inner law without one), else ``None``."""
        return self.inner.compiled_reason()

    def gain_rows(self, values: Any) -> np.ndarray:
        """The inner law's gain rows with this wrapper's block appended (a batch varies the inner gains)."""
        self._check_bound()
        rows = self.inner.gain_rows(values)
        inner = self.inner.kernel()
        assert inner is not None
        if rows.shape[1] != len(inner.gains):  # pragma: no cover - a law's rows are its kernel's g
            raise InvalidInputError(f"{self.inner.describe()} gives gain rows of another width than its kernel's g.")
        tail = self._gains(inner.gains, 0)[len(inner.gains) :]
        return np.ascontiguousarray(np.hstack([rows, np.broadcast_to(tail, (rows.shape[0], len(tail)))]))

    def log_rows(self, t_final: float) -> int:
        """Samples a run of ``t_final`` seconds takes (the log's capacity).

        Parameters
        ----------
        t_final : float
            Duration of the run (s).
        """
        return int(math.floor(t_final * self.rate_hz + 1e-6)) + 1

    def logging_gains(self, t_final: float, tail: np.ndarray | None = None) -> np.ndarray:
        """The row ``g`` of a single stored run: the kernel's with room for the per-sample log.

        Parameters
        ----------
        t_final : float
            Duration of the run (s).
        tail : ndarray, optional
            A wrapper's block: the row is then followed by it and by the row's length (the
            layout of a wrapper's ``g``), allocated at once.
        """
        self._check_bound()
        inner = self.inner.kernel()
        assert inner is not None
        return self._gains(inner.gains, self.log_rows(t_final), tail)

    @property
    def log_names(self) -> tuple[str, ...]:
        """Names of the estimator's logged measurements (empty without an estimator)."""
        return () if self._estimator_kernel is None else tuple(self._estimator_kernel.log_names)

    def sample_log(self, g: np.ndarray) -> dict[str, np.ndarray]:
        """The per-sample log a run wrote into its row ``g``: ``t``, ``cmd``, ``xs``, ``log``, and ``rows`` (all).

        ``xs`` (what the law saw) and ``log`` (the measurements) are kept with an estimator
        only (without one the law sees the saved true state).

        Parameters
        ----------
        g : ndarray
            The run's row of the run-time array, after the run.
        """
        self._check_bound()
        assert self.model is not None
        n, m = self.model.n_states, self.model.n_inputs
        g = np.asarray(g, dtype=float)
        b = int(g[-1])
        count, start = int(g[b + 4]), int(g[b + 5])
        width = self._log_width()
        rows = g[start : start + count * width].reshape(count, width)
        return {
            "rows": rows,
            "t": rows[:, 0],
            "cmd": rows[:, 1 : 1 + m],
            "xs": rows[:, 1 + m : 1 + m + n] if self._estimator_kernel is not None else np.zeros((count, 0)),
            "log": rows[:, 1 + m + n :] if self._estimator_kernel is not None else np.zeros((count, 0)),
        }

    def log_columns(self, g: np.ndarray, t: np.ndarray) -> Mapping[str, np.ndarray]:
        """The Solution columns of a run's log on its save times ``t`` (zero-order hold).

        ``<input>_cmd`` (the held command); with an estimator ``<state>_est`` (what the law
        saw) and the estimator's measurement names. A save time before the first sample (none
        happens: the first is at 0) would read the first row.

        Parameters
        ----------
        g : ndarray
            The run's row of the run-time array, after the run.
        t : ndarray
            The run's save times (s).
        """
        assert self.model is not None
        log = self.sample_log(g)
        t = np.asarray(t, dtype=float)
        if len(log["t"]) == 0:
            return {}
        # the sample at or before each save time: row k is sample k (t_k = k / rate, the kernel's rounding)
        idx = np.clip(np.floor(t * self.rate_hz + 1e-6).astype(np.int64), 0, len(log["t"]) - 1)
        names = [f"{name}_cmd" for name in self.model.input_names]
        if self._estimator_kernel is not None:
            names += [f"{name}_est" for name in self.model.state_names] + list(self.log_names)
        # the log's rows (t_k, cmd, xs, log) as columns, each gathered at the save times when read
        return GatheredColumns(names, log["rows"][:, 1 : 1 + len(names)].T, idx)

    def describe(self) -> str:
        """One-line description."""
        est = "" if self.estimator is None else f", estimator={type(self.estimator).__name__}"
        return f"Sampled({self.inner.describe()}, rate_hz={self.rate_hz:g}, delay_samples={self.delay_samples}{est})"
