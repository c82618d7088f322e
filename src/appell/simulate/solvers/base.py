"""The solver protocol, the registry of methods, and the kernels every solver shares.

A solver is one module of this package holding its tableau, its Python reference and its
compiled kernel (the manner of diffrax: the vector field, the solver, the saving and the
event are separate objects, combined by :mod:`appell.simulate.runner`). An explicit
Runge–Kutta method is its tableau (:class:`~appell.simulate.solvers.tableau.ExplicitRungeKutta`
instance passed to :func:`register`: the loops are generated); any other solver is a subclass
of :class:`Solver` decorated with :func:`register`:

* ``kernel_source`` — numba source of ``solver_core(x0, p, g, t_final, dt, grid,
  save_every, opts, fall_idx, fall, store, T, X, U, xf, uf, xdf, istat, fstat, peak,
  metrics)``: one run of the closed loop from ``x0`` with parameters ``p`` and controller
  arguments ``g``, saving ``T, X, U`` (every ``save_every``-th step of a fixed-step method,
  or at the times ``grid`` of an adaptive one) when ``store``, stopping on the fall event
  ``_fell(x, fall_idx, fall)``, tracking the peaks and input work with
  ``_update_metrics`` when ``metrics``, writing the final state, input and derivative
  with ``_finish`` and the statistics ``istat = (status, accepted, rejected, n_fev,
  reason)``, ``fstat[0] = t_end``; it returns the number of saved samples. It may call
  ``rhs(x, u, p, out)``, ``control(t, x, p, g, u)``, ``field(t, x, p, g, u, out)``,
  ``_save(j, t, x, p, g, u, T, X, U)`` and the constants ``N_STATES``, ``N_INPUTS``.
  In the stage loop call ``control`` and ``rhs`` directly: LLVM does not inline the
  ``field`` wrapper around the large rhs, and the call costs about half the speed.
* ``step`` (fixed-step methods) — one step of the Python reference, or
  :meth:`Solver.reference_run` for a reference of another form (scipy's DOP853).
* :meth:`Solver.kernel_options` — the float array ``opts`` the kernel reads (step count,
  tolerances, ...).

The registry gives each solver the method names ``"<name>"`` (compiled where possible,
else the reference), ``"<name>-compiled"`` and ``"<name>-<reference>"``
(:data:`METHODS`, :func:`get_solver`). Nothing else changes when a solver is added.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np

from appell.errors import InvalidInputError
from appell.simulate.solution import FELL, FINISHED, NON_FINITE

if TYPE_CHECKING:  # pragma: no cover
    from appell.simulate.events import FallEvent
    from appell.simulate.saving import SaveAt

__all__ = [
    "ADAPTIVE_KERNELS",
    "BATCH_KERNEL",
    "ENTRY_POINT_GROUP",
    "FIELD_KERNELS",
    "METHODS",
    "METRICS_KERNEL",
    "SOLVERS",
    "Solver",
    "VectorField",
    "get_solver",
    "load_plugins",
    "method_names",
    "register",
]

VectorField = Callable[[float, np.ndarray], np.ndarray]

#: ``field`` (the closed loop ``x' = f(x, k(t, x))`` of eq. 59), ``_finish``, ``_save`` and ``_store``.
#: The saved samples are written with streaming stores (:mod:`appell.simulate.jit.intrinsics`):
#: nothing in a kernel reads them back, and ordinary stores would pull every line into the cache.
FIELD_KERNELS = '''
from appell.simulate.jit.intrinsics import store_fence, stream_store

@njit(**(_JIT | _INNER | _ONCE))
def field(t, x, p, g, u, out):
    """Closed-loop vector field x' = f(x, k(t, x)) (eq. 59)."""
    control(t, x, p, g, u)
    rhs(x, u, p, out)


@njit(**(_JIT | _INNER))
def _finish(t, x, p, g, xf, uf, xdf):
    for i in range(N_STATES):
        xf[i] = x[i]
    field(t, x, p, g, uf, xdf)
    store_fence()  # the streamed samples are complete before another thread reads them


