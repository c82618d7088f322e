"""Lane (structure-of-arrays) kernels: one generated expression for a block of runs at once.

A batch of runs of one model integrates the same equations with different states,
parameters and gains, the textbook case for SIMD across runs. The **lane module** of a
model, solver and controller holds

* ``rhs_lanes(X, U, P, OUT)`` — the model's rhs (eqs. 51 and 19 with the sparse LDL^T solve
  of ``M sigma' = F``) for :data:`LANES` runs, arrays shaped ``(n, LANES)`` (one column per
  run, so each row is contiguous);
* ``control_lanes(t, X, P, G, U)`` and ``power_lanes(X, P, C)`` — the controller kernel
  (the PD law of eq. 67, state feedback, open loop) and the input-power rates;
* ``solve_lanes`` — the solver's lane kernel (:attr:`Solver.lane_kernel_source`, the fixed
  RK4 step with the fall event for :class:`~appell.simulate.solvers.rk4.RK4`) over blocks
  of :data:`LANES` runs, threads across blocks (numba ``prange``).

The lane functions are *derived* from the scalar kernels, not written twice:
:func:`lane_function` rewrites a straight-line scalar kernel (``x[i]`` reads, ``_cN = ...``
temporaries, ``out[i] = ...`` writes — what the LDL^T emitter and :func:`sympy_kernel` write)
into loops over the lanes of a flat *block buffer* ``S`` whose rows (state, inputs,
parameters, gains, slopes, workspace) sit at compile-time offsets, so LLVM proves that
they do not overlap and vectorizes without run-time alias checks. LLVM cannot vectorize a
call into libm, so the lane modules take ``sin``, ``cos`` and ``tan`` from
:mod:`appell.simulate.jit.vmath` (fdlibm's algorithms in branch-free arithmetic, <= 1-2
ulp); other libm calls (``sqrt``, ``exp``, ...) are hoisted into scalar loops of their own,
the statements scheduled into alternating segments with the values that cross them in
workspace rows. Each lane computes the scalar kernel's operations in the same order (no
fast-math, no contraction), so a lane function equals the scalar kernel compiled with the
same trigonometry bit for bit, and the libm-based per-run kernels to an ulp of the
trigonometry (a lane batch agrees with ``simulate_batch(lanes=False)`` to ~3e-15 relative
after 20 s, with the same statuses and step counts). The per-run kernels keep libm: its
scalar sin/cos are faster than the polynomials when nothing is vectorized. Runs that
fall, diverge or pad the last block are masked: their state is frozen, their lanes compute
on and are ignored.

A kernel that is not straight-line code — the rhs of a model whose kernel calls helpers with
scratch arrays (the tyre models), a controller that branches and loops (the path follower)
— runs on the lanes through its scalar kernel, called lane by lane on the block's rows
(``_PER_LANE_*``): the solver's stage arithmetic stays vectorized, the kernel does not, and
the results are the per-run kernel's bit for bit.

Why numba rather than generated C with ``#pragma omp simd``: numba is already the
compiled backend of every solver (the lane module imports the scalar run module's
``rhs``, ``control`` and fall test, so a lane run ends with the same final-state code),
it caches machine code per process-independent file, needs no compiler at install or run
time and vectorizes for the host CPU it runs on (AVX2 / AVX-512) — a C path would add a
toolchain dependency for the same instructions.
"""

from __future__ import annotations

import ast
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.simulate.solvers.base import Solver

__all__ = [
    "LANES",
    "LaneFormatError",
    "control_lane_form",
    "lane_function",
    "lane_module",
    "lane_reason",
    "register_lane_control",
]

#: Runs per block (columns of the lane arrays): two AVX-512 or four AVX2 registers of doubles.
LANES = 8

