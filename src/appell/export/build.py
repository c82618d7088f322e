"""Software in the loop: the exported C built into a shared library and run as a controller.

:func:`load_c` compiles ``appell_controller.c`` of an export folder with the system C compiler
(``$CC``, else ``cc``/``gcc``; ``-std=c99 -O2 -fPIC -ffp-contract=off``: no fused
multiply-adds, so the C rounds as NumPy does) into a shared library cached by the hash of the
two sources, and wraps it as a :class:`CController`. :func:`~appell.simulate.simulate` runs it
on the reference solver as a law with a held input (one C call per step, at the step's start:
with ``dt`` the sample period, exactly what the board does), so it needs ``method="rk4"``.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._atomic import atomic_path, atomic_write_text
from appell._cc import find_compiler
from appell.errors import InvalidInputError
from appell.export.c import HEADER, SOURCE, source_digest
from appell.mechanics import cache
from appell.simulate.controller import Controller

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["CFLAGS", "CController", "compile_library", "find_compiler", "load_c"]

#: Flags of the software-in-the-loop build (``-ffp-contract=off``: the C rounds as NumPy does).
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off")

#: A C file compiled beside the export: the size of its state struct, for ctypes.
_SHIM = f"""#include <stdint.h>
#include "{HEADER}"
int64_t appell_sil_state_size(void);
int64_t appell_sil_state_size(void) {{ return (int64_t)sizeof(appell_control_state); }}
"""

_libraries: dict[str, ctypes.CDLL] = {}


def _check_folder(folder: Path) -> None:
    if not folder.is_dir():
        raise InvalidInputError(
            f"export folder {str(folder)!r} is not a folder; give the folder appell export c wrote "
            f"({HEADER}, {SOURCE})."
        )
    for name in (HEADER, SOURCE):
        if not (folder / name).is_file():
            raise InvalidInputError(f"export folder {str(folder)!r} has no {name}; run appell export c into it first.")


def compile_library(folder: str | os.PathLike[str]) -> Path:
    """The shared library of an export folder, built once per content (cached by the sources' hash).

    Parameters
    ----------
    folder : str or Path
        A folder :func:`~appell.export.export_c` wrote.

    Returns
    -------
    Path
        The library in appell's cache (``$APPELL_CACHE_DIR/export``; in a temporary folder when
        the cache cannot be written).

    Raises
    ------
    InvalidInputError
        No such folder or files, no compiler, or a compiler error (its first line).
    """
    folder = Path(folder)
    _check_folder(folder)
    compiler = find_compiler()
    key = cache.digest("appell-export-c", source_digest(folder), " ".join(CFLAGS), _SHIM, compiler)
    target_dir = cache.cache_dir() / "export"
    target = target_dir / f"appell_controller_{key[:24]}.so"
    if target.is_file():
        return target
    try:
        target_dir.mkdir(parents=True, exist_ok=True)
        build = target_dir / f"build_{key[:24]}_{os.getpid()}"
        build.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only cache: build in a private temporary folder, not cached
        target_dir = Path(tempfile.mkdtemp(prefix="appell-export-"))
        target = target_dir / target.name
        build = target_dir / "build"
        build.mkdir()
    try:
        for name in (HEADER, SOURCE):
            atomic_write_text(build / name, (folder / name).read_text())
        atomic_write_text(build / "appell_sil.c", _SHIM)
        with atomic_path(target, suffix=".so", permissions=0o700) as tmp:
            cmd = [compiler, *CFLAGS, "-o", str(tmp), str(build / SOURCE), str(build / "appell_sil.c"), "-lm"]
            done = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                lines = done.stderr.strip().splitlines() or ["(no message)"]
                first = next((ln for ln in lines if "error" in ln), lines[0])
                raise InvalidInputError(f"the C compiler failed on {str(folder / SOURCE)!r}: {first}")
    finally:
        shutil.rmtree(build, ignore_errors=True)
    return target


def load_c(folder: str | os.PathLike[str], readings: Any = None) -> CController:
    """The exported C of ``folder`` built and wrapped as a controller for :func:`~appell.simulate.simulate`.

    Parameters
    ----------
    folder : str or Path
        A folder :func:`~appell.export.export_c` (or ``appell export c``) wrote.
    readings : SimulatedReadings, optional
        For an export with an estimator (its ``y`` is the sensors' readings): the sensors that
        produce them from the simulated true state each sample
        (:func:`appell.export.simulated_readings` of the same loop: the readings of the
        compiled Python run). Required for such an export, refused for one without.

    Returns
    -------
    CController
        A held-input law: one call of ``appell_control_step`` per fixed step (``method="rk4"``).
    """
    path = compile_library(folder)
    lib = _libraries.get(str(path))
    if lib is None:
        lib = ctypes.CDLL(str(path))
        lib.appell_control_init.argtypes = [ctypes.c_void_p]
        lib.appell_control_init.restype = None
        # addresses as plain integers: no ctypes pointer object built per call
        lib.appell_control_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p, ctypes.c_void_p]
        lib.appell_control_step.restype = None
        lib.appell_sil_state_size.argtypes = []
        lib.appell_sil_state_size.restype = ctypes.c_int64
        if hasattr(lib, "appell_control_set_initial_state"):
            lib.appell_control_set_initial_state.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
            lib.appell_control_set_initial_state.restype = None
        _libraries[str(path)] = lib
    header = (Path(folder) / HEADER).read_text()
    sizes = {}
    for key in ("APPELL_N_Y", "APPELL_N_U"):
        line = next((ln for ln in header.splitlines() if ln.startswith(f"#define {key} ")), None)
        if line is None:
            raise InvalidInputError(f"{str(Path(folder) / HEADER)!r} does not define {key}; export it again.")
        sizes[key] = int(line.split()[2])
    rows = [ln.split() for ln in header.splitlines() if ln.startswith("#define APPELL_")]
    defines = {r[1]: r[2] for r in rows if len(r) >= 3}
    estimating = "APPELL_HAS_ESTIMATOR" in defines
    if estimating and readings is None:
        raise InvalidInputError(
            f"the C controller of {str(folder)!r} has an estimator: it reads the sensors (y[{sizes['APPELL_N_Y']}]), "
            "not the state; give load_c(folder, readings=appell.export.simulated_readings(model, controller))."
        )
    if readings is not None and not estimating:
        raise InvalidInputError(
            f"readings= given, but the C controller of {str(folder)!r} has no estimator (it reads the state); "
            "give load_c(folder) alone."
        )
    if estimating:
        return CController(
            lib,
            sizes["APPELL_N_Y"],
            sizes["APPELL_N_U"],
            str(Path(folder)),
            n_states=int(defines["APPELL_N_STATES"]),
            readings=readings,
            rate_hz=float(defines["APPELL_SAMPLE_RATE_HZ"]),
        )
    return CController(lib, sizes["APPELL_N_Y"], sizes["APPELL_N_U"], str(Path(folder)))


class CController(Controller):
    """An exported C controller in the loop: ``appell_control_step`` once per step, input held.

    Made by :func:`load_c`. :meth:`bind` returns a fresh controller with its own state
    (``appell_control_init``), so every run starts as the board does. The input is held over
    each fixed step (:attr:`hold_input`): run it with ``method="rk4"`` and ``dt`` the sample
    period. Calls at a time already stepped (the solver recomputing the saved inputs after the
    run) return the command of that step without stepping the C code again.

    Parameters
    ----------
    library : ctypes.CDLL
        The built library.
    n_y, n_u : int
        Lengths of ``y`` and ``u``.
    folder : str
        The export folder (for :meth:`describe`).
    n_states : int, optional
        With an estimator: the model's number of states (``y`` is then the readings).
    readings : SimulatedReadings, optional
        With an estimator: the sensors that read the true state at each sample.
    rate_hz : float, optional
        With an estimator: the sample rate (a new sample's readings when ``k = floor(t rate)`` grows).
    """

    name = "CController"
    hold_input = True

    def __init__(
        self,
        library: ctypes.CDLL,
        n_y: int,
        n_u: int,
        folder: str,
        n_states: int | None = None,
        readings: Any = None,
        rate_hz: float = 0.0,
    ) -> None:
        self.library = library
        self.n_y = n_y
        self.n_u = n_u
        self.folder = folder
        self.n_states = n_y if n_states is None else int(n_states)
        self.readings = None if readings is None else readings.fresh()
        self.rate_hz = float(rate_hz)
        self._state = ctypes.create_string_buffer(int(library.appell_sil_state_size()))
        self._log: dict[float, np.ndarray] = {}
        self._last = -1
        self._held = np.zeros(n_u)
        self._y = np.zeros(n_y)
        self.reset()

    def reset(self) -> None:
        """Start again: ``appell_control_init`` on the state, the record of steps cleared."""
        self.library.appell_control_init(self._state)
        self._log.clear()

    def bind(self, model: Model) -> CController:
        """A fresh controller (its own initialised state) for ``model``, sizes checked."""
        if model.n_states != self.n_states or model.n_inputs != self.n_u:
            raise InvalidInputError(
                f"the C controller of {self.folder!r} is for {self.n_states} states and gives u[{self.n_u}]; "
                f"{type(model).__name__} has {model.n_states} states and {model.n_inputs} inputs: export it for "
                "this model."
            )
        return CController(self.library, self.n_y, self.n_u, self.folder, self.n_states, self.readings, self.rate_hz)

    def step(self, t: float, y: Any) -> np.ndarray:
        """One call of ``appell_control_step`` (advances the C state).

        Parameters
        ----------
        t : float
            Time (s).
        y : array_like, shape (n_y,)
            What the law sees (the state, in the model's order and units).
        """
        yv = np.ascontiguousarray(y, dtype=float).reshape(-1)
        if yv.shape != (self.n_y,):
            raise InvalidInputError(f"y has shape {yv.shape}; the C controller takes ({self.n_y},).")
        u = np.zeros(self.n_u)
        self.library.appell_control_step(self._state, float(t), yv.ctypes.data, u.ctypes.data)
        return u

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The command at time ``t`` (s) and state ``x``: one C step, or the one already taken at ``t``.

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units.
        """
        known = self._log.get(float(t))
        if known is not None:
            return known.copy()
        if self.readings is None:
            u = self.step(t, x)
        else:  # the sensors read the true state at each new sample; the C filter reads them
            u = self.step(t, self._read(t, x))
            self._held = u.copy()
        self._log[float(t)] = u
        return u.copy()

    def _read(self, t: float, x: np.ndarray) -> np.ndarray:
        """The readings at ``t``: a new sample's (from the true ``x``), else the last (the C ignores them)."""
        assert self.readings is not None
        if t == 0.0:  # a run starts: the loop resets, the filter starts at the true state (as appell's)
            self.readings = self.readings.fresh()
            self._last = -1
            self._held = np.zeros(self.n_u)
            x0 = np.ascontiguousarray(x, dtype=float)
            self.library.appell_control_set_initial_state(self._state, x0.ctypes.data)
        k = int(np.floor(t * self.rate_hz + 1e-6))
        if k > self._last:
            self._y = self.readings.read(k / self.rate_hz, k, x, self._held)
            self._last = k
        return self._y

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs for the state(s) ``x`` at ``t = 0`` from a fresh state each (a stateless law's value)."""
        if self.readings is not None:
            raise InvalidInputError(
                f"the C controller of {self.folder!r} has an estimator: it has no value at a state alone (it reads "
                "the sensors over a run); run it with simulate, or call step(t, y) with the readings."
            )
        X = np.asarray(x, dtype=float)
        rows = X.reshape(-1, X.shape[-1])
        out = np.empty((rows.shape[0], self.n_u))
        state = ctypes.create_string_buffer(len(self._state.raw))
        for i, row in enumerate(rows):
            self.library.appell_control_init(state)
            yv = np.ascontiguousarray(row)
            u = np.zeros(self.n_u)
            self.library.appell_control_step(state, 0.0, yv.ctypes.data, u.ctypes.data)
            out[i] = u
        return out.reshape(X.shape[:-1] + (self.n_u,))

    def compiled_reason(self) -> str:
        """Why it runs on the reference solver: each step calls the C library through ctypes."""
        return f"the exported C controller of {self.folder!r} runs through ctypes, one call per step"

    def describe(self) -> str:
        """One-line description."""
        return f"CController({self.folder!r})"