@njit(**(_JIT | _INNER))
def _save(j, t, x, p, g, u, T, X, U):
    """Save sample j (time, state and the input k(t, x)); returns j + 1."""
    control(t, x, p, g, u)
    return _store(j, t, x, u, T, X, U)


@njit(**(_JIT | _INNER))
def _store(j, t, x, u, T, X, U):
    """Save sample j with the input u already evaluated at (t, x); returns j + 1."""
    stream_store(T, j, t)
    row = X[j]
    for i in range(N_STATES):
        stream_store(row, i, x[i])
    row = U[j]
    for i in range(N_INPUTS):
        stream_store(row, i, u[i])
    return j + 1
'''

#: What the adaptive kernels (the generated explicit loop of :mod:`.tableau`, which DOP853 uses,
#: and Radau) share around their steps: the start (metrics, the samples at t = 0), the stop at a
#: located fall, and the end (the grid times left, ``_finish``, the statistics). The solver's
#: own parts (the stages, the dense output that locates the event and fills the grid) stay in
#: its kernel.
ADAPTIVE_KERNELS = '''

@njit(**(_JIT | _INNER | _ONCE))
def _adaptive_start(y, p, g, u, c, peak, pw, fstat, metrics, grid, store, T, X, U):
    """Zero the statistics, start the metrics and save the grid times <= 0; returns (j, jg)."""
    for i in range(fstat.shape[0]):
        fstat[i] = 0.0
    control(0.0, y, p, g, u)
    if metrics:
        for i in range(peak.shape[0]):
            peak[i] = 0.0
        _update_metrics(y, u, p, c, peak, 0.0, pw, fstat)
    j = np.int64(0)  # not a literal 0: one compiled _save, not one more for the literal
    jg = 0
    while jg < grid.shape[0] and grid[jg] <= 0.0:
        if store:
            j = _save(j, grid[jg], y, p, g, u, T, X, U)
        jg += 1
    return j, jg


@njit(**(_JIT | _INNER | _ONCE))
def _adaptive_fall(j, t_stop, y_stop, h_stop, p, g, u, c, peak, pw, fstat, metrics, store, T, X, U):
    """The run stops at the located fall (t_stop, y_stop), h_stop after the step's start; returns j."""
    control(t_stop, y_stop, p, g, u)
    if metrics:
        _update_metrics(y_stop, u, p, c, peak, h_stop, pw, fstat)
    if store:
        j = _save(j, t_stop, y_stop, p, g, u, T, X, U)
    return j


@njit(**(_JIT | _INNER | _ONCE))
def _adaptive_end(status, reason, n_acc, n_rej, nfev, j, jg, grid, t, y, p, g, u, store, T, X, U,
                  xf, uf, xdf, istat, fstat):
    """Save the grid times that round to t_final (a finished run), finish, write the statistics; returns j."""
    if status == 0:
        while jg < grid.shape[0]:
            if store:
                j = _save(j, grid[jg], y, p, g, u, T, X, U)
            jg += 1
    _finish(t, y, p, g, xf, uf, xdf)
    istat[0] = status
    istat[1] = n_acc
    istat[2] = n_rej
    istat[3] = nfev
    istat[4] = reason
    fstat[0] = t
    return j
'''

#: ``_update_metrics``: peaks of |x|, |u| and the trapezoidal input work.
METRICS_KERNEL = '''

@njit(**(_JIT | _INNER))
def _update_metrics(x, u, p, c, peak, dt, pw, fst):
    """Peaks of |x|, |u| and the trapezoidal input work (fst[1] = int |P_j|, fst[2] = int P)."""
    n = N_STATES
    for i in range(n):
        v = abs(x[i])
        if v > peak[i]:
            peak[i] = v
    for j in range(N_INPUTS):
        v = abs(u[j])
        if v > peak[n + j]:
            peak[n + j] = v
    power_coeffs(x, p, c)
    pa = 0.0
    pn = 0.0
    for j in range(N_INPUTS):
        w = u[j] * c[j]
        pa += abs(w)
        pn += w
    if dt > 0.0:
        fst[1] += 0.5 * dt * (pw[0] + pa)
        fst[2] += 0.5 * dt * (pw[1] + pn)
    pw[0] = pa
    pw[1] = pn
