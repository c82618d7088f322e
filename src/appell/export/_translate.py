"""A controller kernel's numba source as C99 functions (the straight-line subset the kernels use).

The compiled laws of appell are numba kernels ``control(t, x, p, g, u)`` written in a small
subset of Python: assignments of scalars, arithmetic and the math functions, reads and writes of
the arrays ``x``, ``p``, ``g`` and ``u`` (and of slices of ``g`` handed to an inner law), ``for``
over ``range``, ``while``, ``if``/``elif``/``else``, conditional expressions, ``min``/``max``,
helper functions returning a scalar or a tuple, and module constants. :func:`translate` turns
such a source into C99 that needs only ``math.h`` and ``stdint.h``: every scalar is a
``double``, an ``int64_t`` (loop indices, ``int(...)``, integer arithmetic) or a truth value;
every array is a pointer with its length (``a.shape[0]``, slices ``a[:o]``, ``a[o:]``); a tuple
a helper returns comes back through pointers. Anything outside the subset is refused with the
line it is on (:class:`~appell.errors.InvalidInputError`), so a law that cannot run on a board
says so instead of exporting wrong code.

The C is evaluated in the order the Python is written (no reassociation), so with
``-ffp-contract=off`` (what ``-std=c99`` gives) it reproduces the kernel to rounding.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from typing import Any

from appell.errors import InvalidInputError
from appell.export._cfunction import _Function
from appell.export._ckinds import PREFIX, Arr, F, I, _literal, _refuse, _scalar_or

__all__ = ["CUnit", "translate"]


@dataclass
class CUnit:
    """The C translation of a kernel: its constants and functions, callees first.

    Attributes
    ----------
    constants : list of str
        File-scope ``static const`` definitions the functions use.
    functions : list of str
        ``static`` function definitions, every callee before its callers.
    entry : str
        The C name of the kernel's ``control`` function.
    writes : dict of str to bool
        Whether ``control`` writes through each of its array arguments (``x``, ``p``, ``g``, ``u``).
    """

    constants: list[str] = field(default_factory=list)
    functions: list[str] = field(default_factory=list)
    entry: str = ""
    writes: dict[str, bool] = field(default_factory=dict)


class _ConstantNumpy:
    """What a module constant may use of NumPy: ``np.array([...], dtype=...)`` of numbers (a tuple here)."""

    int64 = int32 = intp = int
    float64 = float

    @staticmethod
    def array(values: Any, dtype: Any = None) -> tuple[Any, ...]:
        """The entries of a 1-D array of numbers, converted by ``dtype``."""
        items = tuple(values)
        if any(isinstance(v, (list, tuple)) for v in items):
            raise ValueError("only 1-D constant arrays export")
        return tuple(dtype(v) for v in items) if dtype is not None else items


class _Module:
    """The kernel module: its constants and functions, translated on demand from ``control``."""

    def __init__(self, source: str, constants: dict[str, Any]) -> None:
        try:
            tree = ast.parse(source)
        except SyntaxError as exc:
            raise InvalidInputError(f"cannot export this controller to C: its kernel does not parse ({exc}).") from None
        self.functions: dict[str, ast.FunctionDef] = {}
        self.values: dict[str, Any] = dict(constants)
        for node in tree.body:
            if isinstance(node, ast.FunctionDef):
                self.functions[node.name] = node
            elif isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
                try:
                    self.values[node.targets[0].id] = eval(  # constants of appell's own kernels
                        compile(ast.Expression(node.value), "<kernel>", "eval"),
                        {"__builtins__": {}, "np": _ConstantNumpy, "numpy": _ConstantNumpy},
                        dict(self.values),
                    )
                except Exception:
                    raise _refuse(node, "a module-level value that is not a constant") from None
            elif isinstance(node, (ast.Import, ast.ImportFrom)) or (
                isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
            ):
                continue
            else:
                raise _refuse(node, "a module-level statement")
        self.done: dict[str, _Function] = {}
        self.order: list[_Function] = []
        self.active: set[str] = set()
        self.used_constants: dict[str, str] = {}

    def constant(self, name: str, node: ast.AST) -> tuple[str, Any]:
        value = self.values[name]
        cname = PREFIX + name
        if isinstance(value, tuple):
            items = [_literal(v) for v in value]
            kind = F if any(k == F for _, k in items) else I
            body = ", ".join(c for c, _ in items)
            self.used_constants[name] = f"static const {kind} {cname}[{len(items)}] = {{{body}}};"
            return cname, ("tuple", kind, len(items))
        text, kind = _literal(value)
        self.used_constants[name] = f"static const {kind} {cname} = {text};"
        return cname, kind

    def function(self, name: str, kinds: list[Any], node: ast.AST) -> _Function:
        fn = self.done.get(name)
        if fn is not None:
            if [_scalar_or(k) for k in fn.param_kinds] != [_scalar_or(k) for k in kinds]:
                # one C signature per helper: a scalar argument of another kind is converted
                for a, b in zip(fn.param_kinds, kinds):
                    if isinstance(a, Arr) != isinstance(b, Arr):
                        raise _refuse(node, f"helper {name} is called with an array and a scalar in one place")
            return fn
        if name in self.active:
            raise _refuse(node, f"helper {name} calls itself (recursion does not export)")
        if name not in self.functions:
            raise _refuse(node, f"call of {name}, which is neither a kernel helper nor a math function")
        self.active.add(name)
        fn = _Function(self, self.functions[name], kinds)
        fn.translate()
        self.active.discard(name)
        self.done[name] = fn
        self.order.append(fn)
        return fn


_HELPERS = f"""static int64_t {PREFIX}floordiv(int64_t a, int64_t b)
{{
    int64_t q = a / b;
    return (q * b != a && ((a < 0) != (b < 0))) ? q - 1 : q;
}}

