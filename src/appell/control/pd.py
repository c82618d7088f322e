"""The PD law of eq. 67 for any model that declares its PD channels.

A model lists its channels in :attr:`~appell.models.base.Model.pd_channels`, each
``(suffix, input, angle)``: the input is driven by the angle and its rate,
``input = p_<suffix> angle + d_<suffix> angle'`` (eq. 67), with the rate from the model's
own kinematic equations ``q' = W(q) sigma`` (eq. 19). For the unicycle (pitch by the wheel
motor, tilt by the balancing flywheel, yaw by the steering flywheel) the rates of eq. 19
turn eq. 67 into eq. 68 — derived, not written by hand. The law is emitted as a
:class:`~appell.control.symbolic.SymbolicController` would be: a numba kernel with the
gains as run-time arguments and a NumPy reference with the exact Jacobian.

>>> from appell.models.unicycle import Unicycle
>>> Unicycle.pd_channels
(('w', 'M_w', 'gamma'), ('b', 'M_b', 'theta'), ('s', 'M_s', 'psi'))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._validate import CheckedValues
from appell.control.base import Controller, ControllerKernel, check_gain
from appell.control.symbolic import CompiledLaw, law_sources
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["PD", "pd_factory"]


def _gain_names(channels: Sequence[tuple[str, str, str]]) -> tuple[str, ...]:
    return tuple(f"{kind}_{c[0]}" for c in channels for kind in ("p", "d"))


class PD(Controller):
    """The PD law of eq. 67 on the model's PD channels (eq. 68 for the unicycle).

    Parameters
    ----------
    *gains : float
        Gains in the model's channel order ``(p_<c1>, d_<c1>, p_<c2>, d_<c2>, ...)``; for the
        unicycle ``(p_w, d_w, p_b, d_b, p_s, d_s)`` (N m/rad and N m s/rad).
    model : Model, optional
        Bind now (``simulate`` binds the controller it is given anyway).
    **named : float
        Gains by name, e.g. ``PD(p_w=12.0)``; gains not given take the model's
        :attr:`~appell.models.base.Model.pd_default_gains` (the unicycle's are the paper's
        (72) = (15, 15, 30, 15, 15, 15)).

    Examples
    --------
    >>> from appell.models.unicycle import Unicycle
    >>> PD().bind(Unicycle()).gains
    (15.0, 15.0, 30.0, 15.0, 15.0, 15.0)
    """

    name = "PD"

    def __init__(self, *gains: float, model: Model | None = None, **named: float) -> None:
        positional = tuple(check_gain(f"#{i + 1}", g) for i, g in enumerate(gains))
        for key in named:
            if not (key.startswith(("p_", "d_")) and len(key) > 2):
                raise InvalidInputError(f"PD gain {key!r} is not of the form p_<channel> or d_<channel>.")
        self._setup(positional, {k: check_gain(k, v) for k, v in named.items()}, model)

    @classmethod
    def _from_checked(
        cls, positional: tuple[float, ...], named: dict[str, float] | None = None, model: Model | None = None
    ) -> PD:
        """The law of gains already checked (by a scenario file, or by the law they come from)."""
        law = cls.__new__(cls)
        law._setup(tuple(float(g) for g in positional), dict(named or {}), model)
        return law

    def _setup(self, positional: tuple[float, ...], named: dict[str, float], model: Model | None) -> None:
        self._positional = positional
        self._named = named
        self.model = model
        self._bound: CompiledLaw | None = None
        self._values: tuple[float, ...] | None = None
        self._last_bound: PD | None = None  # bind() of the same model object again returns it
        self.gain_names = ()
        if model is not None:
            self._bind_here(model)

    # ------------------------------------------------------------------ binding
    def _bind_here(self, model: Model) -> None:
        cls = type(model)
        channels = tuple(cls.pd_channels)
        if not channels:
            raise InvalidInputError(
                f"{cls.__name__} declares no PD channels (Model.pd_channels); use StateFeedback, "
                "SymbolicController or CompiledFunction for it."
            )
        names = _gain_names(channels)
        values = resolve_gains(cls.__name__, names, tuple(cls.pd_default_gains), self._positional, self._named)
        sources = law_sources(cls, f"pd:{channels!r}", lambda: _pd_expressions(cls, channels))
        self.model = model
        self.gain_names = names
        self._values = values
        self._bound = CompiledLaw(model, sources, np.array(values), names, "pd", False, "")

    def bind(self, model: Model) -> PD:
        """This PD law for ``model``: gains checked against its channels, defaults filled in."""
        if self.model is model and self._bound is not None:
            return self
        last = self._last_bound
        if last is not None and last.model is model:  # a law reads the model's parameters at each call
            return last
        # its gains were checked when this law was made
        bound = self._last_bound = PD._from_checked(self._positional, self._named, model)
        return bound

    def _law(self) -> CompiledLaw:
        if self._bound is None:
            raise InvalidInputError(
                "this PD law is not bound to a model: use PD(...).bind(model) (simulate and "
                "closed_loop_matrix bind it for you)."
            )
        return self._bound

    # ------------------------------------------------------------------ the law
    @property
    def gains(self) -> tuple[float, ...]:
        """The gains in channel order (for the unicycle ``(p_w, d_w, p_b, d_b, p_s, d_s)``)."""
        if self._values is not None:
            return self._values
        if self._positional and not self._named:
            return self._positional
        raise InvalidInputError("PD() takes missing gains from its model: use PD(...).bind(model).gains.")

    def __getattr__(self, name: str) -> float:
        if name.startswith(("p_", "d_")):
            values = self.__dict__.get("_values")
            names = self.__dict__.get("gain_names", ())
            if values is not None and name in names:
                return values[names.index(name)]
            named = self.__dict__.get("_named", {})
            if name in named:
                return named[name]
        raise AttributeError(name)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs of eq. 67 for the state(s) ``x`` (``(n,)`` or ``(N, n)``)."""
        return self._law()(x)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Exact ``du/dx`` (m x n) of eq. 67 at one state."""
        return self._law().jacobian(x)

    def kernel(self) -> ControllerKernel:
        """The compiled form of the law, which the solvers inline (:class:`ControllerKernel`)."""
        return self._law().kernel()

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PD):
            return NotImplemented
        try:
            return self.gains == other.gains
        except InvalidInputError:
            return (self._positional, self._named) == (other._positional, other._named)

    def __hash__(self) -> int:
        return hash((self._positional, tuple(sorted(self._named.items()))))

    def describe(self) -> str:
        """One-line description of the law and its gains."""
        if self._values is not None:
            inner = ", ".join(f"{n}={v:g}" for n, v in zip(self.gain_names, self._values))
        else:
            inner = ", ".join([f"{v:g}" for v in self._positional] + [f"{k}={v:g}" for k, v in self._named.items()])
        return f"PD({inner})"

    def __repr__(self) -> str:
        return self.describe()


def pd_factory(model: Model | None, gains: tuple[float, ...] | None) -> PD:
    """The PD law as a registered controller (``"pd"`` of :data:`appell.registry.CONTROLLERS`).

    Parameters
    ----------
    model : Model or None
        The model it is for (bound when it is simulated, so unused here).
    gains : tuple of float or None
        The gains in the model's channel order; ``None``: the model's
        :attr:`~appell.models.base.Model.pd_default_gains`, filled in when the law is bound.

    Returns
    -------
    PD
        A new, unbound law.
    """
    if gains is None:
        return PD()
    if isinstance(gains, CheckedValues):  # checked where they entered (a scenario's [controller] gains)
        return PD._from_checked(tuple(gains))
    return PD(*gains)


def resolve_gains(
    owner: str,
    names: tuple[str, ...],
    defaults: tuple[float, ...],
    positional: tuple[float, ...],
    named: dict[str, float],
) -> tuple[float, ...]:
    """The full gain tuple from positional and named gains and the model's defaults."""
    if len(positional) > len(names):
        raise InvalidInputError(f"PD got {len(positional)} gains; {owner} has {len(names)} ({', '.join(names)}).")
    unknown = [k for k in named if k not in names]
    if unknown:
        raise InvalidInputError(f"unknown PD gain {unknown[0]!r} for {owner}; its gains are {', '.join(names)}.")
    twice = [k for k in named if names.index(k) < len(positional)]
    if twice:
        raise InvalidInputError(f"PD gain {twice[0]!r} is given both by position and by name.")
    values: list[float] = []
    for i, n in enumerate(names):
        if i < len(positional):
            values.append(positional[i])
        elif n in named:
            values.append(named[n])
        elif len(defaults) == len(names):
            values.append(float(defaults[i]))
        else:
            raise InvalidInputError(f"PD gain {n!r} is missing and {owner} declares no default PD gains.")
    return tuple(values)


