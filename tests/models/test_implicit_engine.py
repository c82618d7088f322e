"""The implicit Gibbs–Appell form against the explicit one, on the rolling disc.

The thin disc of :class:`appell.models.rolling_disc.RollingDisc` (explicit form: eqs. 19, 51
formed symbolically) is written again with :meth:`AppellMethod.from_speeds` and the implicit
form: the same pseudo-velocities (the disc's angular velocity in the lean frame, eq. 17), the
centre's velocity as three dependent speeds eliminated by the three contact velocity
constraints (eqs. 10–12), and the height ``z`` kept as a coordinate with its holonomic
constraint ``z = R cos(theta)`` (eq. 13) for the Newton completion. Both must give the same
right-hand side and linearization; the explicit form of ``from_speeds`` must too.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sm
import sympy.physics.mechanics as me

from appell.errors import ModelDefinitionError
from appell.mechanics import AppellMethod
from appell.models.base import Model
from appell.models.rolling_disc import RollingDisc

PARAMS = {"m": 1.3, "R": 0.35, "g": 9.81}


def _disc(form: str) -> tuple[AppellMethod, dict[str, sm.Symbol]]:
    theta, psi, x, y, phi, z = me.dynamicsymbols("theta psi x y phi z")
    s1, s2, s3 = me.dynamicsymbols("sigma1:4")
    ux, uy, uz = me.dynamicsymbols("u_x u_y u_z")
    m, R, g = sym = sm.symbols("m R g", positive=True)
    F0 = me.ReferenceFrame("F0")
    F1 = F0.orientnew("F1", "Axis", (psi, F0.z))
    F2 = F1.orientnew("F2", "Axis", (theta, F1.x))
    D = F2.orientnew("D", "Axis", (phi, F2.y))
    O = me.Point("O")
    O.set_vel(F0, 0)
    kd = [
        theta.diff() - s1,
        psi.diff() - s3 / sm.cos(theta),
        phi.diff() - (s2 - s3 * sm.tan(theta)),
    ]
    if form == "implicit":
        G = O.locatenew("G", x * F0.x + y * F0.y + z * F0.z)
        G.set_vel(F0, ux * F0.x + uy * F0.y + uz * F0.z)
        kd += [x.diff() - ux, y.diff() - uy, z.diff() - uz]
    else:  # explicit: z eliminated by hand, x' and y' from rolling (eqs. 10-11)
        G = O.locatenew("G", x * F0.x + y * F0.y + R * sm.cos(theta) * F0.z)
        w = s1 * F2.x + s2 * F2.y + s3 * F2.z
        vG = w.cross(R * F2.z)
        G.set_vel(F0, vG)
        kd += [x.diff() - vG.dot(F0.x), y.diff() - vG.dot(F0.y)]
    P = G.locatenew("P", -R * F2.z)
    P.v2pt_theory(G, F0, D)
    disc = me.RigidBody("disc", G, D, m, (me.inertia(F2, m * R**2 / 4, m * R**2 / 2, m * R**2 / 4), G))
    disc.potential_energy = m * g * G.pos_from(O).dot(F0.z)
    common = dict(bodies=[disc], loads=[(G, -m * g * F0.z)])
    if form == "implicit":
        method = AppellMethod.from_speeds(
            F0,
            [theta, psi, x, y, phi],
            [s1, s2, s3],
            kd,
            q_dependent=[z],
            configuration_constraints=[z - R * sm.cos(theta)],
            u_dependent=[ux, uy, uz],
            velocity_constraints=[P.vel(F0).dot(F0.x), P.vel(F0).dot(F0.y), P.vel(F0).dot(F0.z)],
            form="implicit",
            **common,
        )
    else:
        method = AppellMethod.from_speeds(F0, [theta, psi, x, y, phi], [s1, s2, s3], kd, form="auto", **common)
    return method, dict(zip(("m", "R", "g"), sym))


@pytest.fixture(scope="module")
def reference() -> RollingDisc:
    return RollingDisc(**PARAMS)


def _states(rng: np.random.Generator, n: int) -> np.ndarray:
    """RollingDisc states (sigma1..3, theta, psi, x, y, phi)."""
    x = rng.uniform(-2.0, 2.0, (n, 8))
    x[:, 3] = rng.uniform(-1.0, 1.0, n)
    return x


def test_implicit_disc_matches_explicit(reference):
    method, syms = _disc("implicit")
    assert method.form == "implicit"
    params = {syms[k]: v for k, v in PARAMS.items()}
    rng = np.random.default_rng(4)
    xr = _states(rng, 10)
    # implicit state: theta psi x y phi z sigma1..3; z completed from the constraint
    xi = np.concatenate([xr[:, 3:8], np.zeros((10, 1)), xr[:, :3]], axis=1)
    xi[:, 5] = PARAMS["R"] * np.cos(xi[:, 0])
    fi = method.numeric_rhs(xi, params)
    fr = reference.rhs(xr)
    np.testing.assert_allclose(fi[:, 6:9], fr[:, :3], rtol=1e-12, atol=1e-12)  # sigma'
    np.testing.assert_allclose(fi[:, 0:5], fr[:, 3:8], rtol=1e-12, atol=1e-12)  # q'
    np.testing.assert_allclose(fi[:, 5], -PARAMS["R"] * np.sin(xi[:, 0]) * fi[:, 0], atol=1e-12)  # z'


def test_implicit_linearization_matches_explicit(reference):
    method, syms = _disc("implicit")
    params = {syms[k]: v for k, v in PARAMS.items()}
    theta, psi, x, y, phi, _z = method.q_all
    s1, s2, s3 = method.u
    point = {theta: 0.3, psi: 0.2, x: 0.1, y: -0.4, phi: 0.5, s1: 0.7, s2: 4.0, s3: -0.6}
    A, B = method.linearize(point, params)  # z completed by Newton, then folded into theta
    xr = np.array([0.7, 4.0, -0.6, 0.3, 0.2, 0.1, -0.4, 0.5])
    Ar, _ = reference.jacobian(xr)
    order_i = [6, 7, 8, 0, 1, 2, 3, 4]  # implicit indices of the reference state order
    np.testing.assert_allclose(A[np.ix_(order_i, order_i)], Ar, rtol=1e-10, atol=1e-10)
    assert np.all(A[:, 5] == 0.0) and B.shape == (9, 0)


def test_explicit_from_speeds_matches_classic(reference):
    method, syms = _disc("explicit")
    assert method.form == "explicit"
    params = {syms[k]: v for k, v in PARAMS.items()}
    rng = np.random.default_rng(9)
    xr = _states(rng, 5)
    xe = np.concatenate([xr[:, 3:8], xr[:, :3]], axis=1)  # theta psi x y phi sigma1..3
    fe = method.numeric_rhs(xe, params)
    fr = reference.rhs(xr)
    np.testing.assert_allclose(fe[:, 5:8], fr[:, :3], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fe[:, :5], fr[:, 3:8], rtol=1e-12, atol=1e-12)
    A, _ = method.linearize(dict(zip(method.state, xe[0])), params)
    Ar, _ = reference.jacobian(xr[0])
    order = [5, 6, 7, 0, 1, 2, 3, 4]
    np.testing.assert_allclose(A[np.ix_(order, order)], Ar, rtol=1e-10, atol=1e-10)


def test_form_errors():
    method, _ = _disc("explicit")
    F0 = method.frame
    with pytest.raises(ModelDefinitionError, match="from_speeds"):
        AppellMethod(F0, list(method.q), list(method.u), list(method.u), method.bodies, form="implicit")
    with pytest.raises(ModelDefinitionError, match="form="):
        AppellMethod.from_speeds(F0, list(method.q), list(method.u), [], method.bodies, form="fast")
    with pytest.raises(ModelDefinitionError, match="one coordinate rate per equation"):
        q = list(method.q)
        kd = [q[0].diff() + q[1].diff() - method.u[0]] + [qi.diff() for qi in q[1:]]
        AppellMethod.from_speeds(F0, q, list(method.u), kd, method.bodies, form="implicit")
    with pytest.raises(ModelDefinitionError, match="velocity constraints"):
        AppellMethod.from_speeds(
            F0, list(method.q), list(method.u)[:2], list(method.kdes), method.bodies, u_dependent=[method.u[2]]
        )


def test_model_state_order_is_checked():
    class Misordered(RollingDisc):
        state_names = ("theta", "sigma1", "sigma2", "sigma3", "psi", "x", "y", "phi")

    with pytest.raises(ModelDefinitionError, match="does not match the state"):
        Misordered.derive()

    class WrongSigma(RollingDisc):
        sigma_names = ("sigma2", "sigma1", "sigma3")

    with pytest.raises(ModelDefinitionError, match="sigma_names"):
        WrongSigma.derive()
    assert issubclass(Misordered, Model)


def test_speed_without_coordinate(reference):
    """A speed needs no coordinate behind it: the disc's spin angle left out (note item 8)."""
    theta, psi, x, y, z = me.dynamicsymbols("theta psi x y z")
    s1, s2, s3 = me.dynamicsymbols("sigma1:4")
    ux, uy, uz = me.dynamicsymbols("u_x u_y u_z")
    m, R, g = sm.symbols("m R g", positive=True)
    F0 = me.ReferenceFrame("F0")
    F1 = F0.orientnew("F1", "Axis", (psi, F0.z))
    F2 = F1.orientnew("F2", "Axis", (theta, F1.x))
    D = me.ReferenceFrame("D")  # not oriented: only its angular velocity is known
    D.set_ang_vel(F2, (s2 - s3 * sm.tan(theta)) * F2.y)
    O = me.Point("O")
    O.set_vel(F0, 0)
    G = O.locatenew("G", x * F0.x + y * F0.y + z * F0.z)
    G.set_vel(F0, ux * F0.x + uy * F0.y + uz * F0.z)
    P = G.locatenew("P", -R * F2.z)
    P.v2pt_theory(G, F0, D)
    disc = me.RigidBody("disc", G, D, m, (me.inertia(F2, m * R**2 / 4, m * R**2 / 2, m * R**2 / 4), G))
    method = AppellMethod.from_speeds(
        F0,
        [theta, psi, x, y],
        [s1, s2, s3],
        [theta.diff() - s1, psi.diff() - s3 / sm.cos(theta), x.diff() - ux, y.diff() - uy, z.diff() - uz],
        [disc],
        [(G, -m * g * F0.z)],
        q_dependent=[z],
        configuration_constraints=[z - R * sm.cos(theta)],
        u_dependent=[ux, uy, uz],
        velocity_constraints=[P.vel(F0).dot(F0.x), P.vel(F0).dot(F0.y), P.vel(F0).dot(F0.z)],
    )
    assert method.form == "implicit" and len(method.state) == 8
    params = {m: PARAMS["m"], R: PARAMS["R"], g: PARAMS["g"]}
    xr = _states(np.random.default_rng(1), 4)
    xi = np.concatenate([xr[:, 3:7], PARAMS["R"] * np.cos(xr[:, 3:4]), xr[:, :3]], axis=1)
    fi = method.numeric_rhs(xi, params)
    fr = reference.rhs(xr)
    np.testing.assert_allclose(fi[:, 5:8], fr[:, :3], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fi[:, 0:4], fr[:, 3:7], rtol=1e-12, atol=1e-12)


def test_implicit_members():
    method, syms = _disc("implicit")
    with pytest.raises(AttributeError, match="implicit form"):
        _ = method.mass_matrix
    assert method.free_symbols() == set(syms.values())
    assert method.input_power() == 0
    with pytest.raises(ModelDefinitionError, match="missing"):
        method.linearize(dict.fromkeys(method.state, 0.0), {})
