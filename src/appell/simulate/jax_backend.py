"""A JAX backend for batches of fixed-step runs (optional extra ``appell[jax]``).

:func:`simulate_batch_jax` runs the same closed loop as
``simulate_batch(model, ..., method="rk4", save="final")``: the model's equations of motion
``M(q) sigma' = F(q, sigma, u)``, ``q' = W(q) sigma`` (eqs. 19 and 51) closed by the
controller ``u = k(t, x)`` (eq. 58), integrated by classical RK4 (section 4.3) with the fall
event of the model. Here the step loop is a :func:`jax.lax.scan`, the runs are mapped by
:func:`jax.vmap` and the whole batch is one XLA program, so it runs on whatever
:func:`jax.devices` offers (CPU, GPU, TPU).

Nothing is written by hand for a model: the numba kernels the compiled solvers use —
``rhs(x, u, p, out)`` of :meth:`~appell.models.base.Model.rhs_kernel_source` (the generated
common subexpressions and the unrolled sparse LDL^T solve of the symmetric ``M``),
``control(t, x, p, g, u)`` of the controller's :meth:`~appell.control.base.Controller.kernel`
and ``power_coeffs(x, p, out)`` of the input power — are translated statement by statement
into JAX functions (:func:`translate_kernel`): an in-place store ``out[i] = v`` becomes
``out = out.at[i].set(v)``, loops over constant ranges unroll, the math functions are
:mod:`jax.numpy`'s. The arithmetic is therefore the numba kernel's, operation for
operation, up to where each compiler fuses a multiply and an add into one FMA instruction
(both do, each where it chooses), and the final states agree with the numba path to
rounding (1e-12 on runs that stay up).
A model whose ``M`` is not symmetric (the ``"dense"`` variant) is solved by the same
partial-pivoting Gaussian elimination as its numba kernel; an implicit model (numeric
solves with data-dependent branches, e.g. the Whipple bicycle) is refused with the reason.

Precision: every array is float64. JAX defaults to float32; this module does not change the
global setting (``jax.config.update("jax_enable_x64", True)``) but traces and runs under the
scoped ``jax.enable_x64(True)`` context, so the rest of a user's JAX program is untouched.
"""

from __future__ import annotations

import ast
import math
import textwrap
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.simulate.controller import Controller
    from appell.simulate.solution import BatchResult

__all__ = ["EXACT_OPTIONS", "available", "jax_devices", "simulate_batch_jax", "translate_kernel"]

_DEFAULT = object()
_lock = threading.RLock()
_programs: dict[tuple[Any, ...], Callable[..., Any]] = {}
#: XLA options of the ``exact`` programs. LLVM's backend optimisation fuses ``a * b + c`` into
#: one FMA instruction (one rounding instead of two), where it sees fit; the exact programs
#: compile without it, so that their arithmetic is the expressions' as written, the same on
#: every CPU (the numba kernels fuse, as ``gcc -O3`` does: neither form is theirs bit for bit).
EXACT_OPTIONS: dict[str, Any] = {"xla_backend_optimization_level": 0}

_power_known: dict[tuple[str, str, str], bool] = {}

#: Names of the math functions the generated scalar code imports (``math`` / ``numpy``).
_MATH = (
    "sin", "cos", "tan", "sqrt", "exp", "log", "arctan2", "arcsin", "arccos", "arctan",
    "sinh", "cosh", "tanh", "sign", "minimum", "maximum", "floor", "ceil",
)  # fmt: skip


def _jax() -> Any:
    try:
        import jax
    except ImportError:
        raise InvalidInputError(
            "the JAX backend needs jax, which is not installed; install the extra: pip install 'appell[jax]' "
            "(or pip install 'jax[cpu]')."
        ) from None
    return jax


def available() -> bool:
    """Whether jax can be imported (the ``appell[jax]`` extra is installed)."""
    try:
        import jax  # noqa: F401
    except ImportError:
        return False
    return True


def jax_devices() -> list[dict[str, str]]:
    """The devices JAX sees, as ``{"platform": ..., "kind": ...}`` (``[]`` without jax)."""
    if not available():
        return []
    import jax

    return [{"platform": d.platform, "kind": str(getattr(d, "device_kind", d.platform))} for d in jax.devices()]