def _pd_expressions(cls: type[Model], channels: tuple[tuple[str, str, str], ...]) -> tuple[list[Any], list[Any], None]:
    """Eq. 67 in the model's symbols, with the rates from its kinematics (eq. 19)."""
    import sympy as sm

    from appell.models.protocol import coordinate_rate

    sym = cls.symbolic()
    names = [s.name for s in sym.state]
    inputs = list(cls.input_names)
    exprs: list[Any] = [sm.Integer(0)] * len(inputs)
    gains = []
    for suffix, inp, angle in channels:
        if inp not in inputs or angle not in names:
            raise InvalidInputError(
                f"PD channel {(suffix, inp, angle)!r} of {cls.__name__} names an unknown input or state."
            )
        coordinates = [q.name for q in sym.q]
        if angle not in coordinates:
            raise InvalidInputError(f"PD channel angle {angle!r} of {cls.__name__} is not a coordinate.")
        p, d = sm.Symbol(f"_gain_p_{suffix}"), sm.Symbol(f"_gain_d_{suffix}")
        gains += [p, d]
        rate = coordinate_rate(cls, angle)  # by name (eq. 19), as every layer finds a coordinate's rate
        exprs[inputs.index(inp)] = exprs[inputs.index(inp)] + p * sym.symbol(angle) + d * rate
    return exprs, gains, None
