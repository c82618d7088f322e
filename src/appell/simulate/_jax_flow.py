"""Control flow of numba kernels on run-time values, as JAX: loops, breaks, integer casts.

The translator of :mod:`appell.simulate.jax_backend` turns a branch on a run-time value into
a select of what either branch assigns. This module adds what a kernel with run-time control
flow needs (the path follower's projection and cell lookup, ``Sampled``'s sample counter):

* ``break`` / ``continue`` become flags (:func:`eliminate_breaks`, a pass over the numba
  source before the translation): the statements after one run under ``if not flag`` (a
  select where the flag is a run-time value), and a loop with a raised flag does no more;
* ``while c:`` and ``for i in range(a, b)`` with run-time bounds become
  :func:`jax.lax.while_loop` over the names the body assigns (:func:`while_statements`);
  a loop whose condition is known at trace time still unrolls, as a constant ``range`` does;
* ``int(v)`` of a run-time value is its conversion toward zero (numba's, and C's);
* the *path condition*: while a branch on a run-time value is traced (both branches are),
  the conjunction of the conditions that lead there is kept (:func:`path_push`), and a
  loop inside runs only in the runs that take that branch (the others discard its values
  anyway). So the path follower's window search, the fallback of its O(1) projection, costs
  iterations only where a run needs it.

Every decision of the numba kernel is a select of its values here: the final states agree
with the numba path to rounding.
"""

from __future__ import annotations

import ast
import threading
from collections.abc import Callable
from typing import Any

from appell.errors import InvalidInputError

__all__: list[str] = []

_LOOPS = (ast.For, ast.While)
_state = threading.local()


# ---------------------------------------------------------------------------- break and continue
def _jumps(stmts: list[ast.stmt]) -> bool:
    """Whether ``stmts`` hold a ``break``/``continue`` of the enclosing loop (not of a nested one)."""
    for s in stmts:
        if isinstance(s, (ast.Break, ast.Continue)):
            return True
        if isinstance(s, ast.If) and (_jumps(s.body) or _jumps(s.orelse)):
            return True
        if isinstance(s, (ast.With, ast.Try)):
            raise InvalidInputError(f"cannot translate {type(s).__name__.lower()} statements of a kernel to JAX.")
    return False


def _flag_test(flags: tuple[str, str]) -> ast.expr:
    names: list[ast.expr] = [ast.Name(f, ast.Load()) for f in flags]
    return ast.UnaryOp(ast.Not(), ast.BoolOp(ast.Or(), names))


def _set(name: str, value: bool) -> ast.Assign:
    return ast.Assign([ast.Name(name, ast.Store())], ast.Constant(value))


def _rewrite(stmts: list[ast.stmt], flags: tuple[str, str]) -> list[ast.stmt]:
    """``stmts`` with each jump a raised flag and what follows it guarded by ``not flag``."""
    out: list[ast.stmt] = []
    for i, s in enumerate(stmts):
        if isinstance(s, ast.Break):
            return [*out, _set(flags[0], True)]
        if isinstance(s, ast.Continue):
            return [*out, _set(flags[1], True)]
        if isinstance(s, ast.If) and (_jumps(s.body) or _jumps(s.orelse)):
            s.body = _rewrite(s.body, flags) or [ast.Pass()]
            s.orelse = _rewrite(s.orelse, flags)
            out.append(s)
            rest = _rewrite(stmts[i + 1 :], flags)
            if rest:
                out.append(ast.If(_flag_test(flags), rest, []))
            return out
        out.append(s)
    return out


class _Breaks(ast.NodeTransformer):
    def __init__(self) -> None:
        self._uid = 0

    def visit_FunctionDef(self, node: ast.FunctionDef) -> Any:
        node.body = self._block(node.body)
        return node

    def _block(self, stmts: list[ast.stmt]) -> list[ast.stmt]:
        out: list[ast.stmt] = []
        for s in stmts:
            if isinstance(s, ast.If):
                s.body = self._block(s.body)
                s.orelse = self._block(s.orelse)
            if isinstance(s, _LOOPS):
                s.body = self._block(s.body)  # the inner loops first: their jumps are theirs
                if s.orelse:
                    raise InvalidInputError("cannot translate a loop's else clause of a kernel to JAX.")
                if _jumps(s.body):
                    self._uid += 1
                    flags = (f"_jxb_break{self._uid}", f"_jxb_cont{self._uid}")
                    body = _rewrite(s.body, flags)
                    out.append(_set(flags[0], False))
                    # a continue ends this iteration only; a break every later one too
                    s.body = [_set(flags[1], False), ast.If(_flag_test(flags), body, [])]
                    out.append(_set(flags[1], False))
                    if isinstance(s, ast.While):
                        s.test = ast.BoolOp(ast.And(), [ast.UnaryOp(ast.Not(), ast.Name(flags[0], ast.Load())), s.test])
            out.append(s)
        return out


