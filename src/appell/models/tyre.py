"""Tyre force laws for the slipping-contact unicycle (issue #14).

A tyre law maps the slip of the contact point to the horizontal contact force. All laws
here are written *per unit normal load*: the force is ``N * f(kappa, s_y, camber)`` with
the stiffnesses given at the nominal load ``nominal_load`` (``F_z0``) and scaled in
proportion to the load, which is how cornering and slip stiffness grow at small loads
(Pacejka, *Tire and Vehicle Dynamics*, 3rd ed., 2012, §4.3.2: ``K_y`` and ``K_x`` are
nearly proportional to ``F_z`` well below ``F_z0``). Being linear in ``N`` keeps the
algebraic loop between the normal force and the accelerations linear (see
:mod:`appell.models.tyre_unicycle` and ``docs/tyre.md``).

Slip quantities follow Pacejka §1.2 / §2.2 (practical slip): with the longitudinal and
lateral slip velocities ``v_sx, v_sy`` of the wheel's material contact point and the
forward speed ``V_cx`` of the contact centre,

    kappa = -v_sx / V_ref,      s_y = tan(alpha) = -v_sy / V_ref,
    V_ref = sqrt(V_cx**2 + low_speed**2),

``low_speed`` regularising standstill (there the law acts as a stiff damper).
The camber angle is the lean of the wheel plane towards +y1 (``-theta`` of eq. 2).

Section numbers refer to the structure of Pacejka's 3rd edition as recalled when this was
written; check them against the book before quoting them further.

Every stiffness field has ``stiffness`` in its name, so a stiff limit can scale them with
:func:`dataclasses.replace`; every numeric field listed by :meth:`TyreLaw.model_fields`
becomes a run-time parameter of the generated code (no re-derivation on change).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, ClassVar

import numpy as np

from appell.errors import InvalidParameterError, ScenarioError
from appell.models.protocol import Parameter

__all__ = [
    "DEFAULT_LOAD",
    "MAX_MU",
    "LinearTyre",
    "MagicFormulaTyre",
    "TyreLaw",
    "scale_stiffness",
    "tyre_from_dict",
]

#: Static load of the paper's unicycle (Table 2): (m_w + m + m_b + m_s) g = 7 kg * 9.81.
DEFAULT_LOAD = 7.0 * 9.81

_NP = SimpleNamespace(sin=np.sin, atan=np.arctan, sqrt=np.sqrt, tanh=np.tanh)

# ---------------------------------------------------------------- defaults with sources
# A small solid (non-pneumatic) rubber wheel, R = 0.15 m, carrying ~69 N.
#: Normalised longitudinal slip stiffness C_Fk / F_z (1 per unit slip). Car tyres show
#: ~15-20 (Pacejka 2012, ch. 1 and §4.3.2, typical MF data sets); a narrow solid wheel
#: is taken at the low end of that range. An assumption, not a measurement.
_KX_NORMALISED = 15.0
#: Normalised cornering stiffness C_Fa / F_z (1/rad): ~10-20 for car tyres (Pacejka 2012,
#: ch. 1); the low end for a narrow solid wheel. An assumption, not a measurement.
_KY_NORMALISED = 10.0
#: Normalised camber stiffness C_Fg / F_z (1/rad): ~1 for round-crowned motorcycle tyres
#: (Pacejka 2012, ch. 11 motorcycle tyres, camber thrust ~ F_z * gamma); a thin disc
#: wheel like the paper's has its camber geometry already in the rolling kinematics, so
#: the default adds no camber thrust. Set it to study crowned tyres.
_KG_NORMALISED = 0.0
#: Friction coefficient: rubber on dry asphalt ~0.8 (ice ~0.1), the values of issue #14
#: (common textbook values for rubber on dry asphalt and on ice).
_MU = 0.8
#: Rolling-resistance coefficient f_r = M_y / (R F_z): 0.01-0.02 for solid rubber on hard
#: ground (Pacejka 2012, §4.3.2 rolling resistance moment, q_sy1 ~ 0.01); 0.015 taken.
_F_R = 0.015
#: Magic Formula shape factor C (pure lateral slip ~1.3, Pacejka 2012 §4.3.1).
_C_SHAPE = 1.3
#: Magic Formula curvature factor E (Pacejka 2012 §4.3.1; E < 1, typical -1 ... 0.5).
_E_CURVE = 0.0
#: Relaxation length (m): ~0.5-1 wheel radius for pneumatic tyres (Pacejka 2012, ch. 7,
#: single contact point transient model); 0 = no lag (the model's default).
_SIGMA_RELAX = 0.0
#: Relaxation length declared by the lagged model when none is given: half the wheel radius
#: (Pacejka 2012, ch. 7: sigma ~ 0.5-1 R for pneumatic tyres; shorter for solid rubber).
_SIGMA_LAGGED = 0.075
#: Low-speed regularisation of V_ref (m/s): well below the paper's 5 m/s runs.
_LOW_SPEED = 0.1

#: Largest friction coefficient accepted. Rubber on dry asphalt is ~0.8-1, racing slicks
#: on a warm track ~1.5-1.8 (Pacejka 2012, ch. 1); 5 leaves room for any adhesive contact.
MAX_MU = 5.0

#: Physical ranges of law fields beyond ``positive``: (lower, upper, lower open, upper open, why).
_BOUNDS: dict[str, tuple[float | None, float | None, bool, bool, str]] = {
    "mu": (
        None,
        MAX_MU,
        False,
        False,
        "rubber on dry asphalt is about 0.8-1 and racing slicks reach about 1.7; 0 < mu <= 5",
    ),
    "rolling_resistance": (
        0.0,
        1.0,
        False,
        True,
        "f_r R is how far ahead of the contact point the normal force acts, inside the contact "
        "patch, which is shorter than the radius, so 0 <= f_r < 1 (solid rubber 0.01-0.02); a few "
        "units turn the normal force negative in a lean",
    ),
    "shape_factor": (
        1.0,
        2.0,
        True,
        True,
        "C <= 1 gives a force without a peak and C >= 2 a force that reverses sign at large slip "
        "(sin(C atan(x)) < 0 once C pi/2 > pi); Pacejka 2012, section 4.3.1: C ~ 1.3 lateral, ~ 1.65 "
        "longitudinal",
    ),
}


@dataclass(frozen=True)
class TyreLaw:
    """Common fields and behaviour of the tyre laws (forces per unit normal load).

    Parameters
    ----------
    mu : float
        Friction coefficient (peak force / normal load), ``0 < mu <=`` :data:`MAX_MU`.
    rolling_resistance : float
        Rolling-resistance coefficient ``f_r``, ``0 <= f_r < 1``: the wheel feels the moment
        ``-f_r R N tanh(R sigma2 / low_speed)`` about ``y1`` (the normal force acting
        ``f_r R`` ahead of the contact point; Pacejka 2012, §4.3.2, ``M_y``).
    nominal_load : float
        ``F_z0`` (N), the load at which the stiffnesses are given.
    relaxation_length : float
        ``sigma`` (m) of a first-order lag of the slips (Pacejka 2012, ch. 7); its time
        constant is ``sigma / |V|``. 0: no lag.
    low_speed : float
        Regularisation ``V_ref = sqrt(V_cx^2 + low_speed^2)`` (m/s).
    """

    mu: float = _MU
    rolling_resistance: float = _F_R
    nominal_load: float = DEFAULT_LOAD
    relaxation_length: float = _SIGMA_RELAX
    low_speed: float = _LOW_SPEED

    #: scenario ``[tyre] law = "..."`` name
    law: ClassVar[str] = "tyre"
    #: fields that are not run-time model parameters
    _not_parameters: ClassVar[tuple[str, ...]] = ("relaxation_length",)
    _descriptions: ClassVar[dict[str, tuple[str, str, bool]]] = {
        "mu": ("", "tyre friction coefficient", True),
        "rolling_resistance": ("", "rolling-resistance coefficient f_r", False),
        "nominal_load": ("N", "nominal load F_z0 of the tyre stiffnesses", True),
        "relaxation_length": ("m", "relaxation length of the slips", False),
        "low_speed": ("m/s", "low-speed regularisation of the slip reference speed", True),
        "longitudinal_stiffness": ("N", "longitudinal slip stiffness at F_z0", True),
        "cornering_stiffness": ("N/rad", "cornering stiffness at F_z0", True),
        "camber_stiffness": ("N/rad", "camber stiffness at F_z0", False),
        "shape_factor": ("", "Magic Formula shape factor C", True),
        "curvature_factor": ("", "Magic Formula curvature factor E", False),
    }

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            self._parameter(f.name).check(getattr(self, f.name))

    # ------------------------------------------------------------ declaration
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """All field names of the law."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def model_fields(cls, lagged: bool = False) -> tuple[str, ...]:
        """Fields that become run-time parameters of the tyre model.

        ``relaxation_length`` is one only for the model with lag states (``lagged``).
        """
        skip = () if lagged else cls._not_parameters
        return tuple(n for n in cls.field_names() if n not in skip)

    @classmethod
    def _parameter(cls, name: str, default: float | None = None, lagged: bool = False) -> Parameter:
        unit, text, positive = cls._descriptions[name]
        value: float = float(getattr(cls, name)) if default is None else float(default)
        if name == "relaxation_length" and lagged:
            positive = True
            value = value if value > 0 else _SIGMA_LAGGED
        lower: float | None = None if positive else 0.0
        upper: float | None = None
        lower_open = upper_open = False
        reason = ""
        if name == "curvature_factor":
            lower, upper = -10.0, 0.999
        elif name in _BOUNDS:
            lower, upper, lower_open, upper_open, reason = _BOUNDS[name]
        return Parameter(
            name,
            float(value),
            unit,
            text,
            positive=positive,
            lower=lower,
            upper=upper,
            lower_open=lower_open,
            upper_open=upper_open,
            reason=reason,
        )

    def parameters(self, lagged: bool = False) -> tuple[Parameter, ...]:
        """The law's model parameters, with this law's values as defaults."""
        return tuple(self._parameter(n, getattr(self, n), lagged) for n in self.model_fields(lagged))

    @classmethod
    def default_parameters(cls, lagged: bool = False) -> tuple[Parameter, ...]:
        """The law's model parameters with the class defaults."""
        return tuple(cls._parameter(n, lagged=lagged) for n in cls.model_fields(lagged))

    def values(self, lagged: bool = False) -> dict[str, float]:
        """``{field: value}`` of the model parameters."""
        return {n: float(getattr(self, n)) for n in self.model_fields(lagged)}

    # ------------------------------------------------------------ the law
    @classmethod
    def coefficients(cls, kappa: Any, s_y: Any, camber: Any, p: dict[str, Any], lib: Any = _NP) -> tuple[Any, Any]:
        """Force per unit load ``(F_x / N, F_y / N)``; ``lib`` supplies sin, atan, sqrt, tanh.

        Works on NumPy arrays (``lib`` = NumPy) and on sympy symbols (``lib`` = sympy),
        which is how the model gets it as generated code.

        Parameters
        ----------
        kappa : array_like or sympy expression
            Practical longitudinal slip (dimensionless).
        s_y : array_like or sympy expression
            Lateral slip ``tan alpha`` (dimensionless).
        camber : array_like or sympy expression
            Camber (lean) angle of the wheel (rad).
        p : dict
            The law's parameters by name (SI units).
        lib : module, optional
            Supplies ``sin``, ``atan``, ``sqrt``, ``tanh``: NumPy (default) or sympy.
        """
        raise NotImplementedError  # pragma: no cover

    def forces(self, kappa: Any, s_y: Any, camber: Any = 0.0, load: Any | None = None) -> tuple[Any, Any]:
        """Contact forces ``(F_x, F_y)`` (N) at slip ``kappa``, ``s_y = tan(alpha)`` and camber.

        Parameters
        ----------
        kappa, s_y, camber : float or ndarray
            Longitudinal slip ratio, lateral slip ``tan(alpha)``, camber (rad).
        load : float or ndarray, optional
            Normal force N (N); ``nominal_load`` when omitted.
        """
        N = self.nominal_load if load is None else np.asarray(load, dtype=float)
        fx, fy = self.coefficients(
            np.asarray(kappa, dtype=float), np.asarray(s_y, dtype=float), np.asarray(camber, dtype=float), self.values()
        )
        return N * fx, N * fy

    def slips(self, v_sx: Any, v_sy: Any, v_cx: Any) -> tuple[Any, Any]:
        """Practical slips ``(kappa, tan alpha)`` from slip velocities and forward speed (Pacejka §2.2).

        Parameters
        ----------
        v_sx, v_sy : array_like
            Longitudinal and lateral slip velocities of the contact point (m/s).
        v_cx : array_like
            Forward speed of the wheel centre (m/s).
        """
        v_ref = np.sqrt(np.asarray(v_cx, float) ** 2 + self.low_speed**2)
        return -np.asarray(v_sx, float) / v_ref, -np.asarray(v_sy, float) / v_ref

    def rolling_moment(self, load: Any, radius: float, rolling_speed: Any) -> Any:
        """Rolling-resistance moment ``-f_r R N tanh(V_r / low_speed)`` (N m) about the axle.

        Parameters
        ----------
        load : array_like
            Normal force ``N`` (N).
        radius : float
            Wheel radius ``R`` (m).
        rolling_speed : array_like
            Rolling speed ``V_r`` (m/s).
        """
        return (
            -self.rolling_resistance
            * radius
            * np.asarray(load, float)
            * np.tanh(np.asarray(rolling_speed, float) / self.low_speed)
        )

    # ------------------------------------------------------------ relaxation length
    def relaxation_time(self, speed: float) -> float:
        """Time constant ``sigma / |V|`` (s) of the first-order slip lag (Pacejka 2012, ch. 7)."""
        if self.relaxation_length == 0.0:
            return 0.0
        return self.relaxation_length / math.sqrt(speed**2 + self.low_speed**2)

    def lagged_slip_rate(self, lagged: Any, slip: Any, speed: Any) -> Any:
        """``d s_lag / dt = |V| / sigma (s - s_lag)``: the relaxation-length lag of a slip.

        Parameters
        ----------
        lagged : float or ndarray
            Current lagged (deflection) slip.
        slip : float or ndarray
            Kinematic slip it relaxes to.
        speed : float or ndarray
            Forward speed (m/s).
        """
        if self.relaxation_length == 0.0:
            raise InvalidParameterError(
                "relaxation_length=0 has no lag; give a relaxation length > 0 m to use lagged slips."
            )
        v = np.sqrt(np.asarray(speed, float) ** 2 + self.low_speed**2)
        return v / self.relaxation_length * (np.asarray(slip, float) - np.asarray(lagged, float))

    def scaled(self, factor: float) -> TyreLaw:
        """This law with every ``*stiffness*`` field multiplied by ``factor``."""
        return scale_stiffness(self, factor)


