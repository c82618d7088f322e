"""The tyre-contact unicycle through scenario files: [tyre] section, summaries, controllers (issue #14)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from appell.control.no_slip_design import NoSlipDesign
from appell.errors import InvalidInputError, ScenarioError
from appell.models.tyre import MagicFormulaTyre
from appell.models.tyre_unicycle import SLIP_THRESHOLD, MagicFormulaTyreUnicycle, TyreUnicycle
from appell.models.unicycle import Unicycle
from appell.scenario import Scenario, load_scenario, shipped_scenarios

SET3 = {"table3-set3-asphalt": 0.8, "table3-set3-wet": 0.5, "table3-set3-ice": 0.1}


def _data(name: str, **solver: float) -> dict:
    data = tomllib.loads(Path(shipped_scenarios()[name]).read_text())
    data["solver"].update(solver)
    return data


def _run(name: str, **solver: float):
    return Scenario.model_validate(_data(name, **solver)).run()


@pytest.mark.parametrize(("name", "mu"), SET3.items())
def test_shipped_set3_tyre_scenarios(name, mu):
    sc = load_scenario(name)
    assert sc.model_class() is MagicFormulaTyreUnicycle
    plain = load_scenario("table3-set3")
    # the same run as Table 3 set 3, on a tyre
    for section in ("operating_point", "initial", "controller", "limits"):
        assert getattr(sc, section) == getattr(plain, section), section
    model, x0, _ = sc.build()
    assert model.params["mu"] == mu and isinstance(model.tyre, MagicFormulaTyre)
    assert x0.shape == (16,)
    assert np.array_equal(TyreUnicycle.to_no_slip(x0), plain.build()[1])
    assert np.all(x0[14:] == 0.0)


def test_tyre_lane_change_scenario_designs_on_the_no_slip_model():
    sc = load_scenario("tyre-lane-change")
    model, x0, controller = sc.build()
    assert isinstance(model, MagicFormulaTyreUnicycle) and model.params["mu"] == 0.8
    assert isinstance(controller, NoSlipDesign)
    assert isinstance(controller.inner.model, Unicycle)
    # the start state is the no-slip one with zero slip
    plain = load_scenario("lane-change").build()[1]
    assert np.allclose(x0[:14], plain) and np.all(x0[14:] == 0.0)
    # the law sees only the shared states: the slip velocities do not change it
    x = x0.copy()
    x[14:] = (0.3, -0.2)
    assert np.allclose(controller.law(0.5, x), controller.inner.law(0.5, x0[:14]))
    assert controller.jacobian(x0).shape == (3, 16)
    with pytest.raises(InvalidInputError, match="does not start with the states"):
        controller.bind(load_scenario("whipple-weave").make_model())


def test_tyre_section_picks_the_variant_and_overrides_the_law():
    base = {"initial": {"theta_deg": 5.0}, "solver": {"t_final": 1.0}}
    sc = Scenario.model_validate({**base, "tyre": {"law": "linear", "mu": 0.3, "cornering_stiffness": 500.0}})
    model = sc.make_model()
    assert type(model) is TyreUnicycle
    assert (model.params["mu"], model.params["cornering_stiffness"]) == (0.3, 500.0)
    lagged = Scenario.model_validate({**base, "tyre": {"law": "magic_formula", "relaxation_length": 0.05}})
    assert lagged.model_class().name == "tyre_unicycle_mf_lag" and lagged.build()[1].shape == (18,)
    # the matching variant may be named
    named = Scenario.model_validate({**base, "model": {"name": "tyre_unicycle_mf"}, "tyre": {"law": "magic_formula"}})
    assert named.model_class() is MagicFormulaTyreUnicycle
    # [model] parameters still apply
    heavy = Scenario.model_validate({**base, "model": {"m_w": 3.0}, "tyre": {"mu": 0.5}})
    assert heavy.make_model().params["m_w"] == 3.0
    # no [tyre]: the no-slip model, unchanged
    assert Scenario.model_validate(base).model_class() is Unicycle


@pytest.mark.parametrize(
    ("data", "where"),
    [
        ({"tyre": {"law": "brush"}}, "tyre.law: law='brush' is unknown"),
        ({"tyre": {"mu": -0.1}}, "tyre.mu: mu=-0.1 must be positive"),
        ({"tyre": {"mu": "high"}}, "tyre.mu: mu='high' is not a number"),
        ({"tyre": {"law": "linear", "shape_factor": 1.3}}, "tyre.shape_factor: key 'shape_factor' is unknown"),
        ({"tyre": {"curvature_factor": 2.0, "law": "magic_formula"}}, "tyre.curvature_factor"),
        ({"tyre": 3}, "tyre: Input should be a valid dictionary"),
        ({"model": {"name": "whipple"}, "tyre": {}}, "tyre: whipple has no tyre-contact variant"),
        ({"model": {"name": "tyre_unicycle"}, "tyre": {"law": "magic_formula"}}, "model.name: tyre_unicycle is"),
        ({"model": {"mu": 0.3}, "tyre": {}}, "model.mu: mu is a tyre field"),
    ],
)
def test_bad_tyre_sections_are_one_line_naming_the_key(tmp_path, data, where):
    f = tmp_path / "bad.toml"
    lines = []
    for section, table in data.items():
        if not isinstance(table, dict):
            lines.insert(0, f"{section} = {table!r}")
            continue
        lines.append(f"[{section}]")
        lines += [f"{k} = {v!r}".replace("'", '"') for k, v in table.items()]
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    text = str(info.value)
    assert "\n" not in text and text.startswith(f"{f}: ")
    assert where in text, text


@pytest.mark.slow
def test_short_runs_ice_slips_asphalt_does_not_and_friction_use_scales_with_mu():
    """1 s of set 3: the force the PD law asks for is about the same on every surface.

    On asphalt and wet asphalt the tyre does not slide, so it delivers that force and
    friction use times mu (the force per unit load) agrees between the two; on ice the
    demanded force per unit load exceeds mu = 0.1, so the tyre saturates and slides.
    """
    scenarios = {name: Scenario.model_validate(_data(name, dt=2e-3, t_final=1.0)) for name in SET3}
    runs = {name: sc.run() for name, sc in scenarios.items()}
    rep = {name: scenarios[name].summary(sol)["tyre"] for name, sol in runs.items()}
    assert all(rep[name] == sol.meta["tyre"] for name, sol in runs.items())
    full = scenarios["table3-set3-ice"].summary(runs["table3-set3-ice"])
    assert set(full) >= {"status", "final_state", "peak_inputs", "actuators", "tyre"}
    dry, wet, ice = rep["table3-set3-asphalt"], rep["table3-set3-wet"], rep["table3-set3-ice"]
    assert not dry["slipped"] and not wet["slipped"]
    assert dry["slip_onset_time"] is None and dry["slip_fraction"] == 0.0
    assert ice["slipped"] and ice["max_friction_use"] >= SLIP_THRESHOLD
    assert 0.0 <= ice["slip_onset_time"] < 1.0 and 0.0 < ice["slip_fraction"] <= 1.0
    # force per unit load demanded on the grippy surfaces: the same, and more than ice can give
    demand_dry, demand_wet = 0.8 * dry["max_friction_use"], 0.5 * wet["max_friction_use"]
    assert demand_wet == pytest.approx(demand_dry, rel=0.03)
    assert demand_dry > 0.1
    assert dry["max_friction_use"] < wet["max_friction_use"] < ice["max_friction_use"]
    for r in rep.values():
        assert r["law"] == "magic_formula" and r["threshold"] == SLIP_THRESHOLD
        # upright at rest-like loads: the weight m_tot g = 68.67 N within the dynamic part
        assert 50.0 < r["min_normal_force"] < 7.0 * 9.81
    # the summary is the model's own friction report of the saved run
    sol = runs["table3-set3-ice"]
    model = Scenario.model_validate(_data("table3-set3-ice")).make_model()
    direct = model.friction_report(sol.t, sol.x, sol.u)
    assert direct["slip_onset_time"] == ice["slip_onset_time"]
    assert direct["max_friction_use"] == ice["max_friction_use"]


def test_slip_fraction_weights_samples_by_their_step():
    model = TyreUnicycle()
    x = np.stack([model.operating_point(speed=5.0)] * 4)
    x[2, 14] = 5.0  # a large longitudinal slip velocity: the linear law exceeds mu N
    t = np.array([0.0, 1.0, 2.0, 4.0])
    rep = model.friction_report(t, x, np.zeros((4, 3)))
    assert rep["slip_onset_time"] == 2.0
    assert rep["slip_fraction"] == pytest.approx(2.0 / 4.0)
    assert np.array_equal(model.slip_flags(x, np.zeros((4, 3))), [False, False, True, False])
    with pytest.raises(InvalidInputError, match="threshold"):
        model.slip_flags(x, np.zeros((4, 3)), threshold=0.0)


@pytest.mark.slow
def test_set3_pd_on_asphalt_stays_upright_and_matches_the_no_slip_run():
    """5 s of set 3: on asphalt within 0.02 rad of the no-slip run; on ice it slides and drifts further.

    Measured (RK4, dt = 2 ms): asphalt 0.0097 rad and 0.30 m behind after about 25 m (soft
    default stiffness and rolling resistance, not friction: wet asphalt gives the same);
    ice 0.127 rad.
    """
    ref = _run("table3-set3", dt=2e-3, t_final=5.0)
    dry = _run("table3-set3-asphalt", dt=2e-3, t_final=5.0)
    ice = _run("table3-set3-ice", dt=2e-3, t_final=5.0)
    assert ref.status == dry.status == "finished"
    angles = slice(6, 9)  # theta, gamma, psi
    gap_dry = np.max(np.abs(dry.x[:, angles] - ref.x[:, angles]))
    assert gap_dry < 0.02
    # upright: the lean and pitch have decayed from 15 deg over the last second
    last = dry.t >= 4.0
    assert np.max(np.abs(dry.x[last, 6:8])) < math.radians(5.0)
    assert np.hypot(*(dry.x[-1, 9:11] - ref.x[-1, 9:11])) < 0.5  # m, after about 25 m
    assert not dry.meta["tyre"]["slipped"] and ice.meta["tyre"]["slipped"]
    if ice.status == "finished":
        gap_ice = np.max(np.abs(ice.x[:, angles] - ref.x[:, angles]))
        assert gap_ice > 2 * gap_dry


@pytest.mark.slow
def test_lane_change_on_asphalt_passes_the_gates_and_on_ice_slides():
    from appell.maneuver import contact_point
    from appell.maneuver.routes import gates_passed, route

    dry = _run("tyre-lane-change", dt=2e-3)
    pm = dry.meta["path_metrics"]
    assert dry.status == "finished" and pm["all_gates_passed"]
    # the gates checked directly on the contact point of the 14 shared states (eq. 8)
    xp, yp = contact_point(Unicycle(), dry.x[:, :14])
    passed = gates_passed(route("iso_lane_change"), xp, yp)
    assert len(passed) == 6 and all(passed)
    assert not dry.meta["tyre"]["slipped"] and dry.meta["tyre"]["max_friction_use"] < 0.9
    data = _data("tyre-lane-change", dt=2e-3)
    data["tyre"]["mu"] = 0.1
    ice = Scenario.model_validate(data).run()
    # on ice the path follower designed for rolling without slipping asks for more than mu N
    assert ice.meta["tyre"]["slipped"]
    assert ice.meta["tyre"]["max_friction_use"] >= SLIP_THRESHOLD


_TYRE_KEYS = ("law", "mu", "cornering_stiffness", "shape_factor", "curvature_factor", "relaxation_length", "grip")
_VALUES = st.one_of(
    st.sampled_from(["linear", "magic_formula", "brush", ""]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-5, 5),
    st.booleans(),
    st.lists(st.integers(), max_size=2),
    st.none(),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(_TYRE_KEYS), _VALUES, max_size=4))
def test_random_tyre_sections_validate_or_fail_in_one_line(table):
    """Any [tyre] table either gives a tyre model or one line that names a tyre key."""
    from pydantic import ValidationError

    from appell.scenario import format_validation_error

    try:
        sc = Scenario.model_validate({"tyre": table, "solver": {"t_final": 1.0}})
    except ValidationError as exc:
        message = format_validation_error(exc, "s.toml")
        assert "\n" not in message and message.startswith("s.toml: tyre"), message
        return
    model = sc.make_model()
    assert isinstance(model, TyreUnicycle)
    for key, value in table.items():
        if key != "law" and key in model.params:
            assert model.params[key] == value
