"""A JAX backend for batches of fixed-step runs (optional extra ``appell[jax]``).

:func:`simulate_batch_jax` runs the same closed loop as
``simulate_batch(model, ..., method="rk4", save="final")``: the model's equations of motion
``M(q) sigma' = F(q, sigma, u)``, ``q' = W(q) sigma`` (eqs. 19 and 51) closed by the
controller ``u = k(t, x)`` (eq. 58), integrated by classical RK4 (section 4.3) with the fall
event of the model. Here the step loop is a :func:`jax.lax.scan`, the runs are mapped by
:func:`jax.vmap` and the whole batch is one XLA program, so it runs on whatever
:func:`jax.devices` offers (CPU, GPU, TPU).

Nothing is written by hand for a model: the numba kernels the compiled solvers use —
``rhs(x, u, p, out)`` of :meth:`~appell.models.base.Model.rhs_kernel_source` (whatever its
solve: the unrolled sparse LDL^T of a symmetric ``M``, the partial-pivoting elimination of a
general one, the numeric assembly of an implicit model; and in the model's own state order,
which a model such as the tyre unicycle sets inside its kernel),
``control(t, x, p, g, u)`` of the controller's :meth:`~appell.control.base.Controller.kernel`
and ``power_coeffs(x, p, out)`` of the input power — are translated statement by statement
into JAX functions (:func:`translate_kernel`): an in-place store ``out[i] = v`` becomes
``out = out.at[i].set(v)``, a function writing its argument arrays returns them (its call
statements rebind them), loops over constant ranges unroll, a branch on a run-time value
becomes a select of the values either branch assigns, a loop on run-time values (a
``while``, a ``range`` with run-time bounds, a ``break``) a :func:`jax.lax.while_loop` with
flags (:mod:`~appell.simulate._jax_flow`), the math functions are :mod:`jax.numpy`'s. A
controller with memory in its run-time array (``Sampled``) has that array carried from step
to step, per run, called where the numba loop calls it (:mod:`~appell.simulate._jax_state`).
The arithmetic is therefore the numba kernel's, operation for
operation, up to where each compiler fuses a multiply and an add into one FMA instruction
(both do, each where it chooses), and the final states agree with the numba path to
rounding (1e-12 on runs that stay up). A kernel that needs a run-time value where Python
needs a constant (a loop's step, a slice bound, a return inside a branch on a run-time
value) is refused with the reason.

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
from appell.simulate._jax_flow import (
    assigned_names,
    eliminate_breaks,
    flow_helpers,
    has_return,
    path_reset,
    range_for_statements,
    while_statements,
)
from appell.simulate._jax_gains import _Gains, _int_of, gain_layout
from appell.simulate._jax_state import check_memory, program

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
def _stored_name(target: ast.expr) -> str | None:
    """The array an in-place store ``a[i] = v`` / ``a[i] op= v`` writes (``None``: not a store)."""
    if isinstance(target, ast.Subscript):
        if not isinstance(target.value, ast.Name):
            raise InvalidInputError(f"cannot translate the store {ast.unparse(target)!r} to JAX (a named array only).")
        return target.value.id
    return None


def _written_arguments(tree: ast.Module) -> dict[str, list[int]]:
    """Per function of ``tree``: the positions of the arguments it writes in place.

    A numba kernel returns its results in argument arrays (``rhs(x, u, p, out)`` writes
    ``out``; a pivoting solve ``solve(A, B)`` writes both); calling such a function writes
    the arrays passed there, so a caller that passes its own argument writes it too.
    """
    functions = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
    writes: dict[str, list[int]] = {f.name: [] for f in functions}
    changed = True
    while changed:  # to a fixed point: a caller may precede the function it calls
        changed = False
        for f in functions:
            args = [a.arg for a in f.args.args]
            names: set[str] = set()
            for node in ast.walk(f):
                if isinstance(node, ast.Assign):
                    names.update(n for n in map(_stored_name, node.targets) if n)
                elif isinstance(node, ast.AugAssign):
                    name = _stored_name(node.target)
                    if name:
                        names.add(name)
                elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in writes:
                    for i in writes[node.func.id]:
                        arg = node.args[i] if i < len(node.args) else None
                        if isinstance(arg, ast.Subscript) and isinstance(arg.value, ast.Name):
                            arg = arg.value  # a view of the array: writing it writes the array
                        if isinstance(arg, ast.Name):
                            names.add(arg.id)
            found = sorted(args.index(n) for n in names if n in args)
            if found != writes[f.name]:
                writes[f.name] = found
                changed = True
    return writes


class _Stores(ast.NodeTransformer):
    """Numba kernels as pure functions of JAX arrays (the statements that need rewriting).

    * ``a[i] = v`` -> ``a = a.at[i].set(v)``; ``a[i] op= v`` -> ``a = a.at[i].set(a[i] op v)``;
    * a function that writes argument arrays returns them, and a call statement
      ``f(x, buf)`` of such a function rebinds them: ``buf = f(x, buf)``;
    * ``if c:`` on a run-time value (a traced condition) runs both branches and keeps, for
      every name either branch assigns, ``where(c, then-value, else-value)``: the values of
      the branch the numba kernel takes (a condition known at trace time is a plain ``if``);
      ``and``/``or``/``not`` in conditions and ``a if c else b`` select the same way.
    """

    def __init__(self, returns: dict[str, list[int]]) -> None:
        self._returns = returns
        self._uid = 0

    def visit_FunctionDef(self, node: ast.FunctionDef) -> Any:
        node.decorator_list = []
        body = node.body
        if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant):
            body = body[1:]  # the docstring
        node.body = [s for stmt in body for s in self._statements(stmt)] or [ast.Pass()]
        written = self._returns.get(node.name, [])
        if written:
            if has_return(node.body):
                raise InvalidInputError(
                    f"cannot translate the kernel {node.name} to JAX: it both returns a value and writes its arguments."
                )
            names: list[ast.expr] = [ast.Name(node.args.args[i].arg, ast.Load()) for i in written]
            node.body.append(ast.Return(names[0] if len(names) == 1 else ast.Tuple(names, ast.Load())))
        return node

    def _statements(self, stmt: ast.stmt) -> list[ast.stmt]:
        out = self.visit(stmt)
        return out if isinstance(out, list) else [out]

    @staticmethod
    def _store(target: ast.Subscript, value: ast.expr) -> ast.Assign:
        name = _stored_name(target)
        assert name is not None
        at = ast.Subscript(ast.Attribute(ast.Name(name, ast.Load()), "at", ast.Load()), target.slice, ast.Load())
        call = ast.Call(ast.Attribute(at, "set", ast.Load()), [value], [])
        return ast.Assign([ast.Name(name, ast.Store())], call)

    def visit_Assign(self, node: ast.Assign) -> Any:
        self.generic_visit(node)
        if len(node.targets) == 1 and isinstance(node.targets[0], ast.Subscript):
            return self._store(node.targets[0], node.value)
        return node

    def visit_AugAssign(self, node: ast.AugAssign) -> Any:
        self.generic_visit(node)
        if isinstance(node.target, ast.Subscript):
            load = ast.Subscript(node.target.value, node.target.slice, ast.Load())
            return self._store(node.target, ast.BinOp(load, node.op, node.value))
        return node

    def visit_Expr(self, node: ast.Expr) -> Any:
        self.generic_visit(node)
        call = node.value
        if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)):
            return node
        written = self._returns.get(call.func.id, [])
        if not written:
            return node
        targets: list[ast.expr] = []
        before: list[ast.stmt] = []
        after: list[ast.stmt] = []
        for i in written:
            arg = call.args[i] if i < len(call.args) else None
            if isinstance(arg, ast.Subscript) and isinstance(arg.slice, ast.Slice) and _stored_name(arg):
                # a view written by the call (a wrapper's law on g[:o]): the slice, then stored back
                self._uid += 1
                view = f"_jx_view{self._uid}"
                before.append(ast.Assign([ast.Name(view, ast.Store())], arg))
                after.append(self._store(ast.Subscript(arg.value, arg.slice, ast.Store()), ast.Name(view, ast.Load())))
                call.args[i] = ast.Name(view, ast.Load())
                arg = call.args[i]
            if not isinstance(arg, ast.Name):
                raise InvalidInputError(
                    f"cannot translate the call {ast.unparse(call)!r} to JAX: the array it writes must be a name."
                )
            targets.append(ast.Name(arg.id, ast.Store()))
        target = targets[0] if len(targets) == 1 else ast.Tuple(targets, ast.Store())
        return [*before, ast.Assign([target], call), *after]

    def visit_For(self, node: ast.For) -> Any:
        node.iter = self.visit(node.iter)
        node.body = [s for stmt in node.body for s in self._statements(stmt)]
        node.orelse = [s for stmt in node.orelse for s in self._statements(stmt)]
        self._uid += 1  # a range with run-time bounds counts in a lax.while_loop (_jax_flow)
        return range_for_statements(node, node.body, self._uid) or node

    def visit_While(self, node: ast.While) -> Any:
        test = self.visit(node.test)
        body = [s for stmt in node.body for s in self._statements(stmt)] or [ast.Pass()]
        self._uid += 1
        return while_statements(test, body, self._uid)

    def visit_Call(self, node: ast.Call) -> Any:
        self.generic_visit(node)
        # int(g[i]): an offset or size read from the run-time array (a wrapper's layout), the
        # same for every run of a batch: its value at trace time (see _Gains)
        if (
            isinstance(node.func, ast.Name)
            and node.func.id == "int"
            and len(node.args) == 1
            and isinstance(node.args[0], ast.Subscript)
            and isinstance(node.args[0].value, ast.Name)
        ):
            sub = node.args[0]
            return ast.Call(ast.Name("_jx_int_of", ast.Load()), [sub.value, sub.slice], [])
        if isinstance(node.func, ast.Name) and node.func.id == "int" and len(node.args) == 1:
            return ast.Call(ast.Name("_jx_int", ast.Load()), node.args, [])  # a run-time value: converted
        return node

    def visit_BoolOp(self, node: ast.BoolOp) -> Any:
        self.generic_visit(node)
        helper = "_jx_and" if isinstance(node.op, ast.And) else "_jx_or"
        return ast.Call(ast.Name(helper, ast.Load()), list(node.values), [])

    def visit_UnaryOp(self, node: ast.UnaryOp) -> Any:
        self.generic_visit(node)
        if isinstance(node.op, ast.Not):
            return ast.Call(ast.Name("_jx_not", ast.Load()), [node.operand], [])
        return node

    def visit_IfExp(self, node: ast.IfExp) -> Any:
        self.generic_visit(node)
        lazy = [ast.Lambda(ast.arguments([], [], None, [], [], None, []), v) for v in (node.body, node.orelse)]
        return ast.Call(ast.Name("_jx_ifexp", ast.Load()), [node.test, *lazy], [])

    def visit_If(self, node: ast.If) -> Any:
        test = self.visit(node.test)
        body = [s for stmt in node.body for s in self._statements(stmt)] or [ast.Pass()]
        orelse = [s for stmt in node.orelse for s in self._statements(stmt)]
        self._uid += 1
        cond = f"_jx_c{self._uid}"
        loop_targets = [n.target for s in [*body, *orelse] for n in ast.walk(s) if isinstance(n, ast.For)]
        loops = {t.id for target in loop_targets for t in ast.walk(target) if isinstance(t, ast.Name)}
        assigned = sorted(set(assigned_names([*body, *orelse])) - loops)

        def peek(name: str) -> ast.expr:  # the name's value, or the sentinel where it is not yet bound
            locs = ast.Call(ast.Name("locals", ast.Load()), [], [])
            return ast.Call(ast.Name("_jx_peek", ast.Load()), [locs, ast.Constant(name)], [])

        def assign(name: str, value: ast.expr) -> ast.Assign:
            return ast.Assign([ast.Name(name, ast.Store())], value)

        def path(take: bool) -> ast.stmt:  # the conditions leading here, for the loops inside (_jax_flow)
            return ast.Expr(
                ast.Call(ast.Name("_jx_push", ast.Load()), [ast.Name(cond, ast.Load()), ast.Constant(take)], [])
            )

        pop = ast.Expr(ast.Call(ast.Name("_jx_pop", ast.Load()), [], []))
        traced: list[ast.stmt] = [assign(f"{cond}_before_{v}", peek(v)) for v in assigned]
        if has_return([*body, *orelse]):
            why = ast.Constant("a return inside a branch on a run-time value")
            traced.append(ast.Expr(ast.Call(ast.Name("_jx_refuse", ast.Load()), [why], [])))
        traced += [path(True), *body, pop]
        traced += [assign(f"{cond}_then_{v}", peek(v)) for v in assigned]
        traced += [assign(v, ast.Name(f"{cond}_before_{v}", ast.Load())) for v in assigned]
        traced += [path(False), *orelse, pop]
        traced += [
            assign(
                v,
                ast.Call(
                    ast.Name("_jx_select", ast.Load()),
                    [ast.Name(cond, ast.Load()), ast.Name(f"{cond}_then_{v}", ast.Load()), peek(v)],
                    [],
                ),
            )
            for v in assigned
        ]
        plain = ast.If(ast.Name(cond, ast.Load()), body, orelse)
        concrete = ast.Call(ast.Name("_jx_concrete", ast.Load()), [ast.Name(cond, ast.Load())], [])
        return [assign(cond, test), ast.If(concrete, [plain], traced)]


class _Unbound:
    """A name not yet bound before a branch (it takes the value of the branch that binds it)."""


_UNBOUND = _Unbound()


def _branch_helpers(jnp: Any, tracer: type) -> dict[str, Any]:
    """The functions the translated branches call (see :class:`_Stores`)."""

    def concrete(c: Any) -> bool:
        return not isinstance(c, tracer)

    def select(c: Any, a: Any, b: Any) -> Any:
        if a is _UNBOUND or a is b:
            return b
        if b is _UNBOUND:
            return a
        if isinstance(a, _Gains) or isinstance(b, _Gains):  # a controller's array with memory (Sampled)
            return _Gains.select(jnp, c, a, b)
        return jnp.where(c, a, b)

    def logical(op: Callable[[Any, Any], Any], py: Callable[[Any, Any], Any]) -> Callable[..., Any]:
        def f(*values: Any) -> Any:
            acc = values[0]
            for v in values[1:]:
                acc = py(acc, v) if concrete(acc) and concrete(v) else op(acc, v)
            return acc

        return f

    return {
        "_jx_concrete": concrete,
        "_jx_select": select,
        "_jx_peek": lambda scope, name: scope.get(name, _UNBOUND),
        "_jx_and": logical(jnp.logical_and, lambda a, b: a and b),
        "_jx_or": logical(jnp.logical_or, lambda a, b: a or b),
        "_jx_not": lambda v: (not v) if concrete(v) else jnp.logical_not(v),
        "_jx_int_of": _int_of,
        "_jx_ifexp": lambda c, a, b: (a() if c else b()) if concrete(c) else jnp.where(c, a(), b()),
    }


class _NumpyShim:
    """``np`` inside translated kernels: :mod:`jax.numpy`, with numba's scalar idioms mapped."""

    def __init__(self, jnp: Any) -> None:
        self._jnp = jnp

    def __getattr__(self, name: str) -> Any:
        if name in ("empty", "zeros"):
            return lambda shape, dtype=None: self._jnp.zeros(shape, dtype=self._dtype(dtype))
        if name in ("array", "asarray"):
            return lambda obj, dtype=None: self._jnp.asarray(obj, dtype=None if dtype is None else self._dtype(dtype))
        if name in ("int64", "intp", "int32", "uint64", "uint32"):
            return _IntCast(self._jnp)
        if name == "float64":
            return lambda v: self._jnp.asarray(v, self._jnp.float64)
        if name == "nan":
            return math.nan
        return getattr(self._jnp, name)

    def _dtype(self, dtype: Any) -> Any:
        if dtype is None:
            return self._jnp.float64
        return dtype.dtype if isinstance(dtype, _IntCast) else dtype