@dataclass(frozen=True)
class LinearTyre(TyreLaw):
    """Linear tyre: ``F_x = K_x kappa``, ``F_y = K_y tan(alpha) + K_g camber`` at ``N = F_z0``.

    Scaled by ``N / F_z0`` (Pacejka 2012, §1.3 linear range and §4.3.2 load dependence).
    No saturation: ``mu`` is used only for the friction-use report.

    Parameters
    ----------
    longitudinal_stiffness : float
        ``C_Fk`` (N per unit slip) at ``F_z0``.
    cornering_stiffness : float
        ``C_Fa`` (N/rad) at ``F_z0``.
    camber_stiffness : float
        ``C_Fg`` (N/rad) at ``F_z0``.
    """

    longitudinal_stiffness: float = _KX_NORMALISED * DEFAULT_LOAD
    cornering_stiffness: float = _KY_NORMALISED * DEFAULT_LOAD
    camber_stiffness: float = _KG_NORMALISED * DEFAULT_LOAD

    law: ClassVar[str] = "linear"

    @classmethod
    def coefficients(cls, kappa: Any, s_y: Any, camber: Any, p: dict[str, Any], lib: Any = _NP) -> tuple[Any, Any]:
        """``(K_x kappa, K_y s_y + K_g camber) / F_z0``.

        Parameters
        ----------
        kappa : array_like or sympy expression
            Practical longitudinal slip (dimensionless).
        s_y : array_like or sympy expression
            Lateral slip ``tan alpha`` (dimensionless).
        camber : array_like or sympy expression
            Camber (lean) angle of the wheel (rad).
        p : dict
            The law's parameters by name (SI units: ``nominal_load`` and
            ``longitudinal_stiffness`` in N, ``cornering_stiffness`` and ``camber_stiffness``
            in N/rad).
        lib : module, optional
            Supplies ``sin``, ``atan``, ``sqrt``, ``tanh``: NumPy (default) or sympy.
        """
        fz0 = p["nominal_load"]
        return (
            p["longitudinal_stiffness"] / fz0 * kappa,
            (p["cornering_stiffness"] * s_y + p["camber_stiffness"] * camber) / fz0,
        )


