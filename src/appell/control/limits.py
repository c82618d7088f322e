"""Actuators as they are: torque saturation per motor and flywheel speed limits.

A motor's torque is clipped to ``[-M_max, M_max]``; a motor whose flywheel spins at its top
speed (the rate, relative to the body, of the coordinate the model declares for it in
``motor_coordinates``, from the kinematic equations ``q' = W(q) sigma``, eq. 19) cannot
accelerate it further: a torque of the sign of that rate is set to zero. The body may still
drive the flywheel past the limit (the motor is then back-driven), which is physical.

:class:`Saturated` wraps any controller with a compiled kernel (e.g. the PD law of eq. 67)
with these limits in its kernel; :class:`~appell.control.pathfollow.PathFollower` applies
them itself. The model-specific part (which coordinate is which motor's flywheel) is the
model's ``motor_coordinates`` mapping, e.g. ``{"M_b": "<balancing flywheel angle>", ...}``.
Both kernels take a rate (its sines and cosines) only where its trig-free bound
(:func:`rate_bound`, :func:`motor_rate_bounds_source`) reaches the limit.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.control.base import Controller, ControllerKernel
from appell.errors import InvalidInputError, ModelDefinitionError
from appell.models.components import motors_of
from appell.simulate.controller import without_counting

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "PyJit",
    "Saturated",
    "limits_arrays",
    "motor_coordinates",
    "motor_rate_bounds_source",
    "motor_rates_source",
    "rate_bound",
]

NO_RATES = """@njit(**_JIT)
def _motor_rate(t, x, p, k):
    return 0.0
"""

#: :data:`NO_RATES` for the bounds (:func:`motor_rate_bounds_source`).
NO_BOUNDS = NO_RATES.replace("_motor_rate", "_motor_rate_bound")

_WRAPPER = '''
@njit(**_JIT)
def control(t, x, p, g, u):
    """The inner law, then torque saturation and flywheel speed limits; g = (inner g, limits, offset)."""
    o = int(g[g.shape[0] - 1])
    _inner_control(t, x, p, g[:o], u)  # the inner law sees its own array (wrappers nest)
    for i in range(N_INPUTS):
        lim = g[o + i]
        if u[i] > lim:
            u[i] = lim
        if u[i] < -lim:
            u[i] = -lim
        if g[o + 2 * N_INPUTS + i] > 0.5:
            rl = g[o + N_INPUTS + i]
            # the rate (its sines and cosines) only where its trig-free bound (-1: none) reaches the limit
            b = _motor_rate_bound(t, x, p, i)
            if b < 0.0 or b >= rl:
                r = _motor_rate(t, x, p, i)
                if r >= rl and u[i] > 0.0:
                    u[i] = 0.0
                if r <= -rl and u[i] < 0.0:
                    u[i] = 0.0
'''


class PyJit:
    """Stand-in for numba's ``njit`` when a kernel source runs as plain Python."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        """``njit(f)`` or ``njit(**options)(f)``: the function itself."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f


def motor_coordinates(model: Model | type[Model]) -> Mapping[str, str]:
    """The model's ``motor_coordinates`` (input name -> coordinate of its flywheel), or ``{}``.

    Raises
    ------
    ModelDefinitionError
        A declared coordinate that is not a coordinate state of the model (unknown, or a
        pseudo-velocity): its rate could not be found by name.
    """
    # the declared Motors component (by default the model's ``motor_coordinates``)
    coords: Mapping[str, str] = motors_of(model).flywheels
    for inp, c in coords.items():
        if c not in model.state_names or c in model.sigma_names:
            raise ModelDefinitionError(
                f"{getattr(model, '__name__', type(model).__name__)}.motor_coordinates[{inp!r}] = {c!r} is not a "
                "coordinate of the model; "
                f"name one of {', '.join(n for n in model.state_names if n not in model.sigma_names)}."
            )
    return coords


