"""Validate once, at the boundary (issue #23, item 6).

A value of a scenario file is checked where it enters (the scenario's pydantic model) and
then trusted on the way to the kernel: the model made from the file does not check its
parameters again, the PD law made from its gains does not check them again (nor when it is
bound), and the run starts from the initial state the validation computed. The checks are
counted by wrapping every helper that could check the value. Called from Python, the same
constructors check every value as before.
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

import appell._validate as validate
import appell.simulate.controller as controller_module
from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.protocol import Parameter

_GAINS = [15.0, 15.0, 30.0, 15.0, 15.0, 15.0]
_FILE = f"""
[model]
m_w = 2.0
[operating_point]
speed = 5.0
[initial]
theta_deg = 5.0
[controller]
type = "pd"
gains = {_GAINS}
[solver]
method = "rk4"
dt = 0.01
t_final = 0.05
"""


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> Counter[str]:
    """Counts of the checks each traced value meets (whichever helper does it)."""
    counts: Counter[str] = Counter()
    traced = {"m_w", "speed", "theta", "mu", "cornering_stiffness"}
    parameter_check = Parameter.check
    finite = validate.finite
    check_gain = controller_module.check_gain

    def counting_parameter_check(self: Parameter, value: object, **options: object) -> float:
        if self.name in traced:
            counts[self.name] += 1
        return parameter_check(self, value, **options)  # type: ignore[arg-type]

    def counting_finite(name: str, value: object) -> float:
        key = {"gain #1": "gain", "gain p_w": "gain"}.get(name, name)
        if key in traced or key == "gain":
            counts[key] += 1
        return finite(name, value)

    def counting_check_gain(name: str, value: object) -> float:
        if name in ("#1", "p_w"):
            counts["gain"] += 1
        return finite(f"gain {name}", value)  # the helper's own check, not counted twice

    import appell.scenario.sections as sections

    check_gains = getattr(sections, "_check_gains", None)

    def counting_check_gains(gains: tuple[float, ...]) -> tuple[float, ...]:
        counts["gain"] += 1  # the section checks gains[0] (p_w) among the others
        assert check_gains is not None
        return check_gains(gains)  # type: ignore[no-any-return]

    # the run's times and tolerances: the [solver] section's checks and simulate's
    import appell.simulate.api as api
    import appell.simulate.solvers.base as solvers_base

    positive = api._positive
    section_finite = sections._finite
    check_tolerance = solvers_base.check_tolerance
    times = {0.01: "dt", 0.05: "t_final"}  # the values of the files below, by what they are

    def counting_positive(name: str, value: object) -> float:
        counts[name] += 1
        return positive(name, value)

    def counting_section_finite(value: float) -> float:
        if value in times:
            counts[times[value]] += 1
        return section_finite(value)

    def counting_check_tolerance(name: str, value: object) -> float:
        counts[name] += 1
        return check_tolerance(name, value)

    check_gain_rows = controller_module.check_gain_rows

    def counting_check_gain_rows(names: object, rows: object) -> None:
        counts["gain"] += 1  # a batch's gain rows (p_w among them)
        return check_gain_rows(names, rows)  # type: ignore[arg-type]

    monkeypatch.setattr(controller_module, "check_gain_rows", counting_check_gain_rows)
    monkeypatch.setattr(api, "_positive", counting_positive)
    monkeypatch.setattr(sections, "_finite", counting_section_finite)
    # the sampled loop's rate, delay and step, and a DC motor's values
    import appell.actuators.motors as motors
    import appell.control.sampled as sampled

    rate, delay, divides, motor_value = sampled._rate, sampled._delay, sampled.divides_period, motors._positive

    def counting_rate(value: object) -> float:
        counts["rate_hz"] += 1
        return rate(value)

    def counting_delay(value: object) -> int:
        counts["delay_samples"] += 1
        return delay(value)

    def counting_divides(rate_hz: float, dt: float) -> bool:
        counts["sample step"] += 1
        return divides(rate_hz, dt)

    def counting_motor_value(name: str, value: object, **options: bool) -> float:
        counts[f"motor {name}"] += 1
        return motor_value(name, value, **options)

    monkeypatch.setattr(sampled, "_rate", counting_rate)
    monkeypatch.setattr(sampled, "_delay", counting_delay)
    monkeypatch.setattr(sampled, "divides_period", counting_divides)
    monkeypatch.setattr(motors, "_positive", counting_motor_value)
    import appell.models.components as components

    monkeypatch.setattr(components, "_parsed_laws", {}, raising=False)  # laws parsed by earlier tests
    monkeypatch.setattr(Parameter, "check", counting_parameter_check)
    monkeypatch.setattr(sections, "_check_gains", counting_check_gains, raising=False)
    for module in list(sys.modules.values()):
        if getattr(module, "finite", None) is finite:
            monkeypatch.setattr(module, "finite", counting_finite)
        if getattr(module, "check_gain", None) is check_gain:
            monkeypatch.setattr(module, "check_gain", counting_check_gain)
        if getattr(module, "check_tolerance", None) is check_tolerance:
            monkeypatch.setattr(module, "check_tolerance", counting_check_tolerance)
    return counts


def test_a_scenario_value_is_checked_once_on_its_way_to_the_kernel(counted: Counter[str], tmp_path: Path) -> None:
    from appell.scenario import load_scenario

    path = tmp_path / "once.toml"
    path.write_text(_FILE)
    sc = load_scenario(path)
    sol = sc.run()
    assert sol.status == "finished"
    # a parameter, an operating-point keyword, an initial state, a gain and the times: one check each
    assert dict(counted) == {"m_w": 1, "speed": 1, "theta": 1, "gain": 1, "dt": 1, "t_final": 1}


def test_an_adaptive_run_checks_its_times_and_tolerances_once(counted: Counter[str], tmp_path: Path) -> None:
    from appell.scenario import load_scenario

    path = tmp_path / "adaptive.toml"
    path.write_text(_FILE.replace('method = "rk4"', 'method = "dop853"\nrtol = 1e-8\natol = 1e-10'))
    sol = load_scenario(path).run()
    assert sol.status == "finished"
    assert sol.meta["method"] == "dop853"
    assert {k: counted[k] for k in ("dt", "t_final", "rtol", "atol")} == {"dt": 1, "t_final": 1, "rtol": 1, "atol": 1}


def test_a_sweep_run_checks_its_gains_times_and_tolerances_once(counted: Counter[str]) -> None:
    from appell.sweep.rows import evaluate
    from appell.sweep.spec import spec_from_dict

    base = {
        "controller": {"type": "pd", "gains": _GAINS},
        "operating_point": {"speed": 5.0},
        "initial": {"theta_deg": 5.0},
        "solver": {"method": "dop853", "dt": 0.01, "t_final": 0.05, "rtol": 1e-8, "atol": 1e-10},
    }
    spec = spec_from_dict({"base": base, "axes": {"controller.p_b": {"values": [30.0]}}}, "once.toml")
    counted.clear()  # the spec's own checks of its design's extremes are the client's; count a worker's run
    df = evaluate(spec, threads=1)
    assert list(df["status"]) == ["finished"]
    # the scenario of the run checks each value once; the batch (gain rows, times, solver) trusts them
    assert {k: counted[k] for k in ("gain", "dt", "t_final", "rtol", "atol")} == dict.fromkeys(
        ("gain", "dt", "t_final", "rtol", "atol"), 1
    )


def test_gain_rows_from_python_are_still_checked() -> None:
    from appell.control import PD
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate_batch

    model = Unicycle()
    x0 = model.initial_state(speed=5.0, theta=0.05)
    rows = np.array([_GAINS, [*_GAINS[:2], np.nan, *_GAINS[3:]]])
    with pytest.raises(InvalidInputError, match="p_b"):
        simulate_batch(model, x0, 0.05, 0.01, PD(), gains=rows)


def test_a_tyre_law_value_is_checked_once_on_its_way_to_the_kernel(counted: Counter[str], tmp_path: Path) -> None:
    from appell.scenario import load_scenario

    path = tmp_path / "tyre.toml"
    path.write_text(_FILE + '[tyre]\nlaw = "linear"\nmu = 0.9\ncornering_stiffness = 600.0\n')
    sc = load_scenario(path)
    sol = sc.run()
    assert sol.status == "finished"
    assert sc.make_model().params["mu"] == 0.9
    # by the law where the [tyre] section enters; the model made from it (every time) trusts it
    assert (counted["mu"], counted["cornering_stiffness"]) == (1, 1)


_MOTOR = (
    "resistance = 0.6\ninductance = 3e-4\ntorque_constant = 0.05\ngear_ratio = 4.0\nrotor_inertia = 1e-5\n"
    "voltage_limit = 24.0\ncurrent_limit = 25.0\n"
)


def test_sampling_and_motor_values_are_checked_once_by_their_sections(counted: Counter[str], tmp_path: Path) -> None:
    from appell.scenario import load_scenario

    path = tmp_path / "loop.toml"
    path.write_text(_FILE + "[sampling]\nrate_hz = 50.0\ndelay_samples = 1\n[motors.M_b]\n" + _MOTOR)
    sc = load_scenario(path)
    sol = sc.run()
    assert sol.status == "finished"
    assert sol.meta["sampling"] == {"rate_hz": 50.0, "delay_samples": 1}
    assert sc.motor_models()["M_b"].resistance == 0.6
    # the [sampling] and [motors.M_b] sections check rate, delay and each motor value (their types
    # and bounds); the Sampled loop, its binding and the DC motors trust them: no second check.
    # The step's fit to the sample period is checked once, by the scenario
    mine = ("rate_hz", "delay_samples", "sample step", "dt", "t_final", "gain")
    assert {k: v for k, v in counted.items() if k in mine or k.startswith("motor ")} == {
        "sample step": 1,
        "dt": 1,
        "t_final": 1,
        "gain": 1,
    }


def test_sampling_and_motor_values_from_python_are_still_checked() -> None:
    from appell.actuators import DCMotor
    from appell.control import PD
    from appell.control.sampled import Sampled
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate

    with pytest.raises(InvalidInputError, match="rate_hz=-5"):
        Sampled(PD(), rate_hz=-5.0)
    with pytest.raises(InvalidInputError, match="delay_samples=-1"):
        Sampled(PD(), rate_hz=50.0, delay_samples=-1)
    with pytest.raises(InvalidParameterError, match="resistance"):
        DCMotor(-0.6, 3e-4, 0.05, 4.0, 1e-5, 24.0, 25.0)
    model = Unicycle()
    law = Sampled(PD(), rate_hz=30.0).bind(model)
    assert (law.rate_hz, law.delay_samples) == (30.0, 0)
    with pytest.raises(InvalidInputError, match="does not divide the sample period"):
        simulate(model, model.initial_state(speed=5.0, theta=0.05), 0.05, 0.01, law)


def test_tyre_values_from_python_are_still_checked() -> None:
    from appell.models.tyre import LinearTyre
    from appell.models.tyre_unicycle import TyreUnicycle

    with pytest.raises(InvalidParameterError, match="mu"):
        LinearTyre(mu=-0.5)
    with pytest.raises(InvalidParameterError, match="mu"):
        TyreUnicycle(mu=-0.5)  # a field given to the model is checked (by the law it makes)
    assert TyreUnicycle(tyre=LinearTyre(mu=0.4)).params["mu"] == 0.4


def test_simulate_from_python_still_checks_times_and_tolerances() -> None:
    from appell._validate import values_checked
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate

    model = Unicycle()
    x0 = model.initial_state(speed=5.0, theta=0.05)
    with pytest.raises(InvalidInputError, match=r"dt=-0\.01 must be a positive"):
        simulate(model, x0, 0.05, -0.01)
    with pytest.raises(InvalidInputError, match="rtol=1e-20 is below"):
        simulate(model, x0, 0.05, 0.01, method="dop853", rtol=1e-20)
    # trusted are the very objects a boundary checked, not another value (nor an equal pair of others)
    dt, t_final = 0.01, 0.05
    with values_checked(dt=dt, t_final=t_final), pytest.raises(InvalidInputError, match="larger than t_final"):
        simulate(model, x0, dt, t_final)
    with values_checked(rtol=1e-8), pytest.raises(InvalidInputError, match="atol=2 is not below"):
        simulate(model, x0, 0.05, 0.01, method="dop853", rtol=1e-8, atol=2.0)


def test_a_scenario_with_an_unvalidated_solver_section_is_checked_by_simulate() -> None:
    from appell.scenario import Scenario, SolverSection

    sc = Scenario.model_validate({"solver": {"method": "rk4", "dt": 0.01, "t_final": 0.05}})
    bad = sc.model_copy(update={"solver": SolverSection.model_construct(method="rk4", dt=0.01, t_final=0.055)})
    with pytest.raises(InvalidInputError, match="not a whole number of steps"):
        bad.run()


def test_the_trusted_path_runs_what_the_python_api_runs(tmp_path: Path) -> None:
    from appell.control import PD
    from appell.models.unicycle import Unicycle
    from appell.scenario import load_scenario
    from appell.simulate import simulate

    path = tmp_path / "once.toml"
    path.write_text(_FILE)
    sol = load_scenario(path).run()
    model = Unicycle(m_w=2.0)
    x0 = model.initial_state(speed=5.0, theta=np.radians(5.0))
    ref = simulate(model, x0, 0.05, 0.01, PD(*_GAINS), method="rk4", fall_angle=model.fall.limit)
    np.testing.assert_array_equal(sol.x, ref.x)
    np.testing.assert_array_equal(sol.u, ref.u)


def test_python_callers_are_still_checked() -> None:
    from appell._validate import CheckedValues
    from appell.control import PD
    from appell.control.pd import pd_factory
    from appell.models.unicycle import Unicycle

    with pytest.raises(InvalidParameterError, match="m_w"):
        Unicycle(m_w=-1.0)
    with pytest.raises(InvalidInputError, match="gain #2"):
        PD(1.0, float("nan"))
    with pytest.raises(InvalidInputError, match="gain #1"):
        pd_factory(None, (float("inf"),) * 6)  # a plain tuple is not trusted
    assert pd_factory(None, CheckedValues(_GAINS)).gains == tuple(_GAINS)


def test_a_copy_with_another_model_section_is_checked_again() -> None:
    from appell.scenario import ModelSection, Scenario

    sc = Scenario.model_validate({"model": {"m_w": 2.0}})
    assert sc.make_model().params["m_w"] == 2.0
    # model_copy does not validate: the section it brings was never checked, so it is here
    bad = sc.model_copy(update={"model": ModelSection(m_w=-1.0)})
    with pytest.raises(InvalidParameterError, match="m_w"):
        bad.make_model()
    # and a copy starts from its own initial state, not the one validated for the original
    moved = sc.model_copy(update={"initial": type(sc.initial)(theta=0.2)})
    _, x0, _ = moved.build()
    assert x0[moved.model_class().state_names.index("theta")] == 0.2
