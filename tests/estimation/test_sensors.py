"""Sensors of issue #24: readings from the symbolic model, checked against the geometry."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from appell.errors import InvalidInputError
from appell.models.components import sensor_mounts_of
from appell.models.unicycle_geometry import unicycle_geometry
from appell.sensors import IMU, Encoder, SensorSet, default_sensors


def _trajectory(model, x0, u, t):
    sol = solve_ivp(lambda _t, y: model.rhs(y, u), (t[0], t[-1]), x0, t_eval=t, rtol=1e-12, atol=1e-12, method="DOP853")
    return sol.y.T


def test_imu_reads_body_rate_and_specific_force_of_the_mount_point(unicycle):
    """Gyro and accelerometer against the geometry differentiated along a trajectory (independent of sympy)."""
    imu = IMU(position=(0.02, -0.03, 0.05))
    bound = SensorSet((imu,), seed=0).bind(unicycle)
    x0 = unicycle.initial_state(speed=3.0, theta=0.2, gamma=0.1, psi=0.3)
    x0[:6] += [0.4, -0.3, 0.2, 0.5, 1.0, -2.0]
    u = np.array([0.3, -0.4, 0.2])
    h = 1e-3
    t = np.array([0.0, h, 2 * h, 3 * h, 4 * h])
    X = _trajectory(unicycle, x0, u, t)
    s = {n: X[:, unicycle.state_names.index(n)] for n in unicycle.state_names}
    geo = unicycle_geometry(
        s["x_G"], s["y_G"], s["psi"], s["theta"], s["gamma"], s["phi"], s["alpha"], s["beta"],
        R=unicycle.params["R"], h=unicycle.params["h"],
    )  # fmt: skip
    C = geo.body  # body axes in F0, as columns
    mount = geo.B + np.einsum("kij,j->ki", C, np.array(imu.position))
    # fourth-order central differences at the middle sample
    acc = (-mount[4] + 16 * mount[3] - 30 * mount[2] + 16 * mount[1] - mount[0]) / (12 * h * h)
    dC = (-C[4] + 8 * C[3] - 8 * C[1] + C[0]) / (12 * h)
    W = C[2].T @ dC  # skew matrix of the body rate in body axes
    omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
    g = unicycle.params["g"]
    specific = C[2].T @ (acc + np.array([0.0, 0.0, g]))
    y, _ = bound.exact(X[2], u)
    assert np.allclose(y[:3], omega, atol=1e-7)
    assert np.allclose(y[3:6], specific, atol=1e-5)


def test_upright_at_rest_reads_gravity_and_no_rate(unicycle):
    bound = default_sensors(unicycle).bind(unicycle)
    y, _ = bound.exact(unicycle.operating_point(speed=0.0), np.zeros(3))
    assert np.allclose(y[:6], [0, 0, 0, 0, 0, unicycle.params["g"]], atol=1e-12)


def test_encoders_read_the_declared_angles(unicycle):
    bound = SensorSet((), tuple(Encoder(n) for n in ("wheel", "balance", "steer"))).bind(unicycle)
    x = unicycle.initial_state(speed=1.0, gamma=0.2)
    x[unicycle.state_names.index("phi")] = 1.5
    x[unicycle.state_names.index("alpha")] = -0.7
    x[unicycle.state_names.index("beta")] = 2.1
    y, _ = bound.exact(x, np.zeros(3))
    assert np.allclose(y, [1.5 - 0.2, -0.7, 2.1])


def test_measurement_jacobian_is_the_exact_total_derivative(unicycle):
    """dh/dx + dh/ds dsigma'/dx, symbolic; central differences only check it."""
    bound = default_sensors(unicycle).bind(unicycle)
    x = unicycle.initial_state(speed=4.0, theta=0.1, gamma=-0.05, psi=0.2)
    x[:6] += [0.3, -0.2, 0.1, 0.4, 0.2, -0.1]
    u = np.array([0.5, -0.3, 0.2])
    _, H = bound.exact(x, u)
    eps = 1e-6
    fd = np.stack(
        [(bound.exact(x + eps * e, u)[0] - bound.exact(x - eps * e, u)[0]) / (2 * eps) for e in np.eye(len(x))], axis=1
    )
    assert np.abs(H - fd).max() < 1e-6
    assert np.abs(H[3:6, :6]).max() > 0.1  # the accelerometer sees sigma' (the chain rule is exercised)