#: Floor (squared) of the normalised combined slip, so that ``g(lambda)/lambda`` is smooth at 0.
_LAMBDA_FLOOR2 = 1e-24


@dataclass(frozen=True)
class MagicFormulaTyre(TyreLaw):
    """Magic Formula with combined slip by the normalised (friction-circle) slip.

    With ``a = K_x kappa / (mu F_z0)`` and ``b = (K_y tan(alpha) + K_g camber) / (mu F_z0)``,
    ``lambda = sqrt(a^2 + b^2)`` and ``B = 1 / C``,

        F = mu N sin(C atan(B lambda - E (B lambda - atan(B lambda)))) / lambda * (a, b),

    i.e. the pure-slip Magic Formula of Pacejka 2012, §4.3.1 (``D = mu N``, slope
    ``B C D`` = stiffness) applied to the resultant slip, the force pointing along the
    stiffness-weighted slip (combined slip with the similarity method, Pacejka 2012,
    §4.3.2 / ch. 3). Linear region: slopes ``K_x N/F_z0`` and ``K_y N/F_z0``; peak
    ``mu N`` on a friction circle.

    Parameters
    ----------
    longitudinal_stiffness, cornering_stiffness, camber_stiffness : float
        As for :class:`LinearTyre`.
    shape_factor : float
        ``C``, in the open interval (1, 2): a peak, and a force that keeps its sign.
    curvature_factor : float
        ``E`` (< 1).
    """

    longitudinal_stiffness: float = _KX_NORMALISED * DEFAULT_LOAD
    cornering_stiffness: float = _KY_NORMALISED * DEFAULT_LOAD
    camber_stiffness: float = _KG_NORMALISED * DEFAULT_LOAD
    shape_factor: float = _C_SHAPE
    curvature_factor: float = _E_CURVE

    law: ClassVar[str] = "magic_formula"

    @classmethod
    def coefficients(cls, kappa: Any, s_y: Any, camber: Any, p: dict[str, Any], lib: Any = _NP) -> tuple[Any, Any]:
        """``mu g(lambda) (a, b) / lambda`` (see the class docstring).

        Parameters
        ----------
        kappa : array_like or sympy expression
            Practical longitudinal slip (dimensionless).
        s_y : array_like or sympy expression
            Lateral slip ``tan alpha`` (dimensionless).
        camber : array_like or sympy expression
            Camber (lean) angle of the wheel (rad).
        p : dict
            The law's parameters by name (SI units; ``mu``, ``shape_factor``,
            ``curvature_factor`` dimensionless).
        lib : module, optional
            Supplies ``sin``, ``atan``, ``sqrt``, ``tanh``: NumPy (default) or sympy.
        """
        mu, fz0, C, E = p["mu"], p["nominal_load"], p["shape_factor"], p["curvature_factor"]
        a = p["longitudinal_stiffness"] * kappa / (mu * fz0)
        b = (p["cornering_stiffness"] * s_y + p["camber_stiffness"] * camber) / (mu * fz0)
        lam = lib.sqrt(a**2 + b**2 + _LAMBDA_FLOOR2)
        Bl = lam / C
        g = lib.sin(C * lib.atan(Bl - E * (Bl - lib.atan(Bl))))
        return mu * g / lam * a, mu * g / lam * b


