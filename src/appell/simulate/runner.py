"""One runner for single runs and batches, compiled and reference.

:func:`run_compiled` builds (or loads) the run module of the model, the solver and the
controller kernel (:func:`appell.simulate.jit.module.run_module`) and calls its
``solver_core`` for one run or its parallel ``solve_batch`` for many (one numba ``prange``
iteration per run, dynamically scheduled); a single run is the batch's code path with
``N = 1``, so the two agree bit for bit. A final-state batch of a fixed-step solver with a
lane kernel runs its ``solve_lanes`` instead (:mod:`appell.simulate.jit.lanes`: blocks of
runs in SIMD registers, threads across blocks). :func:`run_reference` integrates the closed loop
``x' = f(x, k(t, x))`` (eq. 59, :func:`closed_loop_field`) with the solver's Python
reference. Both return raw arrays; :mod:`appell.simulate.api` builds the results.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError
from appell.simulate.controller import Controller, as_controller
from appell.simulate.events import FallEvent
from appell.simulate.saving import SaveAt
from appell.simulate.solvers.base import Solver

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "RunArrays",
    "closed_loop_field",
    "compiled_reason",
    "interruptible",
    "lane_module_of",
    "lane_reason_of",
    "run_compiled",
    "run_module_of",
    "run_reference",
]


#: Fixed steps up to which a single run calls its kernel directly instead of in a worker
#: thread (:func:`interruptible`): at most ~0.1 s before Ctrl-C is seen.
SHORT_RUN_STEPS = 200_000


def closed_loop_field(
    model: Model, controller: Controller | Callable[[np.ndarray], np.ndarray] | None, u: Any = None
) -> tuple[Callable[[float, np.ndarray], np.ndarray], Callable[[float, np.ndarray], np.ndarray]]:
    """Vector field ``f(t, x)`` of the closed loop (eq. 59) and the input law ``u(t, x)``.

    ``controller`` maps states to inputs (eq. 58). Without one, ``u`` is a constant input
    vector, a callable ``u(t, x)``, or zero.

    Parameters
    ----------
    model : Model
        The model.
    controller : Controller or callable or None
        Feedback law ``u = k(x)``.
    u : array_like or callable, optional
        Open-loop input without a controller (N m).
    """
    law = as_controller(controller, model, u).law
    rhs = model._rhs_unchecked

    def field(t: float, x: np.ndarray) -> np.ndarray:
        return rhs(x, law(t, x))

    return field, law


def compiled_reason(model: Model, solver: Solver, controller: Controller) -> str | None:
    """``None`` when the compiled kernels can run this case, else why not (one line).

    Parameters
    ----------
    model : Model
        The model.
    solver : Solver
        The solver.
    controller : Controller
        The bound controller.
    """
    from appell.simulate.jit.module import model_reason

    if not solver.kernel_source:
        return f"{type(solver).__name__} has no compiled kernel"
    if model.fall is not None and model.fall.function is not None:
        return "the model's fall condition has a Python predicate, evaluated by the reference solvers only"
    return model_reason(model) or controller.compiled_reason()


def run_module_of(model: Model, solver: Solver, controller: Controller) -> ModuleType:
    """The compiled run module of this model, solver and (bound, compilable) controller.

    Parameters
    ----------
    model : Model
        The model.
    solver : Solver
        A solver with a compiled kernel.
    controller : Controller
        The bound controller (with a compiled kernel).
    """
    from appell.simulate.jit.module import run_module

    kernel = controller.kernel()
    if kernel is None:  # pragma: no cover - callers check compiled_reason first
        raise InvalidInputError(f"controller {controller.describe()} has no compiled form.")
    return run_module(model, solver.kernel(), type(solver).__name__, kernel.source, kernel.tag)


def lane_reason_of(model: Model, solver: Solver, controller: Controller, save: SaveAt) -> str | None:
    """``None`` when a batch of this case can run on the lane kernels, else why not (one line).

    The lane kernels (:mod:`appell.simulate.jit.lanes`) run fixed-step solvers that declare
    one (:attr:`Solver.lane_kernel_source`, RK4; they save every ``save.every``-th step as the
    per-run loop does), a compiled model and controller kernel without per-run memory (straight-line kernels are
    rewritten for SIMD, others run lane by lane: :mod:`appell.simulate.jit.lanes`).

    Parameters
    ----------
    model : Model
        The batch's model.
    solver : Solver
        The solver.
    controller : Controller
        The bound controller.
    save : SaveAt
        Which samples the batch keeps.
    """
    from appell.simulate.jit.lanes import lane_reason

    if solver.adaptive or not solver.lane_kernel_source:
        return f"{type(solver).__name__} has no lane kernel"
    refused = getattr(controller, "lanes_refused", None)  # a controller with per-run memory (Sampled)
    if refused:
        return str(refused)
    kernel = controller.kernel()
    if kernel is None:
        return f"controller {controller.describe()} has no compiled form"
    return lane_reason(model, solver.lane_kernel_source, kernel.source)


def lane_module_of(model: Model, solver: Solver, controller: Controller) -> ModuleType:
    """The lane module (:func:`appell.simulate.jit.lanes.lane_module`) of a batch case.

    Parameters
    ----------
    model : Model
        The batch's model.
    solver : Solver
        A solver with a lane kernel.
    controller : Controller
        The bound controller (with a compiled kernel).
    """
    from appell.simulate.jit.lanes import lane_module

    kernel = controller.kernel()
    if kernel is None:  # pragma: no cover - callers check lane_reason_of first
        raise InvalidInputError(f"controller {controller.describe()} has no compiled form.")
    name = type(solver).__name__
    return lane_module(model, solver, name, kernel.source, kernel.tag, len(kernel.gains), kernel.allocation_free)


@dataclass
class RunArrays:
    """What the kernels write, one row per run (``T, X, U`` hold one row when not stored)."""

    T: np.ndarray
    X: np.ndarray
    U: np.ndarray
    n_saved: np.ndarray
    x_final: np.ndarray
    u_final: np.ndarray
    xdot_final: np.ndarray
    istat: np.ndarray
    fstat: np.ndarray
    peak: np.ndarray
    wall: float
    settle: np.ndarray | None = None
    rate_peak: np.ndarray | None = None
    saturated: np.ndarray | None = None


def run_compiled(
    model: Model,
    solver: Solver,
    controller: Controller,
    event: FallEvent,
    save: SaveAt,
    t_final: float,
    dt: float,
    X0: np.ndarray,
    P: np.ndarray,
    G: np.ndarray,
    *,
    metrics: bool = False,
    threads: int | None = None,
    chunksize: int = 4,
    fill: float | None = None,
    lanes: bool = False,
    settle: tuple[np.ndarray, float, int, np.ndarray, np.ndarray] | None = None,
) -> RunArrays:
    """Run ``N = max(rows of X0, P, G)`` runs with the compiled kernels.

    Parameters
    ----------
    model, solver, controller, event, save
        The bound pieces of the run (see :func:`appell.simulate.api.prepare`).
    t_final, dt : float
        Duration and step / save spacing (s).
    X0, P, G : ndarray, shapes (N or 1, n), (N or 1, k), (N or 1, n_g)
        Initial states, parameter sets and controller arrays (one row is shared).
    metrics : bool
        Track peaks of ``|x|``, ``|u|`` and the input work.
    threads, chunksize
        Threads (numba's by default) and runs per scheduling chunk of a batch.
    fill : float, optional
        Initial value of the saved arrays (NaN for batches; uninitialised otherwise).
    lanes : bool
        Run the solver's lane kernel over blocks of runs (checked by :func:`lane_reason_of`;
        ``chunksize`` then counts blocks), else ``solve_batch`` / ``solver_core``.
    settle : (indices, band, every, rate_indices, thresholds), optional
        On the lane kernels: track the settling time of ``|x[indices]|`` within ``band`` at
        every ``every``-th step (:class:`~appell.simulate.settle.SettleBand`) into
        :attr:`RunArrays.settle`, the peaks of ``|x'[rate_indices]|`` over the same
        samples into :attr:`RunArrays.rate_peak`, and the fractions of them with
        ``|u_j| >= thresholds[j]`` (``SettleBand.thresholds``; an empty array for none) into
        :attr:`RunArrays.saturated`. The per-run kernels ignore it (their caller reads all
        three from the saved samples).
    """
    from appell.simulate.jit.module import call

    if lanes:
        return _run_lanes(
            model, solver, controller, event, t_final, dt, X0, P, G, metrics, threads, chunksize, settle, save, fill
        )
    mod = run_module_of(model, solver, controller)
    n, m = model.n_states, model.n_inputs
    N = max(X0.shape[0], P.shape[0], G.shape[0])
    store = save.store
    grid = save.grid(t_final, dt) if solver.adaptive else np.zeros(1)
    capacity = save.capacity(solver.adaptive, t_final, dt) if store else 1
    rows = N if store else 1
    alloc = np.empty if fill is None else (lambda shape: np.full(shape, fill))
    T, XS, US = alloc((rows, capacity)), alloc((rows, capacity, n)), alloc((rows, capacity, m))
    NS = np.zeros(N, dtype=np.int64)
    XF, UF, XDF = np.empty((N, n)), np.empty((N, m)), np.empty((N, n))
    IST = np.zeros((N, 5), dtype=np.int64)
    FST = np.zeros((N, 4))
    PEAK = np.zeros((N, n + m))
    opts = np.ascontiguousarray(solver.kernel_options(t_final, dt), dtype=float)
    scalars = (float(t_final), float(dt), grid, int(save.every), opts, event.indices, float(event.limit), store)
    if N == 1:
        args = (X0[0], P[0], G[0], *scalars, T[0], XS[0], US[0], XF[0], UF[0], XDF[0], IST[0], FST[0], PEAK[0])
        core = _c_solver(mod, n, m, args)

        def work() -> None:
            if core is not None:  # the loop in C (the C tier): nothing for numba to compile
                NS[0] = core(*args, bool(metrics))
            else:
                NS[0] = call(mod, "solver_core", *args, bool(metrics))

    else:

        def work() -> None:
            import numba

            if threads is not None:  # numba's thread count is per calling thread
                numba.set_num_threads(int(threads))
            with numba.parallel_chunksize(chunksize):
                call(mod, "solve_batch", X0, P, G, *scalars, T, XS, US, NS, XF, UF, XDF, IST, FST, PEAK, bool(metrics))

    started = time.perf_counter()
    # a short run (under ~0.1 s) is not worth a worker thread for Ctrl-C (its start and join
    # cost 0.1-0.2 ms, a few per cent of a 20 s run at dt = 1e-3)
    short = N == 1 and not solver.adaptive and t_final / dt <= SHORT_RUN_STEPS
    if short:
        work()
    else:
        interruptible(work)
    wall = time.perf_counter() - started
    return RunArrays(T, XS, US, NS, XF, UF, XDF, IST, FST, PEAK, wall)


def _run_lanes(
    model: Model,
    solver: Solver,
    controller: Controller,
    event: FallEvent,
    t_final: float,
    dt: float,
    X0: np.ndarray,
    P: np.ndarray,
    G: np.ndarray,
    metrics: bool,
    threads: int | None,
    chunksize: int,
    settle: tuple[np.ndarray, float, int, np.ndarray, np.ndarray] | None = None,
    save: SaveAt | None = None,
    fill: float | None = None,
) -> RunArrays:
    """A batch on the lane kernels (blocks of ``LANES`` runs, threads across blocks).

    With ``save.store`` the lanes save the samples the per-run fixed-step loop saves
    (``save.every``) into ``T, X, U`` (``n_saved`` of them per run).
    """
    from appell.simulate.jit.lanes import LANES
    from appell.simulate.jit.module import call
    from appell.simulate.saving import fixed_steps

    mod = lane_module_of(model, solver, controller)
    n, m = model.n_states, model.n_inputs
    N = max(X0.shape[0], P.shape[0], G.shape[0])
    XF, UF, XDF = np.empty((N, n)), np.empty((N, m)), np.empty((N, n))
    IST = np.zeros((N, 5), dtype=np.int64)
    FST = np.zeros((N, 4))
    PEAK = np.zeros((N, n + m))
    n_steps = fixed_steps(t_final, dt)
    SETTLE = np.full(N, np.nan)
    if settle is None:  # the same compiled signature: every = 0 tracks nothing
        band_of = (np.zeros(0, dtype=np.int64), math.inf, 0, np.zeros(0, dtype=np.int64), np.zeros(0))
    else:
        band_of = (
            np.ascontiguousarray(settle[0], dtype=np.int64),
            float(settle[1]),
            int(settle[2]),
            np.ascontiguousarray(settle[3], dtype=np.int64),
            np.ascontiguousarray(settle[4], dtype=float),
        )
    RPEAK = np.full((N, len(band_of[3])), np.nan)
    SAT = np.full((N, len(band_of[4])), np.nan)
    store = save is not None and save.store
    capacity = save.capacity(False, t_final, dt) if save is not None and store else 1
    rows = N if store else 1
    alloc = np.empty if fill is None else (lambda shape: np.full(shape, fill))
    T, XS, US = alloc((rows, capacity)), alloc((rows, capacity, n)), alloc((rows, capacity, m))
    NS = np.zeros(N, dtype=np.int64)
    saving = (int(save.every) if save is not None and store else 0, T, XS, US, NS)

    def work() -> None:
        import numba

        if N <= LANES:  # one block: no thread pool (its launch costs more than a short block)
            call(mod, "_lane_block", X0, P, G, 0, float(dt), n_steps, event.indices, float(event.limit),
                 bool(metrics), *band_of, XF, UF, XDF, IST, FST, PEAK, SETTLE, RPEAK, SAT, *saving)  # fmt: skip
            return
        if threads is not None:
            numba.set_num_threads(int(threads))
        with numba.parallel_chunksize(chunksize):
            call(mod, "solve_lanes", X0, P, G, float(dt), n_steps, event.indices, float(event.limit),
                 *band_of, XF, UF, XDF, IST, FST, PEAK, SETTLE, RPEAK, SAT, bool(metrics), *saving)  # fmt: skip

    started = time.perf_counter()
    interruptible(work)
    wall = time.perf_counter() - started
    got = (SETTLE, RPEAK, SAT if len(band_of[4]) else None) if settle is not None else (None, None, None)
    return RunArrays(T, XS, US, NS, XF, UF, XDF, IST, FST, PEAK, wall, *got)


def _c_solver(mod: Any, n: int, m: int, args: tuple[Any, ...]) -> Callable[..., int] | None:
    """The run module's ``solver_core`` in C (:mod:`appell.simulate.jit.crun`) where it takes ``args``."""
    from appell.simulate.jit import crun

    core = crun.solver_of(mod, n, m)
    if core is None or not crun.accepts(crun.entry_kinds(n, m), (*args, False)):
        return None
    return core