# ---------------------------------------------------------------------------- translation
class _Stores(ast.NodeTransformer):
    """``a[i] = v`` -> ``a = a.at[i].set(v)``; ``a[i] op= v`` -> ``a = a.at[i].set(a[i] op v)``."""

    def visit_FunctionDef(self, node: ast.FunctionDef) -> Any:
        node.decorator_list = []
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant):
            body = body[1:]  # the docstring
        node.body = [self.visit(s) for s in body] or [ast.Pass()]
        return node

    @staticmethod
    def _store(target: ast.Subscript, value: ast.expr) -> ast.Assign:
        if not isinstance(target.value, ast.Name):
            raise InvalidInputError(f"cannot translate the store {ast.unparse(target)!r} to JAX (a named array only).")
        name = target.value.id
        at = ast.Subscript(ast.Attribute(ast.Name(name, ast.Load()), "at", ast.Load()), target.slice, ast.Load())
        call = ast.Call(ast.Attribute(at, "set", ast.Load()), [value], [])
        return ast.Assign([ast.Name(name, ast.Store())], call)

    def visit_Assign(self, node: ast.Assign) -> Any:
        if len(node.targets) == 1 and isinstance(node.targets[0], ast.Subscript):
            return self._store(node.targets[0], node.value)
        return node

    def visit_AugAssign(self, node: ast.AugAssign) -> Any:
        if isinstance(node.target, ast.Subscript):
            load = ast.Subscript(node.target.value, node.target.slice, ast.Load())
            return self._store(node.target, ast.BinOp(load, node.op, node.value))
        return node


class _NumpyShim:
    """``np`` inside translated kernels: :mod:`jax.numpy`, with numba's scalar idioms mapped."""

    def __init__(self, jnp: Any) -> None:
        self._jnp = jnp

    def __getattr__(self, name: str) -> Any:
        if name == "empty":
            return lambda shape, dtype=None: self._jnp.zeros(shape, dtype=dtype or self._jnp.float64)
        if name in ("int64", "intp", "int32"):
            return lambda v: v  # loop counters stay Python integers (the loops unroll)
        if name == "float64":
            return lambda v: self._jnp.asarray(v, self._jnp.float64)
        if name == "nan":
            return math.nan
        return getattr(self._jnp, name)


def _namespace(constants: dict[str, Any]) -> dict[str, Any]:
    jax = _jax()
    jnp = jax.numpy
    ns: dict[str, Any] = {name: getattr(jnp, name) for name in _MATH}
    ns.update(
        {
            "np": _NumpyShim(jnp),
            "zeros": lambda shape, dtype=None: jnp.zeros(shape, dtype=dtype or jnp.float64),
            "abs": jnp.abs,
            "fabs": jnp.abs,
            "atan2": jnp.arctan2,
            "asin": jnp.arcsin,
            "acos": jnp.arccos,
            "atan": jnp.arctan,
            "pi": math.pi,
            "prange": range,
            "min": jnp.minimum,
            "max": jnp.maximum,
        }
    )
    ns.update(constants)
    return ns


def translate_kernel(
    source: str, names: tuple[str, ...], returns: dict[str, str], constants: dict[str, Any]
) -> dict[str, Callable[..., Any]]:
    """JAX functions from the numba source of straight-line kernels.

    Parameters
    ----------
    source : str
        Numba source (``@njit`` functions writing into argument arrays), e.g. a model's
        :meth:`~appell.models.base.Model.rhs_kernel_source` or a controller kernel.
    names : tuple of str
        The functions to return.
    returns : dict
        Function name -> the argument it writes (``{"rhs": "out", "control": "u"}``): the
        translated function returns that array, updated functionally.
    constants : dict
        Module constants the source uses (``N_STATES``, ``N_INPUTS``, ...).

    Returns
    -------
    dict of str to callable
        Pure functions of JAX arrays, with the arithmetic of the source in the same order.
    """
    tree = _Stores().visit(ast.parse(textwrap.dedent(source)))
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name in returns:
            target = returns[node.name]
            if target not in [a.arg for a in node.args.args]:
                raise InvalidInputError(f"kernel {node.name} has no argument {target!r} to return.")
            node.body.append(ast.Return(ast.Name(target, ast.Load())))
    ast.fix_missing_locations(tree)
    ns = _namespace(constants)
    exec(compile(tree, "<appell-jax kernel>", "exec"), ns)
    missing = [n for n in names if n not in ns]
    if missing:
        raise InvalidInputError(f"the kernel source defines no function {missing[0]!r}.")
    return {n: ns[n] for n in names}