#: Calls hoisted out of the vectorized loops (libm functions without a vector variant).
_CALLS = frozenset({"sqrt", "exp", "log", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh"})
#: Calls kept inline: LLVM intrinsics, and the arithmetic sin / cos / tan of
#: :mod:`appell.simulate.jit.vmath` that the lane modules import.
_INLINE_CALLS = frozenset({"abs", "min", "max", "sin", "cos", "tan"})

#: Hand-written lane forms of scalar controller kernels that are not straight-line code
#: (loops over the inputs), keyed by the scalar source (:func:`register_lane_control`): the
#: source, or a builder ``() -> (source, workspace rows)`` called when a lane module needs it.
_LANE_CONTROLS: dict[str, str | Callable[[], tuple[str, int]]] = {}


class LaneFormatError(ValueError):
    """A scalar kernel is not straight-line code that :func:`lane_function` can rewrite."""


@dataclass
class _Stmt:
    target: str  # a local name, or "" for an array write
    write: tuple[str, int] | None  # (array argument, index) of an array write
    value: ast.expr
    deps: set[str]  # local names read
    call: bool
    segment: int = 0


def _reads(node: ast.AST, arrays: set[str], locals_: set[str], scalars: set[str]) -> set[str]:
    """Local names read by ``node``; rejects what is not a plain expression of the arguments."""
    deps: set[str] = set()
    for sub in ast.walk(node):
        if isinstance(sub, ast.Subscript):
            if not (isinstance(sub.value, ast.Name) and sub.value.id in arrays | {"tv"}):
                raise LaneFormatError(f"unsupported subscript {ast.unparse(sub)!r}")
            if not (isinstance(sub.slice, ast.Constant) and isinstance(sub.slice.value, int)):
                raise LaneFormatError(f"non-constant index in {ast.unparse(sub)!r}")
        elif isinstance(sub, ast.Call):
            if not (isinstance(sub.func, ast.Name) and sub.func.id in _CALLS | _INLINE_CALLS) or sub.keywords:
                raise LaneFormatError(f"unsupported call {ast.unparse(sub)!r}")
        elif isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Load):
            if sub.id in locals_:
                deps.add(sub.id)
            elif sub.id not in arrays | scalars | _CALLS | _INLINE_CALLS | {"tv", "pi"}:
                raise LaneFormatError(f"unknown name {sub.id!r}")
        elif isinstance(sub, (ast.Attribute, ast.Lambda, ast.IfExp, ast.Compare, ast.BoolOp, ast.Starred)):
            raise LaneFormatError(f"unsupported expression {ast.unparse(sub)!r}")
    return deps


class _Hoist(ast.NodeTransformer):
    """Replace each libm call by a fresh temporary (innermost first)."""

    def __init__(self, counter: list[int]) -> None:
        self.counter = counter
        self.hoisted: list[tuple[str, ast.expr]] = []

    def visit_Call(self, node: ast.Call) -> ast.AST:
        self.generic_visit(node)
        if isinstance(node.func, ast.Name) and node.func.id in _CALLS:
            name = f"_lt{self.counter[0]}"
            self.counter[0] += 1
            self.hoisted.append((name, node))
            return ast.Name(id=name, ctx=ast.Load())
        return node


def _slot(base: str, row: int) -> str:
    """The block-buffer element of lane ``l`` of row ``row`` of the rows at ``base``."""
    return f"S[{base} + {row * LANES} + l]"


class _Lanes(ast.NodeTransformer):
    """``a[i]`` of an array argument -> ``S[O_A + i * LANES + l]`` (lane ``l`` of its row)."""

    def __init__(self, rows: dict[str, str]) -> None:
        self.rows = rows

    def visit_Subscript(self, node: ast.Subscript) -> ast.AST:
        if isinstance(node.value, ast.Name) and node.value.id in self.rows:
            assert isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, int)
            tree = ast.parse(_slot(self.rows[node.value.id], node.slice.value), mode="eval")
            new = tree.body
            new.ctx = node.ctx  # type: ignore[attr-defined]
            return new
        return self.generic_visit(node)


