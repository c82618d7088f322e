"""DC motors with back-EMF, a current loop and the supply limits, wrapped around any control law.

The electrical model (what a vehicle-dynamics engineer sizing the drive expects):

* **Quasi-static current.** Each motor runs a current (torque) loop in its drive, much faster
  than the vehicle: the winding's electrical time constant ``L / R`` is a fraction of a
  millisecond for motors of this size, the balancing modes of the paper's unicycle take tenths
  of a second. The current therefore reaches the value the loop asks for within one step, and
  ``L di/dt`` is neglected: the current is an algebraic function of the command and the shaft
  speed, no state is added. The run summary reports ``L / R`` beside the step
  (``quasi_static``: ``L / R <= dt``) so a slow winding is seen, not hidden.
* **Back-EMF** ``e = k_e N omega`` with ``k_e = k_t`` (SI units: V s/rad = N m/A), ``N`` the
  gear ratio and ``omega`` the output shaft's speed relative to what it reacts on: the rate of
  the driven flywheel's coordinate, or the relative rate the model declares
  (:attr:`appell.models.components.Motors.relative_rates`, e.g. the unicycle's wheel motor at
  ``phi' - gamma'``), from the kinematic equations (eq. 19, found by name).
* **Supply and current limits.** The drive asks for ``i* = tau* / (N k_t)`` for the commanded
  torque ``tau*``, clipped to ``|i| <= current_limit``; the bridge can apply at most
  ``|V| <= voltage_limit``, so with ``V = R i + e`` the current is also confined to
  ``[(-V_lim - e) / R, (V_lim - e) / R]`` (applied last: past the no-load speed the back-EMF
  forces a braking current whatever the loop asks). The motor delivers ``tau = N k_t i``.
  Its no-load speed is ``V_lim / (N k_t)`` at the output and its torque falls linearly to zero
  there (slope ``(N k_t)^2 / R``).
* **Rotor inertia neglected, and said so.** The rotor's inertia reflected through the gear,
  ``N^2 J_r``, adds to the driven body's inertia about the motor axis. For the paper's unicycle
  with the example motor of docs/prototype.md (``J_r = 1e-5 kg m^2``, ``N = 4``) it is
  ``1.6e-4 kg m^2``, 1.4 % of the balancing flywheel's ``m_b r_b^2 / 2 = 0.01125 kg m^2``: well
  inside the uncertainty of the flywheel itself, so the equations of motion are not rederived
  for it. :attr:`DCMotor.reflected_inertia` gives the number for another motor.

:class:`Actuated` wraps a controller with a compiled kernel; its kernel (numba, no Python per
step) calls the inner law with the inner array ``g[:o]`` and appends, per input, the block
``(on, N, k_t, R, V_lim, I_lim)`` (the wrapper protocol of :mod:`appell.simulate.controller`).
It is evaluated wherever the inner law is: at every stage, or once per step when the inner law
holds its input (a sampled loop). After a run (:meth:`Actuated.annotate`) the currents,
voltages, delivered and commanded torques are columns of the solution (``M_b_current``,
``M_b_voltage``, ``M_b_delivered``, ``M_b_cmd``) and ``meta["motors"]`` says when and which
motor saturated (:func:`motor_report`).
"""

from __future__ import annotations

import math
import re
from collections import ChainMap
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._validate import is_checked
from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.components import motors_of
from appell.simulate.controller import Controller, ControllerKernel, without_counting

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "MOTOR_COLUMNS",
    "Actuated",
    "DCMotor",
    "motor_columns",
    "motor_report",
    "motor_summary_line",
    "shaft_speeds",
    "write_motor_csv",
]

#: The per-motor columns a run with motors gains (``<input>_<suffix>``): the winding current (A),
#: the voltage the drive applies (V), the delivered and the commanded torque (N m).
MOTOR_COLUMNS = ("current", "voltage", "delivered", "cmd")
#: Entries of one motor's block in the kernel's array ``g``: on, gear ratio, k_t, R, V_lim, I_lim.
_BLOCK = 6
#: Relative margin within which a current or voltage counts as at its limit (the kernel clips to it exactly).
_AT_LIMIT = 1e-9

