"""Solver and controller registries: plug-ins that fail to load, run-time registration (issue #23).

The installed-package path (entry points found by ``importlib.metadata`` in a fresh process)
is covered by ``test_howto_docs.py``; here the registries are checked in-process: a broken
entry point is reported by name without breaking the built-in solvers, an entry point's name
is the method name, and a controller registered at run time is what ``[controller] type``
runs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.control import PD
from appell.control import registry as controllers
from appell.errors import InvalidInputError, ScenarioError
from appell.scenario import Scenario
from appell.simulate import METHODS, simulate
from appell.simulate.solvers import SOLVERS, ExplicitRungeKutta, get_solver
from appell.simulate.solvers import base as solvers

DEG = math.pi / 180


class _EntryPoint:
    def __init__(self, name: str, obj: object = None, error: Exception | None = None) -> None:
        self.name, self.value, self._obj, self._error = name, f"pkg:{name}", obj, error

    def load(self) -> object:
        if self._error is not None:
            raise self._error
        return self._obj


@pytest.fixture
def entry_points(monkeypatch):
    points: dict[str, _EntryPoint] = {}
    monkeypatch.setattr(solvers, "_solver_entry_points", lambda: points)
    monkeypatch.setattr(solvers, "_plugin_errors", {})
    yield points
    for name in points:
        for key in [k for k in METHODS if k == name or k.startswith(f"{name}-")]:
            METHODS.pop(key)
        SOLVERS.pop(name, None)


def test_a_broken_solver_plugin_is_named_and_the_builtins_keep_working(entry_points):
    entry_points["broken"] = _EntryPoint("broken", error=ImportError("no module named 'missing'"))
    with pytest.raises(InvalidInputError, match=r"plug-in 'broken' does not load \(ImportError: no module named"):
        get_solver("broken")
    assert get_solver("rk4").name == "rk4" and "broken" not in solvers.method_names()


def test_an_entry_points_name_is_the_method_name(entry_points, unicycle):
    rk = get_solver("rk4")
    entry_points["myrk"] = _EntryPoint("myrk", ExplicitRungeKutta(name="other", c=rk.c, a=rk.a, b=rk.b, order=4))
    assert "myrk" in solvers.method_names()
    x0 = unicycle.initial_state(5.0, 4 * DEG, 4 * DEG, 4 * DEG)
    mine = simulate(unicycle, x0, 0.2, 1e-3, PD(), method="myrk")
    assert mine.meta["method"] == "myrk"
    np.testing.assert_array_equal(mine.x, simulate(unicycle, x0, 0.2, 1e-3, PD(), method="rk4").x)
    assert Scenario.model_validate({"solver": {"method": "myrk-python", "t_final": 0.1}}).solver.method == "myrk-python"


def test_a_controller_registered_at_run_time_runs_from_a_scenario(unicycle):
    seen = []

    def factory(model, gains):
        seen.append(gains)
        return PD(*gains)

    controllers.register("pd_twice", factory)
    try:
        gains = [15.0, 15.0, 30.0, 15.0, 15.0, 15.0]
        doc = {"initial": {"theta_deg": 4.0}, "solver": {"t_final": 0.2}, "output": {"figures": False}}
        mine = Scenario.model_validate(doc | {"controller": {"type": "pd_twice", "gains": gains}}).run()
        builtin = Scenario.model_validate(doc | {"controller": {"type": "pd", "gains": gains}}).run()
        assert seen == [tuple(gains)] and mine.meta["backend"] == "compiled"
        np.testing.assert_array_equal(mine.x, builtin.x)
        assert "pd_twice" in controllers.available_controllers()
    finally:
        controllers._registered.pop("pd_twice", None)


def test_an_unregistered_controller_type_is_refused_naming_the_known_ones(tmp_path):
    from appell.scenario import load_scenario

    path = tmp_path / "bad.toml"
    path.write_text('[controller]\ntype = "pd_twice"\n')
    with pytest.raises(
        ScenarioError, match="unknown controller type 'pd_twice'; choose one of pd, default, none, path"
    ):
        load_scenario(path)


def test_controller_names_are_checked():
    with pytest.raises(InvalidInputError, match="built-in type"):
        controllers.register("pd", lambda model, gains: None)
    with pytest.raises(InvalidInputError, match="callable"):
        controllers.register("mine", 3)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="not known; choose one of pd"):
        controllers.controller_factory("nothing_here")


def test_a_sweep_over_the_gains_of_a_plugin_controller_uses_each_runs_gains():
    """A plug-in controller is built per batch: runs with other gains must not share the first run's law."""
    from appell.sweep import spec_from_dict
    from appell.sweep.rows import evaluate

    controllers.register("pd_plugin", lambda model, gains: PD(*gains))
    try:
        base = {
            "initial": {"theta_deg": 6.0, "psi_deg": 6.0},
            "controller": {"type": "pd", "gains": [15.0, 15.0, 30.0, 15.0, 15.0, 15.0]},
            "solver": {"t_final": 0.5},
        }
        axes = {"controller.gains[2]": {"values": [20.0, 30.0, 45.0]}}
        rows = {}
        for kind in ("pd", "pd_plugin"):
            base["controller"]["type"] = kind
            spec = spec_from_dict({"name": f"gains-{kind}", "kind": "simulate", "base": base, "axes": axes})
            rows[kind] = evaluate(spec, threads=1)
    finally:
        controllers._registered.pop("pd_plugin", None)
    mine, builtin = rows["pd_plugin"], rows["pd"]
    torque = mine["peak_M_b"].to_numpy()  # the motor the gain acts through
    assert len(set(torque.tolist())) == 3, torque  # three gains, three different runs
    for column in [c for c in builtin.columns if c != "status"]:
        np.testing.assert_allclose(
            mine[column].to_numpy(float), builtin[column].to_numpy(float), rtol=1e-12, err_msg=column
        )