def _dense_rhs(model_cls: type[Model], constants: dict[str, Any]) -> Callable[..., Any]:
    """Rhs of a model with a non-symmetric ``M``: the numba kernel's pivoting elimination."""
    from appell.codegen.parse import RE_DEF
    from appell.mechanics.codegen import namespace_source  # noqa: F401 - the layout is the codegen's

    jax = _jax()
    jnp = jax.numpy
    source = model_cls.numeric_code()["core_scalar"]
    head = RE_DEF.match(source.split("\n", 1)[0])
    fname = head.group(1) if head else "core_scalar"
    core = translate_kernel(source, (fname,), {}, constants)[fname]
    n = len(model_cls.sigma_names)

    def rhs(x: Any, u: Any, p: Any, out: Any) -> Any:
        M, F, qd = core(x, u, p)
        A = [[M[i, j] for j in range(n)] for i in range(n)]
        F = F.reshape(-1)  # a column is written 1-D by the code generator
        b = [F[i] for i in range(n)]
        for k in range(n):
            # partial pivoting, first maximum (``v > best`` in the numba kernel)
            col = jnp.stack([jnp.abs(A[i][k]) for i in range(k, n)])
            piv = jnp.argmax(col) + k
            for i in range(k + 1, n):
                swap = piv == i
                for j in range(k, n):
                    A[k][j], A[i][j] = jnp.where(swap, A[i][j], A[k][j]), jnp.where(swap, A[k][j], A[i][j])
                b[k], b[i] = jnp.where(swap, b[i], b[k]), jnp.where(swap, b[k], b[i])
            inv = 1.0 / A[k][k]
            for i in range(k + 1, n):
                fac = A[i][k] * inv
                keep = fac == 0.0  # the kernel skips a zero factor (same value unless inf/nan)
                for j in range(k + 1, n):
                    A[i][j] = jnp.where(keep, A[i][j], A[i][j] - fac * A[k][j])
                b[i] = jnp.where(keep, b[i], b[i] - fac * b[k])
        s = [None] * n
        for i in range(n - 1, -1, -1):
            acc = b[i]
            for j in range(i + 1, n):
                acc = acc - A[i][j] * s[j]
            s[i] = acc / A[i][i]
        return jnp.concatenate([jnp.stack(s), qd.reshape(-1)]).astype(out.dtype)

    return rhs


def _model_functions(model_cls: type[Model]) -> tuple[Callable[..., Any], Callable[..., Any] | None]:
    """JAX ``rhs(x, u, p, out)`` and ``power_coeffs(x, p, out)`` (``None``: no input power)."""
    from appell.codegen.emit import power_source

    constants = {
        "N_STATES": len(model_cls.state_names),
        "N_SIGMA": len(model_cls.sigma_names),
        "N_INPUTS": len(model_cls.input_names),
        "N_PARAMS": len(model_cls.parameters),
    }
    variant = model_cls.rhs_kernel_variant()
    if variant == "implicit":
        raise InvalidInputError(
            f"{model_cls.__name__} is an implicit model (numeric solves with data-dependent branches in its "
            "kernel), which the JAX backend does not translate; use simulate_batch(method='rk4')."
        )
    if variant == "dense":
        rhs = _dense_rhs(model_cls, constants)
    else:
        rhs = translate_kernel(model_cls.rhs_kernel_source(), ("rhs",), {"rhs": "out"}, constants)["rhs"]
    src, has_power = power_source(model_cls)
    _power_known[_model_key(model_cls)] = bool(has_power)
    power = None
    if has_power:
        power = translate_kernel(src, ("power_coeffs",), {"power_coeffs": "out"}, constants)["power_coeffs"]
    return rhs, power


# ---------------------------------------------------------------------------- the program
def _model_key(model_cls: type[Model]) -> tuple[str, str, str]:
    return (model_cls.__module__, model_cls.__qualname__, model_cls.cache_key())


