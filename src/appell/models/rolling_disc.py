"""A thin uniform disc rolling without slipping: the engine's validation model.

The rolling wheel of the seed paper on its own (sections 2–3 without body and
flywheels): frames by yaw ``psi`` about z0, lean ``theta`` about x1 and spin ``phi``
about y2 (eqs. 1–2), rolling constraints eqs. 9–11, ``z = R cos(theta)`` (eq. 13),
pseudo-velocities the wheel's angular velocity in F2 (the first three of eq. 17),
inertia eq. 21 and gravity (eq. 39). The upright straight rolling at speed ``v`` is
stable exactly when ``v**2 > g R / 3`` (the classical thin-disc result).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from appell._validate import finite
from appell.models.base import Model, Parameter
from appell.models.geometry import Scene
from appell.models.protocol import MIN_RADIUS, RADIUS_REASON, FallCondition

__all__ = ["DEFAULTS", "STATE_NAMES", "RollingDisc"]

#: Default parameters (SI units).
DEFAULTS: dict[str, float] = {"m": 1.0, "R": 0.3, "g": 9.81}

#: State order: pseudo-velocities first (as eq. 54), then theta, psi, x, y, phi.
STATE_NAMES = ("sigma1", "sigma2", "sigma3", "theta", "psi", "x", "y", "phi")

_PARAMETERS = (
    Parameter("m", DEFAULTS["m"], "kg", "mass of the disc"),
    Parameter("R", DEFAULTS["R"], "m", "radius of the disc", lower=MIN_RADIUS, reason=RADIUS_REASON),
    Parameter("g", DEFAULTS["g"], "m/s^2", "gravitational acceleration"),
)


class RollingDisc(Model):
    """Thin uniform disc rolling without slipping on a horizontal plane.

    Parameters
    ----------
    **params : float
        Any of ``m R g`` (SI units); the others take their defaults
        (``m = 1 kg``, ``R = 0.3 m``, ``g = 9.81 m/s^2``).

    Notes
    -----
    The state is ``(sigma1, sigma2, sigma3, theta, psi, x, y, phi)`` where
    ``sigma = (theta', phi' + psi' sin(theta), psi' cos(theta))`` are the components
    of the disc's angular velocity in the lean frame F2 (eq. 17, first three) and
    ``(x, y)`` is the position of the centre. The model has no inputs.

    Examples
    --------
    >>> disc = RollingDisc()
    >>> disc.rhs(disc.operating_point(speed=2.0)).shape
    (8,)
    """

    name = "rolling_disc"
    parameters = _PARAMETERS
    state_names = STATE_NAMES
    input_names = ()
    sigma_names = STATE_NAMES[:3]
    state_units = ("rad/s", "rad/s", "rad/s", "rad", "rad", "m", "m", "rad")
    angle_states = ("theta", "psi", "phi")
    cyclic_coordinates = ("psi", "x", "y", "phi")
    #: the disc lies on the ground at |theta| = pi/2 (singular kinematics): stop at 80 degrees
    fall = FallCondition(("theta",), math.radians(80.0), "the disc fell over")
    operating_point_parameters = (
        Parameter("speed", 0.0, "m/s", "forward speed R sigma2", positive=False, lower=-1e4, upper=1e4),
    )
    citation = (
        "Rolling wheel of X. Cao, D. C. Bui, D. Takács, G. Orosz, Autonomous Unicycle: "
        "Modeling, Dynamics, and Control, eqs. 1-25; stability bound v^2 > g R / 3."
    )

    @classmethod
    def build(cls) -> tuple[Any, dict[str, Any]]:
        """Describe the disc with sympy.physics.mechanics and derive it.

        Returns
        -------
        tuple
            ``(AppellMethod, {parameter name: symbol})``.
        """
        import sympy as sm
        import sympy.physics.mechanics as me

        from appell.mechanics import AppellMethod

        theta, psi, x, y, phi, z = me.dynamicsymbols("theta psi x y phi z")
        sigma = me.dynamicsymbols("sigma1:4")
        psyms = {p.name: sm.Symbol(p.name, positive=True) for p in _PARAMETERS}
        m, R, g = psyms["m"], psyms["R"], psyms["g"]

        # frames of eqs. 1-2 without the pitch: yaw psi about z0, lean theta about x1
        F0 = me.ReferenceFrame("F0")
        F1 = F0.orientnew("F1", "Axis", (psi, F0.z))
        F2 = F1.orientnew("F2", "Axis", (theta, F1.x))
        disc_frame = F2.orientnew("D", "Axis", (phi, F2.y))

        origin = me.Point("O")
        origin.set_vel(F0, 0)
        G = origin.locatenew("G", x * F0.x + y * F0.y + z * F0.z)
        G.set_vel(F0, G.pos_from(origin).dt(F0))
        P = G.locatenew("P", -R * F2.z)  # eq. 8
        P.v2pt_theory(G, F0, disc_frame)  # eq. 5

        v_P = P.vel(F0)
        nonholonomic = [v_P.dot(F0.x), v_P.dot(F0.y)]  # eqs. 10-11
        w_disc = disc_frame.ang_vel_in(F0)  # eq. 7
        definitions = [w_disc.dot(axis) for axis in (F2.x, F2.y, F2.z)]

        disc = me.RigidBody(
            "disc",
            G,
            disc_frame,
            m,
            (me.inertia(F2, m * R**2 / 4, m * R**2 / 2, m * R**2 / 4), G),  # eq. 21
        )
        disc.potential_energy = m * g * G.pos_from(origin).dot(F0.z)
        method = AppellMethod(
            F0,
            [theta, psi, x, y, phi],
            sigma,
            definitions,
            [disc],
            [(G, -m * g * F0.z)],  # eq. 39
            q_dependent=[z],
            holonomic=[z - R * sm.cos(theta)],  # eq. 13
            nonholonomic=nonholonomic,
            state=[*sigma, theta, psi, x, y, phi],
        )
        return method, psyms

    @classmethod
    def _extras(cls, method: Any, to_plain: Any) -> dict[str, Any]:
        return {
            "reduced_gibbs_disc": to_plain(method.reduced_gibbs("disc")),
            "kinematic_system": to_plain(method.kinematic_system),
            "qdot_order": [str(s.func) for s in method.q],
        }

    # --------------------------------------------------------------- helpers
    @property
    def critical_speed(self) -> float:
        """Lowest speed of stable upright rolling, ``sqrt(g R / 3)`` (m/s)."""
        return float(np.sqrt(self.params["g"] * self.params["R"] / 3.0))

    def operating_point(self, speed: float = 0.0, t: float = 0.0) -> np.ndarray:
        """Upright straight rolling along x0 at ``speed`` (the disc's analogue of eq. 57).

        Parameters
        ----------
        speed : float
            Forward speed ``v = R sigma2`` (m/s); negative rolls backwards.
        t : float
            Time at which the cyclic coordinates ``x`` and ``phi`` are evaluated (s).
        """
        v = self.operating_point_values(speed=speed)["speed"]
        tt = finite("t", t)
        R = self.params["R"]
        x = np.zeros(self.n_states)
        x[1] = v / R
        x[5] = v * tt
        x[7] = v / R * tt
        return x

    def singular(self, x: np.ndarray) -> np.ndarray | bool:
        """States with the disc flat on the ground, |theta| = pi/2 (to 1e-9 in cos)."""
        return np.abs(np.cos(x[..., self.state_names.index("theta")])) < 1e-9

    def singular_reason(self) -> str:
        """Why: psi' = sigma3 / cos(theta)."""
        return "the disc lies flat (|theta| = pi/2), where psi' = sigma3 / cos(theta) is undefined"

    def linearize(self, speed: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Linearization ``(A, B)`` about upright straight rolling at ``speed``.

        Returns
        -------
        A : ndarray, shape (8, 8)
        B : ndarray, shape (8, 0)
            Empty: the disc has no inputs.
        """
        return super().linearize(speed=speed)

    def geometry(self) -> Scene:
        """Viewer geometry: the disc with a marked radius, its contact point traced.

        The disc's centre G is at ``(x, y, R cos theta)`` (eq. 13) with axes
        ``C02 Ry(phi)`` (eqs. 1-2 without the pitch); the contact point is
        ``P = G - R z2`` (eq. 8).

        Returns
        -------
        appell.models.geometry.Scene
        """
        from appell.models.geometry import Body, Cylinder, Rod, Torus, TracedPoint, frame_rotations, rotation_y

        R = self.params["R"]
        tube = max(0.05 * R, 0.004)
        disc = Body(
            "disc",
            (
                Torus("rim", radius=R - tube, tube=tube, axis="y", color="#3a3a3a"),
                Cylinder("face", radius=R - tube, length=0.04 * R, axis="y", color="#8fa9c8", opacity=0.8),
                Rod("marked radius", start=(0, 0, 0), end=(0, 0, -(R - tube)), radius=0.04 * R, color="#d81b1b"),
            ),
        )

        def centre(s: Any, p: Any) -> tuple[np.ndarray, np.ndarray]:
            _, c02, _ = frame_rotations(s["psi"], s["theta"], 0.0)
            G = np.stack([s["x"], s["y"], p["R"] * np.cos(s["theta"])], axis=-1)  # eq. 13
            return G, c02

        def pose(s: Any, p: Any) -> dict[str, tuple[np.ndarray, np.ndarray]]:
            G, c02 = centre(s, p)
            return {"disc": (G, c02 @ rotation_y(s["phi"]))}

        def contact(s: Any, p: Any) -> np.ndarray:
            G, c02 = centre(s, p)
            return G - p["R"] * c02[..., :, 2]  # eq. 8

        return Scene(
            (disc,),
            self.state_names,
            pose,
            traced=(TracedPoint("contact point P", contact),),
            caption="disc: grey rim, red marked radius",
        )