class _IntCast:
    """``np.int64`` in a kernel: a no-op cast, and ``jnp.int64`` where it names a dtype.

    Loop counters stay Python integers (the loops unroll); ``np.array([...], dtype=np.int64)``
    (an index table of a kernel) becomes an integer array.
    """

    def __init__(self, jnp: Any) -> None:
        self.dtype = jnp.int64

    def __call__(self, v: Any) -> Any:
        return v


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
    helpers = _branch_helpers(jnp, jax.core.Tracer)
    ns.update(helpers)
    ns.update(flow_helpers(jnp, jax.lax, helpers["_jx_concrete"], _Gains))
    ns.update(constants)
    return ns


def translate_kernel(
    source: str, names: tuple[str, ...], returns: dict[str, str | tuple[str, ...]], constants: dict[str, Any]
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
        Function name -> the argument it writes (``{"rhs": "out", "control": "u"}``), or a
        tuple of them (returned as a tuple, in the order of the arguments): the translated
        function returns them, updated functionally.
    constants : dict
        Module constants the source uses (``N_STATES``, ``N_INPUTS``, ...).

    Returns
    -------
    dict of str to callable
        Pure functions of JAX arrays, with the arithmetic of the source in the same order.
    """
    tree = eliminate_breaks(ast.parse(textwrap.dedent(source)))
    written = _written_arguments(tree)
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name in returns:
            args = [a.arg for a in node.args.args]
            wanted = returns[node.name]
            targets: tuple[str, ...] = (wanted,) if isinstance(wanted, str) else wanted
            for target in targets:
                if target not in args:
                    raise InvalidInputError(f"kernel {node.name} has no argument {target!r} to return.")
            written[node.name] = sorted(args.index(target) for target in targets)
    tree = _Stores(written).visit(tree)
    ast.fix_missing_locations(tree)
    ns = _namespace(constants)
    exec(compile(tree, "<appell-jax kernel>", "exec"), ns)
    missing = [n for n in names if n not in ns]
    if missing:
        raise InvalidInputError(f"the kernel source defines no function {missing[0]!r}.")
    return {n: _traced_entry(ns[n]) for n in names}


def _traced_entry(f: Callable[..., Any]) -> Callable[..., Any]:
    """A translated kernel as called from outside: its trace starts outside every branch."""

    def entry(*args: Any) -> Any:
        path_reset()
        return f(*args)

    return entry


def _model_functions(model_cls: type[Model]) -> tuple[Callable[..., Any], Callable[..., Any] | None]:
    """JAX ``rhs(x, u, p, out)`` and ``power_coeffs(x, p, out)`` (``None``: no input power)."""
    from appell.codegen.emit import power_source

    constants = {
        "N_STATES": len(model_cls.state_names),
        "N_SIGMA": len(model_cls.sigma_names),
        "N_INPUTS": len(model_cls.input_names),
        "N_PARAMS": len(model_cls.parameters),
    }
    # the kernel the numba path compiles, whatever its solve (LDL^T, pivoting, implicit) and
    # its state layout (a model that orders its states itself permutes inside its kernel)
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


def _control_function(model_cls: type[Model], control_source: str) -> tuple[Callable[..., Any], dict[str, bool]]:
    """The translated ``control(t, x, p, g, u)`` of a controller kernel, and how the loop calls it.

    ``{"writes_g": ..., "hold": ...}``: a kernel with memory in ``g`` (``Sampled``) returns
    ``(g, u)`` instead of ``u``; a held input (``HOLD_INPUT = True`` in its source) is
    evaluated once per step, as the numba loop skips its stage calls.
    """
    n, m = len(model_cls.state_names), len(model_cls.input_names)
    constants = {"N_STATES": n, "N_INPUTS": m, "N_SIGMA": len(model_cls.sigma_names)}
    try:
        tree = ast.parse(textwrap.dedent(control_source))
    except SyntaxError as exc:  # pragma: no cover - kernels are generated
        raise InvalidInputError(f"the controller kernel does not parse: {exc}") from None
    writes_g = 3 in _written_arguments(tree).get("control", [])
    hold = False  # the numba module's default, which the controller's source may set
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "HOLD_INPUT" for t in node.targets):
            hold = bool(ast.literal_eval(node.value))
    returns: dict[str, str | tuple[str, ...]] = {"control": ("g", "u") if writes_g else "u"}
    control = translate_kernel(control_source, ("control",), returns, constants)["control"]
    return control, {"writes_g": writes_g, "hold": hold}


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
        A model with a compiled kernel (every shipped model: explicit or implicit).
    x0s : array_like, shape (N, n) or (n,)
        Initial states.
    t_final, dt : float
        Duration and fixed step (s); ``t_final`` a whole number of steps.
    params : array_like (N, k) or (k,), or mapping, optional
        Parameter sets in the order of ``model.parameters`` (as :func:`simulate_batch`).
    controller : Controller or None, optional
        A controller with a compiled kernel (PD, StateFeedback, SymbolicController,
        ``Saturated``, ``Sampled`` without an estimator, the path follower, open loop, ...);
        the model's default controller when omitted, open loop with ``u`` for ``None``.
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
        a ``Sampled`` law with an estimator, or kernels that need run-time values where
        the translation needs constants (array sizes, slice bounds, loop steps).
    InvalidStateError
        Initial states at or beyond the fall limit, or of the wrong shape.
    """
    jax = _jax()
    from appell.simulate.api import batch_rows, prepare
    from appell.simulate.events import divergence_candidates, find_divergence, status_message
    from appell.simulate.saving import SaveAt, fixed_steps
    from appell.simulate.solution import STATUS_NAMES, BatchResult

    if controller is _DEFAULT:
        controller = model.default_controller()
    # the checks of simulate_batch: the kernels translated here are the ones it compiles
    run = prepare(
        model, t_final, dt, controller, "rk4", u=u, fall_angle=fall_angle, save=SaveAt(final=True), compiled_only=True
    )
    refused = getattr(run.controller, "jax_refused", None)  # what a controller says the translation cannot keep
    if refused:
        raise InvalidInputError(
            f"the JAX backend cannot run {run.controller.describe()}: {refused}; use simulate_batch."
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
        args = [np.asarray(a, dtype=np.float64) for a in (X, P, G)]
        try:
            layout, dirty = gain_layout(type(model), kernel.source, args[2])
            n_g = int(args[2].shape[1])
            # one array for every run (a path follower's path and gain tables): shared, not copied per run
            shared = not dirty and N > 1 and bool(np.all(args[2] == args[2][:1]))
            prog = program(
                type(model), kernel.source, int(n_steps), bool(metrics), bool(exact), layout, n_g, dirty, shared
            )
            if shared:
                args[2] = args[2][:1]
            if device is not None:
                args = [jax.device_put(a, device) for a in args]
            res = prog(*args, float(run.dt), mask, fall)
        except _tracing_errors(jax) as exc:
            raise InvalidInputError(
                f"the kernels of {type(model).__name__} with {run.controller.describe()} need a run-time value "
                "where the JAX translation needs a constant (an array size, a slice bound or a loop step taken "
                "from the state or from memory the kernel writes), which the JAX backend does not translate; "
                f"use simulate_batch. ({type(exc).__name__})"
            ) from None
        res = {k: np.asarray(v) for k, v in jax.block_until_ready(res).items()}
    wall = time.perf_counter() - wall0
    if "g" in res:  # a kernel with memory (Sampled): it kept to the part of g it writes
        check_memory(G, res["g"], dirty, run.controller.describe())
    codes = res["status"].astype(np.int8)
    t_end = res["t_end"].astype(float)
    x_final = np.ascontiguousarray(res["x"], dtype=float)
    messages = [status_message(int(c), 0, float(te), run.t_final, run.event) for c, te in zip(codes, t_end)]
    done = res["done"].astype(np.int64)
    # the same divergence rule as the numba kernels (events.find_divergence), run by run
    xdot_final = np.ascontiguousarray(res["xdot"], dtype=float)
    reasons = np.zeros(N, dtype=np.int8)
    divergence: dict[int, dict[str, Any]] = {}
    for i in divergence_candidates(model, x_final, xdot_final, codes, reasons, run.dt, run.event.indices):
        blown = find_divergence(
            model, x_final[i], xdot_final[i], code=int(codes[i]), steps=int(done[i]), t_end=float(t_end[i]),
            dt=run.dt, fall_indices=run.event.indices,
        )  # fmt: skip
        if blown is not None:  # a state that blew up did not fall (nor finish): it diverged
            codes[i] = STATUS_NAMES.index("non-finite")
            messages[i] = blown.message()
            divergence[int(i)] = blown.as_dict()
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
        "divergence": divergence,
    }
    return BatchResult(
        status_code=codes,
        t_end=t_end,
        x_final=x_final,
        u_final=np.ascontiguousarray(res["u"], dtype=float),
        xdot_final=xdot_final,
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