def _program(
    model_cls: type[Model], control_source: str, n_steps: int, metrics: bool, exact: bool
) -> Callable[..., Any]:
    """The jitted batch program ``(X0, P, G, dt, fall_idx_mask, fall) -> outputs``."""
    key = (*_model_key(model_cls), control_source, n_steps, metrics, exact)
    with _lock:
        prog = _programs.get(key)
        if prog is not None:
            return prog
    jax = _jax()
    jnp = jax.numpy
    lax = jax.lax
    n, m = len(model_cls.state_names), len(model_cls.input_names)
    rhs_k, power_k = _model_functions(model_cls)
    constants = {"N_STATES": n, "N_INPUTS": m, "N_SIGMA": len(model_cls.sigma_names)}
    try:
        control_k = translate_kernel(control_source, ("control",), {"control": "u"}, constants)["control"]
    except SyntaxError as exc:  # pragma: no cover - kernels are generated
        raise InvalidInputError(f"the controller kernel does not parse: {exc}") from None

    def control(t: Any, x: Any, p: Any, g: Any) -> Any:
        return control_k(t, x, p, g, jnp.zeros(m))

    def rhs(x: Any, u: Any, p: Any) -> Any:
        return rhs_k(x, u, p, jnp.zeros(n))

    def update_metrics(x: Any, u: Any, p: Any, peak: Any, dt: Any, pw: Any, energy: Any) -> tuple[Any, Any, Any]:
        # _update_metrics of the numba kernels: peaks of |x|, |u|, trapezoidal input work
        v = jnp.abs(jnp.concatenate([x, u]))
        peak = jnp.where(v > peak, v, peak)
        if power_k is None:
            return peak, pw, energy
        c = power_k(x, p, jnp.zeros(m))
        pa = 0.0
        pn = 0.0
        for j in range(m):
            w = u[j] * c[j]
            pa = pa + jnp.abs(w)
            pn = pn + w
        energy = jnp.stack([energy[0] + 0.5 * dt * (pw[0] + pa), energy[1] + 0.5 * dt * (pw[1] + pn)])
        return peak, jnp.stack([pa, pn]), energy

    def one_run(x0: Any, p: Any, g: Any, dt: Any, mask: Any, fall: Any) -> dict[str, Any]:
        h2 = dt / 2
        h6 = dt / 6
        peak0 = jnp.zeros(n + m)
        pw0 = jnp.zeros(2)
        en0 = jnp.zeros(2)
        if metrics:
            peak0, pw0, en0 = update_metrics(x0, control(0.0, x0, p, g), p, peak0, 0.0, pw0, en0)
        carry0 = (x0, jnp.int32(0), jnp.int64(0), jnp.float64(0.0), jnp.bool_(True), peak0, pw0, en0)

        def step(carry: Any, k: Any) -> tuple[Any, None]:
            x, status, done, t_end, active, peak, pw, en = carry
            t_prev = (k - 1).astype(jnp.float64) * dt
            # the stages of RK4 (solvers/rk4.py), operation for operation
            k1 = rhs(x, control(t_prev, x, p, g), p)
            tmp = x + h2 * k1
            k2 = rhs(tmp, control(t_prev + h2, tmp, p, g), p)
            tmp = x + h2 * k2
            k3 = rhs(tmp, control(t_prev + h2, tmp, p, g), p)
            tmp = x + dt * k3
            k4 = rhs(tmp, control(t_prev + dt, tmp, p, g), p)
            xn = x + h6 * (k1 + 2 * k2 + 2 * k3 + k4)
            finite = jnp.all(jnp.isfinite(xn))
            ok = active & finite
            x = jnp.where(ok, xn, x)
            t_new = k.astype(jnp.float64) * dt
            done = jnp.where(ok, k, done)
            t_end = jnp.where(ok, t_new, t_end)
            if metrics:
                pk, pw2, en2 = update_metrics(x, control(t_new, x, p, g), p, peak, dt, pw, en)
                peak = jnp.where(ok, pk, peak)
                pw = jnp.where(ok, pw2, pw)
                en = jnp.where(ok, en2, en)
            fell = jnp.any(mask & (jnp.abs(x) >= fall))
            status = jnp.where(active & ~finite, 2, jnp.where(ok & fell, 1, status))
            active = ok & ~fell
            return (x, status, done, t_end, active, peak, pw, en), None

        ks = jnp.arange(1, n_steps + 1, dtype=jnp.int64)
        (x, status, done, t_end, _, peak, _, en), _ = lax.scan(step, carry0, ks)
        uf = control(t_end, x, p, g)
        return {
            "x": x,
            "u": uf,
            "xdot": rhs(x, uf, p),
            "status": status,
            "done": done,
            "t_end": t_end,
            "peak": peak,
            "energy": en,
        }

    options = dict(EXACT_OPTIONS) if exact else {}
    batched = jax.jit(jax.vmap(one_run, in_axes=(0, 0, 0, None, None, None)), compiler_options=options)
    with _lock:
        _programs[key] = batched
    return batched


