"""C of a model module's kernels: the numba dialect of the generated rhs, translated for the C tier.

The model module's ``rhs(x, u, p, out)`` and ``power_coeffs(x, p, out)`` (eqs. 51 and 19, as
:mod:`appell.codegen.emit` and :func:`appell.mechanics._implicit_runtime.implicit_kernel_source`
write them) use a small part of Python: scalar arithmetic and the math functions, 1-D and 2-D
float arrays of constant shape (``np.zeros``, ``np.empty``, sympy's ``zeros(() + shape)``),
integer pivot arrays, ``range`` loops, ``if``, module constants (``np.array`` of numbers)
and helpers that take arrays and return a scalar, nothing or a tuple of the arrays they
allocate. :func:`translate_kernels` writes that as C99: every array a fixed-size local or a
pointer, 2-D indices row-major, a helper's returned arrays passed in by its caller, Python's
true division kept (``int / int`` is a double). Anything else raises :class:`Untranslatable`,
and the model keeps its numba kernels (:mod:`appell.simulate.jit.ctier`).
"""

from __future__ import annotations

import ast
import math

from appell.simulate.jit.cdialect import (
    _ALLOC,
    _EXTERNAL,
    _HELPERS,
    _INTRINSICS,
    _PREFIX,
    MATH1,
    MATH2,
    RANDOM_NORMAL,
    RANDOM_SEED,
    ArrayKind,
    D,
    I,
    Kind,
    Untranslatable,
    _check_draws,
    _is_slice,
    _join,
    _number,
    _rename_loop_variables,
    _returns_a_tuple,
    _Signature,
    _stores,
    _Unit,
    bind_tuple,
    slice_argument,
    slice_parts,
)

__all__ = ["MATH1", "MATH2", "ArrayKind", "D", "I", "Kind", "Untranslatable", "translate_kernels"]


