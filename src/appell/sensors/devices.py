"""IMUs and encoders: their error models and the set a run carries.

An :class:`IMU` sits on a body the model declares
(:class:`~appell.models.components.SensorMounts`) at ``position`` (m, body axes, from the
body's mass centre). Each of its six channels (gyro ``x, y, z`` in rad/s, accelerometer in
m/s^2) reads

``y = clip(quantize(h(x, sigma') + b + n), -range, range)``

with ``h`` the exact reading (:mod:`appell.sensors.symbolic`), ``n`` white noise of density
``noise`` (per sample at rate ``f``: standard deviation ``noise * sqrt(f)``), ``b`` a bias that
starts at ``bias`` and walks (per sample: ``bias_walk * sqrt(1 / f)``), and quantization to
``resolution`` (0: none). An :class:`Encoder` reads its declared angle rounded to a count
(``2 pi / counts_per_rev``). The defaults are a consumer-grade MEMS IMU (16-bit, +-2000 deg/s,
+-16 g; noise 0.01 deg/s/sqrt(Hz) and 200 ug/sqrt(Hz)) and 4096-count encoders; see
docs/prototype.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.sensors.symbolic import MeasurementSources

__all__ = [
    "DEFAULT_COUNTS_PER_REV",
    "IMU",
    "BoundSensors",
    "Encoder",
    "SensorSet",
    "default_sensors",
]

#: counts per revolution of the default encoders (a 1024-line quadrature encoder)
DEFAULT_COUNTS_PER_REV = 4096


def _nonneg(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InvalidInputError(f"{name} = {value!r} is not a number; give a finite value >= 0 (SI units).")
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise InvalidInputError(f"{name} = {value!r} must be finite and >= 0; give a value >= 0 (SI units).")
    return v


def _positive(name: str, value: Any) -> float:
    v = _nonneg(name, value)
    if not v > 0.0:
        raise InvalidInputError(f"{name} = {value!r} must be > 0; give a positive value (SI units).")
    return v


def _vector(name: str, value: Any) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=object).ravel()
    if np.ndim(value) == 0:
        arr = np.array([value] * 3, dtype=object)
    if arr.shape != (3,):
        raise InvalidInputError(f"{name} = {value!r} needs 3 values (x, y, z in the body axes) or one for all three.")
    out = []
    for i, v in enumerate(arr):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
            raise InvalidInputError(f"{name}[{i}] = {v!r} is not a finite number; give finite values (SI units).")
        out.append(float(v))
    return (out[0], out[1], out[2])


@dataclass(frozen=True)
class IMU:
    """A three-axis gyro and accelerometer fixed to a body.

    Parameters
    ----------
    body : str, optional
        The body it sits on (one of the model's sensor bodies; default: the main body).
    position : sequence of 3 float
        Mount point in the body axes, from the body's mass centre (m).
    gyro_noise, accel_noise : float
        White-noise densities (rad/s/sqrt(Hz), m/s^2/sqrt(Hz)).
    gyro_bias, accel_bias : sequence of 3 float
        Biases at the start of the run (rad/s, m/s^2).
    gyro_bias_walk, accel_bias_walk : float
        Bias random walks (rad/s/sqrt(s), m/s^2/sqrt(s)).
    gyro_range, accel_range : float
        Full scale: a reading is clipped to +-range (rad/s, m/s^2).
    gyro_resolution, accel_resolution : float
        One count (rad/s, m/s^2); 0 reads without quantization.
    """

    body: str | None = None
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_noise: float = math.radians(0.01)
    gyro_bias: tuple[float, float, float] = (math.radians(0.3), math.radians(-0.2), math.radians(0.25))
    gyro_bias_walk: float = math.radians(0.002)
    gyro_range: float = math.radians(2000.0)
    gyro_resolution: float = math.radians(4000.0) / 65536
    accel_noise: float = 200e-6 * 9.80665
    accel_bias: tuple[float, float, float] = (0.04, -0.03, 0.05)
    accel_bias_walk: float = 1e-4
    accel_range: float = 16 * 9.80665
    accel_resolution: float = 32 * 9.80665 / 65536

    def __post_init__(self) -> None:
        if self.body is not None and not isinstance(self.body, str):
            raise InvalidInputError(f"IMU body = {self.body!r} is not a body name; name one of the model's bodies.")
        for name in ("position", "gyro_bias", "accel_bias"):
            object.__setattr__(self, name, _vector(f"IMU {name}", getattr(self, name)))
        for name in ("gyro_noise", "gyro_bias_walk", "gyro_resolution", "accel_noise", "accel_bias_walk"):
            object.__setattr__(self, name, _nonneg(f"IMU {name}", getattr(self, name)))
        object.__setattr__(self, "accel_resolution", _nonneg("IMU accel_resolution", self.accel_resolution))
        for name in ("gyro_range", "accel_range"):
            object.__setattr__(self, name, _positive(f"IMU {name}", getattr(self, name)))


@dataclass(frozen=True)
class Encoder:
    """An incremental encoder reading a declared angle (``enc_<name>``).

    Parameters
    ----------
    name : str
        One of the encoders the model declares (the unicycle's ``wheel``, ``balance``, ``steer``).
    counts_per_rev : int
        Counts per revolution (the reading is the angle rounded to a count).
    """

    name: str
    counts_per_rev: int = DEFAULT_COUNTS_PER_REV

    def __post_init__(self) -> None:
        c = self.counts_per_rev
        if isinstance(c, bool) or not isinstance(c, (int, np.integer)) or c <= 0:
            raise InvalidInputError(
                f"encoder {self.name} counts_per_rev = {c!r} must be a positive integer; give e.g. 4096."
            )


@dataclass(frozen=True)
class SensorSet:
    """The sensors a run carries and the seed of their noise.

    Parameters
    ----------
    imus : sequence of IMU
        The IMUs (channels ``gyro_x`` ... ``accel_z``; with several, ``<body><k>_gyro_x``).
    encoders : sequence of Encoder
        The encoders (channels ``enc_<name>``).
    seed : int
        Seed of the noise and the bias walks (the same seed gives the same readings).
    """

    imus: tuple[IMU, ...] = (IMU(),)
    encoders: tuple[Encoder, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "imus", tuple(self.imus))
        object.__setattr__(self, "encoders", tuple(self.encoders))
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or not 0 <= self.seed < 2**32:
            raise InvalidInputError(f"sensors seed = {self.seed!r} must be an integer in [0, 2**32); give e.g. 0.")
        names = [e.name for e in self.encoders]
        if len(set(names)) != len(names):
            raise InvalidInputError(f"encoders {names} name one more than once; give each encoder once.")
        if not self.imus and not self.encoders:
            raise InvalidInputError("a sensor set needs at least one IMU or encoder.")

    def bind(self, model: Model) -> BoundSensors:
        """The sensor set checked against ``model``'s mounts, with its channels and constants.

        Raises
        ------
        InvalidInputError
            A body the model does not declare for sensors, or an encoder it does not have.
        """
        from appell.models.components import sensor_mounts_of

        mounts = sensor_mounts_of(model)
        if not mounts.bodies and self.imus:
            raise InvalidInputError(
                f"{model.name} declares no sensor bodies (SensorMounts); an IMU needs one (give encoders only)."
            )
        bodies = []
        for imu in self.imus:
            body = mounts.bodies[0] if imu.body is None else imu.body
            if body not in mounts.bodies:
                raise InvalidInputError(
                    f"IMU body = {body!r}: {model.name} carries sensors on {', '.join(mounts.bodies)}; name one."
                )
            bodies.append(body)
        for enc in self.encoders:
            if enc.name not in mounts.encoders:
                known = ", ".join(mounts.encoders) or "none"
                raise InvalidInputError(f"encoder {enc.name!r}: the encoders of {model.name} are {known}; name one.")
        return BoundSensors(self, model, tuple(bodies), tuple((e.name, mounts.encoders[e.name]) for e in self.encoders))


def default_sensors(model: Model | type[Model], seed: int = 0) -> SensorSet:
    """The default set: a consumer-grade IMU on the main body, an encoder on every declared wheel and flywheel.

    Parameters
    ----------
    model : Model
        The model (its :class:`~appell.models.components.SensorMounts`).
    seed : int
        Seed of the noise.
    """
    from appell.models.components import sensor_mounts_of

    mounts = sensor_mounts_of(model)
    imus = (IMU(),) if mounts.bodies else ()
    return SensorSet(imus, tuple(Encoder(n) for n in mounts.encoders), seed)


@dataclass
class BoundSensors:
    """A :class:`SensorSet` on one model: channel names, error model per channel, the code.

    Attributes
    ----------
    sensors : SensorSet
    model : Model
    bodies : tuple of str
        The body of each IMU.
    encoders : tuple of (str, str)
        ``(name, angle)`` of each encoder.
    """

    sensors: SensorSet
    model: Model
    bodies: tuple[str, ...]
    encoders: tuple[tuple[str, str], ...]
    _sources: Any = field(default=None, repr=False)
    _numpy: Any = field(default=None, repr=False)

    @property
    def sources(self) -> MeasurementSources:
        """The generated measurement code (:func:`appell.sensors.symbolic.measurement_sources`)."""
        if self._sources is None:
            from appell.sensors.symbolic import measurement_sources

            self._sources = measurement_sources(type(self.model), self.bodies, self.encoders)
        return self._sources  # type: ignore[no-any-return]

    @property
    def names(self) -> tuple[str, ...]:
        """The channels in order (``gyro_x`` ... ``accel_z`` per IMU, then ``enc_<name>``)."""
        imu = [f"{'' if len(self.bodies) == 1 else f'{b}{k}_'}{s}_{a}" for k, b in enumerate(self.bodies)
               for s in ("gyro", "accel") for a in "xyz"]  # fmt: skip
        return (*imu, *(f"enc_{n}" for n, _ in self.encoders))

    @property
    def n_bias(self) -> int:
        """Bias states: six per IMU (gyro, then accelerometer)."""
        return 6 * len(self.bodies)

    def constants(self) -> np.ndarray:
        """The run-time constants ``c`` of the measurement code: each IMU's mount position."""
        return np.array([v for imu in self.sensors.imus for v in imu.position], dtype=float)

    def channel_table(self, rate_hz: float) -> dict[str, np.ndarray]:
        """Per channel at ``rate_hz``: noise std per sample, range, resolution; per bias: start and walk.

        Parameters
        ----------
        rate_hz : float
            The sample rate (Hz).
        """
        f = float(rate_hz)
        noise, rng, res, b0, walk = [], [], [], [], []
        for imu in self.sensors.imus:
            noise += [imu.gyro_noise * math.sqrt(f)] * 3 + [imu.accel_noise * math.sqrt(f)] * 3
            rng += [imu.gyro_range] * 3 + [imu.accel_range] * 3
            res += [imu.gyro_resolution] * 3 + [imu.accel_resolution] * 3
            b0 += [*imu.gyro_bias, *imu.accel_bias]
            walk += [imu.gyro_bias_walk / math.sqrt(f)] * 3 + [imu.accel_bias_walk / math.sqrt(f)] * 3
        for enc in self.sensors.encoders:
            noise.append(0.0)
            rng.append(1e300)
            res.append(2.0 * math.pi / enc.counts_per_rev)
        arr = {"noise": noise, "range": rng, "resolution": res, "bias0": b0, "bias_walk": walk}
        return {k: np.asarray(v, dtype=float) for k, v in arr.items()}

    def _measure_function(self) -> Any:
        if self._numpy is None:
            from appell.mechanics._runtime import compile_source

            self._numpy = compile_source(self.sources.numpy, "measure")
        return self._numpy

    def exact(self, x: Any, u: Any) -> tuple[np.ndarray, np.ndarray]:
        """The exact readings ``h`` (no noise, bias or quantization) at one state, and ``dh/dx``.

        ``dh/dx`` is the total derivative: ``dh/dx + dh/ds dsigma'/dx`` through the model's
        rhs Jacobian (:meth:`~appell.models.base.Model.jacobian`) at the input ``u``.

        Parameters
        ----------
        x : array_like, shape (n,)
            State.
        u : array_like, shape (m,)
            Inputs (N m) acting at that instant (the accelerometer sees their effect).
        """
        model = self.model
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        n_s = len(model.sigma_names)
        eq = model.equations
        xd = np.asarray(model.rhs(x, u), dtype=float)
        if self.sources.n_dependent:
            w_all = np.asarray(eq.dependent_speeds(x, model.p), dtype=float)
            w = w_all[n_s:]
            # derivatives of all speeds: the independent ones from the rhs, the dependent ones
            # by the complex step of the dependent-speed solve along x' (exact to round-off)
            h_c = 1e-30
            wd = np.imag(np.asarray(eq.dependent_speeds(x + 1j * h_c * xd, model.p))) / h_c
            s = np.concatenate([[xd[model.state_names.index(n)] for n in model.sigma_names], wd[n_s:]])
        else:
            w = np.zeros(0)
            s = np.array([xd[model.state_names.index(n)] for n in model.sigma_names])
        y, Hx, _Hw, Hs = self._measure_function()(x, w, s, model.p, self.constants())
        y = np.asarray(y, dtype=float).reshape(-1)
        Hx = np.asarray(Hx, dtype=float).reshape(len(y), -1)
        if self.sources.n_dependent:
            return y, Hx  # the partial derivative only: the EKF runs on explicit models
        A, _ = model.jacobian(x, u)
        rows = [model.state_names.index(n) for n in model.sigma_names]
        H = Hx + np.asarray(Hs, dtype=float).reshape(len(y), -1) @ A[rows]
        return y, H

    def measure(self, t: Sequence[float], x: Any, u: Any) -> dict[str, np.ndarray]:
        """Noisy readings along a trajectory (the NumPy reference of the compiled sensors).

        Parameters
        ----------
        t : sequence of float
            Sample times (s), evenly spaced.
        x : array_like, shape (K, n)
            True states at the samples.
        u : array_like, shape (K, m)
            Inputs acting just before each sample.

        Returns
        -------
        dict
            Channel name -> readings ``(K,)``; ``"bias"`` -> the true biases ``(K, n_bias)``.
        """
        times = np.asarray(t, dtype=float)
        X = np.atleast_2d(np.asarray(x, dtype=float))
        U = np.atleast_2d(np.asarray(u, dtype=float))
        rate = 1.0 / float(times[1] - times[0]) if len(times) > 1 else 1.0
        tab = self.channel_table(rate)
        rng = np.random.default_rng(self.sensors.seed)
        bias = tab["bias0"].copy()
        out = np.zeros((len(times), len(self.names)))
        biases = np.zeros((len(times), self.n_bias))
        for k in range(len(times)):
            if k:
                bias = bias + tab["bias_walk"] * rng.standard_normal(self.n_bias)
            y, _ = self.exact(X[k], U[k])
            y[: self.n_bias] += bias + tab["noise"][: self.n_bias] * rng.standard_normal(self.n_bias)
            out[k] = _quantize_clip(y, tab["resolution"], tab["range"])
            biases[k] = bias
        res: dict[str, np.ndarray] = {n: out[:, i] for i, n in enumerate(self.names)}
        res["bias"] = biases
        return res


def _quantize_clip(y: np.ndarray, resolution: np.ndarray, full_scale: np.ndarray) -> np.ndarray:
    q = np.where(resolution > 0, np.round(y / np.where(resolution > 0, resolution, 1.0)) * resolution, y)
    return np.clip(q, -full_scale, full_scale)
