"""The holonomic-constraint check of a model's states (:meth:`appell.models.base.Model.check_constraints`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from appell.errors import InvalidStateError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["check_constraints"]


def check_constraints(model: Model, x: np.ndarray, name: str = "x0", params: np.ndarray | None = None) -> None:
    """Refuse states off the configuration manifold (see :meth:`Model.check_constraints`).

    Parameters
    ----------
    model : Model
        The model whose constraints are checked.
    x : ndarray, shape (n,) or (N, n)
        Checked states.
    name : str
        The states' argument name for the message.
    params : ndarray, shape (N, n_params) or (1, n_params), optional
        Each state's parameter values; the model's by default.
    """
    eq = model.equations
    n_h = eq.n_holonomic
    if n_h == 0:
        return
    if params is None or np.all(params == model.p):
        residual = eq.configuration_residual(x, model.p)
    else:  # one evaluation per distinct parameter set (a sweep over e.g. rF)
        rows = np.atleast_2d(x)
        P = np.broadcast_to(params, (max(len(rows), len(params)), params.shape[-1]))
        rows = np.broadcast_to(rows, (len(P), rows.shape[-1]))
        residual = np.zeros((len(P), n_h))
        unique, which = np.unique(P, axis=0, return_inverse=True)
        for k, p in enumerate(unique):
            members = np.flatnonzero(which.reshape(-1) == k)
            residual[members] = eq.configuration_residual(rows[members], np.ascontiguousarray(p))
    bad = ~(np.abs(residual) <= model.configuration_tolerance).all(axis=-1)
    if not bad.any():
        return
    first = int(np.flatnonzero(bad.reshape(-1))[0])
    row = residual if residual.ndim == 1 else residual.reshape(-1, residual.shape[-1])[first]
    where = name if residual.ndim == 1 else f"{name}[{first}]"
    dependent = ", ".join(model.state_names[i] for i in eq.dependent_coordinates)
    raise InvalidStateError(
        f"{where} does not satisfy the configuration constraints of {model.name}: "
        f"{model.describe_configuration_residual(row)}, beyond the tolerance {model.configuration_tolerance:g}; "
        f"solve the dependent coordinate(s) {dependent} with model.complete_configuration({name}), "
        "or build the state with model.initial_state(...), which does."
    )
