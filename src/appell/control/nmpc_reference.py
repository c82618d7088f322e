"""The NMPC's reference from a :class:`~appell.optimal.Plan`: checked against the model, read on the node grid.

:func:`check_plan_fits` refuses a plan of another model (name, states, inputs, parameters);
:class:`PlanReference` gives the plan's states at the nodes ``t + k h`` (linear interpolation)
and its inputs over the intervals (held, as the plan holds them), and after the plan's end its
final straight running.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["PlanReference", "check_plan_fits", "split_reference"]


def split_reference(reference: Any, path: Any) -> tuple[Any, Any]:
    """``(plan, None)`` when ``reference`` is a :class:`~appell.optimal.Plan`, else ``(None, reference)``.

    Parameters
    ----------
    reference : mapping, Plan or None
        The NMPC's ``reference``.
    path : Path or None
        The NMPC's ``path`` (a plan and a path together are refused).
    """
    if reference is None or isinstance(reference, Mapping):
        return None, reference
    from appell.optimal.plan import Plan  # the optional extra: only when a plan is given

    if not isinstance(reference, Plan):
        raise InvalidInputError(
            f"NMPC reference={type(reference).__name__} is neither operating-point keywords (a mapping) "
            "nor an appell.optimal.Plan; give {'speed': 5.0} or a plan."
        )
    if path is not None:
        raise InvalidInputError("NMPC: give a plan (reference=plan) or a path, not both.")
    return reference, None


def check_plan_fits(model: Model, plan: Any) -> None:
    """A plan of another model (other states or inputs, another name) cannot be tracked: say so.

    Parameters
    ----------
    model : Model
        The model the NMPC controls.
    plan : Plan
        The plan to track.

    Raises
    ------
    InvalidInputError
        Another model name, other states or inputs, or a parameter of another value.
    """
    name = plan.meta.get("model_name")
    if (
        (name is not None and name != model.name)
        or tuple(plan.state_names) != tuple(model.state_names)
        or tuple(plan.input_names) != tuple(model.input_names)
    ):
        raise InvalidInputError(
            f"NMPC reference: the plan is of model {name!r} (states {', '.join(plan.state_names)}), not of "
            f"{model.name!r} (states {', '.join(model.state_names)}); plan for this model (appell plan) and track that."
        )
    params = plan.meta.get("params")
    if isinstance(params, Mapping):
        differ = [k for k, v in params.items() if k in model.params and not np.isclose(float(v), model.params[k])]
        if differ:
            k = differ[0]
            raise InvalidInputError(
                f"NMPC reference: the plan was made with {k} = {float(params[k]):g}, the model has {k} = "
                f"{model.params[k]:g}; plan with the model's parameters, or track with the plan's."
            )


class PlanReference:
    """Node references of plan tracking: the plan's states and inputs at given times, then its straight running.

    Parameters
    ----------
    model : Model
        The model (its ``rhs`` gives the final rates carried on past the plan's end).
    plan : Plan
        The plan, checked by :func:`check_plan_fits`.
    keep : list of int
        The state indices the NMPC's problem keeps.
    spec : TurnSpec
        The model's position and heading states (:func:`appell.motion.trim.turn_spec`).
    """

    def __init__(self, model: Model, plan: Any, keep: list[int], spec: Any) -> None:
        self.t = np.asarray(plan.t, dtype=float)
        self.x = np.asarray(plan.x, dtype=float)[:, keep]
        self.u = np.asarray(plan.u, dtype=float)
        self.T = float(self.t[-1])
        # past the end: the final state, the position (x, y) and heading carried on at the final rates
        rate = np.asarray(model.rhs(plan.x[-1], plan.u[-1]), dtype=float)[keep]
        names = [model.state_names[i] for i in keep]
        self.carried = np.zeros(len(keep))
        for n in (*spec.position, spec.heading):
            j = names.index(n)
            self.carried[j] = rate[j]

    def states(self, times: np.ndarray) -> np.ndarray:
        """The kept states at ``times``, shape ``(len(keep), len(times))``."""
        t = np.asarray(times, dtype=float)
        inside = np.clip(t, self.t[0], self.T)
        out = np.stack([np.interp(inside, self.t, self.x[:, j]) for j in range(self.x.shape[1])], axis=0)
        return out + self.carried[:, None] * np.maximum(t - self.T, 0.0)[None, :]

    def inputs(self, times: np.ndarray) -> np.ndarray:
        """The plan's inputs at ``times``, shape ``(m, len(times))``."""
        # the plan's input is held over each of its intervals: the value at the time, not a blend
        k = np.clip(np.searchsorted(self.t, np.asarray(times, dtype=float), side="right") - 1, 0, len(self.t) - 1)
        return self.u[k].T.copy()
