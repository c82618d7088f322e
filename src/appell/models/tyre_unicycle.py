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

Composition
-----------
Each variant is the :class:`~appell.models.unicycle.Unicycle` with a
:class:`~appell.models.components.TyreContact` declared in ``components``: the unicycle's
``build`` asks its contact for the slip speeds and loads, the derivation part asks it for the
normal-force balance, the law's insertion and the generated contact forces
(:mod:`appell.models.parts.contact`), and the numerics and the kernel read the state layout
from the names (:func:`appell.mechanics.numeric.state_layout`). The classes below only
declare (contact, parameters, names, units); what a user asks a tyre model (``contact``,
``friction_report``, ``no_slip_model``, ...) is :class:`~appell.models.tyre_model.TyreContactModel`.
"""

from __future__ import annotations

from typing import Any, ClassVar

from appell.errors import InvalidParameterError
from appell.models.base import Model
from appell.models.components import TyreContact
from appell.models.parts.contact import LAG_STATE_NAMES
from appell.models.tyre import LinearTyre, MagicFormulaTyre, TyreLaw
from appell.models.tyre_model import SLIP_THRESHOLD, TyreContactModel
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

#: State order: eq. 54, then the slip velocities of the contact point.
TYRE_STATE_NAMES = (*STATE_NAMES, "v_sx", "v_sy")
_SIGMA_NAMES = (*TYRE_STATE_NAMES[:6], "v_sx", "v_sy")


def _tyre_models(tyre: TyreLaw) -> type[Model]:
    """The variant derived for the law ``tyre`` (:func:`tyre_model_class`, defined below)."""
    return tyre_model_class(tyre)


class TyreUnicycle(TyreContactModel, Unicycle):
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
    #: the tyre contact: the law family (and lag) this class is derived for, and the family's variants
    #: the no-slip unicycle's sensor bodies and encoders (the same mechanics)
    sensor_bodies = ("body", "balance", "steer", "wheel")
    encoder_angles: ClassVar[dict[str, str]] = {"wheel": "phi - gamma", "balance": "alpha", "steer": "beta"}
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


class MagicFormulaTyreUnicycle(TyreUnicycle):
    """:class:`TyreUnicycle` derived for :class:`~appell.models.tyre.MagicFormulaTyre`."""

    name = "tyre_unicycle_mf"
    components: ClassVar[tuple[Any, ...]] = (TyreContact(MagicFormulaTyre, lagged=False, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + MagicFormulaTyre.default_parameters()


class LaggedTyreUnicycle(TyreUnicycle):
    """:class:`TyreUnicycle` with relaxation-length lags of the slips (18 states).

    The force law sees the lagged slips ``kappa_lag``, ``s_y_lag`` with
    ``relaxation_length * s_lag' = -v_s - V_ref s_lag``, i.e. time constant
    ``relaxation_length / V_ref`` (Pacejka 2012, ch. 7, single contact point model).
    """

    name = "tyre_unicycle_lag"
    components: ClassVar[tuple[Any, ...]] = (TyreContact(LinearTyre, lagged=True, tyre_models=_tyre_models),)
    parameters = _PARAMETERS + LinearTyre.default_parameters(lagged=True)
    state_names = TYRE_STATE_NAMES + LAG_STATE_NAMES
    state_units = TyreUnicycle.state_units + ("", "")


class LaggedMagicFormulaTyreUnicycle(MagicFormulaTyreUnicycle):
    """:class:`MagicFormulaTyreUnicycle` with relaxation-length lags of the slips (18 states)."""

    name = "tyre_unicycle_mf_lag"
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
