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
    monkeypatch.setitem(registry.CONTROLLERS, "test-gains", lambda model, gains: PD(p_b=99.0))

    class Declares(Unicycle):
        default_controller_name = "test-gains"

    law = Declares().default_controller()
    assert type(law) is PD and law.describe() == PD(p_b=99.0).describe()
    assert Model.default_controller_name is None


def test_register_controller_by_path_and_unknown_names(monkeypatch):
    monkeypatch.setattr(registry, "CONTROLLERS", dict(registry.CONTROLLERS))
    registry.register_controller("pd-too", "appell.control.pd:pd_factory")
    assert type(registry.controller("pd-too")) is PD
    assert registry.controller("pd-too", Unicycle(), (1.0, 2.0)).describe() == PD(1.0, 2.0).describe()
    with pytest.raises(InvalidInputError, match=r"unknown controller 'nope'; registered controllers: .*pd"):
        registry.controller("nope")
    with pytest.raises(InvalidInputError, match="non-empty string"):
        registry.register_controller("", PD)
    with pytest.raises(InvalidInputError, match="built-in type"):
        registry.register_controller("pd", "appell.control.pd:pd_factory")
    with pytest.raises(InvalidInputError, match=r"callable as factory\(model, gains\) or a 'module:attribute' path"):
        registry.register_controller("mine", "no_colon")


def test_one_controller_registry_for_models_scenarios_and_entry_points(monkeypatch):
    """A name registered either way is the same entry: a model's default and a scenario's type alike."""
    from appell.control import registry as scenario_controllers
    from appell.scenario import Scenario

    monkeypatch.setattr(registry, "CONTROLLERS", dict(registry.CONTROLLERS))
    seen = []

    def factory(model, gains):
        seen.append((type(model).__name__, gains))
        return PD(*(gains or (10.0, 10.0, 20.0, 10.0, 10.0, 10.0)))

    scenario_controllers.register("pd_mine", factory)
    assert registry.CONTROLLERS["pd_mine"] is factory and "pd_mine" in registry.available_controllers()

    class Declares(Unicycle):
        default_controller_name = "pd_mine"

    assert Declares().default_controller().describe() == "PD(10, 10, 20, 10, 10, 10)"
    sc = Scenario.model_validate({"controller": {"type": "pd_mine", "gains": [1, 2, 3, 4, 5, 6]}})
    assert sc.build()[2].describe() == "PD(1, 2, 3, 4, 5, 6)"
    assert seen == [("Declares", None), ("Unicycle", (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))]
    # the built-in "pd" is a factory of the same registry; the scenario keywords are not
    assert registry.controller_factory("pd") is scenario_controllers.controller_factory("pd")
    with pytest.raises(InvalidInputError, match="not known; choose one of pd, default, none, path, nmpc, pd_mine"):
        registry.controller_factory("path")


def test_an_installed_controller_is_found_by_the_low_registry(monkeypatch):
    class EntryPoint:
        name, value = "ep_pd", "pkg:ep_pd"

        def load(self):
            return lambda model, gains: PD(7.0)

    monkeypatch.setattr(registry, "_controller_entry_points", lambda: {"ep_pd": EntryPoint()})
    assert "ep_pd" in registry.available_controllers()
    assert registry.controller("ep_pd", Unicycle()).describe() == "PD(7)"
    with pytest.raises(InvalidInputError, match=r"unknown controller 'nope'; registered controllers: ep_pd, nmpc, pd"):
        registry.controller("nope")