class _Function:
    """One function: folded integer constants, its arrays, its scalars' types, then C."""

    def __init__(self, unit: _Unit, node: ast.FunctionDef, kinds: list[Kind]) -> None:
        a = node.args
        if a.vararg or a.kwarg or a.kwonlyargs or a.defaults or a.posonlyargs:
            raise Untranslatable(f"{node.name} has default, keyword or variadic arguments")
        self.unit = unit
        self.node = node
        self.params = [x.arg for x in a.args]
        if len(self.params) != len(kinds):
            raise Untranslatable(f"{node.name} takes {len(self.params)} arguments")
        self.body = [s for s in node.body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
        _rename_loop_variables(self.body, _stores(node))
        stores = _stores(node)
        for p, k in zip(self.params, kinds):
            if stores.get(p) and isinstance(k, ArrayKind):
                raise Untranslatable(f"{node.name} reassigns its argument {p}")
        self.fold: dict[str, int] = {}
        for s in self.body:
            if (
                isinstance(s, ast.Assign)
                and len(s.targets) == 1
                and isinstance(s.targets[0], ast.Name)
                and stores.get(s.targets[0].id) == 1
                and s.targets[0].id not in self.params
            ):
                value = s.value
                if isinstance(value, ast.Name) and value.id in unit.constants:  # n = N_STATES
                    value = ast.Constant(unit.constants[value.id][1])
                if isinstance(value, ast.Constant) and type(value.value) is int:
                    self.fold[s.targets[0].id] = value.value
        self.arrays: dict[str, ArrayKind] = {p: k for p, k in zip(self.params, kinds) if isinstance(k, ArrayKind)}
        #: names bound to a helper's tuple of scalars (``w = f(...)``, then ``w[k]``): a local array in C
        self.tuples: set[str] = set()
        #: names bound to slices ``a[lo:hi]`` (run modules): a pointer and a length ``<name>_s0``
        self.slices: set[str] = set()
        #: the scalar parameters (by value in C: the function may assign them)
        self.scalar_params: dict[str, str] = {p: k for p, k in zip(self.params, kinds) if isinstance(k, str)}
        self.scalars: dict[str, str] = dict(self.scalar_params)
        self.loop_ends = 0
        self.sig = _Signature(self.params, list(kinds))
        self._arrays(self.body)
        self._returns()
        for _ in range(6):  # types only widen (int -> double): a few passes reach the fixpoint
            before = dict(self.scalars), self.sig.returns
            self._infer(self.body)
            if (dict(self.scalars), self.sig.returns) == before:
                break
        else:  # pragma: no cover
            raise Untranslatable(f"{node.name}: the types do not settle")

    # ------------------------------------------------------------------ arrays and returns
    def _shape(self, e: ast.expr) -> tuple[int, ...]:
        if isinstance(e, ast.BinOp) and isinstance(e.op, ast.Add):
            return self._shape(e.left) + self._shape(e.right)
        if isinstance(e, ast.Tuple):
            return tuple(self._int_constant(x) for x in e.elts)
        return (self._int_constant(e),)

    def _int_constant(self, e: ast.expr) -> int:
        if isinstance(e, ast.Constant) and type(e.value) is int:
            return e.value
        if isinstance(e, ast.Name) and e.id in self.fold:
            return self.fold[e.id]
        if isinstance(e, ast.Name) and e.id in self.unit.constants and self.unit.constants[e.id][0] == I:
            value = self.unit.constants[e.id][1]
            if isinstance(value, int):
                return value
        if isinstance(e, ast.UnaryOp) and isinstance(e.op, ast.USub):
            return -self._int_constant(e.operand)
        if isinstance(e, ast.BinOp) and isinstance(e.op, (ast.Add, ast.Sub, ast.Mult)):
            a, b = self._int_constant(e.left), self._int_constant(e.right)
            return a + b if isinstance(e.op, ast.Add) else a - b if isinstance(e.op, ast.Sub) else a * b
        raise Untranslatable(f"an array size that is not a constant: {ast.unparse(e)!r}")

    def _allocation(self, e: ast.expr) -> ArrayKind | None:
        if not isinstance(e, ast.Call):
            return None
        copied = self._copied(e)
        if copied is not None:
            kind = self.arrays[copied]
            if kind.shape is None or kind.runtime_dims or kind.view:
                raise Untranslatable(f"a copy of {copied}, whose size is not a constant")
            return kind
        f = ast.unparse(e.func)
        if f.split(".")[-1] not in _ALLOC or f not in ("zeros", "np.zeros", "np.empty", "numpy.zeros", "numpy.empty"):
            return None
        if len(e.args) != 1:
            raise Untranslatable(f"{f} with {len(e.args)} arguments")
        dtype = D
        for k in e.keywords:
            text = ast.unparse(k.value)
            if k.arg != "dtype" or text not in ("np.int64", "np.intp", "np.float64", "float", "int"):
                raise Untranslatable(f"{f}(..., {k.arg}={text})")
            dtype = I if text in ("np.int64", "np.intp", "int") else D
        return ArrayKind(dtype, self._shape(e.args[0]))

    def _bind_array(self, name: str, kind: ArrayKind) -> None:
        old = self.arrays.get(name)
        if old is not None and old != kind:
            raise Untranslatable(f"{name} holds arrays of different shapes")
        if name in self.scalars:
            raise Untranslatable(f"{name} is a scalar and an array")
        self.arrays[name] = kind

    def _copied(self, e: ast.Call) -> str | None:
        """``name`` of ``name.copy()`` (an array of the function), else None."""
        f = e.func
        if isinstance(f, ast.Attribute) and f.attr == "copy" and not e.args and isinstance(f.value, ast.Name):
            return f.value.id if f.value.id in self.arrays else None
        return None

    def _row(self, e: ast.expr) -> tuple[str, ArrayKind] | None:
        """``A[i]`` of a two-dimensional array ``A``: a pointer to the row (C) and its kind (a view)."""
        if not (isinstance(e, ast.Subscript) and isinstance(e.value, ast.Name) and e.value.id in self.arrays):
            return None
        kind = self.arrays[e.value.id]
        if kind.shape is None or len(kind.shape) != 2 or isinstance(e.slice, (ast.Tuple, ast.Slice)):
            return None
        cols = kind.shape[1]
        if cols is None:
            raise Untranslatable(f"a row of {e.value.id}, whose row length is not a constant")
        return f"({e.value.id} + ({self.expr(e.slice)}) * {cols})", ArrayKind(kind.dtype, (cols,), view=True)

    def _argument(self, arg: ast.expr, callee: str) -> tuple[str, Kind]:
        """One argument of a call: ``(C text, kind)``; an array passes its pointer and run-time sizes.

        In a run module a helper's array parameter has a first dimension known at run time
        (numba compiles one function for every length): the caller passes its length.
        """
        prefix = slice_argument(self, arg) if self.unit.run else None
        if prefix is not None:  # a[lo:hi]: its pointer and the slice's length
            return prefix
        row = self._row(arg)
        if isinstance(arg, ast.Name) and arg.id in self.arrays:
            kind, text = self.arrays[arg.id], arg.id
        elif row is not None:
            text, kind = row
        else:
            if self._is_array(arg):
                raise Untranslatable(f"{callee} called with {ast.unparse(arg)!r}")
            return self.expr(arg), self.kind(arg)
        if not self.unit.run or kind.shape is None:
            return ", ".join([text, *(f"{text}_s{k}" for k in kind.runtime_dims)]), kind
        if kind.view and row is None:
            raise Untranslatable(f"{callee} called with the row {arg.id} (its length is not known)")  # type: ignore[attr-defined]
        first = kind.shape[0]
        size = f"{arg.id}_s0" if first is None else str(first)  # type: ignore[attr-defined]
        extra = [f"{arg.id}_s{k}" for k in kind.runtime_dims if k > 0]  # type: ignore[attr-defined]
        return ", ".join([text, size, *extra]), ArrayKind(kind.dtype, (None, *kind.shape[1:]))

    def _is_array(self, e: ast.expr) -> bool:
        return isinstance(e, ast.Name) and (
            e.id in self.arrays or (e.id in self.unit.constants and isinstance(self.unit.constants[e.id][1], tuple))
        )

    def _helper_call(self, e: ast.expr) -> tuple[str, _Signature, list[str]] | None:
        """A call of a module function: its name, signature and arguments (C text)."""
        if not (isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id in self.unit.functions):
            return None
        if e.keywords:
            raise Untranslatable(f"keywords in the call of {e.func.id}")
        texts, kinds = [], []
        for arg in e.args:
            text, kind = self._argument(arg, e.func.id)
            texts.append(text)
            kinds.append(kind)
        sig = self.unit.signature(e.func.id, kinds)
        for want, got in zip(sig.kinds, kinds):
            if isinstance(want, ArrayKind) and want != got:
                raise Untranslatable(f"{e.func.id} called with arrays of different shapes")
        return e.func.id, sig, texts

    def _external_call(self, e: ast.expr) -> tuple[str, list[str]] | None:
        """A call of a function of another library (the model's rhs): its pointer and array arguments."""
        if not (isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id in self.unit.externals):
            return None
        texts = []
        for arg in e.args:
            row = self._row(arg)
            if row is not None:
                texts.append(row[0])
            elif isinstance(arg, ast.Name) and arg.id in self.arrays:
                texts.append(arg.id)
            else:
                raise Untranslatable(f"{e.func.id} called with {ast.unparse(arg)!r}")
        return f"{_EXTERNAL}{self.unit.externals[e.func.id]}", texts

    def _arrays(self, body: list[ast.stmt]) -> None:
        for s in body:
            if isinstance(s, ast.Assign):
                if len(s.targets) != 1:
                    raise Untranslatable("a chained assignment")
                t = s.targets[0]
                alloc = self._allocation(s.value)
                # a helper called with arrays only may return arrays; its signature is fixed here
                arrays_only = isinstance(s.value, ast.Call) and all(
                    isinstance(a, ast.Name) and a.id in self.arrays for a in s.value.args
                )
                call = self._helper_call(s.value) if arrays_only else None
                row = self._row(s.value) if isinstance(t, ast.Name) else None
                if row is not None:  # a name bound to rows (of any length): a pointer, no size
                    self._bind_array(t.id, ArrayKind(row[1].dtype, (None,), view=True))  # type: ignore[attr-defined]
                elif alloc is not None:
                    if not isinstance(t, ast.Name):
                        raise Untranslatable("an allocation into something that is not a name")
                    self._bind_array(t.id, alloc)
                elif call is not None and call[1].out_arrays:
                    targets = t.elts if isinstance(t, ast.Tuple) else [t]
                    if len(targets) != len(call[1].out_arrays) or not all(isinstance(x, ast.Name) for x in targets):
                        raise Untranslatable(f"the arrays of {call[0]} unpacked into something else")
                    for x, kind in zip(targets, call[1].out_arrays):
                        self._bind_array(x.id, kind)  # type: ignore[attr-defined]
                elif isinstance(t, ast.Name) and isinstance(s.value, ast.Name) and s.value.id in self.arrays:
                    raise Untranslatable(f"array alias {t.id} = {s.value.id}")
                elif isinstance(t, ast.Name) and _returns_a_tuple(self.unit.functions, s.value):
                    bind_tuple(self, t.id, s.value)
                elif isinstance(t, ast.Name) and self.unit.run and _is_slice(s.value):
                    base = self.arrays.get(s.value.value.id)  # type: ignore[attr-defined]
                    if base is None or base.shape != (None,) or base.view:
                        raise Untranslatable(f"the slice {ast.unparse(s.value)!r}")
                    self._bind_array(t.id, ArrayKind(base.dtype, (None,)))  # a pointer and its length
                    self.slices.add(t.id)
            elif isinstance(s, ast.Expr) and isinstance(s.value, ast.Call):
                if all(isinstance(a, ast.Name) and a.id in self.arrays for a in s.value.args):
                    self._helper_call(s.value)  # its signature fixed in source order, as the calls above
            for child in ("body", "orelse"):
                inner = getattr(s, child, None)
                if isinstance(inner, list) and not isinstance(s, ast.FunctionDef):
                    self._arrays(inner)

    def _returns(self) -> None:
        returns = [n for n in ast.walk(self.node) if isinstance(n, ast.Return)]
        last = self.body[-1] if self.body else None
        for r in returns:
            v = r.value
            items = v.elts if isinstance(v, ast.Tuple) else None
            if items is not None and items and all(isinstance(x, ast.Name) and x.id in self.arrays for x in items):
                if r is not last or len(returns) != 1:
                    raise Untranslatable(f"{self.node.name} returns its arrays other than at its end")
                for x in items:
                    if x.id in self.params:  # type: ignore[attr-defined]
                        raise Untranslatable(f"{self.node.name} returns its argument")
                self.out_names = [x.id for x in items]  # type: ignore[attr-defined]
                self.sig.out_arrays = [self.arrays[n] for n in self.out_names]
            elif items is not None:
                if not self.unit.run:
                    raise Untranslatable(f"{self.node.name} returns a tuple of scalars")
                if self.sig.out_scalars and len(self.sig.out_scalars) != len(items):
                    raise Untranslatable(f"{self.node.name} returns tuples of different lengths")
                self.sig.out_scalars = [I] * len(items)  # widened by the inference (int -> double)
        if not self.sig.out_arrays:
            self.out_names = []

    # ------------------------------------------------------------------ scalar types
    def kind(self, e: ast.expr) -> str:
        if isinstance(e, ast.Constant):
            return _number(e.value)[1]
        if isinstance(e, ast.Name):
            if e.id in self.fold:
                return I
            if e.id in self.scalars:
                return self.scalars[e.id]
            if e.id in self.unit.constants and not isinstance(self.unit.constants[e.id][1], tuple):
                return self.unit.constants[e.id][0]
            if e.id in ("pi", "True", "False"):
                return D if e.id == "pi" else I
            if e.id in self.arrays:
                raise Untranslatable(f"the array {e.id} used as a number")
            return D  # assigned later in the source order (a loop): widened by the next pass
        if isinstance(e, ast.Attribute) and ast.unparse(e) in ("np.pi", "math.pi", "np.inf", "math.inf"):
            return D
        if isinstance(e, ast.Subscript):
            if self._shape_of(e) is not None:
                return I
            return self._array_of(e)[1].dtype
        if isinstance(e, ast.BinOp):
            a, b = self.kind(e.left), self.kind(e.right)
            if isinstance(e.op, (ast.Div, ast.Pow)):
                return D
            if isinstance(e.op, (ast.FloorDiv, ast.Mod)):
                if a != I or b != I:
                    raise Untranslatable("// or % of floats")
                return I
            if isinstance(e.op, (ast.Add, ast.Sub, ast.Mult)):
                return I if a == b == I else D
            if isinstance(e.op, (ast.BitAnd, ast.BitOr)):  # non-short-circuit logic of truth values
                if a != I or b != I:
                    raise Untranslatable("& or | of floats")
                return I
            raise Untranslatable(f"operator {type(e.op).__name__}")
        if isinstance(e, ast.UnaryOp):
            return I if isinstance(e.op, ast.Not) else self.kind(e.operand)
        if isinstance(e, (ast.Compare, ast.BoolOp)):
            for x in [e.left, *e.comparators] if isinstance(e, ast.Compare) else e.values:
                self.kind(x)
            return I
        if isinstance(e, ast.IfExp):
            self.kind(e.test)
            return _join(self.kind(e.body), self.kind(e.orelse))
        if isinstance(e, ast.Call):
            call = self._helper_call(e)
            if call is not None:
                if call[1].out_arrays or call[1].returns is None:
                    raise Untranslatable(f"{call[0]} used as a number")
                return call[1].returns
            f = ast.unparse(e.func).removeprefix("np.").removeprefix("math.")
            kinds = [self.kind(x) for x in e.args]
            if f in ("int", "int64", "uint64"):  # uint64: numba's index without wraparound; C has none
                return I
            if ast.unparse(e.func) in RANDOM_NORMAL and self.unit.run and not e.args and not e.keywords:
                return D
            if ast.unparse(e.func) == "np.round" and len(e.args) == 1 and not e.keywords:
                return D  # numba's np.round of a float: half to even (llvm.rint), C's rint
            if f in ("float", "float64"):
                return D
            if f == "nextafter":
                return D
            if f in ("abs", "absolute", "min", "max", "minimum", "maximum", "sign") and kinds:
                return I if all(k == I for k in kinds) and f != "abs" else D
            if f in MATH1 or f in MATH2:
                return D
            raise Untranslatable(f"call of {f}")
        raise Untranslatable(f"expression {ast.unparse(e)[:60]!r}")

    def _array_of(self, e: ast.Subscript) -> tuple[str, ArrayKind, list[ast.expr]]:
        if not isinstance(e.value, ast.Name):
            raise Untranslatable(f"subscript of {ast.unparse(e.value)!r}")
        name = e.value.id
        index = e.slice
        idx = list(index.elts) if isinstance(index, ast.Tuple) else [index]
        if any(isinstance(x, ast.Slice) for x in idx):
            raise Untranslatable(f"a slice of {name}")
        if name in self.arrays:
            return name, self.arrays[name], idx
        if name in self.unit.constants and isinstance(self.unit.constants[name][1], tuple):
            kind, value = self.unit.constants[name]
            return name, ArrayKind(kind, self.unit.shapes.get(name, (len(value),))), idx
        raise Untranslatable(f"{name} indexed but not an array")

    def _shape_of(self, e: ast.Subscript) -> str | None:
        """C of ``a.shape[k]`` (a constant, or the size the function takes), else None."""
        v = e.value
        if not (isinstance(v, ast.Attribute) and v.attr == "shape" and isinstance(v.value, ast.Name)):
            return None
        kind = self.arrays.get(v.value.id)
        if kind is None or kind.shape is None or kind.view:
            raise Untranslatable(f"the shape of {v.value.id}")
        k = self._int_constant(e.slice)
        if not 0 <= k < len(kind.shape):
            raise Untranslatable(f"{v.value.id}.shape[{k}]")
        d = kind.shape[k]
        return f"{v.value.id}_s{k}" if d is None else str(d)

    def _bind_scalar(self, name: str, kind: str) -> None:
        if name in self.arrays:
            raise Untranslatable(f"{name} is an array and a scalar")
        if name in self.fold:
            return
        self.scalars[name] = _join(self.scalars.get(name), kind)

    def _infer(self, body: list[ast.stmt]) -> None:
        for s in body:
            _check_draws(s)
            if isinstance(s, ast.Assign):
                t = s.targets[0]
                if self._allocation(s.value) is not None or (isinstance(t, ast.Name) and t.id in self.arrays):
                    continue  # an allocation, a copy or a row bound by _arrays
                call = self._helper_call(s.value)
                if call is not None and call[1].out_arrays:
                    continue
                if call is not None and isinstance(t, ast.Tuple):
                    if len(call[1].out_scalars) != len(t.elts) or not all(isinstance(x, ast.Name) for x in t.elts):
                        raise Untranslatable(f"the results of {call[0]} unpacked into something else")
                    for x, k in zip(t.elts, call[1].out_scalars):
                        self._bind_scalar(x.id, k)  # type: ignore[attr-defined]
                    continue
                kind = self.kind(s.value)
                if isinstance(t, ast.Name):
                    self._bind_scalar(t.id, kind)
                elif isinstance(t, ast.Subscript):
                    self._array_of(t)
                else:
                    raise Untranslatable(f"assignment to {ast.unparse(t)!r}")
            elif isinstance(s, ast.AugAssign):
                kind = self.kind(s.value)
                if isinstance(s.target, ast.Name):
                    self._bind_scalar(s.target.id, D if isinstance(s.op, ast.Div) else kind)
            elif isinstance(s, ast.For):
                if not isinstance(s.target, ast.Name) or s.orelse:
                    raise Untranslatable("a for loop that is not over a name (or has else)")
                self._range(s.iter)
                if _stores(ast.Module(body=s.body, type_ignores=[])).get(s.target.id):
                    raise Untranslatable(f"the loop variable {s.target.id} is assigned in the loop")
                self._bind_scalar(s.target.id, I)
                self._infer(s.body)
            elif isinstance(s, ast.If) or (isinstance(s, ast.While) and not s.orelse and self.unit.run):
                self.kind(s.test)
                self._infer(s.body)
                self._infer(s.orelse)
            elif isinstance(s, ast.Return):
                if s.value is not None and self.sig.out_scalars and isinstance(s.value, ast.Tuple):
                    outs = self.sig.out_scalars
                    self.sig.out_scalars = [_join(k, self.kind(x)) for k, x in zip(outs, s.value.elts)]
                elif s.value is not None and not self.out_names:
                    self.sig.returns = _join(self.sig.returns, self.kind(s.value))
            elif isinstance(s, ast.Expr):
                call = self._helper_call(s.value)
                if call is not None and call[1].out_arrays:
                    raise Untranslatable(f"the arrays of {call[0]} are dropped")
                if call is None and self._external_call(s.value) is None and self._intrinsic(s.value) is None:
                    raise Untranslatable(f"statement {ast.unparse(s)[:60]!r}")
            elif not (isinstance(s, ast.Pass) or (isinstance(s, (ast.Break, ast.Continue)) and self.unit.run)):
                raise Untranslatable(f"statement {type(s).__name__}")

    def _intrinsic(self, e: ast.expr) -> str | None:
        """C of a call of an intrinsic of the run modules (a plain store, a fence, a seed), else None."""
        if self.unit.run and isinstance(e, ast.Call) and ast.unparse(e.func) in RANDOM_SEED:
            if len(e.args) != 1 or e.keywords or self.kind(e.args[0]) != I:
                raise Untranslatable("np.random.seed of something other than one integer")
            return f"appell_rng_seed((uint32_t)({self.expr(e.args[0])}))"  # numba's seed: the low 32 bits
        if not (isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id in _INTRINSICS):
            return None
        template, arity = _INTRINSICS[e.func.id]
        if len(e.args) != arity:
            raise Untranslatable(f"{e.func.id} with {len(e.args)} arguments")
        if arity:
            name, kind, idx = self._array_of(ast.Subscript(value=e.args[0], slice=e.args[1], ctx=ast.Load()))
            return template.format(name, self._index(name, kind, idx), self.expr(e.args[2]))
        return template

    def _range(self, e: ast.expr) -> list[ast.expr]:
        if not (isinstance(e, ast.Call) and isinstance(e.func, ast.Name) and e.func.id == "range"):
            raise Untranslatable("a for loop not over range(...)")
        if not 1 <= len(e.args) <= 3 or e.keywords:
            raise Untranslatable("range with other arguments")
        for x in e.args:
            if self.kind(x) != I:
                raise Untranslatable("range of a float")
        if len(e.args) == 3 and self._int_constant(e.args[2]) == 0:
            raise Untranslatable("range with a step of 0")
        return list(e.args)

    # ------------------------------------------------------------------ C
    def expr(self, e: ast.expr) -> str:
        if isinstance(e, ast.Constant):
            return _number(e.value)[0]
        if isinstance(e, ast.Name):
            if e.id in self.fold:
                return str(self.fold[e.id])
            if e.id == "pi":
                return repr(math.pi)
            if e.id in ("True", "False"):
                return "1" if e.id == "True" else "0"
            if e.id in self.unit.constants and e.id not in self.scalars:
                return self.unit.constant(e.id)[0]
            return e.id
        if isinstance(e, ast.Attribute):
            return "INFINITY" if e.attr == "inf" else repr(math.pi)  # np.pi, np.inf (kind() refused the others)
        if isinstance(e, ast.Subscript):
            shape = self._shape_of(e)
            if shape is not None:
                return shape
            name, kind, idx = self._array_of(e)
            cname = self.unit.constant(name)[0] if name not in self.arrays else name
            return f"{cname}[{self._index(name, kind, idx)}]"
        if isinstance(e, ast.BinOp):
            a, b = self.expr(e.left), self.expr(e.right)
            ka, kb = self.kind(e.left), self.kind(e.right)
            if isinstance(e.op, ast.Div):
                return f"((double)({a}) / (double)({b}))"
            if isinstance(e.op, ast.Pow):
                return f"pow((double)({a}), (double)({b}))"
            if isinstance(e.op, ast.FloorDiv):
                return f"appell_floordiv({a}, {b})"
            if isinstance(e.op, ast.Mod):
                return f"appell_mod({a}, {b})"
            op = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.BitAnd: "&", ast.BitOr: "|"}[type(e.op)]
            if ka != kb:  # int with double: the int converted (as Python does)
                a = f"(double)({a})" if ka == I else a
                b = f"(double)({b})" if kb == I else b
            return f"({a} {op} {b})"
        if isinstance(e, ast.UnaryOp):
            sign = {ast.USub: "-", ast.UAdd: "+", ast.Not: "!"}.get(type(e.op))
            if sign is None:
                raise Untranslatable("operator ~")
            return f"({sign}{self.expr(e.operand)})"
        if isinstance(e, ast.Compare):
            ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
            parts, left = [], e.left
            for op_node, right in zip(e.ops, e.comparators):
                rel = ops.get(type(op_node))
                if rel is None:
                    raise Untranslatable(f"comparison {type(op_node).__name__}")
                parts.append(f"({self.expr(left)} {rel} {self.expr(right)})")
                left = right
            return "(" + " && ".join(parts) + ")"
        if isinstance(e, ast.BoolOp):
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(self.expr(x) for x in e.values) + ")"
        if isinstance(e, ast.IfExp):
            return f"({self.expr(e.test)} ? {self.expr(e.body)} : {self.expr(e.orelse)})"
        if isinstance(e, ast.Call):
            call = self._helper_call(e)
            if call is not None:
                return f"{_PREFIX}{call[0]}({', '.join(call[2])})"
            f = ast.unparse(e.func).removeprefix("np.").removeprefix("math.")
            args = [self.expr(x) for x in e.args]
            kinds = [self.kind(x) for x in e.args]
            if ast.unparse(e.func) in RANDOM_NORMAL and self.unit.run and not args:
                return "appell_rng_normal()"
            if ast.unparse(e.func) == "np.round" and len(args) == 1 and not e.keywords:
                return f"rint((double)({args[0]}))"
            if f in ("int", "int64", "uint64") and len(args) == 1:
                return f"((int64_t)({args[0]}))"
            if f in ("float", "float64") and len(args) == 1:
                return f"((double)({args[0]}))"
            if f in ("abs", "absolute") and len(args) == 1:
                return f"fabs((double)({args[0]}))" if kinds[0] == D else f"appell_iabs({args[0]})"
            if f in ("min", "max", "minimum", "maximum") and len(args) >= 2:
                which = f"appell_{f[:3]}{'i' if all(k == I for k in kinds) else 'd'}"
                text = args[0]
                for a in args[1:]:  # Python's min(a, b, c): pairwise from the left
                    text = f"{which}({text}, {a})"
                return text
            if f == "nextafter" and len(args) == 2:
                return f"nextafter((double)({args[0]}), (double)({args[1]}))"
            if f == "sign" and len(args) == 1:
                return f"appell_sign((double)({args[0]}))"
            if f in MATH1 and len(args) == 1:
                return f"{MATH1[f]}((double)({args[0]}))"
            if f in MATH2 and len(args) == 2:
                return f"{MATH2[f]}((double)({args[0]}), (double)({args[1]}))"
            raise Untranslatable(f"call of {f}")
        raise Untranslatable(f"expression {ast.unparse(e)[:60]!r}")

    def _index(self, name: str, kind: ArrayKind, idx: list[ast.expr]) -> str:
        for x in idx:
            if self.kind(x) != I:
                raise Untranslatable(f"a float index of {name}")
            if isinstance(x, ast.UnaryOp) and isinstance(x.op, ast.USub):
                raise Untranslatable(f"a negative index of {name}")
        parts = [self.expr(x) for x in idx]
        if len(parts) == 1 and (kind.shape is None or len(kind.shape) == 1):
            return parts[0]
        if kind.shape is None or len(kind.shape) != len(parts):
            raise Untranslatable(f"{len(parts)} indices of {name}")
        flat = parts[0]
        for p, n in zip(parts[1:], kind.shape[1:]):
            flat = f"({flat}) * {n} + ({p})"
        return flat

    def emit(self) -> str:
        sig = self.sig
        params = []
        for n, k in zip(self.params, sig.kinds):
            if isinstance(k, str):
                if self.scalars[n] != k:
                    raise Untranslatable(f"{self.node.name} assigns a float to its integer argument {n}")
                params.append(f"{k} {n}")
            else:
                params += [f"{k.dtype} *{n}", *(f"{I} {n}_s{d}" for d in k.runtime_dims)]
        params += [f"{k.dtype} *{n}" for n, k in zip(self.out_names, sig.out_arrays)]
        params += [f"{k} *_r{i}" for i, k in enumerate(sig.out_scalars)]
        ret = sig.returns or "void"
        lines = [f"static {ret} {_PREFIX}{self.node.name}({', '.join(params) or 'void'})", "{"]
        for name, k in self.arrays.items():
            if name in self.slices:
                lines.append(f"    {k.dtype} *{name} = 0;\n    {I} {name}_s0 = 0;")
            elif k.view:
                lines.append(f"    {k.dtype} *{name} = 0;")
            elif name not in self.params and name not in self.out_names:
                lines.append(f"    {k.dtype} {name}[{max(k.size, 1)}];")
        for name, t in self.scalars.items():
            if name not in self.scalar_params:
                lines.append(f"    {t} {name} = 0;")
        self.out: list[str] = []
        self._block(self.body, 1)
        if self.loop_ends:
            lines.append("    int64_t " + ", ".join(f"_end{i}, _it{i}" for i in range(self.loop_ends)) + ";")
        return "\n".join([*lines, *self.out, "}"])

    def _w(self, depth: int, text: str) -> None:
        self.out.append("    " * depth + text)

    def _block(self, body: list[ast.stmt], depth: int) -> None:
        for s in body:
            self._stmt(s, depth)

    def _stmt(self, s: ast.stmt, depth: int) -> None:
        if isinstance(s, ast.Assign):
            t = s.targets[0]
            alloc = self._allocation(s.value)
            if alloc is not None:
                name = t.id  # type: ignore[attr-defined]
                copied = self._copied(s.value)  # type: ignore[arg-type]
                if copied is not None:
                    self._w(depth, f"for (int64_t _z = 0; _z < {alloc.size}; _z++) {name}[_z] = {copied}[_z];")
                elif isinstance(s.value, ast.Call) and ast.unparse(s.value.func).endswith("zeros"):
                    self._w(depth, f"for (int64_t _z = 0; _z < {alloc.size}; _z++) {name}[_z] = 0;")
                return
            row = self._row(s.value) if isinstance(t, ast.Name) else None
            if row is not None:
                self._w(depth, f"{t.id} = {row[0]};")  # type: ignore[attr-defined]
                return
            if isinstance(t, ast.Name) and t.id in self.slices:
                pointer, length, _ = slice_parts(self, s.value)  # type: ignore[misc]
                dtype = self.arrays[t.id].dtype  # both from the old binding (the base may be the name)
                # temporaries with the helpers' prefix (no generated source names one appell_*)
                text = f"{dtype} *appell_p = {pointer}; {I} appell_n = {length};"
                self._w(depth, f"{{ {text} {t.id} = appell_p; {t.id}_s0 = appell_n; }}")
                return
            call = self._helper_call(s.value)
            if call is not None and call[1].out_arrays:
                targets = t.elts if isinstance(t, ast.Tuple) else [t]
                args = call[2] + [x.id for x in targets]  # type: ignore[attr-defined]
                self._w(depth, f"{_PREFIX}{call[0]}({', '.join(args)});")
                return
            if call is not None and isinstance(t, ast.Name) and t.id in self.tuples:
                args = call[2] + [f"&{t.id}[{k}]" for k in range(len(call[1].out_scalars))]
                self._w(depth, f"{_PREFIX}{call[0]}({', '.join(args)});")
                return
            if call is not None and isinstance(t, ast.Tuple):
                args = call[2] + [f"&{x.id}" for x in t.elts]  # type: ignore[attr-defined]
                self._w(depth, f"{_PREFIX}{call[0]}({', '.join(args)});")
                return
            if isinstance(t, ast.Name):
                if t.id in self.fold:
                    return
                value = self.expr(s.value)
                if self.scalars[t.id] == D and self.kind(s.value) == I:
                    value = f"(double)({value})"
                self._w(depth, f"{t.id} = {value};")
            else:
                assert isinstance(t, ast.Subscript)
                name, kind, idx = self._array_of(t)
                if name not in self.arrays:
                    raise Untranslatable(f"a store into the constant {name}")
                self._w(depth, f"{name}[{self._index(name, kind, idx)}] = {self.expr(s.value)};")
        elif isinstance(s, ast.AugAssign):
            op = {ast.Add: "+=", ast.Sub: "-=", ast.Mult: "*="}.get(type(s.op))
            target = self.expr(s.target)
            value = self.expr(s.value)
            if op is None:
                if isinstance(s.op, ast.Div):
                    self._w(depth, f"{target} = (double)({target}) / (double)({value});")
                    return
                raise Untranslatable(f"augmented {type(s.op).__name__}")
            if (
                isinstance(s.target, ast.Subscript)
                and self._array_of(s.target)[1].dtype == I
                and self.kind(s.value) == D
            ):
                raise Untranslatable("a float added into an integer array")
            self._w(depth, f"{target} {op} {value};")
        elif isinstance(s, ast.For):
            args = [self.expr(x) for x in self._range(s.iter)]
            start, stop, step = ("0", args[0], 1) if len(args) == 1 else (args[0], args[1], 1)
            if len(args) == 3:
                step = self._int_constant(s.iter.args[2])  # type: ignore[attr-defined]
            end, it = f"_end{self.loop_ends}", f"_it{self.loop_ends}"
            self.loop_ends += 1
            v = s.target.id  # type: ignore[attr-defined]
            cmp = "<" if step > 0 else ">"
            # Python's range: the bound evaluated once, the variable the last value after the loop
            # (untouched when the loop does not run): a counter of its own, copied in each pass
            self._w(depth, f"{end} = {stop};")
            self._w(depth, f"for ({it} = {start}; {it} {cmp} {end}; {it} += {step}) {{")
            self._w(depth + 1, f"{v} = {it};")
            old = getattr(s, "appell_name", None)
            if old is not None and old in self.scalars:
                self._w(depth + 1, f"{old} = {it};")
            self._block(s.body, depth + 1)
            self._w(depth, "}")
        elif isinstance(s, ast.While):
            self._w(depth, f"while ({self.expr(s.test)}) {{")
            self._block(s.body, depth + 1)
            self._w(depth, "}")
        elif isinstance(s, (ast.Break, ast.Continue)):
            self._w(depth, "break;" if isinstance(s, ast.Break) else "continue;")
        elif isinstance(s, ast.If):
            self._w(depth, f"if ({self.expr(s.test)}) {{")
            self._block(s.body, depth + 1)
            if s.orelse:
                self._w(depth, "} else {")
                self._block(s.orelse, depth + 1)
            self._w(depth, "}")
        elif isinstance(s, ast.Return):
            if self.out_names:
                return  # the arrays are the caller's (out-params)
            if self.sig.out_scalars and isinstance(s.value, ast.Tuple):
                for k, x in enumerate(s.value.elts):
                    self._w(depth, f"*_r{k} = {self.expr(x)};")
                self._w(depth, "return;")
            elif s.value is None:
                self._w(depth, "return;")
            else:
                self._w(depth, f"return {self.expr(s.value)};")
        elif isinstance(s, ast.Expr):
            external = self._external_call(s.value)
            intrinsic = self._intrinsic(s.value) if external is None else None
            if external is not None:
                self._w(depth, f"{external[0]}({', '.join(external[1])});")
            elif intrinsic is not None:
                self._w(depth, intrinsic + ";")
            else:
                self._w(depth, self.expr(s.value) + ";")
        elif isinstance(s, ast.Pass):
            return
        else:  # pragma: no cover (refused by _infer)
            raise Untranslatable(f"statement {type(s).__name__}")