def lane_function(source: str, new_name: str, rows: dict[str, str]) -> tuple[str, int]:
    """Lane form of a straight-line scalar kernel; returns ``(source, n_work)``.

    The lane function works on a *block buffer* ``S``: a flat float array of rows of
    :data:`LANES` values (one per run), each argument array at a constant row offset. The
    offsets are compile-time constants, so LLVM proves that the rows do not overlap and
    vectorizes the loops over the lanes without run-time alias checks (with separate
    arrays it gives up: "too many memory checks needed").

    Parameters
    ----------
    source : str
        Numba source of one function ``f(<scalars>, a1, ..., out)`` (decorator lines allowed)
        whose body assigns locals from constant-index reads ``a[i]`` of its array arguments
        and writes ``out[i] = ...``; a leading ``tv = (t,)`` (timed laws) is kept.
    new_name : str
        Name of the lane function ``new_name(<scalars>, S)``.
    rows : dict
        Array argument -> name of the constant offset of its rows in ``S``; the workspace
        of values crossing segments is at ``O_W``.

    Raises
    ------
    LaneFormatError
        Anything else (loops, calls to other kernels, variable indices).
    """
    lines = [ln for ln in source.strip("\n").split("\n") if not ln.startswith("@")]
    try:
        tree = ast.parse("\n".join(lines))
    except SyntaxError as exc:
        raise LaneFormatError(f"not parseable: {exc}") from None
    if len(tree.body) != 1 or not isinstance(tree.body[0], ast.FunctionDef):
        raise LaneFormatError("expected exactly one function")
    fn = tree.body[0]
    args = [a.arg for a in fn.args.args]
    body = list(fn.body)
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]  # docstring
    arrays: set[str] = {a for a in args if a in rows}  # an unused array argument (no inputs) too
    for node in ast.walk(fn):
        if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Name) and node.value.id in args:
            arrays.add(node.value.id)
    scalars = set(args) - arrays
    prelude: list[str] = []
    stmts: list[_Stmt] = []
    aliases: dict[str, ast.expr] = {}  # name = a[i]: re-read in every loop that uses it
    locals_: set[str] = set()
    counter = [0]
    for node in body:
        if isinstance(node, ast.Pass):
            continue
        if not (isinstance(node, ast.Assign) and len(node.targets) == 1):
            raise LaneFormatError(f"unsupported statement {ast.unparse(node)!r}")
        target = node.targets[0]
        if isinstance(target, ast.Name) and target.id == "tv":
            prelude.append(ast.unparse(node))  # the time of a timed law: the same for every lane
            continue
        if (
            isinstance(target, ast.Name)
            and isinstance(node.value, ast.Subscript)
            and isinstance(node.value.value, ast.Name)
            and node.value.value.id in arrays
            and target.id not in locals_
        ):
            _reads(node.value, arrays, locals_, scalars)
            aliases[target.id] = node.value
            locals_.add(target.id)
            continue
        hoist = _Hoist(counter)
        value = hoist.visit(node.value)
        for name, call in hoist.hoisted:
            stmts.append(_Stmt(name, None, call, _reads(call, arrays, locals_, scalars), True))
            locals_.add(name)
        deps = _reads(value, arrays, locals_, scalars)
        if isinstance(target, ast.Name):
            if target.id in locals_ or target.id in args:
                raise LaneFormatError(f"{target.id!r} is assigned twice")
            stmts.append(_Stmt(target.id, None, value, deps, False))
            locals_.add(target.id)
        elif (
            isinstance(target, ast.Subscript)
            and isinstance(target.value, ast.Name)
            and target.value.id in arrays
            and isinstance(target.slice, ast.Constant)
            and isinstance(target.slice.value, int)
        ):
            stmts.append(_Stmt("", (target.value.id, int(target.slice.value)), value, deps, False))
        else:
            raise LaneFormatError(f"unsupported target {ast.unparse(target)!r}")
    # segments: even = scalar loop of libm calls, odd = vectorizable arithmetic
    seg: dict[str, int] = dict.fromkeys(aliases, 0)
    for s in stmts:
        low = max((seg[d] for d in s.deps), default=0)
        s.segment = low + (low % 2) if s.call else low + (1 - low % 2)
        if s.target:
            seg[s.target] = s.segment
    crossing = sorted(
        {d for s in stmts for d in s.deps if d not in aliases and seg[d] != s.segment},
        key=lambda name: [t.target for t in stmts].index(name),
    )
    work = {name: i for i, name in enumerate(crossing)}
    missing = arrays - set(rows)
    if missing:
        raise LaneFormatError(f"no block rows for the arguments {sorted(missing)}")
    lanes = _Lanes(rows)
    new_args = [a for a in args if a not in arrays] + ["S"]
    out = ["@njit(**_JIT)", f"def {new_name}({', '.join(new_args)}):"]
    out += [f"    {p}" for p in prelude]
    for k in sorted({s.segment for s in stmts}):
        group = [s for s in stmts if s.segment == k]
        used = {d for s in group for d in s.deps}
        out.append("    for l in range(LANES):")
        for name, read in aliases.items():
            if name in used:
                out.append(f"        {name} = {ast.unparse(lanes.visit(read))}")
        for name in crossing:
            if name in used and seg[name] != k:
                out.append(f"        {name} = {_slot('O_W', work[name])}")
        for s in group:
            expr = ast.unparse(lanes.visit(s.value))
            if s.write is not None:
                arr, idx = s.write
                out.append(f"        {_slot(rows[arr], idx)} = {expr}")
            else:
                out.append(f"        {s.target} = {expr}")
                if s.target in work:
                    out.append(f"        {_slot('O_W', work[s.target])} = {s.target}")
    if not stmts:
        out.append("    pass")
    return "\n".join(out) + "\n", max(len(work), 1)


