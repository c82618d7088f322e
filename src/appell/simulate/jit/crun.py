"""The C tier of a run module: a single run's loop (``solver_core``) built by the system C compiler.

Numba types and lowers a run module's loop in Python — the solver, the law, the saving and
the metrics: 0.8-1.7 s of CPU on a first run (issue #27; the Whipple bicycle's DOP853 loop the
most), where gcc builds the same loop in a few tenths of a second. So when the model module
calls C (:mod:`appell.simulate.jit.ctier`), a single run translates the run module's numba
source to C (:mod:`appell.simulate.jit.ctranslate`: the run modules' dialect adds scalar
arguments, sizes known at run time, ``while``, rows of two-dimensional arrays, tuples of
scalars returned (unpacked, or bound to a name and indexed), prefix slices ``g[:o]`` passed to
a helper (a wrapper's inner law) or bound to a name, tuple constants, folded integer
constants, ``np.uint64`` indices, ``&``/``|`` of truth values, ``np.round``, and numba's
``np.random.seed``/``standard_normal()`` stream, drawn bit for bit as numba draws it) and calls
it through :mod:`ctypes` (which releases the GIL, as the numba kernels do: Ctrl-C works the
same). So the PD and state-feedback laws, ``Saturated``, ``Sampled`` with or without the
EKF, the ``Actuated`` motors and the path follower run in C. The model's rhs and input power
are called through pointers to the model library's own functions, set when the library is
loaded. Batches, lanes and everything else keep their numba kernels; a run module whose
source leaves the dialect keeps its numba ``solver_core``, and so does every run with
``APPELL_C_TIER=0``. A single run and the same run in a batch then agree to rounding; with an
estimator the quantized encoders carry that rounding into whole counts later in the run (the
two agree to rounding over the first half second, to the noise's level after).

The library lies beside the run module, ``<module>.<hash>.so``, the hash over the C source,
the compiler, its flags and the host CPU, as the model libraries.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from appell._atomic import atomic_write_text
from appell.simulate.jit import ctier
from appell.simulate.jit.cdialect import (
    _HELPERS,
    RNG_HELPERS,
    SLICE_HELPERS,
    STREAM_HELPERS,
    ArrayKind,
    D,
    I,
    Kind,
    Untranslatable,
    _Unit,
)
from appell.simulate.jit.ctranslate import _Function

__all__ = ["ENTRY", "accepts", "entry_kinds", "solver_of", "translate_run"]

#: The run modules' single-run loop.
ENTRY = "solver_core"
#: The model module's functions the loop calls, with their numbers of arguments.
EXTERNALS = {"rhs": 4, "power_coeffs": 3}
#: The loop's flags: the model library's at ``-O3`` with the vectorizer (measured, 41 interleaved
#: 20 s runs, median against the numba loop: the unicycle's RK4 1.00x, the bicycle's DOP853
#: 0.99x, the Magic Formula tyre's RK4 1.02x; at ``-O2`` the unicycle's 1.07x). The vectorizer
#: packs the loops over arrays (the path follower's gain blocks, the filter's covariance
#: products; without ``-ffast-math`` no sum is reordered): against the same flags without it,
#: best of 5 interleaved, the lane change 0.86x, table3-set2-ekf 0.89x, the PD, bicycle and
#: tyre runs 0.97-1.01x.
CFLAGS = ("-O3", *(f for f in ctier.CFLAGS[1:] if f != "-fno-tree-vectorize"))
_CONSTANTS = ("N_STATES", "N_SIGMA", "N_INPUTS", "N_PARAMS", "RHS_ALLOCATION_FREE")


def entry_kinds(n: int, m: int) -> list[Kind]:
    """The arguments of ``solver_core`` as :func:`appell.simulate.runner.run_compiled` passes them.

    ``x0`` has the model's ``n`` states (the loop copies it); every other array's size is
    known at run time only (the C takes it), the saved rows ``X``, ``U`` have ``n`` and ``m``
    columns.

    Parameters
    ----------
    n, m : int
        The model's numbers of states and inputs.
    """
    vec, ints = ArrayKind(D, (None,)), ArrayKind(I, (None,))
    return [
        ArrayKind(D, (n,)),  # x0
        vec,  # p
        vec,  # g
        D,  # t_final
        D,  # dt
        vec,  # grid
        I,  # save_every
        vec,  # opts
        ints,  # fall_idx
        D,  # fall
        I,  # store
        vec,  # T
        ArrayKind(D, (None, n)),  # X
        ArrayKind(D, (None, m)),  # U
        vec,  # xf
        vec,  # uf
        vec,  # xdf
        ints,  # istat
        vec,  # fstat
        vec,  # peak
        I,  # metrics
    ]


def translate_run(source: str, constants: dict[str, Any], kinds: list[Kind], symbol_prefix: str) -> str:
    """C99 of a run module's ``solver_core``, exported as ``<prefix>_solver_core``.

    ``<prefix>_bind(rhs, power_coeffs)`` sets the pointers to the model library's functions
    (called once, before the loop; ``power_coeffs`` NULL for a model without an input power:
    NaN coefficients then, as its numba kernel's, none without inputs).

    Parameters
    ----------
    source : str
        The run module's numba source.
    constants : dict
        The names it imports from the model module (``N_STATES``, ...) and their values.
    kinds : list
        The entry's arguments (:func:`entry_kinds`).
    symbol_prefix : str
        The exported symbols' prefix (unique per run module).

    Raises
    ------
    Untranslatable
        Where the source leaves the dialect (the run keeps its numba ``solver_core``).
    """
    try:
        unit = _Unit(source, _Function, constants=constants, externals={k: k for k in EXTERNALS})
        sig = unit.signature(ENTRY, kinds)
    except (SyntaxError, RecursionError, KeyError, AttributeError, IndexError) as exc:
        raise Untranslatable(f"{type(exc).__name__}: {exc}") from None
    if sig.returns != I or sig.out_arrays or sig.out_scalars:
        raise Untranslatable(f"{ENTRY} does not return the number of saved samples")
    params, call = [], []
    for name, kind in zip(sig.params, kinds):
        if isinstance(kind, str):
            params.append(f"{kind} {name}")
            call.append(name)
        else:
            dims = [f"{name}_s{d}" for d in kind.runtime_dims]
            params += [f"{kind.dtype} *{name}", *(f"{I} {d}" for d in dims)]
            call += [name, *dims]
    pointers = "\n".join(f"static void (*x_{f})({', '.join(['double *'] * k)});" for f, k in EXTERNALS.items())
    # a model without an input power (no inputs, or a power not linear in them) has no such
    # function in its library: its numba kernel's NaN coefficients (none without inputs)
    pointers += (
        "\nstatic void appell_no_power(double *x, double *p, double *out)\n{\n    (void)x;\n    (void)p;\n"
        f"    for (int64_t i = 0; i < {int(constants['N_INPUTS'])}; i++) {{\n        out[i] = NAN;\n    }}\n}}"
    )
    casts = {f: f"(void (*)({', '.join(['double *'] * k)}))" for f, k in EXTERNALS.items()}
    bind = (
        f"void {symbol_prefix}_bind(void *rhs, void *power_coeffs)\n{{\n"
        f"    x_rhs = {casts['rhs']}rhs;\n"
        f"    x_power_coeffs = power_coeffs ? {casts['power_coeffs']}power_coeffs : appell_no_power;\n"
        "}"
    )
    export = f"{I} {symbol_prefix}_{ENTRY}({', '.join(params)})\n{{\n    return k_{ENTRY}({', '.join(call)});\n}}"
    head = "/* written by appell.simulate.jit.crun from the run module's numba source */\n"
    head += "#include <math.h>\n#include <stdint.h>\n\n"
    helpers = [_HELPERS, STREAM_HELPERS, SLICE_HELPERS, RNG_HELPERS]
    parts = [pointers, "\n".join(unit.used_constants.values()), *helpers, *unit.texts, bind, export]
    return head + "\n\n".join(parts) + "\n"


_solvers: dict[str, Callable[..., int] | None] = {}
_told: list[str] = []


def solver_of(mod: ModuleType, n: int, m: int) -> Callable[..., int] | None:
    """The C ``solver_core`` of a run module (built once per source, compiler and host), or None.

    None where the model module does not call C, the C tier is off, the source leaves the
    dialect, or the library cannot be built (said once, logger ``appell``): the caller then
    calls the numba kernel. The callable takes ``solver_core``'s arguments and checks each
    array's type, layout and sizes (:func:`accepts` says beforehand whether it takes them).

    Parameters
    ----------
    mod : module
        A run module (:func:`appell.simulate.jit.module.run_module`).
    n, m : int
        The model's numbers of states and inputs.
    """
    if mod.__name__ in _solvers:
        return _solvers[mod.__name__]
    _solvers[mod.__name__] = fn = _build(mod, n, m)
    return fn


def _build(mod: ModuleType, n: int, m: int) -> Callable[..., int] | None:
    import llvmlite.binding as llvm

    compiler = ctier._compiler()
    rhs = getattr(mod, "rhs", None)
    model = sys.modules.get(getattr(getattr(rhs, "py_func", None), "__module__", ""))
    if compiler is None or ctier.tier() == "numba" or model is None or not getattr(model, "C_TIER", False):
        return None
    kinds = entry_kinds(n, m)
    prefix = ctier.symbol_prefix(mod.__name__)
    try:
        source = Path(str(mod.__file__)).read_text()
        constants = {c: getattr(mod, c) for c in _CONSTANTS}
    except (OSError, AttributeError):
        return None
    # the library is named by what determines its C (the source, the translator): a warm run
    # finds it without translating; a source the dialect refuses is remembered the same way
    key = "\0".join([source, repr(sorted(constants.items())), repr(kinds), prefix, _translator()])
    refused = Path(str(mod.__file__)).with_name(f"{Path(str(mod.__file__)).stem}.{_digest(key)}.untranslatable")
    if refused.is_file():
        return None

    def c_source() -> str:
        try:
            return translate_run(source, constants, kinds, prefix)
        except Untranslatable:
            try:
                atomic_write_text(refused, "the run dialect refuses this module's source\n")
            except OSError:
                pass
            raise

    try:
        library = ctypes.CDLL(str(ctier.build(str(mod.__file__), c_source, compiler, CFLAGS, key=key)))
    except Untranslatable:
        return None
    except OSError as exc:
        if mod.__name__ not in _told:
            _told.append(mod.__name__)
            logging.getLogger("appell").warning(
                "appell: the C loop of %s could not be built (%s); its numba kernel is used.", mod.__name__, exc
            )
        return None
    model_prefix = ctier.symbol_prefix(model.__name__)
    addresses = [llvm.address_of_symbol(f"{model_prefix}_{f}") for f in EXTERNALS]
    # the rhs must be there; the input power only where the model has one (else NULL: the stub)
    if not addresses[0] or (not addresses[1] and getattr(model, "HAS_POWER", True)):
        return None
    bind = library[f"{prefix}_bind"]  # (indexing a library makes a new function object each time)
    bind.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    bind(*addresses)
    core = library[f"{prefix}_{ENTRY}"]
    argtypes: list[Any] = []
    for kind in kinds:
        if isinstance(kind, str):
            argtypes.append(ctypes.c_double if kind == D else ctypes.c_int64)
        else:
            argtypes += [ctypes.c_void_p] + [ctypes.c_int64] * len(kind.runtime_dims)
    core.argtypes = argtypes
    core.restype = ctypes.c_int64

    def solver_core(*args: Any) -> int:
        return int(core(*_arguments(kinds, args)))

    solver_core.library = library  # type: ignore[attr-defined]  # kept loaded with the callable
    return solver_core


@functools.lru_cache(maxsize=1)
def _translator() -> str:
    """A fingerprint of the translator's own sources (a new translator writes new libraries)."""
    from appell.simulate.jit import cdialect, ctranslate

    files = (__file__, cdialect.__file__, ctranslate.__file__)
    return hashlib.sha256(b"".join(Path(str(f)).read_bytes() for f in files)).hexdigest()


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def accepts(kinds: list[Kind], args: tuple[Any, ...]) -> bool:
    """Whether the C loop takes ``args`` (arrays of its types, C-contiguous, of its fixed sizes).

    Parameters
    ----------
    kinds : list
        The entry's arguments (:func:`entry_kinds`).
    args : tuple
        The values ``solver_core`` would be called with.
    """
    try:
        _arguments(kinds, args)
    except (TypeError, ValueError):
        return False
    return True


def _arguments(kinds: list[Kind], args: tuple[Any, ...]) -> list[Any]:
    """The C arguments of ``args``: each array's address and run-time sizes, after its checks.

    Raises
    ------
    TypeError
        An array of another type, not C-contiguous, or of another fixed size (a caller's
        error: :func:`appell.simulate.runner.run_compiled` passes its own arrays).
    """
    out: list[Any] = []
    if len(args) != len(kinds):
        raise TypeError(f"{ENTRY} takes {len(kinds)} arguments, got {len(args)}")
    for k, (kind, a) in enumerate(zip(kinds, args)):
        if isinstance(kind, str):
            out.append(float(a) if kind == D else int(a))
            continue
        want = np.float64 if kind.dtype == D else np.int64
        shape = kind.shape or ()
        if (
            not isinstance(a, np.ndarray)
            or a.dtype != want
            or not a.flags.c_contiguous
            or a.ndim != len(shape)
            or any(d is not None and d != s for d, s in zip(shape, a.shape))
        ):
            raise TypeError(f"argument {k} of {ENTRY}: an array of {want.__name__}, shape {shape} expected")
        out.append(a.ctypes.data)
        out += [a.shape[d] for d in kind.runtime_dims]
    return out