def test_noise_is_reproducible_by_seed_and_bias_quantization_apply(unicycle):
    t = np.arange(50) / 500.0
    x = np.tile(unicycle.operating_point(speed=0.0), (50, 1))
    u = np.zeros((50, 3))
    a = default_sensors(unicycle, seed=4).bind(unicycle).measure(t, x, u)
    b = default_sensors(unicycle, seed=4).bind(unicycle).measure(t, x, u)
    c = default_sensors(unicycle, seed=5).bind(unicycle).measure(t, x, u)
    assert np.array_equal(a["gyro_x"], b["gyro_x"])
    assert not np.array_equal(a["gyro_x"], c["gyro_x"])
    imu = IMU()
    res = imu.gyro_resolution
    assert np.allclose(a["gyro_x"] / res, np.round(a["gyro_x"] / res))
    # the mean of a still gyro is its bias (noise 0.01 deg/s/sqrt(Hz) at 500 Hz: 0.004 rad/s per sample)
    assert abs(np.mean(a["gyro_x"]) - imu.gyro_bias[0]) < 3e-3


def test_range_clips_the_reading(unicycle):
    bound = SensorSet((IMU(accel_range=5.0, accel_bias=(0, 0, 0)),)).bind(unicycle)
    out = bound.measure([0.0, 0.002], np.tile(unicycle.operating_point(0.0), (2, 1)), np.zeros((2, 3)))
    assert np.all(out["accel_z"] == 5.0)


def test_models_declare_sensor_mounts():
    from appell.models.bicycle import WhippleBicycle
    from appell.models.unicycle import Unicycle

    assert sensor_mounts_of(Unicycle).bodies[0] == "body"
    bike = sensor_mounts_of(WhippleBicycle)
    assert bike.bodies[0] == "rear_body" and "rear_wheel" in bike.encoders
    assert bike.gravity == ("g", (0.0, 0.0, 1.0))


@pytest.mark.slow
def test_the_bicycle_carries_sensors():
    """The implicit bicycle: the gyro reads the rear frame's rate, at rest the accelerometer reads -g z (z down)."""
    from appell.models.bicycle import WhippleBicycle

    bike = WhippleBicycle()
    bound = default_sensors(bike).bind(bike)
    x = bike.operating_point(speed=4.0)
    y, _ = bound.exact(x, np.zeros(3))
    names = bound.names
    assert abs(y[names.index("accel_z")] + bike.params["g"] * np.cos(x[bike.state_names.index("pitch")])) < 1e-2
    assert abs(y[names.index("gyro_x")]) < 1e-9  # upright, straight: no roll rate


@pytest.mark.parametrize(
    ("make", "word"),
    [
        (lambda: IMU(gyro_noise=-1.0), "gyro_noise"),
        (lambda: IMU(accel_noise=float("nan")), "accel_noise"),
        (lambda: IMU(gyro_range=0.0), "gyro_range"),
        (lambda: IMU(position=(0.0, 1.0)), "position"),
        (lambda: Encoder("wheel", counts_per_rev=0), "counts_per_rev"),
        (lambda: Encoder("wheel", counts_per_rev=2.5), "counts_per_rev"),
        (lambda: SensorSet(seed=-1), "seed"),
        (lambda: SensorSet((), ()), "at least one"),
    ],
)
def test_bad_sensor_values_are_refused(make, word):
    with pytest.raises(InvalidInputError, match=word):
        make()


def test_unknown_body_or_encoder_is_refused(unicycle):
    with pytest.raises(InvalidInputError, match="carries sensors on"):
        SensorSet((IMU(body="saddle"),)).bind(unicycle)
    with pytest.raises(InvalidInputError, match="encoders of unicycle"):
        SensorSet((), (Encoder("pedal"),)).bind(unicycle)