def register_lane_control(scalar_source: str, lane_source: str | Callable[[], tuple[str, int]]) -> None:
    """Give a controller kernel that is not straight-line code a hand-written lane form.

    ``lane_source`` defines ``control_lanes(t, S)`` computing, for every lane
    ``l < LANES``, exactly what ``scalar_source``'s ``control(t, x, p, g, u)`` computes,
    reading ``x``, ``p``, ``g`` at the rows ``O_XS``, ``O_P``, ``O_G`` of the block buffer and
    writing ``u`` at ``O_U`` (lane ``l`` of row ``i`` is ``S[O_U + i * LANES + l]``); it may use
    the first row from ``O_W`` as scratch space, no more. It may instead be a builder ``() -> (source, rows)``,
    called once a lane module needs it, whose form uses ``rows`` scratch rows from ``O_W``
    (and may raise :class:`LaneFormatError`).

    Parameters
    ----------
    scalar_source : str
        Source of the controller kernel ``control(t, x, p, g, u)``.
    lane_source : str or callable
        Source of its lane form ``control_lanes(t, S)``, or a builder of ``(source, rows)``.
    """
    _LANE_CONTROLS[scalar_source] = lane_source


def control_lane_form(control_source: str, name: str = "control_lanes") -> tuple[str, int]:
    """The lane form ``name(t, S)`` of a controller kernel and its scratch rows from ``O_W``.

    A registered form (:func:`register_lane_control`) renamed, else the rewrite of the
    straight-line kernel by :func:`lane_function`.

    Parameters
    ----------
    control_source : str
        Source of the controller kernel ``control(t, x, p, g, u)``.
    name : str, optional
        Name of the lane function.

    Raises
    ------
    LaneFormatError
        The kernel has neither.
    """
    _builtin_controls()
    known = _LANE_CONTROLS.get(control_source)
    if known is None:
        return lane_function(control_source, name, _CONTROL_ROWS)
    src, n_work = known() if callable(known) else (known, 1)
    return src.replace("def control_lanes(", f"def {name}(", 1), n_work


