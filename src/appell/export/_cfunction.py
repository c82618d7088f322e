"""One kernel function in C: its locals' kinds by inference, then its statements (see :mod:`._translate`)."""

from __future__ import annotations

import ast
import re
from typing import TYPE_CHECKING, Any

from appell.export._ckinds import (
    _CONSTANTS,
    _MATH1,
    _MATH2,
    PREFIX,
    Arr,
    B,
    F,
    I,
    Tup,
    _cname,
    _join,
    _literal,
    _refuse,
)

if TYPE_CHECKING:  # pragma: no cover
    from appell.export._translate import _Module


#: The builtins and NumPy functions of scalars the translation knows (besides the math functions).
_BUILTINS = frozenset(
    "len int int64 uint64 int32 intp float float64 bool abs fabs absolute min max minimum maximum sign".split()
)


def _length(base: str, kind: Arr) -> str:
    """The C length of an array: its constant size, or the length passed beside the pointer."""
    return str(kind.size) if kind.size is not None else base + "_n"


def _items(e: ast.expr) -> list[ast.expr] | None:
    """The entries of a tuple, a list or ``np.array([...])`` of scalars, else None."""
    if isinstance(e, (ast.Tuple, ast.List)):
        return list(e.elts)
    if (
        isinstance(e, ast.Call)
        and isinstance(e.func, ast.Attribute)
        and isinstance(e.func.value, ast.Name)
        and e.func.value.id in ("np", "numpy")
        and e.func.attr == "array"
        and len(e.args) == 1
        and not e.keywords
        and isinstance(e.args[0], (ast.List, ast.Tuple))
    ):
        return list(e.args[0].elts)
    return None


