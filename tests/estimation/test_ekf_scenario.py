"""[sensors] + [estimator] through Sampled in a scenario: the saved run, the summary, the done-when runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.scenario import load_scenario, read_toml, resolve_input_file, shipped_scenarios
from appell.simulate.settle import settle_time


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(e) for e in v) + "]"
    return repr(v)


def _dumps(data: dict) -> str:
    """TOML of a scenario table: top-level keys, then one ``[section]`` per table."""
    lines = [f"{k} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for name, table in data.items():
        if isinstance(table, dict):
            lines += ["", f"[{name}]", *(f"{k} = {_value(v)}" for k, v in table.items())]
    return "\n".join(lines) + "\n"


def _scenario(tmp_path, t_final: float, **sections):
    """The shipped table3-set2-ekf with ``t_final`` and sections' keys replaced (a file of its own)."""
    data = dict(read_toml(resolve_input_file("table3-set2-ekf", shipped_scenarios(), "scenario")))
    data["solver"] = {**data["solver"], "t_final": t_final}
    for name, values in sections.items():
        data[name] = {**data.get(name, {}), **values}
    path = tmp_path / "ekf.toml"
    path.write_text(_dumps(data))
    return load_scenario(str(path))


def test_the_run_holds_truth_readings_and_estimates(tmp_path):
    sc = _scenario(tmp_path, 1.0)
    sol = sc.run()
    assert sol.status == "finished"
    for name in ("theta_est", "gamma_est", "psi_est", "gyro_x", "accel_z", "enc_wheel", "ekf_nis", "M_b_cmd"):
        assert len(sol[name]) == len(sol.t), name
    lean_error = np.asarray(sol["theta_est"]) - np.asarray(sol["theta"])
    assert math.degrees(np.sqrt(np.mean(lean_error[2:] ** 2))) < 0.25
    # the accelerometer reads about +g along the body's z axis (upright to within 8 deg)
    assert np.all(np.abs(np.asarray(sol["accel_z"])[2:] - 9.81) < 2.0)
    entry = sc.summary(sol)["estimator"]
    assert entry["channels"] == 9 and set(entry["rms_error"]) == {"theta", "gamma", "psi"}
    assert entry["expected"] == 9.0 and entry["lower"] < entry["mean_nis"] < entry["upper"]


def test_same_seed_same_readings_other_seed_other(tmp_path):
    a = _scenario(tmp_path, 0.1).run()
    b = _scenario(tmp_path, 0.1).run()
    c = _scenario(tmp_path, 0.1, sensors={"seed": 7}).run()
    assert np.array_equal(a["gyro_x"], b["gyro_x"])
    assert not np.array_equal(a["gyro_x"], c["gyro_x"])


def test_the_cli_prints_the_estimator_line(tmp_path, capsys):
    from appell.cli import main

    sc = _scenario(tmp_path, 0.2)
    del sc
    code = main(["simulate", str(tmp_path / "ekf.toml"), "--out", str(tmp_path / "out")])
    assert code in (0, None)
    out = capsys.readouterr().out
    assert "estimator EKF: RMS estimate error theta" in out and "NIS mean" in out


def _settle(sol) -> float:
    x = np.asarray(sol.x)
    return settle_time(sol.t, x[:, [6, 7, 8]], math.radians(0.5), sol.status == "finished")


@pytest.mark.slow
def test_done_when_500_hz_one_sample_of_delay_lean_estimate_within_a_quarter_degree(tmp_path):
    """Issue #24: set 2 at 500 Hz, one sample of delay, IMU, encoders, EKF (calibrated or not): RMS <= 0.25 deg."""
    for calibrated in (True, False):
        sol = _scenario(tmp_path, 20.0, estimator={"calibrated_bias": calibrated}).run()
        assert sol.status == "finished"
        err = np.asarray(sol["theta_est"])[2:] - np.asarray(sol["theta"])[2:]
        assert math.degrees(np.sqrt(np.mean(err**2))) <= 0.25


@pytest.mark.slow
def test_done_when_1_khz_settles_within_twice_the_true_state_run(tmp_path):
    """Issue #24: at 1 kHz (one sample of delay, calibrated IMU) the settling time is within 2x of the true state's."""
    from appell.control import PD, Sampled
    from appell.simulate import simulate

    sc = _scenario(tmp_path, 20.0, sampling={"rate_hz": 1000.0})
    sol = sc.run()
    model, x0, _ = sc.build()
    truth = simulate(model, x0, 20.0, 1e-3, controller=Sampled(PD(), 1000.0, 1), fall_angle=math.radians(80))
    assert sol.status == "finished" and truth.status == "finished"
    assert _settle(sol) <= 2.0 * _settle(truth)


def test_the_sample_rate_study_scales_the_sensors_noise(unicycle):
    from appell.papers.cao2024.sampling_study import noise_scaled
    from appell.scenario.estimation import sensor_set
    from appell.sensors import IMU

    base = load_scenario("table3-set2-ekf")
    scaled = noise_scaled(base, 2.0)
    assert scaled.sensors.noise_scale == 2.0
    imu = sensor_set(scaled.sensors, unicycle).imus[0]
    assert imu.gyro_noise == pytest.approx(2 * IMU().gyro_noise)
    assert imu.accel_bias == pytest.approx(tuple(2 * b for b in IMU().accel_bias))
    assert sensor_set(base.sensors, unicycle).imus[0].gyro_noise == pytest.approx(IMU().gyro_noise)


def test_the_estimator_composes_with_motors(tmp_path):
    """[motors] outermost, the sampled law on the EKF inside (the contract's composition order)."""
    motor = {
        "resistance": 0.6,
        "inductance": 3e-4,
        "torque_constant": 0.05,
        "gear_ratio": 4.0,
        "rotor_inertia": 1e-5,
        "voltage_limit": 48.0,
        "current_limit": 50.0,
    }
    sc = _scenario(tmp_path, 0.5, **{"motors.M_b": motor})
    sol = sc.run()
    assert sol.status == "finished"
    assert "Actuated" in sol.meta["controller"] and "estimator=EKF" in sol.meta["controller"]
    assert len(sol["theta_est"]) == len(sol.t) and len(sol["M_b_current"]) == len(sol.t)
