"""Generated kernel modules: writing, verifying and importing them, and numba's cache.

Two kinds of module file live under ``appell.mechanics.cache.cache_dir() / "jit"``:

* the **model module** (one per model class): ``rhs(x, u, p, out)`` — from
  ``model_cls.rhs_kernel_source()`` when the model class overrides
  :meth:`~appell.models.base.Model.rhs_kernel_source` (an implicit model such as the
  Whipple bicycle supplies its own), else from the explicit LDL^T / dense emitter of
  :mod:`appell.codegen.emit` — with ``rhs_checked``, the parallel ``rhs_many``,
  ``power_coeffs`` and the size constants ``N_STATES``, ``N_INPUTS``, ...; its private
  kernels (``def _name``: the generated pieces, the LU solves) are helpers of ``rhs``
  (``_JIT | _INNER``: no Python wrapper, no cache entry of their own);
* a **run module** (one per model, solver and controller kernel): it imports the model
  module's kernels and holds the controller's ``control(t, x, p, g, u)``, the fall event,
  the run metrics, the solver's ``solver_core`` and the parallel ``solve_batch`` over it
  (:func:`run_module`).

Each file starts with a header line embedding its key and the SHA-256 of the rest. The key
of the model module is :meth:`Model.cache_key` (model, engine and codegen sources, library
versions) with the sources of this package, numba's and Python's versions; a run module's
key adds the controller and solver sources. A file whose header does not parse, whose key
differs or whose body does not hash to the recorded value is stale or corrupted: it is
rewritten (and numba's cached machine code for it removed) before anything is imported.
Modules are imported from those files, so numba's ``cache=True`` on-disk machine code is
reused by later processes; parameters, gains and tolerances are run-time arguments, so a
changed parameter set compiles nothing.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import re
import stat
import sys
import tempfile
import threading
import warnings
from collections import Counter
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from appell._atomic import atomic_write_text
from appell.errors import CacheError, InvalidInputError
from appell.mechanics import cache

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "JIT_OPTIONS",
    "build_count",
    "call",
    "clear_memory_cache",
    "compile_stats",
    "ensure_module_file",
    "model_module",
    "model_power_source",
    "model_reason",
    "module_key",
    "module_path",
    "power_shipped_key",
    "run_module",
    "verify_module_file",
]

_FORMAT = 2
_HEADER_PREFIX = "# appell-jit "
_HERE = Path(__file__).resolve().parent

_lock = threading.RLock()
_modules: dict[str, ModuleType] = {}
_builds: Counter[str] = Counter()
_warm: set[tuple[str, str]] = set()
_keys: dict[str, str] = {}
_run_keys: dict[tuple[str, str, str], str] = {}
_reasons: dict[type, str | None] = {}
_run_names: dict[tuple[Any, ...], str] = {}

#: numba options of every generated kernel. ``fastmath={"contract"}`` lets LLVM fuse a
#: multiply and an add into one FMA instruction (one rounding instead of two) and nothing
#: else of fast-math (no reassociation, NaNs and infinities kept): what ``gcc -O3`` does by
#: default (``-ffp-contract=fast``), and 7-9 % of the unicycle's RK4 step.
JIT_OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy", "nogil": True, "fastmath": {"contract"}}

#: added (``_JIT | _INNER``) to the options of a helper that only other kernels call (the
#: solvers' stages, saving, metrics; a model's pieces): no CPython or C wrapper to lower and
#: emit, and no cache entry of its own (the cached code of its callers holds it), which is
#: 0.05-0.2 s of CPU per helper on a first run.
INNER_OPTIONS: dict[str, Any] = {"cache": False, "no_cpython_wrapper": True, "no_cfunc_wrapper": True}

#: added too (``_JIT | _INNER | _ONCE``) to a small helper called from one place that calls
#: the model's rhs (``field``, the adaptive loops' start, fall stop and end): typed in its
#: caller, so no library of its own into which the large rhs is linked and optimised once
#: more (0.5 s of the Whipple bicycle's first DOP853 run). Not ``_finish``: inlined in the
#: RK4 loop it cost 2 % of the step.
ONCE_OPTIONS: dict[str, Any] = {"inline": "always"}

#: added (``_JIT | _NORC``) to the functions of ``Sampled``'s loop around an allocation-free law
#: (:attr:`~appell.simulate.controller.ControllerKernel.allocation_free`; numba compiles the
#: callees with the caller's setting, so the law must create no array): no reference counting.
#: Numba increments and decrements the count of every array argument of a function it does
#: not inline (atomic operations), and cannot prune them across the wrapper's branches: 40 %
#: of a sampled run. The views of ``g`` it hands the inner law stay valid (the caller owns ``g``
#: for the whole run; the inner law, compiled without counting too, takes no reference).
NO_REFCOUNT_OPTIONS: dict[str, Any] = {"_nrt": False}

_OPTION_LINES = (
    f"_JIT = {JIT_OPTIONS!r}\n_JIT_PARALLEL = {JIT_OPTIONS | {'parallel': True}!r}\n_INNER = {INNER_OPTIONS!r}\n"
    f"_ONCE = {ONCE_OPTIONS!r}\n_NORC = {NO_REFCOUNT_OPTIONS!r}\n"
)
_PRELUDE = "import numpy as np\n{namespace}from numba import njit, prange\n\n" + _OPTION_LINES.replace(
    "{", "{{"
).replace("}", "}}")

_MODEL_KERNELS = '''

@njit(**_JIT)
def rhs_checked(x, u, p, out):
    rhs(x, u, p, out)


@njit(**_JIT_PARALLEL)
def rhs_many(X, U, P, OUT):
    """Rhs at many states (rows), in parallel."""
    for k in prange(X.shape[0]):
        i = np.int64(k)
        iu = i if U.shape[0] > 1 else np.int64(0)
        ip = i if P.shape[0] > 1 else np.int64(0)
        rhs(X[i], U[iu], P[ip], OUT[i])
'''


def _cls(model: Model | type[Model]) -> type[Model]:
    return model if isinstance(model, type) else type(model)


def _numba_version() -> str:
    try:
        from importlib.metadata import version

        return version("numba")
    except Exception:  # pragma: no cover
        return "unknown"


def _package_sources() -> bytes:
    # the emitters of appell.codegen and the one pivoting solve write much of the module:
    # their sources key it too
    root = _HERE.parent.parent
    files = [*sorted(_HERE.glob("*.py")), *sorted((root / "codegen").glob("*.py")), root / "mechanics" / "linsolve.py"]
    parts = [p.read_bytes() for p in files]
    return b"\n".join(parts)


def model_reason(model: Model | type[Model]) -> str | None:
    """``None`` when the model's rhs can be compiled, else why not (one line)."""
    cls = _cls(model)
    try:
        return _reasons[cls]
    except (KeyError, TypeError):  # TypeError: not a class (its reason is computed below)
        pass
    reason = _model_reason(cls)
    if isinstance(cls, type):  # numba's presence and a class's layout do not change in a process
        _reasons[cls] = reason
    return reason


