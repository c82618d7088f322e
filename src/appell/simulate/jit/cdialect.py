"""The C dialect shared by the translators of :mod:`appell.simulate.jit.ctranslate`: types, tables, helpers.

What a translated function's values are (:class:`ArrayKind`, a scalar's C type), the math
functions by their Python names (:data:`MATH1`, :data:`MATH2`, also the C export's table),
the C helpers every translation starts with (Python's floor division and modulo, ``min``,
``max``, ``sign``) and the run modules' non-temporal stores, slice bounds and random stream,
and the small syntax-tree utilities of the translators.

The dialect assumes what the generated modules guarantee: an index computed at run time is
not negative (numba would count it from the end; C reads before the array) and
``np.uint64(i)`` converts a non-negative integer (numba's wraparound of a negative one is
not reproduced). A literal negative index is refused.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "MATH1",
    "MATH2",
    "RNG_HELPERS",
    "SLICE_HELPERS",
    "STREAM_HELPERS",
    "ArrayKind",
    "D",
    "I",
    "Kind",
    "Untranslatable",
    "bind_tuple",
    "slice_argument",
    "slice_parts",
]

D = "double"
I = "int64_t"

#: One-argument math functions of C99 by their Python names (``math``'s as the module prelude
#: imports them, NumPy's); also the table of :mod:`appell.export`'s translation.
MATH1 = {
    "sin": "sin",
    "cos": "cos",
    "tan": "tan",
    "sqrt": "sqrt",
    "exp": "exp",
    "log": "log",
    "fabs": "fabs",
    "arcsin": "asin",
    "asin": "asin",
    "arccos": "acos",
    "acos": "acos",
    "arctan": "atan",
    "atan": "atan",
    "sinh": "sinh",
    "cosh": "cosh",
    "tanh": "tanh",
    "floor": "floor",
    "ceil": "ceil",
    "log1p": "log1p",
    "expm1": "expm1",
}
#: Two-argument ones.
MATH2 = {"arctan2": "atan2", "atan2": "atan2", "hypot": "hypot", "power": "pow", "pow": "pow"}
_ALLOC = ("zeros", "empty")
_PREFIX = "k_"
_EXTERNAL = "x_"  # the pointer to an external function
#: Calls of :mod:`appell.simulate.jit.intrinsics` by the run modules: (C of the arguments, arity).
_INTRINSICS = {"stream_store": ("appell_stream(&{0}[{1}], {2})", 3), "store_fence": ("appell_fence()", 0)}
#: numba's legacy NumPy random numbers in the run dialect: ``np.random.seed(n)`` (a statement)
#: and ``np.random.standard_normal()`` (a number), drawn as numba draws them (:data:`RNG_HELPERS`).
RANDOM_SEED = ("np.random.seed", "numpy.random.seed")
RANDOM_NORMAL = ("np.random.standard_normal", "numpy.random.standard_normal")


def _is_draw(e: ast.AST) -> bool:
    """``np.random.standard_normal()``: a call with a side effect (the stream moves on)."""
    return isinstance(e, ast.Call) and ast.unparse(e.func) in RANDOM_NORMAL


def _check_draws(s: ast.stmt) -> None:
    """A draw only as the whole value of an assignment, so that C draws in the source's order.

    C leaves the order of a call's arguments (and of an operator's operands) unspecified:
    two draws in one expression, or a draw beside a call, could come out swapped.
    """
    own: list[ast.AST]
    if isinstance(s, (ast.For,)):
        own = [s.iter]
    elif isinstance(s, (ast.If, ast.While)):
        own = [s.test]
    elif isinstance(s, (ast.FunctionDef,)):
        own = []
    else:
        own = [s]
    draws = sum(_is_draw(n) for node in own for n in ast.walk(node))
    if draws and not (draws == 1 and isinstance(s, ast.Assign) and _is_draw(s.value)):
        raise Untranslatable("a random draw inside an expression (C's order of evaluation is not the source's)")


#: Their C: non-temporal stores (x86-64's ``movnti``; a plain store elsewhere), the fence after them.
STREAM_HELPERS = """#if defined(__x86_64__)
#include <immintrin.h>
static inline void appell_stream(double *a, double v)
{
    union { double d; long long i; } b;
    b.d = v;
    _mm_stream_si64(&((union { double d; long long i; } *)a)->i, b.i);
}
static inline void appell_fence(void) { _mm_sfence(); }
#else
static inline void appell_stream(double *a, double v) { *a = v; }
static inline void appell_fence(void) { __atomic_thread_fence(__ATOMIC_SEQ_CST); }
#endif
"""
#: A slice bound of an array of length ``n`` as Python's slice takes it: from the end if
#: negative, clipped to ``[0, n]`` (the run dialect's ``a[lo:hi]``).
SLICE_HELPERS = """static inline int64_t appell_bound(int64_t v, int64_t n)
{
    if (v < 0)
        v += n;
    return v < 0 ? 0 : (v > n ? n : v);
}
"""
#: numba's ``np.random`` stream (its ``_random.c`` and ``randomimpl.py``): a Mersenne Twister per
#: thread, seeded by Knuth's generator from a 32-bit seed, doubles of 53 bits from two draws,
#: normal numbers by Marsaglia's polar method keeping the pair's second for the next call. The
#: squares of ``r2`` are rounded apart (``volatile``): numba does not fuse them into a multiply-add.
RNG_HELPERS = """static __thread struct {
    uint32_t mt[624];
    int32_t index, has_gauss, seeded;
    double gauss;
} appell_rng = {.index = 624};
static void appell_rng_seed(uint32_t seed)
{
    appell_rng.seeded = 1;
    for (uint32_t pos = 0; pos < 624; pos++) {
        appell_rng.mt[pos] = seed;
        seed = 1812433253U * (seed ^ (seed >> 30)) + pos + 1;
    }
    appell_rng.index = 624;
    appell_rng.has_gauss = 0;
    appell_rng.gauss = 0.0;
}
static void appell_rng_twist(void)
{
    uint32_t *mt = appell_rng.mt, y;
    int i;
    if (!appell_rng.seeded)  /* a draw before any seed (numba seeds from the OS): the reference seed */
        appell_rng_seed(5489U);
    for (i = 0; i < 624 - 397; i++) {
        y = (mt[i] & 0x80000000U) | (mt[i + 1] & 0x7fffffffU);
        mt[i] = mt[i + 397] ^ (y >> 1) ^ (-(int32_t)(y & 1) & 0x9908b0dfU);
    }
    for (; i < 623; i++) {
        y = (mt[i] & 0x80000000U) | (mt[i + 1] & 0x7fffffffU);
        mt[i] = mt[i + 397 - 624] ^ (y >> 1) ^ (-(int32_t)(y & 1) & 0x9908b0dfU);
    }
    y = (mt[623] & 0x80000000U) | (mt[0] & 0x7fffffffU);
    mt[623] = mt[396] ^ (y >> 1) ^ (-(int32_t)(y & 1) & 0x9908b0dfU);
    appell_rng.index = 0;
}
/* inline, the twist (every 624 draws, and the first draw of an unseeded stream) apart: the
   thread-local state is then looked up once per normal, not once per 32-bit draw */
