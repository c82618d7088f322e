"""The fall event declared by the model, and how a run's end is worded.

A model declares when a run counts as fallen with ``model.fall``, a
:class:`~appell.models.protocol.FallCondition` ``|x_i| >= limit`` for some states (the
unicycle's tilt and pitch, the rolling disc's lean). :class:`FallEvent` is that condition
for one run: the state indices, the limit in force (``fall_angle`` overrides the model's)
and the texts. The compiled solvers test it in their loops with ``_fell`` of
:data:`FALL_KERNEL`; the Python references with :meth:`FallEvent.fell`. Every message
about how a run ended is written here once (:func:`status_message`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError, InvalidStateError
from appell.simulate.solution import STATUS_NAMES

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["DIVERGED", "FALL_KERNEL", "REASONS", "FallEvent", "diverged", "diverged_message", "status_message"]

#: Events by (class, model class, condition, state names, limit): built once per process.
_events: dict[tuple[Any, ...], Any] = {}

#: Why an adaptive run ended ``"non-finite"`` (``istat[4]`` of the kernels).
REASONS = {
    0: "",
    1: "the step size fell below the resolution of the time axis",
    2: "the maximum number of steps was reached",
}

#: Numba source of the event test ``|x_i| >= fall`` for ``i`` in ``fall_idx``.
FALL_KERNEL = """
@njit(**_JIT)
def _fell(x, fall_idx, fall):
    for ii in range(fall_idx.shape[0]):
        if abs(x[fall_idx[ii]]) >= fall:
            return True
    return False