def limits_arrays(
    model: Model, torque: Any = None, flywheel_rate: Any = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-input torque limits, flywheel rate limits and flags from user values.

    Parameters
    ----------
    model : Model
    torque : float, sequence or mapping, optional
        One limit for every motor (N m), one per input, or ``{input name: limit}``.
    flywheel_rate : float or mapping, optional
        Top flywheel speed (rad/s) of every motor that declares a flywheel (the model's
        ``motor_coordinates``), or ``{input name: limit}``.

    Returns
    -------
    torque, rate, flag : ndarray, shape (m,)
        ``inf`` where unlimited; ``flag`` is 1 where a rate limit applies.

    Raises
    ------
    InvalidInputError
        An unknown input name, a non-positive limit, or a rate limit on a motor without a
        flywheel.
    """
    m = model.n_inputs
    names = tuple(model.input_names)
    for what, given in (("torque", torque), ("flywheel_rate", flywheel_rate)):
        if isinstance(given, Mapping) or isinstance(given, (list, tuple)):
            values = list(given.values() if isinstance(given, Mapping) else given)
        else:
            values = [] if given is None else np.ravel(np.asarray(given, dtype=object)).tolist()
        if any(isinstance(v, (bool, np.bool_, str)) for v in values):  # True is not a limit of 1
            raise InvalidInputError(f"{what} limit {given!r} is not a number; give limits in SI units (or none).")
    tl = np.full(m, np.inf)
    if torque is not None:
        if isinstance(torque, Mapping):
            for k, v in torque.items():
                if k not in names:
                    raise InvalidInputError(
                        f"torque limit for {k!r}: {model.name!r} has inputs {', '.join(names)}; name one of them."
                    )
                tl[names.index(k)] = float(v)
        elif np.ndim(torque) == 0:
            tl[:] = float(torque)
        else:
            arr = np.asarray(torque, dtype=float).ravel()
            if arr.shape != (m,):
                raise InvalidInputError(
                    f"torque limits have shape {arr.shape}; {model.name!r} needs one value or ({m},) for {names}."
                )
            tl[:] = arr
    if np.any(~(tl > 0)):
        raise InvalidInputError(f"torque limits {tl.tolist()} N m must be positive; give limits > 0 (or none).")
    coords = motor_coordinates(model)
    rl = np.full(m, np.inf)
    flag = np.zeros(m)
    if flywheel_rate is not None:
        if not coords:
            raise InvalidInputError(
                f"flywheel_rate limit given, but {model.name!r} declares no motor_coordinates (flywheels); "
                "leave the flywheel_rate limit out."
            )
        items = flywheel_rate.items() if isinstance(flywheel_rate, Mapping) else [(k, flywheel_rate) for k in coords]
        for k, v in items:
            if k not in coords:
                raise InvalidInputError(
                    f"flywheel_rate limit for {k!r}: the motors with flywheels of {model.name!r} are "
                    f"{', '.join(coords)}; name one of them."
                )
            val = float(v)
            if not val > 0:
                raise InvalidInputError(f"flywheel_rate limit {k} = {v} rad/s must be positive; give a top speed > 0.")
            rl[names.index(k)] = val
            flag[names.index(k)] = 1.0
    return tl, rl, flag


def motor_rates_source(model: Model) -> str:
    """Numba source of ``_motor_rate(t, x, p, k)``: motor ``k``'s flywheel rate (eq. 19), 0 without one."""
    return _as_function(_motor_rates_law(model), "_motor_rate", NO_RATES)


def motor_rate_bounds_source(model: Model) -> str:
    """Numba source of ``_motor_rate_bound(t, x, p, k)``: a bound of ``|_motor_rate(t, x, p, k)|``.

    The bound has no trigonometric function (:func:`rate_bound`), so a kernel can skip a
    rate's sines and cosines wherever the bound stays below the rate limit: the rate cannot
    reach the limit there, and the limit's test comes out as it would with the rate. A rate
    that has no such bound gets ``-1`` (a kernel evaluates the rate where the bound is not in
    ``[0, limit)``).
    """
    return _as_function(_motor_rates_law(model, bounds=True), "_motor_rate_bound", NO_BOUNDS)


def _as_function(src: str | None, name: str, empty: str) -> str:
    """A straight-line law's ``u[k] = ...`` lines as ``name(t, x, p, k)`` returning entry ``k``."""
    if src is None:
        return empty
    lines = []
    for line in src.splitlines():
        m = re.match(r"^    u\[(\d+)\] = (.*)$", line)
        if m:
            lines += [f"    if k == {m.group(1)}:", f"        return {m.group(2)}"]
        elif line.startswith("def control("):
            lines.append(f"def {name}(t, x, p, k):")
        else:
            lines.append(line)
    return "\n".join([*lines, "    return 0.0", ""])


#: Version of :func:`rate_bound`'s construction, part of the bounds' cache key (raise it when
#: the construction changes: a cached bound of the old one is then derived anew).
_BOUND_FORMAT = 2


def rate_bound(expr: Any) -> Any:
    """An upper bound of ``|expr|`` without sines and cosines, or ``None``.

    Every term of the expanded expression is ``c * (product of sines and cosines to positive
    integer powers) * rest``, and ``|term| <= |c * rest|`` (each sine and cosine is at most 1
    in magnitude); the bound is the sum of those, times ``1 + 1e-12``. The kernels evaluate the
    rate as written, so the bound is given only for a rate written as such a sum (no factors
    whose expansion could cancel: then the rate's rounding, at most a few ulps of the sum of
    its terms' magnitudes for up to 1,000 terms, stays below the margin). ``None`` where a
    term holds a sine or cosine otherwise (in a denominator, under a root), where ``rest``
    holds a symbol with a sign assumption (``Abs`` would use it, and a run may give such a
    parameter any value), or for a rate not written expanded.

    Parameters
    ----------
    expr : sympy.Expr
        The rate (for a flywheel of the unicycle ``sin(gamma) sigma3 - cos(gamma) sigma1 +
        sigma5``, eq. 19: the bound ``|sigma1| + |sigma3| + |sigma5|``).
    """
    import sympy as sm

    expr = sm.sympify(expr)
    terms = sm.Add.make_args(expr)
    if sm.expand(expr) != expr or len(terms) > 1000:
        return None
    total = sm.Integer(0)
    for term in terms:
        rest = []
        for factor in sm.Mul.make_args(term):
            base, power = factor.as_base_exp()
            if isinstance(base, (sm.sin, sm.cos)) and power.is_Integer and power > 0:
                continue
            if factor.has(sm.sin, sm.cos):
                return None
            rest.append(factor)
        kept = sm.Mul(*rest)
        if any(s.is_nonnegative is not None or s.is_nonpositive is not None for s in kept.free_symbols):
            return None
        total += sm.Abs(kept)
    return total * sm.Float(1.0 + 1e-12)


def _motor_rates_law(model: Model, *, bounds: bool = False) -> str | None:
    """The flywheel rates as a straight-line law ``control(t, x, p, g, u)``, or ``None``.

    It writes motor ``k``'s rate to ``u[k]`` (0 for a motor without a flywheel); ``None`` for
    a model without any. ``bounds``: their :func:`rate_bound` instead (``-1`` for a rate
    that has none: the kernels then always evaluate it).
    """
    coords = motor_coordinates(model)
    if not coords:
        return None
    from appell.control.symbolic import law_sources

    cls = type(model)

    def build() -> tuple[list[Any], list[Any], None]:
        import sympy as sm

        from appell.models.protocol import coordinate_rate

        # by the coordinate's name (eq. 19), never by an offset: a model may append states
        # after eq. 54's (the tyre unicycle's slip speeds)
        exprs = [coordinate_rate(cls, coords[inp]) if coords.get(inp) else sm.Integer(0) for inp in cls.input_names]
        if bounds:
            exprs = [b if (b := rate_bound(e)) is not None else sm.Integer(-1) for e in exprs]
        return exprs, [], None

    kind = f"motor_rate_bounds-{_BOUND_FORMAT}" if bounds else "motor_rates"
    return law_sources(cls, f"{kind}-by-name:{sorted(coords.items())!r}", build, linearized=not bounds)[0]


#: The lane form of :data:`_WRAPPER` after the inner law's and the rates' lane forms: the same
#: comparisons per lane, as selects that LLVM vectorizes.
_LANE_WRAPPER = '''
_SAT_O = N_GAINS - 1 - 3 * N_INPUTS  # where the limits start in g (the scalar kernel's g[-1])


@njit(**_JIT)
def control_lanes(t, S):
    """The inner law, then torque saturation and flywheel speed limits, per lane (as control)."""
    {rates}
    _inner_control_lanes(t, S)
    for i in range(N_INPUTS):
        for l in range(LANES):
            lim = S[O_G + (_SAT_O + i) * LANES + l]
            v = S[O_U + i * LANES + l]
            v = lim if v > lim else v
            v = -lim if v < -lim else v
            on = S[O_G + (_SAT_O + 2 * N_INPUTS + i) * LANES + l] > 0.5
            rl = S[O_G + (_SAT_O + N_INPUTS + i) * LANES + l]
            r = {rate}
            blocked = on & (((r >= rl) & (v > 0.0)) | ((r <= -rl) & (v < 0.0)))
            S[O_U + i * LANES + l] = 0.0 if blocked else v
'''


def _saturated_lanes(inner_source: str, rates_law: str | None, n_inputs: int) -> tuple[str, int]:
    """Lane form of a :class:`Saturated` kernel and its scratch rows (the rates after the inner law's)."""
    from appell.simulate.jit.lanes import control_lane_form, lane_function

    inner, n_inner = control_lane_form(inner_source, "_inner_control_lanes")
    if rates_law is None:
        return inner + _LANE_WRAPPER.format(rates="", rate="0.0"), n_inner
    rows = {"x": "O_XS", "p": "O_P", "g": "O_G", "u": "O_SAT_R"}
    rates, n_rates = lane_function(rates_law, "_motor_rates_lanes", rows)
    base = max(n_inner, n_rates)  # the rates' rows follow every workspace row either function uses
    head = f"O_SAT_R = O_W + {base} * LANES\n\n"
    body = _LANE_WRAPPER.format(rates="_motor_rates_lanes(t, S)", rate="S[O_SAT_R + i * LANES + l]")
    return head + rates + "\n\n" + inner + body, base + n_inputs


class Saturated(Controller):
    """A compiled controller with torque saturation and flywheel speed limits.

    Parameters
    ----------
    inner : Controller
        Any controller with a compiled kernel (e.g. ``PD()``).
    torque_limit, flywheel_rate_limit : optional
        See :func:`limits_arrays`.
    """

    name = "Saturated"

    def __init__(self, inner: Controller, torque_limit: Any = None, flywheel_rate_limit: Any = None) -> None:
        if isinstance(inner, Saturated):  # its kernel would define the same names twice
            raise InvalidInputError(
                "Saturated(Saturated(...)): give the torque and flywheel limits to one Saturated around the law."
            )
        self.inner = inner
        self.torque_limit = torque_limit
        self.flywheel_rate_limit = flywheel_rate_limit
        self.model: Model | None = None
        self.torque_limits = np.zeros(0)
        self.rate_limits = np.zeros(0)
        self.rate_flags = np.zeros(0)

    def bind(self, model: Model) -> Saturated:
        """Bind the inner law to ``model`` and check the limits against its inputs."""
        out = Saturated(self.inner.bind(model), self.torque_limit, self.flywheel_rate_limit)
        out.torque_limits, out.rate_limits, out.rate_flags = limits_arrays(
            model, self.torque_limit, self.flywheel_rate_limit
        )
        out.model = model
        out.gain_names = tuple(out.inner.gain_names)
        return out

    def _tail(self) -> np.ndarray:
        big = 1e300
        return np.concatenate(
            [
                np.where(np.isfinite(self.torque_limits), self.torque_limits, big),
                np.where(np.isfinite(self.rate_limits), self.rate_limits, big),
                self.rate_flags,
            ]
        )

    def gain_rows(self, values: Any) -> np.ndarray:
        """The inner law's gain rows with the limits appended (a batch varies the inner gains)."""
        rows = self.inner.gain_rows(values)
        tail = np.concatenate([self._tail(), [float(rows.shape[1])]])
        return np.ascontiguousarray(np.hstack([rows, np.broadcast_to(tail, (rows.shape[0], len(tail)))]))

    def _rates(self, x: np.ndarray) -> np.ndarray:
        assert self.model is not None
        names = tuple(self.model.state_names)
        coords = motor_coordinates(self.model)
        X = np.asarray(x, dtype=float)
        f = self.model.rhs(X, np.zeros(X.shape[:-1] + (self.model.n_inputs,)))
        r = np.zeros(X.shape[:-1] + (self.model.n_inputs,))
        for i, inp in enumerate(self.model.input_names):
            if inp in coords:
                r[..., i] = f[..., names.index(coords[inp])]
        return r

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The inner law's inputs at ``(t, x)``, limited.

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units (m, rad, m/s, rad/s).
        """
        if self.model is None:
            raise InvalidInputError("this Saturated controller is not bound: use Saturated(...).bind(model).")
        u = np.clip(np.asarray(self.inner.law(t, x), dtype=float), -self.torque_limits, self.torque_limits)
        r = self._rates(x)
        on = self.rate_flags > 0.5
        block = on & (((r >= self.rate_limits) & (u > 0)) | ((r <= -self.rate_limits) & (u < 0)))
        return np.where(block, 0.0, u)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs at ``t = 0`` for the state(s) ``x``."""
        return self.law(0.0, x)

    def kernel(self) -> ControllerKernel | None:
        """The inner kernel renamed, the limits appended to its ``g`` (offset in the last entry)."""
        inner = self.inner.kernel()
        if inner is None or self.model is None:
            return None
        src = inner.source.replace("def control(", "def _inner_control(", 1)
        g = np.concatenate([inner.gains, self._tail(), [float(len(inner.gains))]])
        wrapper = without_counting(
            motor_rates_source(self.model) + motor_rate_bounds_source(self.model) + "\n" + _WRAPPER,
            inner.allocation_free,
            inner.calls_rhs,
        )
        source = src + "\n" + wrapper
        from appell.simulate.jit.lanes import register_lane_control

        inner_source, rates_law, m = inner.source, _motor_rates_law(self.model), self.model.n_inputs
        register_lane_control(source, lambda: _saturated_lanes(inner_source, rates_law, m))
        return ControllerKernel(
            source, np.ascontiguousarray(g), f"sat-{inner.tag}", inner.allocation_free, inner.calls_rhs
        )

    def describe(self) -> str:
        """One-line description."""
        limits = f"torque={self.torque_limit}, flywheel_rate={self.flywheel_rate_limit}"
        return f"Saturated({self.inner.describe()}, {limits})"
