"""The autonomous unicycle of the seed paper.

Cao, Bui, Takács, Orosz, *Autonomous Unicycle: Modeling, Dynamics, and Control*:
a wheel rolling without slipping, a body, a lateral balancing flywheel and a
steering flywheel, driven by three internal motor torques. Frames F0–F3 follow
eqs. 1–4, the pseudo-velocities eq. 17, the state order eq. 54 and the inputs eq. 55.
Parameters default to Table 2.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from appell._validate import finite
from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.base import Model, Parameter
from appell.models.components import NoSlip, contact_of
from appell.models.geometry import Scene
from appell.models.parts.contact import WheelGround
from appell.models.protocol import MIN_RADIUS, RADIUS_REASON, FallCondition

__all__ = [
    "INPUT_NAMES",
    "STATE_NAMES",
    "TABLE_2",
    "WHEEL_MOTOR_RATES",
    "Unicycle",
    "UnicycleMechanics",
    "mass_centre_velocity",
    "straight_running",
    "unicycle_mechanics",
]

#: Table 2 of the paper (SI units), plus gravity.
TABLE_2: dict[str, float] = {
    "m_w": 2.0,
    "R": 0.15,
    "m": 3.0,
    "h": 0.3,
    "J_x": 0.1,
    "J_y": 0.1,
    "J_z": 0.02,
    "m_b": 1.0,
    "r_b": 0.15,
    "m_s": 1.0,
    "r_s": 0.15,
    "g": 9.81,
}

#: State order of eq. 54.
STATE_NAMES = (
    "sigma1",
    "sigma2",
    "sigma3",
    "sigma4",
    "sigma5",
    "sigma6",
    "theta",
    "gamma",
    "psi",
    "x_G",
    "y_G",
    "phi",
    "alpha",
    "beta",
)
#: Largest |v*| (m/s) and |omega*| (rad/s) accepted for an operating point (beyond these
#: the linear algebra overflows double precision; nothing physical is lost).
MAX_SPEED = 1.0e4
MAX_RATE = 1.0e6

#: Keywords of the straight running of eq. 57.
_OPERATING_POINT = (
    # the declared default is the paper's running speed (section 4.3), used by scenario files and the CLI
    Parameter("speed", 5.0, "m/s", "forward speed v* of eq. 57", positive=False, lower=-MAX_SPEED, upper=MAX_SPEED),
    Parameter(
        "omega_b", 0.0, "rad/s", "spin rate of the balancing flywheel", positive=False, lower=-MAX_RATE, upper=MAX_RATE
    ),
    Parameter(
        "omega_s", 0.0, "rad/s", "spin rate of the steering flywheel", positive=False, lower=-MAX_RATE, upper=MAX_RATE
    ),
)

#: Input order of eq. 55.
INPUT_NAMES = ("M_w", "M_b", "M_s")

_PARAMETERS = (
    Parameter("m_w", TABLE_2["m_w"], "kg", "mass of rolling wheel"),
    Parameter("R", TABLE_2["R"], "m", "radius of rolling wheel", lower=MIN_RADIUS, reason=RADIUS_REASON),
    Parameter("m", TABLE_2["m"], "kg", "mass of body"),
    Parameter("h", TABLE_2["h"], "m", "distance between wheel centre and body mass centre"),
    Parameter("J_x", TABLE_2["J_x"], "kg m^2", "principal moment of inertia of the body about x3"),
    Parameter("J_y", TABLE_2["J_y"], "kg m^2", "principal moment of inertia of the body about y3"),
    Parameter("J_z", TABLE_2["J_z"], "kg m^2", "principal moment of inertia of the body about z3"),
    Parameter("m_b", TABLE_2["m_b"], "kg", "mass of balancing flywheel"),
    Parameter("r_b", TABLE_2["r_b"], "m", "radius of balancing flywheel", lower=MIN_RADIUS, reason=RADIUS_REASON),
    Parameter("m_s", TABLE_2["m_s"], "kg", "mass of steering flywheel"),
    Parameter("r_s", TABLE_2["r_s"], "m", "radius of steering flywheel", lower=MIN_RADIUS, reason=RADIUS_REASON),
    Parameter("g", TABLE_2["g"], "m/s^2", "gravitational acceleration"),
)


@dataclass
class UnicycleMechanics:
    """The unicycle's frames, points, bodies and loads (eqs. 1–49), before any contact model.

    Shared by :class:`Unicycle` (rolling without slipping, eqs. 9–11) and the tyre-contact
    variant (:mod:`appell.models.tyre_unicycle`), so both are derived from the same bodies.
    """

    F0: Any
    F1: Any
    F2: Any
    F3: Any
    wheel_frame: Any
    origin: Any
    G: Any
    B: Any
    P: Any
    theta: Any
    z_G: Any
    q: list[Any]
    sigma: list[Any]
    definitions: list[Any]
    nonholonomic: list[Any]
    bodies: list[Any]
    loads: list[Any]
    inputs: list[Any]


def unicycle_mechanics(psyms: dict[str, Any]) -> UnicycleMechanics:
    """The unicycle's mechanics: frames, points, bodies, loads and pseudo-velocities.

    Frames F0–F3 (eqs. 1–2), points G, B, P (eqs. 5, 8, 30), the bodies (eqs. 21, 27, 34),
    gravity and the motor torques (eqs. 39–47), the pseudo-velocities of eq. 17 and the
    no-slip constraints of eqs. 10–11.

    Parameters
    ----------
    psyms : dict
        Parameter name (Table 1, and ``g``) to its sympy symbol.
    """
    import sympy as sm
    import sympy.physics.mechanics as me

    theta, gamma, psi, x_G, y_G, phi, alpha, beta, z_G = me.dynamicsymbols("theta gamma psi x_G y_G phi alpha beta z_G")
    sigma = me.dynamicsymbols("sigma1:7")
    m_w, R, m, h = psyms["m_w"], psyms["R"], psyms["m"], psyms["h"]
    J_x, J_y, J_z = psyms["J_x"], psyms["J_y"], psyms["J_z"]
    m_b, r_b, m_s, r_s, g = psyms["m_b"], psyms["r_b"], psyms["m_s"], psyms["r_s"], psyms["g"]
    M_w, M_b, M_s = sm.symbols("M_w M_b M_s")

    # frames of eqs. 1-2: yaw psi about z0, tilt theta about x1, pitch gamma about y2
    F0 = me.ReferenceFrame("F0")
    F1 = F0.orientnew("F1", "Axis", (psi, F0.z))
    F2 = F1.orientnew("F2", "Axis", (theta, F1.x))
    F3 = F2.orientnew("F3", "Axis", (gamma, F2.y))
    wheel_frame = F2.orientnew("W", "Axis", (phi, F2.y))
    balance_frame = F3.orientnew("Fb", "Axis", (alpha, F3.x))
    steer_frame = F3.orientnew("Fs", "Axis", (beta, F3.z))

    origin = me.Point("O")
    origin.set_vel(F0, 0)
    G = origin.locatenew("G", x_G * F0.x + y_G * F0.y + z_G * F0.z)
    G.set_vel(F0, G.pos_from(origin).dt(F0))
    B = G.locatenew("B", h * F3.z)  # eq. 30
    B.v2pt_theory(G, F0, F3)
    P = G.locatenew("P", -R * F2.z)  # eq. 8
    P.v2pt_theory(G, F0, wheel_frame)  # eq. 5

    # rolling without slipping, eqs. 9-11 (the vertical one is eq. 12 / 13)
    v_P = P.vel(F0)
    nonholonomic = [v_P.dot(F0.x), v_P.dot(F0.y)]
    # pseudo-velocities, eq. 17
    w_wheel = wheel_frame.ang_vel_in(F0)
    definitions = [
        w_wheel.dot(F2.x),
        w_wheel.dot(F2.y),
        w_wheel.dot(F2.z),
        F3.ang_vel_in(F0).dot(F3.y),
        balance_frame.ang_vel_in(F0).dot(F3.x),
        steer_frame.ang_vel_in(F0).dot(F3.z),
    ]

    # bodies with the inertia tensors of eqs. 21, 27, 34
    wheel = me.RigidBody(
        "wheel",
        G,
        wheel_frame,
        m_w,
        (me.inertia(F2, m_w * R**2 / 4, m_w * R**2 / 2, m_w * R**2 / 4), G),
    )
    body = me.RigidBody("body", B, F3, m, (me.inertia(F3, J_x, J_y, J_z), B))
    balance = me.RigidBody(
        "balance",
        B,
        balance_frame,
        m_b,
        (me.inertia(F3, m_b * r_b**2 / 2, m_b * r_b**2 / 4, m_b * r_b**2 / 4), B),
    )
    steer = me.RigidBody(
        "steer",
        B,
        steer_frame,
        m_s,
        (me.inertia(F3, m_s * r_s**2 / 4, m_s * r_s**2 / 4, m_s * r_s**2 / 2), B),
    )
    bodies = [wheel, body, balance, steer]
    for b in bodies:
        b.potential_energy = b.mass * g * b.masscenter.pos_from(origin).dot(F0.z)

    loads = [
        (G, -m_w * g * F0.z),  # eq. 39
        (B, -(m + m_b + m_s) * g * F0.z),  # eqs. 42, 46
        (wheel_frame, M_w * F2.y),  # eq. 40
        (balance_frame, M_b * F3.x),  # eq. 43
        (steer_frame, M_s * F3.z),
        (F3, -M_w * F2.y - M_b * F3.x - M_s * F3.z),  # reactions on the body, eq. 47
    ]
    return UnicycleMechanics(
        F0=F0,
        F1=F1,
        F2=F2,
        F3=F3,
        wheel_frame=wheel_frame,
        origin=origin,
        G=G,
        B=B,
        P=P,
        theta=theta,
        z_G=z_G,
        q=[theta, gamma, psi, x_G, y_G, phi, alpha, beta],
        sigma=list(sigma),
        definitions=definitions,
        nonholonomic=nonholonomic,
        bodies=bodies,
        loads=loads,
        inputs=[M_w, M_b, M_s],
    )


#: The wheel motor sits between the wheel (angle phi about y2) and the body (pitch gamma about the
#: same axis, eqs. 40, 47): its shaft turns at phi' - gamma' (the Motors component's relative rate).
WHEEL_MOTOR_RATES: dict[str, tuple[str, str]] = {"M_w": ("phi", "gamma")}


def _tyre_models(tyre: Any) -> type[Model]:
    """The tyre-contact variant of the unicycle for the law ``tyre`` (imported on first use)."""
    from appell.models.tyre_unicycle import tyre_model_class

    return tyre_model_class(tyre)


class Unicycle(Model):
    """The autonomous unicycle (seed paper, sections 2–3).

    Parameters
    ----------
    **params : float
        Any of ``m_w R m h J_x J_y J_z m_b r_b m_s r_s g`` (Table 1, SI units);
        the others take their Table 2 values.

    Examples
    --------
    >>> model = Unicycle()
    >>> x = model.operating_point(speed=5.0)
    >>> model.rhs(x, [0.0, 0.0, 0.0]).shape
    (14,)
    """

    name = "unicycle"
    parameters: ClassVar[tuple[Parameter, ...]] = _PARAMETERS
    state_names: ClassVar[tuple[str, ...]] = STATE_NAMES
    input_names = INPUT_NAMES
    sigma_names: ClassVar[tuple[str, ...]] = STATE_NAMES[:6]
    state_units: ClassVar[tuple[str, ...]] = ("rad/s",) * 6 + ("rad", "rad", "rad", "m", "m", "rad", "rad", "rad")
    input_units = ("N m", "N m", "N m")
    angle_states = ("theta", "gamma", "psi", "phi", "alpha", "beta")
    cyclic_coordinates = ("psi", "x_G", "y_G", "phi", "alpha", "beta")
    #: 80 degrees of tilt or pitch, before the singularity of eq. 18 at |theta| = pi/2
    fall = FallCondition(("theta", "gamma"), math.radians(80.0), "the body fell over")

    #: rolling without slipping (eqs. 10-11); a ``[tyre]`` section switches to the tyre-contact
    #: variant derived for its law (:func:`appell.models.tyre_unicycle.tyre_model_class`)
    components: ClassVar[tuple[Any, ...]] = (NoSlip(tyre_models=_tyre_models),)
    #: an IMU on the body (F3); encoders on the wheel motor (the wheel relative to the body) and
    #: on the flywheel motors (eqs. 1-4)
    sensor_bodies = ("body", "balance", "steer", "wheel")
    encoder_angles: ClassVar[dict[str, str]] = {"wheel": "phi - gamma", "balance": "alpha", "steer": "beta"}
    monitored_states = ("theta", "gamma", "psi")
    operating_point_parameters = _OPERATING_POINT
    derived_units: ClassVar[dict[str, str]] = {"speed": "m/s"}
    final_outputs: ClassVar[dict[str, str]] = {
        "final_speed": "speed",
        "final_omega_b": "alpha_dot",
        "final_omega_s": "beta_dot",
    }
    #: the PD law of eq. 67: M_w on the pitch, M_b on the tilt, M_s on the yaw
    pd_channels = (("w", "M_w", "gamma"), ("b", "M_b", "theta"), ("s", "M_s", "psi"))
    #: each flywheel motor and the coordinate whose rate (relative to the body, eq. 19) is its
    #: flywheel speed: the flywheel speed limits of issue 13 apply to these
    motor_coordinates: ClassVar[dict[str, str]] = {"M_b": "alpha", "M_s": "beta"}
    #: the motors between two bodies other than a flywheel and the body, and the coordinates whose
    #: rate difference their shafts turn at (the back-EMF speed of a DC motor, appell.actuators)
    motor_relative_rates: ClassVar[dict[str, tuple[str, str]]] = WHEEL_MOTOR_RATES
    #: the gains (72)
    pd_default_gains = (15.0, 15.0, 30.0, 15.0, 15.0, 15.0)
    #: the paper's PD law (eqs. 67-68) with the gains (72)
    default_controller_name = "pd"
    mode_metric_names: ClassVar[tuple[str, ...]] = ("pitch_max_re", "tilt_max_re", "tilt_freq_hz", "tilt_stable")
    metric_groups: ClassVar[dict[str, tuple[str, ...]]] = {
        "final_flywheel_rates": ("final_omega_b", "final_omega_s"),
    }
    citation = (
        "X. Cao, D. C. Bui, D. Takács, G. Orosz, Autonomous Unicycle: Modeling, "
        "Dynamics, and Control (Appellian approach)."
    )

    @classmethod
    def build(cls) -> tuple[Any, dict[str, Any]]:
        """Describe the unicycle with sympy.physics.mechanics and derive it.

        The wheel meets the ground through the model's contact component
        (:func:`~appell.models.components.contact_of`): rolling without slipping adds the
        constraints of eqs. 10-11; a tyre contact adds the slip velocities of the contact
        point as pseudo-velocities (after the coordinates in the state) and its loads.

        Returns
        -------
        tuple
            ``(AppellMethod, {parameter name: symbol})``.
        """
        import sympy as sm

        from appell.mechanics import AppellMethod

        psyms = {p.name: sm.Symbol(p.name, positive=True) if p.positive else sm.Symbol(p.name) for p in cls.parameters}
        u = unicycle_mechanics(psyms)
        wheel = WheelGround(
            ground=u.F0,
            origin=u.origin,
            heading=u.F1,
            wheel_plane=u.F2,
            wheel=u.wheel_frame,
            centre=u.G,
            contact_point=u.P,
            radius=psyms["R"],
            no_slip=u.nonholonomic,
        )
        terms = contact_of(cls).terms(wheel)
        method = AppellMethod(
            u.F0,
            u.q,
            [*u.sigma, *terms.speeds],
            [*u.definitions, *terms.definitions],
            u.bodies,
            [*u.loads, *terms.loads],
            q_dependent=[u.z_G],
            holonomic=[u.z_G - psyms["R"] * sm.cos(u.theta)],
            nonholonomic=terms.nonholonomic,
            inputs=u.inputs,
            state=[*u.sigma, *u.q, *terms.speeds],
        )
        method.contact_terms = terms  # the contact's symbolic extras read its interface from here
        return method, psyms

    @classmethod
    def _extras(cls, method: Any, to_plain: Any) -> dict[str, Any]:
        return {
            "reduced_gibbs_wheel": to_plain(method.reduced_gibbs("wheel")),
            "kinematic_system": to_plain(method.kinematic_system),
            "qdot_order": [str(s.func) for s in method.q],
        }

    # --------------------------------------------------------------- helpers
    def operating_point(
        self, speed: float = 0.0, omega_b: float = 0.0, omega_s: float = 0.0, t: float = 0.0
    ) -> np.ndarray:
        """Straight running upright along x0, eq. 57.

        Parameters
        ----------
        speed : float
            Forward speed v* (m/s); negative rolls backwards.
        omega_b, omega_s : float
            Spin rates of the balancing and steering flywheels (rad/s).
        t : float
            Time at which the cyclic coordinates are evaluated (s).
        """
        return straight_running(self, speed, omega_b, omega_s, t)

    def initial_state(
        self,
        speed: float = 0.0,
        theta: float = 0.0,
        gamma: float = 0.0,
        psi: float = 0.0,
        omega_b: float = 0.0,
        omega_s: float = 0.0,
    ) -> np.ndarray:
        """Initial condition of eq. 73: upright rolling at ``speed`` with perturbed angles.

        Angles are in radians; the flywheel rates default to zero as in the paper.

        Parameters
        ----------
        speed : float
            Forward speed v* (m/s).
        theta, gamma, psi : float
            Initial pitch, tilt and yaw (rad), each of magnitude below pi/2 for pitch and tilt.
        omega_b, omega_s : float
            Spin rates of the balancing and steering flywheels (rad/s).
        """
        return super().initial_state(speed=speed, omega_b=omega_b, omega_s=omega_s, theta=theta, gamma=gamma, psi=psi)

    def _check_parameters(self, values: Mapping[str, float]) -> None:
        """The body's principal moments must satisfy the triangle inequality of a rigid body."""
        J = {k: values[k] for k in ("J_x", "J_y", "J_z")}
        for k, (a, b) in {"J_z": ("J_x", "J_y"), "J_y": ("J_x", "J_z"), "J_x": ("J_y", "J_z")}.items():
            if J[a] + J[b] < J[k] * (1 - 1e-12):
                raise InvalidParameterError(
                    f"{a} + {b} = {J[a] + J[b]:g} kg m^2 is less than {k} = {J[k]:g} kg m^2: no rigid body has "
                    "these principal moments of inertia (each must be at most the sum of the other two); "
                    f"lower {k} or raise {a}/{b}."
                )

    def singular(self, x: np.ndarray) -> np.ndarray | bool:
        """States at the singularity of eq. 18: tilt or pitch at |angle| = pi/2 (to 1e-9 in cos)."""
        i, j = self.state_names.index("theta"), self.state_names.index("gamma")
        return (np.abs(np.cos(x[..., i])) < 1e-9) | (np.abs(np.cos(x[..., j])) < 1e-9)

    def singular_reason(self) -> str:
        """Why: eq. 18 divides by cos(theta) and cos(gamma)."""
        return "the kinematics of eq. 18 divide by cos(theta) and cos(gamma), zero at |angle| = pi/2"

    def _check_initial_value(self, name: str, value: Any) -> float:
        v = finite(name, value)
        if name in ("theta", "gamma") and abs(v) >= np.pi / 2:
            raise InvalidInputError(
                f"{name}={v} rad is at or beyond the singularity |angle| = pi/2 of eq. 18; "
                "give an angle of magnitude below pi/2."
            )
        return v

    def linearize(
        self, speed: float = 0.0, omega_b: float = 0.0, omega_s: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Linearization ``(A, B)`` about the straight running of eq. 57 (eqs. 60–61).

        Parameters
        ----------
        speed : float
            Forward speed v* (m/s).
        omega_b, omega_s : float
            Flywheel spin rates (rad/s).

        Returns
        -------
        A : ndarray, shape (14, 14)
        B : ndarray, shape (14, 3)
        """
        return super().linearize(speed=speed, omega_b=omega_b, omega_s=omega_s)

    def derived_columns(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """Angle rates (eq. 19), the speed ``R phi'`` of Fig. 6(h) and the flywheel rates of Fig. 7.

        Parameters
        ----------
        x, u : ndarray
            Saved states (N, 14) and inputs (N, 3) of a run.
        """
        out = super().derived_columns(x, u)
        out["speed"] = self.params["R"] * out["phi_dot"]
        return out

    def mass_centre_velocity(self, x: np.ndarray, xdot: np.ndarray) -> np.ndarray | None:
        """Horizontal velocity of the mass centre (:func:`mass_centre_velocity`, eqs. 30, 65).

        Parameters
        ----------
        x : ndarray, shape (K, n)
            States.
        xdot : ndarray, shape (K, n)
            The states' rates ``model.rhs(x, u)``.
        """
        return mass_centre_velocity(self, x, xdot)

    def contact_point_velocity(self, x: Any) -> np.ndarray:
        """Velocity of the wheel's material contact point P in F0 (eq. 5); zero by eq. 9.

        Computed from the state independently of the kinematic equations: from
        ``v_G = (x_G', y_G', z_G')`` of eq. 19 with eq. 13 and ``omega_w x r_GP``.
        """
        xs = self._check_state(x)
        qd = self.rhs(xs)[..., 6:]
        s1, s2, _s3 = xs[..., 0], xs[..., 1], xs[..., 2]
        theta, psi = xs[..., 6], xs[..., 8]
        R = self.params["R"]
        theta_dot, x_dot, y_dot = qd[..., 0], qd[..., 3], qd[..., 4]
        z_dot = -R * np.sin(theta) * theta_dot
        # omega_w x r_GP in F2 with omega_w = (s1, s2, s3), r_GP = (0, 0, -R)
        c_f2 = np.stack([-R * s2, R * s1, np.zeros_like(s1)], axis=-1)
        cps, sps, cth, sth = np.cos(psi), np.sin(psi), np.cos(theta), np.sin(theta)
        # rotate F2 components into F0: T02^T
        e2x = np.stack([cps, sps, np.zeros_like(psi)], -1)
        e2y = np.stack([-sps * cth, cps * cth, sth], -1)
        e2z = np.stack([sps * sth, -cps * sth, cth], -1)
        cross = c_f2[..., :1] * e2x + c_f2[..., 1:2] * e2y + c_f2[..., 2:3] * e2z
        v_G = np.stack([x_dot, y_dot, z_dot], -1)
        return v_G + cross

    def geometry(self) -> Scene:
        """Viewer geometry: wheel, body and both flywheels of Fig. 1, placed by eqs. 1-4, 8, 13, 30.

        Returns
        -------
        appell.models.geometry.Scene
            See :func:`appell.models.unicycle_geometry.unicycle_scene`; sizes from this
            model's ``R``, ``h``, ``r_b`` and ``r_s``.
        """
        from appell.models.unicycle_geometry import unicycle_scene

        return unicycle_scene(self.params)


def __getattr__(name: str) -> Any:
    """``TyreUnicycle``, the slipping-contact variant (issue #14), imported on first use."""
    if name == "TyreUnicycle":
        from appell.models.tyre_unicycle import TyreUnicycle

        return TyreUnicycle
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def mass_centre_velocity(model: Model, x: np.ndarray, xdot: np.ndarray) -> np.ndarray:
    """Horizontal velocity (N, 2) in F0 of the unicycle's mass centre C, from states and rates.

    The wheel's mass ``m_w`` sits at G and the body and both flywheels
    (``m_hat = m + m_b + m_s``, eq. 65) at ``B = G + h z3`` (eq. 30), so
    ``C = G + k z3`` with ``k = m_hat h / (m_w + m_hat)``; the horizontal components of
    ``z3`` in F0 are ``(sin gamma cos psi + sin psi sin theta cos gamma,
    sin gamma sin psi - sin theta cos gamma cos psi)`` (eqs. 1-2), differentiated along
    ``(theta', gamma', psi')``. Shared by every model with the unicycle's coordinates and
    Table 1 parameters (the tyre-contact variants too).

    Parameters
    ----------
    model : Model
        A unicycle (its parameters ``m_w, m, m_b, m_s, h`` and states ``theta, gamma, psi,
        x_G, y_G``).
    x, xdot : ndarray, shape (N, n)
        States and their rates.
    """
    p = model.params
    m_hat = p["m"] + p["m_b"] + p["m_s"]
    k = m_hat * p["h"] / (p["m_w"] + m_hat)
    idx = {name: model.state_index(name) for name in ("theta", "gamma", "psi", "x_G", "y_G")}
    X = np.atleast_2d(np.asarray(x, dtype=float))
    XD = np.atleast_2d(np.asarray(xdot, dtype=float))
    th, ga, ps = X[:, idx["theta"]], X[:, idx["gamma"]], X[:, idx["psi"]]
    thd, gad, psd = XD[:, idx["theta"]], XD[:, idx["gamma"]], XD[:, idx["psi"]]
    st, ct, sg, cg, sp, cp = np.sin(th), np.cos(th), np.sin(ga), np.cos(ga), np.sin(ps), np.cos(ps)
    dex = sp * ct * cg * thd + (cg * cp - sp * st * sg) * gad + (cp * st * cg - sg * sp) * psd
    dey = -ct * cg * cp * thd + (cg * sp + st * sg * cp) * gad + (sg * cp + st * cg * sp) * psd
    return np.stack([XD[:, idx["x_G"]] + k * dex, XD[:, idx["y_G"]] + k * dey], axis=-1)


def straight_running(model: Model, speed: float, omega_b: float, omega_s: float, t: float) -> np.ndarray:
    """Eq. 57 for a model with the unicycle's state layout (further states, such as slips, zero).

    Shared by :class:`Unicycle` and the tyre-contact variant, whose first 14 states are these.

    Parameters
    ----------
    model : Model
        The model (its ``R`` and operating-point keywords).
    speed : float
        Forward speed v* (m/s).
    omega_b, omega_s : float
        Spin rates of the balancing and steering flywheels (rad/s).
    t : float
        Time at which the cyclic coordinates are evaluated (s).
    """
    from appell._validate import finite

    op = model.operating_point_values(speed=speed, omega_b=omega_b, omega_s=omega_s)
    v, wb, ws = op["speed"], op["omega_b"], op["omega_s"]
    t = finite("t", t)
    R = model.params["R"]
    x = np.zeros(model.n_states)
    x[1] = v / R
    x[4] = wb
    x[5] = ws
    x[9] = v * t
    x[11] = v / R * t
    x[12] = wb * t
    x[13] = ws * t
    return x