_NO_POWER_LANES = '''@njit(**_JIT)
def power_lanes_s(S):
    """The model has no input power: NaN rates (as its scalar power_coeffs)."""
    for i in range(N_INPUTS):
        for l in range(LANES):
            S[O_C + i * LANES + l] = np.nan
'''

#: Lane functions that call the scalar kernels of the run module once per lane: any kernel
#: runs on the lanes (the solver's stage arithmetic vectorized across the block, the kernel
#: itself not), with the per-run kernel's results bit for bit. They gather a lane's rows
#: into scratch arrays (allocated once per call, not per lane) and scatter the result back.
_PER_LANE_RHS = '''@njit(**_JIT)
def rhs_lanes_s(S):
    """The model's scalar rhs, lane by lane (its kernel is not straight-line code)."""
    x = np.empty(N_STATES)
    u = np.empty(N_INPUTS)
    p = np.empty(N_PARAMS)
    out = np.empty(N_STATES)
    for l in range(LANES):
        for i in range(N_STATES):
            x[i] = S[O_XS + i * LANES + l]
        for i in range(N_INPUTS):
            u[i] = S[O_U + i * LANES + l]
        for i in range(N_PARAMS):
            p[i] = S[O_P + i * LANES + l]
        rhs(x, u, p, out)
        for i in range(N_STATES):
            S[O_K + i * LANES + l] = out[i]
'''

_PER_LANE_POWER = '''@njit(**_JIT)
def power_lanes_s(S):
    """The model's scalar input-power rates, lane by lane."""
    x = np.empty(N_STATES)
    p = np.empty(N_PARAMS)
    out = np.empty(N_INPUTS)
    for l in range(LANES):
        for i in range(N_STATES):
            x[i] = S[O_XS + i * LANES + l]
        for i in range(N_PARAMS):
            p[i] = S[O_P + i * LANES + l]
        power_coeffs(x, p, out)
        for i in range(N_INPUTS):
            S[O_C + i * LANES + l] = out[i]
'''

_PER_LANE_CONTROL = '''@njit(**_JIT)
def control_lanes(t, S):
    """The scalar controller kernel, lane by lane (it has no lane form).

    Each lane's gains are copied once per block into contiguous rows (lane-major, after the
    gain rows; the flag at O_GF says when): a path follower's array holds its tables (tens of
    thousands of values), too many to gather at every call. Their number is the block's, not
    the module's (the gain rows come last: one module serves every path and speed profile).
    Masked lanes are skipped (a block whose runs fall early would otherwise run the whole law
    for them to its end).
    """
    n_g = (S.shape[0] // LANES - N_ROWS) // 2
    o_gl = O_G + n_g * LANES
    if S[O_GF] == 0.0:
        for l in range(LANES):
            for i in range(n_g):
                S[o_gl + l * n_g + i] = S[O_G + i * LANES + l]
        S[O_GF] = 1.0
    # the law's arguments in the workspace rows (no array created: the law may be uncounted)
    x = S[O_W : O_W + N_STATES]
    p = S[O_W + N_STATES : O_W + N_STATES + N_PARAMS]
    u = S[O_W + N_STATES + N_PARAMS : O_W + N_STATES + N_PARAMS + N_INPUTS]
    for l in range(LANES):
        if S[O_MK + l] == 0.0:
            continue  # a masked lane (fallen, non-finite, padding): frozen, its input unused
        for i in range(N_STATES):
            x[i] = S[O_XS + i * LANES + l]
        for i in range(N_PARAMS):
            p[i] = S[O_P + i * LANES + l]
        control(t, x, p, S[o_gl + l * n_g : o_gl + (l + 1) * n_g], u)
        for i in range(N_INPUTS):
            S[O_U + i * LANES + l] = u[i]
'''