"""


@dataclass(frozen=True)
class FallEvent:
    """The model's fall condition with the limit of one run.

    Attributes
    ----------
    states : tuple of str
        Monitored states (empty: the model cannot fall).
    indices : ndarray of int64
        Their positions in the state vector.
    limit : float
        ``|x_i| >= limit`` ends the run with status ``"fell"`` (``inf`` when none).
    function : callable, optional
        The condition's extra predicate ``fell(x) -> bool``
        (:attr:`~appell.models.protocol.FallCondition.function`), evaluated by the Python
        reference solvers only; the compiled kernels test the ``|x_i| >= limit`` form.
    """

    states: tuple[str, ...]
    indices: np.ndarray
    limit: float
    function: Callable[[np.ndarray], bool] | None = None

    @classmethod
    def from_model(cls, model: Model, limit: float | None = None) -> FallEvent:
        """The event of ``model.fall`` with ``limit`` (rad) in place of the declared one.

        Raises
        ------
        InvalidInputError
            A limit that is not positive, or (for angle states) not below pi/2: a lean of
            90 degrees lies on the ground, where the kinematics (eq. 18) are singular.
        """
        cond = model.fall
        if cond is None:
            return cls((), np.zeros(0, dtype=np.int64), math.inf)
        memo = (cls, type(model), cond, tuple(model.state_names), limit)
        try:
            known = _events.get(memo)
        except TypeError:  # an unhashable limit: checked below
            known = None
        if known is not None:
            return known
        value = cond.limit if limit is None else limit
        try:
            lim = float(value)
        except (TypeError, ValueError):
            raise InvalidInputError(f"fall_angle={value!r} is not a number; give the fall limit in rad.") from None
        angles = all(s in model.angle_states for s in cond.states)
        if angles and not (0 < lim < math.pi / 2):
            raise InvalidInputError(
                f"fall_angle={value!r} rad must lie in (0, pi/2) for {', '.join(cond.states)}: a lean of "
                "90 degrees lies on the ground and the kinematics (eq. 18) are singular there."
            )
        if not (lim > 0 and math.isfinite(lim)):
            raise InvalidInputError(f"fall_angle={value!r} must be a positive finite limit.")
        idx = np.asarray(cond.indices(model.state_names), dtype=np.int64)
        idx.setflags(write=False)  # shared by the runs of this model and limit
        event = cls(tuple(cond.states), idx, lim, cond.function)
        if len(_events) < 256:
            _events[memo] = event
        return event

    def fell(self, x: np.ndarray) -> bool:
        """Whether the state ``x`` has reached the limit (or meets the extra predicate)."""
        if len(self.indices) and bool(np.any(np.abs(x[self.indices]) >= self.limit)):
            return True
        return self.function is not None and bool(self.function(x))

    def distance(self, x: np.ndarray) -> float:
        """``limit - max |x_i|``: positive inside, zero on the event (for scipy's events)."""
        return self.limit - float(np.max(np.abs(x[self.indices])))

    def check_initial(self, X0: np.ndarray, names: tuple[str, ...], what: str = "x0") -> None:
        """Refuse initial states already at or beyond the limit (one row or many)."""
        if not len(self.indices):
            return
        if X0.ndim == 1 and len(X0) > int(self.indices.max()):  # one state: no array temporaries
            limit = self.limit
            if all(abs(float(X0[i])) < limit for i in self.indices.tolist()):
                return
        rows = np.atleast_2d(X0)
        over = np.abs(rows[:, self.indices]) >= self.limit
        if np.any(over):
            r, c = (int(v) for v in np.argwhere(over)[0])
            i = int(self.indices[c])
            where = f"{what} row {r}" if X0.ndim == 2 else what
            raise InvalidStateError(
                f"{where} has |{names[i]}| = {abs(rows[r, i]):.4g} rad >= fall_angle={self.limit:.4g} rad; "
                "start inside the limit."
            )

    def text(self) -> str:
        """``"|<state>| or |<state>| reached <limit> deg"`` for the monitored states."""
        names = " or ".join(f"|{s}|" for s in self.states)
        return f"{names} reached {math.degrees(self.limit):.4g} deg"


def status_message(code: int, reason: int, t_end: float, t_final: float, event: FallEvent) -> str:
    """The account of how a run ended (the same words for every solver).

    Parameters
    ----------
    code : int
        Index into :data:`~appell.simulate.solution.STATUS_NAMES`.
    reason : int
        :data:`REASONS` code of a failed adaptive run (0 otherwise).
    t_end, t_final : float
        Time the run ended and the requested duration (s).
    event : FallEvent
        The fall event of the run.
    """
    status = STATUS_NAMES[code]
    if status == "finished":
        return f"reached t_final = {t_final:g} s"
    if status == "fell":
        return f"fell: {event.text()} at t = {t_end:.6g} s"
    if reason:
        return f"the adaptive solver failed: {REASONS.get(reason, 'unknown')} (t = {t_end:.6g} s)"
    return f"the state became non-finite after t = {t_end:.6g} s; data kept up to {t_end:.6g} s"


#: A state component beyond this magnitude means the integration diverged (not a fall).
DIVERGED = 1e12


def diverged(x: np.ndarray, fall_indices: Any = ()) -> np.ndarray:
    """Whether each final state (rows of ``x``) has blown up rather than fallen.

    A state component beyond :data:`DIVERGED` or non-finite, or a fall angle beyond pi:
    a fall is caught at the first step past the fall limit (below pi/2), so an angle past
    pi in that step means the step did not resolve the motion — the integration diverged.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    with np.errstate(invalid="ignore"):
        out = ~np.all(np.isfinite(x) & (np.abs(x) <= DIVERGED), axis=1)
        idx = np.asarray(fall_indices, dtype=np.int64)
        if idx.size:
            out |= np.any(np.abs(x[:, idx]) > math.pi, axis=1)
    return out


def diverged_message(x: np.ndarray, t_end: float) -> str:
    """The account of a run whose state blew up (reported as ``non-finite``, not ``fell``)."""
    big = float(np.nanmax(np.abs(np.where(np.isfinite(x), x, np.inf)))) if np.size(x) else math.inf
    return (
        f"the state diverged (|x| reached {big:.3g}) at t = {t_end:.6g} s: the integration blew up, "
        "this is not a fall; reduce dt or the gains"
    )