def eliminate_breaks(tree: ast.Module) -> ast.Module:
    """The kernels of ``tree`` with every ``break``/``continue`` replaced by flags (see the module notes)."""
    return _Breaks().visit(tree)


# ---------------------------------------------------------------------------- loops
def assigned_names(stmts: list[ast.stmt]) -> list[str]:
    """Names ``stmts`` bind in their own scope (not inside nested functions), translator names aside."""
    found: set[str] = set()

    def walk(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.Lambda)):
                continue
            if isinstance(child, ast.Name) and isinstance(child.ctx, ast.Store) and not child.id.startswith("_jx_"):
                found.add(child.id)
            walk(child)

    for s in stmts:
        walk(ast.Module([s], []))
    return sorted(found)


def has_return(stmts: list[ast.stmt]) -> bool:
    """Whether ``stmts`` return from their function (a nested function's returns aside)."""

    def walk(node: ast.AST) -> bool:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Return):
                return True
            if not isinstance(child, (ast.FunctionDef, ast.Lambda)) and walk(child):
                return True
        return False

    return walk(ast.Module(list(stmts), []))


def _call(name: str, *args: ast.expr) -> ast.Call:
    return ast.Call(ast.Name(name, ast.Load()), list(args), [])


def _unpack(names: list[str], carry: str) -> list[ast.stmt]:
    """``if "a" in carry: a = carry["a"]`` for each name (a name not yet bound stays unbound)."""
    out: list[ast.stmt] = []
    for n in names:
        key = ast.Constant(n)
        test = ast.Compare(key, [ast.In()], [ast.Name(carry, ast.Load())])
        load = ast.Subscript(ast.Name(carry, ast.Load()), key, ast.Load())
        out.append(ast.If(test, [ast.Assign([ast.Name(n, ast.Store())], load)], []))
    return out


def _locals_of(names: list[str]) -> ast.expr:
    locs = _call("locals")
    return _call("_jx_bound", locs, ast.Tuple([ast.Constant(n) for n in names], ast.Load()))


def _function(name: str, body: list[ast.stmt]) -> ast.FunctionDef:
    args = ast.arguments([], [ast.arg("_jx_v")], None, [], [], None, [])
    return ast.FunctionDef(name, args, body, [], None)  # type: ignore[call-arg]


def while_statements(test: ast.expr, body: list[ast.stmt], uid: int) -> list[ast.stmt]:
    """``while test: body`` (both translated) as :func:`jax_while` over the names the body binds."""
    names = assigned_names(body)
    cond_f, body_f, res = f"_jx_wcond{uid}", f"_jx_wbody{uid}", f"_jx_wres{uid}"
    cond = _function(cond_f, [*_unpack(names, "_jx_v"), ast.Return(test)])
    step = _function(body_f, [*_unpack(names, "_jx_v"), *body, ast.Return(_locals_of(names))])
    loop = _call("_jx_while", ast.Name(cond_f, ast.Load()), ast.Name(body_f, ast.Load()), _locals_of(names))
    return [cond, step, ast.Assign([ast.Name(res, ast.Store())], loop), *_unpack(names, res)]


def range_for_statements(node: ast.For, body: list[ast.stmt], uid: int) -> list[ast.stmt] | None:
    """``for i in range(...)`` (body translated) as a loop that unrolls or counts at run time.

    Unrolled where the bounds are known at trace time, else :func:`while_statements`
    counting ``i``; ``None``: not a loop over a range.
    """
    it = node.iter
    if not (
        isinstance(it, ast.Call)
        and isinstance(it.func, ast.Name)
        and it.func.id == "range"
        and isinstance(node.target, ast.Name)
        and 1 <= len(it.args) <= 3
        and not it.keywords
    ):
        return None
    bounds = f"_jx_range{uid}"
    var = node.target.id
    start, stop, step = (ast.Subscript(ast.Name(bounds, ast.Load()), ast.Constant(i), ast.Load()) for i in range(3))
    plain = ast.For(node.target, _call("range", ast.Starred(ast.Name(bounds, ast.Load()), ast.Load())), body, [])
    counted = [
        ast.Assign([ast.Name(var, ast.Store())], start),
        *while_statements(
            _call("_jx_below", ast.Name(var, ast.Load()), stop, step),
            [*body, ast.Assign([ast.Name(var, ast.Store())], ast.BinOp(ast.Name(var, ast.Load()), ast.Add(), step))],
            uid,
        ),
    ]
    known = _call("_jx_all_concrete", ast.Name(bounds, ast.Load()))
    return [
        ast.Assign([ast.Name(bounds, ast.Store())], _call("_jx_range_args", *it.args)),
        ast.If(known, [plain], counted),
    ]


