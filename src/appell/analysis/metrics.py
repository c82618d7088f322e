"""The columns of a ``kind = "linear"`` sweep: a model's own, or those analysis computes for it.

:func:`linear_metrics` is what a linear sweep asks. A model that overrides
:meth:`appell.models.base.Model.linear_metrics` gets its override; the built-in vehicles
whose columns come from this package (the unicycle's pitch and tilt of eqs. 62-66, the
bicycle's self-stable range) are listed in :data:`MODEL_LINEAR_METRICS`, so that the models
do not import the analysis above them; any other model gets the generic columns of
:meth:`~appell.models.base.Model.linear_metrics`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from appell.analysis.bicycle import bicycle_linear_metrics
from appell.analysis.stability import unicycle_linear_metrics
from appell.models.base import Model

__all__ = ["MODEL_LINEAR_METRICS", "linear_metrics"]

#: Linear-sweep columns computed here, by the ``module.qualname`` of the model class (its
#: subclasses included, unless one overrides ``linear_metrics`` itself).
MODEL_LINEAR_METRICS: dict[str, Callable[..., dict[str, np.ndarray]]] = {
    "appell.models.unicycle.Unicycle": unicycle_linear_metrics,
    "appell.models.bicycle.WhippleBicycle": bicycle_linear_metrics,
}


def linear_metrics(
    model: Model, speeds: Any, controllers: Sequence[Any] | None = None, **operating_point: float
) -> dict[str, np.ndarray]:
    """Linear-stability columns of a ``kind = "linear"`` sweep of ``model`` over ``speeds``.

    Parameters
    ----------
    model : Model
        The model (with its parameters).
    speeds : array_like, shape (K,)
        Forward speeds (m/s).
    controllers : sequence, optional
        One controller (with ``jacobian(x)``) or ``None`` per speed.
    **operating_point : float
        The other operating-point keywords.

    Returns
    -------
    dict of str to ndarray, shape (K,)
        By column name.
    """
    for cls in type(model).__mro__:
        if "linear_metrics" in vars(cls):  # the model's own (Model's: the generic columns)
            return model.linear_metrics(speeds, controllers, **operating_point)
        computed = MODEL_LINEAR_METRICS.get(f"{cls.__module__}.{cls.__qualname__}")
        if computed is not None:
            return computed(model, speeds, controllers, **operating_point)
    return model.linear_metrics(speeds, controllers, **operating_point)  # pragma: no cover - Model has it
