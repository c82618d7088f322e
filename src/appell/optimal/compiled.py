"""CasADi functions as compiled C, built once and cached on disk like the kernels.

:func:`compiled_functions` generates C for a few CasADi functions with CasADi's
``CodeGenerator`` (the interval functions of a multiple-shooting problem or an NMPC, never a
whole NLP: code for one interval is small and compiles in seconds, code for the NLP as one
graph does not finish), compiles it with the system's C compiler into a shared library and
loads every function back with :func:`casadi.external`.

The library lives under ``appell.mechanics.cache.cache_dir() / "casadi"``, named by a key
that hashes the generated C source, the compiler command and the CasADi version, beside a
JSON record of that key and the SHA-256 of the library. A library whose record is missing,
names another key or whose bytes hash differently is stale or corrupted: it is compiled
again before anything is loaded. Writes go through :mod:`appell._atomic` (a reader never
loads half a library).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from appell._atomic import atomic_path, atomic_write_text
from appell.errors import InvalidInputError
from appell.mechanics import cache
from appell.optimal.bridge import import_casadi

__all__ = ["build_count", "compiled_functions", "library_dir", "verify_library"]

_FORMAT = 1
#: ``-O1``: the interval functions are long straight-line code, where ``-O2``/``-O3`` cost
#: minutes of compile time for a few per cent of speed
_FLAGS = ("-O1", "-fPIC", "-shared")
_builds: dict[str, int] = {}
_loaded: dict[str, dict[str, Any]] = {}


def library_dir() -> Path:
    """Folder of the compiled CasADi libraries (``cache_dir() / "casadi"``)."""
    return cache.cache_dir() / "casadi"


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if not cc:
        raise InvalidInputError(
            "no C compiler found (cc, gcc or clang on PATH, or $CC) to compile the generated CasADi code; "
            "install one (e.g. apt-get install gcc), or evaluate the functions uncompiled (NMPC(..., compile=False))."
        )
    return cc


def _record_path(lib: Path) -> Path:
    return lib.with_suffix(".json")


def verify_library(lib: Path, key: str) -> bool:
    """True when ``lib`` exists, its record names ``key`` and its bytes hash as recorded.

    Parameters
    ----------
    lib : Path
        The shared library.
    key : str
        The key it must have been built for.
    """
    try:
        record = json.loads(_record_path(lib).read_text(encoding="utf-8"))
        body = lib.read_bytes()
    except (OSError, ValueError):
        return False
    return (
        isinstance(record, dict)
        and record.get("format") == _FORMAT
        and record.get("key") == key
        and record.get("sha256") == hashlib.sha256(body).hexdigest()
    )


def build_count(name: str) -> int:
    """How many times this process compiled the library called ``name`` (for the cache tests)."""
    return _builds.get(name, 0)


def compiled_functions(functions: Sequence[Any], name: str) -> dict[str, Any]:
    """The given CasADi functions compiled to C and loaded back, by function name.

    Parameters
    ----------
    functions : sequence of casadi.Function
        The functions (``SX`` functions generate the fastest code); their names must differ.
    name : str
        Readable part of the library's file name (its identity is the key).

    Returns
    -------
    dict of str to casadi.Function
        ``{function name: casadi.external(...)}``, each with the inputs and outputs of the
        function it was generated from.

    Raises
    ------
    InvalidInputError
        Without a C compiler, or when the compiler fails (its message quoted).
    """
    ca = import_casadi()
    # a C identifier: CasADi names the generated file and its symbols after it
    name = "".join(ch if ch.isalnum() else "_" for ch in name)
    with tempfile.TemporaryDirectory(prefix="appell-casadi-") as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        for f in functions:
            cg.add(f)
        source_path = Path(cg.generate(tmp + os.sep))
        source = source_path.read_text(encoding="utf-8")
        cc = _compiler()
        key = cache.digest("appell-casadi-c", str(_FORMAT), ca.__version__, cc, *_FLAGS, source)
        memo = _loaded.get(key)
        if memo is not None:
            return memo
        folder = library_dir()
        folder.mkdir(parents=True, exist_ok=True)
        lib = folder / f"{name}-{key[:24]}.so"
        if not verify_library(lib, key):
            with atomic_path(lib, suffix=".so", permissions=0o600) as tmp_lib:
                try:
                    done = subprocess.run(
                        [cc, *_FLAGS, "-o", str(tmp_lib), str(source_path), "-lm"],
                        capture_output=True,
                        text=True,
                        check=False,
                    )
                except OSError as exc:
                    raise InvalidInputError(
                        f"the C compiler {cc} could not be run ({exc.strerror or exc}); install one or set $CC."
                    ) from None
                if done.returncode != 0:
                    raise InvalidInputError(
                        f"the C compiler {cc} failed on the generated code of {name}: "
                        f"{(done.stderr or done.stdout).strip()[:400]}"
                    )
            digest = hashlib.sha256(lib.read_bytes()).hexdigest()
            record = {"format": _FORMAT, "key": key, "sha256": digest, "functions": [f.name() for f in functions]}
            atomic_write_text(_record_path(lib), json.dumps(record) + "\n", permissions=0o600)
            _builds[name] = _builds.get(name, 0) + 1
    loaded = {f.name(): ca.external(f.name(), str(lib)) for f in functions}
    _loaded[key] = loaded
    return loaded