def _model_reason(cls: Any) -> str | None:
    from appell.models.base import Model

    if importlib.util.find_spec("numba") is None:
        return "numba is not installed"
    if not (isinstance(cls, type) and issubclass(cls, Model)):
        return f"{cls.__name__} is not an appell Model"
    if _own_rhs_source(cls):
        return None
    if cls._assemble is not Model._assemble:
        return f"{cls.__name__} overrides the state layout (_assemble) and supplies no rhs_kernel_source"
    if len(cls.sigma_names) == 0:
        return f"{cls.__name__} has no pseudo-velocities"
    return None


def _own_rhs_source(cls: type[Model]) -> bool:
    from appell.models.base import Model

    own = getattr(cls.rhs_kernel_source, "__func__", None)
    return own is not getattr(Model.rhs_kernel_source, "__func__", None)


def module_key(model: Model | type[Model]) -> str:
    """Key of the model module of a model class or instance."""
    cls = _cls(model)
    memo = f"{cls.__module__}.{cls.__qualname__}"
    key = _keys.get(memo)
    if key is None:
        key = cache.digest(
            "appell-jit",
            str(_FORMAT),
            cls.cache_key(),
            _package_sources(),
            _tier(),
            _numba_version(),
            f"{sys.version_info[0]}.{sys.version_info[1]}",
        )
        _keys[memo] = key
    return key