# ---------------------------------------------------------------------------- the helpers at trace time
def path_reset() -> None:
    """A new trace: no enclosing branch."""
    _state.path = [True]


def _path() -> list[Any]:
    if not hasattr(_state, "path"):
        path_reset()
    stack: list[Any] = _state.path
    return stack


def flow_helpers(jnp: Any, lax: Any, concrete: Callable[[Any], bool], gains: type) -> dict[str, Any]:
    """The functions translated loops, casts and branches call (names ``_jx_*``).

    ``gains``: the class of a controller's run-time array while tracing
    (:class:`~appell.simulate._jax_gains._Gains`), carried through a loop as its array.
    """

    def and_(a: Any, b: Any) -> Any:
        if concrete(a) and concrete(b):
            return bool(a) and bool(b)
        return jnp.logical_and(a, b)

    def push(c: Any, take: bool) -> None:
        stack = _path()
        c = c if take else (jnp.logical_not(c) if not concrete(c) else not c)
        stack.append(and_(stack[-1], c))

    def pop() -> None:
        _path().pop()

    def to_int(v: Any) -> Any:
        if concrete(v):
            return int(v)
        return v.astype(jnp.int64)  # toward zero, as numba's int(float)

    def range_args(*args: Any) -> tuple[Any, Any, Any]:
        start, stop, step = (0, args[0], 1) if len(args) == 1 else (args[0], args[1], args[2] if len(args) == 3 else 1)
        if not concrete(step):
            raise InvalidInputError("cannot translate a loop whose range step is a run-time value to JAX.")
        return start, stop, step

    def below(i: Any, stop: Any, step: int) -> Any:
        return i < stop if step > 0 else i > stop

    def bound(scope: dict[str, Any], names: tuple[str, ...]) -> dict[str, Any]:
        return {n: scope[n] for n in names if n in scope}

    def arrays(v: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        """The carry as JAX arrays of fixed types (a run-time array of gains as its array)."""
        wrapped = {k: x for k, x in v.items() if isinstance(x, gains)}
        out = {}
        for k, x in v.items():
            x = getattr(x, "traced") if isinstance(x, gains) else x  # noqa: B009 - a class given at run time
            if isinstance(x, bool):
                x = jnp.asarray(x, dtype=jnp.bool_)
            out[k] = lax.convert_element_type(jnp.asarray(x), jnp.asarray(x).dtype)
        return out, wrapped

    def rewrap(v: dict[str, Any], wrapped: dict[str, Any]) -> dict[str, Any]:
        return {k: wrapped[k].like(x) if k in wrapped else x for k, x in v.items()}

    def while_(cond: Callable[[Any], Any], body: Callable[[Any], Any], init: dict[str, Any]) -> dict[str, Any]:
        v = dict(init)
        while True:  # as Python while the condition is known (a loop of constant length unrolls)
            c = cond(v)
            if not concrete(c):
                break
            if not c:
                return v
            out = body(v)
            v = {k: out[k] for k in v}
        path = _path()[-1]
        carry, wrapped = arrays(v)

        def keep_going(w: Any) -> Any:
            return jnp.logical_and(path, cond(rewrap(w, wrapped)))

        def one(w: Any) -> Any:
            out = body(rewrap(w, wrapped))
            res = {}
            for k, x in w.items():
                y = getattr(out[k], "traced") if isinstance(out[k], gains) else out[k]  # noqa: B009
                res[k] = lax.convert_element_type(jnp.asarray(y), x.dtype)
            return res

        return rewrap(lax.while_loop(keep_going, one, carry), wrapped)

    def refuse(why: str) -> None:
        raise InvalidInputError(f"cannot translate the kernel to JAX: {why}.")

    return {
        "_jx_int": to_int,
        "_jx_range_args": range_args,
        "_jx_all_concrete": lambda values: all(concrete(v) for v in values),
        "_jx_below": below,
        "_jx_bound": bound,
        "_jx_while": while_,
        "_jx_push": push,
        "_jx_pop": pop,
        "_jx_refuse": refuse,
    }
