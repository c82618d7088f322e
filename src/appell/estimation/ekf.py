"""The extended Kalman filter on a model's own equations and sensors (issue #24, item 4).

:class:`EKF` estimates the model's states and the IMU biases from a
:class:`~appell.sensors.SensorSet` at a fixed rate. Its step is compiled: :meth:`EKF.kernel`
gives the numba source of ``estimate(t, k, x, p, g, o, u_prev, xs, lg)`` that the sampled
controller (:class:`appell.control.Sampled`) calls once per sample (the algorithm is written
out in :mod:`appell.estimation.kernel`). Both Jacobians are exact: ``df/dx`` from the
symbolic ``M``, ``F``, ``q'`` (eqs. 51, 19) and ``dh/dx + dh/ds dsigma'/dx`` from the
symbolic readings (:mod:`appell.sensors.symbolic`), never finite differences.
:meth:`EKF.reference` is the same step in NumPy (tests, and loops of one's own), and
:func:`consistency` reads the normalized innovation squared the step logs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError
from appell.estimation.kernel import block_offsets, estimator_source, workspace_length
from appell.sensors.devices import BoundSensors, SensorSet, default_sensors

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "CALIBRATED_BIAS_STD",
    "EKF",
    "UNCALIBRATED_BIAS_STD",
    "EKFReference",
    "EstimatorKernel",
    "consistency",
    "estimator_summary",
    "estimator_summary_line",
]

#: Initial bias standard deviations (gyro rad/s, accelerometer m/s^2) of an uncalibrated IMU
#: (the estimates start at zero; consumer MEMS offsets are of the order of 1 deg/s and 20 mg) ...
UNCALIBRATED_BIAS_STD = (0.02, 0.2)
#: ... and of one calibrated at a still stand before the run (the estimates start at its biases).
CALIBRATED_BIAS_STD = (1e-4, 0.01)

#: Name of the logged normalized innovation squared (after the readings).
NIS_NAME = "ekf_nis"


@dataclass(frozen=True)
class EstimatorKernel:
    """The compiled form of an estimator (the contract of issue #24 with the sampled controller).

    Attributes
    ----------
    source : str
        Numba source defining ``estimate(t, k, x, p, g, o, u_prev, xs, lg)`` (it calls the
        model's ``rhs``; helpers are prefixed ``_ekf_``).
    block : ndarray
        The estimator's block of the run-time array (settings, then its memory).
    tag : str
        Readable part of the kernel module's name.
    log_names : tuple of str
        The floats written at ``g[lg:]`` per sample: the readings, then ``ekf_nis``.
    allocation_free : bool
        Whether ``estimate`` creates no array (beyond what the model's ``rhs`` does): the
        sampled loop around it may then be compiled without reference counting.
    """

    source: str
    block: np.ndarray
    tag: str
    log_names: tuple[str, ...] = ()
    allocation_free: bool = False


def _check(name: str, value: Any, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"EKF {name} = {value!r} is not a number; give a finite value.")
    v = float(value)
    ok = math.isfinite(v) and (v > 0 if positive else v >= 0)
    if not ok:
        raise InvalidInputError(f"EKF {name} = {value!r} must be finite and {'> 0' if positive else '>= 0'}.")
    return v


class EKF:
    """An extended Kalman filter of a model's states and its IMU biases.

    Parameters
    ----------
    model : Model, optional
        The model it estimates (also given by :meth:`bind` or :meth:`kernel`); an explicit
        model with pseudo-velocities first (eq. 54), such as the unicycle.
    sensors : SensorSet, optional
        What it reads (default: :func:`appell.sensors.default_sensors`).
    rate_hz : float, optional
        Its sample rate (Hz); default: the sampled controller's.
    process_noise : float
        White-noise density of the pseudo-accelerations the model misses (rad/s^2/sqrt(Hz)).
    coordinate_noise : float
        The same on the coordinate rates (rad/s/sqrt(Hz) or m/s/sqrt(Hz)).
    substeps : int
        RK4 substeps of the prediction over one sample.
    initial_std : (float, float)
        Standard deviations of the initial estimate: pseudo-velocities, coordinates.
    gyro_bias_std, accel_bias_std : float, optional
        Standard deviations of the initial bias estimates (rad/s, m/s^2); default
        :data:`UNCALIBRATED_BIAS_STD`, or :data:`CALIBRATED_BIAS_STD` with ``calibrated_bias``.
    calibrated_bias : bool
        Start the bias estimates from the IMU's initial biases (what a still-stand calibration
        before the run measures, to about 0.006 deg/s and 1 mg; then the bias walk is left to
        track) instead of zero. Nothing measures the heading: an uncalibrated gyro bias about
        the body's z axis is only weakly observable (through the coupling of yaw rate and lean
        at speed), and its residual turns into heading drift (docs/prototype.md).
    """

    name = "ekf"

    def __init__(
        self,
        model: Model | None = None,
        sensors: SensorSet | None = None,
        rate_hz: float | None = None,
        process_noise: float = 0.05,
        *,
        coordinate_noise: float = 1e-3,
        substeps: int = 1,
        initial_std: Sequence[float] = (0.05, 0.01),
        gyro_bias_std: float | None = None,
        accel_bias_std: float | None = None,
        calibrated_bias: bool = False,
    ) -> None:
        if sensors is not None and not isinstance(sensors, SensorSet):
            raise InvalidInputError(
                f"EKF sensors = {sensors!r} is not a SensorSet; give appell.sensors.SensorSet(...)."
            )
        self.model = model
        self.sensors = sensors
        self.rate_hz = None if rate_hz is None else _check("rate_hz", rate_hz, positive=True)
        self.process_noise = _check("process_noise", process_noise)
        self.coordinate_noise = _check("coordinate_noise", coordinate_noise)
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise InvalidInputError(f"EKF substeps = {substeps!r} must be a positive integer; give e.g. 1.")
        self.substeps = int(substeps)
        std = tuple(initial_std)
        if len(std) != 2:
            raise InvalidInputError(
                f"EKF initial_std = {initial_std!r} needs 2 values (pseudo-velocities, coordinates)."
            )
        self.initial_std = (_check("initial_std", std[0]), _check("initial_std", std[1]))
        if not isinstance(calibrated_bias, (bool, np.bool_)):
            raise InvalidInputError(f"EKF calibrated_bias = {calibrated_bias!r} must be true or false.")
        self.calibrated_bias = bool(calibrated_bias)
        gyro_default, accel_default = CALIBRATED_BIAS_STD if self.calibrated_bias else UNCALIBRATED_BIAS_STD
        self.gyro_bias_std = _check("gyro_bias_std", gyro_default if gyro_bias_std is None else gyro_bias_std)
        self.accel_bias_std = _check("accel_bias_std", accel_default if accel_bias_std is None else accel_bias_std)

    # ------------------------------------------------------------------ binding
    def _model(self, model: Model | None) -> Model:
        m = model if model is not None else self.model
        if m is None:
            raise InvalidInputError("this EKF has no model: give EKF(model, ...) or kernel(model, rate_hz).")
        reason = estimable_reason(m)
        if reason is not None:
            raise InvalidInputError(reason)
        return m

    def _rate(self, rate_hz: float | None) -> float:
        if rate_hz is not None:
            rate = _check("rate_hz", rate_hz, positive=True)
            if self.rate_hz is not None and abs(rate - self.rate_hz) > 1e-9 * rate:
                raise InvalidInputError(
                    f"EKF rate_hz = {self.rate_hz:g} Hz, but the sampled loop runs at {rate:g} Hz; the filter "
                    "steps once per sample: leave the EKF's rate out or give the same one."
                )
            return rate
        if self.rate_hz is None:
            raise InvalidInputError("this EKF has no rate: give EKF(..., rate_hz=...) or kernel(model, rate_hz).")
        return self.rate_hz

    def bound_sensors(self, model: Model | None = None) -> BoundSensors:
        """The sensor set on the model (the default set when none was given).

        Parameters
        ----------
        model : Model, optional
            The model (default: the EKF's).
        """
        m = self._model(model)
        return (self.sensors or default_sensors(m)).bind(m)

    def log_names(self, model: Model | None = None) -> tuple[str, ...]:
        """The names of the floats the step logs: the readings, then ``ekf_nis``.

        Parameters
        ----------
        model : Model, optional
            The model (default: the EKF's).
        """
        return (*self.bound_sensors(model).names, NIS_NAME)

    def filter_states(self, model: Model | None = None) -> tuple[int, ...]:
        """The states the covariance is carried over (all but the unmonitored cyclic coordinates no reading needs).

        A cyclic coordinate that no reading depends on and that the model does not monitor (the
        unicycle's ``x_G``, ``y_G``) is carried by the prediction only: neither the dynamics nor
        the readings depend on it, so the other states' estimates are exactly the full
        filter's. A monitored one (the unicycle's heading ``psi``, which the PD law steers) keeps
        its covariance: its cross-covariances carry the corrections of the rates into it.

        Parameters
        ----------
        model : Model, optional
            The model (default: the EKF's).
        """
        m = self._model(model)
        reads = set(self.bound_sensors(m).sources.reads)
        dropped = {c for c in m.cyclic_coordinates if c not in reads and c not in m.monitored_states}
        return tuple(i for i, name in enumerate(m.state_names) if name not in dropped)

    def settings(self, model: Model | None = None, rate_hz: float | None = None) -> dict[str, np.ndarray]:
        """The filter's numbers at the rate: ``R``, ``Q`` (per sample), ``P0``, and the sensors' table.

        Parameters
        ----------
        model : Model, optional
            The model (default: the EKF's).
        rate_hz : float, optional
            The sample rate (default: the EKF's).
        """
        m = self._model(model)
        rate = self._rate(rate_hz)
        bound = self.bound_sensors(m)
        tab = bound.channel_table(rate)
        T = 1.0 / rate
        n, ns, nb = m.n_states, len(m.sigma_names), bound.n_bias
        R = tab["noise"] ** 2 + tab["resolution"] ** 2 / 12.0 + 1e-12
        Q = np.concatenate(
            [
                np.full(ns, self.process_noise**2 * T),
                np.full(n - ns, self.coordinate_noise**2 * T),
                tab["bias_walk"] ** 2 + 1e-14,
            ]
        )
        bias_std = np.tile(np.r_[[self.gyro_bias_std] * 3, [self.accel_bias_std] * 3], nb // 6)
        P0 = np.concatenate(
            [np.full(ns, self.initial_std[0] ** 2), np.full(n - ns, self.initial_std[1] ** 2), bias_std**2]
        )
        keep = np.r_[np.array(self.filter_states(m), dtype=int), n + np.arange(nb)]
        bias_est0 = tab["bias0"] if self.calibrated_bias else np.zeros(nb)
        out = {"R": R, "Q": Q[keep], "P0": P0[keep], "T": np.array([T]), "keep": keep, "bias_est0": bias_est0}
        return {**out, **tab}

    def block(self, model: Model | None = None, rate_hz: float | None = None) -> np.ndarray:
        """The estimator's block (:data:`appell.estimation.kernel.BLOCK_LAYOUT`), memory zeroed.

        Parameters
        ----------
        model : Model, optional
            The model (default: the EKF's).
        rate_hz : float, optional
            The sample rate (default: the EKF's).
        """
        m = self._model(model)
        bound = self.bound_sensors(m)
        st = self.settings(m, rate_hz)
        c = bound.constants()
        ny, nb = len(bound.names), bound.n_bias
        nf = len(st["keep"]) - nb
        _, nw = workspace_length(m.n_states, len(m.sigma_names), nb, ny, len(c), nf)
        offsets, size = block_offsets(len(c), ny, nb, len(st["keep"]), m.n_states + nb, nw)
        out = np.zeros(size)
        values: dict[str, Any] = {
            "seed": [float(bound.sensors.seed)],
            "dt": st["T"],
            "c": c,
            "noise": st["noise"],
            "range": st["range"],
            "resolution": st["resolution"],
            "bias0": st["bias0"],
            "walk": st["bias_walk"],
            "R": st["R"],
            "Q": st["Q"],
            "P0": st["P0"],
            "bias_est0": st["bias_est0"],
        }
        for name, v in values.items():
            out[offsets[name] : offsets[name] + len(v)] = v
        return out

    def kernel(self, model: Model | None = None, rate_hz: float | None = None) -> EstimatorKernel:
        """The compiled step for ``model`` at ``rate_hz`` (:class:`EstimatorKernel`).

        Parameters
        ----------
        model : Model, optional
            The model (default: the EKF's).
        rate_hz : float, optional
            The sample rate (default: the EKF's).
        """
        m = self._model(model)
        bound = self.bound_sensors(m)
        src = bound.sources
        source = estimator_source(
            src.kernel,
            src.rhs_jacobian,
            m.n_states,
            len(m.sigma_names),
            bound.n_bias,
            len(bound.names),
            len(bound.constants()),
            self.substeps,
            self.filter_states(m),
        )
        return EstimatorKernel(source, self.block(m, rate_hz), f"ekf{len(bound.names)}", self.log_names(m), True)

    def reference(self, model: Model | None = None, rate_hz: float | None = None) -> EKFReference:
        """The same step in NumPy (:class:`EKFReference`).

        Parameters
        ----------
        model : Model, optional
            The model (default: the EKF's).
        rate_hz : float, optional
            The sample rate (default: the EKF's).
        """
        m = self._model(model)
        return EKFReference(m, self.bound_sensors(m), self.settings(m, rate_hz), self.substeps)

    def describe(self) -> str:
        """One-line description."""
        rate = "the loop's rate" if self.rate_hz is None else f"{self.rate_hz:g} Hz"
        return f"EKF({rate}, process_noise={self.process_noise:g})"


def estimable_reason(model: Model | type[Model]) -> str | None:
    """Why the compiled EKF cannot run on ``model`` (``None`` when it can).

    Parameters
    ----------
    model : Model or type of Model
        The model (or its class).
    """
    from appell.models.components import sensor_mounts_of

    ns = len(model.sigma_names)
    if model.numeric_code().get("form", "explicit") != "explicit":
        return (
            f"the EKF runs on explicit models (the unicycle); {model.name} is derived in the implicit form, whose "
            "readings need the dependent speeds solved numerically at each sample: its sensors read in NumPy "
            "(appell.sensors), but no compiled EKF is built for it."
        )
    if tuple(model.state_names[:ns]) != tuple(model.sigma_names):
        return f"the EKF needs the pseudo-velocities first in the state (eq. 54); {model.name} orders them otherwise."
    if not sensor_mounts_of(model).bodies and not sensor_mounts_of(model).encoders:
        return f"{model.name} declares no sensor bodies or encoders (SensorMounts); the EKF has nothing to read."
    return None


class EKFReference:
    """The EKF step of :mod:`appell.estimation.kernel` in NumPy (one object per run).

    The noise comes from NumPy's generator seeded with the sensors' seed (another stream than
    the compiled step's); with zero noise and bias walk both give the same numbers.

    Parameters
    ----------
    model : Model
    sensors : BoundSensors
    settings : dict
        :meth:`EKF.settings`.
    substeps : int
        RK4 substeps of the prediction.
    """

    def __init__(self, model: Model, sensors: BoundSensors, settings: dict[str, np.ndarray], substeps: int) -> None:
        self.model = model
        self.sensors = sensors
        self.s = settings
        self.substeps = substeps
        self.n = model.n_states
        self.nb = sensors.n_bias
        self.rng = np.random.default_rng(sensors.sensors.seed)
        self.z = np.zeros(self.n + self.nb)
        self.P = np.zeros((self.n + self.nb,) * 2)
        self.bias = settings["bias0"].copy()

    def _propagate(self, x: np.ndarray, u: np.ndarray, T: float) -> np.ndarray:
        h = T / self.substeps
        y = x.copy()
        f = self.model.rhs
        for _ in range(self.substeps):
            k1 = f(y, u)
            k2 = f(y + 0.5 * h * k1, u)
            k3 = f(y + 0.5 * h * k2, u)
            k4 = f(y + h * k3, u)
            y = y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return y

    def step(self, t: float, k: int, x: Any, u_prev: Any) -> tuple[np.ndarray, np.ndarray]:
        """One sample: ``(estimate of the state, log row)`` (the readings, then the NIS).

        Parameters
        ----------
        t : float
            Sample time (s).
        k : int
            Sample index (0 starts the run).
        x : array_like, shape (n,)
            The true state.
        u_prev : array_like, shape (m,)
            The input over the last interval.
        """
        s, n, nb = self.s, self.n, self.nb
        keep = s["keep"]  # the filter states, then the biases (indices into [x, b])
        fs = keep[keep < n]
        nf = len(fs)
        x = np.asarray(x, dtype=float)
        u = np.asarray(u_prev, dtype=float)
        T = float(s["T"][0])
        if k == 0:
            self.rng = np.random.default_rng(self.sensors.sensors.seed)
            self.bias = s["bias0"].copy()
            self.z = np.r_[x, s["bias_est0"]]
            self.P = np.diag(s["P0"])
        else:
            self.bias = self.bias + s["bias_walk"] * self.rng.standard_normal(nb)
        y, _ = self.sensors.exact(x, u)
        y[:nb] += self.bias + s["noise"][:nb] * self.rng.standard_normal(nb)
        res = s["resolution"]
        y = np.where(res > 0, np.round(y / np.where(res > 0, res, 1.0)) * res, y)
        use = np.abs(y) < s["range"]
        y = np.clip(y, -s["range"], s["range"])
        zx = self.z[:n].copy()
        if k > 0:
            zx = self._propagate(zx, u, T)
            A, _ = self.model.jacobian(zx, u)
            AT = A[np.ix_(fs, fs)] * T
            Pa = np.eye(nf + nb)
            Pa[:nf, :nf] = np.eye(nf) + AT + AT @ AT / 2
            self.P = Pa @ self.P @ Pa.T
            self.P = 0.5 * (self.P + self.P.T) + np.diag(s["Q"])
        yh, Hs = self.sensors.exact(zx, u)
        H = np.zeros((len(y), nf + nb))
        H[:, :nf] = Hs[:, fs]
        H[:nb, nf:] = np.eye(nb)
        yh[:nb] += self.z[n:]
        Hu = H[use]
        S = Hu @ self.P @ Hu.T + np.diag(s["R"][use])
        nu = (y - yh)[use]
        K = np.linalg.solve(S, Hu @ self.P).T
        nis = float(nu @ np.linalg.solve(S, nu))
        dz = K @ nu
        self.z = np.r_[zx, self.z[n:]]
        self.z[fs] += dz[:nf]
        self.z[n:] += dz[nf:]
        self.P = self.P - K @ (Hu @ self.P)
        self.P = 0.5 * (self.P + self.P.T)
        return self.z[:n].copy(), np.r_[y, nis]


def consistency(nis: Any, n_channels: int, confidence: float = 0.95) -> dict[str, float]:
    """The filter's consistency from its normalized innovations squared (NIS).

    A consistent filter's NIS is chi-squared with ``n_channels`` degrees of freedom: its mean is
    ``n_channels`` and a share ``confidence`` of the samples lies inside the two-sided bounds.

    Parameters
    ----------
    nis : array_like
        The logged ``ekf_nis`` per sample.
    n_channels : int
        Channels used per sample (the readings).
    confidence : float
        Two-sided probability of the bounds.

    Returns
    -------
    dict
        ``mean_nis``, ``expected``, ``lower``, ``upper`` and ``inside`` (the share of samples
        within the bounds).
    """
    from scipy.stats import chi2

    v = np.asarray(nis, dtype=float)
    v = v[np.isfinite(v)]
    lo, hi = chi2.ppf([(1 - confidence) / 2, (1 + confidence) / 2], n_channels)
    inside = float(np.mean((v >= lo) & (v <= hi))) if len(v) else math.nan
    return {
        "mean_nis": float(np.mean(v)) if len(v) else math.nan,
        "expected": float(n_channels),
        "lower": float(lo),
        "upper": float(hi),
        "inside": inside,
    }


def estimator_summary(model: Model, sol: Any, channels: int) -> dict[str, Any]:
    """How well a run's estimator did: RMS estimate error per monitored state, and the NIS.

    Parameters
    ----------
    model : Model
        The run's model.
    sol : Solution
        A run with the ``<state>_est`` columns and the logged ``ekf_nis`` (a sampled run on
        an :class:`EKF`).
    channels : int
        Readings per sample (the NIS's degrees of freedom).

    Returns
    -------
    dict
        ``rms_error`` (state -> RMS of ``<state>_est - <state>`` in the state's units, over the
        saved samples after the first estimate), ``channels`` (readings per sample) and the
        :func:`consistency` report of ``ekf_nis``.
    """
    t = np.asarray(sol.t, dtype=float)
    nis = np.asarray(sol[NIS_NAME], dtype=float)
    first = np.nonzero(np.isfinite(nis))[0]
    start = int(first[0]) + 1 if len(first) else len(t)  # the first sample has no prediction
    rms: dict[str, float] = {}
    for name in model.monitored_states:
        err = np.asarray(sol[f"{name}_est"], dtype=float)[start:] - np.asarray(sol[name], dtype=float)[start:]
        rms[name] = float(np.sqrt(np.mean(err**2))) if len(err) else math.nan
    return {"rms_error": rms, "channels": int(channels), **consistency(nis[start:], int(channels))}


def estimator_summary_line(entry: dict[str, Any]) -> str:
    """The line ``appell simulate`` prints for :func:`estimator_summary` (angles in degrees).

    Parameters
    ----------
    entry : dict
        The summary entry.
    """
    errs = ", ".join(f"{k} {math.degrees(v):.3f} deg" for k, v in entry["rms_error"].items())
    return (
        f"estimator EKF: RMS estimate error {errs}; NIS mean {entry['mean_nis']:.2f} ({entry['expected']:g} "
        f"expected), {100 * entry['inside']:.0f} % of samples inside the 95 % bounds"
    )
