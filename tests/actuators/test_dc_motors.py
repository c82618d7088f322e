"""DC motors between the law and the unicycle (issue #24, item 5).

The torque-speed envelope of one motor against its closed form; the compiled kernel against
the Python reference; the wheel motor's shaft speed is the relative rate the model declares;
Table 3 set 2 through generous motors keeps its peak torques; an undersized balancing-flywheel
motor (no-load speed 120 rad/s) makes it fall, and the summary says that the motor saturated.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from appell.actuators import Actuated, DCMotor, shaft_speeds
from appell.cli import main
from appell.control import PD
from appell.errors import InvalidInputError, InvalidParameterError
from appell.scenario import load_scenario
from appell.simulate import simulate, simulate_batch

SET2 = "table3-set2"
#: The undersized balancing-flywheel motor of the shipped scenario (24 V through N k_t = 0.2 N m/A).
SMALL = dataclasses.asdict(load_scenario("table3-set2-small-motor").motor_models()["M_b"])


@pytest.fixture(scope="module")
def set2():
    """Table 3 set 2 (model, x0, PD law) and its plain 20 s run."""
    sc = load_scenario(SET2)
    model, x0, law = sc.build()
    return model, x0, law, simulate(model, x0, 20.0, 1e-3, controller=law, method="rk4")


def test_the_motor_delivers_its_torque_speed_envelope():
    m = DCMotor(**SMALL)
    gk = 4.0 * 0.05
    assert m.no_load_speed == pytest.approx(24.0 / gk) and m.stall_torque == pytest.approx(gk * 25.0)
    assert m.electrical_time_constant == pytest.approx(3e-4 / 0.6) and m.reflected_inertia == pytest.approx(16e-5)
    speeds = np.linspace(-150.0, 150.0, 61)
    # the largest torque at each speed: current limit, or what the supply drives through R against the back-EMF
    ceiling = gk * np.minimum(25.0, (24.0 - gk * speeds) / 0.6)
    floor = gk * np.maximum(-25.0, (-24.0 - gk * speeds) / 0.6)
    assert np.allclose(m.deliver(1e3, speeds), ceiling) and np.allclose(m.deliver(-1e3, speeds), floor)
    # inside the envelope the command goes through unchanged
    assert np.allclose(m.deliver(0.5, np.array([0.0, 50.0, -100.0])), 0.5)
    # at the no-load speed no positive torque is left; past it the back-EMF brakes whatever is asked
    assert m.deliver(1.0, m.no_load_speed) == pytest.approx(0.0, abs=1e-12)
    assert m.deliver(1.0, 1.5 * m.no_load_speed) < 0.0


def test_the_wheel_motor_turns_at_the_relative_rate_the_model_declares(unicycle):
    x = unicycle.initial_state(speed=5.0)
    w = shaft_speeds(unicycle, x)
    names = list(unicycle.input_names)
    f = unicycle.rhs(x)
    idx = {n: i for i, n in enumerate(unicycle.state_names)}
    # rolling upright at v: the wheel spins at v / R relative to the body, which does not pitch
    assert w[names.index("M_w")] == pytest.approx(5.0 / unicycle.params["R"])
    assert w[names.index("M_w")] == pytest.approx(f[idx["phi"]] - f[idx["gamma"]])
    assert w[names.index("M_b")] == pytest.approx(f[idx["alpha"]])
    # the tyre-contact variants declare the same shaft speeds
    from appell.models.components import motors_of
    from appell.models.tyre_unicycle import LaggedMagicFormulaTyreUnicycle, TyreUnicycle

    for cls in (TyreUnicycle, LaggedMagicFormulaTyreUnicycle):
        assert motors_of(cls).shaft_coordinates("M_w") == ("phi", "gamma")
        assert motors_of(cls).shaft_coordinates("M_s") == ("beta", None)


def test_the_compiled_kernel_is_the_python_reference(unicycle):
    x0 = unicycle.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    motors = {"M_b": DCMotor(**SMALL), "M_w": DCMotor(0.3, 1e-4, 0.05, 10.0, 1e-5, 48.0, 3.0)}
    law = Actuated(PD(), motors).bind(unicycle)
    sol = simulate(unicycle, x0, 0.3, 1e-3, controller=law, method="rk4")
    ref = simulate(unicycle, x0, 0.3, 1e-3, controller=law, method="rk4-python")
    assert sol.meta["backend"] == "compiled" and ref.meta["backend"] != "compiled"
    assert np.max(np.abs(sol.x - ref.x)) < 1e-10 and np.max(np.abs(sol.u - ref.u)) < 1e-10
    # the wheel motor's 3 A limit (1.5 N m) bit: delivered is the clipped command, and the report says so
    assert sol.meta["motors"]["M_w"]["first_limit"] == "current"
    assert np.max(np.abs(sol["M_w_delivered"])) == pytest.approx(10.0 * 0.05 * 3.0)
    assert np.max(np.abs(sol["M_w_cmd"])) > 1.5
    # the columns satisfy the motor's equations: V = R i + N k_t omega, tau = N k_t i
    w = shaft_speeds(unicycle, sol.x)[:, 0]
    assert np.allclose(sol["M_w_voltage"], 0.3 * sol["M_w_current"] + 0.5 * w)
    assert np.allclose(sol["M_w_delivered"], 0.5 * sol["M_w_current"])
    # a batch runs the same kernel (each run its own row)
    batch = simulate_batch(unicycle, np.stack([x0, x0]), 0.3, 1e-3, controller=law)
    assert np.max(np.abs(batch.x_final - sol.x[-1])) < 1e-12


def test_generous_motors_change_the_peak_torques_of_set_2_by_under_10_percent(set2):
    model, x0, law, plain = set2
    peaks = np.max(np.abs(plain.u), axis=0)
    speeds = np.max(np.abs(shaft_speeds(model, plain.x)), axis=0)
    gk, r = 0.25, 0.2
    motors = {}
    for k, name in enumerate(model.input_names):  # twice the torque and the voltage the plain run needs
        current = 2.0 * peaks[k] / gk
        motors[name] = DCMotor(r, 1e-4, 0.05, 5.0, 1e-5, 2.0 * (r * current + gk * speeds[k]), current)
    sol = simulate(model, x0, 20.0, 1e-3, controller=Actuated(law, motors))
    assert plain.status == sol.status == "finished"
    change = np.abs(np.max(np.abs(sol.u), axis=0) - peaks) / peaks
    assert np.all(change < 0.10), change
    assert not any(entry["saturated"] for entry in sol.meta["motors"].values())
    assert all(entry["quasi_static"] for entry in sol.meta["motors"].values())  # L/R = 0.5 ms < dt


def test_an_undersized_flywheel_motor_makes_set_2_fall_and_says_it_saturated(set2):
    model, x0, law, plain = set2
    motor = DCMotor(**SMALL)
    # the plain run winds the balancing flywheel up past this motor's no-load speed: nothing limits it
    alpha = np.abs(shaft_speeds(model, plain.x)[:, list(model.input_names).index("M_b")])
    assert plain.status == "finished" and alpha.max() > motor.no_load_speed
    crossing = float(plain.t[np.argmax(alpha > motor.no_load_speed)])
    sol = simulate(model, x0, 20.0, 1e-3, controller=Actuated(law, {"M_b": motor}))
    entry = sol.summary()["motors"]["M_b"]
    assert sol.status == "fell" and 6.0 < sol.t_final < 10.0  # the issue: "falls at about 8 s"
    assert entry["saturated"] and entry["first_limit"] == "voltage"
    # it saturates before its flywheel could reach the no-load speed the plain run passes, then falls
    assert entry["first_saturation_time"] <= crossing < sol.t_final
    assert entry["peak_shaft_speed"] <= motor.no_load_speed
    assert entry["voltage_limit_fraction"] > 0.0


def test_appell_simulate_says_which_motor_saturated_when(tmp_path, capsys):
    from appell.scenario import shipped_scenarios

    text = Path(shipped_scenarios()["table3-set2-small-motor"]).read_text()
    assert SMALL["voltage_limit"] / (SMALL["gear_ratio"] * SMALL["torque_constant"]) == pytest.approx(120.0)
    path = tmp_path / "small.toml"
    path.write_text(
        text.replace("t_final = 20.0", "t_final = 9.0").replace('"table3-set2-small-motor"', '"small"')
        + "figures = false\n"
    )
    main(["simulate", str(path), "--out", str(tmp_path / "out")])
    out = " ".join(capsys.readouterr().out.split())
    sol = load_scenario(str(path)).run()
    entry = sol.meta["motors"]["M_b"]
    assert f"saturated first at t = {entry['first_saturation_time']:.3f} s (voltage limit)" in out
    assert "motor M_b (no-load 120 rad/s" in out
    written = np.genfromtxt(tmp_path / "out" / "small_motors.csv", delimiter=",", names=True)
    assert written.dtype.names == ("t", "M_b_current", "M_b_voltage", "M_b_delivered", "M_b_cmd")
    assert np.allclose(written["M_b_current"], sol["M_b_current"])


def test_bad_motors_are_refused_naming_the_value(unicycle):
    for key, bad in (("resistance", -0.6), ("voltage_limit", math.inf), ("current_limit", math.nan)):
        with pytest.raises(InvalidParameterError, match=f"DCMotor {key}="):
            DCMotor(**{**SMALL, key: bad})
    with pytest.raises(InvalidParameterError, match="inductance=True is not a number"):
        DCMotor(**{**SMALL, "inductance": True})
    with pytest.raises(InvalidInputError, match="has inputs M_w, M_b, M_s"):
        Actuated(PD(), {"M_x": DCMotor(**SMALL)}).bind(unicycle)
    with pytest.raises(InvalidInputError, match="one Actuated"):
        Actuated(Actuated(PD(), {"M_b": DCMotor(**SMALL)}), {"M_w": DCMotor(**SMALL)})
    from appell.models.registry import model_class

    whipple = model_class("whipple")()
    with pytest.raises(InvalidInputError, match="no flywheel or relative rate"):
        Actuated(PD(), {"T_delta": DCMotor(**SMALL)}).bind(whipple)


def test_a_winding_slower_than_the_step_is_said_not_hidden(unicycle):
    from appell.actuators import motor_report, motor_summary_line

    slow = DCMotor(**{**SMALL, "inductance": 6e-3})  # L/R = 10 ms against a 1 ms step
    x = np.stack([unicycle.initial_state(speed=5.0)] * 3)
    u = np.zeros((3, 3))
    entry = motor_report(unicycle, {"M_b": slow}, np.array([0.0, 1e-3, 2e-3]), x, u, dt=1e-3)["M_b"]
    assert entry["quasi_static"] is False and entry["electrical_time_constant"] == pytest.approx(0.01)
    assert "L/R = 10 ms exceeds the step" in motor_summary_line("M_b", entry)
    assert not entry["saturated"] and "never saturated" in motor_summary_line("M_b", entry)
    fast = motor_report(unicycle, {"M_b": DCMotor(**SMALL)}, np.zeros(3), x, u, dt=1e-3)["M_b"]
    assert fast["quasi_static"] is True and "exceeds" not in motor_summary_line("M_b", fast)


def test_motors_around_a_sampled_loop_forward_its_demands_and_its_log(unicycle):
    """Actuated(Sampled(PD)) runs the sampled loop (its dt check, its log) with the motors outside."""
    from appell.control.sampled import Sampled
    from appell.errors import InvalidInputError as Refused

    x0 = unicycle.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    generous = {"M_b": DCMotor(0.6, 3e-4, 0.05, 4.0, 1e-5, 48.0, 50.0)}
    plain = simulate(unicycle, x0, controller=Sampled(PD(), 500.0, 1), t_final=1.0, dt=1e-3, method="rk4")
    driven = simulate(
        unicycle, x0, controller=Actuated(Sampled(PD(), 500.0, 1), generous), t_final=1.0, dt=1e-3, method="rk4"
    )
    # a generous motor delivers the held command: the same run, and the sampled log read back through it
    assert driven.status == plain.status == "finished"
    assert np.abs(driven.x - plain.x).max() < 1e-9
    assert np.abs(driven["M_b_cmd"] - plain["M_b_cmd"]).max() < 1e-12
    assert driven.meta["motors"]["M_b"]["saturated"] is False
    # the sampled loop's own demand (a step that divides the sample period) still holds outside it
    with pytest.raises((Refused, ValueError), match="dt"):
        simulate(unicycle, x0, controller=Actuated(Sampled(PD(), 300.0), generous), t_final=0.1, dt=1e-3)


def test_motors_around_a_sampled_loop_read_its_log_without_the_derived_columns(unicycle, monkeypatch):
    """The motor columns of Actuated(Sampled(PD)) come from the logged commands: the model's
    derived columns (an rhs per saved row, several times the run's own cost) stay uncomputed
    until asked for, and then hold the same values as before."""
    from appell.control.sampled import Sampled

    x0 = unicycle.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    generous = {"M_b": DCMotor(0.6, 3e-4, 0.05, 4.0, 1e-5, 48.0, 50.0)}
    calls: list[int] = []
    original = type(unicycle).derived_columns

    def counted(self, x, u):  # type: ignore[no-untyped-def]
        calls.append(len(x))
        return original(self, x, u)

    monkeypatch.setattr(type(unicycle), "derived_columns", counted)
    law = Actuated(Sampled(PD(), 500.0, 1), generous)
    sol = simulate(unicycle, x0, controller=law, t_final=0.5, dt=1e-3, method="rk4")
    assert sol.status == "finished" and calls == []  # the run and its motor columns: none computed
    assert "M_b_cmd" in sol.meta["derived"] and calls == []
    cmd, current = sol["M_b_cmd"], sol["M_b_current"]
    assert calls == [] and np.abs(cmd).max() > 0.0 and np.abs(current).max() > 0.0
    derived = original(unicycle, sol.x, sol.u)  # the model's own columns, then, as they were
    name = next(iter(derived))
    assert np.allclose(sol[name], derived[name]) and calls == [len(sol.t)]
    assert np.array_equal(sol["M_b_cmd"], cmd)  # the logged column wins over a computed one


def test_the_columns_and_the_report_take_the_shaft_speeds_computed_once(unicycle, monkeypatch):
    # the post-run work computes the shaft speeds once and hands them to both (a run's cost)
    from appell.actuators import motor_columns, motor_report
    from appell.actuators import motors as motors_module

    rng = np.random.default_rng(3)
    x0 = unicycle.initial_state(speed=5.0)
    x = x0 + 0.1 * rng.standard_normal((5, unicycle.n_states))
    u = rng.standard_normal((5, unicycle.n_inputs))
    motors = {"M_b": DCMotor(**SMALL), "M_w": DCMotor(**SMALL)}
    w = shaft_speeds(unicycle, x)
    cols, report = motor_columns(unicycle, motors, x, u, u), motor_report(unicycle, motors, np.arange(5.0), x, u)
    calls = []
    monkeypatch.setattr(motors_module, "shaft_speeds", lambda *a: calls.append(a) or w)
    shared = motor_columns(unicycle, motors, x, u, u, speeds=w)
    assert shared.keys() == cols.keys() and all(np.array_equal(shared[k], cols[k]) for k in cols)
    assert motor_report(unicycle, motors, np.arange(5.0), x, u, speeds=w) == report
    assert calls == []  # given the speeds, neither recomputes them
    assert report["M_b"]["peak_shaft_speed"] == pytest.approx(float(np.max(np.abs(w[:, 1]))))


def test_a_run_computes_its_shaft_speeds_once_after_the_run(unicycle, monkeypatch):
    from appell.actuators import motors as motors_module

    real, calls = motors_module.shaft_speeds, []
    monkeypatch.setattr(motors_module, "shaft_speeds", lambda *a: calls.append(1) or real(*a))
    law = Actuated(PD(), {"M_b": DCMotor(**SMALL)}).bind(unicycle)
    sol = simulate(unicycle, unicycle.initial_state(speed=5.0, theta=0.1), 0.05, 1e-3, controller=law, method="rk4")
    assert len(calls) == 1 and sol.meta["motors"]["M_b"]["peak_shaft_speed"] > 0.0
    assert np.allclose(sol["M_b_voltage"], 0.6 * sol["M_b_current"] + 0.2 * real(unicycle, sol.x)[:, 1])


def test_the_motor_columns_are_computed_when_read_and_the_report_at_once(unicycle, monkeypatch):
    """A run's report (the summary's) is there after the run; its current and voltage columns
    are computed on the first read, equal to motor_columns of the saved run."""
    from appell.actuators import motor_columns
    from appell.actuators import motors as motors_module

    real, calls = motors_module.motor_columns, []
    monkeypatch.setattr(motors_module, "motor_columns", lambda *a, **k: calls.append(1) or real(*a, **k))
    law = Actuated(PD(), {"M_b": DCMotor(**SMALL)}).bind(unicycle)
    sol = simulate(unicycle, unicycle.initial_state(speed=5.0, theta=0.1), 0.05, 1e-3, controller=law, method="rk4")
    assert calls == [] and "M_b" in sol.meta["motors"]
    assert "M_b_voltage" in sol.meta["derived"] and calls == []
    eager = motor_columns(unicycle, law.motors, sol.x, sol.u, sol.u)
    np.testing.assert_array_equal(sol["M_b_current"], eager["M_b_current"])
    np.testing.assert_array_equal(sol["M_b_voltage"], eager["M_b_voltage"])
    assert calls == [1]  # once, for all four columns
    sol["M_b_delivered"]
    assert calls == [1]