static int64_t {PREFIX}iabs(int64_t a)
{{
    return a < 0 ? -a : a;
}}

static double {PREFIX}mind(double a, double b)
{{
    return b < a ? b : a;
}}

static double {PREFIX}maxd(double a, double b)
{{
    return b > a ? b : a;
}}

static int64_t {PREFIX}mini(int64_t a, int64_t b)
{{
    return b < a ? b : a;
}}

static int64_t {PREFIX}maxi(int64_t a, int64_t b)
{{
    return b > a ? b : a;
}}

static double {PREFIX}sign(double a)
{{
    return a > 0.0 ? 1.0 : (a < 0.0 ? -1.0 : a);
}}
"""


def translate(source: str, constants: dict[str, Any]) -> CUnit:
    """The C99 translation of a kernel source's ``control(t, x, p, g, u)``.

    Parameters
    ----------
    source : str
        The numba source of a :class:`~appell.simulate.controller.ControllerKernel`.
    constants : dict
        The module constants the kernel may use (``N_STATES``, ``N_INPUTS``, ...).

    Returns
    -------
    CUnit
        The constants and ``static`` functions, callees first; ``entry`` is ``control``'s C name.

    Raises
    ------
    InvalidInputError
        The kernel uses something outside the subset that exports (named with its line).
    """
    module = _Module(source, constants)
    if "control" not in module.functions:
        raise InvalidInputError("cannot export this controller to C: its kernel defines no control(t, x, p, g, u).")
    fn = module.function("control", [F, Arr(), Arr(), Arr(), Arr()], module.functions["control"])
    helpers = []
    text_all = "\n".join(f.text for f in module.order)
    for chunk in _HELPERS.strip().split("\n\n"):
        name = chunk.split("(")[0].split()[-1]
        if name + "(" in text_all:
            helpers.append(chunk)
    unit = CUnit(
        constants=list(module.used_constants.values()),
        functions=helpers + [f.text for f in module.order],
        entry=fn.cname,
        writes={p: p in fn.writes for p in fn.params},
    )
    return unit