_LAWS: dict[str, type[TyreLaw]] = {"linear": LinearTyre, "magic_formula": MagicFormulaTyre}


def scale_stiffness(tyre: TyreLaw, factor: float, fields: tuple[str, ...] | None = None) -> TyreLaw:
    """``tyre`` with its stiffness fields multiplied by ``factor`` (``dataclasses.replace``).

    Parameters
    ----------
    tyre : TyreLaw
    factor : float
        Positive factor (e.g. 1e4 for the stiff limit of issue #14).
    fields : tuple of str, optional
        Which fields to scale; by default every field with ``stiffness`` in its name.
    """
    if not (isinstance(factor, (int, float)) and math.isfinite(factor) and factor > 0):
        raise InvalidParameterError(f"factor={factor!r} must be a positive finite number; give e.g. 1e4.")
    names = fields if fields is not None else tuple(n for n in tyre.field_names() if "stiffness" in n)
    return dataclasses.replace(tyre, **{n: getattr(tyre, n) * factor for n in names})


def tyre_from_dict(section: dict[str, Any]) -> TyreLaw:
    """A tyre law from a scenario ``[tyre]`` table, e.g. ``{"law": "magic_formula", "mu": 0.1}``.

    Raises
    ------
    ScenarioError
        One line naming the key: an unknown law or key, or a bad value. The key is also
        the error's ``key`` attribute (``None`` for a section that is not a table), so a
        scenario file can report it as ``tyre.<key>``.
    """
    if not isinstance(section, dict):
        raise _keyed(None, f"[tyre] must be a table of keys, not {type(section).__name__}.")
    data = dict(section)
    law = data.pop("law", "linear")
    if not isinstance(law, str) or law not in _LAWS:
        raise _keyed("law", f"[tyre] law={law!r} is unknown; use one of {', '.join(_LAWS)}.")
    cls = _LAWS[law]
    valid = cls.field_names()
    for key, value in data.items():
        if key not in valid:
            raise _keyed(key, f"[tyre] key {key!r} is unknown for law {law!r}; valid keys: law, {', '.join(valid)}.")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _keyed(key, f"[tyre] {key}={value!r} is not a number; give a value in SI units.")
    try:
        return cls(**{k: float(v) for k, v in data.items()})
    except InvalidParameterError as exc:
        named = str(exc).split("=", 1)[0]
        raise _keyed(named if named in data else None, f"[tyre] {exc}") from None


def _keyed(key: str | None, message: str) -> ScenarioError:
    """A :class:`ScenarioError` that carries the offending ``[tyre]`` key."""
    exc = ScenarioError(message)
    exc.key = key  # type: ignore[attr-defined]
    return exc