'''

#: ``solve_batch``: runs i = 0..N-1 of ``solver_core`` in parallel (one run is N = 1).
BATCH_KERNEL = '''
@njit(**_JIT_PARALLEL)
def solve_batch(X0, P, G, t_final, dt, grid, save_every, opts, fall_idx, fall, store,
                T, X, U, NS, XF, UF, XDF, IST, FST, PEAK, metrics):
    """Runs i = 0..N-1 in parallel (rows of X0, P, G broadcast when they have one)."""
    for k in prange(XF.shape[0]):
        i = np.int64(k)
        ix = i if X0.shape[0] > 1 else np.int64(0)
        ip = i if P.shape[0] > 1 else np.int64(0)
        ig = i if G.shape[0] > 1 else np.int64(0)
        js = i if store else np.int64(0)
        # a stateful controller keeps per-run memory after its gains in g: a shared row is copied,
        # a run's own row (one run, or one row per run) is written in place for the caller to read
        g = G[ig] if G.shape[0] > 1 or XF.shape[0] == 1 else G[ig].copy()
        NS[i] = solver_core(X0[ix], P[ip], g, t_final, dt, grid, save_every, opts, fall_idx,
                            fall, store, T[js], X[js], U[js], XF[i], UF[i], XDF[i], IST[i],
                            FST[i], PEAK[i], metrics)