static inline uint32_t appell_rng_int32(void)
{
    uint32_t y;
    if (__builtin_expect(appell_rng.index >= 624, 0))
        appell_rng_twist();
    y = appell_rng.mt[appell_rng.index++];
    y ^= y >> 11;
    y ^= (y << 7) & 0x9d2c5680U;
    y ^= (y << 15) & 0xefc60000U;
    return y ^ (y >> 18);
}
static double appell_rng_double(void)
{
    uint32_t a = appell_rng_int32() >> 5, b = appell_rng_int32() >> 6;
    return ((double)b + (double)a * 67108864.0) / 9007199254740992.0;
}
static double appell_rng_normal(void)
{
    if (appell_rng.has_gauss) {
        appell_rng.has_gauss = 0;
        return appell_rng.gauss;
    }
    double x1, x2, r2;
    do {
        x1 = 2.0 * appell_rng_double() - 1.0;
        x2 = 2.0 * appell_rng_double() - 1.0;
        volatile double s1 = x1 * x1, s2 = x2 * x2;
        r2 = s1 + s2;
    } while (!(r2 < 1.0 && r2 != 0.0));
    double f = sqrt(-2.0 * log(r2) / r2);
    appell_rng.gauss = f * x1;
    appell_rng.has_gauss = 1;
    return 0.0 + 1.0 * (f * x2);
}
"""


class Untranslatable(Exception):
    """The source uses something the C tier does not translate (the numba kernels are used)."""


@dataclass(frozen=True)
class ArrayKind:
    """An array: element type and shape (``None``: a 1-D parameter of unknown length).

    A ``None`` entry of ``shape`` is a size known at run time only (a parameter of the
    run modules' entry: its C function takes ``<name>_s<k>``); ``view`` marks a row of a
    two-dimensional array bound to a name (a pointer into it, no size).
    """

    dtype: str
    shape: tuple[int | None, ...] | None
    view: bool = False

    @property
    def size(self) -> int:
        """The number of elements of a fixed-size local (0 for a parameter of unknown length)."""
        return math.prod(d or 0 for d in self.shape) if self.shape else 0

    @property
    def runtime_dims(self) -> tuple[int, ...]:
        """The dimensions whose sizes the C functions take as arguments."""
        return () if self.shape is None or self.view else tuple(k for k, d in enumerate(self.shape) if d is None)


#: A scalar parameter: its C type (``D`` or ``I``).
Kind = ArrayKind | str


@dataclass
class _Signature:
    params: list[str]
    kinds: list[Kind]
    returns: str | None = None  # scalar C type, or None (void)
    out_arrays: list[ArrayKind] = field(default_factory=list)  # a tuple of allocated arrays, as out-params
    out_scalars: list[str] = field(default_factory=list)  # a tuple of scalars, as pointer out-params


def _join(a: str | None, b: str) -> str:
    return b if a is None or a == b else D


def _stores(node: ast.AST) -> dict[str, int]:
    out: dict[str, int] = {}
    for n in ast.walk(node):
        if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
            out[n.id] = out.get(n.id, 0) + 1
        elif isinstance(n, ast.AugAssign) and isinstance(n.target, ast.Name):
            out[n.target.id] = out.get(n.target.id, 0) + 2
    return out


def _number(value: Any) -> tuple[str, str]:
    if isinstance(value, bool):
        return ("1" if value else "0"), I
    if isinstance(value, int):
        return str(value), I
    if isinstance(value, float):
        if math.isnan(value):
            return "NAN", D
        if math.isinf(value):
            return ("INFINITY" if value > 0 else "-INFINITY"), D
        return repr(value), D
    raise Untranslatable(f"constant {value!r}")


def _literal(e: ast.expr) -> Any:
    """The number of a literal (``-0.5`` is ``-`` of ``0.5`` in Python's syntax tree), else None."""
    if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub) and isinstance(e.operand, ast.Constant):
        v = e.operand.value
        return -v if isinstance(v, (int, float)) and not isinstance(v, bool) else None
    return e.value if isinstance(e, ast.Constant) else None


class _Rename(ast.NodeTransformer):
    def __init__(self, old: str, new: str) -> None:
        self.old, self.new = old, new

    def visit_Name(self, node: ast.Name) -> ast.Name:
        return ast.Name(id=self.new, ctx=node.ctx) if node.id == self.old else node


def _rename_loop_variables(body: list[ast.stmt], stores: dict[str, int]) -> None:
    """A loop variable whose name the function also assigns elsewhere gets a name of its own in its loop.

    Python's names are dynamically typed (``s = 0.0`` then ``for s in range(n)``); C's are not.
    After the loop the old name holds the loop's last value, as in Python (see ``_stmt``).
    """
    loops = [n for s in body for n in ast.walk(s) if isinstance(n, ast.For) and isinstance(n.target, ast.Name)]
    for k, loop in enumerate(loops):
        name = loop.target.id  # type: ignore[attr-defined]
        if stores.get(name, 0) > 1:
            new = f"{name}_l{k}"
            loop.target = ast.Name(id=new, ctx=ast.Store())
            loop.body = [_Rename(name, new).visit(b) for b in loop.body]
            loop.appell_name = name  # type: ignore[attr-defined]  # it holds the last value after the loop


_HELPERS = """static int64_t appell_floordiv(int64_t a, int64_t b)
{
    int64_t q = a / b;
    return (q * b != a && ((a < 0) != (b < 0))) ? q - 1 : q;
}
static int64_t appell_mod(int64_t a, int64_t b)
{
    return a - appell_floordiv(a, b) * b;
}
static int64_t appell_iabs(int64_t a) { return a < 0 ? -a : a; }
static double appell_mind(double a, double b) { return b < a ? b : a; }
static double appell_maxd(double a, double b) { return b > a ? b : a; }
static int64_t appell_mini(int64_t a, int64_t b) { return b < a ? b : a; }
static int64_t appell_maxi(int64_t a, int64_t b) { return b > a ? b : a; }
static double appell_sign(double a) { return a > 0.0 ? 1.0 : (a < 0.0 ? -1.0 : a); }
"""


class _Unit:
    """The module: its constants and the functions translated so far (in dependency order)."""

    def __init__(
        self,
        source: str,
        function_type: type,
        constants: dict[str, Any] | None = None,
        externals: dict[str, str] | None = None,
    ) -> None:
        tree = ast.parse(source)
        self.function_type = function_type  # ctranslate's _Function: translates one function
        self.functions: dict[str, ast.FunctionDef] = {}
        self.constants: dict[str, tuple[str, Any]] = {}  # name -> (C type, value or tuple of values)
        self.shapes: dict[str, tuple[int, ...]] = {}  # a constant array's shape (``.reshape``)
        #: functions of another library (called through a pointer the loader sets): name -> C symbol
        self.externals = dict(externals or {})
        #: a run module (externals given): its other module assignments are numba's options
        self.run = opaque = externals is not None
        for name, value in (constants or {}).items():
            self.constants[name] = _number(value)[1], value
        for node in tree.body:
            if isinstance(node, ast.FunctionDef):
                self.functions[node.name] = node
            elif (
                isinstance(node, ast.Assign)
                and len(node.targets) == 1
                and isinstance(node.targets[0], ast.Name)
                and isinstance(node.value, ast.Name)
                and node.value.id in self.externals
            ):  # another name of an external function (the filter's model: ``_ekf_frhs = rhs``)
                self.externals[node.targets[0].id] = self.externals[node.value.id]
            elif isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
                try:
                    self.constants[node.targets[0].id] = self._constant(node.value, node.targets[0].id)
                except Untranslatable:
                    if not opaque:
                        raise
            elif isinstance(node, (ast.Import, ast.ImportFrom)) or (
                isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
            ):
                continue
            else:
                raise Untranslatable(f"module statement {ast.unparse(node)[:60]!r}")
        self.signatures: dict[str, _Signature] = {}
        self.texts: list[str] = []
        self.used_constants: dict[str, str] = {}
        self.active: set[str] = set()

    def _constant(self, value: ast.expr, name: str) -> tuple[str, Any]:
        if isinstance(value, ast.Constant):
            return _number(value.value)[1], value.value
        if isinstance(value, (ast.BinOp, ast.Name)):  # integer arithmetic of earlier constants: folded
            folded = self._integer(value)
            if folded is not None:
                return I, folded
        if isinstance(value, ast.Tuple):  # a tuple of integers (state indices): a constant index array
            items = [_literal(e) for e in value.elts]
            if not all(type(v) is int for v in items):
                raise Untranslatable(f"the tuple {name} holds something other than integers")
            return I, tuple(items)
        if (
            isinstance(value, ast.Call)
            and isinstance(value.func, ast.Attribute)
            and value.func.attr == "reshape"
            and len(value.args) == 1
            and isinstance(value.args[0], ast.Tuple)
        ):
            kind, items = self._constant(value.func.value, name)
            shape = tuple(e.value for e in value.args[0].elts if isinstance(e, ast.Constant) and type(e.value) is int)
            if len(shape) != len(value.args[0].elts) or math.prod(shape) != len(items):
                raise Untranslatable(f"the shape of {name}")
            self.shapes[name] = shape
            return kind, items
        if (
            isinstance(value, ast.Call)
            and ast.unparse(value.func) in ("np.array", "numpy.array")
            and len(value.args) == 1
            and isinstance(value.args[0], (ast.List, ast.Tuple))
        ):
            items = [_literal(e) for e in value.args[0].elts]
            if any(v is None or isinstance(v, bool) for v in items):
                raise Untranslatable("a constant array of something other than numbers")
            dtype = next((k.value for k in value.keywords if k.arg == "dtype"), None)
            ints = all(isinstance(v, int) for v in items)
            if dtype is not None and ast.unparse(dtype) in ("np.int64", "np.intp", "int"):
                return I, tuple(int(v) for v in items)  # type: ignore[arg-type]
            return (I if ints and dtype is None else D), tuple(items)
        raise Untranslatable(f"module value {ast.unparse(value)[:60]!r}")

    def _integer(self, e: ast.expr) -> int | None:
        """The value of an integer expression of literals and earlier integer constants, else None."""
        if isinstance(e, ast.Constant) and type(e.value) is int:
            return e.value
        if isinstance(e, ast.Name):
            known = self.constants.get(e.id)
            return known[1] if known is not None and type(known[1]) is int else None
        if isinstance(e, ast.BinOp) and isinstance(e.op, (ast.Add, ast.Sub, ast.Mult)):
            a, b = self._integer(e.left), self._integer(e.right)
            if a is None or b is None:
                return None
            return a + b if isinstance(e.op, ast.Add) else a - b if isinstance(e.op, ast.Sub) else a * b
        return None

    def constant(self, name: str) -> tuple[str, str, bool]:
        """C name, type, and whether it is an array."""
        kind, value = self.constants[name]
        cname = "c_" + name
        if isinstance(value, tuple):
            body = ", ".join(_number(float(v) if kind == D else v)[0] for v in value) or "0"
            self.used_constants[name] = f"static const {kind} {cname}[{max(len(value), 1)}] = {{{body}}};"
            return cname, kind, True
        self.used_constants[name] = f"static const {kind} {cname} = {_number(value)[0]};"
        return cname, kind, False

    def signature(self, name: str, kinds: list[Kind]) -> _Signature:
        sig = self.signatures.get(name)
        if sig is not None:
            # an integer where the first call passed a float converts (as Python's arithmetic would)
            if len(sig.kinds) != len(kinds) or any(
                a != b and not (a == D and b == I) for a, b in zip(sig.kinds, kinds)
            ):
                raise Untranslatable(f"{name} called with arrays of different shapes")
            return sig
        if name in self.active:
            raise Untranslatable(f"{name} is recursive")
        if name not in self.functions:
            raise Untranslatable(f"call of {name}")
        self.active.add(name)
        fn = self.function_type(self, self.functions[name], kinds)
        self.signatures[name] = fn.sig
        self.texts.append(fn.emit())
        self.active.discard(name)
        return fn.sig


def _returns_a_tuple(functions: dict[str, ast.FunctionDef], e: ast.expr) -> bool:
    """Whether ``e`` calls one of ``functions`` whose returns are all tuples (of scalars, or arrays)."""
    if not (isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id in functions):
        return False
    returns = [n.value for n in ast.walk(functions[e.func.id]) if isinstance(n, ast.Return)]
    return bool(returns) and all(isinstance(v, ast.Tuple) for v in returns)


def _is_slice(e: ast.expr) -> bool:
    """``name[lo:hi]``, either bound left out (no step): a slice the run dialect passes as pointer and length."""
    return (
        isinstance(e, ast.Subscript)
        and isinstance(e.value, ast.Name)
        and isinstance(e.slice, ast.Slice)
        and e.slice.step is None
    )


# the run dialect's forms, for ctranslate's ``_Function`` (``fn``: the function being translated)


def slice_argument(fn: Any, e: ast.expr) -> tuple[str, Kind] | None:
    """``a[lo:hi]`` as an argument: ``("pointer, length", kind)``, or None (see :func:`slice_parts`).

    Parameters
    ----------
    fn : ctranslate._Function
        The caller being translated.
    e : ast.expr
        The argument (None unless a slice).
    """
    parts = slice_parts(fn, e)
    return None if parts is None else (f"{parts[0]}, {parts[1]}", parts[2])


def slice_parts(fn: Any, e: ast.expr) -> tuple[str, str, ArrayKind] | None:
    """``a[lo:hi]`` of a one-dimensional array whose length the C takes: ``(a + lo, length, kind)``, or None.

    The bounds as Python's and numba's slices take them (:data:`SLICE_HELPERS`): a negative
    one counts from the end, both are clipped to ``[0, len(a)]``, an empty slice has length 0.

    Parameters
    ----------
    fn : ctranslate._Function
        The function being translated (its arrays, kinds and expressions).
    e : ast.expr
        The subscript.
    """
    if not _is_slice(e):
        return None
    assert isinstance(e, ast.Subscript) and isinstance(e.slice, ast.Slice) and isinstance(e.value, ast.Name)
    kind, lower = fn.arrays.get(e.value.id), e.slice.lower
    for b in (lower, e.slice.upper):
        calls = [n for n in ast.walk(b) if isinstance(n, ast.Call)] if b is not None else []
        if any(_is_draw(c) or (isinstance(c.func, ast.Name) and c.func.id in fn.unit.functions) for c in calls):
            raise Untranslatable(f"the slice {ast.unparse(e)!r}: a bound with a side effect (the C reads it twice)")
    bounds = [fn.kind(b) for b in (lower, e.slice.upper) if b is not None]
    if kind is None or kind.shape != (None,) or kind.view or any(b != I for b in bounds):
        raise Untranslatable(f"the slice {ast.unparse(e)!r}")
    name = e.value.id
    upper = e.slice.upper
    hi = f"{name}_s0" if upper is None else f"appell_bound({fn.expr(upper)}, {name}_s0)"
    if lower is None:
        return name, hi, ArrayKind(kind.dtype, (None,))
    lo = f"appell_bound({fn.expr(lower)}, {name}_s0)"
    return f"({name} + {lo})", f"appell_maxi({hi} - {lo}, 0)", ArrayKind(kind.dtype, (None,))


def bind_tuple(fn: Any, name: str, e: ast.expr) -> None:
    """``name = f(...)`` of a tuple of scalars: a local array the call fills through pointers.

    Parameters
    ----------
    fn : ctranslate._Function
        The function being translated.
    name : str
        The name bound.
    e : ast.expr
        The call.
    """
    call = fn._helper_call(e)
    if call is None or call[1].out_arrays or not call[1].out_scalars:
        return  # the arrays of a helper: bound by the caller's branch for them
    kinds = set(call[1].out_scalars)
    if len(kinds) != 1:
        raise Untranslatable(f"{name} holds the integers and floats of {call[0]}")
    fn._bind_array(name, ArrayKind(kinds.pop(), (len(call[1].out_scalars),)))
    fn.tuples.add(name)
