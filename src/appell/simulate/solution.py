"""The result of a simulation: times, states, inputs, status, and saving."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from appell.errors import InvalidInputError

__all__ = ["FELL", "FINISHED", "NON_FINITE", "Solution"]

FINISHED = "finished"
FELL = "fell"
NON_FINITE = "non-finite"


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
        ``"finished"``, ``"fell"`` (|theta| or |gamma| reached the limit) or
        ``"non-finite"`` (the integration produced NaN/inf; data are kept up to the
        last finite step).
    message : str
        Human-readable account of how the run ended.
    state_names, input_names : tuple of str
    meta : dict
        Model name and parameters, controller, solver and options.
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
        with path.open("w", newline="") as fh:
            fh.write(f"# status: {self.status}\n")
            fh.write(f"# message: {self.message}\n")
            fh.write(f"# meta: {json.dumps(meta, default=str)}\n")
            writer = csv.writer(fh)
            writer.writerow(self.columns)
            for row in self.table():
                writer.writerow([repr(float(v)) for v in row])
        return path

    def to_npz(self, path: str | Path) -> Path:
        """Write a compressed columnar ``.npz`` (arrays plus JSON metadata)."""
        path = Path(path)
        meta = {k: v for k, v in self.meta.items() if k != "derived"}
        np.savez_compressed(
            path,
            t=self.t,
            x=self.x,
            u=self.u,
            status=np.array(self.status),
            message=np.array(self.message),
            state_names=np.array(self.state_names),
            input_names=np.array(self.input_names),
            meta=np.array(json.dumps(meta, default=str)),
        )
        return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")

    @classmethod
    def load(cls, path: str | Path) -> Solution:
        """Read a solution written by :meth:`to_npz` or :meth:`to_csv`."""
        path = Path(path)
        if not path.exists():
            raise InvalidInputError(f"solution file {str(path)!r} does not exist.")
        if path.suffix == ".csv":
            return cls._load_csv(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                return cls(
                    t=data["t"],
                    x=data["x"],
                    u=data["u"],
                    status=str(data["status"]),
                    message=str(data["message"]),
                    state_names=tuple(str(s) for s in data["state_names"]),
                    input_names=tuple(str(s) for s in data["input_names"]),
                    meta=json.loads(str(data["meta"])),
                )
        except (OSError, KeyError, ValueError) as exc:
            raise InvalidInputError(
                f"{str(path)!r} is not a solution file written by Solution.to_npz ({exc})."
            ) from None

    @classmethod
    def _load_csv(cls, path: Path, input_names: Sequence[str] = ("M_w", "M_b", "M_s")) -> Solution:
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
        except ValueError:
            meta = {}
        names = header[1:]
        inputs = [n for n in names if n in input_names]
        states = [n for n in names if n not in input_names]
        n_s = len(states)
        return cls(
            t=data[:, 0],
            x=data[:, 1 : 1 + n_s],
            u=data[:, 1 + n_s :],
            status=info.get("status", "finished"),
            message=info.get("message", "loaded from CSV (status not recorded)"),
            state_names=tuple(states),
            input_names=tuple(inputs),
            meta=meta if isinstance(meta, dict) else {},
        )

    def summary(self) -> dict[str, Any]:
        """Final state, peak absolute inputs and status."""
        return {
            "status": self.status,
            "message": self.message,
            "t_final": self.t_final,
            "final_state": dict(zip(self.state_names, map(float, self.x[-1]))),
            "peak_inputs": dict(zip(self.input_names, map(float, np.max(np.abs(self.u), axis=0))))
            if len(self.u)
            else {},
        }
