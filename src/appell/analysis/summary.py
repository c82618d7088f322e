"""What ``appell analyze`` and ``appell locus`` show for any model.

Two generic analyses of a steady motion, each with a plain default that works for every
model declaring the protocol (:class:`appell.models.base.Model`) and a slot for a richer,
model-specific version registered by a paper package (for example the seed paper's
labelled pitch/tilt modes and critical speed of eq. 64 for the unicycle):

* :func:`linear_summary` — eigenvalues of the linearization at ``operating_point(**kw)``
  (structural zeros of the cyclic coordinates dropped), labelled by their dominant state,
  stability, controllability rank and, with a controller, the closed loop ``A + B dk/dx``;
* :func:`speed_locus` — the same eigenvalues over a range of speeds, with a figure.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from appell._atomic import atomic_open
from appell.errors import InvalidInputError, InvalidStateError
from appell.models.base import Model
from appell.registry import load_plugins

__all__ = [
    "NEUTRAL",
    "LinearSummary",
    "SpeedLocus",
    "linear_summary",
    "nonzero_eigenvalues",
    "register_analysis",
    "speed_locus",
]

#: Relative tolerance on real parts below which a mode counts as neutral (not growing).
NEUTRAL = 1e-9

_SUMMARIES: dict[str, Callable[..., LinearSummary]] = {}
_LOCI: dict[str, Callable[..., Any]] = {}


def register_analysis(
    model_name: str,
    *,
    summary: Callable[..., LinearSummary] | None = None,
    locus: Callable[..., Any] | None = None,
) -> None:
    """Register a model-specific :func:`linear_summary` or :func:`speed_locus`.

    Parameters
    ----------
    model_name : str
        Registry name of the model.
    summary : callable, optional
        ``summary(model, controller=None, **operating_point) -> LinearSummary``.
    locus : callable, optional
        ``locus(model, v_max, n, **operating_point)`` returning an object with
        ``to_csv(path)``, ``figure()`` and ``headline()`` (like :class:`SpeedLocus`).
    """
    if summary is not None:
        _SUMMARIES[model_name] = summary
    if locus is not None:
        _LOCI[model_name] = locus


def _load_plugins(model: Model) -> None:
    load_plugins(type(model).name)


@dataclass(frozen=True)
class LinearSummary:
    """A printable summary of the linearization at a steady motion.

    Attributes
    ----------
    title : str
        What was linearized (model, operating point, the paper's equation numbers).
    eigenvalues : tuple of (label, complex)
        Eigenvalues with a label (mode name or dominant state).
    quantities : tuple of (name, value, unit)
        Scalars such as a critical speed or a controllability rank.
    notes : tuple of str
        Lines printed after the tables.
    closed_loop : tuple of complex
        Closed-loop eigenvalues when a controller was given.
    """

    title: str
    eigenvalues: tuple[tuple[str, complex], ...]
    quantities: tuple[tuple[str, float, str], ...] = ()
    notes: tuple[str, ...] = ()
    closed_loop: tuple[complex, ...] = ()

    @property
    def stable(self) -> bool:
        """Whether no listed open-loop eigenvalue grows (real parts <= a relative 1e-9: neutral counts)."""
        scale = max([1.0] + [abs(z) for _, z in self.eigenvalues])
        return all(z.real <= NEUTRAL * scale for _, z in self.eigenvalues)

    def quantity(self, name: str) -> float:
        """The value of a listed quantity."""
        for n, v, _ in self.quantities:
            if n == name:
                return v
        raise KeyError(name)


def nonzero_eigenvalues(A: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of ``A`` that are not structural zeros, with their eigenvectors.

    The kinematic rows of cyclic coordinates give exact zero eigenvalues (in Jordan
    chains, which numerically spread to about ``sqrt(eps)``); those below ``tol`` times
    the spectral scale are dropped.

    Parameters
    ----------
    A : ndarray
        Square state matrix (1/s entries).
    tol : float, optional
        Magnitude below which an eigenvalue is a structural zero, relative to the spectral scale
        ``max(1, max |lambda|)`` (dimensionless).
    """
    w, V = np.linalg.eig(A)
    scale = max(1.0, float(np.max(np.abs(w)))) if len(w) else 1.0
    keep = np.abs(w) > tol * scale
    order = np.lexsort((w[keep].imag, w[keep].real))
    return w[keep][order], V[:, keep][:, order]


def _label(model: Model, vector: np.ndarray) -> str:
    """The non-cyclic coordinate with the largest component of the eigenvector."""
    cls = type(model)
    idx = [i for i, n in enumerate(cls.state_names) if n not in cls.sigma_names and n not in cls.cyclic_coordinates]
    if not idx:
        idx = list(range(len(vector)))
    k = idx[int(np.argmax(np.abs(vector[idx])))]
    return cls.state_names[k]


def _generic_summary(model: Model, controller: Any = None, **op: float) -> LinearSummary:
    from appell.analysis.linear import controllability

    cls = type(model)
    values = model.operating_point_values(**op)
    x = model.operating_point(**values)
    A, B = model.jacobian(x, np.zeros(model.n_inputs))
    w, V = nonzero_eigenvalues(A)
    eig = tuple((f"{_label(model, V[:, k])}", complex(w[k])) for k in range(len(w)))
    where = ", ".join(f"{k} = {v:g} {cls.unit_of_keyword(k)}".rstrip() for k, v in values.items())
    quantities: list[tuple[str, float, str]] = [("structural zero eigenvalues", float(model.n_states - len(w)), "")]
    if model.n_inputs:
        ctr = controllability(A, B, model.state_names)
        quantities.append(("controllability rank", float(ctr.rank), f"of {ctr.n_states}"))
    closed: tuple[complex, ...] = ()
    if controller is not None:
        K = np.asarray(controller.jacobian(x), dtype=float)
        wc, _ = nonzero_eigenvalues(A + B @ K)
        closed = tuple(complex(z) for z in wc)
    return LinearSummary(
        title=f"{cls.__name__}: eigenvalues of the linearization at {where or 'its operating point'}",
        eigenvalues=eig,
        quantities=tuple(quantities),
        closed_loop=closed,
    )


def linear_summary(model: Model, controller: Any = None, **operating_point: float) -> LinearSummary:
    """The linearization at a steady motion, summarized (model-specific where registered).

    Parameters
    ----------
    model : Model
    controller : Controller, optional
        A feedback law with ``jacobian(x)``; adds the closed-loop eigenvalues.
    **operating_point : float
        The model's operating-point keywords.
    """
    _load_plugins(model)
    fn = _SUMMARIES.get(type(model).name) or _generic_summary
    try:
        with np.errstate(all="ignore"):
            summary = fn(model, controller, **operating_point)
    except np.linalg.LinAlgError as exc:
        raise InvalidStateError(
            f"the linearization of {type(model).name} cannot be computed ({exc}): the parameters, gains or "
            "operating point are too large or degenerate for double precision; use physically sized values."
        ) from None
    _check_finite_summary(model, summary)
    return summary


def _check_finite_summary(model: Model, summary: LinearSummary) -> None:
    """Refuse a summary with NaN quantities or non-finite eigenvalues (overflowed arithmetic)."""
    bad: list[str] = [name for name, value, _ in summary.quantities if math.isnan(value)]
    bad += [f"eigenvalue {label}" for label, z in summary.eigenvalues if not cmath.isfinite(z)]
    if any(not cmath.isfinite(z) for z in summary.closed_loop):
        bad.append("closed-loop eigenvalues")
    if bad:
        given = ", ".join(f"{k}={v:g}" for k, v in model.params.items() if v != model._default(k)) or "defaults"
        raise InvalidStateError(
            f"the analysis of {type(model).name} gives non-finite results ({', '.join(bad[:3])}) with the "
            f"parameters {given}: the values overflow double precision; use physically sized values."
        )


@dataclass
class SpeedLocus:
    """Eigenvalues of the linearization against the speed (generic root locus).

    Attributes
    ----------
    speeds : ndarray, shape (K,)
    eigenvalues : ndarray, shape (K, r)
        The non-structural eigenvalues at each speed, sorted by real part (NaN-padded).
    model_name : str
    operating_point : dict
        The other operating-point keywords.
    """

    speeds: np.ndarray
    eigenvalues: np.ndarray
    model_name: str
    operating_point: dict[str, float] = field(default_factory=dict)

    def stable_ranges(self) -> list[tuple[float, float]]:
        """Speed intervals (of the grid) in which no eigenvalue grows (neutral modes count as stable)."""
        scale = np.maximum(1.0, np.nanmax(np.abs(self.eigenvalues), axis=1, initial=0.0))
        stable = np.all(np.nan_to_num(self.eigenvalues.real, nan=-1.0) <= NEUTRAL * scale[:, None], axis=1)
        out: list[tuple[float, float]] = []
        start: int | None = None
        for k, ok in enumerate(stable):
            if ok and start is None:
                start = k
            if not ok and start is not None:
                out.append((float(self.speeds[start]), float(self.speeds[k - 1])))
                start = None
        if start is not None:
            out.append((float(self.speeds[start]), float(self.speeds[-1])))
        return out

    def headline(self) -> str:
        """One line: where the motion is stable."""
        ranges = self.stable_ranges()
        if not ranges:
            return f"{self.model_name}: no speed in [{self.speeds[0]:g}, {self.speeds[-1]:g}] m/s is stable"
        text = ", ".join(f"{a:.4g}-{b:.4g} m/s" for a, b in ranges)
        return f"{self.model_name}: stable for speeds {text} (grid of {len(self.speeds)} speeds)"

    def to_csv(self, path: str | Path) -> Path:
        """Speed, then real and imaginary parts of each eigenvalue (columns)."""
        path = Path(path)
        r = self.eigenvalues.shape[1]
        header = ["speed"] + [f"re_{k}" for k in range(r)] + [f"im_{k}" for k in range(r)]
        data = np.column_stack([self.speeds, self.eigenvalues.real, self.eigenvalues.imag])
        with atomic_open(path) as fh:
            np.savetxt(fh, data, delimiter=",", header=",".join(header), comments="")
        return path

    def figure(self) -> Any:
        """Real and imaginary parts against the speed (two panels, SI units)."""
        from appell.viz.figures import new_figure

        fig, axes = new_figure(2, 1, figsize=(6.0, 5.0), sharex=True)
        for k in range(self.eigenvalues.shape[1]):
            axes[0].plot(self.speeds, self.eigenvalues[:, k].real, ".", ms=2, color="C0")
            axes[1].plot(self.speeds, np.abs(self.eigenvalues[:, k].imag), ".", ms=2, color="C1")
        axes[0].axhline(0.0, color="k", lw=0.6)
        axes[0].set_ylabel(r"$\mathrm{Re}\,\lambda$ [1/s]")
        axes[1].set_ylabel(r"$|\mathrm{Im}\,\lambda|$ [rad/s]")
        axes[1].set_xlabel(r"speed $v$ [m/s]")
        axes[0].set_title(f"{self.model_name}: eigenvalues against speed")
        fig.tight_layout()
        return fig


def _generic_locus(model: Model, v_max: float, n: int, **op: float) -> SpeedLocus:
    speeds = np.linspace(0.0, v_max, n)
    rows = []
    for v in speeds:
        x = model.operating_point(**{**op, "speed": float(v)})
        A, _ = model.jacobian(x, np.zeros(model.n_inputs))
        rows.append(nonzero_eigenvalues(A)[0])
    width = max((len(r) for r in rows), default=0)
    eig = np.full((n, width), np.nan, dtype=complex)
    for k, r in enumerate(rows):
        eig[k, : len(r)] = r
    return SpeedLocus(speeds, eig, type(model).name, dict(op))


def speed_locus(model: Model, v_max: float = 10.0, n: int = 401, **operating_point: float) -> Any:
    """Eigenvalues against the speed in ``[0, v_max]`` (model-specific where registered).

    Parameters
    ----------
    model : Model
        A model that declares a ``speed`` operating-point keyword.
    v_max : float, optional
        Highest speed (m/s), positive.
    n : int, optional
        Number of speeds, from 2 to 100000.
    **operating_point : float
        The model's other operating-point keywords (SI units, e.g. ``omega_b`` in rad/s).

    Raises
    ------
    InvalidInputError
        If the model has no ``speed`` operating-point keyword, or ``v_max``/``n`` are bad.
    """
    if "speed" not in {p.name for p in type(model).operating_point_parameters}:
        raise InvalidInputError(f"{type(model).__name__} declares no 'speed' operating-point keyword.")
    if not (math.isfinite(v_max) and v_max > 0):
        raise InvalidInputError(f"v_max={v_max}: must be a positive speed (m/s).")
    if not (isinstance(n, int) and 2 <= n <= 100_000):
        raise InvalidInputError(f"n={n}: give between 2 and 100000 speeds.")
    _load_plugins(model)
    fn = _LOCI.get(type(model).name)
    if fn is not None:
        return fn(model, v_max, n, **operating_point)
    return _generic_locus(model, v_max, n, **operating_point)
