"""The fall event declared by the model, and how a run's end is worded.

A model declares when a run counts as fallen with ``model.fall``, a
:class:`~appell.models.protocol.FallCondition` ``|x_i| >= limit`` for some states (the
unicycle's tilt and pitch, the rolling disc's lean). :class:`FallEvent` is that condition
for one run: the state indices, the limit in force (``fall_angle`` overrides the model's)
and the texts. The compiled solvers test it in their loops with ``_fell`` of
:data:`FALL_KERNEL`; the Python references with :meth:`FallEvent.fell`. Every message
about how a run ended is written here once (:func:`status_message`).

Divergence is not a fall
------------------------
A run whose integration blew up is reported ``"non-finite"``, never ``"fell"`` or
``"finished"``, with the step and the state that blew up (:func:`find_divergence`, applied
by :func:`~appell.simulate.simulate` and :func:`~appell.simulate.simulate_batch` to every
run of every model, on the per-run kernels, the lane kernels and the Python references
alike). The rule, read at the run's last state ``x`` and its rate ``x' = f(x, k(t, x))``:

* a step produced NaN or infinity (the kernels stop there): ``non-finite`` at that step;
  the state named is the first with a non-finite rate at the last finite state, else the
  one growing fastest (largest ``|x_i'| dt / (1 + |x_i|)``);
* some ``|x_i| > DIVERGED`` (1e12, in the state's SI unit);
* a state of the fall condition past pi: a fall is caught at the first step past the fall
  limit (below pi/2), so an angle past pi means the step did not resolve the motion;
* fixed-step solvers: a non-cyclic angle state (one the dynamics depend on: the
  unicycle's tilt and pitch, the bicycle's roll, steer and pitch, the disc's lean) whose
  rate moves it by more than :data:`MAX_ANGLE_STEP` (1 rad, 57 deg) in one step
  (``|x_i'| dt > 1 rad``): the step no longer resolves the motion (a fall near 80 deg
  moves the lean by 0.01-0.5 rad a step for dt = 1e-3 ... 5e-2 s).

Each of the last three ends the run ``"non-finite"`` with a message ``diverged at step k
(t = ...): <state> ...``; ``Solution.meta["divergence"]`` (a batch:
``meta["divergence"][run]``) holds the rule, step, time, state and value.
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

__all__ = [
    "DIVERGED",
    "FALL_KERNEL",
    "MAX_ANGLE_STEP",
    "REASONS",
    "Divergence",
    "FallEvent",
    "divergence_candidates",
    "find_divergence",
    "status_message",
]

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
@njit(**(_JIT | _INNER))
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

        Parameters
        ----------
        model : Model
            The model (its fall condition, ``model.fall``).
        limit : float, optional
            The limit (rad for angle states) in place of the declared one.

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
        """Refuse initial states already at or beyond the limit (one row or many).

        Parameters
        ----------
        X0 : ndarray
            Initial state ``(n,)`` or states ``(N, n)``.
        names : tuple of str
            The model's state names, for the message.
        what : str, optional
            How the message calls the initial state(s).
        """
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


#: A fixed step that moves a non-cyclic angle state by more than this (rad) diverged.
MAX_ANGLE_STEP = 1.0


@dataclass(frozen=True)
class Divergence:
    """How and where a run's integration blew up (see the module docstring for the rule).

    Attributes
    ----------
    rule : str
        ``"non-finite"`` (a step gave NaN/inf), ``"magnitude"`` (``|x_i| > DIVERGED``),
        ``"fall-angle"`` (a fall state past pi) or ``"angle-step"`` (a non-cyclic angle
        moving more than :data:`MAX_ANGLE_STEP` in one step).
    step : int or None
        The step at which it was found (1-based; for ``"non-finite"`` the step that gave
        NaN/inf); ``None`` where the solver does not count steps (scipy's reference).
    t : float
        Time of the last finite state (s).
    state : str
        The state that blew up.
    value : float
        Its magnitude (``"magnitude"``, ``"fall-angle"``) or the magnitude of its rate
        ``|x_i'|`` (``"angle-step"``, ``"non-finite"``), in SI units.
    dt : float or None
        The fixed step (s); ``None`` for an adaptive solver.
    """

    rule: str
    step: int | None
    t: float
    state: str
    value: float
    dt: float | None = None

    def message(self) -> str:
        """The run's status message."""
        at = f"step {self.step} (t = {self.t:.6g} s)" if self.step is not None else f"t = {self.t:.6g} s"
        name = self.state
        if self.rule == "non-finite":
            where = f"in step {self.step}" if self.step is not None else "in the step"
            what = (
                f"the state became non-finite {where} after t = {self.t:.6g} s (data kept up to t = {self.t:.6g} s): "
                f"{name} grew fastest (|{name}'| = {self.value:.3g} at the last finite state)"
            )
        elif self.rule == "magnitude":
            what = f"diverged at {at}: |{name}| = {self.value:.3g} exceeds {DIVERGED:.0e}"
        elif self.rule == "fall-angle":
            what = (
                f"diverged at {at}: |{name}| = {math.degrees(self.value):.4g} deg is past 180 deg in the step "
                "that crossed the fall limit"
            )
        else:  # "angle-step" (fixed-step solvers only: dt is set)
            dt = float(self.dt or 0.0)
            what = (
                f"diverged at {at}: |{name}'| = {self.value:.4g} rad/s moves {name} "
                f"{math.degrees(self.value * dt):.4g} deg in one step of {dt:g} s "
                f"(more than {math.degrees(MAX_ANGLE_STEP):.3g} deg)"
            )
        return f"{what}; the integration blew up, this is not a fall: reduce dt (or the gains or torques)"

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (for ``meta["divergence"]``)."""
        return {
            "rule": self.rule,
            "step": self.step,
            "t": self.t,
            "state": self.state,
            "value": self.value,
            "dt": self.dt,
        }


def find_divergence(
    model: Model,
    x: np.ndarray,
    xdot: np.ndarray,
    *,
    code: int,
    steps: int | None,
    t_end: float,
    dt: float | None,
    fall_indices: Any = (),
) -> Divergence | None:
    """Whether one run's integration blew up, by the rule of the module docstring.

    Parameters
    ----------
    model : Model
        The run's model (state names, angle states, cyclic coordinates).
    x, xdot : ndarray, shape (n,)
        The run's last (finite) state and its closed-loop rate.
    code : int
        The solver's status (index into ``STATUS_NAMES``; 2 is NaN/inf in a step).
    steps : int or None
        Accepted steps up to ``x`` (``None`` if unknown).
    t_end : float
        Time of ``x`` (s).
    dt : float or None
        The fixed step (s); ``None`` for an adaptive solver (no ``"angle-step"`` rule).
    fall_indices : sequence of int
        Indices of the fall condition's states.

    Returns
    -------
    Divergence or None
        ``None`` for a run that did not blow up (and for an adaptive solver's failure,
        whose message gives its reason).
    """
    names = tuple(model.state_names)
    x = np.asarray(x, dtype=float)
    with np.errstate(all="ignore"):
        rate = np.abs(np.asarray(xdot, dtype=float))
        if code == 2:
            bad = np.flatnonzero(~np.isfinite(rate))
            if len(bad):
                i = int(bad[0])
            else:
                i = int(np.argmax(rate * (dt or 1.0) / (1.0 + np.abs(x))))
            return Divergence("non-finite", None if steps is None else steps + 1, t_end, names[i], float(rate[i]), dt)
        step = steps
        big = np.abs(np.where(np.isfinite(x), x, np.inf))
        if np.any(big > DIVERGED):
            i = int(np.argmax(big))
            return Divergence("magnitude", step, t_end, names[i], float(big[i]), dt)
        idx = [int(i) for i in np.asarray(fall_indices, dtype=np.int64).ravel()]
        past = [i for i in idx if big[i] > math.pi]
        if past:
            i = max(past, key=lambda k: big[k])
            return Divergence("fall-angle", step, t_end, names[i], float(big[i]), dt)
        if dt is not None:
            cyclic = set(model.cyclic_coordinates)
            angles = [i for i, n in enumerate(names) if n in model.angle_states and n not in cyclic]
            over = [i for i in angles if not float(rate[i]) * dt <= MAX_ANGLE_STEP]
            if over:
                i = max(over, key=lambda k: float(rate[k]) if math.isfinite(rate[k]) else math.inf)
                return Divergence("angle-step", step, t_end, names[i], float(rate[i]), dt)
    return None


def divergence_candidates(
    model: Model,
    X: np.ndarray,
    XD: np.ndarray,
    codes: np.ndarray,
    reasons: np.ndarray,
    dt: float | None,
    fall_indices: Any = (),
) -> np.ndarray:
    """Rows of a batch that :func:`find_divergence` must look at (a vectorized screen of its rule).

    Parameters
    ----------
    model : Model
        The batch's model (state names, angle states, cyclic coordinates).
    X, XD : ndarray
        Final states and their closed-loop rates, shape ``(N, n)``.
    codes : ndarray
        Status code of each run (index into ``STATUS_NAMES``; 2 is NaN/inf in a step).
    reasons : ndarray
        The kernels' reason code of each run (0: none recorded).
    dt : float or None
        The fixed step (s); ``None`` for an adaptive solver.
    fall_indices : sequence of int, optional
        Indices of the fall condition's states.
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    XD = np.atleast_2d(np.asarray(XD, dtype=float))
    codes = np.asarray(codes)
    out = (codes == 2) & (np.asarray(reasons) == 0)
    ended = (codes == 0) | (codes == 1)
    with np.errstate(invalid="ignore", over="ignore"):
        big = ~np.all(np.isfinite(X) & (np.abs(X) <= DIVERGED), axis=1)
        idx = np.asarray(fall_indices, dtype=np.int64).ravel()
        if idx.size:
            big |= np.any(np.abs(X[:, idx]) > math.pi, axis=1)
        if dt is not None:
            cyclic = set(model.cyclic_coordinates)
            angles = [i for i, n in enumerate(model.state_names) if n in model.angle_states and n not in cyclic]
            if angles:
                big |= ~np.all(np.abs(XD[:, angles]) * dt <= MAX_ANGLE_STEP, axis=1)
    return np.flatnonzero(out | (ended & big))
