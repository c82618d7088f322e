"""The autonomous unicycle on a slipping tyre contact (issue #14).

Same bodies, frames and loads as :class:`appell.models.unicycle.Unicycle` (seed paper,
sections 2–3), derived with the same :class:`~appell.mechanics.AppellMethod`, but the two
no-slip constraints (eqs. 10–11) are dropped: the longitudinal and lateral velocities of
the wheel's material contact point P along ``x1`` and ``y1``,

    v_sx = v_P . x1,      v_sy = v_P . y1,

become pseudo-velocities (eq. 17 gets two rows), so the state has 16 entries

    (sigma1..sigma6, theta, gamma, psi, x_G, y_G, phi, alpha, beta, v_sx, v_sy)

(the paper's eq. 54 with the slip velocities appended, so that index-based laws such as
the PD law of eq. 68 keep working). The contact force ``F_x x1 + F_y y1`` at P and the
rolling-resistance moment about ``y1`` on the wheel are applied loads from a tyre law
(:mod:`appell.models.tyre`).

Normal force
------------
The vertical constraint ``z_G = R cos(theta)`` (eq. 13) is kept, so the normal force N is a
constraint force that does no virtual work. It is reconstructed from the vertical momentum
balance of the whole system,

    N = (m_w + m + m_b + m_s) g + sum_i m_i a_i . z0,

which is linear in sigma' (``N = n0(x) + n(x) . sigma'``). All tyre laws give forces
proportional to N (``F = N f(slip)``), so the pseudo-forces are ``Pi = Pi0 + N pi(x)`` and the
Appell equations (eq. 51) with the normal force eliminated in closed form are

    (M - pi n^T) sigma' = F0 + pi n0,

a linear system of the same size, solved per step by the generic numeric layer. The
``mass_matrix`` of this model is that (non-symmetric) matrix.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import numpy as np

from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.base import Model
from appell.models.components import TyreContact
from appell.models.parts.contact import CONTACT_OUTPUTS, LAG_STATE_NAMES
from appell.models.tyre import LinearTyre, MagicFormulaTyre, TyreLaw
from appell.models.unicycle import _PARAMETERS, STATE_NAMES, Unicycle

__all__ = [
    "SLIP_THRESHOLD",
    "TYRE_STATE_NAMES",
    "LaggedMagicFormulaTyreUnicycle",
    "LaggedTyreUnicycle",
    "MagicFormulaTyreUnicycle",
    "TyreUnicycle",
    "tyre_model_class",
]

#: Friction use ``sqrt(F_x^2 + F_y^2) / (mu N)`` from which the contact counts as sliding.
SLIP_THRESHOLD = 0.99

#: State order: eq. 54, then the slip velocities of the contact point.
TYRE_STATE_NAMES = (*STATE_NAMES, "v_sx", "v_sy")
_SIGMA_NAMES = (*TYRE_STATE_NAMES[:6], "v_sx", "v_sy")


def _tyre_models(tyre: TyreLaw) -> type[Model]:
    """The variant derived for the law ``tyre`` (:func:`tyre_model_class`, defined below)."""
    return tyre_model_class(tyre)


class TyreUnicycle(Unicycle):
    """The unicycle with a slipping tyre contact (16 states), linear tyre law by default.

    Parameters
    ----------
    tyre : TyreLaw, optional
        :class:`~appell.models.tyre.LinearTyre` (default) or
        :class:`~appell.models.tyre.MagicFormulaTyre`; its fields become run-time
        parameters of the generated code (a new law value needs no re-derivation).
    **params : float
        Any of the unicycle's parameters (Table 2) or of the tyre law's fields (these
        override the values of ``tyre``).

    Examples
    --------
    >>> from appell.models.tyre import LinearTyre
    >>> model = TyreUnicycle(tyre=LinearTyre(mu=0.8))
    >>> model.rhs(model.operating_point(speed=5.0), [0.0, 0.0, 0.0]).shape
    (16,)
    """

    # the unicycle's bodies, motors, PD law and fall condition (inherited), with a tyre contact:
    # its slip speeds, loads, lag states and generated contact forces come from the component
    name = "tyre_unicycle"
    tyre_class: ClassVar[type[TyreLaw]] = LinearTyre
    #: whether the slips reach the force law through relaxation-length lags (2 more states)
    lagged: ClassVar[bool] = False
    #: the tyre contact: the law family (and lag) this class is derived for, and the family's variants
    components: ClassVar[tuple[Any, ...]] = (TyreContact(LinearTyre, lagged=False, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + LinearTyre.default_parameters()
    state_names: ClassVar[tuple[str, ...]] = TYRE_STATE_NAMES
    sigma_names = _SIGMA_NAMES
    state_units: ClassVar[tuple[str, ...]] = ("rad/s",) * 6 + (
        "rad",
        "rad",
        "rad",
        "m",
        "m",
        "rad",
        "rad",
        "rad",
        "m/s",
        "m/s",
    )
    derived_units: ClassVar[dict[str, str]] = {
        "speed": "m/s",
        "V_cx": "m/s",
        "slip_velocity_x": "m/s",
        "slip_velocity_y": "m/s",
        "slip_ratio": "",
        "slip_angle": "rad",
        "F_x": "N",
        "F_y": "N",
        "N": "N",
        "friction_use": "",
        "M_roll": "N m",
        "P_slip": "W",
        "P_roll": "W",
    }
    final_outputs: ClassVar[dict[str, str]] = {"final_speed": "speed"}
    # the unicycle's linear mode columns and flywheel-rate group are not reported for a tyre
    mode_metric_names = ()
    metric_groups: ClassVar[dict[str, tuple[str, ...]]] = {}
    citation = (
        "X. Cao, D. C. Bui, D. Takács, G. Orosz, Autonomous Unicycle (Appellian approach), with the "
        "tyre contact of H. B. Pacejka, Tire and Vehicle Dynamics, 3rd ed., 2012."
    )

    def __new__(cls, tyre: TyreLaw | None = None, **params: float) -> TyreUnicycle:
        """Pick the variant derived for ``type(tyre)`` (one derivation per law family)."""
        if tyre is None or (type(tyre) is cls.tyre_class and (tyre.relaxation_length > 0) == cls.lagged):
            return super().__new__(cls)
        for variant in _VARIANTS:
            if type(tyre) is variant.tyre_class and (tyre.relaxation_length > 0) == variant.lagged:
                if not issubclass(variant, cls):
                    raise InvalidParameterError(
                        f"{cls.__name__} is derived for {cls.tyre_class.__name__}, not "
                        f"{type(tyre).__name__}; use TyreUnicycle(tyre=...)."
                    )
                return super().__new__(variant)
        raise InvalidParameterError(
            f"tyre={tyre!r} is not a supported tyre law; give a LinearTyre or a MagicFormulaTyre (appell.models.tyre)."
        )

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
                "as TyreUnicycle(tyre=...), which picks the variant."
            )
        rest = {k: v for k, v in params.items() if k not in tyre_fields}
        super().__init__(**{**law.values(self.lagged), **rest})
        self.tyre = law

    def __reduce__(self) -> Any:
        return (_rebuild, (type(self), self.tyre, {p.name: self.params[p.name] for p in _PARAMETERS}))

    def contact(self, x: Any, u: Any = None) -> dict[str, np.ndarray]:
        """Contact quantities at states ``x`` (n,) or (N, n) and inputs ``u``.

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
        """Terms of ``dE/dt = P_motor + P_slip + P_roll`` (W) at states ``x``."""
        c = self.contact(x, u)
        return {"P_motor": np.asarray(self.input_power(x, u)), "P_slip": c["P_slip"], "P_roll": c["P_roll"]}

    @classmethod
    def from_no_slip(cls, x: Any) -> np.ndarray:
        """A state of :class:`~appell.models.unicycle.Unicycle` (14) with zero slip (and lags)."""
        x = np.asarray(x, dtype=float)
        return np.concatenate([x, np.zeros(x.shape[:-1] + (len(cls.state_names) - 14,))], axis=-1)

    @staticmethod
    def to_no_slip(x: Any) -> np.ndarray:
        """The 14 states shared with :class:`~appell.models.unicycle.Unicycle`."""
        return np.asarray(x, dtype=float)[..., :14]

    def derived_columns(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """Coordinate rates (eq. 19), speed ``R phi'``, slips, contact forces and friction use.

        ``friction_use = sqrt(F_x^2 + F_y^2) / (mu N)`` (1: the tyre is at its friction limit).
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        names = self.state_names[6:14]
        if not len(x):
            keys = [f"{n}_dot" for n in names] + list(self.derived_units)
            return {k: np.zeros(0) for k in keys}
        with np.errstate(all="ignore"):
            xdot = self._rhs_unchecked(x, u)
            c = self.contact(x, u)
        out = {f"{n}_dot": xdot[:, 6 + i] for i, n in enumerate(names)}
        out["speed"] = self.params["R"] * out["phi_dot"]
        out["V_cx"] = c["V_cx"]
        out["slip_velocity_x"] = x[:, 14]
        out["slip_velocity_y"] = x[:, 15]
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
        """``sqrt(F_x^2 + F_y^2) / (mu N)`` at states ``x`` (K, n) and inputs ``u`` (K, 3)."""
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
        """
        threshold = _check_threshold(threshold)
        return np.asarray(self.friction_use(x, u) >= threshold, dtype=bool)

    def no_slip_model(self) -> Any:
        """The :class:`~appell.models.unicycle.Unicycle` with this model's Table 2 parameters.

        Controllers designed on it (the PD law (72), the path follower) act on the first
        14 states, which the two models share (:meth:`to_no_slip`).
        """
        from appell.models.unicycle import Unicycle

        return Unicycle(**{p.name: self.params[p.name] for p in _PARAMETERS})


class MagicFormulaTyreUnicycle(TyreUnicycle):
    """:class:`TyreUnicycle` derived for :class:`~appell.models.tyre.MagicFormulaTyre`."""

    name = "tyre_unicycle_mf"
    tyre_class: ClassVar[type[TyreLaw]] = MagicFormulaTyre
    components: ClassVar[tuple[Any, ...]] = (TyreContact(MagicFormulaTyre, lagged=False, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + MagicFormulaTyre.default_parameters()


class LaggedTyreUnicycle(TyreUnicycle):
    """:class:`TyreUnicycle` with relaxation-length lags of the slips (18 states).

    The force law sees the lagged slips ``kappa_lag``, ``s_y_lag`` with
    ``relaxation_length * s_lag' = -v_s - V_ref s_lag``, i.e. time constant
    ``relaxation_length / V_ref`` (Pacejka 2012, ch. 7, single contact point model).
    """

    name = "tyre_unicycle_lag"
    lagged: ClassVar[bool] = True
    components: ClassVar[tuple[Any, ...]] = (TyreContact(LinearTyre, lagged=True, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + LinearTyre.default_parameters(lagged=True)
    state_names = TYRE_STATE_NAMES + LAG_STATE_NAMES
    state_units = TyreUnicycle.state_units + ("", "")


class LaggedMagicFormulaTyreUnicycle(MagicFormulaTyreUnicycle):
    """:class:`MagicFormulaTyreUnicycle` with relaxation-length lags of the slips (18 states)."""

    name = "tyre_unicycle_mf_lag"
    lagged: ClassVar[bool] = True
    components: ClassVar[tuple[Any, ...]] = (TyreContact(MagicFormulaTyre, lagged=True, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + MagicFormulaTyre.default_parameters(lagged=True)
    state_names = TYRE_STATE_NAMES + LAG_STATE_NAMES
    state_units = TyreUnicycle.state_units + ("", "")


_VARIANTS: tuple[type[TyreUnicycle], ...] = (
    TyreUnicycle,
    MagicFormulaTyreUnicycle,
    LaggedTyreUnicycle,
    LaggedMagicFormulaTyreUnicycle,
)


def _rebuild(cls: type[TyreUnicycle], tyre: TyreLaw, params: dict[str, float]) -> TyreUnicycle:
    return cls(tyre=tyre, **params)


def tyre_model_class(tyre: TyreLaw) -> type[TyreUnicycle]:
    """The variant of :class:`TyreUnicycle` derived for ``tyre`` (law family, with or without lag).

    Raises
    ------
    InvalidParameterError
        For an object that is not a supported tyre law.
    """
    for variant in _VARIANTS:
        if type(tyre) is variant.tyre_class and (tyre.relaxation_length > 0) == variant.lagged:
            return variant
    raise InvalidParameterError(
        f"tyre={tyre!r} is not a supported tyre law; give a LinearTyre or a MagicFormulaTyre (appell.models.tyre)."
    )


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
