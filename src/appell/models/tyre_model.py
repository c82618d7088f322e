"""The public face of a model whose contact is a tyre (:class:`~appell.models.components.TyreContact`).

A tyre-contact model is a no-slip model with a :class:`~appell.models.components.TyreContact`
declared in its :attr:`~appell.models.base.Model.components`: the component supplies the
slip speeds, the loads, the lag states, the closing step of the derivation and the generated
contact forces (:mod:`appell.models.parts.contact`). :class:`TyreContactModel`, listed before
the no-slip model among the bases, adds what a user asks such a model — the law it was made
with (``model.tyre``), the contact forces and friction use, the friction report, and the way
back to the no-slip model — written once from the component and the state names::

    class TyreUnicycle(TyreContactModel, Unicycle):
        components = (TyreContact(LinearTyre, lagged=False, tyre_models=...),)
        parameters = Unicycle.parameters + LinearTyre.default_parameters()
        state_names = (*Unicycle.state_names, "v_sx", "v_sy")
        sigma_names = (*Unicycle.sigma_names, "v_sx", "v_sy")

It overrides no private method of :class:`~appell.models.base.Model`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from appell._validate import values_checked
from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.base import Model
from appell.models.components import NoSlip, TyreContact, contact_of
from appell.models.parts.contact import CONTACT_OUTPUTS

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.tyre import TyreLaw

__all__ = ["SLIP_THRESHOLD", "TyreContactModel"]

#: Friction use ``sqrt(F_x^2 + F_y^2) / (mu N)`` from which the contact counts as sliding.
SLIP_THRESHOLD = 0.99


class TyreContactModel(Model):
    """A model whose contact is a :class:`~appell.models.components.TyreContact` (a mixin base).

    Parameters
    ----------
    tyre : TyreLaw, optional
        A law of the component's family (its ``law_class``); another family, or a law with
        (without) relaxation length on a model derived without (with) lag states, makes the
        variant derived for it (:attr:`TyreContact.tyre_models`). Default: the family's
        default law (with the declared relaxation length on a lagged model).
    **params : float
        The model's parameters, and fields of the law (these override those of ``tyre``).
    """

    #: the law family and lag of the declared contact (set from the component)
    tyre_class: ClassVar[type[TyreLaw]]
    lagged: ClassVar[bool] = False
    tyre: TyreLaw
    #: the generic linear-sweep columns: those analysis computes for the no-slip model (the
    #: unicycle's pitch and tilt, :data:`appell.analysis.metrics.MODEL_LINEAR_METRICS`) read
    #: its own state layout
    linear_metrics = Model.linear_metrics

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """The family and lag a subclass is derived for, read from its declared contact."""
        super().__init_subclass__(**kwargs)
        contact = contact_of(cls)
        if isinstance(contact, TyreContact):
            cls.tyre_class = contact.law_class
            cls.lagged = contact.lagged

    def __new__(cls, tyre: TyreLaw | None = None, **params: float) -> TyreContactModel:
        """Pick the variant derived for ``type(tyre)`` (one derivation per law family and lag)."""
        if tyre is None or (type(tyre) is cls.tyre_class and (tyre.relaxation_length > 0) == cls.lagged):
            return super().__new__(cls)
        contact = contact_of(cls)
        if not isinstance(contact, TyreContact) or contact.tyre_models is None:  # pragma: no cover
            raise InvalidParameterError(f"{cls.__name__} declares no tyre-law variants; give no tyre=.")
        variant = contact.tyre_models(tyre)  # refuses an unsupported law
        if not issubclass(variant, cls):
            raise InvalidParameterError(
                f"{cls.__name__} is derived for {cls.tyre_class.__name__}, not "
                f"{type(tyre).__name__}; use {_family_root(cls).__name__}(tyre=...)."
            )
        return super().__new__(variant)

    def __init__(self, tyre: TyreLaw | None = None, **params: float) -> None:
        law = self.tyre_class() if tyre is None else tyre
        if tyre is None and self.lagged:
            # the relaxation length the lagged model declares (a default law has none)
            law = dataclasses.replace(law, relaxation_length=self._default("relaxation_length"))
        tyre_fields = set(law.field_names())
        overrides = {k: v for k, v in params.items() if k in tyre_fields}
        if overrides:
            law = dataclasses.replace(law, **overrides)
        if (law.relaxation_length > 0) != self.lagged:
            raise InvalidParameterError(
                f"relaxation_length={law.relaxation_length} m does not fit {type(self).__name__}, "
                f"which is derived {'with' if self.lagged else 'without'} lag states; create the model "
                f"as {_family_root(type(self)).__name__}(tyre=...), which picks the variant."
            )
        rest = {k: v for k, v in params.items() if k not in tyre_fields}
        own = law.values(self.lagged)
        with values_checked(**own):  # the law checked its fields when it was made: the model trusts them
            super().__init__(**{**own, **rest})
        self.tyre = law

    def __reduce__(self) -> Any:
        own = {p.name: self.params[p.name] for p in self.no_slip_class().parameters}
        return (_rebuild, (type(self), self.tyre, own))

    # ----------------------------------------------------------- the contact
    def contact(self, x: Any, u: Any = None) -> dict[str, np.ndarray]:
        """Contact quantities at states ``x`` (n,) or (N, n) and inputs ``u``.

        Parameters
        ----------
        x : array_like, shape (n,) or (N, n)
            State(s) in :attr:`state_names` order.
        u : array_like, shape (m,) or (N, m), optional
            Inputs (N m); zero when omitted.

        Returns
        -------
        dict
            ``N`` (normal force, N), ``F_x``, ``F_y`` (tyre force along x1, y1, N),
            ``kappa``, ``s_y`` (slip ratio and tan of the slip angle), ``V_cx`` (forward
            speed of the contact centre), ``M_roll`` (rolling-resistance moment, N m),
            ``P_slip`` and ``P_roll`` (power of the tyre force on the sliding contact point
            and of the rolling resistance, W; both <= 0).
        """
        xs = self._check_state(x)
        us = self._check_input(u, xs)
        x2 = np.atleast_2d(xs)
        u2 = np.broadcast_to(us, x2.shape[:-1] + (self.n_inputs,)) if us.ndim == 1 else us
        f = self._functions()
        with np.errstate(all="ignore"):
            M, F, _ = f["core"](x2, u2, self.p)
            s = np.linalg.solve(M, F[..., None])[..., 0]
            out = f["contact"](x2, u2, s, self.p)
        res = {k: np.asarray(v)[..., 0] for k, v in zip(CONTACT_OUTPUTS, out)}
        if xs.ndim == 1:
            res = {k: v[0] for k, v in res.items()}
        return res

    def power_balance(self, x: Any, u: Any = None) -> dict[str, np.ndarray]:
        """Terms of ``dE/dt = P_motor + P_slip + P_roll`` (W) at states ``x``.

        Parameters
        ----------
        x : array_like, shape (n,) or (N, n)
            State(s) in :attr:`state_names` order.
        u : array_like, shape (m,) or (N, m), optional
            Inputs (N m); zero when omitted.
        """
        c = self.contact(x, u)
        return {"P_motor": np.asarray(self.input_power(x, u)), "P_slip": c["P_slip"], "P_roll": c["P_roll"]}

    def derived_columns(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """The no-slip model's columns, then slips, contact forces and friction use.

        ``friction_use = sqrt(F_x^2 + F_y^2) / (mu N)`` (1: the tyre is at its friction limit).

        Parameters
        ----------
        x : ndarray, shape (N, n)
            Saved states.
        u : ndarray, shape (N, m)
            Their inputs (N m).
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        out = super().derived_columns(x, u)
        if not len(x):
            # in the order of the declared units (the columns' documentation)
            out.update({k: np.zeros(0) for k in self.derived_units if k not in out})
            return out
        with np.errstate(all="ignore"):
            c = self.contact(x, u)
        out["V_cx"] = c["V_cx"]
        out["slip_velocity_x"] = x[:, self.state_index("v_sx")]
        out["slip_velocity_y"] = x[:, self.state_index("v_sy")]
        out["slip_ratio"] = c["kappa"]
        out["slip_angle"] = np.arctan(c["s_y"])
        for k in ("F_x", "F_y", "N", "M_roll", "P_slip", "P_roll"):
            out[k] = c[k]
        with np.errstate(all="ignore"):
            out["friction_use"] = np.hypot(c["F_x"], c["F_y"]) / (self.params["mu"] * c["N"])
        return out

    def friction_report(self, t: Any, x: Any, u: Any, threshold: float = SLIP_THRESHOLD) -> dict[str, float]:
        """Friction use along a run: its peak, the slip onset, the time spent sliding, the largest slips.

        Parameters
        ----------
        t : array_like, shape (K,)
            Saved times (s).
        x, u : array_like, shapes (K, n), (K, 3)
            States and inputs of the run (e.g. ``solution.x``, ``solution.u``).
        threshold : float
            Friction use ``sqrt(F_x^2 + F_y^2) / (mu N)`` taken as the onset of sliding.

        Returns
        -------
        dict
            ``max_friction_use``, ``slip_onset_time`` (s; NaN when never reached),
            ``slip_fraction`` (share of the run's duration with friction use at or above
            ``threshold``, each sample weighted by its time step), ``max_abs_slip_ratio``,
            ``max_abs_slip_angle`` (rad), ``min_normal_force`` (N) and ``threshold``.
        """
        threshold = _check_threshold(threshold)
        t = np.asarray(t, dtype=float)
        d = self.derived_columns(np.asarray(x, dtype=float), np.asarray(u, dtype=float))
        if len(t) != len(d["friction_use"]):
            raise InvalidInputError(
                f"t has {len(t)} samples but x has {len(d['friction_use'])}; give one time per state."
            )
        if not len(t):
            raise InvalidInputError("the run has no samples; a friction report needs at least one state.")
        use = d["friction_use"]
        sliding = use >= threshold
        hit = np.nonzero(sliding)[0]
        return {
            "max_friction_use": float(np.max(use)),
            "slip_onset_time": float(t[hit[0]]) if len(hit) else math.nan,
            "slip_fraction": _time_fraction(t, sliding),
            "max_abs_slip_ratio": float(np.max(np.abs(d["slip_ratio"]))),
            "max_abs_slip_angle": float(np.max(np.abs(d["slip_angle"]))),
            "min_normal_force": float(np.min(d["N"])),
            "threshold": threshold,
        }

    def friction_use(self, x: Any, u: Any) -> np.ndarray:
        """``sqrt(F_x^2 + F_y^2) / (mu N)`` at states ``x`` (K, n) and inputs ``u`` (K, m).

        Parameters
        ----------
        x : array_like, shape (K, n)
            States.
        u : array_like, shape (K, m)
            Inputs (N m).
        """
        x2 = np.atleast_2d(np.asarray(x, dtype=float))
        u2 = np.atleast_2d(np.asarray(u, dtype=float))
        if not len(x2):
            return np.zeros(0)
        c = self.contact(x2, u2)
        with np.errstate(all="ignore"):
            return np.asarray(np.hypot(c["F_x"], c["F_y"]) / (self.params["mu"] * c["N"]), dtype=float)

    def slip_flags(self, x: Any, u: Any, threshold: float = SLIP_THRESHOLD) -> np.ndarray:
        """Whether the contact slides (friction use at or above ``threshold``) at each state.

        The viewer (:func:`appell.viz.animation.write_html`) colours the contact trace with
        these flags.

        Parameters
        ----------
        x : array_like, shape (K, n)
            States.
        u : array_like, shape (K, m)
            Inputs (N m).
        threshold : float
            Friction use taken as sliding, in (0, 1].
        """
        threshold = _check_threshold(threshold)
        return np.asarray(self.friction_use(x, u) >= threshold, dtype=bool)

    # ----------------------------------------------------------- the no-slip model
    @classmethod
    def no_slip_class(cls) -> type[Model]:
        """The no-slip model this one extends (the first base whose contact is :class:`NoSlip`)."""
        for klass in cls.__mro__:
            if issubclass(klass, Model) and not issubclass(klass, TyreContactModel) and klass is not Model:
                if isinstance(contact_of(klass), NoSlip):
                    return klass
        raise TypeError(f"{cls.__name__} extends no no-slip model")  # pragma: no cover - a declaration error

    def no_slip_model(self) -> Any:
        """The no-slip model (e.g. :class:`~appell.models.unicycle.Unicycle`) with this model's parameters.

        Controllers designed on it (the PD law (72), the path follower) act on its states,
        which are this model's first ones (:meth:`to_no_slip`).
        """
        base = self.no_slip_class()
        return base(**{p.name: self.params[p.name] for p in base.parameters})

    @classmethod
    def from_no_slip(cls, x: Any) -> np.ndarray:
        """A state of the no-slip model with zero slip (and lags)."""
        x = np.asarray(x, dtype=float)
        extra = len(cls.state_names) - len(cls.no_slip_class().state_names)
        return np.concatenate([x, np.zeros(x.shape[:-1] + (extra,))], axis=-1)

    @classmethod
    def to_no_slip(cls, x: Any) -> np.ndarray:
        """The states shared with the no-slip model (its state order)."""
        return np.asarray(x, dtype=float)[..., : len(cls.no_slip_class().state_names)]


def _family_root(cls: type[TyreContactModel]) -> type[TyreContactModel]:
    """The most general variant in ``cls``'s family (the class to ask for any law)."""
    root = cls
    for klass in cls.__mro__:
        if isinstance(klass, type) and issubclass(klass, TyreContactModel) and klass is not TyreContactModel:
            root = klass
    return root


def _rebuild(cls: type[TyreContactModel], tyre: TyreLaw, params: dict[str, float]) -> TyreContactModel:
    return cls(tyre=tyre, **params)


def _check_threshold(threshold: Any) -> float:
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not 0 < threshold <= 1:
        raise InvalidInputError(f"threshold={threshold!r} must be a number in (0, 1]; {SLIP_THRESHOLD} marks sliding.")
    return float(threshold)


def _time_fraction(t: np.ndarray, flags: np.ndarray) -> float:
    """Share of ``[t_0, t_end]`` during which ``flags`` hold (sample k stands for ``[t_k, t_k+1)``)."""
    if len(t) < 2 or t[-1] <= t[0]:
        return float(np.mean(flags)) if len(flags) else 0.0
    dt = np.diff(t)
    return float(np.sum(dt * flags[:-1]) / (t[-1] - t[0]))
