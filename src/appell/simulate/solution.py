"""The results of simulations: one run (:class:`Solution`) and many (:class:`BatchResult`).

A :class:`Solution` holds the saved times, states and inputs of one run with its status
and how it ended, reads columns by name (states, inputs, the model's derived columns) and
saves itself as CSV or ``.npz``. A :class:`BatchResult` holds one row per run of a batch:
status, final state, peaks and the input work tracked inside the kernels, and computes the
model's summary metrics (:meth:`BatchResult.metrics`) from the model's declarations
(``model.reported_states()``, ``model.derived_columns``), never from state names.
"""

from __future__ import annotations

import csv
import json
import math
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._atomic import atomic_open
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "FELL",
    "FINISHED",
    "NON_FINITE",
    "STATUS_NAMES",
    "BatchResult",
    "DeclaredColumns",
    "GatheredColumns",
    "LazyColumns",
    "Solution",
]

FINISHED = "finished"
FELL = "fell"
NON_FINITE = "non-finite"
#: Status codes of the solvers (index -> status string).
STATUS_NAMES = (FINISHED, FELL, NON_FINITE)


class GatheredColumns(Mapping[str, np.ndarray]):
    """Named columns of a table read at row indices, each gathered on its first read (a run's sample log).

    ``table[j]`` is the column of ``names[j]`` at the table's rows; the run's column is
    ``table[j][rows]`` (a zero-order hold: the sample at or before each save time). A run with
    an estimator logs some 30 columns of which a study reads a few: gathering them all at the
    end of every run costs about a tenth of an EKF run.

    Parameters
    ----------
    names : sequence of str
        The columns' names, one per row of ``table``.
    table : ndarray, shape (len(names), k)
        The columns at the table's rows (a view: a strided gather costs about what a contiguous one does).
    rows : ndarray of int
        The table's row of each saved sample.
    """

    def __init__(self, names: Sequence[str], table: np.ndarray, rows: np.ndarray) -> None:
        self._index = {name: j for j, name in enumerate(names)}
        self._table = table
        self._rows = np.asarray(rows, dtype=np.int64)
        self._done: dict[str, np.ndarray] = {}

    def __getitem__(self, key: str) -> np.ndarray:
        column = self._done.get(key)
        if column is None:
            column = self._done[key] = self._table[self._index[key]][self._rows]
        return column

    def __contains__(self, key: object) -> bool:
        return key in self._index

    def __iter__(self) -> Iterator[str]:
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)


class DeclaredColumns(Mapping[str, np.ndarray]):
    """Columns whose names are known at once and whose values are computed together on the first read.

    Unlike :class:`LazyColumns`, asking whether a name is there computes nothing (the names
    are declared), so a merge of the run's columns stays lazy (a motor's current and voltage).

    Parameters
    ----------
    names : sequence of str
        The columns' names (``compute`` returns these).
    compute : callable
        ``compute() -> {name: column}``, called once, on the first read.
    """

    def __init__(self, names: Sequence[str], compute: Callable[[], Mapping[str, np.ndarray]]) -> None:
        self._names = tuple(names)
        self._compute: Callable[[], Mapping[str, np.ndarray]] | None = compute
        self._values: Mapping[str, np.ndarray] = {}

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._names:
            raise KeyError(key)
        if self._compute is not None:
            self._values, self._compute = dict(self._compute()), None
        return self._values[key]

    def __contains__(self, key: object) -> bool:
        return key in self._names

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


class LazyColumns(Mapping[str, np.ndarray]):
    """Named columns computed on first access (the model's derived columns of a run).

    ``known`` columns are at hand already (e.g. a sampled loop's log): reading one of them, or
    asking whether it is there, computes nothing; they win over computed ones of the same name.

    Parameters
    ----------
    compute : callable
        ``compute() -> {name: column}``, called once, on the first access to a column not known.
    known : mapping of str to ndarray, optional
        The columns at hand already (kept as given: a mapping that gathers its columns on
        their first read, :class:`GatheredColumns`, stays lazy).
    """

    def __init__(
        self, compute: Callable[[], Mapping[str, np.ndarray]], known: Mapping[str, np.ndarray] | None = None
    ) -> None:
        self._compute: Callable[[], Mapping[str, np.ndarray]] | None = compute
        self._values: Mapping[str, np.ndarray] = {}
        self.known: Mapping[str, np.ndarray] = known if known is not None else {}

    def _get(self) -> Mapping[str, np.ndarray]:
        if self._compute is not None:
            self._values = {**dict(self._compute()), **self.known}
            self._compute = None
        return self._values

    def __getitem__(self, key: str) -> np.ndarray:
        if key in self.known:
            return self.known[key]
        return self._get()[key]

    def __contains__(self, key: object) -> bool:
        return key in self.known or key in self._get()

    def __iter__(self) -> Iterator[str]:
        return iter(self._get())

    def __len__(self) -> int:
        return len(self._get())