def translate_kernels(source: str, entries: dict[str, int], symbol_prefix: str) -> str:
    """C99 of the entry functions of a model module's numba source, each exported as ``<prefix>_<name>``.

    Parameters
    ----------
    source : str
        The numba source (decorators and imports are ignored; module constants are kept).
    entries : dict of str to int
        The functions to export and their number of array arguments (float64, 1-D).
    symbol_prefix : str
        The exported symbols' prefix (unique per model module: the symbols share one process).

    Raises
    ------
    Untranslatable
        Where the source leaves the dialect (the caller keeps the numba kernels).
    """
    try:
        unit = _Unit(source, _Function)
        exports = []
        for name, nargs in entries.items():
            sig = unit.signature(name, [ArrayKind(D, None)] * nargs)
            if sig.returns is not None or sig.out_arrays:
                raise Untranslatable(f"{name} returns something")
            params = ", ".join(f"double *a{i}" for i in range(nargs))
            call = ", ".join(f"a{i}" for i in range(nargs))
            exports.append(f"void {symbol_prefix}_{name}({params})\n{{\n    {_PREFIX}{name}({call});\n}}")
    except (SyntaxError, RecursionError, KeyError, AttributeError) as exc:
        raise Untranslatable(f"{type(exc).__name__}: {exc}") from None
    head = "/* written by appell.simulate.jit.ctranslate from the model module's numba kernels */\n"
    head += "#include <math.h>\n#include <stdint.h>\n\n"
    parts = ["\n".join(unit.used_constants.values()), _HELPERS, *unit.texts, *exports]
    return head + "\n\n".join(parts) + "\n"
