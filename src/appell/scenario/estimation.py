"""The ``[sensors]`` and ``[estimator]`` sections of a scenario file (issue #24).

``[sensors]`` describes what the prototype carries (:mod:`appell.sensors`); an empty table
is the default set of :func:`appell.sensors.default_sensors` (a consumer-grade IMU on the
main body, an encoder on every wheel and flywheel the model declares). ``[estimator]`` with
``type = "ekf"`` makes the sampled controller (``[sampling]``) see the estimate of an
:class:`appell.estimation.EKF` on those sensors instead of the true state.

Example::

    [sampling]
    rate_hz = 500.0
    delay_samples = 1

    [sensors]            # the defaults; any key below overrides them
    seed = 1
    encoders = ["wheel", "balance", "steer"]
    counts_per_rev = 4096

    [sensors.imu]
    position = [0.0, 0.0, 0.05]
    gyro_noise = 1.7e-4

    [estimator]
    type = "ekf"
    process_noise = 0.05
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from pydantic import Field, field_validator

from appell.scenario.sections import FiniteFloat, NonNegativeFloat, PositiveFloat, SInt, _SectionError, _Strict

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["EstimatorSection", "ImuSection", "SensorsSection", "check_estimation", "estimator_for", "sensor_set"]

#: The estimator types ``[estimator] type`` takes.
ESTIMATOR_TYPES = ("ekf",)

Vector3 = tuple[FiniteFloat, FiniteFloat, FiniteFloat]


class ImuSection(_Strict):
    """One IMU (``[sensors.imu]``): any key left out takes the consumer-grade default."""

    body: str | None = Field(None, description="the body it sits on (default: the model's main body)")
    position: Vector3 | None = Field(None, description="mount point in the body axes from its mass centre (m)")
    gyro_noise: NonNegativeFloat | None = Field(None, description="gyro white-noise density (rad/s/sqrt(Hz))")
    gyro_bias: Vector3 | None = Field(None, description="gyro bias at the start (rad/s)")
    gyro_bias_walk: NonNegativeFloat | None = Field(None, description="gyro bias random walk (rad/s/sqrt(s))")
    gyro_range: PositiveFloat | None = Field(None, description="gyro full scale (rad/s)")
    gyro_resolution: NonNegativeFloat | None = Field(None, description="gyro count (rad/s); 0: none")
    accel_noise: NonNegativeFloat | None = Field(None, description="accelerometer noise density (m/s^2/sqrt(Hz))")
    accel_bias: Vector3 | None = Field(None, description="accelerometer bias at the start (m/s^2)")
    accel_bias_walk: NonNegativeFloat | None = Field(None, description="accelerometer bias walk (m/s^2/sqrt(s))")
    accel_range: PositiveFloat | None = Field(None, description="accelerometer full scale (m/s^2)")
    accel_resolution: NonNegativeFloat | None = Field(None, description="accelerometer count (m/s^2); 0: none")


class SensorsSection(_Strict):
    """``[sensors]``: the IMU, the encoders and the noise seed (an empty table: the default set)."""

    seed: SInt = Field(0, ge=0, lt=2**32, description="seed of the noise and bias walks")
    imu: ImuSection | None = Field(None, description="the IMU (default: a consumer-grade one on the main body)")
    no_imu: bool = Field(False, strict=True, description="carry no IMU (encoders only)")
    encoders: tuple[str, ...] | None = Field(None, description="encoder names (default: every one the model declares)")
    counts_per_rev: SInt = Field(4096, gt=0, description="counts per revolution of every encoder")
    noise_scale: NonNegativeFloat = Field(1.0, description="factor on every noise density, bias and bias walk")

    def noise_scaled(self, scale: float) -> SensorsSection:
        """This section with its noise (densities, biases, walks) multiplied by ``scale`` (the sample-rate study).

        Parameters
        ----------
        scale : float
            Factor (>= 0) on :attr:`noise_scale`.
        """
        return self.model_copy(update={"noise_scale": self.noise_scale * float(scale)})


class EstimatorSection(_Strict):
    """``[estimator]``: ``type = "ekf"`` and the filter's tuning."""

    type: str = Field("ekf", description='the estimator ("ekf")')
    process_noise: NonNegativeFloat = Field(0.05, description="pseudo-acceleration noise density (rad/s^2/sqrt(Hz))")
    coordinate_noise: NonNegativeFloat = Field(1e-3, description="coordinate-rate noise density")
    substeps: SInt = Field(1, gt=0, le=1000, description="RK4 substeps of the prediction per sample")
    initial_std: tuple[NonNegativeFloat, NonNegativeFloat] = Field(
        (0.05, 0.01), description="initial standard deviations: pseudo-velocities, coordinates"
    )
    gyro_bias_std: NonNegativeFloat | None = Field(
        None, description="initial gyro-bias standard deviation (rad/s); default 0.02, calibrated 1e-4"
    )
    accel_bias_std: NonNegativeFloat | None = Field(
        None, description="initial accelerometer-bias standard deviation (m/s^2); default 0.2, calibrated 0.01"
    )
    calibrated_bias: bool = Field(
        False, strict=True, description="start from the IMU's initial biases (a still-stand calibration)"
    )

    @field_validator("type")
    @classmethod
    def _known(cls, v: str) -> str:
        if v not in ESTIMATOR_TYPES:
            raise ValueError(f"unknown estimator type {v!r}; choose one of {', '.join(ESTIMATOR_TYPES)}")
        return v


