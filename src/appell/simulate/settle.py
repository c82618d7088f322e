"""Settling time of a run: when its chosen states enter a band for good.

:class:`SettleBand` asks :func:`~appell.simulate.simulate_batch` for a settling time per
run: the first sample time after which ``max_i |x_i|`` over the chosen states stays within
``band``, read at the samples of steps ``0, every, 2 every, ...`` and the run's last step.
The lane kernels track it while integrating (final-state batches need no trajectories);
the per-run kernels save those samples and :func:`settle_time` reads them, so both give
the same number. A sweep's ``settle_time`` column is this (``SETTLE_DT`` = 0.01 s).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["SATURATION_RTOL", "SettleBand", "saturated_fractions", "settle_time"]

#: Relative tolerance of "at the torque limit" (an input clipped to its limit equals it).
SATURATION_RTOL = 1e-6


@dataclass(frozen=True)
class SettleBand:
    """A settling band on some states, checked every ``every`` fixed steps.

    Parameters
    ----------
    states : tuple of str
        State names whose largest absolute value is compared with ``band`` (e.g. a model's
        ``reported_states()``, the unicycle's three angles); a single name is accepted.
    band : float
        Half-width of the band, in the states' units (rad for angles), > 0 and finite.
    every : int
        Spacing of the samples it is read at, in steps (``>= 1``): steps ``0, every,
        2 every, ...`` and the run's last step.
    rates : tuple of str
        States whose largest ``|x_i'|`` (the rhs at the sample and its input) over the same
        samples — and the last one of every run, whatever its status — is also returned
        (:attr:`BatchResult.sample_rate_peak`; e.g. the unicycle's flywheel speeds
        ``("alpha", "beta")``, which a sweep's ``peak_<coordinate>_dot`` reads). None by
        default.
    torque_limits : mapping of str to float, optional
        Torque limits (N m) by input name: over the same samples, the fraction at which
        ``|u_j| >= limit_j (1 - SATURATION_RTOL)`` is also returned
        (:attr:`BatchResult.saturated_fraction`; 0 for an input without a limit), which a
        sweep's ``saturated_fraction_<input>`` reads. None by default.

    Raises
    ------
    InvalidInputError
        No or non-string state names, a band that is not a positive finite number,
        ``every`` not an integer ``>= 1``, or a torque limit that is not positive. Names
        unknown to the model are refused by :meth:`indices` and :meth:`thresholds`
        (``simulate_batch``).
    """

    states: tuple[str, ...]
    band: float
    every: int = 1
    rates: tuple[str, ...] = ()
    torque_limits: Any = ()

    def __post_init__(self) -> None:
        states = (self.states,) if isinstance(self.states, str) else tuple(self.states)
        if not states or not all(isinstance(s, str) for s in states):
            raise InvalidInputError(f"SettleBand states={self.states!r} must be one or more state names.")
        object.__setattr__(self, "states", states)
        rates = (self.rates,) if isinstance(self.rates, str) else tuple(self.rates)
        if not all(isinstance(s, str) for s in rates):
            raise InvalidInputError(f"SettleBand rates={self.rates!r} must be state names.")
        object.__setattr__(self, "rates", rates)
        try:
            band = float(self.band)
        except (TypeError, ValueError):
            raise InvalidInputError(f"SettleBand band={self.band!r} is not a number.") from None
        if not math.isfinite(band) or band <= 0:
            raise InvalidInputError(f"SettleBand band={band!r} must be a positive finite number.")
        object.__setattr__(self, "band", band)
        every = self.every
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise InvalidInputError(f"SettleBand every={every!r} must be an integer >= 1 (steps).")
        object.__setattr__(self, "every", int(every))
        given = self.torque_limits
        items = list(given.items()) if isinstance(given, Mapping) else list(given or ())
        limits: list[tuple[str, float]] = []
        for item in items:
            if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)):
                raise InvalidInputError(
                    f"SettleBand torque_limits={given!r} must map input names to limits (N m), e.g. {{'M_w': 5.0}}."
                )
            name, value = item
            try:
                limit = float(value)
            except (TypeError, ValueError):
                raise InvalidInputError(f"SettleBand torque limit {name}={value!r} is not a number.") from None
            if not limit > 0:
                raise InvalidInputError(f"SettleBand torque limit {name}={limit!r} N m must be positive (or left out).")
            limits.append((name, limit))
        object.__setattr__(self, "torque_limits", tuple(limits))

    def thresholds(self, model: Model) -> np.ndarray:
        """``|u_j|`` at or above which input ``j`` counts as saturated; NaN without a limit (shape (m,)).

        Raises
        ------
        InvalidInputError
            A name that is not one of the model's inputs.
        """
        names = tuple(model.input_names)
        out = np.full(len(names), math.nan)
        for name, limit in self.torque_limits:
            if name not in names:
                raise InvalidInputError(
                    f"SettleBand torque limit for {name!r}: {type(model).__name__} has inputs {', '.join(names)}."
                )
            out[names.index(name)] = limit * (1.0 - SATURATION_RTOL) if math.isfinite(limit) else math.nan
        return out

    def indices(self, model: Model) -> tuple[np.ndarray, np.ndarray]:
        """Indices of :attr:`states` and of :attr:`rates` in ``model.state_names`` (int64).

        Raises
        ------
        InvalidInputError
            A name that is not one of the model's states.
        """
        names = tuple(model.state_names)
        unknown = [s for s in (*self.states, *self.rates) if s not in names]
        if unknown:
            raise InvalidInputError(
                f"SettleBand state {unknown[0]!r} is not a state of {type(model).__name__}; "
                f"valid names are {', '.join(names)}."
            )
        return (
            np.array([names.index(s) for s in self.states], dtype=np.int64),
            np.array([names.index(s) for s in self.rates], dtype=np.int64),
        )


def settle_time(t: Any, values: Any, band: float, finished: bool) -> float:
    """First sample time after which every sample's ``max |values|`` stays within ``band``.

    Parameters
    ----------
    t : array_like, shape (K,)
        Sample times (s).
    values : array_like, shape (K, k)
        The banded states at those samples.
    band : float
        Half-width of the band.
    finished : bool
        Whether the run ended at ``t_final`` (NaN otherwise).

    Returns
    -------
    float
        ``t[0]`` if no sample is outside, the time of the sample after the last one outside,
        NaN if the run did not finish, has no samples, or its last sample is outside.
    """
    t = np.asarray(t, dtype=float)
    if not finished or len(t) == 0:
        return math.nan
    outside = np.nonzero(np.max(np.abs(np.asarray(values, dtype=float)), axis=1) > band)[0]
    if len(outside) == 0:
        return float(t[0])
    k = int(outside[-1]) + 1
    return float(t[k]) if k < len(t) else math.nan


def saturated_fractions(u: Any, thresholds: np.ndarray) -> np.ndarray:
    """Fraction of the samples ``u`` (shape (K, m)) with ``|u_j| >= thresholds[j]`` (0 where NaN).

    Parameters
    ----------
    u : array_like
        Input samples, shape ``(K, m)`` (N m).
    thresholds : ndarray
        Saturation level of each input, shape ``(m,)`` (N m).
    """
    U = np.abs(np.asarray(u, dtype=float))
    if not len(U):
        return np.zeros(len(thresholds))
    with np.errstate(invalid="ignore"):
        return (U >= thresholds).mean(axis=0)
