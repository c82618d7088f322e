"""appell.registry: controllers by name, so that a model declares its default without importing control."""

from __future__ import annotations

import pytest

from appell import registry
from appell.control import PD
from appell.errors import InvalidInputError
from appell.models.base import Model
from appell.models.unicycle import Unicycle


def test_the_unicycle_default_controller_is_a_new_pd_law_from_the_registry():
    a, b = Unicycle().default_controller(), Unicycle().default_controller()
    assert type(a) is PD and a is not b
    assert Unicycle.default_controller_name == "pd"
    assert a.describe() == PD().describe()


def test_a_registered_factory_is_a_models_default_controller(monkeypatch):
    monkeypatch.setitem(registry.CONTROLLERS, "test-gains", lambda: PD(p_b=99.0))

    class Declares(Unicycle):
        default_controller_name = "test-gains"

    law = Declares().default_controller()
    assert type(law) is PD and law.describe() == PD(p_b=99.0).describe()
    assert Model.default_controller_name is None


def test_register_controller_by_path_and_unknown_names(monkeypatch):
    monkeypatch.setattr(registry, "CONTROLLERS", dict(registry.CONTROLLERS))
    registry.register_controller("pd-too", "appell.control.pd:PD")
    assert type(registry.controller("pd-too")) is PD
    with pytest.raises(InvalidInputError, match=r"unknown controller 'nope'; registered controllers: .*pd"):
        registry.controller("nope")
    with pytest.raises(InvalidInputError, match="non-empty string"):
        registry.register_controller("", PD)