def _tracing_errors(jax: Any) -> tuple[type[BaseException], ...]:
    """JAX's errors for Python control flow on traced values (a branch, ``int(x)``, ...)."""
    names = ("ConcretizationTypeError", "TracerBoolConversionError", "TracerIntegerConversionError")
    return tuple(getattr(jax.errors, n) for n in names if hasattr(jax.errors, n))


def _broadcast(name: str, arr: np.ndarray, N: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(arr, (N, arr.shape[1])) if arr.shape[0] == 1 else arr)


def simulate_batch_jax(
    model: Model,
    x0s: Any,
    *,
    t_final: float,
    dt: float,
    params: Any = None,
    controller: Controller | object | None = _DEFAULT,
    gains: Any = None,
    u: Any = None,
    fall_angle: float | None = None,
    metrics: bool = True,
    exact: bool | None = None,
    device: Any = None,
) -> BatchResult:
    """Batch of closed-loop RK4 runs on JAX: ``jax.vmap`` over runs, ``lax.scan`` over steps.

    The same runs as ``simulate_batch(model, x0s, t_final, dt, controller, method="rk4",
    save="final", params=..., gains=...)`` — fixed-step classical RK4 (section 4.3) of the
    closed loop (eqs. 19, 51, 58), the model's fall event ending a run (its state then
    frozen, its status and time recorded) — as one XLA program in float64 (see the module
    notes on ``jax.enable_x64``). On a CPU the final states agree with the numba path to
    1e-12 and the statuses are identical.

    Parameters
    ----------
    model : Model
        An explicit model (symmetric or general ``M``); implicit models are refused.
    x0s : array_like, shape (N, n) or (n,)
        Initial states.
    t_final, dt : float
        Duration and fixed step (s); ``t_final`` a whole number of steps.
    params : array_like (N, k) or (k,), or mapping, optional
        Parameter sets in the order of ``model.parameters`` (as :func:`simulate_batch`).
    controller : Controller or None, optional
        A controller with a compiled kernel (PD, StateFeedback, SymbolicController, open
        loop, ...); the model's default controller when omitted, open loop with ``u`` for
        ``None``.
    gains : array_like (N, g) or (g,), optional
        Run-time gain sets (``controller.gain_names``).
    u : array_like, optional
        Constant input of an open-loop run.
    fall_angle : float, optional
        Limit of the model's fall condition (rad).
    metrics : bool
        Track the peaks of ``|x|``, ``|u|`` and the input work (one more controller
        evaluation per step) as the numba batch does; ``False`` leaves them NaN.
    exact : bool, optional
        ``True`` compiles without fused multiply-adds (:data:`EXACT_OPTIONS`): the arithmetic
        of the expressions as written, the same on every CPU, at XLA's optimisation level 0
        (2-4x slower on a CPU). Default ``False``: XLA fuses multiply-adds as the numba
        kernels do (each compiler where it chooses), and either form agrees with the numba
        path to rounding (1e-14 on runs that stay up; an unstable run amplifies it).
    device : jax.Device, optional
        Where to run (default: JAX's default device, a GPU when one is present).

    Returns
    -------
    BatchResult
        Statuses, end times, final states, inputs and derivatives, peaks and energies, as
        from ``simulate_batch(..., save="final")``; ``meta["backend"] == "jax"``.

    Raises
    ------
    InvalidInputError
        jax not installed, bad shapes or options, a controller without a compiled kernel,
        or an implicit model.
    InvalidStateError
        Initial states at or beyond the fall limit, or of the wrong shape.
    """
    jax = _jax()
    from appell.simulate.api import batch_rows, prepare
    from appell.simulate.events import diverged, diverged_message, status_message
    from appell.simulate.saving import SaveAt, fixed_steps
    from appell.simulate.solution import STATUS_NAMES, BatchResult

    if controller is _DEFAULT:
        controller = model.default_controller()
    # the checks of simulate_batch: the kernels translated here are the ones it compiles
    run = prepare(
        model, t_final, dt, controller, "rk4", u=u, fall_angle=fall_angle, save=SaveAt(final=True), compiled_only=True
    )
    kernel = run.controller.kernel()
    assert kernel is not None  # compiled_only refuses a controller without one
    n, m = model.n_states, model.n_inputs
    X, P, G, N = batch_rows(model, run, x0s, params, gains, "x0s")
    X, P, G = (_broadcast(k, a, N) for k, a in (("x0s", X), ("params", P), ("gains", G)))
    n_steps = fixed_steps(run.t_final, run.dt)
    mask = np.zeros(n, dtype=bool)
    mask[run.event.indices] = True
    fall = float(run.event.limit)
    platform = jax.default_backend() if device is None else device.platform
    if exact is None:
        exact = False
    wall0 = time.perf_counter()
    with jax.enable_x64(True):
        prog = _program(type(model), kernel.source, int(n_steps), bool(metrics), bool(exact))
        args = [np.asarray(a, dtype=np.float64) for a in (X, P, G)]
        if device is not None:
            args = [jax.device_put(a, device) for a in args]
        try:
            res = prog(*args, float(run.dt), mask, fall)
        except _tracing_errors(jax) as exc:
            raise InvalidInputError(
                f"the kernels of {type(model).__name__} with {run.controller.describe()} branch or loop on "
                "run-time values, which the JAX backend does not translate (it maps straight-line kernels: "
                f"PD, StateFeedback, symbolic laws, open loop); use simulate_batch. ({type(exc).__name__})"
            ) from None
        res = {k: np.asarray(v) for k, v in jax.block_until_ready(res).items()}
    wall = time.perf_counter() - wall0
    codes = res["status"].astype(np.int8)
    t_end = res["t_end"].astype(float)
    x_final = np.ascontiguousarray(res["x"], dtype=float)
    messages = [status_message(int(c), 0, float(te), run.t_final, run.event) for c, te in zip(codes, t_end)]
    blown = (codes == STATUS_NAMES.index("fell")) & diverged(x_final, run.event.indices)
    for i in np.nonzero(blown)[0]:  # a state that blew up did not fall: it diverged
        codes[i] = STATUS_NAMES.index("non-finite")
        messages[i] = diverged_message(x_final[i], float(t_end[i]))
    done = res["done"].astype(np.int64)
    peak = res["peak"] if metrics else np.full((N, n + m), math.nan)
    has_energy = metrics and _has_power(type(model))
    energy = res["energy"] if has_energy else np.full((N, 2), math.nan)
    meta = run.meta() | {
        "backend": "jax",
        "method": "rk4",
        "save": "final",
        "device": platform,
        "exact": bool(exact),
        "jax_version": jax.__version__,
        "wall_time": wall,
        "params": P,
        "parameter_names": tuple(p.name for p in model.parameters),
        "gains": G if run.controller.gain_names else None,
        "gain_names": run.controller.gain_names,
        "reported_states": model.reported_states(),
        "messages": messages,
    }
    return BatchResult(
        status_code=codes,
        t_end=t_end,
        x_final=x_final,
        u_final=np.ascontiguousarray(res["u"], dtype=float),
        xdot_final=np.ascontiguousarray(res["xdot"], dtype=float),
        peak_abs_x=np.ascontiguousarray(peak[:, :n]),
        peak_abs_u=np.ascontiguousarray(peak[:, n:]),
        energy_abs=np.ascontiguousarray(energy[:, 0]),
        energy_net=np.ascontiguousarray(energy[:, 1]),
        n_steps=done,
        n_rejected=np.zeros(N, dtype=np.int64),
        n_fev=4 * done,
        state_names=tuple(model.state_names),
        input_names=tuple(model.input_names),
        t=None,
        x=None,
        u=None,
        n_saved=None,
        reason_code=np.zeros(N, dtype=np.int8),
        meta=meta,
        model=model,
    )


def _has_power(model_cls: type[Model]) -> bool:
    """Whether the model's input power is known (the translated ``power_coeffs`` exists)."""
    return _power_known.get(_model_key(model_cls), False)