def interruptible(work: Callable[[], None]) -> None:
    """Run a compiled kernel so that Ctrl-C stops the caller at once.

    The kernels release the GIL (``nogil``) and cannot see Python's signals, so from the
    main thread they run in a worker thread while the main thread waits in short joins:
    SIGINT raises :class:`KeyboardInterrupt` in the caller within a fraction of a second
    (the CLI then removes its staging folder and exits with 130). The abandoned kernel
    finishes its run in the background, bounded by the run's step budget; its results are
    discarded. From other threads (Dask workers, a user's pool) the kernel runs directly.
    """
    if threading.current_thread() is not threading.main_thread():
        work()
        return
    failure: list[BaseException] = []

    def target() -> None:
        try:
            work()
        except BaseException as exc:  # handed to the caller below
            failure.append(exc)

    worker = threading.Thread(target=target, name="appell-kernel", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.05)
    if failure:
        raise failure[0]


def run_reference(
    model: Model,
    solver: Solver,
    controller: Controller,
    event: FallEvent,
    save: SaveAt,
    t_final: float,
    dt: float,
    x0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str, str, float]:
    """One run with the solver's Python reference: ``(t, x, u, status, message, wall)``.

    Parameters
    ----------
    model : Model
        The model.
    solver : Solver
        The solver (its Python reference).
    controller : Controller
        The bound controller.
    event : FallEvent
        The fall event that ends the run.
    save : SaveAt
        Which samples to keep.
    t_final : float
        Duration (s).
    dt : float
        Fixed step, or the spacing of the saved samples (s).
    x0 : ndarray
        Initial state, shape ``(n,)``.
    """
    rhs = model._rhs_unchecked
    law = controller.law
    calls = [0]
    held: list[np.ndarray] = []
    hold = bool(getattr(controller, "hold_input", False))
    stages = int(getattr(solver, "stages", 4))

    def field(t: float, x: np.ndarray) -> np.ndarray:
        if not hold:
            return rhs(x, law(t, x))
        # a fixed-step Runge-Kutta method calls the field once per stage, the first at the
        # step's start (prepare admits held inputs only with those): that input is held
        if calls[0] % stages == 0:
            held[:] = [np.asarray(law(t, x), dtype=float)]
        calls[0] += 1
        return rhs(x, held[0])

    started = time.perf_counter()
    t, x, status, message = solver.reference_run(field, x0, t_final, dt, save, event)
    wall = time.perf_counter() - started
    with np.errstate(all="ignore"):
        u = np.array([law(ti, xi) for ti, xi in zip(t, x)]).reshape(len(t), model.n_inputs)
    return t, x, u, status, message, wall
