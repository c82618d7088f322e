"""Issue #22, items 9 and 10: strict types in the newer sections, physically impossible values refused.

Library-level counterparts of the bad-input corpus (``tests/test_bad_inputs.py``): each refusal
is the domain error (``ScenarioError``, ``InvalidParameterError``, ``InvalidInputError``,
``PathError``) naming the key, and the shipped values (the Meijaard benchmark bicycle, Table 2
unicycle, the tyre presets, every shipped scenario and sweep) still pass the new checks.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from appell.errors import InvalidInputError, InvalidParameterError, ScenarioError
from appell.maneuver.routes import route
from appell.models.bicycle import BENCHMARK, WhippleBicycle
from appell.models.protocol import MIN_RADIUS, Parameter
from appell.models.rolling_disc import RollingDisc
from appell.models.tyre import MAX_MU, LinearTyre, MagicFormulaTyre, tyre_from_dict
from appell.models.unicycle import TABLE_2, Unicycle
from appell.motion.paths import Line, PathError, SpeedProfile, Waypoints, path_from_dict
from appell.scenario import load_scenario, shipped_scenarios
from appell.simulate.solvers.base import get_solver
from appell.sweep.spec import load_sweep, shipped_sweeps

PATH_RUN = '[controller]\ntype = "path"\n[solver]\nt_final = 1.0\n'
LINE = '[path]\nsegments = [{ type = "line", length = 10.0 }]\n'
SPEED = "[path.speed]\ncruise = 1.0\naccel = 1.0\ndecel = 1.0\n"


def _load(tmp_path: Path, body: str) -> None:
    f = tmp_path / "sc.toml"
    f.write_text(body)
    load_scenario(f)


# ------------------------------------------------------------------ item 9: strict, finite types
STRICT = {
    "closed-string": (
        PATH_RUN + '[path]\nwaypoints = [[0, 0], [5, 0], [5, 5]]\nclosed = "false"\n' + SPEED,
        r"\[path\]\.closed = 'false' is not a boolean",
    ),
    "torque-bool": ("[limits]\ntorque_Nm = true\n", r"limits\.torque_Nm: must be a number.*\(got True\)"),
    "torque-inf": ("[limits]\ntorque_Nm = inf\n", r"limits\.torque_Nm: must be a finite positive limit"),
    "torque-table-string": ('[limits]\ntorque_Nm = { M_w = "5" }\n', r"limits\.torque_Nm: M_w: must be a number"),
    "rate-nan": ("[limits]\nflywheel_rate = nan\n", r"limits\.flywheel_rate: must be a finite positive limit"),
    "preview-bool": (PATH_RUN.replace('"path"\n', '"path"\npreview = true\n') + LINE + SPEED, r"controller\.preview"),
    "preview-inf": (PATH_RUN.replace('"path"\n', '"path"\npreview = inf\n') + LINE + SPEED, "finite number"),
    "weight-inf": (PATH_RUN.replace('"path"\n', '"path"\ninput_weight = inf\n') + LINE + SPEED, "input_weight"),
    "hold-int": (PATH_RUN.replace('"path"\n', '"path"\nhold_input = 1\n') + LINE + SPEED, "hold_input"),
    "stops-float": (PATH_RUN + LINE + SPEED + "stops = 5.0\n", r"\[path\.speed\]\.stops = 5\.0 is not a list"),
    "cruise-string": (PATH_RUN + LINE + SPEED.replace("cruise = 1.0", 'cruise = "1"'), r"cruise = '1' is not a number"),
    "length-bool": (PATH_RUN + LINE.replace("10.0", "true") + SPEED, "line length = True is not a number"),
    "route-cruise-bool": (PATH_RUN + '[path]\nroute = "iso_lane_change"\ncruise = true\n', "cruise = True"),
    "fall-bool": ("[limits]\nfall_angle_deg = true\n", r"limits\.fall_angle_deg"),
    "rtol-nan": ('[solver]\nmethod = "dop853"\nrtol = nan\n', r"solver\.rtol"),
}


@pytest.mark.parametrize("case", sorted(STRICT))
def test_lax_or_non_finite_values_are_scenario_errors_naming_the_key(case, tmp_path):
    body, pattern = STRICT[case]
    with pytest.raises(ScenarioError, match=pattern):
        _load(tmp_path, body)


def test_path_library_is_strict():
    with pytest.raises(PathError, match=r"stops = 5\.0 is not a list"):
        SpeedProfile(10.0, 1.0, 1.0, 1.0, 5.0)  # type: ignore[arg-type]  # was a TypeError
    with pytest.raises(PathError, match="line length = True"):
        Line(True)
    with pytest.raises(PathError, match="closed = 'no' is not a boolean"):
        Waypoints([[0, 0], [5, 0], [5, 5]], closed="no")  # type: ignore[arg-type]
    with pytest.raises(PathError, match=r"waypoints\[1\]"):
        Waypoints([[0, 0], [5, True]])
    with pytest.raises(PathError, match="cruise = '3' is not a number"):
        route("iso_lane_change", "3")  # type: ignore[arg-type]
    with pytest.raises(PathError, match="unknown route 3"):
        route(3)  # type: ignore[arg-type]
    with pytest.raises(PathError, match=r"segments\[0\]\.closed = 'false'"):
        path_from_dict({"segments": [{"type": "waypoints", "points": [[0, 0], [1, 0]], "closed": "false"}]})
    # numpy numbers are numbers: the library API keeps taking them
    assert Line(np.float64(2.0)).length == 2.0
    assert SpeedProfile(np.int64(10), 1.0, 1.0, 1.0, np.array([5.0])).stops.tolist() == [5.0]


# ------------------------------------------------------------------ item 10: physical bounds
@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: Unicycle(R=1e-9), "R"),
        (lambda: Unicycle(r_b=1e-9), "r_b"),
        (lambda: Unicycle(r_s=1e-9), "r_s"),
        (lambda: RollingDisc(R=1e-9), "R"),
        (lambda: WhippleBicycle(rF=1e-9), "rF"),
        (lambda: WhippleBicycle(rR=1e-9), "rR"),
    ],
)
def test_a_radius_of_a_nanometre_is_refused_at_construction(make, name):
    with pytest.raises(
        InvalidParameterError, match=rf"{name}=1e-09 is below its lower bound 0\.001 m .*radius below 1 mm"
    ):
        make()


def test_radius_bound_is_the_documented_one():
    for cls in (Unicycle, RollingDisc, WhippleBicycle):
        radii = [p for p in cls.parameters if p.unit == "m" and "radius" in p.description]
        assert radii, cls
        for p in radii:
            assert p.lower == MIN_RADIUS == 1e-3
            assert p.check(MIN_RADIUS) == MIN_RADIUS
            assert p.bounds_text() == ">= 0.001"


def test_parameter_open_bounds():
    p = Parameter("C", 1.3, "", "shape", lower=1.0, upper=2.0, lower_open=True, upper_open=True, reason="why")
    assert p.check(1.5) == 1.5
    for bad, text in ((1.0, "give a value above 1"), (2.0, "give a value below 2"), (0.5, "lower bound 1")):
        with pytest.raises(InvalidParameterError, match=text):
            p.check(bad)
    with pytest.raises(InvalidParameterError, match=r"\(shape: why\)"):
        p.check(3.0)
    assert p.bounds_text() == "(1, 2)"
    half = Parameter("f", 0.0, "", "f", positive=False, lower=0.0, upper=1.0, upper_open=True)
    assert half.bounds_text() == "[0, 1)" and half.check(0.0) == 0.0


def test_the_benchmark_bicycle_and_table_2_pass_the_new_checks():
    WhippleBicycle()
    WhippleBicycle(**BENCHMARK)
    for p in WhippleBicycle.parameters:
        assert p.check(BENCHMARK[p.name]) == BENCHMARK[p.name]
    for p in Unicycle.parameters:
        assert p.check(TABLE_2[p.name]) == TABLE_2[p.name]
    Unicycle(**TABLE_2)
    # the self-stable-range sweep's trails (0.02 ... 0.14 m) and an upright negative trail
    for c in (0.02, 0.14, -0.5):
        WhippleBicycle(c=c)


def test_a_trail_that_swings_the_front_contact_behind_the_rear_is_refused():
    w = BENCHMARK["w"]
    with pytest.raises(InvalidParameterError, match=r"c=-1\.5 m \(trail\).*w \+ c = -0\.48 m.*give a trail c > -w"):
        WhippleBicycle(c=-1.5)
    with pytest.raises(InvalidParameterError, match="trail"):
        WhippleBicycle(c=-w)
    WhippleBicycle(c=-0.99 * w)


@pytest.mark.parametrize("name", ["zB", "zH"])
def test_a_mass_centre_below_the_ground_is_refused(name):
    with pytest.raises(InvalidParameterError, match=rf"{name}=0\.2 m puts the .* below the ground"):
        WhippleBicycle(**{name: 0.2})
    with pytest.raises(InvalidParameterError, match=name):
        WhippleBicycle(**{name: 0.0})


def test_magic_formula_shape_factor_lies_in_the_open_interval_1_2():
    for bad in (0.5, 1.0, 2.0, 3.0):
        with pytest.raises(InvalidParameterError, match="shape_factor"):
            MagicFormulaTyre(shape_factor=bad)
    for good in (1.01, 1.3, 1.65, 1.99):
        assert MagicFormulaTyre(shape_factor=good).shape_factor == good
    # the reason: with C > 2 the force reverses sign at large slip, with C < 2 it keeps it
    p = dict(MagicFormulaTyre().values())
    kappa = np.linspace(0.01, 50.0, 2000)
    fx_bad, _ = MagicFormulaTyre.coefficients(kappa, 0 * kappa, 0 * kappa, {**p, "shape_factor": 2.4})
    fx_good, _ = MagicFormulaTyre.coefficients(kappa, 0 * kappa, 0 * kappa, {**p, "shape_factor": 1.99})
    assert np.min(fx_bad) < -0.1 and np.min(fx_good) > 0


def test_tyre_mu_and_rolling_resistance_ranges():
    assert MAX_MU == 5.0
    assert LinearTyre(mu=MAX_MU).mu == 5.0
    for bad in (0.0, -0.1, 5.01, 100.0):
        with pytest.raises(InvalidParameterError, match="mu="):
            LinearTyre(mu=bad)
    assert LinearTyre(rolling_resistance=0.0).rolling_resistance == 0.0
    assert LinearTyre(rolling_resistance=0.99).rolling_resistance == 0.99
    for bad in (1.0, 50.0, -0.01):
        with pytest.raises(InvalidParameterError, match="rolling_resistance="):
            LinearTyre(rolling_resistance=bad)
    with pytest.raises(ScenarioError, match="shape_factor=3 is above its upper bound 2"):
        tyre_from_dict({"law": "magic_formula", "shape_factor": 3.0})


def test_tyre_presets_pass():
    LinearTyre()
    MagicFormulaTyre()
    for mu in (0.1, 0.5, 0.8):  # ice, wet, dry asphalt (the set 3 scenarios)
        MagicFormulaTyre(mu=mu)


def test_tolerances_below_one_and_only_where_they_apply():
    assert get_solver("dop853", rtol=0.5, atol=5e-4).rtol == 0.5
    for name in ("rtol", "atol"):
        for bad in (1.0, 10.0):
            with pytest.raises(
                InvalidInputError, match=rf"{name}={bad:g} is not below {1 if name == 'rtol' else 0.001}"
            ):
                get_solver("dop853", **{name: bad})
            with pytest.raises(InvalidInputError, match=name):
                get_solver("radau", **{name: bad})
    with pytest.raises(InvalidInputError, match="rtol=1e-06 does not apply to method='rk4'"):
        get_solver("rk4", rtol=1e-6)
    assert get_solver("rk4").name == "rk4"


def test_simulate_refuses_a_tolerance_the_method_ignores(unicycle):
    from appell.simulate import simulate

    x0 = unicycle.initial_state(speed=5.0, theta=0.05)
    with pytest.raises(InvalidInputError, match="atol=1e-06 does not apply"):
        simulate(unicycle, x0, 0.01, 1e-3, method="rk4", atol=1e-6)
    with pytest.raises(InvalidInputError, match="rtol=2 is not below 1"):
        simulate(unicycle, x0, 0.01, 1e-3, method="dop853", rtol=2.0)


IGNORED = {
    "gains-under-path": (
        PATH_RUN.replace('"path"\n', '"path"\ngains = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n') + LINE + SPEED,
        r"controller\.gains: .*type = 'path' ignores them",
    ),
    "preview-under-pd": ("[controller]\npreview = 1.0\n", r"controller\.preview: .*type = 'pd' ignores it"),
    "gains-under-none": ('[controller]\ntype = "none"\ngains = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n', "controller.gains"),
    "limits-without-controller": (
        '[controller]\ntype = "none"\n[limits]\nflywheel_rate = 30.0\n',
        r"limits\.flywheel_rate: .*type = 'none' applies none",
    ),
    "limits-without-default-controller": (
        '[model]\nname = "whipple"\n[controller]\ntype = "default"\n[limits]\ntorque_Nm = 5.0\n',
        r"limits\.torque_Nm: .*is none for whipple",
    ),
    "operating-point-under-path": (
        PATH_RUN + LINE + SPEED + "[operating_point]\nspeed = 5.0\n",
        r"operating_point\.speed: a path run starts",
    ),
    "rtol-with-rk4": ("[solver]\nrtol = 1e-6\n", r"solver\.rtol: rtol does not apply to method = 'rk4'"),
    "atol-ten": ('[solver]\nmethod = "radau"\natol = 10.0\n', r"solver\.atol: atol=10 is not below 0\.001"),
    "bicycle-wheel-base": (
        '[model]\nname = "whipple"\nw = 1e-9\n[controller]\ntype = "none"\n',
        r": model: parameter w=1e-09 m \(wheel base\).*the wheels would overlap",
    ),
    "bicycle-trail": (
        '[model]\nname = "whipple"\nc = -2.0\n[controller]\ntype = "none"\n',
        r": model: parameter c=-2 m \(trail\)",
    ),
    "bicycle-rider-below-ground": (
        '[model]\nname = "whipple"\nzB = 0.3\n[controller]\ntype = "none"\n',
        r"model: parameter zB=0\.3 m puts the rear body \(rider\) mass centre at or below the ground",
    ),
    "bicycle-rF-tiny": ('[model]\nname = "whipple"\nrF = 1e-9\n[controller]\ntype = "none"\n', r"model\.rF: rF=1e-09"),
    "tyre-mu-absurd": ("[tyre]\nmu = 50.0\n", r"tyre\.mu: mu=50 is above its upper bound 5"),
    "tyre-rolling-resistance": ("[tyre]\nrolling_resistance = 2.0\n", r"tyre\.rolling_resistance"),
}


@pytest.mark.parametrize("case", sorted(IGNORED))
def test_ignored_or_impossible_scenarios_are_refused(case, tmp_path):
    body, pattern = IGNORED[case]
    with pytest.raises(ScenarioError, match=pattern):
        _load(tmp_path, body)


def test_a_sweep_axis_into_an_impossible_value_is_refused(tmp_path):
    f = tmp_path / "sw.toml"
    f.write_text(
        'kind = "linear"\n[base.model]\nname = "whipple"\n[base.controller]\ntype = "none"\n'
        '[axes."model.c"]\nvalues = [0.08, -2.0]\n'
    )
    with pytest.raises(ScenarioError, match=r"axes\.model\.c: model\.c = -2 makes the run invalid: model: .*trail"):
        load_sweep(f)
    f.write_text('[axes."solver.rtol"]\nvalues = [1e-6]\n')
    with pytest.raises(ScenarioError, match="rtol does not apply"):
        load_sweep(f)


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_shipped_scenarios_still_load(name):
    sc = load_scenario(name)
    assert sc.solver.t_final > 0


@pytest.mark.parametrize("name", sorted(shipped_sweeps()))
def test_shipped_sweeps_still_load(name):
    assert load_sweep(name).n_runs >= 1


def test_lane_change_limits_stay_accepted():
    sc = load_scenario("lane-change")
    assert sc.limits.torque_Nm == 5.0 and sc.limits.flywheel_rate == 300.0
    assert math.isfinite(sc.limits.torque_Nm)


def test_path_follower_options_are_finite_numbers():
    from appell.control.pathfollow import PathFollower

    rt = route("iso_lane_change")
    for options, text in (
        ({"preview": math.inf}, "preview=inf is not finite"),
        ({"preview": True}, "preview=True is not a number"),
        ({"input_weight": 0.0}, "input_weight=0 must be positive"),
        ({"speed_gain": -1.0}, "speed_gain=-1 is negative"),
        ({"weights": {"theta": math.nan}}, r"weights\['theta'\]=nan is not finite"),
        ({"hold_input": 1}, "hold_input=1 is not a boolean"),
    ):
        with pytest.raises(InvalidInputError, match=text):
            PathFollower(rt.path, rt.speed, **options)
    assert PathFollower(rt.path, rt.speed, preview=0.0, weights={"theta": 2}).preview == 0.0


def test_actuator_limits_are_not_booleans(unicycle):
    from appell.control.limits import limits_arrays

    for torque, rate in ((True, None), ({"M_w": True}, None), (None, True), ([5.0, True, 5.0], None)):
        with pytest.raises(InvalidInputError, match="is not a number"):
            limits_arrays(unicycle, torque, rate)
    torque, _, _ = limits_arrays(unicycle, {"M_w": 5.0}, 300.0)
    assert torque.tolist() == [5.0, math.inf, math.inf]


def test_waypoints_still_take_numpy_rows():
    w = Waypoints([np.array([0.0, 0.0]), np.array([5.0, 0.0]), np.array([5.0, 5.0])])
    assert w.length > 10.0
    with pytest.raises(PathError, match=r"waypoints\[1\]"):
        Waypoints([np.array([0.0, 0.0]), np.array([True, False])])
