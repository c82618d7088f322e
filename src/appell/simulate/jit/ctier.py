"""The C tier of a model module: its rhs and power kernels built by the system C compiler.

Numba types and lowers a model's generated code in Python: 0.7 s of CPU for the unicycle's
``rhs``, 3 s for the Whipple bicycle's, most of a first run (issue #27). A C compiler builds
the same code in 0.05-0.25 s, and it runs faster (see :data:`CFLAGS`).
So when a C compiler is on the path, the model module's ``rhs(x, u, p, out)`` and
``power_coeffs(x, p, out)`` call C translated from their numba source
(:mod:`appell.simulate.jit.ctranslate`) through numba's ``ExternalFunction``: a symbol
looked up by name, so the callers' cached machine code stays valid in later processes once
the library is loaded (the model module loads it on import, before any kernel). The numba
kernels stay in the module as ``rhs_numba`` and ``power_coeffs_numba``: the lane kernels are
generated from their source, and they serve when the C cannot be built.

The library lies beside the module file, ``<module>.<hash>.so``, the hash over the C source,
the compiler, its flags and the host CPU (``-march=native``, as numba compiles for the host):
a cache directory shared by other machines gets a library per machine. ``APPELL_C_TIER=0``
(or ``off``, ``no``, ``false``) keeps the numba kernels; the choice is part of the model
module's key (:func:`tier`).
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import subprocess
from collections.abc import Callable
from pathlib import Path

from appell._atomic import atomic_path
from appell.simulate.jit.module import _owned_private_file

__all__ = ["CFLAGS", "ENV", "build", "load", "symbol_prefix", "tier"]

#: Environment variable that turns the C tier off (``0``, ``off``, ``no``, ``false``).
ENV = "APPELL_C_TIER"
#: The compiler's flags: optimised for the host like numba's code; ``-fno-math-errno`` lets
#: ``sqrt`` be one instruction (nothing reads ``errno``); IEEE arithmetic otherwise (no fast-math).
#: No vectorizer: on the straight-line expressions of a model it packs a few lanes at the cost of
#: shuffles. Measured (20 s runs, CPU, against the numba kernels): the unicycle's RK4 run 0.92x
#: (0.93x at -O1, 1.04x with the vectorizer), the Magic Formula tyre's 0.59x, the bicycle's
#: DOP853 0.68x.
CFLAGS = ("-O2", "-fno-tree-vectorize", "-march=native", "-fPIC", "-shared", "-fno-math-errno")
_OFF = ("0", "off", "no", "false")


@functools.lru_cache(maxsize=1)
def _compiler() -> str | None:
    from appell._cc import find_compiler
    from appell.errors import InvalidInputError

    try:
        return find_compiler()
    except InvalidInputError:
        return None


@functools.lru_cache(maxsize=1)
def _host() -> str:
    import llvmlite.binding as llvm

    return f"{llvm.get_host_cpu_name()} {llvm.get_host_cpu_features().flatten()}"


def tier() -> str:
    """``"numba"``, or ``"c <compiler>"`` when the model modules call C (part of their key)."""
    if os.environ.get(ENV, "").strip().lower() in _OFF:
        return "numba"
    cc = _compiler()
    return "numba" if cc is None else f"c {cc}"


def symbol_prefix(module_name: str) -> str:
    """The exported symbols' prefix of a model module (unique: one process loads many)."""
    return f"appell_{module_name}"


def _library(module_file: Path, c_source: str, compiler: str, flags: tuple[str, ...] = CFLAGS) -> Path:
    key = hashlib.sha256("\0".join([c_source, compiler, " ".join(flags), _host()]).encode()).hexdigest()
    return module_file.with_name(f"{module_file.stem}.{key[:16]}.so")


_told: list[str] = []


def load(module_file: str, c_source: str) -> bool:
    """Build (once per source, compiler and host) and load the C kernels of a model module.

    Returns False (and says why once, logger ``appell``) when the library cannot be built or
    loaded: the module then binds its numba kernels.

    Parameters
    ----------
    module_file : str
        The model module's file (the library goes beside it).
    c_source : str
        The C of its kernels (:func:`appell.simulate.jit.ctranslate.translate_kernels`).
    """
    import llvmlite.binding as llvm

    compiler = _compiler()
    if compiler is None:
        return _fail(module_file, "no C compiler on the path")
    try:
        llvm.load_library_permanently(str(build(module_file, c_source, compiler)))
    except (OSError, RuntimeError) as exc:
        return _fail(module_file, f"{type(exc).__name__}: {exc}")
    return True


def build(
    module_file: str,
    c_source: str | Callable[[], str],
    compiler: str,
    flags: tuple[str, ...] = CFLAGS,
    key: str | None = None,
) -> Path:
    """The library of ``c_source`` beside ``module_file``, built (``flags``) unless a trusted one is there.

    Parameters
    ----------
    module_file : str
        The module the library belongs to (it goes beside it, named by the hash of the rest).
    c_source : str or callable
        The C, or what writes it (called only when the library is built: ``key`` names it).
    compiler : str
        The C compiler (:func:`appell._cc.find_compiler`).
    flags : tuple of str
        Its flags (:data:`CFLAGS` by default).
    key : str, optional
        What determines the C (hashed into the library's name instead of the C itself).

    Raises
    ------
    OSError
        The compiler failed (its first error line).
    """
    if key is None and not isinstance(c_source, str):
        raise TypeError("a C source given as a callable needs the key that names its library")
    target = _library(Path(module_file), key if key is not None else str(c_source), compiler, flags)
    if not _owned_private_file(target):  # loaded into the process: the modules' own check
        text = c_source if isinstance(c_source, str) else c_source()
        with atomic_path(target, suffix=".so", permissions=0o700) as tmp:
            cmd = [compiler, *flags, "-x", "c", "-", "-o", str(tmp), "-lm"]
            done = subprocess.run(cmd, input=text, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                lines = done.stderr.strip().splitlines() or ["(no message)"]
                raise OSError(next((ln for ln in lines if "error" in ln), lines[0]))
    return target


def _fail(module_file: str, why: str) -> bool:
    if module_file not in _told:
        _told.append(module_file)
        logging.getLogger("appell").warning(
            "appell: the C kernels of %s could not be built (%s); its numba kernels are used (set %s=0 to skip "
            "the C tier).",
            Path(module_file).stem,
            why,
            ENV,
        )
    return False