def _per_lane_control(allocation_free: bool) -> str:
    """:data:`_PER_LANE_CONTROL`, without reference counting around a law that creates no array.

    Numba counts every array argument of a call it does not inline (two atomic operations) and
    compiles the callees with the caller's setting; a law that calls the model's rhs stays
    counted where that rhs creates arrays (``_NORC_RHS`` of the run module).
    """
    from appell.simulate.controller import without_counting

    return without_counting(_PER_LANE_CONTROL, allocation_free, calls_rhs=True)


_OPEN_LOOP_LANES = '''@njit(**_JIT)
def control_lanes(t, S):
    """Constant open-loop input per lane."""
    for i in range(N_INPUTS):
        for l in range(LANES):
            S[O_U + i * LANES + l] = S[O_G + i * LANES + l]
'''


_builtins_registered: list[bool] = []


def _builtin_controls() -> None:
    if _builtins_registered:  # once (other forms may be registered before: _LANE_CONTROLS says nothing)
        return
    # the laws of appell.control register their own forms (the state feedback's on import)
    from appell.simulate.controller import OpenLoop

    register_lane_control(OpenLoop(None, 1).kernel().source, _OPEN_LOOP_LANES)
    _builtins_registered.append(True)


def _scalar_source(mod: ModuleType, name: str) -> str:
    # the numba kernel (a model module on the C tier binds ``name`` to a call of C)
    fn = getattr(mod, f"{name}_numba", None) or getattr(mod, name)
    return inspect.getsource(fn.py_func)


#: Rows of the block buffer read and written by the lane functions (scalar argument -> rows).
_RHS_ROWS = {"x": "O_XS", "u": "O_U", "p": "O_P", "out": "O_K"}
_POWER_ROWS = {"x": "O_XS", "p": "O_P", "out": "O_C"}
_CONTROL_ROWS = {"x": "O_XS", "p": "O_P", "g": "O_G", "u": "O_U"}