def _tier() -> str:
    from appell.simulate.jit.ctier import tier

    return tier()


def _module_name(cls: type[Model]) -> str:
    return f"appell_jit_{cls.__name__.lower()}_{module_key(cls)[:20]}"


def _jit_dir() -> Path:
    return cache.cache_dir() / "jit"


def module_path(model: Model | type[Model]) -> Path:
    """Path of the model module file of a model (class or instance)."""
    return _jit_dir() / f"{_module_name(_cls(model))}.py"


def verify_module_file(path: Path, key: str) -> bool:
    """True when ``path`` holds a module written for ``key`` whose body hashes as recorded.

    Parameters
    ----------
    path : Path
        The module file.
    key : str
        The key it must have been written for (:func:`module_key`).
    """
    try:
        raw = path.read_bytes()
    except OSError:
        return False
    newline = raw.find(b"\n")
    if newline < 0 or not raw.startswith(_HEADER_PREFIX.encode()):
        return False
    try:
        header = json.loads(raw[len(_HEADER_PREFIX) : newline])
    except (ValueError, UnicodeDecodeError):
        return False
    body = raw[newline + 1 :]
    return (
        isinstance(header, dict)
        and header.get("format") == _FORMAT
        and header.get("key") == key
        and header.get("sha256") == hashlib.sha256(body).hexdigest()
    )


def _purge_numba_cache(path: Path) -> None:
    """Remove numba's cached machine code of a module file (index and object files)."""
    pycache = path.parent / "__pycache__"
    if not pycache.is_dir():
        return
    for entry in pycache.glob(f"{path.stem}.*"):
        try:
            entry.unlink()
        except OSError:
            pass