_KERNEL = '''
@njit(**_JIT)
def control(t, x, p, g, u):
    """The inner law's torque through each motor: current and supply limits at the shaft speed."""
    o = int(g[g.shape[0] - 1])
    _motor_inner(t, x, p, g[:o], u)  # the inner law sees its own array (wrappers nest)
    w = _motor_shaft_rates(t, x, p)
    for k in range(N_INPUTS):
        b = o + 6 * k
        if g[b] > 0.5:
            gk = g[b + 1] * g[b + 2]  # N k_t: output torque per ampere, back-EMF per rad/s
            r = g[b + 3]
            e = gk * w[k]
            i = u[k] / gk
            lim = g[b + 5]
            if i > lim:
                i = lim
            if i < -lim:
                i = -lim
            hi = (g[b + 4] - e) / r
            lo = (-g[b + 4] - e) / r
            if i > hi:
                i = hi
            if i < lo:
                i = lo
            u[k] = gk * i
'''


#: The DC motor values that may be 0 (no winding inductance, a rotor inertia neglected); the others are > 0.
_POSITIVE_ORDER = ("resistance", "torque_constant", "gear_ratio", "voltage_limit", "current_limit")
_MAY_BE_ZERO_ORDER = ("inductance", "rotor_inertia")
_MAY_BE_ZERO = frozenset(_MAY_BE_ZERO_ORDER)