def lane_sources(model: Model, control_source: str, allocation_free: bool = False) -> tuple[str, int] | str:
    """The lane functions of a model and a controller kernel and their workspace rows, or why not.

    ``rhs_lanes_s(S)``, ``power_lanes_s(S)`` and ``control_lanes(t, S)`` on the block buffer;
    ``allocation_free``: the kernel's flag (a kernel run lane by lane is then uncounted).
    """
    from appell.simulate.jit.module import model_module

    base = model_module(model)
    parts: list[str] = []
    n_work = 1
    try:
        src, n_work = lane_function(_scalar_source(base, "rhs"), "rhs_lanes_s", _RHS_ROWS)
        parts.append(src)
    except (LaneFormatError, OSError, TypeError):
        # not straight-line code (a tyre component's scratch arrays, a pivoting solve): the
        # model's own scalar kernel, lane by lane (bit for bit the per-run kernel)
        parts.append(_PER_LANE_RHS)
    if getattr(base, "HAS_POWER", False):
        try:
            src, nw = lane_function(_scalar_source(base, "power_coeffs"), "power_lanes_s", _POWER_ROWS)
            n_work = max(n_work, nw)
        except (LaneFormatError, OSError, TypeError):
            src = _PER_LANE_POWER
        parts.append(src)
    else:  # as the scalar fallback: no power, NaN rates
        parts.append(_NO_POWER_LANES)
    try:
        src, nw = control_lane_form(control_source)
    except LaneFormatError:
        # no lane form (branches, loops: the path follower): the scalar kernel lane by lane, its
        # arguments in the workspace rows, without reference counting around a law that creates no
        # array (two atomic operations per array argument of every call otherwise)
        src = _per_lane_control(allocation_free)
        nw = -(-(model.n_states + len(model.p) + model.n_inputs) // LANES)
    parts.append(src)
    n_work = max(n_work, nw)
    return "\n\n".join(parts), n_work


def block_layout(n: int, m: int, k: int, n_g: int | None, n_work: int, extra: tuple[tuple[str, int], ...]) -> str:
    """Constants ``O_<NAME>`` (offsets in the block buffer), ``N_ROWS`` (its rows) and ``G_RUNTIME_ROWS``.

    ``n_g=None``: the gain rows come last and are sized per block (``G_RUNTIME_ROWS`` rows
    per gain: the gains and their lane-major copy), ``N_ROWS`` counting the rows before them.
    """
    rows = [("XS", n), ("U", m), ("P", k), ("G", max(n_g or 0, 1)), ("K", n), ("C", max(m, 1)), ("W", n_work)]
    if n_g is None:
        rows = [r for r in rows if r[0] != "G"]
    rows += list(extra)
    lines = []
    at = 0
    for name, size in rows:
        lines.append(f"O_{name} = {at * LANES}")
        at += size
    if n_g is None:
        lines.append(f"O_G = {at * LANES}")
    lines.append(f"N_ROWS = {at}")
    lines.append(f"G_RUNTIME_ROWS = {2 if n_g is None else 0}")
    return "\n".join(lines) + "\n"


_WRAPPERS = '''

@njit(**_JIT)
def _to_rows(S, base, A):
    for i in range(A.shape[0]):
        for l in range(LANES):
            S[base + i * LANES + l] = A[i, l]


@njit(**_JIT)
def _from_rows(S, base, A):
    for i in range(A.shape[0]):
        for l in range(LANES):
            A[i, l] = S[base + i * LANES + l]


@njit(**_JIT)
def rhs_lanes(X, U, P, OUT):
    """Rhs of LANES runs: X (N_STATES, LANES), U (N_INPUTS, LANES), P (N_PARAMS, LANES) -> OUT."""
    S = np.zeros(N_ROWS * LANES)
    _to_rows(S, O_XS, X)
    _to_rows(S, O_U, U)
    _to_rows(S, O_P, P)
    rhs_lanes_s(S)
    _from_rows(S, O_K, OUT)


@njit(**_JIT)
def power_lanes(X, P, C):
    """Input-power rates dP/du_j of LANES runs (shapes as rhs_lanes) -> C (N_INPUTS, LANES)."""
    S = np.zeros(N_ROWS * LANES)
    _to_rows(S, O_XS, X)
    _to_rows(S, O_P, P)
    power_lanes_s(S)
    _from_rows(S, O_C, C)


@njit(**_JIT)
def control_lanes_checked(t, X, P, G, U):
    """The controller for LANES runs: G (n_gains, LANES) -> U (N_INPUTS, LANES)."""
    S = np.zeros((N_ROWS + G_RUNTIME_ROWS * G.shape[0]) * LANES)
    _to_rows(S, O_XS, X)
    _to_rows(S, O_P, P)
    _to_rows(S, O_G, G)
    control_lanes(t, S)
    _from_rows(S, O_U, U)
'''


_reasons: dict[tuple[str, str], str | None] = {}
_lane_modules: dict[tuple[Any, ...], ModuleType] = {}


def lane_reason(model: Model, solver_source: str, control_source: str) -> str | None:
    """``None`` when the lane kernels can run this model, solver and controller, else why not.

    Parameters
    ----------
    model : Model
        The batch's model.
    solver_source : str
        The solver's lane kernel source (empty: none).
    control_source : str
        Source of the controller kernel.
    """
    if not solver_source:
        return "the solver has no lane kernel"
    key = (f"{type(model).__module__}.{type(model).__qualname__}", control_source)
    if key not in _reasons:
        got = lane_sources(model, control_source)
        _reasons[key] = got if isinstance(got, str) else None
    return _reasons[key]


def lane_module(
    model: Model,
    solver: Solver,
    solver_name: str,
    control_source: str,
    control_tag: str,
    control_gains: int,
    allocation_free: bool = False,
) -> ModuleType:
    """The lane module of a model, a solver with a lane kernel and a controller kernel.

    It imports the scalar run module (:func:`appell.simulate.jit.module.run_module`) of the
    same solver and controller for ``rhs``, ``control``, ``_fell`` and ``_finish``, so a lane
    run ends with the scalar kernels' code.

    Parameters
    ----------
    model : Model
        The batch's model.
    solver : Solver
        A solver with a lane kernel.
    solver_name : str
        The solver's name (in the module's name).
    control_source : str
        Source of the controller kernel.
    control_tag : str
        The controller kernel's tag (names the module).
    control_gains : int
        Length of the controller's run-time array ``g``.
    allocation_free : bool
        The kernel's :attr:`~appell.simulate.controller.ControllerKernel.allocation_free`: a
        kernel run lane by lane is then called without reference counting.

    Raises
    ------
    InvalidInputError
        When the case has no lane form (see :func:`lane_reason`).
    """
    from appell.errors import InvalidInputError
    from appell.mechanics import cache
    from appell.simulate.jit import module as jm

    kernel_id = (control_source, control_tag, control_gains, allocation_free)
    memo = (type(model), solver.lane_kernel_source, solver.kernel(), *kernel_id)
    hit = _lane_modules.get(memo)
    if hit is not None and jm._modules.get(hit.__name__) is hit:
        return hit
    reason = lane_reason(model, solver.lane_kernel_source, control_source)
    if reason is not None:
        raise InvalidInputError(f"no lane kernel for this case: {reason}.")
    got = lane_sources(model, control_source, allocation_free)
    assert not isinstance(got, str)
    body_src, n_work = got
    # its gains lane-major, and the flag saying they are copied
    per_lane = any(_per_lane_control(free) in body_src for free in (False, True))
    # a kernel run lane by lane takes its gains' number from the block (a path follower's array
    # grows with its path and profile: one module for all of them, not one compile per design)
    n_g: int | None = None if per_lane else control_gains
    gain_rows = (("GF", 1),) if per_lane else ()
    layout = block_layout(
        model.n_states,
        model.n_inputs,
        len(model.p),
        n_g,
        n_work,
        (*solver.lane_rows(model.n_states, model.n_inputs), *gain_rows),
    )
    scalar = jm.run_module(model, solver.kernel(), solver_name, control_source, control_tag)
    cls = type(model)
    lane_src = solver.lane_kernel_source
    key = cache.digest("appell-lanes", str(LANES), scalar.__name__, layout, body_src, lane_src, _WRAPPERS, jm._PRELUDE)
    tag = "".join(c if c.isalnum() else "_" for c in f"{solver_name}_{control_tag}").lower()
    name = f"appell_lanes_{cls.__name__.lower()}_{tag}_{key[:16]}"
    with jm._lock:
        mod = jm._modules.get(name)
        if mod is not None:
            return mod

        def body() -> str:
            return "".join(
                [
                    f'"""Lane kernels ({LANES} runs per block) of {solver_name} with {control_tag} for '
                    f'{cls.__name__} (written by appell.simulate.jit.lanes; rewritten when stale)."""\n',
                    "# ruff: noqa\n",
                    jm._prelude(),
                    "from appell.simulate.jit.vmath import sin, cos, tan  # arithmetic: they vectorize\n",
                    f"from {scalar.__name__} import rhs, control, power_coeffs, _fell, _finish, "
                    "N_STATES, N_SIGMA, N_INPUTS, N_PARAMS, _NORC_RHS\n\n",
                    f"LANES = {LANES}\nN_WORK = {n_work}\nN_GAINS = {-1 if n_g is None else n_g}\n",
                    layout,
                    "\n\n",
                    body_src,
                    _WRAPPERS,
                    "\n\n",
                    lane_src,
                ]
            )

        path = jm._ensure(jm._jit_dir() / f"{name}.py", key, body, cls.__name__)
        mod = _lane_modules[memo] = jm._import(name, path)
        return mod