def _write(path: Path, key: str, body: str, owner: str) -> None:
    header = json.dumps(
        {"format": _FORMAT, "key": key, "sha256": hashlib.sha256(body.encode()).hexdigest(), "model": owner}
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    _purge_numba_cache(path)
    # private to the user (as mkstemp made it): the module is imported (see _owned_private_file)
    atomic_write_text(path, _HEADER_PREFIX + header + "\n" + body, permissions=0o600)
    _builds[owner] += 1


def _ensure(path: Path, key: str, make_body: Any, owner: str) -> Path:
    with _lock:
        if verify_module_file(path, key):
            return path
        body = make_body()
        try:
            _write(path, key, body, owner)
            return path
        except OSError:  # a read-only cache directory: a private per-user temporary one
            alt = private_fallback_dir() / path.name
            _say_where_compiled_code_goes(path.parent, alt.parent)
            if not (verify_module_file(alt, key) and _owned_private_file(alt)):
                alt.unlink(missing_ok=True)
                _write(alt, key, body, owner)
            return alt


_told: set[str] = set()


def _say_where_compiled_code_goes(wanted: Path, used: Path) -> None:
    """One line per process (logger ``appell``): the cache cannot be written, code goes to ``used``."""
    if str(used) in _told:
        return
    _told.add(str(used))
    import logging

    logging.getLogger("appell").warning(
        "appell: the cache directory %s cannot be written; compiled code goes to %s (kept until the system "
        "clears it; set APPELL_CACHE_DIR to a writable directory to keep it). The derivations of the shipped "
        "models come with the package.",
        wanted,
        used,
    )


def private_fallback_dir() -> Path:
    """The directory for compiled modules when the cache directory cannot be written.

    ``<temp>/appell-jit-<uid>``, created with mode 0700; on every use it must be a real
    directory (not a symbolic link) owned by the current user and closed to others, since
    the modules in it are imported and run: another local user could otherwise plant one.

    Raises
    ------
    CacheError
        When the directory exists but is not private to this user (it is then never used).
    """
    uid = os.getuid() if hasattr(os, "getuid") else 0
    path = Path(tempfile.gettempdir()) / f"appell-jit-{uid}"
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    info = os.lstat(path)
    if stat.S_ISLNK(info.st_mode) or not stat.S_ISDIR(info.st_mode):
        problem = "is not a directory (a symbolic link or a file)"
    elif hasattr(os, "getuid") and info.st_uid != uid:
        problem = f"belongs to user id {info.st_uid}, not to you ({uid})"
    elif info.st_mode & 0o077:
        problem = f"is open to other users (mode {stat.S_IMODE(info.st_mode):o})"
    else:
        return path
    raise CacheError(
        f"{path} {problem}, so appell will not import compiled modules from it; the cache directory "
        f"{cache.cache_dir()} cannot be written: set APPELL_CACHE_DIR to a writable directory of yours."
    )


def _owned_private_file(path: Path) -> bool:
    """A regular file owned by this user that no one else can write (checked before importing)."""
    try:
        info = os.lstat(path)
    except OSError:
        return False
    mine = not hasattr(os, "getuid") or info.st_uid == os.getuid()
    return stat.S_ISREG(info.st_mode) and mine and not info.st_mode & 0o022


def _prelude() -> str:
    from appell.mechanics._runtime import namespace_source  # the same lines, without importing sympy

    return _PRELUDE.format(namespace=namespace_source(True))


_HELPER_DECORATOR = re.compile(r"^@njit\(\*\*_JIT\)\n(?=def _)", re.MULTILINE)


def _inner_helpers(source: str) -> str:
    """The model's private kernels (``def _name``: its pieces, LU solves) as helpers (``_INNER``)."""
    return _HELPER_DECORATOR.sub("@njit(**(_JIT | _INNER))\n", source)


_power_emitter: list[str] = []


def power_shipped_key(cls: type[Model]) -> str:
    """Portable key of a model's shipped input-power kernel (:mod:`appell.mechanics.shipped`, kind ``"pow"``).

    The model's :func:`~appell.models.parts.derivation.shipped_key` with the fingerprint of
    the emitter that wrote it (:func:`appell.codegen.emit.power_source` and its parser).

    Parameters
    ----------
    cls : type
        The model class.
    """
    from appell.codegen import emit
    from appell.models.parts.derivation import shipped_key, source_fingerprint

    if not _power_emitter:
        here = Path(emit.__file__)
        _power_emitter.append(source_fingerprint([here, here.with_name("parse.py")]))
    return cache.digest("appell-power", str(_FORMAT), shipped_key(cls), _power_emitter[0])


def model_power_source(cls: type[Model]) -> tuple[str, bool]:
    """:func:`~appell.codegen.emit.power_source` of a model, the shipped one when there is one.

    A built-in model's input-power kernel ships with its derivation, so writing its model
    module on a first run imports no sympy (0.3-0.5 s of CPU); any other model derives it.

    Parameters
    ----------
    cls : type
        The model class.
    """
    from appell.codegen.emit import power_source
    from appell.mechanics import shipped

    try:
        entry = shipped.load_pickle(power_shipped_key(cls), "pow")
    except Exception:  # a class without source files: nothing shipped
        entry = None
    if isinstance(entry, tuple) and len(entry) == 2 and isinstance(entry[0], str) and isinstance(entry[1], bool):
        return entry
    return power_source(cls)


#: The C tier's lines of a model module (:mod:`appell.simulate.jit.ctier`): the C kernels
#: bound as ``rhs`` / ``power_coeffs`` when their library loads, else the numba ones.
_C_TIER_LINES = """

from numba import types as _nbt
from appell.simulate.jit.ctier import load as _load_c
from appell.simulate.jit.intrinsics import data_pointer as _ptr

_C_SOURCE = r'''{c_source}'''
_c_rhs = _nbt.ExternalFunction("{prefix}_rhs", _nbt.void(_nbt.voidptr, _nbt.voidptr, _nbt.voidptr, _nbt.voidptr))


@njit(**_JIT)
def rhs_c(x, u, p, out):
    _c_rhs(_ptr(x), _ptr(u), _ptr(p), _ptr(out))

{power}
C_TIER = _load_c(__file__, _C_SOURCE)
rhs = rhs_c if C_TIER else rhs_numba
"""

_C_TIER_POWER = """
_c_power = _nbt.ExternalFunction("{prefix}_power_coeffs", _nbt.void(_nbt.voidptr, _nbt.voidptr, _nbt.voidptr))


@njit(**_JIT)
def power_coeffs_c(x, p, out):
    _c_power(_ptr(x), _ptr(p), _ptr(out))

"""


def _c_tier_lines(cls: type[Model], rhs: str, power: str, has_power: bool) -> tuple[str, str, str]:
    """``(rhs, power, lines)``: the numba kernels renamed ``*_numba`` and the C tier's lines, or unchanged.

    Unchanged (numba only) when the tier is off or the source leaves the C dialect.
    """
    from appell.simulate.jit import ctier
    from appell.simulate.jit.ctranslate import Untranslatable, translate_kernels

    if ctier.tier() == "numba":
        return rhs, power, ""
    prefix = ctier.symbol_prefix(_module_name(cls))
    entries = {"rhs": 4} | ({"power_coeffs": 3} if has_power else {})
    try:
        c_source = translate_kernels(rhs + "\n\n" + (power if has_power else ""), entries, prefix)
    except Untranslatable:
        return rhs, power, ""
    if "'''" in c_source or "\\" in c_source:  # pragma: no cover (the translation writes neither)
        return rhs, power, ""
    rhs = re.sub(r"^def rhs\(", "def rhs_numba(", rhs, count=1, flags=re.MULTILINE)
    power_lines = ""
    if has_power:
        power = re.sub(r"^def power_coeffs\(", "def power_coeffs_numba(", power, count=1, flags=re.MULTILINE)
        power_lines = _C_TIER_POWER.format(prefix=prefix)
    lines = _C_TIER_LINES.format(c_source=c_source, prefix=prefix, power=power_lines)
    if has_power:
        lines += "power_coeffs = power_coeffs_c if C_TIER else power_coeffs_numba\n"
    return rhs, power, lines


def _model_body(cls: type[Model]) -> str:
    from appell.codegen.emit import allocates

    rhs, variant = _inner_helpers(cls.rhs_kernel_source()), cls.rhs_kernel_variant()
    power, has_power = model_power_source(cls)
    rhs, power, c_lines = _c_tier_lines(cls, rhs, power, has_power)
    return "".join(
        [
            f'"""numba kernels of {cls.__name__} written by appell.simulate.jit (rewritten when stale)."""\n',
            "# ruff: noqa\n",
            _prelude(),
            f"N_STATES = {len(cls.state_names)}\nN_SIGMA = {len(cls.sigma_names)}\n",
            f"N_INPUTS = {len(cls.input_names)}\nN_PARAMS = {len(cls.parameters)}\n",
            f"SOLVE_VARIANT = {variant!r}\nHAS_POWER = {has_power!r}\n\n\n",
            rhs,
            "\n\n",
            power,
            c_lines if c_lines else "\nC_TIER = False\n",
            # whether the bound rhs creates no array (a caller compiled without counting may call it)
            f"RHS_ALLOCATION_FREE = C_TIER or {not allocates(rhs)!r}\n",
            _MODEL_KERNELS,
        ]
    )


def ensure_module_file(model: Model | type[Model]) -> Path:
    """Write the model module file of ``model`` unless a valid one exists; its path.

    A missing, stale (other key) or corrupted (hash mismatch) file is rebuilt, its numba
    machine-code cache removed, and the rebuild counted (:func:`build_count`). When the
    cache directory cannot be written, a per-user directory under the system's temporary
    directory is used instead.
    """
    cls = _cls(model)
    return _ensure(module_path(cls), module_key(cls), lambda: _model_body(cls), cls.__name__)


def build_count(model: Model | type[Model]) -> int:
    """How many times this process has (re)written module files of ``model``'s class."""
    return _builds[_cls(model).__name__]


def clear_memory_cache() -> None:
    """Forget the modules loaded by this process (the files and numba's cache stay)."""
    with _lock:
        _modules.clear()


def _import(name: str, path: Path) -> ModuleType:
    mod = sys.modules.get(name)
    if mod is None or getattr(mod, "__file__", None) != str(path):
        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:  # pragma: no cover
            raise ImportError(f"cannot import the compiled module {path}")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException:
            sys.modules.pop(name, None)
            raise
    _modules[name] = mod
    return mod


def model_module(model: Model | type[Model]) -> ModuleType:
    """The compiled model module of a model class or instance (built and imported on first use).

    Raises
    ------
    InvalidInputError
        When the model cannot be compiled (see :func:`model_reason`).
    """
    cls = _cls(model)
    name = _module_name(cls)
    with _lock:
        mod = _modules.get(name)
        if mod is not None:
            return mod
        reason = model_reason(cls)
        if reason is not None:
            raise InvalidInputError(f"cannot compile {cls.__name__}: {reason}.")
        return _import(name, ensure_module_file(cls))


def run_module(
    model: Model | type[Model], solver_source: str, solver_name: str, control_source: str, control_tag: str
) -> ModuleType:
    """The run module of a model with one solver kernel and one controller kernel.

    Parameters
    ----------
    model : Model or type
        The model (its model module is built or loaded first).
    solver_source : str
        Numba source defining ``solver_core`` (see :mod:`appell.simulate.solvers.base`).
    solver_name, control_tag : str
        Readable parts of the module name.
    control_source : str
        Numba source defining ``control(t, x, p, g, u)`` (see :mod:`appell.control.base`).
    """
    from appell.simulate.events import FALL_KERNEL
    from appell.simulate.solvers.base import BATCH_KERNEL, FIELD_KERNELS, METRICS_KERNEL

    cls = _cls(model)
    fast = (cls, solver_source, solver_name, control_source, control_tag)
    known = _run_names.get(fast)
    if known is not None:  # the loaded module by name: a cleared or healed one is looked up again
        mod = _modules.get(known)
        if mod is not None:
            return mod
    base = model_module(cls)
    memo = (base.__name__, solver_source, control_source)
    key = _run_keys.get(memo)
    if key is None:  # hashing the sources costs ~40 us a call: once per process
        shared = (FALL_KERNEL, METRICS_KERNEL, FIELD_KERNELS, BATCH_KERNEL, _PRELUDE)
        key = _run_keys[memo] = cache.digest(
            "appell-run", str(_FORMAT), module_key(cls), solver_source, control_source, *shared
        )
    tag = "".join(c if c.isalnum() else "_" for c in f"{solver_name}_{control_tag}").lower()
    name = f"appell_run_{cls.__name__.lower()}_{tag}_{key[:16]}"
    _run_names[fast] = name
    with _lock:
        mod = _modules.get(name)
        if mod is not None:
            return mod

        def body() -> str:
            return "".join(
                [
                    f'"""{solver_name} with controller {control_tag} for {cls.__name__} '
                    '(written by appell.simulate.jit; rewritten when stale)."""\n',
                    "# ruff: noqa\n",
                    _prelude(),
                    f"from {base.__name__} import rhs, power_coeffs, N_STATES, N_SIGMA, N_INPUTS, N_PARAMS, "
                    "RHS_ALLOCATION_FREE\n",
                    "_NORC_RHS = _NORC if RHS_ALLOCATION_FREE else {}  # laws calling the rhs\n\n",
                    "HOLD_INPUT = False  # a controller that holds its input over each step sets it True\n\n\n",
                    control_source,
                    "\n\n",
                    FALL_KERNEL,
                    METRICS_KERNEL,
                    FIELD_KERNELS,
                    "\n\n",
                    solver_source,
                    "\n\n",
                    BATCH_KERNEL,
                ]
            )

        path = _ensure(_jit_dir() / f"{name}.py", key, body, cls.__name__)
        return _import(name, path)


def call(mod: ModuleType, fname: str, *args: Any) -> Any:
    """Call a kernel; its first call (numba compile or cache load) filters numba's warnings.

    A first call that fails inside numba's cache machinery (a truncated or swapped
    ``*.nbi``/``*.nbc`` file: an unpickling error, a wrong-signature ``TypeError``, ...) is
    taken for a damaged machine-code cache: the cache files of the module and of the
    model module it imports are removed, both modules imported afresh (so the kernels are
    compiled again), the call is retried once, and one line says so (``logging``, logger
    ``appell``).

    Parameters
    ----------
    mod : module
        A compiled model or run module (:func:`model_module`, :func:`run_module`).
    fname : str
        Name of the kernel in it.
    *args
        The kernel's arguments.
    """
    fn = getattr(mod, fname)
    tag = (mod.__name__, fname)
    if tag in _warm:
        return fn(*args)
    from numba.core.errors import NumbaWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaWarning)
        try:
            out = fn(*args)
        except (KeyboardInterrupt, InvalidInputError):
            raise
        except Exception as exc:
            if not _damaged_cache(mod):
                raise
            _heal(mod, exc)
            out = getattr(mod, fname)(*args)
    _warm.add(tag)
    return out