def sensor_set(section: SensorsSection | None, model: Model | type[Model]) -> Any:
    """The :class:`~appell.sensors.SensorSet` of a ``[sensors]`` section on ``model`` (checked against it).

    Parameters
    ----------
    section : SensorsSection or None
        The section (None: the default set).
    model : Model or type of Model
        The run's model (or its class).

    Raises
    ------
    _SectionError
        A body or an encoder the model does not declare.
    """
    from appell.errors import InvalidInputError
    from appell.models.components import sensor_mounts_of
    from appell.sensors import IMU, Encoder, SensorSet

    sec = section or SensorsSection()
    mounts = sensor_mounts_of(model)
    names = tuple(mounts.encoders) if sec.encoders is None else sec.encoders
    for i, name in enumerate(names):
        if name not in mounts.encoders:
            known = ", ".join(mounts.encoders) or "none"
            raise _SectionError(
                f"sensors.encoders[{i}]", f"{model.name} has no encoder {name!r}; its encoders: {known}"
            )
    imus: tuple[Any, ...] = ()
    if not sec.no_imu:
        given = {k: v for k, v in (sec.imu.model_dump() if sec.imu else {}).items() if v is not None}
        body = given.get("body")
        if body is not None and body not in mounts.bodies:
            raise _SectionError(
                "sensors.imu.body", f"{model.name} carries sensors on {', '.join(mounts.bodies) or 'no body'}; name one"
            )
        if not mounts.bodies:
            raise _SectionError("sensors", f"{model.name} declares no sensor bodies; set no_imu = true")
        base = IMU(**given)
        s = sec.noise_scale
        scaled = {
            "gyro_noise": base.gyro_noise * s,
            "accel_noise": base.accel_noise * s,
            "gyro_bias_walk": base.gyro_bias_walk * s,
            "accel_bias_walk": base.accel_bias_walk * s,
            "gyro_bias": tuple(b * s for b in base.gyro_bias),
            "accel_bias": tuple(b * s for b in base.accel_bias),
        }
        imus = (IMU(**{**given, **scaled}),)
    try:
        return SensorSet(imus, tuple(Encoder(n, sec.counts_per_rev) for n in names), sec.seed)
    except InvalidInputError as exc:
        raise _SectionError("sensors", str(exc).rstrip(".")) from None


def estimator_for(
    estimator: EstimatorSection | None,
    sensors: SensorsSection | None,
    model: Model | type[Model],
    rate_hz: float | None,
) -> Any:
    """The estimator of the ``[estimator]`` and ``[sensors]`` sections for ``model``, or None.

    Parameters
    ----------
    estimator : EstimatorSection or None
        ``[estimator]`` (None: the controller sees the true state).
    sensors : SensorsSection or None
        ``[sensors]`` (None: the default set).
    model : Model
        The run's model.
    rate_hz : float or None
        ``[sampling] rate_hz`` (the filter steps once per sample).

    Raises
    ------
    _SectionError
        ``[estimator]`` without ``[sampling]``, ``[sensors]`` without ``[estimator]``, or a
        model the EKF does not run on.
    """
    if estimator is None:
        if sensors is not None:
            raise _SectionError(
                "sensors",
                'the readings reach the controller through an estimator; add [estimator] type = "ekf" (and '
                "[sampling] rate_hz), or remove [sensors]",
            )
        return None
    if rate_hz is None or not math.isfinite(rate_hz):
        raise _SectionError("estimator", "the EKF steps once per sample; give [sampling] rate_hz (e.g. 500.0)")
    from appell.estimation import EKF, estimable_reason

    reason = estimable_reason(model)
    if reason is not None:
        raise _SectionError("estimator.type", reason.rstrip("."))
    if isinstance(model, type):  # a class only checks the sections (the EKF needs the parameters)
        return None
    e = estimator
    return EKF(
        model,
        sensor_set(sensors, model),
        rate_hz,
        e.process_noise,
        coordinate_noise=e.coordinate_noise,
        substeps=e.substeps,
        initial_std=e.initial_std,
        gyro_bias_std=e.gyro_bias_std,
        accel_bias_std=e.accel_bias_std,
        calibrated_bias=e.calibrated_bias,
    )


def check_estimation(scenario: Any, model_cls: type[Model]) -> None:
    """The checks of ``[sensors]`` and ``[estimator]`` that need the model class (at validation).

    Parameters
    ----------
    scenario : Scenario
        The scenario (its ``sensors``, ``estimator`` and ``sampling`` sections).
    model_cls : type of Model
        The model class it names.

    Raises
    ------
    _SectionError
        See :func:`estimator_for` and :func:`sensor_set`.
    """
    sampling = getattr(scenario, "sampling", None)
    rate = getattr(sampling, "rate_hz", None) if sampling is not None else None
    if scenario.estimator is None and scenario.sensors is None:
        return
    sensor_set(scenario.sensors, model_cls)  # names and values first: they need no other section
    if scenario.estimator is not None and rate is None:
        raise _SectionError("estimator", "the EKF steps once per sample; give [sampling] rate_hz (e.g. 500.0)")
    if scenario.estimator is None:
        estimator_for(None, scenario.sensors, model_cls, rate)  # raises: [sensors] needs an estimator
    from appell.estimation import estimable_reason

    reason = estimable_reason(model_cls)
    if reason is not None:
        raise _SectionError("estimator.type", reason.rstrip("."))
