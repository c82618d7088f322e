"""LLVM intrinsics for the generated kernels: streaming stores, a store fence, an array's data pointer.

A saved trajectory is written once by a kernel and read, if at all, by Python after the
run. Written with ordinary stores, each new cache line is first read into the cache (a
read-for-ownership) and then evicts the interpreter's data; for the 2.9 MB that a 20 s
run at ``dt = 1e-3`` saves this was 2-3 % of the run (``benchmarks/bench_numerics.py``).
A *non-temporal* store writes through the processor's write-combining buffers straight
to memory, as ``memcpy`` does for large copies, and costs neither.

:func:`stream_store` is LLVM's ``store ... !nontemporal`` of the value's 64 bits: on
x86-64 a ``movnti`` (LLVM lowers a non-temporal scalar ``double`` to an ordinary store,
an ``i64`` to ``movnti``); elsewhere whatever the target has, or an ordinary store.
Non-temporal stores are weakly ordered, so a kernel that streams ends with
:func:`store_fence` (``sfence`` on x86-64, LLVM's ``fence seq_cst`` elsewhere) before
another thread reads the arrays.

:func:`data_pointer` is an array's data pointer for a call of C (the C tier of
:mod:`appell.simulate.jit.ctier`): ``array.ctypes`` would hold a reference to the array,
whose atomic increment and decrement around every call of the model's rhs cost a quarter
of a sampled run.

They are numba ``@intrinsic`` functions, callable from ``@njit`` code only. Numba inlines
them into the cached machine code; the generated modules' keys hash every source of
:mod:`appell.simulate.jit`, this one included, so a change here recompiles them.
"""

from __future__ import annotations

import platform
from typing import Any

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["data_pointer", "store_fence", "stream_store"]

_I64 = ir.IntType(64)
_X86_64 = platform.machine().lower() in ("x86_64", "amd64")


@intrinsic
def stream_store(typingctx: Any, array: Any, index: Any, value: Any) -> Any:
    """``array[index] = value`` as a non-temporal store.

    ``array`` is a writable 1-D float64 array, ``index`` an integer, ``value`` a real number
    (converted to float64). No bounds check and no negative-index wraparound: the caller's index is in range
    (the kernels' saved-sample counters, below the capacity they were given).

    Parameters
    ----------
    typingctx : numba.core.typing.Context
        Numba's typing context (passed by ``@intrinsic``).
    array : numba type
        Type of the destination array.
    index : numba type
        Type of the index.
    value : numba type
        Type of the value.
    """
    if not (
        isinstance(array, types.Array)
        and array.ndim == 1
        and array.dtype == types.float64
        and array.mutable
        and isinstance(index, types.Integer)
        and isinstance(value, (types.Float, types.Integer, types.Boolean))
    ):
        return None  # numba then raises a TypingError naming the argument types
    sig = types.void(array, index, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        array_type = signature.args[0]
        ary = context.make_array(array_type)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, array_type, ary, [args[1]], wraparound=False)
        bits = builder.bitcast(args[2], _I64)
        store = builder.store(bits, builder.bitcast(ptr, _I64.as_pointer()))
        store.set_metadata("nontemporal", builder.module.add_metadata([ir.IntType(32)(1)]))
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def store_fence(typingctx: Any) -> Any:
    """A store fence: every earlier (streaming) store is visible to other threads."""
    sig = types.void()

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        if _X86_64:  # LLVM writes a seq_cst fence as a locked ``or``; ``sfence`` is the documented one
            fn = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), []), "llvm.x86.sse.sfence"
            )
            builder.call(fn, [])
        else:
            builder.fence("seq_cst")
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def data_pointer(typingctx: Any, array: Any) -> Any:
    """The address of ``array``'s first element as ``void *`` (no reference held; the caller's array lives on).

    Parameters
    ----------
    typingctx : numba.core.typing.Context
        Numba's typing context (passed by ``@intrinsic``).
    array : numba type
        Type of the array (C-contiguous: the C reads it as a flat row-major block).
    """
    if not (isinstance(array, types.Array) and array.layout == "C"):
        return None  # numba then raises a TypingError naming the argument type
    sig = types.voidptr(array)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        return builder.bitcast(ary.data, cgutils.voidptr_t)

    return sig, codegen
