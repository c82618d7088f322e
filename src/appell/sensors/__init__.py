"""Sensors a prototype carries: IMUs and encoders, their readings from the symbolic model (issue #24).

An :class:`IMU` (three-axis gyro and accelerometer) sits at a mount point on a body the model
declares (:class:`~appell.models.components.SensorMounts`, from the model's
``sensor_bodies``); an :class:`Encoder` reads a wheel or flywheel angle the model declares
(``encoder_angles``). The gyro reads the body frame's angular velocity, the accelerometer the
mount point's acceleration minus gravity, both in the body axes; the readings and their exact
Jacobians are generated from the same mechanics as the equations of motion
(:mod:`appell.sensors.symbolic`). A :class:`SensorSet` adds the error model (white noise,
bias and bias walk, range, quantization, counts) and the ``seed``; :func:`default_sensors` is
the set an empty ``[sensors]`` table gives.

Examples
--------
>>> from appell.models.unicycle import Unicycle
>>> from appell.sensors import default_sensors
>>> model = Unicycle()
>>> default_sensors(model).bind(model).names
('gyro_x', 'gyro_y', 'gyro_z', 'accel_x', 'accel_y', 'accel_z', 'enc_wheel', 'enc_balance', 'enc_steer')
"""

from appell.sensors.devices import DEFAULT_COUNTS_PER_REV, IMU, BoundSensors, Encoder, SensorSet, default_sensors
from appell.sensors.symbolic import MeasurementSources, measurement_sources

__all__ = [
    "DEFAULT_COUNTS_PER_REV",
    "IMU",
    "BoundSensors",
    "Encoder",
    "MeasurementSources",
    "SensorSet",
    "default_sensors",
    "measurement_sources",
]