'''


@dataclass(frozen=True)
class Solver:
    """Base class of the integration methods.

    Attributes
    ----------
    name : str
        Method name (``simulate(method=...)``).
    order : int
        Order of accuracy.
    adaptive : bool
        Whether the step size is controlled (saving on a time grid) or fixed (saving every
        k-th step).
    backend : str
        ``"auto"`` (compiled where the model and controller allow it, else the reference),
        ``"compiled"`` (or an error saying why not) or :attr:`reference` (the Python
        reference).
    """

    name: str = ""
    order: ClassVar[int] = 0
    adaptive: ClassVar[bool] = False
    backend: str = "auto"
    #: Name of the reference backend (``"python"``, ``"scipy"``).
    reference: ClassVar[str] = "python"
    #: Numba source defining ``solver_core`` (see the module docstring).
    kernel_source: ClassVar[str] = ""
    #: Numba source of ``solve_lanes`` over blocks of runs (see :mod:`appell.simulate.jit.lanes`);
    #: empty when the solver has no lane kernel (batches then run ``solve_batch``).
    lane_kernel_source: ClassVar[str] = ""
    #: Whether each instance generates its kernel from its data (a tableau) rather than the
    #: class holding :attr:`kernel_source`.
    generates_kernel: ClassVar[bool] = False

    def __post_init__(self) -> None:
        if self.backend not in self.backends:
            raise InvalidInputError(
                f"backend={self.backend!r} is not available for {type(self).__name__}; "
                f"choose one of {', '.join(self.backends)}."
            )

    @property
    def backends(self) -> tuple[str, ...]:
        """The backends this solver offers."""
        return ("auto", "compiled", self.reference) if self.kernel_source else ("auto", self.reference)

    # ------------------------------------------------------------------ compiled
    def kernel(self) -> str:
        """The numba source of ``solver_core`` (default: :attr:`kernel_source`)."""
        return self.kernel_source

    def kernel_options(self, t_final: float, dt: float) -> np.ndarray:
        """Float array ``opts`` of the kernel (default: ``[number of fixed steps]``).

        Parameters
        ----------
        t_final : float
            Duration of the run (s).
        dt : float
            Fixed step (s).
        """
        from appell.simulate.saving import fixed_steps

        return np.array([float(fixed_steps(t_final, dt))])

    @staticmethod
    def lane_rows(n: int, m: int) -> tuple[tuple[str, int], ...]:
        """Rows ``(name, count)`` the lane kernel keeps in the block buffer beyond the shared ones.

        ``n`` states, ``m`` inputs; the lane kernel reads them as ``S[O_<name> + ...]``
        (see :mod:`appell.simulate.jit.lanes`).

        Parameters
        ----------
        n : int
            Number of states.
        m : int
            Number of inputs.
        """
        return ()

    # ------------------------------------------------------------------ reference
    @staticmethod
    def step(f: VectorField, t: float, x: np.ndarray, dt: float) -> np.ndarray:  # pragma: no cover - abstract
        """One step of size ``dt`` from ``(t, x)`` (fixed-step methods).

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
        raise NotImplementedError

    def reference_run(
        self, field: VectorField, x0: np.ndarray, t_final: float, dt: float, save: SaveAt, event: FallEvent
    ) -> tuple[np.ndarray, np.ndarray, str, str]:
        """The Python reference run: ``(t, x, status, message)``.

        The default is the fixed-step loop over :meth:`step` with the same step sequence,
        saving and fall event as the compiled kernels.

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
        from appell.simulate.events import status_message
        from appell.simulate.saving import fixed_steps

        n_steps = fixed_steps(t_final, dt)
        every = save.every
        ts = [0.0]
        xs = [x0.copy()]
        x = x0.copy()
        status = FINISHED
        t_end = 0.0
        for k in range(1, n_steps + 1):
            t_prev = (k - 1) * dt
            with np.errstate(all="ignore"):
                try:
                    x_new = self.step(field, t_prev, x, dt)
                except (FloatingPointError, ValueError, ZeroDivisionError, np.linalg.LinAlgError):
                    x_new = np.full_like(x, np.nan)
            t_new = k * dt
            if not np.all(np.isfinite(x_new)):
                status = NON_FINITE
                if ts[-1] != t_prev:
                    ts.append(t_prev)
                    xs.append(x.copy())
                break
            x = x_new
            t_end = t_new
            if event.fell(x):
                status = FELL
                ts.append(t_new)
                xs.append(x.copy())
                break
            if k % every == 0 or k == n_steps:
                ts.append(t_new)
                xs.append(x.copy())
        code = (FINISHED, FELL, NON_FINITE).index(status)
        return np.array(ts), np.array(xs), status, status_message(code, 0, t_end, t_final, event)


#: Registered solver classes by name.
SOLVERS: dict[str, type[Solver]] = {}

#: Method name -> (solver class, backend).
METHODS: dict[str, tuple[type[Solver], str]] = {}

#: Solvers registered as instances (a tableau: :class:`~appell.simulate.solvers.tableau.ExplicitRungeKutta`), by name.
_PROTOTYPES: dict[str, Solver] = {}

#: Entry-point group through which installed packages add solvers: each entry point names a
#: :class:`Solver` instance (a tableau) or subclass, registered on first use.
ENTRY_POINT_GROUP = "appell.solvers"

S = TypeVar("S", bound="type[Solver] | Solver")


def register(solver: S) -> S:
    """Make a solver available by name: a :class:`Solver` subclass (decorator) or an instance.

    An instance is a solver given by its data, such as an
    :class:`~appell.simulate.solvers.tableau.ExplicitRungeKutta` tableau; ``get_solver``
    then returns copies of it with the method's backend and options. The solver is
    reachable as ``"<name>"``, ``"<name>-compiled"`` and ``"<name>-<reference>"`` (see
    :data:`METHODS`) from ``simulate``, scenario files (``[solver] method``) and sweeps.

    Raises
    ------
    InvalidInputError
        For something that is not a solver, or a solver without a name.
    """
    if isinstance(solver, Solver):
        cls: type[Solver] = type(solver)
        name = solver.name
        if not (isinstance(name, str) and name):
            raise InvalidInputError(f"register({solver!r}): the solver has no name; give it name='...'.")
        has_kernel = bool(solver.kernel_source)
    elif isinstance(solver, type) and issubclass(solver, Solver):
        cls = solver
        name = cls.name if isinstance(cls.name, str) and cls.name else cls.__name__.lower()
        has_kernel = bool(cls.kernel_source) or cls.generates_kernel
    else:
        raise InvalidInputError(
            f"register({solver!r}): a solver is a subclass or an instance of appell.simulate.Solver "
            "(e.g. appell.simulate.solvers.ExplicitRungeKutta(name=..., c=..., a=..., b=..., order=...))."
        )
    key = name.lower()
    if not key.replace("_", "").replace("-", "").isalnum():
        raise InvalidInputError(f"solver name {name!r} must be a word (letters, digits, '_' or '-').")
    for old in [k for k, (_, backend) in METHODS.items() if _solver_name(k, backend) == key]:
        METHODS.pop(old)  # a re-registration replaces every method name of the old one
    SOLVERS[key] = cls
    if isinstance(solver, Solver):
        _PROTOTYPES[key] = solver
    else:
        _PROTOTYPES.pop(key, None)
    _default_solvers.clear()
    METHODS[key] = (cls, "auto")
    if has_kernel:
        METHODS[f"{key}-compiled"] = (cls, "compiled")
    METHODS[f"{key}-{cls.reference}"] = (cls, cls.reference)
    return solver


def _solver_name(method: str, backend: str) -> str:
    # the solver name of a method name ("rk4-python" -> "rk4")
    return method if backend == "auto" else method.rsplit("-", 1)[0]


def load_plugins() -> None:
    """Register the solvers of installed packages (entry-point group ``appell.solvers``), once.

    A plug-in that does not import, or names something that is not a solver, is reported
    when its name is asked for (:func:`get_solver`), not here.
    """
    for ep in _solver_entry_points().values():
        if ep.name.lower() in SOLVERS or ep.name in _plugin_errors:
            continue
        try:
            solver = ep.load()
            if isinstance(solver, Solver) and solver.name != ep.name:  # the entry point's name is the method name
                solver = dataclasses.replace(solver, name=ep.name)
            register(solver)
        except Exception as exc:  # a broken plug-in must not break the built-in solvers
            _plugin_errors[ep.name] = f"{type(exc).__name__}: {exc}"


_plugin_errors: dict[str, str] = {}


@functools.cache
def _solver_entry_points() -> dict[str, Any]:
    from importlib.metadata import entry_points

    try:
        return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}
    except Exception:  # pragma: no cover - broken metadata of some other package
        return {}


def method_names() -> list[str]:
    """Every method name a scenario or ``simulate`` accepts (plug-ins included)."""
    load_plugins()
    return list(METHODS)


def get_solver(method: str | Solver, **options: Any) -> Solver:
    """Solver instance from a method name (see :data:`METHODS`) or pass an instance through.

    ``options`` (e.g. ``rtol``, ``atol``; ``None`` values are ignored) go to the solvers
    that take them.

    Parameters
    ----------
    method : str or Solver
        A registered method name, or a solver (returned as it is).
    **options
        Solver options (``rtol``, ``atol``, ...); ``None`` values are ignored.
    """
    if isinstance(method, Solver):
        return method
    key = str(method).lower()
    if key not in METHODS:
        load_plugins()
    if key not in METHODS:
        broken = _plugin_errors.get(_solver_name(key, "compiled")) or _plugin_errors.get(key)
        if broken is not None:
            raise InvalidInputError(f"method={method!r}: the solver plug-in {method!r} does not load ({broken}).")
        raise InvalidInputError(f"method={method!r} is not a known solver; choose one of {', '.join(METHODS)}.")
    cls, backend = METHODS[key]
    if not any(v is not None for v in options.values()):  # the defaults: one frozen instance per method
        known = _default_solvers.get(key)
        if known is not None and type(known) is cls:
            return known
    accepted = {f.name for f in dataclasses.fields(cls)}
    prototype = _PROTOTYPES.get(_solver_name(key, backend))
    if not (prototype if prototype is not None else cls).adaptive:
        accepted -= {"rtol", "atol", "max_steps"}  # a fixed-step method has no tolerances
    ignored = [k for k, v in options.items() if v is not None and k not in accepted]
    if ignored:  # an option the method would silently ignore is a mistake, not a default
        takes = {n.split("-")[0] for n, (c, b) in METHODS.items() if _adaptive(n, c, b) and ignored[0] in _fields(c)}
        adaptive = ", ".join(sorted(takes))
        raise InvalidInputError(
            f"{ignored[0]}={options[ignored[0]]!r} does not apply to method={key!r}, which takes the fixed step dt; "
            f"leave {ignored[0]} out, or choose an adaptive method ({adaptive or 'none takes it'})."
        )
    opts = {k: v for k, v in options.items() if v is not None and k in accepted}
    if not opts and type(_default_solvers.get(key)) is cls:  # only options this solver does not take
        return _default_solvers[key]
    if prototype is not None:
        solver = dataclasses.replace(prototype, name=key, backend=backend, **opts)
    else:
        solver = cls(name=key, backend=backend, **opts)
    if not opts:
        _default_solvers[key] = solver
    return solver


_default_solvers: dict[str, Solver] = {}


def _adaptive(name: str, cls: type, backend: str) -> bool:
    """Whether the solver registered as ``name`` steps adaptively (a tableau decides by its pair)."""
    prototype = _PROTOTYPES.get(_solver_name(name, backend))
    return bool(prototype.adaptive if prototype is not None else getattr(cls, "adaptive", False))


def _fields(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else set()


#: Smallest relative tolerance an adaptive solver accepts: 100 x machine precision (below it
#: no step size can meet the tolerance and the run would only spend its step budget).
MIN_RTOL = 100 * float(np.finfo(float).eps)
#: ``rtol`` must be below this: ``rtol >= 1`` accepts any relative error.
MAX_TOLERANCE = 1.0
#: ``atol`` must be below this (SI: 1 mrad, 1 mm, 1 mm/s): the error control of a state near 0
#: is ``atol`` alone, and the perturbations runs start from and settle to are of this order
#: (Table 3 set 1 is 1 deg = 17 mrad); a larger ``atol`` lets the solver step over their motion
#: (``atol = 0.9`` ends a 1 deg run 0.03 deg off, silently).
MAX_ATOL = 1e-3


def check_tolerance(name: str, value: Any) -> float:
    """A positive finite tolerance (``rtol`` at least :data:`MIN_RTOL`), else an error naming it."""
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0):
        raise InvalidInputError(f"{name}={value!r} must be a positive finite tolerance.")
    if name == "rtol" and value < MIN_RTOL:
        raise InvalidInputError(
            f"rtol={value:g} is below {MIN_RTOL:.3g} (100 x machine precision), which no step size can meet; "
            "give rtol >= 1e-13."
        )
    if name == "rtol" and value >= MAX_TOLERANCE:
        raise InvalidInputError(
            f"rtol={value:g} is not below {MAX_TOLERANCE:g}: a relative error of 100 % or more per step is no "
            "error control; give e.g. rtol=1e-8."
        )
    if name == "atol" and value >= MAX_ATOL:
        raise InvalidInputError(
            f"atol={value:g} is not below {MAX_ATOL:g}: an absolute error of 1 mrad (0.06 deg), 1 mm or 1 mm/s "
            "per step is already the size of the perturbations a run starts from and settles to (1 deg = 17 mrad), "
            "so a larger one lets the solver step over their motion; give e.g. atol=1e-10."
        )
    return float(value)