class _Function:
    """One kernel function in C: parameter kinds from its call site, locals' kinds by inference."""

    def __init__(self, module: _Module, node: ast.FunctionDef, kinds: list[Any]) -> None:
        self.module = module
        self.node = node
        self.name = node.name
        args = node.args
        if args.vararg or args.kwarg or args.kwonlyargs or args.defaults or args.posonlyargs:
            raise _refuse(node, f"helper {node.name} has default, keyword or variadic arguments")
        self.params = [a.arg for a in args.args]
        if len(self.params) != len(kinds):
            raise _refuse(node, f"{node.name} takes {len(self.params)} arguments, called with {len(kinds)}")
        self.param_kinds: list[Any] = list(kinds)
        self.kinds: dict[str, Any] = dict(zip(self.params, kinds))
        self.returns: Any = None
        self.writes: set[str] = set()
        self.reads: set[str] = set()
        self.cname = PREFIX + node.name
        self.lines: list[str] = []
        self.emitted: set[str] = set()  # locals an emitted statement assigns (the others are not declared)

    # ------------------------------------------------------------------ inference
    def translate(self) -> None:
        body = [s for s in self.node.body if not (isinstance(s, ast.Expr) and isinstance(s.value, ast.Constant))]
        self.body = body
        for _ in range(4):  # kinds only widen (bool < int < double): a few passes reach the fixpoint
            before = (dict(self.kinds), self.returns)
            self._infer(body)
            if (self.kinds, self.returns) == before:
                break
        for n in ast.walk(self.node):
            if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load):
                self.reads.add(n.id)
        self.emit()

    def _bind(self, name: str, kind: Any, node: ast.AST) -> None:
        if kind == "void":
            raise _refuse(node, "the result of a helper that returns nothing is used")
        if name in self.params and isinstance(self.kinds[name], Arr):
            raise _refuse(node, f"the array argument {name} is reassigned")
        old = self.kinds.get(name)
        if old is None or old == kind:
            self.kinds[name] = kind
        elif isinstance(old, str) and isinstance(kind, str):
            self.kinds[name] = _join(old, kind)
        elif isinstance(old, Tup) and isinstance(kind, Tup) and len(old.kinds) == len(kind.kinds):
            self.kinds[name] = Tup(tuple(_join(a, b) for a, b in zip(old.kinds, kind.kinds)))
        elif isinstance(old, Arr) and isinstance(kind, Arr) and old.size == kind.size:
            self.kinds[name] = Arr(old.writable or kind.writable, old.size)
        else:
            raise _refuse(node, f"{name} holds values of different kinds (a scalar and an array or a tuple)")

    def _infer(self, body: list[ast.stmt]) -> None:
        for s in body:
            if isinstance(s, ast.Assign):
                if len(s.targets) != 1:
                    raise _refuse(s, "a chained assignment")
                target = s.targets[0]
                kind = self.kind(s.value)
                if isinstance(target, ast.Name):
                    self._bind(target.id, kind, s)
                elif isinstance(target, ast.Tuple):
                    if not isinstance(kind, Tup) or len(kind.kinds) != len(target.elts):
                        raise _refuse(s, "a tuple assignment from something that is not a helper's tuple")
                    for t, k in zip(target.elts, kind.kinds):
                        if not isinstance(t, ast.Name):
                            raise _refuse(s, "a tuple assignment to something that is not a name")
                        self._bind(t.id, k, s)
                elif not isinstance(target, ast.Subscript):
                    raise _refuse(s, "an assignment to an attribute")
            elif isinstance(s, ast.AugAssign):
                if isinstance(s.target, ast.Name):
                    before: Any = self.kinds.get(s.target.id)
                    if before is None:
                        raise _refuse(s, f"{s.target.id} is updated before it is assigned")
                    self._bind(s.target.id, self._binop(s.op, before, self.kind(s.value), s), s)
            elif isinstance(s, ast.For):
                self._range(s)
                self._bind(s.target.id, I, s)  # type: ignore[attr-defined]
                self._infer(s.body)
                if s.orelse:
                    raise _refuse(s, "for ... else")
            elif isinstance(s, (ast.While, ast.If)):
                self.kind(s.test)
                self._infer(s.body)
                self._infer(s.orelse)
                if isinstance(s, ast.While) and s.orelse:
                    raise _refuse(s, "while ... else")
            elif isinstance(s, ast.Return):
                if s.value is None:
                    kind = None
                else:
                    kind = self.kind(s.value)
                    if isinstance(kind, Arr) and kind.size is not None:
                        kind = Tup(tuple(F for _ in range(kind.size)))  # returned through pointers
                    elif isinstance(kind, Arr):
                        raise _refuse(s, "a helper returning an array argument")
                if self.returns is None or kind is None:
                    self.returns = self.returns if kind is None else kind
                elif isinstance(self.returns, str) and isinstance(kind, str):
                    self.returns = _join(self.returns, kind)
                elif (
                    isinstance(self.returns, Tup)
                    and isinstance(kind, Tup)
                    and len(kind.kinds) == len(self.returns.kinds)
                ):
                    self.returns = Tup(tuple(_join(a, b) for a, b in zip(self.returns.kinds, kind.kinds)))
                else:
                    raise _refuse(s, f"{self.name} returns values of different shapes")
            elif isinstance(s, ast.Expr):
                self.kind(s.value)
            elif isinstance(s, (ast.Break, ast.Continue, ast.Pass)):
                continue
            else:
                raise _refuse(s, f"the statement {type(s).__name__}")

    def _range(self, s: ast.For) -> list[ast.expr]:
        it = s.iter
        if not (
            isinstance(s.target, ast.Name)
            and isinstance(it, ast.Call)
            and isinstance(it.func, ast.Name)
            and it.func.id == "range"
            and 1 <= len(it.args) <= 3
        ):
            raise _refuse(s, "a for loop that is not over range(...)")
        for a in it.args:
            if self.kind(a) == F:
                raise _refuse(s, "range(...) of a float")
        if len(it.args) == 3:
            step = it.args[2]
            value: Any = self.module.values.get(step.id) if isinstance(step, ast.Name) else None
            negative = isinstance(step, ast.UnaryOp) and isinstance(step.op, ast.USub)
            if negative and isinstance(step.operand, ast.Constant):  # type: ignore[attr-defined]
                value = -step.operand.value  # type: ignore[attr-defined,operator]
            elif isinstance(step, ast.Constant):
                value = step.value
            if not isinstance(value, int) or value == 0:
                raise _refuse(s, "range(...) with a step that is not a nonzero integer constant")
        return list(it.args)

    def _binop(self, op: ast.operator, a: Any, b: Any, node: ast.AST) -> str:
        if not (isinstance(a, str) and isinstance(b, str)):
            raise _refuse(node, "arithmetic on an array or a tuple")
        if isinstance(op, ast.Div):
            return F
        if isinstance(op, (ast.BitAnd, ast.BitOr, ast.BitXor)):
            if a == F or b == F:
                raise _refuse(node, "a bitwise operation on a float")
            return B if a == B and b == B else I
        if isinstance(op, ast.Pow):
            return F if F in (a, b) or not isinstance(getattr(node, "right", None), ast.Constant) else I
        if isinstance(op, (ast.Add, ast.Sub, ast.Mult, ast.FloorDiv, ast.Mod)):
            return F if F in (a, b) else I
        raise _refuse(node, f"the operator {type(op).__name__}")

    def kind(self, e: ast.expr) -> Any:
        """The kind of an expression (and the helpers it calls translated)."""
        return self.expr(e)[1]

    # ------------------------------------------------------------------ expressions
    def expr(self, e: ast.expr) -> tuple[str, Any]:
        """``(C text, kind)`` of an expression."""
        if isinstance(e, ast.Constant):
            return _literal(e.value)
        if isinstance(e, ast.Name):
            return self._name(e)
        if isinstance(e, ast.Attribute):
            if isinstance(e.value, ast.Name) and e.value.id in ("np", "math", "numpy") and e.attr in _CONSTANTS:
                return _literal(_CONSTANTS[e.attr])
            raise _refuse(e, "an attribute")
        if isinstance(e, ast.UnaryOp):
            text, kind = self.expr(e.operand)
            if isinstance(e.op, ast.Not):
                return f"(!{text})", B
            if isinstance(e.op, ast.USub):
                return f"(-{text})", I if kind == B else kind
            if isinstance(e.op, ast.UAdd):
                return text, kind
            raise _refuse(e, "the operator ~")
        if isinstance(e, ast.BinOp):
            return self._binary(e)
        if isinstance(e, ast.BoolOp):
            parts = [self.expr(v) for v in e.values]
            if any(not isinstance(k, str) for _, k in parts):
                raise _refuse(e, "and/or of an array")
            op = " && " if isinstance(e.op, ast.And) else " || "
            return "(" + op.join(t for t, _ in parts) + ")", B
        if isinstance(e, ast.Compare):
            terms = [self.expr(e.left)] + [self.expr(c) for c in e.comparators]
            ops = {ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!="}
            pieces: list[str] = []
            for i, cmp_op in enumerate(e.ops):
                sym = ops.get(type(cmp_op))
                if sym is None or not isinstance(terms[i][1], str) or not isinstance(terms[i + 1][1], str):
                    raise _refuse(e, f"the comparison {type(cmp_op).__name__}")
                pieces.append(f"({terms[i][0]} {sym} {terms[i + 1][0]})")
            return ("(" + " && ".join(pieces) + ")" if len(pieces) > 1 else pieces[0]), B
        if isinstance(e, ast.IfExp):
            c, _ = self.expr(e.test)
            a, ka = self.expr(e.body)
            b, kb = self.expr(e.orelse)
            if not (isinstance(ka, str) and isinstance(kb, str)):
                raise _refuse(e, "a conditional expression of arrays")
            return f"({c} ? {a} : {b})", _join(ka, kb)
        if isinstance(e, ast.Subscript):
            return self._subscript(e)
        if isinstance(e, ast.Call):
            return self._call(e)
        items = _items(e)
        if items is not None:
            parts = [self.expr(v) for v in items]
            if any(not isinstance(k, str) for _, k in parts):
                raise _refuse(e, "a tuple of arrays")
            if not isinstance(e, ast.Tuple):  # np.array([...]) or a list: float64 entries, as NumPy makes them
                return "", Tup(tuple(F for _ in parts))
            return "", Tup(tuple(k for _, k in parts))
        raise _refuse(e, f"the expression {type(e).__name__}")

    def _name(self, e: ast.Name) -> tuple[str, Any]:
        n = e.id
        if n in self.kinds:
            kind = self.kinds[n]
            return _cname(n), kind
        if n in self.module.values and n not in self.module.functions:
            cname, kind = self.module.constant(n, e)
            return cname, kind
        if n in _CONSTANTS:
            return _literal(_CONSTANTS[n])
        if n in ("True", "False"):
            return _literal(n == "True")
        raise _refuse(e, f"the name {n} is used before it is assigned")

    def _binary(self, e: ast.BinOp) -> tuple[str, str]:
        a, ka = self.expr(e.left)
        b, kb = self.expr(e.right)
        kind = self._binop(e.op, ka, kb, e)
        op = e.op
        if isinstance(op, ast.Div):
            a = a if ka == F else f"(double)({a})"
            b = b if kb == F else f"(double)({b})"
            return f"({a} / {b})", F
        if isinstance(op, ast.Pow):
            if isinstance(e.right, ast.Constant) and isinstance(e.right.value, int) and 1 <= e.right.value <= 4:
                return "(" + " * ".join([a] * e.right.value) + ")", kind if ka != B else I
            if kind == I:
                raise _refuse(e, "an integer power with an exponent that is not 1..4")
            return f"pow({a}, {b})", F
        if isinstance(op, ast.FloorDiv):
            if kind == F:
                return f"floor({a} / {b})", F
            return f"{PREFIX}floordiv({a}, {b})", I
        if isinstance(op, ast.Mod):
            if kind == F:
                return f"({a} - {b} * floor({a} / {b}))", F
            return f"({a} - {b} * {PREFIX}floordiv({a}, {b}))", I
        sym = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^"}[type(op)]
        return f"({a} {sym} {b})", kind

    def _index(self, e: ast.expr, length: str) -> str:
        if (
            isinstance(e, ast.UnaryOp)
            and isinstance(e.op, ast.USub)
            and isinstance(e.operand, ast.Constant)
            and isinstance(e.operand.value, int)
        ):
            return f"{length} - {int(e.operand.value)}"  # a negative constant index counts from the end, as in Python
        text, kind = self.expr(e)
        if kind == F or not isinstance(kind, str):
            raise _refuse(e, "an index that is not an integer")
        return text

    def _subscript(self, e: ast.Subscript) -> tuple[str, Any]:
        v = e.value
        if isinstance(v, ast.Attribute) and v.attr == "shape" and isinstance(v.value, ast.Name):
            kind = self.kinds.get(v.value.id)
            if isinstance(kind, Arr) and isinstance(e.slice, ast.Constant) and e.slice.value == 0:
                return (str(kind.size) if kind.size is not None else _cname(v.value.id) + "_n"), I
            raise _refuse(e, "a shape that is not an array's length")
        base, kind = self.expr(e.value)
        if isinstance(kind, Arr):
            if isinstance(e.slice, ast.Slice):
                raise _refuse(e, "a slice outside a call argument")
            return f"{base}[{self._index(e.slice, _length(base, kind))}]", F
        if isinstance(kind, Tup):
            idx = e.slice
            if isinstance(idx, ast.Constant) and isinstance(idx.value, int):
                return f"{base}[{idx.value}]", kind.kinds[idx.value]
            return f"{base}[{self._index(idx, str(len(kind.kinds)))}]", F
        if isinstance(kind, tuple) and kind[0] == "tuple":
            return f"{base}[{self._index(e.slice, str(kind[2]))}]", kind[1]
        raise _refuse(e, "an index into a scalar")

    def _array_arg(self, e: ast.expr) -> tuple[str, str, str] | None:
        """``(pointer, length, root array)`` of an array argument (a name or a slice of one), else None."""
        if isinstance(e, ast.Name) and isinstance(self.kinds.get(e.id), Arr):
            return _cname(e.id), _length(_cname(e.id), self.kinds[e.id]), e.id
        if isinstance(e, ast.Subscript) and isinstance(e.slice, ast.Slice):
            inner = self._array_arg(e.value)
            if inner is None:
                raise _refuse(e, "a slice of something that is not an array")
            ptr, n, root = inner
            s = e.slice
            if s.step is not None:
                raise _refuse(e, "a slice with a step")
            lo = self._index(s.lower, n) if s.lower is not None else "0"
            hi = self._index(s.upper, n) if s.upper is not None else n
            return (f"({ptr} + {lo})" if lo != "0" else ptr), (f"({hi}) - ({lo})" if lo != "0" else hi), root
        return None

    def _call(self, e: ast.Call) -> tuple[str, Any]:
        entries = _items(e)
        if entries is not None:
            return self.expr(ast.List(elts=entries, ctx=ast.Load()))
        size = self._new_array_size(e)
        if size is not None:
            return "", Arr(False, size)
        if e.keywords:
            raise _refuse(e, "a call with keyword arguments")
        f = e.func
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in ("np", "math", "numpy"):
            name = f.attr
        elif isinstance(f, ast.Name):
            name = f.id
        else:
            raise _refuse(e, "a call of a method")
        if name in self.module.functions:
            return self._helper(name, e)
        if name not in _BUILTINS and name not in _MATH1 and name not in _MATH2:
            raise _refuse(e, f"the function {name}: neither a kernel helper nor a math function")
        args = [self.expr(a) for a in e.args]
        if any(not isinstance(k, str) for _, k in args):
            if name == "len" and len(e.args) == 1:
                found = self._array_arg(e.args[0])
                if found:
                    return found[1], I
            raise _refuse(e, f"{name}(...) of an array")
        texts = [t for t, _ in args]
        kinds = [k for _, k in args]
        if name in ("int", "int64", "uint64", "int32", "intp") and len(args) == 1:
            return (f"(int64_t)({texts[0]})" if kinds[0] == F else texts[0]), I
        if name in ("float", "float64") and len(args) == 1:
            return (f"(double)({texts[0]})" if kinds[0] != F else texts[0]), F
        if name == "bool" and len(args) == 1:
            return f"({texts[0]} != 0)", B
        if name in ("abs", "fabs", "absolute") and len(args) == 1:
            if kinds[0] == F or name != "abs":
                return f"fabs({texts[0]})", F
            return f"{PREFIX}iabs({texts[0]})", I
        if name in ("min", "max", "minimum", "maximum") and len(args) == 2:
            kind = _join(kinds[0], kinds[1])
            which = "min" if name.startswith("min") else "max"
            suffix = "d" if kind == F else "i"
            cast = [t if (kind != F or k == F) else f"(double)({t})" for t, k in zip(texts, kinds)]
            return f"{PREFIX}{which}{suffix}({cast[0]}, {cast[1]})", kind
        if name == "sign" and len(args) == 1:
            return f"{PREFIX}sign({texts[0]})", F
        if name in _MATH1 and len(args) == 1:
            return f"{_MATH1[name]}({texts[0]})", F
        if name in _MATH2 and len(args) == 2:
            return f"{_MATH2[name]}({texts[0]}, {texts[1]})", F
        raise _refuse(e, f"the function {name} with {len(args)} argument(s)")

    def _new_array_size(self, e: ast.Call) -> int | None:
        """The size of ``np.zeros(n)`` / ``np.empty(n)`` / ``np.ones(n)`` with ``n`` a constant, else None."""
        f = e.func
        if not (
            isinstance(f, ast.Attribute)
            and isinstance(f.value, ast.Name)
            and f.value.id in ("np", "numpy")
            and f.attr in ("zeros", "empty", "ones")
            and len(e.args) == 1
        ):
            return None
        if any(k.arg != "dtype" for k in e.keywords):
            raise _refuse(e, f"np.{f.attr}(...) with options other than dtype")
        try:
            size = eval(  # the constants of the kernel module only
                compile(ast.Expression(e.args[0]), "<kernel>", "eval"), {"__builtins__": {}}, dict(self.module.values)
            )
        except Exception:
            raise _refuse(e, f"np.{f.attr}(...) of a size that is not a constant (a C array's is fixed)") from None
        if not isinstance(size, int) or isinstance(size, bool) or not 0 < size <= 100_000:
            raise _refuse(e, f"np.{f.attr}({size!r}): a local array needs a constant size from 1 to 100000")
        return size

    def _helper(self, name: str, e: ast.Call) -> tuple[str, Any]:
        kinds: list[Any] = []
        texts: list[str] = []
        roots: list[str | None] = []
        for a in e.args:
            found = self._array_arg(a)
            if found is not None:
                kinds.append(Arr())
                texts.append(f"{found[0]}, {found[1]}")
                roots.append(found[2])
            else:
                text, kind = self.expr(a)
                if not isinstance(kind, str):
                    raise _refuse(a, "a tuple argument")
                kinds.append(kind)
                texts.append(text)
                roots.append(None)
        fn = self.module.function(name, kinds, e)
        for p, root in zip(fn.params, roots):
            if root is not None and p in fn.writes:
                self.writes.add(root)
        args = []
        for (text, kind), pk in zip(zip(texts, kinds), fn.param_kinds):
            args.append(f"(double)({text})" if pk == F and kind != F else text)
        return f"{fn.cname}({', '.join(args)})", fn.returns if fn.returns is not None else "void"

    # ------------------------------------------------------------------ statements
    def emit(self) -> None:
        self.writes |= {
            n.value.id
            for n in ast.walk(self.node)
            if isinstance(n, ast.Subscript)
            and isinstance(n.ctx, ast.Store)
            and isinstance(n.value, ast.Name)
            and isinstance(self.kinds.get(n.value.id), Arr)
        }
        body_lines: list[str] = []
        self.out = body_lines
        self._block(self.body, 1)
        rt = self.returns
        head_params = []
        for p, k in zip(self.params, self.param_kinds):
            if isinstance(k, Arr):
                const = "" if p in self.writes else "const "
                head_params += [f"{const}double *{_cname(p)}", f"int64_t {_cname(p)}_n"]
            else:
                head_params.append(f"{k} {_cname(p)}")
        if isinstance(rt, Tup):
            head_params += [f"{k} *{PREFIX}r{i}" for i, k in enumerate(rt.kinds)]
            ret = "void"
        else:
            ret = rt if rt is not None else "void"
        self.param_kinds = [
            Arr(p in self.writes) if isinstance(k, Arr) else k for p, k in zip(self.params, self.param_kinds)
        ]
        lines = [f"static {ret} {self.cname}({', '.join(head_params) or 'void'})", "{"]
        for n, k in self.kinds.items():
            if n in self.params or (n not in self.reads and n not in self.emitted):
                continue
            if isinstance(k, Tup):
                kind = F if F in k.kinds else I
                lines.append(f"    {kind} {_cname(n)}[{len(k.kinds)}] = {{0}};")
            elif isinstance(k, str):
                lines.append(f"    {k} {_cname(n)} = 0;")
            elif isinstance(k, Arr) and k.size is not None:
                lines.append(f"    double {_cname(n)}[{k.size}] = {{0}};")
            else:
                raise _refuse(self.node, f"the local array {n}")
        text = "\n".join(body_lines)
        used = set(re.findall(r"[A-Za-z_][A-Za-z_0-9]*", re.sub(r"(?m)^\s*[A-Za-z_][A-Za-z_0-9]* = ", "", text)))
        for p in self.params:
            if _cname(p) not in used:
                lines.append(f"    (void){_cname(p)};")
            if isinstance(self.kinds[p], Arr) and f"{_cname(p)}_n" not in used:
                lines.append(f"    (void){_cname(p)}_n;")
        for n in self.kinds:
            if n not in self.params and n in self.emitted and _cname(n) not in used:
                lines.append(f"    (void){_cname(n)};")
        self.text = "\n".join([*lines, *body_lines, "}"])

    def _w(self, depth: int, text: str) -> None:
        self.out.append("    " * depth + text)

    def _block(self, body: list[ast.stmt], depth: int) -> None:
        for s in body:
            self._stmt(s, depth)

    def _call_with_outs(self, call: tuple[str, Any], outs: list[str]) -> str:
        text = call[0][:-1]  # the call without its closing parenthesis
        return text + (", " if not text.endswith("(") else "") + ", ".join(outs) + ")"

    def _stmt(self, s: ast.stmt, depth: int) -> None:
        if isinstance(s, ast.Expr):
            if isinstance(s.value, ast.Constant):
                return
            text, kind = self.expr(s.value)
            if isinstance(kind, Tup):
                raise _refuse(s, "a tuple-valued call whose result is dropped")
            self._w(depth, text + ";")
        elif isinstance(s, ast.Assign):
            self._assign(s.targets[0], s.value, depth, s)
        elif isinstance(s, ast.AugAssign):
            sym = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}.get(type(s.op))
            target, tk = self.expr(s.target)
            if isinstance(s.target, ast.Name):
                target = _cname(s.target.id)
            value = self._scalar(s.value, tk if isinstance(tk, str) else F)
            if sym is None:
                binop = ast.BinOp(left=s.target, op=s.op, right=s.value)
                ast.copy_location(binop, s)
                text, _ = self._binary(binop)
                self._w(depth, f"{target} = {text};")
            else:
                self._w(depth, f"{target} {sym}= {value};")
        elif isinstance(s, ast.For):
            args = [self._scalar(a, I) for a in self._range(s)]
            if len(args) == 1:
                lo, hi, step = "0", args[0], "1"
            else:
                lo, hi, step = args[0], args[1], (args[2] if len(args) == 3 else "1")
            name = s.target.id  # type: ignore[attr-defined]
            v = _cname(name)
            self.emitted.add(name)
            negative = step.startswith("-") or step.startswith("(-")
            cmp = ">" if negative else "<"
            if self._plain_loop(s, name):
                self._w(depth, f"for ({v} = {lo}; {v} {cmp} {hi}; {v} += {step}) {{")
                self._block(s.body, depth + 1)
                self._w(depth, "}")
                return
            # Python's semantics exactly: the bounds evaluated once, a hidden counter, the name set
            # from it at each pass (so it keeps the last value after the loop, and a body that
            # assigns it does not change the iteration)
            k, end = f"{PREFIX}i{depth}", f"{PREFIX}end{depth}"
            self._w(depth, "{")
            self._w(depth + 1, f"const int64_t {end} = {hi};")
            self._w(depth + 1, f"for (int64_t {k} = {lo}; {k} {cmp} {end}; {k} += {step}) {{")
            self._w(depth + 2, f"{v} = {k};")
            self._block(s.body, depth + 2)
            self._w(depth + 1, "}")
            self._w(depth, "}")
        elif isinstance(s, ast.While):
            self._w(depth, f"while ({self.expr(s.test)[0]}) {{")
            self._block(s.body, depth + 1)
            self._w(depth, "}")
        elif isinstance(s, ast.If):
            self._w(depth, f"if ({self.expr(s.test)[0]}) {{")
            self._block(s.body, depth + 1)
            while len(s.orelse) == 1 and isinstance(s.orelse[0], ast.If):
                s = s.orelse[0]
                self._w(depth, f"}} else if ({self.expr(s.test)[0]}) {{")
                self._block(s.body, depth + 1)
            if s.orelse:
                self._w(depth, "} else {")
                self._block(s.orelse, depth + 1)
            self._w(depth, "}")
        elif isinstance(s, ast.Return):
            self._return(s, depth)
        elif isinstance(s, ast.Break):
            self._w(depth, "break;")
        elif isinstance(s, ast.Continue):
            self._w(depth, "continue;")
        elif isinstance(s, ast.Pass):
            return
        else:  # pragma: no cover - refused by the inference pass
            raise _refuse(s, f"the statement {type(s).__name__}")

    def _plain_loop(self, s: ast.For, name: str) -> bool:
        """Whether ``for (i = lo; i < hi; ...)`` is Python's loop.

        It is when nothing in the body assigns the name or what the bounds read, and nothing
        outside the loop reads the name.
        """
        stored = {n.id for b in s.body for n in ast.walk(b) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
        bounds = {n.id for a in s.iter.args for n in ast.walk(a) if isinstance(n, ast.Name)}  # type: ignore[attr-defined]
        inside = {id(n) for b in s.body for n in ast.walk(b)}
        read_outside = any(
            isinstance(n, ast.Name) and n.id == name and isinstance(n.ctx, ast.Load) and id(n) not in inside
            for n in ast.walk(self.node)
        )
        return name not in stored and not (bounds & stored) and not read_outside

    def _is_helper(self, call: ast.Call) -> bool:
        return isinstance(call.func, ast.Name) and call.func.id in self.module.functions

    def _scalar(self, e: ast.expr, want: str) -> str:
        text, kind = self.expr(e)
        if not isinstance(kind, str) or kind == "void":
            raise _refuse(e, "an array or a tuple where a number is needed")
        if want == F and kind != F:
            return f"(double)({text})"
        if want != F and kind == F:
            raise _refuse(e, "a float where an integer is needed")
        return text

    def _assign(self, target: ast.expr, value: ast.expr, depth: int, s: ast.stmt) -> None:
        if isinstance(target, ast.Tuple):
            names = [_cname(t.id) for t in target.elts]  # type: ignore[attr-defined]
            self.emitted.update(t.id for t in target.elts)  # type: ignore[attr-defined]
            if isinstance(value, ast.Call) and self._is_helper(value):
                call = self.expr(value)
                self._w(depth, self._call_with_outs(call, [f"&{n}" for n in names]) + ";")
                return
            raise _refuse(s, "a tuple assignment from something that is not a helper's tuple")
        if isinstance(target, ast.Name):
            kind = self.kinds[target.id]
            name = _cname(target.id)
            if isinstance(kind, Arr):
                if not (isinstance(value, ast.Call) and self._new_array_size(value) is not None):
                    raise _refuse(s, f"{target.id} names another array (only np.zeros/empty/ones of a constant size)")
                self.emitted.add(target.id)
                fill = "1.0" if value.func.attr == "ones" else "0.0"  # type: ignore[attr-defined]
                self._w(depth, f"for (int64_t {PREFIX}i = 0; {PREFIX}i < {kind.size}; ++{PREFIX}i) {{")
                self._w(depth + 1, f"{name}[{PREFIX}i] = {fill};")
                self._w(depth, "}")
                return
            if isinstance(kind, Tup):
                self.emitted.add(target.id)
                if isinstance(value, ast.Call) and self._is_helper(value):
                    call = self.expr(value)
                    outs = [f"&{name}[{i}]" for i in range(len(kind.kinds))]
                    fn = self.module.done[value.func.id]  # type: ignore[attr-defined]
                    if any(k != (F if F in kind.kinds else I) for k in fn.returns.kinds):
                        raise _refuse(s, "a tuple of mixed kinds held in one name")
                    self._w(depth, self._call_with_outs(call, outs) + ";")
                    return
                if _items(value) is not None:
                    for i, v in enumerate(_items(value) or []):
                        self._w(depth, f"{name}[{i}] = {self._scalar(v, F if F in kind.kinds else I)};")
                    return
                raise _refuse(s, "a tuple assignment")
            if (
                target.id not in self.reads
                and isinstance(kind, str)
                and not any(isinstance(n, ast.Call) for n in ast.walk(value))
            ):
                return  # a value nobody reads (the kernels read every state by name): not emitted
            self.emitted.add(target.id)
            self._w(depth, f"{name} = {self._scalar(value, kind)};")
            return
        if isinstance(target, ast.Subscript):
            base, kind = self.expr(target.value)
            if not isinstance(kind, Arr):
                raise _refuse(s, "an item assignment to something that is not an array")
            self._w(depth, f"{base}[{self._index(target.slice, _length(base, kind))}] = {self._scalar(value, F)};")
            return
        raise _refuse(s, "an assignment to this target")

    def _return(self, s: ast.Return, depth: int) -> None:
        rt = self.returns
        if s.value is None:
            self._w(depth, "return;")
        elif isinstance(rt, Tup):
            if _items(s.value) is not None:
                for i, (v, k) in enumerate(zip(_items(s.value) or [], rt.kinds)):
                    self._w(depth, f"*{PREFIX}r{i} = {self._scalar(v, k)};")
            elif isinstance(s.value, ast.Name) and isinstance(self.kinds.get(s.value.id), Arr):
                for i in range(len(rt.kinds)):
                    self._w(depth, f"*{PREFIX}r{i} = {_cname(s.value.id)}[{i}];")
            elif isinstance(s.value, ast.Call) and self._is_helper(s.value):
                call = self.expr(s.value)
                self._w(depth, self._call_with_outs(call, [f"{PREFIX}r{i}" for i in range(len(rt.kinds))]) + ";")
            else:
                raise _refuse(s, "a tuple return that is not a tuple")
            self._w(depth, "return;")
        else:
            self._w(depth, f"return {self._scalar(s.value, rt)};")
