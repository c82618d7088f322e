"""Published models derived with the Gibbs–Appell engine, the model protocol and registry.

* :class:`~appell.models.base.Model` — the protocol every model declares (parameters,
  states, units, fall condition, operating points, cyclic coordinates, ...).
* :func:`~appell.models.registry.model_class` / :func:`create_model` — models by name.
"""

from __future__ import annotations

from typing import Any

from appell.models.base import Model
from appell.models.protocol import FallCondition, Parameter
from appell.models.registry import available_models, create_model, model_class, register

__all__ = [
    "FallCondition",
    "Model",
    "Parameter",
    "RollingDisc",
    "Unicycle",
    "WhippleBicycle",
    "available_models",
    "create_model",
    "model_class",
    "register",
]


def __getattr__(name: str) -> Any:
    if name == "Unicycle":
        from appell.models.unicycle import Unicycle

        return Unicycle
    if name == "RollingDisc":
        from appell.models.rolling_disc import RollingDisc

        return RollingDisc
    if name == "WhippleBicycle":
        from appell.models.bicycle import WhippleBicycle

        return WhippleBicycle
    raise AttributeError(name)
