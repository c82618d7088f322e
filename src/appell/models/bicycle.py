"""The Whipple bicycle of the benchmark, through the implicit Gibbs–Appell engine.

J. P. Meijaard, J. M. Papadopoulos, A. Ruina, A. L. Schwab, *Linearized dynamics equations
for the balance and steer of a bicycle: a benchmark and review*, Proc. R. Soc. A 463 (2007)
1955–1982 (below "Meijaard 2007"). Four rigid bodies — rear wheel R, rear frame B (with
rider), front frame H (fork and handlebar), front wheel F — with knife-edge wheels rolling
without slipping on a level ground; parameters by the names of Table 1 (SI units, the
benchmark's values by default), axes as in the paper's Fig. 1: x forward, z down, y to the
right; products of inertia as printed (the inertia matrices of section 3).

Coordinates (Meijaard 2007, section 2): roll (lean) ``phi``, steer ``delta``, yaw ``psi``,
rear-frame pitch ``pitch`` (the paper's theta_B; dependent, fixed by the front wheel touching
the ground), wheel rotations ``theta_R``, ``theta_F`` and the rear contact ``x``, ``y``.
Speeds: the independent ``phi_dot``, ``delta_dot``, ``theta_R_dot`` (the pseudo-velocities)
and the dependent ``psi_dot``, ``pitch_dot``, ``theta_F_dot`` eliminated through the three
front-contact velocity constraints (two no-slip, one the velocity form of the holonomic
contact constraint). Inputs: the lean torque ``T_phi`` on the rear frame, the steer torque
``T_delta`` between rear and front frames, the rear-wheel torque ``T_R`` between rear frame
and rear wheel (Meijaard 2007, eq. 5.1's generalized forces).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from appell._validate import finite
from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.base import Model, Parameter
from appell.models.protocol import MIN_RADIUS, RADIUS_REASON, FallCondition

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.geometry import Scene

__all__ = ["BENCHMARK", "INPUT_NAMES", "STATE_NAMES", "WhippleBicycle", "canonical_matrices"]

#: Table 1 of Meijaard 2007 (SI units).
BENCHMARK: dict[str, float] = {
    "w": 1.02,
    "c": 0.08,
    "lam": math.pi / 10.0,
    "g": 9.81,
    "rR": 0.3,
    "mR": 2.0,
    "IRxx": 0.0603,
    "IRyy": 0.12,
    "xB": 0.3,
    "zB": -0.9,
    "mB": 85.0,
    "IBxx": 9.2,
    "IByy": 11.0,
    "IBzz": 2.8,
    "IBxz": 2.4,
    "xH": 0.9,
    "zH": -0.7,
    "mH": 4.0,
    "IHxx": 0.05892,
    "IHyy": 0.06,
    "IHzz": 0.00708,
    "IHxz": -0.00756,
    "rF": 0.35,
    "mF": 3.0,
    "IFxx": 0.1405,
    "IFyy": 0.28,
}

#: State order: coordinates (independent, then the dependent pitch), then independent speeds.
STATE_NAMES = (
    "phi",
    "delta",
    "psi",
    "theta_R",
    "theta_F",
    "x",
    "y",
    "pitch",
    "phi_dot",
    "delta_dot",
    "theta_R_dot",
)
#: Inputs: lean, steer and rear-wheel torques.
INPUT_NAMES = ("T_phi", "T_delta", "T_R")

_PARAMETERS = (
    Parameter("w", BENCHMARK["w"], "m", "wheel base"),
    Parameter("c", BENCHMARK["c"], "m", "trail", positive=False),
    Parameter("lam", BENCHMARK["lam"], "rad", "steer axis tilt (from vertical)", positive=False),
    Parameter("g", BENCHMARK["g"], "m/s^2", "gravitational acceleration"),
    Parameter("rR", BENCHMARK["rR"], "m", "rear wheel radius", lower=MIN_RADIUS, reason=RADIUS_REASON),
    Parameter("mR", BENCHMARK["mR"], "kg", "rear wheel mass"),
    Parameter("IRxx", BENCHMARK["IRxx"], "kg m^2", "rear wheel moment of inertia about a diameter"),
    Parameter("IRyy", BENCHMARK["IRyy"], "kg m^2", "rear wheel moment of inertia about the axle"),
    Parameter("xB", BENCHMARK["xB"], "m", "rear body mass centre, x (forward of the rear contact)", positive=False),
    Parameter("zB", BENCHMARK["zB"], "m", "rear body mass centre, z (down; negative above ground)", positive=False),
    Parameter("mB", BENCHMARK["mB"], "kg", "rear body and frame mass"),
    Parameter("IBxx", BENCHMARK["IBxx"], "kg m^2", "rear body inertia Ixx"),
    Parameter("IByy", BENCHMARK["IByy"], "kg m^2", "rear body inertia Iyy"),
    Parameter("IBzz", BENCHMARK["IBzz"], "kg m^2", "rear body inertia Izz"),
    Parameter("IBxz", BENCHMARK["IBxz"], "kg m^2", "rear body inertia Ixz (as printed)", positive=False),
    Parameter("xH", BENCHMARK["xH"], "m", "front frame mass centre, x", positive=False),
    Parameter("zH", BENCHMARK["zH"], "m", "front frame mass centre, z (down)", positive=False),
    Parameter("mH", BENCHMARK["mH"], "kg", "front frame (fork and handlebar) mass"),
    Parameter("IHxx", BENCHMARK["IHxx"], "kg m^2", "front frame inertia Ixx"),
    Parameter("IHyy", BENCHMARK["IHyy"], "kg m^2", "front frame inertia Iyy"),
    Parameter("IHzz", BENCHMARK["IHzz"], "kg m^2", "front frame inertia Izz"),
    Parameter("IHxz", BENCHMARK["IHxz"], "kg m^2", "front frame inertia Ixz (as printed)", positive=False),
    Parameter("rF", BENCHMARK["rF"], "m", "front wheel radius", lower=MIN_RADIUS, reason=RADIUS_REASON),
    Parameter("mF", BENCHMARK["mF"], "kg", "front wheel mass"),
    Parameter("IFxx", BENCHMARK["IFxx"], "kg m^2", "front wheel moment of inertia about a diameter"),
    Parameter("IFyy", BENCHMARK["IFyy"], "kg m^2", "front wheel moment of inertia about the axle"),
)

#: Largest |speed| (m/s) accepted for an operating point.
MAX_SPEED = 1.0e3


class WhippleBicycle(Model):
    """The benchmark Whipple bicycle (Meijaard 2007), derived in the implicit Gibbs–Appell form.

    Parameters
    ----------
    **params : float
        Any of Table 1's ``w c lam g rR mR IRxx IRyy xB zB mB IBxx IByy IBzz IBxz xH zH mH IHxx
        IHyy IHzz IHxz rF mF IFxx IFyy`` (SI units); the others take the benchmark's values.

    Notes
    -----
    The state is :data:`STATE_NAMES`; the configuration constraint (front contact on the ground)
    fixes ``pitch``, which :meth:`complete_configuration` solves by Newton's method. The forward
    speed is ``v = -rR theta_R_dot`` (Meijaard 2007, section 5).

    Examples
    --------
    >>> bike = WhippleBicycle()
    >>> bike.rhs(bike.operating_point(speed=5.0)).shape
    (11,)
    """

    name = "whipple"
    parameters = _PARAMETERS
    state_names = STATE_NAMES
    input_names = INPUT_NAMES
    sigma_names = ("phi_dot", "delta_dot", "theta_R_dot")
    state_units = ("rad", "rad", "rad", "rad", "rad", "m", "m", "rad", "rad/s", "rad/s", "rad/s")
    input_units = ("N m", "N m", "N m")
    angle_states = ("phi", "delta", "psi", "theta_R", "theta_F", "pitch")
    cyclic_coordinates = ("psi", "theta_R", "theta_F", "x", "y")
    #: a lean of 60 degrees: pedals and handlebar touch the ground about there, and past it the
    #: steer, no longer held by the ground, spins up and the equations turn stiff
    fall = FallCondition(("phi",), math.radians(60.0), "the bicycle fell over")
    monitored_states = ("phi", "delta")
    #: an IMU on the rear frame (or the front frame); encoders on the wheels (each relative to
    #: its frame) and on the steer (z is down: gravity along +z)
    sensor_bodies = ("rear_body", "front_frame")
    encoder_angles: ClassVar[dict[str, str]] = {"rear_wheel": "theta_R", "front_wheel": "theta_F", "steer": "delta"}
    gravity_direction = ("g", (0.0, 0.0, 1.0))
    operating_point_parameters = (
        Parameter(
            "speed", 5.0, "m/s", "forward speed v (Meijaard 2007, section 5)", positive=False, lower=-1e3, upper=1e3
        ),
    )
    derived_units: ClassVar[dict[str, str]] = {
        "speed": "m/s",
        "psi_dot": "rad/s",
        "pitch_dot": "rad/s",
        "theta_F_dot": "rad/s",
        "front_contact_height": "m",
    }
    final_outputs: ClassVar[dict[str, str]] = {"final_speed": "speed"}
    #: linear-sweep columns (Meijaard 2007, section 6): the self-stable range of the parameter set
    #: and the weave/capsize eigenvalues at each swept speed
    mode_metric_names = ("weave_speed", "capsize_speed", "weave_max_re", "capsize_re", "lean_steer_stable")
    metric_groups: ClassVar[dict[str, tuple[str, ...]]] = {
        "self_stable_range": ("weave_speed", "capsize_speed"),
    }
    citation = (
        "J. P. Meijaard, J. M. Papadopoulos, A. Ruina, A. L. Schwab, Linearized dynamics equations for the "
        "balance and steer of a bicycle: a benchmark and review, Proc. R. Soc. A 463 (2007) 1955-1982."
    )

    #: |cos(phi)| below this is a lean of pi/2: the rear wheel lies flat, and the generated
    #: front-contact geometry loses every digit (NaN from |cos(phi)| ~ 1e-8 on)
    SINGULAR_COS = 1e-6

    def singular(self, x: np.ndarray) -> np.ndarray | bool:
        """States with a wheel lying flat: lean |phi| = pi/2, or the front wheel's axle vertical.

        The front contact is the wheel's lowest point, ``rF (n_z - (n_z.e_y) e_y) /
        sqrt(1 - (n_z.e_y)^2)`` (:meth:`build`), undefined when the axle ``e_y`` is vertical;
        the rear one is undefined when the rear wheel lies flat.
        """
        phi, delta, pitch = (x[..., self.state_names.index(k)] for k in ("phi", "delta", "pitch"))
        a = pitch + self.params["lam"]
        # vertical component of the front axle E.y (frames of build: Rx(phi) Ry(pitch + lam) Rz(delta))
        axle_z = np.cos(delta) * np.sin(phi) + np.sin(delta) * np.sin(a) * np.cos(phi)
        return (np.abs(np.cos(phi)) < self.SINGULAR_COS) | (1.0 - axle_z**2 < self.SINGULAR_COS**2)

    def singular_reason(self) -> str:
        """Why: a wheel lying flat has no single contact point."""
        return (
            "a wheel lies flat (lean |phi| = pi/2, or the front axle vertical), so its contact point with "
            "the ground is not defined"
        )

    def describe_configuration_residual(self, residual: np.ndarray) -> str:
        """The front contact's height: ``f_h`` is its z coordinate (z down), in m."""
        h = float(residual[0])
        where = "above" if h < 0 else "below"
        return f"the front wheel's lowest point is {abs(h):.3g} m {where} the ground (front-contact residual {h:.3g} m)"

    def _check_parameters(self, values: Mapping[str, float]) -> None:
        for name in ("w", "rR", "rF"):
            if values[name] <= 0:
                raise InvalidParameterError(f"parameter {name}={values[name]} must be positive.")
        if not (-math.pi / 2 < values["lam"] < math.pi / 2):
            raise InvalidParameterError(
                f"parameter lam={values['lam']} rad must lie in (-pi/2, pi/2): the steer axis tilt from vertical."
            )
        # upright, the wheel centres are (0, rR) and (w, rF): closer than rR + rF the wheels overlap
        gap = math.hypot(values["w"], values["rF"] - values["rR"])
        if gap <= values["rR"] + values["rF"]:
            raise InvalidParameterError(
                f"parameter w={values['w']:g} m (wheel base) with rR={values['rR']:g} m and rF={values['rF']:g} m "
                f"puts the wheel centres {gap:.3g} m apart, less than rR + rF = {values['rR'] + values['rF']:g} m: "
                "the wheels would overlap; give w > rR + rF (the benchmark's is 1.02 m)."
            )
        # the front contact swings about the steer axis's ground point, w + c ahead of the rear
        # contact; over the admissible steer |delta| < pi/2 it stays ahead of the rear only if w + c > 0
        if values["w"] + values["c"] <= 0:
            raise InvalidParameterError(
                f"parameter c={values['c']:g} m (trail) with w={values['w']:g} m puts the steer axis's ground point "
                f"at w + c = {values['w'] + values['c']:g} m, not ahead of the rear contact: steered, the front "
                "contact would swing behind the rear one; give a trail c > -w (the benchmark's is 0.08 m)."
            )
        # z points down (Meijaard 2007, Fig. 1): a mass centre at z >= 0 is at or below the ground
        for name, body in (("zB", "rear body (rider) mass centre"), ("zH", "front frame mass centre")):
            if values[name] >= 0:
                raise InvalidParameterError(
                    f"parameter {name}={values[name]:g} m puts the {body} at or below the ground (z points "
                    f"down, the ground is z = 0); give {name} < 0 (the benchmark's is {BENCHMARK[name]:g} m)."
                )
        for body, names in (
            ("rear body", ("IBxx", "IBzz", "IBxz")),
            ("front frame", ("IHxx", "IHzz", "IHxz")),
        ):
            ixx, izz, ixz = (values[n] for n in names)
            if ixx * izz - ixz * ixz <= 0:
                raise InvalidParameterError(
                    f"the {body} inertia ({names[0]}={ixx}, {names[1]}={izz}, {names[2]}={ixz}) is not positive "
                    f"definite: need {names[0]}*{names[1]} > {names[2]}^2."
                )

    @classmethod
    def from_bicycleparameters(cls, par: Mapping[str, Any]) -> WhippleBicycle:
        """The bicycle of a BicycleParameters benchmark parameter dict.

        Parameters
        ----------
        par : mapping
            E.g. ``bicycleparameters.Bicycle("Benchmark").parameters["Benchmark"]``; values may
            be ``uncertainties`` numbers (their nominal values are used). BicycleParameters
            uses Table 1's names (``w, c, lam, g, rR, mR, IRxx, ..., IFyy``).
        """
        values: dict[str, float] = {}
        missing = []
        for p in _PARAMETERS:
            if p.name not in par:
                missing.append(p.name)
                continue
            raw = par[p.name]
            values[p.name] = float(getattr(raw, "nominal_value", raw))
        if missing:
            raise InvalidParameterError(
                f"the parameter dict lacks {', '.join(missing)}; give a BicycleParameters benchmark set "
                "(Table 1 names)."
            )
        return cls(**values)

    # --------------------------------------------------------------- mechanics
    @classmethod
    def build(cls) -> tuple[Any, dict[str, Any]]:
        """Describe the bicycle with sympy.physics.mechanics (Meijaard 2007, section 2).

        Returns
        -------
        tuple
            ``(AppellMethod, {parameter name: symbol})`` in the implicit form.
        """
        import sympy as sm
        import sympy.physics.mechanics as me

        from appell.mechanics import AppellMethod

        psyms = {p.name: sm.Symbol(p.name, real=True) for p in _PARAMETERS}
        P_ = psyms
        w, c, lam, g = P_["w"], P_["c"], P_["lam"], P_["g"]
        rR, rF = P_["rR"], P_["rF"]
        phi, delta, psi, pitch, thR, thF, x, y = me.dynamicsymbols("phi delta psi pitch theta_R theta_F x y")
        u_phi, u_delta, u_thR = me.dynamicsymbols("phi_dot delta_dot theta_R_dot")
        u_psi, u_pitch, u_thF = me.dynamicsymbols("psi_dot pitch_dot theta_F_dot")
        T_phi, T_delta, T_R = sm.symbols("T_phi T_delta T_R")

        # frames: yaw about the (downward) vertical, roll, rear-frame pitch, wheels, steer axis
        N = me.ReferenceFrame("N")
        A = N.orientnew("A", "Axis", (psi, N.z))
        B = A.orientnew("B", "Axis", (phi, A.x))
        C = B.orientnew("C", "Axis", (pitch, B.y))  # rear frame (benchmark axes when upright)
        D = C.orientnew("D", "Axis", (thR, C.y))  # rear wheel
        S = C.orientnew("S", "Axis", (lam, C.y))  # S.z: the steer axis, pointing down and forward
        E = S.orientnew("E", "Axis", (delta, S.z))  # front frame
        Ec = E.orientnew("Ec", "Axis", (-lam, E.y))  # front frame, benchmark axes at delta = 0
        F = E.orientnew("F", "Axis", (thF, E.y))  # front wheel
        rates = {
            phi.diff(): u_phi,
            delta.diff(): u_delta,
            psi.diff(): u_psi,
            pitch.diff(): u_pitch,
            thR.diff(): u_thR,
            thF.diff(): u_thF,
        }
        # angular velocities in the speeds directly (what KanesMethod's kd_eqs would give)
        A.set_ang_vel(N, u_psi * N.z)
        B.set_ang_vel(A, u_phi * A.x)
        C.set_ang_vel(B, u_pitch * B.y)
        D.set_ang_vel(C, u_thR * C.y)
        E.set_ang_vel(S, u_delta * S.z)
        F.set_ang_vel(E, u_thF * E.y)

        # points, from the rear contact P (on the ground) up the chain (Fig. 1, Table 1)
        O = me.Point("O")
        O.set_vel(N, 0)
        P = O.locatenew("P", x * N.x + y * N.y)
        Do = P.locatenew("Do", -rR * B.z)  # rear wheel centre
        Do.set_vel(N, D.ang_vel_in(N).cross(Do.pos_from(P)))  # rolling without slip at P
        sl, cl = sm.sin(lam), sm.cos(lam)
        s_x = (w + c) * cl - rR * sl  # steer axis, S.x coordinate relative to Do
        d_z = w * sl + (rR - rF) * cl  # front wheel centre, S.z coordinate relative to Do
        offset = rF * sl - c * cl  # fork offset: front wheel centre ahead of the steer axis
        Eo = Do.locatenew("Eo", s_x * S.x + d_z * S.z)
        X_E = s_x * cl + d_z * sl  # Eo relative to Do in C (benchmark) axes
        Z_E = -s_x * sl + d_z * cl
        Bo = Do.locatenew("Bo", P_["xB"] * C.x + (P_["zB"] + rR) * C.z)
        Ho = Eo.locatenew("Ho", (P_["xH"] - X_E) * Ec.x + (P_["zH"] + rR - Z_E) * Ec.z)
        Fo = Eo.locatenew("Fo", offset * E.x)
        Eo.v2pt_theory(Do, N, C)
        Bo.v2pt_theory(Do, N, C)
        Ho.v2pt_theory(Eo, N, E)
        Fo.v2pt_theory(Eo, N, E)
        # front contact: the lowest point of the front wheel (unit vector in its plane, down)
        down = N.z - N.z.dot(E.y) * E.y
        Q = Fo.locatenew("Q", rF * down / sm.sqrt(1 - N.z.dot(E.y) ** 2))
        Q.v2pt_theory(Fo, N, F)  # velocity of the wheel's material point at the contact

        rear_wheel = me.RigidBody(
            "rear_wheel", Do, D, P_["mR"], (me.inertia(C, P_["IRxx"], P_["IRyy"], P_["IRxx"]), Do)
        )
        rear_body = me.RigidBody(
            "rear_body", Bo, C, P_["mB"], (me.inertia(C, P_["IBxx"], P_["IByy"], P_["IBzz"], 0, 0, P_["IBxz"]), Bo)
        )
        front_frame = me.RigidBody(
            "front_frame",
            Ho,
            E,
            P_["mH"],
            (me.inertia(Ec, P_["IHxx"], P_["IHyy"], P_["IHzz"], 0, 0, P_["IHxz"]), Ho),
        )
        front_wheel = me.RigidBody(
            "front_wheel", Fo, F, P_["mF"], (me.inertia(E, P_["IFxx"], P_["IFyy"], P_["IFxx"]), Fo)
        )
        bodies = [rear_wheel, rear_body, front_frame, front_wheel]
        for body in bodies:  # z is down: V = -m g z
            body.potential_energy = -body.mass * g * body.masscenter.pos_from(P).dot(N.z)

        loads = [(b.masscenter, b.mass * g * N.z) for b in bodies]
        loads += [
            (C, T_phi * A.x),  # lean torque on the rear frame
            (E, T_delta * S.z),  # steer torque, rear frame on front frame ...
            (C, -T_delta * S.z),  # ... and its reaction
            (D, T_R * C.y),  # rear-wheel torque, rear frame on rear wheel ...
            (C, -T_R * C.y),  # ... and its reaction
        ]
        # rear contact kinematics: the geometric contact point moves with the wheel centre
        v_P = Do.vel(N) + rR * B.ang_vel_in(N).cross(B.z)
        kd = [
            phi.diff() - u_phi,
            delta.diff() - u_delta,
            psi.diff() - u_psi,
            thR.diff() - u_thR,
            thF.diff() - u_thF,
            x.diff() - v_P.dot(N.x).xreplace(rates),
            y.diff() - v_P.dot(N.y).xreplace(rates),
            pitch.diff() - u_pitch,
        ]
        v_Q = Q.vel(N)
        method = AppellMethod.from_speeds(
            N,
            q_ind=[phi, delta, psi, thR, thF, x, y],
            u_ind=[u_phi, u_delta, u_thR],
            kd_eqs=kd,
            bodies=bodies,
            loads=loads,
            q_dependent=[pitch],
            configuration_constraints=[Q.pos_from(P).dot(N.z)],
            u_dependent=[u_psi, u_pitch, u_thF],
            velocity_constraints=[v_Q.dot(A.x), v_Q.dot(A.y), v_Q.dot(A.z)],
            inputs=[T_phi, T_delta, T_R],
            state=[phi, delta, psi, thR, thF, x, y, pitch, u_phi, u_delta, u_thR],
            form="auto",
        )
        return method, psyms

    # --------------------------------------------------------------- helpers
    def operating_point(self, speed: float = 0.0) -> np.ndarray:
        """Upright straight run along x at forward ``speed`` (m/s), configuration completed."""
        v = self.operating_point_values(speed=speed)["speed"]
        x = np.zeros(self.n_states)
        x[self.state_index("theta_R_dot")] = -v / self.params["rR"]
        return self.complete_configuration(x)

    def initial_state(self, *args: Any, **keywords: Any) -> np.ndarray:
        """Straight run at ``speed`` with any states set by name; pitch completed by Newton.

        Parameters
        ----------
        *args, **keywords
            The operating-point keyword ``speed`` (m/s, positionally or by name) and any of
            :data:`STATE_NAMES` by name (radians for angles), e.g.
            ``initial_state(speed=5.0, phi=0.05, delta_dot=0.5)``. A given ``pitch`` is the
            starting guess of the Newton completion of the front contact constraint.

        Returns
        -------
        ndarray, shape (11,)
            The state, on the configuration manifold (:meth:`complete_configuration`).

        Raises
        ------
        InvalidInputError
            For an unknown keyword, a non-finite value, or a lean or steer angle of
            magnitude pi/2 or more (the wheel would lie flat).
        """
        # unknown keywords: one error naming the valid ones (not a TypeError of operating_point)
        self.operating_point_values(**{k: v for k, v in keywords.items() if k not in self.state_names and k != "t"})
        x = super().initial_state(*args, **{k: v for k, v in keywords.items() if k != "t"})
        return self.complete_configuration(x)

    def _check_initial_value(self, name: str, value: Any) -> float:
        v = finite(name, value)
        if name in ("phi", "delta") and abs(v) >= math.pi / 2:
            raise InvalidInputError(
                f"{name}={v} rad must have magnitude below pi/2: the wheel would lie flat; give a smaller angle."
            )
        return v

    def linearize(self, speed: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Linearization ``(A, B)`` about the upright straight run at ``speed`` (m/s).

        Exact derivatives of the nonlinear rhs (complex step), on the constraint manifold
        (the pitch folded into lean and steer, :meth:`Model.constrained_jacobian`).

        Returns
        -------
        A : ndarray, shape (11, 11)
        B : ndarray, shape (11, 3)
        """
        return self.constrained_jacobian(self.operating_point(speed), np.zeros(self.n_inputs))

    def forward_speed(self, x: Any) -> np.ndarray | float:
        """``v = -rR theta_R_dot`` (m/s)."""
        xs = self._check_state(x)
        out = -self.params["rR"] * xs[..., self.state_index("theta_R_dot")]
        return float(out) if np.ndim(out) == 0 else out

    def front_contact_height(self, x: Any) -> np.ndarray:
        """Holonomic constraint residual: height of the front contact above the ground (m)."""
        return self.configuration_residual(x)[..., 0]

    def geometry(self) -> Scene:
        """Viewer geometry: the four bodies of Meijaard 2007, Fig. 1, placed from the state.

        Returns
        -------
        appell.models.geometry.Scene
            See :func:`appell.models.bicycle_geometry.bicycle_scene`: rear wheel, rear frame
            with the rider at ``(xB, zB)``, front fork and handlebar along the steer axis, front
            wheel; both contact points traced. Sizes from this instance's parameters.
        """
        from appell.models.bicycle_geometry import bicycle_scene

        return bicycle_scene(self.params)

    def derived_columns(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """Forward speed, the dependent speeds (yaw, pitch, front wheel rates) and the contact residual.

        Parameters
        ----------
        x : ndarray
            States, shape ``(n, n_states)``, in the model's units (m, rad, m/s, rad/s).
        u : ndarray
            Inputs, shape ``(n, n_inputs)`` (N m).
        """
        return _derived_columns(self, x, u)


def _derived_columns(self: WhippleBicycle, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
    with np.errstate(all="ignore"):
        if len(x):
            w = self.dependent_speeds(np.where(np.isfinite(x), x, 0.0))
            h = self.front_contact_height(np.where(np.isfinite(x), x, 0.0))
        else:
            w = np.zeros((0, 6))
            h = np.zeros(0)
    return {
        "speed": -self.params["rR"] * x[:, self.state_index("theta_R_dot")],
        "psi_dot": w[:, 3],
        "pitch_dot": w[:, 4],
        "theta_F_dot": w[:, 5],
        "front_contact_height": h,
    }


def canonical_matrices(model: WhippleBicycle, speed: float = 1.0) -> dict[str, np.ndarray]:
    """Benchmark canonical matrices ``M, C1, K0, K2`` from the engine's linearization.

    ``M q'' + v C1 q' + (g K0 + v^2 K2) q = f`` with ``q = (phi, delta)`` (Meijaard 2007,
    eq. 5.3 and appendix A). From the linearized ``(A, B)`` at speeds 0 and ``speed``:
    ``M = (B_{qq})^-1`` (the lean/steer block of B for the torques ``T_phi, T_delta``),
    ``K(v) = -M A_{q''q}``, ``C(v) = -M A_{q''q'}``; then ``K0 = K(0) / g``,
    ``K2 = (K(v) - K(0)) / v^2`` and ``C1 = C(v) / v``.

    Parameters
    ----------
    model : WhippleBicycle
        The bicycle.
    speed : float, optional
        Forward speed of the second linearisation (m/s), nonzero.

    Returns
    -------
    dict
        ``{"M", "C1", "K0", "K2"}`` (2x2 arrays).
    """
    v = finite("speed", speed)
    if v == 0:
        raise InvalidInputError("speed must be nonzero to separate C1 and K2; give e.g. speed=1.0.")
    idx = model.state_index
    q = [idx("phi"), idx("delta")]
    qd = [idx("phi_dot"), idx("delta_dot")]
    inputs = [model.input_names.index("T_phi"), model.input_names.index("T_delta")]
    A0, B0 = model.linearize(0.0)
    Av, _ = model.linearize(v)
    M = np.linalg.inv(B0[np.ix_(qd, inputs)])
    K_0 = -M @ A0[np.ix_(qd, q)]
    K_v = -M @ Av[np.ix_(qd, q)]
    C_v = -M @ Av[np.ix_(qd, qd)]
    return {"M": M, "C1": C_v / v, "K0": K_0 / model.params["g"], "K2": (K_v - K_0) / v**2}