def _cache_files(mod: ModuleType) -> list[Path]:
    """Numba's index and machine-code files of a module and of the modules it imports from."""
    out: list[Path] = []
    for m in _related_modules(mod):
        path = Path(getattr(m, "__file__", "") or "")
        pycache = path.parent / "__pycache__"
        if path.name and pycache.is_dir():
            out += [p for p in pycache.glob(f"{path.stem}.*") if p.suffix in (".nbi", ".nbc")]
    return out


def _related_modules(mod: ModuleType) -> list[ModuleType]:
    names = [mod.__name__] + [str(m.__module__) for m in vars(mod).values() if hasattr(m, "py_func")]
    seen: list[ModuleType] = []
    for name in dict.fromkeys(names):
        m = sys.modules.get(name)
        if m is not None and str(getattr(m, "__file__", "")).startswith(str(_jit_root(mod))):
            seen.append(m)
    return seen


def _jit_root(mod: ModuleType) -> Path:
    return Path(getattr(mod, "__file__", "") or ".").parent


def _damaged_cache(mod: ModuleType) -> bool:
    """Whether the module has numba cache files (a failure may then come from them)."""
    return bool(_cache_files(mod))


def _heal(mod: ModuleType, exc: BaseException) -> None:
    """Purge the numba cache of ``mod`` (and its model module) and re-import them in place."""
    import logging

    related = _related_modules(mod)
    for m in related:
        _purge_numba_cache(Path(m.__file__ or ""))
    logging.getLogger("appell").warning(
        "appell: the compiled-code cache of %s was damaged (%s: %s); it was removed and the kernels recompiled.",
        mod.__name__,
        type(exc).__name__,
        str(exc).splitlines()[0][:120] if str(exc) else "",
    )
    # model module first: the run module imports its rhs
    for m in sorted(related, key=lambda m: m is mod):
        spec = importlib.util.spec_from_file_location(m.__name__, m.__file__ or "")
        if spec is None or spec.loader is None:  # pragma: no cover
            raise exc
        fresh = importlib.util.module_from_spec(spec)
        sys.modules[m.__name__] = fresh
        spec.loader.exec_module(fresh)
        m.__dict__.update(fresh.__dict__)  # callers that hold the old module see the new kernels
        sys.modules[m.__name__] = m
        _warm.difference_update({t for t in _warm if t[0] == m.__name__})


def compile_stats(model: Model | type[Model]) -> dict[str, dict[str, int]]:
    """Per kernel of the model's loaded modules: compiled signatures and numba cache hits / misses."""
    cls = _cls(model)
    prefixes = (f"appell_jit_{cls.__name__.lower()}_", f"appell_run_{cls.__name__.lower()}_")
    out: dict[str, dict[str, int]] = {}
    for name, mod in sorted(_modules.items()):
        if not name.startswith(prefixes):
            continue
        for fname in ("rhs", "rhs_checked", "rhs_many", "solver_core", "solve_batch"):
            disp = getattr(mod, fname, None)
            if disp is None or not hasattr(disp, "stats"):
                continue
            stats = disp.stats
            out[f"{name}.{fname}"] = {
                "signatures": len(disp.signatures),
                "cache_hits": int(sum(stats.cache_hits.values())),
                "cache_misses": int(sum(stats.cache_misses.values())),
            }
    return out