@dataclass
class Solution:
    """A simulated run.

    Attributes
    ----------
    t : ndarray, shape (K,)
        Saved times (s).
    x : ndarray, shape (K, n)
        States in ``state_names`` order (eq. 54 for the unicycle).
    u : ndarray, shape (K, m)
        Inputs applied at the saved times (eq. 55).
    status : str
        ``"finished"``, ``"fell"`` (the model's fall condition was met) or
        ``"non-finite"`` (the integration produced NaN/inf, data are kept up to the
        last finite step; or it diverged: ``meta["divergence"]`` gives the step and the
        state, see :mod:`appell.simulate.events`).
    message : str
        Human-readable account of how the run ended.
    state_names, input_names : tuple of str
    meta : dict
        Model name and parameters, controller, solver and options; ``meta["derived"]``
        holds the model's derived columns (``model.derived_columns``), computed on first
        access.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: str
    message: str
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """Column by name: a state, an input, or ``t``."""
        if name == "t":
            return self.t
        if name in self.state_names:
            return self.x[:, self.state_names.index(name)]
        if name in self.input_names:
            return self.u[:, self.input_names.index(name)]
        derived = self.meta.get("derived", {})
        if name in derived:
            return np.asarray(derived[name])
        raise KeyError(
            f"{name!r} is not a column of this solution; available: t, "
            f"{', '.join(self.state_names + self.input_names + tuple(derived))}"
        )

    @property
    def columns(self) -> tuple[str, ...]:
        """All column names (``t``, states, inputs)."""
        return ("t", *self.state_names, *self.input_names)

    @property
    def t_final(self) -> float:
        """Last saved time."""
        return float(self.t[-1])

    def table(self) -> np.ndarray:
        """``[t, x, u]`` as one array of shape (K, 1 + n + m)."""
        return np.column_stack([self.t, self.x, self.u])

    def to_csv(self, path: str | Path) -> Path:
        """Write ``t``, states and inputs as CSV with a header row; returns the path.

        Three leading ``#`` lines keep the status, the message and the metadata (JSON), so
        :meth:`load` restores a run that fell as one that fell.
        """
        path = Path(path)
        meta = {k: v for k, v in self.meta.items() if k != "derived"}
        with atomic_open(path, "w", encoding=None, newline="") as fh:  # the encoding load reads
            fh.write(f"# status: {self.status}\n")
            fh.write(f"# message: {self.message}\n")
            fh.write(f"# inputs: {','.join(self.input_names)}\n")
            fh.write(f"# meta: {json.dumps(meta, default=str)}\n")
            writer = csv.writer(fh)
            writer.writerow(self.columns)
            for row in self.table():
                writer.writerow([repr(float(v)) for v in row])
        return path

    def to_npz(self, path: str | Path) -> Path:
        """Write a compressed columnar ``.npz`` (arrays plus JSON metadata)."""
        path = Path(path)
        # numpy appends .npz to a name without it: the file written is that name
        target = path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")
        meta = {k: v for k, v in self.meta.items() if k != "derived"}
        with atomic_open(target, "wb") as fh:
            np.savez_compressed(
                fh,
                t=self.t,
                x=self.x,
                u=self.u,
                status=np.array(self.status),
                message=np.array(self.message),
                state_names=np.array(self.state_names),
                input_names=np.array(self.input_names),
                meta=np.array(json.dumps(meta, default=str)),
            )
        return target

    @classmethod
    def load(cls, path: str | Path) -> Solution:
        """Read a solution written by :meth:`to_npz` or :meth:`to_csv`, checked before it is returned.

        Parameters
        ----------
        path : str or Path
            A ``.npz`` archive or a ``.csv`` file.

        Returns
        -------
        Solution

        Raises
        ------
        InvalidInputError
            Naming the file and what is wrong with it: a missing or unreadable file, a missing
            array, times ``t`` that are empty, not finite or decreasing, ``x``/``u`` whose shape
            is not ``(len(t), len(state_names))`` / ``(len(t), len(input_names))``, a run that
            lacks a state of the registered model its metadata names, metadata that is not a
            JSON object, ``params`` that are not a mapping of that model's parameters to
            numbers in range, or an unknown status. A model that is not registered in this
            process (a user's own) is not checked against, so its runs still load.
        """
        path = Path(path)
        if not path.exists():
            raise InvalidInputError(f"solution file {str(path)!r} does not exist.")
        if not path.is_file():
            raise InvalidInputError(f"{str(path)!r} is not a file; give a solution .npz or .csv written by appell.")
        if path.suffix == ".csv":
            try:
                return cls._load_csv(path)
            except UnicodeDecodeError:
                raise InvalidInputError(f"{str(path)!r} is not a text CSV written by Solution.to_csv.") from None
        if not zipfile.is_zipfile(path):  # checked first: numpy keeps a damaged zip's handle open
            raise InvalidInputError(f"{str(path)!r} is not an NPZ archive (truncated or another kind of file).")
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = sorted(k for k in _NPZ_ENTRIES if k not in data.files)
                if not missing:
                    arrays = {key: data[key] for key in ("t", "x", "u", "state_names", "input_names")}
                    status, message, meta_text = str(data["status"]), str(data["message"]), str(data["meta"])
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InvalidInputError(
                f"{str(path)!r} is not a solution file written by Solution.to_npz ({exc})."
            ) from None
        if missing:
            raise InvalidInputError(
                f"{str(path)!r} is not a solution file written by Solution.to_npz (no {', '.join(missing)})."
            )
        try:
            meta = json.loads(meta_text)
        except ValueError as exc:
            raise InvalidInputError(
                f"{str(path)!r}: the metadata 'meta' is not JSON ({exc}); give a run written by Solution.to_npz."
            ) from None
        names = {key: _names(path, key, arrays[key]) for key in ("state_names", "input_names")}
        return _checked(
            path,
            cls(
                t=arrays["t"],
                x=arrays["x"],
                u=arrays["u"],
                status=status,
                message=message,
                state_names=names["state_names"],
                input_names=names["input_names"],
                meta=meta,
            ),
        )

    @classmethod
    def _load_csv(cls, path: Path) -> Solution:
        info: dict[str, str] = {}
        header: list[str] | None = None
        with path.open() as fh:
            for line in fh:
                if line.startswith("#"):
                    key, _, value = line[1:].partition(":")
                    info[key.strip()] = value.strip()
                    continue
                header = next(csv.reader([line]))
                break
        if not header or header[0] != "t":
            raise InvalidInputError(f"{str(path)!r}: not a solution CSV (its first column must be 't').")
        try:
            data = np.loadtxt(path, delimiter=",", comments="#", skiprows=len(info) + 1, ndmin=2)
        except ValueError as exc:
            raise InvalidInputError(f"{str(path)!r}: the CSV data are not all numbers ({exc}).") from None
        if data.shape[0] == 0 or data.shape[1] != len(header):
            raise InvalidInputError(f"{str(path)!r}: expected rows of {len(header)} numbers under the header.")
        try:
            meta = json.loads(info.get("meta", "{}"))
        except ValueError as exc:
            raise InvalidInputError(
                f"{str(path)!r}: the '# meta:' line is not JSON ({exc}); give a run written by Solution.to_csv."
            ) from None
        if not isinstance(meta, dict):
            raise InvalidInputError(
                f"{str(path)!r}: the metadata is a JSON {type(meta).__name__}, not an object "
                "({'model': ..., 'params': {...}}); give a run written by Solution.to_csv."
            )
        names = header[1:]
        input_names = _csv_inputs(info, meta)
        inputs = [n for n in names if n in input_names]
        states = [n for n in names if n not in input_names]
        n_s = len(states)
        return _checked(
            path,
            cls(
                t=data[:, 0],
                x=data[:, 1 : 1 + n_s],
                u=data[:, 1 + n_s :],
                status=info.get("status", "finished"),
                message=info.get("message", "loaded from CSV (status not recorded)"),
                state_names=tuple(states),
                input_names=tuple(inputs),
                meta=meta,
            ),
        )

    def summary(self) -> dict[str, Any]:
        """Final state, peak absolute inputs, status; ``motors`` (which motor saturated when) for a motor run."""
        out = {
            "status": self.status,
            "message": self.message,
            "t_final": self.t_final,
            "final_state": dict(zip(self.state_names, map(float, self.x[-1]))),
            "peak_inputs": dict(zip(self.input_names, map(float, np.max(np.abs(self.u), axis=0))))
            if len(self.u)
            else {},
        }
        if "motors" in self.meta:
            out["motors"] = self.meta["motors"]
        return out


#: The entries of a run's ``.npz`` (:meth:`Solution.to_npz`).
_NPZ_ENTRIES = ("t", "x", "u", "status", "message", "state_names", "input_names", "meta")


def _names(path: Path, key: str, value: np.ndarray) -> tuple[str, ...]:
    """The column names ``key`` of a saved run: a 1-D array of distinct strings."""
    if value.ndim == 1 and value.size == 0:  # no inputs: numpy saves () as an empty float array
        return ()
    if value.ndim != 1 or value.dtype.kind != "U":
        raise InvalidInputError(
            f"{str(path)!r}: {key} must be a 1-D array of names; it is a {value.dtype} array of shape "
            f"{value.shape}. Give a run written by Solution.to_npz."
        )
    return tuple(str(s) for s in value)


def _registered_model(meta: Mapping[str, Any]) -> type[Model] | None:
    """The registered model class a run's metadata names (registry name, else class name); None if none."""
    from appell.models.registry import available_models, model_class

    name = meta.get("model_name")
    if isinstance(name, str) and name in available_models():
        return model_class(name)
    cls_name = meta.get("model")
    if isinstance(cls_name, str):
        for key in available_models():
            try:
                cls = model_class(key)
            except InvalidInputError:  # a registration that does not import: not this run's model
                continue
            if cls.__name__ == cls_name or key == cls_name:
                return cls
    return None


def _checked(path: Path, sol: Solution) -> Solution:
    """``sol`` read from ``path`` once its arrays fit together and its metadata is well typed.

    Times ``t``: a non-empty 1-D array of finite, non-decreasing numbers; states ``x`` of
    shape ``(len(t), len(state_names))``; inputs ``u`` of shape ``(len(t), len(input_names))``;
    ``meta`` a mapping whose ``model`` / ``model_name`` are strings and whose ``params`` map
    names to finite numbers. When the metadata names a registered model, the run must hold
    every state of that model and ``params`` only that model's parameters, each within its
    range. A model that is not registered here (a user's own) is not checked against.

    Raises
    ------
    InvalidInputError
        Naming the file, the array or key, and the shapes or values found.
    """
    where = repr(str(path))
    t, x, u = np.asarray(sol.t), np.asarray(sol.x), np.asarray(sol.u)
    for key, arr in (("t", t), ("x", x), ("u", u)):
        if arr.dtype.kind not in "iuf":
            raise InvalidInputError(
                f"{where}: {key} holds {arr.dtype} values, not real numbers; give a run written by Solution.to_npz."
            )
    if t.ndim != 1 or t.size == 0:
        raise InvalidInputError(f"{where}: t has shape {t.shape}; it must be a non-empty 1-D array of saved times.")
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InvalidInputError(
            f"{where}: t[{k}] = {float(t[k])} is not a finite time; saved times must be finite numbers."
        )
    backwards = np.flatnonzero(np.diff(t) < 0)
    if backwards.size:
        k = int(backwards[0])
        raise InvalidInputError(
            f"{where}: t is not increasing (t[{k}] = {float(t[k]):g} s, then t[{k + 1}] = {float(t[k + 1]):g} s); "
            "saved times must not decrease."
        )
    n_t = t.size
    for key, arr, label, names in (("x", x, "state_names", sol.state_names), ("u", u, "input_names", sol.input_names)):
        if arr.ndim != 2:
            raise InvalidInputError(
                f"{where}: {key} has shape {arr.shape}; it must be 2-D, ({n_t}, {len(names)}): one row per time "
                f"of t, one column per name of {label}."
            )
        if arr.shape[0] != n_t:
            raise InvalidInputError(
                f"{where}: t has {n_t} samples but {key} has {arr.shape[0]} rows (shape {arr.shape}); "
                "t and the arrays must have one row per saved time. The file is damaged."
            )
        if arr.shape[1] != len(names):
            raise InvalidInputError(
                f"{where}: {key} has {arr.shape[1]} columns (shape {arr.shape}) but {label} names {len(names)}; "
                "the file is damaged or was not written by appell."
            )
    columns = ("t", *sol.state_names, *sol.input_names)
    if len(set(columns)) != len(columns):
        twice = sorted({n for n in columns if columns.count(n) > 1})
        raise InvalidInputError(
            f"{where}: the column names repeat {', '.join(twice)}; each of t, the states and the inputs is named once."
        )
    if sol.status not in STATUS_NAMES:
        raise InvalidInputError(
            f"{where}: status {sol.status!r} is not one of {', '.join(STATUS_NAMES)}; the file is damaged."
        )
    if sol.status == FINISHED and x.size and not np.all(np.isfinite(x)):
        # a step that gives NaN/inf ends the run "non-finite": a finished run's states are all finite
        k, j = (int(i[0]) for i in np.nonzero(~np.isfinite(x)))
        raise InvalidInputError(
            f"{where}: the run says status 'finished' but x[{k}, {j}] ({sol.state_names[j]} at t = {float(t[k]):g} s) "
            f"is {float(x[k, j])}; a run that finished has finite states (one that blew up is 'non-finite'): "
            "the file is damaged."
        )
    meta = sol.meta
    if not isinstance(meta, Mapping):
        raise InvalidInputError(
            f"{where}: the metadata is a JSON {type(meta).__name__}, not an object ({{'model': ..., "
            "'params': {...}}); give a run written by Solution.to_npz."
        )
    for key in ("model", "model_name"):
        if key in meta and not isinstance(meta[key], str):
            raise InvalidInputError(
                f"{where}: meta[{key!r}] = {meta[key]!r} is not a model name (a string such as 'unicycle')."
            )
    params = meta.get("params")
    if params is not None and not isinstance(params, Mapping):
        raise InvalidInputError(
            f"{where}: meta['params'] is a {type(params).__name__} ({str(params)[:60]}), not a mapping of "
            "parameter names to values such as {'R': 0.15}."
        )
    for name, value in (params or {}).items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise InvalidInputError(
                f"{where}: meta['params'][{name!r}] = {value!r} is not a finite number; "
                "parameters are numbers in SI units."
            )
    cls = _registered_model(meta)
    if cls is None:
        return sol
    missing = [s for s in cls.state_names if s not in sol.state_names]
    if missing:
        raise InvalidInputError(
            f"{where}: x has {len(sol.state_names)} state columns and lacks {', '.join(missing)} of the "
            f"{len(cls.state_names)} states of its model {cls.name!r}; the file is damaged or belongs to another model."
        )
    known = {p.name: p for p in cls.parameters}
    for name, value in (params or {}).items():
        if name not in known:
            raise InvalidInputError(
                f"{where}: meta['params'] names {name!r}, not a parameter of {cls.name!r} ({', '.join(known)})."
            )
        try:
            known[name].check(value, error=InvalidInputError)
        except InvalidInputError as exc:
            raise InvalidInputError(f"{where}: meta['params']: {str(exc).rstrip('.')}.") from None
    return sol


def _csv_inputs(info: dict[str, str], meta: dict[str, Any]) -> tuple[str, ...]:
    """Input columns of a CSV: its ``# inputs:`` line, else the inputs of its model."""
    if "inputs" in info:
        return tuple(n for n in info["inputs"].split(",") if n)
    try:
        from appell.models.registry import available_models, model_class

        name = meta.get("model_name")
        if isinstance(name, str):
            return tuple(model_class(name).input_names)
        for key in available_models():  # files written before "# inputs:": the model's class name
            cls = model_class(key)
            if cls.__name__ == meta.get("model"):
                return tuple(cls.input_names)
    except Exception:  # an unknown model: every column is a state
        pass
    return ()


@dataclass
class BatchResult:
    """Outcome of :func:`~appell.simulate.simulate_batch`: one row per run.

    Attributes
    ----------
    status_code : ndarray of int8, shape (N,)
        Index into :data:`STATUS_NAMES`: 0 ``"finished"``, 1 ``"fell"`` (the model's fall
        condition, e.g. a lean angle reached ``fall_angle``), 2
        ``"non-finite"`` (NaN/inf, the adaptive solver gave up, or the integration diverged:
        ``meta["divergence"][run]`` gives the step and the state).
    t_end : ndarray, shape (N,)
        Time at which each run ended (s): ``t_final``, the fall time or the last finite step.
    x_final, u_final, xdot_final : ndarray, shapes (N, n), (N, m), (N, n)
        State, input ``k(x)`` and state derivative at ``t_end``.
    peak_abs_x, peak_abs_u : ndarray, shapes (N, n), (N, m)
        Largest ``|x_i|`` and ``|u_j|`` over the integration points (every fixed step; every
        accepted step of an adaptive solver).
    energy_abs, energy_net : ndarray, shape (N,)
        Input work (J). With the power of input ``j``, ``P_j = u_j dP/du_j`` (a motor
        torque times the relative rate it drives),
        ``energy_abs = int sum_j |P_j| dt`` (no regeneration) and
        ``energy_net = int sum_j P_j dt`` (the net work, equal to the change of the total
        energy ``T + V`` for ideal rolling), by the trapezoidal rule over the integration
        points. NaN when the model's input power is not available.
    n_steps, n_rejected, n_fev : ndarray of int64, shape (N,)
        Accepted steps, rejected steps (adaptive) and vector-field evaluations.
    state_names, input_names : tuple of str
    t, x, u : ndarray or None
        With ``save="all"``: saved times ``(N, K)``, states ``(N, K, n)`` and inputs
        ``(N, K, m)``; samples after a run's end are NaN. ``None`` with ``save="final"``.
    n_saved : ndarray of int64 or None
        Number of valid samples of each run (``save="all"``).
    reason_code : ndarray of int8 or None
        Why an adaptive run ended ``"non-finite"``: 1 step size too small, 2 ``max_steps``
        reached (0 otherwise).
    meta : dict
        Model, method, step, tolerances, threads, wall time, parameter and gain arrays.
    model : Model, optional
        The model of the runs (for :meth:`metrics` and :meth:`solution`).
    settle_time : ndarray, shape (N,)
        Settling time of each run (s) when ``simulate_batch(settle=SettleBand(...))`` asked
        for it (:mod:`appell.simulate.settle`); NaN where a run did not settle, did not
        finish, or none was asked for.
    sample_rate_peak : ndarray, shape (N, k), or None
        Largest ``|x_i'|`` of the ``k`` states ``SettleBand.rates`` over the settling
        samples (and each run's last); ``None`` when none was asked for.
    saturated_fraction : ndarray, shape (N, m), or None
        Fraction of the same samples at which each input sat at its
        ``SettleBand.torque_limits`` limit (0 for an input without one); ``None`` when no
        limits were given.
    """

    status_code: np.ndarray
    t_end: np.ndarray
    x_final: np.ndarray
    u_final: np.ndarray
    xdot_final: np.ndarray
    peak_abs_x: np.ndarray
    peak_abs_u: np.ndarray
    energy_abs: np.ndarray
    energy_net: np.ndarray
    n_steps: np.ndarray
    n_rejected: np.ndarray
    n_fev: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    t: np.ndarray | None = None
    x: np.ndarray | None = None
    u: np.ndarray | None = None
    n_saved: np.ndarray | None = None
    reason_code: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    model: Model | None = field(default=None, repr=False, compare=False)
    settle_time: np.ndarray | None = None
    sample_rate_peak: np.ndarray | None = None
    saturated_fraction: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.settle_time is None:
            self.settle_time = np.full(self.status_code.shape[0], math.nan)

    @property
    def n_runs(self) -> int:
        """Number of runs ``N``."""
        return int(self.status_code.shape[0])

    @property
    def status(self) -> np.ndarray:
        """Status strings, shape (N,): ``"finished"``, ``"fell"`` or ``"non-finite"``."""
        return np.asarray(STATUS_NAMES, dtype=object)[self.status_code]

    def counts(self) -> dict[str, int]:
        """Number of runs per status."""
        return {name: int(np.count_nonzero(self.status_code == code)) for code, name in enumerate(STATUS_NAMES)}

    def final_derived(self) -> dict[str, np.ndarray]:
        """The model's derived columns (``model.derived_columns``) at each run's final state.

        Each run uses its own parameter set (``meta["params"]``), so e.g. the unicycle's
        speed ``R phi'`` takes each run's wheel radius.
        """
        model = self.model
        if model is None or not self.n_runs:
            return {}
        P = np.asarray(self.meta.get("params", model.p[None, :]), dtype=float)
        names = [p.name for p in model.parameters]
        out: dict[str, np.ndarray] = {}
        if P.shape[0] == 1:
            groups = [(P[0], np.ones(self.n_runs, dtype=bool))]
        else:
            uniq, inverse = np.unique(P, axis=0, return_inverse=True)
            groups = [(row, inverse.reshape(-1) == k) for k, row in enumerate(uniq)]
        for row, rows in groups:
            same = np.array_equal(row, model.p)
            m = model if same else type(model)(**dict(zip(names, map(float, row))))
            cols = m.derived_columns(self.x_final[rows], self.u_final[rows])
            for key, values in cols.items():
                out.setdefault(key, np.full(self.n_runs, np.nan))[rows] = np.asarray(values, dtype=float)
        return out

    def metrics(self) -> dict[str, np.ndarray]:
        """Summary metrics per run, shape (N,) each.

        ``peak_abs_<state>`` for the model's reported states (``model.reported_states()``,
        e.g. the unicycle's three body angles, rad), ``peak_abs_<input>`` for each input,
        ``final_<column>`` for each derived column of the model at ``t_end`` (e.g.
        ``final_speed`` = ``R phi'`` of Fig. 6(h), ``final_alpha_dot`` of Fig. 7),
        ``motor_energy_abs`` and ``motor_energy_net`` (J, see the class docstring; for
        models with inputs), ``t_end`` (s).
        """
        out: dict[str, np.ndarray] = {}
        reported = self.model.reported_states() if self.model is not None else self.meta.get("reported_states", ())
        for name in reported:
            if name in self.state_names:
                out[f"peak_abs_{name}"] = self.peak_abs_x[:, self.state_names.index(name)]
        for j, name in enumerate(self.input_names):
            out[f"peak_abs_{name}"] = self.peak_abs_u[:, j]
        for key, values in self.final_derived().items():
            out[f"final_{key}"] = values
        if self.input_names:
            out["motor_energy_abs"] = self.energy_abs
            out["motor_energy_net"] = self.energy_net
        out["t_end"] = self.t_end
        return out

    def summary(self) -> dict[str, Any]:
        """Counts per status, wall time and the range of each metric."""
        rows = {}
        for key, values in self.metrics().items():
            v = np.asarray(values, dtype=float)
            finite = v[np.isfinite(v)]
            rows[key] = (
                {"min": float(finite.min()), "max": float(finite.max()), "mean": float(finite.mean())}
                if finite.size
                else {"min": math.nan, "max": math.nan, "mean": math.nan}
            )
        return {
            "n_runs": self.n_runs,
            "counts": self.counts(),
            "wall_time": self.meta.get("wall_time"),
            "metrics": rows,
        }

    def solution(self, i: int) -> Solution:
        """Run ``i`` as a :class:`Solution` (needs ``save="all"``)."""
        if self.t is None or self.x is None or self.u is None or self.n_saved is None:
            raise InvalidInputError(
                "this batch kept final states only; run simulate_batch(..., save='all') to get whole trajectories."
            )
        if not 0 <= i < self.n_runs:
            raise InvalidInputError(f"run index {i} is outside 0..{self.n_runs - 1}.")
        k = int(self.n_saved[i])
        code = int(self.status_code[i])
        meta = {key: v for key, v in self.meta.items() if key not in ("params", "gains", "messages", "divergence")}
        meta["run"] = i
        blown = (self.meta.get("divergence") or {}).get(i)
        if blown is not None:  # how run i blew up (appell.simulate.events.find_divergence)
            meta["divergence"] = blown
        messages = self.meta.get("messages")
        message = messages[i] if messages is not None else STATUS_NAMES[code]
        return Solution(
            self.t[i, :k].copy(),
            self.x[i, :k].copy(),
            self.u[i, :k].copy(),
            STATUS_NAMES[code],
            message,
            self.state_names,
            self.input_names,
            meta,
        )