def _positive(name: str, value: Any, *, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (>= 0 with ``allow_zero``), else an error naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InvalidParameterError(f"DCMotor {name}={value!r} is not a number; give it in SI units.")
    v = float(value)
    bound = ">= 0" if allow_zero else "> 0"
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InvalidParameterError(
            f"DCMotor {name}={v!r} must be finite and {bound} (a motor's constants and limits are physical "
            f"magnitudes); give a value {bound}."
        )
    return v


@dataclass(frozen=True)
class DCMotor:
    """A geared DC motor with a current-controlled drive (see the module notes for the model).

    Parameters
    ----------
    resistance : float
        Winding resistance ``R`` (ohm), > 0.
    inductance : float
        Winding inductance ``L`` (H), >= 0 (only ``L / R`` is used: the current is quasi-static).
    torque_constant : float
        ``k_t`` (N m/A) at the motor shaft, > 0; the back-EMF constant ``k_e`` equals it (V s/rad).
    gear_ratio : float
        ``N`` (motor turns per output turn), > 0.
    rotor_inertia : float
        ``J_r`` (kg m^2) at the motor shaft, >= 0 (reflected ``N^2 J_r``; neglected in the dynamics).
    voltage_limit : float
        Supply voltage ``V_lim`` (V), > 0: ``|R i + e| <= V_lim``.
    current_limit : float
        Current limit ``I_lim`` (A) of the drive, > 0.

    Raises
    ------
    InvalidParameterError
        A constant or limit that is not a finite number of the right sign (the message names it).
    """

    resistance: float
    inductance: float
    torque_constant: float
    gear_ratio: float
    rotor_inertia: float
    voltage_limit: float
    current_limit: float

    def __post_init__(self) -> None:
        # the constants and limits > 0 first, then those that may be 0 (the order of the messages)
        for name in (*_POSITIVE_ORDER, *_MAY_BE_ZERO_ORDER):
            value = getattr(self, name)
            if is_checked(name, value):  # checked where it entered (a scenario's [motors.<input>] table)
                object.__setattr__(self, name, float(value))
            else:
                object.__setattr__(self, name, _positive(name, value, allow_zero=name in _MAY_BE_ZERO))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> DCMotor:
        """A motor from a ``[motors.<input>]`` table (every field by name).

        Parameters
        ----------
        values : mapping
            The seven fields of :class:`DCMotor`.
        """
        return cls(**{name: values[name] for name in cls.__dataclass_fields__})

    @property
    def torque_per_ampere(self) -> float:
        """``N k_t`` (N m/A at the output; also the back-EMF in V per rad/s of the output)."""
        return self.gear_ratio * self.torque_constant

    @property
    def no_load_speed(self) -> float:
        """Output speed (rad/s) at which the back-EMF reaches the supply voltage: ``V_lim / (N k_t)``."""
        return self.voltage_limit / self.torque_per_ampere

    @property
    def stall_torque(self) -> float:
        """Largest output torque at standstill (N m): ``N k_t min(I_lim, V_lim / R)``."""
        return self.torque_per_ampere * min(self.current_limit, self.voltage_limit / self.resistance)

    @property
    def electrical_time_constant(self) -> float:
        """``L / R`` (s): how fast the winding current follows the drive's voltage."""
        return self.inductance / self.resistance

    @property
    def reflected_inertia(self) -> float:
        """``N^2 J_r`` (kg m^2): the rotor's inertia seen at the output (neglected in the dynamics)."""
        return self.gear_ratio**2 * self.rotor_inertia

    def current(self, torque: Any, speed: Any) -> np.ndarray:
        """The winding current (A) for commanded output torques and output shaft speeds.

        Parameters
        ----------
        torque : array_like
            Commanded output torque (N m).
        speed : array_like
            Output shaft speed (rad/s) relative to what the motor reacts on.
        """
        gk = self.torque_per_ampere
        e = gk * np.asarray(speed, dtype=float)
        i = np.clip(np.asarray(torque, dtype=float) / gk, -self.current_limit, self.current_limit)
        return np.clip(i, (-self.voltage_limit - e) / self.resistance, (self.voltage_limit - e) / self.resistance)

    def deliver(self, torque: Any, speed: Any) -> np.ndarray:
        """The output torque (N m) the motor delivers for a command at a shaft speed.

        Parameters
        ----------
        torque : array_like
            Commanded output torque (N m).
        speed : array_like
            Output shaft speed (rad/s).
        """
        return self.torque_per_ampere * self.current(torque, speed)

    def block(self) -> list[float]:
        """The motor's entries of the kernel array: ``(1, N, k_t, R, V_lim, I_lim)``."""
        return [1.0, self.gear_ratio, self.torque_constant, self.resistance, self.voltage_limit, self.current_limit]


def _shaft_coordinates(model: Model | type[Model], name: str) -> tuple[str, str | None]:
    """The coordinates of input ``name``'s shaft speed, else an error saying what the model declares."""
    motors = motors_of(model)
    found = motors.shaft_coordinates(name)
    if found is None:
        declared = sorted({*motors.flywheels, *motors.relative_rates})
        where = (
            f"put motors on {', '.join(declared)} (the inputs its Motors component gives a shaft speed)"
            if declared
            else "its Motors component gives no input a shaft speed, so leave its inputs ideal"
        )
        raise InvalidInputError(
            f"a DCMotor on input {name!r}: {model.name!r} declares no flywheel or relative rate for it, so its "
            f"back-EMF speed is unknown; {where}."
        )
    return found


def _shaft_law(model: Model) -> tuple[str, str] | None:
    """``(kernel, numpy)`` sources of the shaft speeds as a law ``u[k] = omega_k`` (eq. 19), or None."""
    motors = motors_of(model)
    pairs = {n: motors.shaft_coordinates(n) for n in model.input_names}
    if not any(pairs.values()):
        return None
    from appell.control.symbolic import law_sources

    cls = type(model)

    def build() -> tuple[list[Any], list[Any], None]:
        import sympy as sm

        from appell.models.protocol import coordinate_rate

        exprs = []
        for inp in cls.input_names:
            pair = pairs[inp]
            if pair is None:
                exprs.append(sm.Integer(0))
                continue
            rate = coordinate_rate(cls, pair[0])
            exprs.append(rate - coordinate_rate(cls, pair[1]) if pair[1] is not None else rate)
        return exprs, [], None

    return law_sources(cls, f"motor-shaft-rates:{sorted(pairs.items())!r}", build)


def shaft_rates_source(model: Model) -> str:
    """Numba source of ``_motor_shaft_rates(t, x, p)``: every input's output shaft speed (eq. 19) as a tuple.

    One evaluation of the (common-subexpression) rates per call; 0 for an input without a shaft speed.
    """
    law = _shaft_law(model)
    m = model.n_inputs
    if law is None:
        zeros = ", ".join(["0.0"] * m)
        return f"@njit(**_JIT)\ndef _motor_shaft_rates(t, x, p):\n    return ({zeros},)\n"
    known = _rate_sources.get((law[0], m))
    if known is not None:  # a run builds its kernel's source anew (three times)
        return known
    lines, values = [], ["0.0"] * m
    for line in law[0].splitlines():
        found = re.match(r"^    u\[(\d+)\] = (.*)$", line)
        if found:
            values[int(found.group(1))] = f"_motor_w{found.group(1)}"
            lines.append(f"    _motor_w{found.group(1)} = {found.group(2)}")
        elif line.startswith("def control("):
            lines.append("def _motor_shaft_rates(t, x, p):")
        else:
            lines.append(line)
    out = _rate_sources[(law[0], m)] = "\n".join([*lines, f"    return ({', '.join(values)},)", ""])
    return out


#: :func:`shaft_rates_source` by the rates' law source and the number of inputs.
_rate_sources: dict[tuple[str, int], str] = {}


def shaft_speeds(model: Model, x: Any) -> np.ndarray:
    """Output shaft speed of every input (rad/s; 0 where none is declared) at the state(s) ``x``.

    Parameters
    ----------
    model : Model
        The model (its Motors component names the coordinates).
    x : array_like, shape (n,) or (K, n)
        States.
    """
    X = np.asarray(x, dtype=float)
    law = _shaft_law(model)
    if law is None:
        return np.zeros(X.shape[:-1] + (model.n_inputs,))
    fn = _numpy_laws.get(law[1])
    if fn is None:
        from appell.mechanics.codegen import compile_source

        # the rates alone: the law's Jacobian K (an array of n_saved x m x n) is not needed here
        rates = "\n".join(ln for ln in law[1].splitlines() if not re.match(r"\s+K(\[| = )", ln))
        rates = rates.replace("return (u, K,)", "return (u, None,)")
        fn = _numpy_laws[law[1]] = compile_source(law[1] if re.search(r"\bK\b", rates) else rates, "law")
    with np.errstate(all="ignore"):
        w, _ = fn(X, model.p, np.zeros(0))
    return np.asarray(w, dtype=float).reshape(X.shape[:-1] + (model.n_inputs,))


#: The NumPy shaft-speed functions by source (compiled once per process).
_numpy_laws: dict[str, Any] = {}


class Actuated(Controller):
    """A controller whose torques go through DC motors (the inputs not named stay ideal).

    Parameters
    ----------
    inner : Controller
        Any controller; the torque it commands is what the motors are asked for. With a
        compiled kernel the motors run in the compiled loop too.
    motors : mapping
        Input name -> :class:`DCMotor` (or the mapping of its fields).

    Examples
    --------
    >>> from appell.actuators import Actuated, DCMotor
    >>> from appell.control import PD
    >>> from appell.models.unicycle import Unicycle
    >>> m = DCMotor(0.6, 3e-4, 0.05, 4.0, 1e-5, 24.0, 25.0)
    >>> law = Actuated(PD(), {"M_b": m}).bind(Unicycle())
    >>> round(m.no_load_speed, 6), round(m.stall_torque, 6)
    (120.0, 5.0)
    >>> law.describe()
    'Actuated(PD(p_w=15, d_w=15, p_b=30, d_b=15, p_s=15, d_s=15), motors on M_b)'
    """

    name = "Actuated"

    def __init__(self, inner: Controller, motors: Mapping[str, DCMotor | Mapping[str, Any]]) -> None:
        if isinstance(inner, Actuated):  # its kernel would define the same names twice
            raise InvalidInputError("Actuated(Actuated(...)): give every motor to one Actuated around the law.")
        if not isinstance(motors, Mapping) or not motors:
            raise InvalidInputError(
                f"motors={motors!r}: give a mapping of input names to DCMotor, e.g. {{'M_b': DCMotor(...)}}."
            )
        self.inner = inner
        self.motors: dict[str, DCMotor] = {
            str(k): v if isinstance(v, DCMotor) else DCMotor.from_dict(v) for k, v in motors.items()
        }
        self.model: Model | None = None
        self.hold_input = bool(inner.hold_input)
        # the kernel's source by the inner law's (a run asks for the kernel three times)
        self._source: tuple[tuple[bool, bool, str], str] | None = None
        self._bound_from: Any = None
        self.gain_names = tuple(inner.gain_names)

    def bind(self, model: Model) -> Actuated:
        """The inner law bound to ``model``, each motor checked against its inputs and shaft speeds.

        Bound to ``model`` already, it is itself (a run binds its controller again) unless its
        motors or the inner law's binding changed since.
        """
        if self.model is model and self._bound_from == sorted(self.motors.items()):
            if self.inner.bind(model) is self.inner:
                return self
        for name in self.motors:
            if name not in model.input_names:
                raise InvalidInputError(
                    f"a DCMotor on {name!r}: {model.name!r} has inputs {', '.join(model.input_names)}; "
                    "name one of them."
                )
            _shaft_coordinates(model, name)
        out = Actuated(self.inner.bind(model), self.motors)
        out.model = model
        out._bound_from = sorted(out.motors.items())
        return out

    def _tail(self) -> np.ndarray:
        assert self.model is not None
        block: list[float] = []
        for name in self.model.input_names:
            motor = self.motors.get(name)
            block += motor.block() if motor is not None else [0.0] * _BLOCK
        return np.asarray(block, dtype=float)

    def gain_rows(self, values: Any) -> np.ndarray:
        """The inner law's gain rows with the motor blocks appended (a batch varies the inner gains)."""
        rows = self.inner.gain_rows(values)
        tail = np.concatenate([self._tail(), [float(rows.shape[1])]])
        return np.ascontiguousarray(np.hstack([rows, np.broadcast_to(tail, (rows.shape[0], len(tail)))]))

    def deliver(self, command: Any, x: Any) -> np.ndarray:
        """Delivered torques (N m) for commanded torques ``command`` at the state(s) ``x``.

        Parameters
        ----------
        command : array_like, shape (m,) or (K, m)
            Commanded torques (N m).
        x : array_like, shape (n,) or (K, n)
            States.
        """
        if self.model is None:
            raise InvalidInputError("this Actuated controller is not bound: use Actuated(...).bind(model).")
        u = np.array(command, dtype=float)
        w = shaft_speeds(self.model, x)
        for k, name in enumerate(self.model.input_names):
            motor = self.motors.get(name)
            if motor is not None:
                u[..., k] = motor.deliver(u[..., k], w[..., k])
        return u

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The torques the motors deliver for the inner law's command at ``(t, x)``.

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units.
        """
        return self.deliver(self.inner.law(t, x), x)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Delivered torques at ``t = 0`` for the state(s) ``x``."""
        return self.deliver(self.inner(x), x)

    def kernel(self) -> ControllerKernel | None:
        """The inner kernel renamed, the motor blocks appended to its ``g`` (offset in the last entry)."""
        inner = self.inner.kernel()
        if inner is None or self.model is None:
            return None
        g = np.concatenate([inner.gains, self._tail(), [float(len(inner.gains))]])
        key = (inner.allocation_free, inner.calls_rhs, inner.source)  # (the same string object: compared at once)
        if self._source is None or self._source[0] != key:
            src = inner.source.replace("def control(", "def _motor_inner(", 1)
            rates = shaft_rates_source(self.model)
            body = without_counting(rates + "\n" + _KERNEL, inner.allocation_free, inner.calls_rhs)
            self._source = (key, src + "\n\n" + body)
        return ControllerKernel(
            self._source[1], np.ascontiguousarray(g), f"motors-{inner.tag}", inner.allocation_free, inner.calls_rhs
        )

    # the hooks of a loop with per-run memory (appell.control.sampled), forwarded from the inner law:
    # absent (None) when the inner has none, so simulate sees exactly what it would see on the inner
    @property
    def check_run(self) -> Any:
        """The inner law's ``check_run(solver, dt, t_final)`` (a sampled loop's demands), or ``None``."""
        return getattr(self.inner, "check_run", None)

    @property
    def lanes_refused(self) -> Any:
        """Why the lane kernels do not run the inner law (per-run memory), or ``None``."""
        return getattr(self.inner, "lanes_refused", None)

    @property
    def jax_refused(self) -> Any:
        """Why the JAX backend does not run the inner law (a sampled law's estimator), or ``None``."""
        return getattr(self.inner, "jax_refused", None)

    @property
    def logging_gains(self) -> Any:
        """``logging_gains(t_final)``: the inner's row with room for its log, the motor blocks appended."""
        inner = getattr(self.inner, "logging_gains", None)
        if inner is None:
            return None

        def gains(t_final: float) -> np.ndarray:
            from appell.control.sampled import Sampled

            if isinstance(self.inner, Sampled):  # the row with the motor blocks, in one allocation
                return self.inner.logging_gains(t_final, tail=self._tail())
            row = np.asarray(inner(t_final), dtype=float)
            return np.ascontiguousarray(np.concatenate([row, self._tail(), [float(len(row))]]))

        return gains

    @property
    def log_columns(self) -> Any:
        """``log_columns(g, t)``: the inner's columns, read from its part ``g[:int(g[-1])]`` of the row."""
        inner = getattr(self.inner, "log_columns", None)
        if inner is None:
            return None
        return lambda g, t: inner(g[: int(g[-1])], t)

    def compiled_reason(self) -> str | None:
        """Why this controller has no kernel: its inner law's reason (``None`` when it has one)."""
        return None if self.kernel() is not None else self.inner.compiled_reason()

    def annotate(self, sol: Any) -> None:
        """Add the motor columns and the saturation report (``meta["motors"]``) to a finished run.

        Parameters
        ----------
        sol : Solution
            A run of this controller (its saved states and delivered inputs).
        """
        if self.model is None or not len(sol.t):
            return
        self.inner.annotate(sol)  # a wrapped sampled loop adds its <input>_cmd columns first
        from appell.simulate.solution import DeclaredColumns

        model, motors, x, u = self.model, self.motors, sol.x, sol.u
        cmd = _commands(self.inner, sol)  # (read from the run's columns before the motors' join them)
        speeds = shaft_speeds(model, x)  # once for the report and the columns
        # the columns when read (a study reads the report), the report now (the run summary's)
        names = [f"{name}_{suffix}" for name in model.input_names if name in motors for suffix in MOTOR_COLUMNS]
        _add_columns(sol, DeclaredColumns(names, lambda: motor_columns(model, motors, x, u, cmd, speeds=speeds)))
        sol.meta["motors"] = motor_report(model, motors, sol.t, x, u, dt=sol.meta.get("dt"), speeds=speeds)

    def describe(self) -> str:
        """One-line description."""
        return f"Actuated({self.inner.describe()}, motors on {', '.join(self.motors)})"


def _commands(inner: Controller, sol: Any) -> np.ndarray:
    """The commanded torques at the saved samples: a logged ``<input>_cmd`` column, else the inner law."""
    names = tuple(sol.input_names)
    derived = sol.meta.get("derived", {}) if inner.hold_input else {}  # only a held (sampled) law logs them
    # the logged columns are known without computing the model's derived ones (a run's cost)
    if names and all(f"{n}_cmd" in derived for n in names):
        return np.column_stack([np.asarray(derived[f"{n}_cmd"], dtype=float) for n in names])
    if _time_invariant(inner):  # all samples at once
        return np.asarray(inner(np.asarray(sol.x, dtype=float)), dtype=float).reshape(np.shape(sol.u))
    return np.array([np.asarray(inner.law(float(t), x), dtype=float) for t, x in zip(sol.t, sol.x)])


def _time_invariant(law: Controller) -> bool:
    """Whether ``law(x)`` on all saved states at once gives its command (a law of the state alone)."""
    from appell.control.limits import Saturated

    if isinstance(law, Saturated):  # limits of the state, around its inner law
        return _time_invariant(law.inner)
    return type(law).law is Controller.law


def _add_columns(sol: Any, columns: Mapping[str, np.ndarray]) -> None:
    """Merge ``columns`` into the run's named columns (``sol[name]``), beside the model's derived ones."""
    from appell.simulate.solution import LazyColumns

    before = sol.meta.get("derived", {})
    # the new columns first, then those known before (lazy ones stay lazy: ChainMap reads on demand)
    known = ChainMap(columns, getattr(before, "known", {}))  # type: ignore[arg-type]
    sol.meta["derived"] = LazyColumns(lambda: dict(before), known=known)


def motor_columns(
    model: Model,
    motors: Mapping[str, DCMotor],
    x: Any,
    delivered: Any,
    command: Any,
    *,
    speeds: Any = None,
) -> dict[str, np.ndarray]:
    """``<input>_current``, ``_voltage``, ``_delivered`` and ``_cmd`` of every motor at the saved samples.

    Parameters
    ----------
    model : Model
        The run's model.
    motors : mapping
        Input name -> :class:`DCMotor`.
    x : ndarray, shape (K, n)
        Saved states.
    delivered : ndarray, shape (K, m)
        The torques the motors delivered (the run's inputs, N m).
    command : ndarray, shape (K, m)
        The torques the controller commanded (N m).
    speeds : ndarray, shape (K, m), optional
        :func:`shaft_speeds` at ``x``, when the caller has them (else computed here).
    """
    w = shaft_speeds(model, x) if speeds is None else np.asarray(speeds, dtype=float)
    u = np.asarray(delivered, dtype=float)
    c = np.asarray(command, dtype=float)
    out: dict[str, np.ndarray] = {}
    for k, name in enumerate(model.input_names):
        motor = motors.get(name)
        if motor is None:
            continue
        i = u[:, k] / motor.torque_per_ampere
        out[f"{name}_current"] = i
        out[f"{name}_voltage"] = motor.resistance * i + motor.torque_per_ampere * w[:, k]
        out[f"{name}_delivered"] = u[:, k].copy()
        out[f"{name}_cmd"] = c[:, k].copy()
    return out


def _first(t: np.ndarray, flags: np.ndarray) -> float | None:
    return float(t[np.argmax(flags)]) if flags.any() else None


def motor_report(
    model: Model,
    motors: Mapping[str, DCMotor],
    t: Any,
    x: Any,
    delivered: Any,
    dt: float | None = None,
    *,
    speeds: Any = None,
) -> dict[str, dict[str, Any]]:
    """When and which motor saturated, and its peaks, JSON-ready (one entry per motor).

    A sample is at the voltage limit when ``|R i + e| >= V_lim`` and at the current limit when
    ``|i| >= I_lim`` (to a relative 1e-9: the kernel clips to them exactly).

    Parameters
    ----------
    model : Model
        The run's model.
    motors : mapping
        Input name -> :class:`DCMotor`.
    t : ndarray, shape (K,)
        Saved times (s).
    x : ndarray, shape (K, n)
        Saved states.
    delivered : ndarray, shape (K, m)
        The run's inputs (the delivered torques, N m).
    dt : float, optional
        The run's step (s), against which ``L / R`` is checked (``quasi_static``).
    speeds : ndarray, shape (K, m), optional
        :func:`shaft_speeds` at ``x``, when the caller has them (else computed here).

    Returns
    -------
    dict
        Per motor: ``saturated`` (bool), ``first_saturation_time`` (s or None), ``first_limit``
        (``"voltage"``, ``"current"`` or None), ``voltage_limit_fraction``,
        ``current_limit_fraction`` (shares of the saved samples), ``first_voltage_limit_time``,
        ``first_current_limit_time``, ``peak_current`` (A), ``peak_voltage`` (V),
        ``peak_delivered`` (N m), ``peak_shaft_speed`` (rad/s), ``no_load_speed`` (rad/s),
        ``stall_torque`` (N m), ``electrical_time_constant`` (s), ``quasi_static`` (bool or
        None without a step), ``reflected_inertia`` (kg m^2).
    """
    T = np.asarray(t, dtype=float)
    w = shaft_speeds(model, x) if speeds is None else np.asarray(speeds, dtype=float)
    u = np.asarray(delivered, dtype=float)
    report: dict[str, dict[str, Any]] = {}
    for k, name in enumerate(model.input_names):
        motor = motors.get(name)
        if motor is None:
            continue
        i = u[:, k] / motor.torque_per_ampere
        v = motor.resistance * i + motor.torque_per_ampere * w[:, k]
        at_v = np.abs(v) >= motor.voltage_limit * (1 - _AT_LIMIT)
        at_i = (np.abs(i) >= motor.current_limit * (1 - _AT_LIMIT)) & ~at_v
        first_v, first_i = _first(T, at_v), _first(T, at_i)
        first = min((s for s in (first_v, first_i) if s is not None), default=None)
        tau_e = motor.electrical_time_constant
        report[name] = {
            "saturated": first is not None,
            "first_saturation_time": first,
            "first_limit": None if first is None else ("voltage" if first == first_v else "current"),
            "first_voltage_limit_time": first_v,
            "first_current_limit_time": first_i,
            "voltage_limit_fraction": float(at_v.mean()) if len(T) else 0.0,
            "current_limit_fraction": float(at_i.mean()) if len(T) else 0.0,
            "peak_current": float(np.max(np.abs(i))) if len(T) else 0.0,
            "peak_voltage": float(np.max(np.abs(v))) if len(T) else 0.0,
            "peak_delivered": float(np.max(np.abs(u[:, k]))) if len(T) else 0.0,
            "peak_shaft_speed": float(np.max(np.abs(w[:, k]))) if len(T) else 0.0,
            "no_load_speed": motor.no_load_speed,
            "stall_torque": motor.stall_torque,
            "electrical_time_constant": tau_e,
            "quasi_static": None if dt is None else bool(tau_e <= float(dt)),
            "reflected_inertia": motor.reflected_inertia,
        }
    return report


def motor_summary_line(name: str, entry: Mapping[str, Any]) -> str:
    """One line of the run summary for motor ``name``'s :func:`motor_report` entry (rich markup).

    Parameters
    ----------
    name : str
        The input the motor drives.
    entry : mapping
        Its :func:`motor_report` entry.
    """
    head = (
        f"motor {name} (no-load {entry['no_load_speed']:.4g} rad/s, stall {entry['stall_torque']:.4g} N m): "
        f"peak {entry['peak_current']:.4g} A, {entry['peak_voltage']:.4g} V, "
        f"shaft {entry['peak_shaft_speed']:.4g} rad/s"
    )
    if entry["saturated"]:
        sat = (
            f"; [red]saturated[/red] first at t = {entry['first_saturation_time']:.3f} s ({entry['first_limit']} "
            f"limit), {100 * entry['voltage_limit_fraction']:.1f} % of the time at the voltage limit, "
            f"{100 * entry['current_limit_fraction']:.1f} % at the current limit"
        )
    else:
        sat = "; [green]never saturated[/green]"
    slow = ""
    if entry.get("quasi_static") is False:
        slow = f"; L/R = {1e3 * entry['electrical_time_constant']:.3g} ms exceeds the step (quasi-static current)"
    return head + sat + slow


def write_motor_csv(sol: Any, path: Any) -> Any:
    """Write ``t`` and the motor columns of a run (``<input>_current``, ...) as CSV; returns the path.

    Parameters
    ----------
    sol : Solution
        A run through :class:`Actuated` (its ``meta["motors"]`` names the motors).
    path : str or Path
        The file to write (atomically).
    """
    import csv
    from pathlib import Path

    from appell._atomic import atomic_open

    target = Path(path)
    names = [f"{m}_{c}" for m in sol.meta.get("motors", {}) for c in MOTOR_COLUMNS]
    table = np.column_stack([sol.t, *(sol[n] for n in names)]) if names else np.asarray(sol.t)[:, None]
    with atomic_open(target, "w", encoding=None, newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["t", *names])
        for row in table:
            writer.writerow([repr(float(v)) for v in row])
    return target
