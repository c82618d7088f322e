"""The rolling disc: the engine on a second, classical nonholonomic system.

A thin uniform disc (inertia m R^2/4 about diameters, m R^2/2 about its axis) rolling
without slipping is the seed paper's wheel on its own. Checks:

* its acceleration energy is eq. 26 of the paper with ``m_w -> m`` and its kinematics
  the wheel rows of eq. 19;
* upright straight rolling at speed v is stable (the tilt pair purely imaginary, all
  eigenvalues with Re <= 0) exactly when ``v > sqrt(g R / 3)``, with the closed form
  ``lambda^2 = -(12 Omega^2 - 4 g / R) / 5``, ``Omega = v / R``; from finite differences
  of the compiled rhs and from :meth:`RollingDisc.jacobian`, at several R and g;
* energy is conserved along the rhs (grad E . f = 0) and the contact point is at rest.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import sympy as sm
import sympy.physics.mechanics as me

from appell.errors import InvalidInputError, InvalidParameterError, InvalidStateError
from appell.models.rolling_disc import RollingDisc

_t = me.dynamicsymbols._t
PARAMETER_SETS = [
    {},  # defaults m = 1, R = 0.3, g = 9.81
    {"R": 0.5},
    {"R": 0.2, "g": 1.62, "m": 3.0},  # the Moon
    {"R": 1.0, "g": 3.71, "m": 0.2},  # Mars
]


def _tilt_lambda_squared(disc: RollingDisc, speed: float) -> float:
    """Closed-form lambda^2 of the tilt mode of the thin disc."""
    R, g = disc.params["R"], disc.params["g"]
    omega = speed / R
    return -(12.0 * omega**2 - 4.0 * g / R) / 5.0


def _fd_jacobian(disc: RollingDisc, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Fourth-order central differences of the compiled rhs."""
    cols = []
    for e in np.eye(len(x)):
        f = (
            -disc.rhs(x + 2 * step * e)
            + 8 * disc.rhs(x + step * e)
            - 8 * disc.rhs(x - step * e)
            + disc.rhs(x - 2 * step * e)
        ) / (12 * step)
        cols.append(f)
    return np.column_stack(cols)


def _random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    x = np.empty((n, 8))
    x[:, 0:3] = rng.uniform(-8.0, 8.0, (n, 3))
    x[:, 3] = rng.uniform(-1.3, 1.3, n)  # theta away from the singularity pi/2 of eq. 18
    x[:, 4:8] = rng.uniform(-10.0, 10.0, (n, 4))
    return x


@pytest.fixture(scope="module")
def energy_gradient() -> Any:
    """Exact grad E(x; m, R, g) from the symbolic energy, lambdified."""
    sym = RollingDisc.symbolic()
    grad = sm.Matrix([sym.energy]).jacobian(sm.Matrix(sym.state))
    return sm.lambdify([sym.state, sym.params], list(grad), modules="numpy")


# --------------------------------------------------------------------- symbolic
def test_disc_is_the_paper_wheel() -> None:
    """Eq. 26 (m_w -> m), eq. 19 wheel rows, det of eq. 18 = +-cos(theta), M = diag."""
    method, p = RollingDisc.build()
    m, R = p["m"], p["R"]
    s1, s2, s3 = method.u
    d1, d2, d3 = (s.diff(_t) for s in method.u)
    theta, psi, _, _, _ = method.q
    tt = sm.tan(theta)

    def vanishes(e: Any) -> bool:
        return sm.simplify(sm.sympify(e).replace(sm.tan, lambda a: sm.sin(a) / sm.cos(a))) == 0

    eq26 = (
        m
        * R**2
        * (
            sm.Rational(5, 8) * d1**2
            + (s3**2 * tt - 6 * s2 * s3) / 4 * d1
            + sm.Rational(3, 4) * d2**2
            + s1 * s3 * d2
            + sm.Rational(1, 8) * d3**2
            + (2 * s1 * s2 - s1 * s3 * tt) / 4 * d3
        )
    )
    assert vanishes(method.reduced_gibbs("disc") - eq26)
    expected_qdot = [
        s1,
        s3 / sm.cos(theta),
        s2 * R * sm.cos(psi) + s1 * R * sm.sin(psi) * sm.cos(theta),
        s2 * R * sm.sin(psi) - s1 * R * sm.cos(psi) * sm.cos(theta),
        s2 - s3 * tt,
    ]
    assert all(vanishes(a - b) for a, b in zip(method.qdot, expected_qdot, strict=True))
    assert vanishes(method.kinematic_determinant**2 - sm.cos(theta) ** 2)
    assert all(vanishes(e) for e in method.mass_matrix - sm.diag(5, 6, 1) * m * R**2 / 4)
    g = p["g"]
    assert vanishes(method.pseudo_forces[0] - m * g * R * sm.sin(theta))
    assert method.pseudo_forces[1] == 0 and vanishes(method.pseudo_forces[2])


# --------------------------------------------------------------------- stability
@pytest.mark.parametrize("params", PARAMETER_SETS, ids=lambda p: ",".join(p) or "defaults")
@pytest.mark.parametrize("factor", [0.3, 0.8, 0.97, 1.03, 1.5, 4.0, -2.0])
def test_upright_rolling_stability(params: dict[str, float], factor: float) -> None:
    """Stable above v_c = sqrt(g R / 3), unstable below (tilt pair from the linearization)."""
    disc = RollingDisc(**params)
    v_c = np.sqrt(disc.params["g"] * disc.params["R"] / 3.0)
    assert disc.critical_speed == pytest.approx(v_c, rel=1e-15)
    speed = factor * v_c
    x0 = disc.operating_point(speed)
    np.testing.assert_allclose(disc.rhs(x0)[:3], 0.0, atol=1e-12)  # an equilibrium

    A_exact, B = disc.linearize(speed)
    assert B.shape == (8, 0)
    A_fd = _fd_jacobian(disc, x0)
    scale = np.abs(A_exact).max()
    np.testing.assert_allclose(A_fd, A_exact, atol=1e-7 * scale, rtol=0)

    lam2 = _tilt_lambda_squared(disc, speed)
    for A, tol in ((A_exact, 1e-9), (A_fd, 1e-6)):
        eig = np.linalg.eigvals(A)
        tilt = eig[np.argsort(-np.abs(eig))[:2]]  # the only nonzero pair
        rest = eig[np.argsort(-np.abs(eig))[2:]]
        size = np.sqrt(abs(lam2))
        # the other six are the zero eigenvalues of the cyclic coordinates and sigma2
        # (Jordan chains amplify round-off, hence the loose bound)
        assert np.abs(rest).max() < 1e-3 * size, eig
        if abs(factor) > 1:  # stable: a purely imaginary tilt pair
            assert lam2 < 0
            np.testing.assert_allclose(np.sort(tilt.imag), [-size, size], rtol=tol * 100)
            assert np.abs(tilt.real).max() <= tol * size, tilt
            assert eig.real.max() <= 1e-3 * size
        else:  # unstable: a real pair +-sqrt(lambda^2)
            assert lam2 > 0
            np.testing.assert_allclose(np.sort(tilt.real), [-size, size], rtol=tol * 100)
            assert np.abs(tilt.imag).max() <= tol * size, tilt
            assert eig.real.max() > 0.5 * size

    # the lean subsystem (sigma1, sigma3, theta) alone: {0, tilt pair}, no Jordan block
    lean = [0, 2, 3]
    eig_lean = np.sort_complex(np.linalg.eigvals(A_exact[np.ix_(lean, lean)]))
    expected = np.sort_complex(np.array([0.0, np.sqrt(complex(lam2)), -np.sqrt(complex(lam2))]))
    np.testing.assert_allclose(eig_lean, expected, atol=1e-9 * np.sqrt(abs(lam2)))


def test_batched_jacobian_matches_single() -> None:
    """jacobian_batch at many states equals jacobian state by state (and has no B columns)."""
    disc = RollingDisc(R=0.25)
    x = _random_states(np.random.default_rng(8), 12)
    A, B = disc.jacobian_batch(x)
    assert A.shape == (12, 8, 8) and B.shape == (12, 8, 0)
    for i in range(len(x)):
        np.testing.assert_allclose(A[i], disc.jacobian(x[i])[0], rtol=1e-13, atol=1e-13)
        scale = np.abs(A[i]).max()
        np.testing.assert_allclose(_fd_jacobian(disc, x[i], 1e-5), A[i], atol=1e-7 * scale)
    with pytest.raises(InvalidStateError, match="shape"):
        disc.jacobian_batch(x[0])


def test_critical_speed_is_the_bifurcation() -> None:
    """lambda^2 of the tilt mode changes sign at v_c for every parameter set."""
    for params in PARAMETER_SETS:
        disc = RollingDisc(**params)
        v_c = disc.critical_speed
        for factor, sign in ((0.999, 1.0), (1.001, -1.0)):
            A, _ = disc.linearize(factor * v_c)
            lean = [0, 2, 3]
            eig = np.linalg.eigvals(A[np.ix_(lean, lean)])
            lam2 = eig[np.argmax(np.abs(eig))] ** 2
            assert np.sign(lam2.real) == sign, (params, factor, eig)
            assert abs(lam2.imag) < 1e-9 * abs(lam2)


# --------------------------------------------------------------------- invariants
@pytest.mark.parametrize("params", PARAMETER_SETS, ids=lambda p: ",".join(p) or "defaults")
def test_energy_conserved(params: dict[str, float], energy_gradient: Any) -> None:
    """dE/dt = grad E . f(x) = 0 at 60 random states (ideal rolling does no work)."""
    disc = RollingDisc(**params)
    rng = np.random.default_rng(11)
    x = _random_states(rng, 60)
    f = disc.rhs(x)
    grad = np.array([np.broadcast_to(gi, (len(x),)) for gi in energy_gradient(x.T, disc.p)]).T
    terms = grad * f
    rel = np.abs(terms.sum(axis=1)) / np.abs(terms).sum(axis=1)
    assert rel.max() <= 1e-12, rel.max()


def test_energy_value_at_operating_point() -> None:
    """E = (3/4) m v^2 + m g R upright (translation + spin m R^2/2 (v/R)^2 / 2)."""
    disc = RollingDisc(m=2.0, R=0.4, g=9.0)
    v = 1.7
    expected = 0.75 * 2.0 * v**2 + 2.0 * 9.0 * 0.4
    assert disc.energy(disc.operating_point(v)) == pytest.approx(expected, rel=1e-14)


def test_contact_point_at_rest() -> None:
    """v_P = v_G + omega x r_GP = 0 (eqs. 5, 9), from the state and the rhs."""
    disc = RollingDisc(R=0.45)
    R = disc.params["R"]
    x = _random_states(np.random.default_rng(5), 40)
    xd = disc.rhs(x)
    s1, s2, theta, psi = x[:, 0], x[:, 1], x[:, 3], x[:, 4]
    v_G = np.stack([xd[:, 5], xd[:, 6], -R * np.sin(theta) * xd[:, 3]], axis=-1)
    # omega (s1, s2, s3) in F2 cross r_GP = (0, 0, -R): (-R s2, R s1, 0) in F2
    e_x = np.stack([np.cos(psi), np.sin(psi), 0 * psi], -1)
    e_y = np.stack([-np.sin(psi) * np.cos(theta), np.cos(psi) * np.cos(theta), np.sin(theta)], -1)
    v_P = v_G + (-R * s2)[:, None] * e_x + (R * s1)[:, None] * e_y
    assert np.abs(v_P).max() <= 1e-12 * (1 + np.abs(v_G).max())


def test_operating_point_kinematics() -> None:
    """Upright rolling: x' = v, phi' = v/R, everything else at rest."""
    disc = RollingDisc()
    v = 2.5
    xd = disc.rhs(disc.operating_point(v, t=3.0))
    expected = np.zeros(8)
    expected[5] = v
    expected[7] = v / disc.params["R"]
    np.testing.assert_allclose(xd, expected, atol=1e-12)
    assert disc.operating_point(v, t=3.0)[5] == pytest.approx(3.0 * v)


# --------------------------------------------------------------------- interface
def test_interface() -> None:
    """State names, fall states, the parameter table and the empty input vector."""
    disc = RollingDisc()
    assert disc.state_names == ("sigma1", "sigma2", "sigma3", "theta", "psi", "x", "y", "phi")
    assert disc.fall is not None and disc.fall.states == ("theta",)
    assert disc.cyclic_coordinates == ("psi", "x", "y", "phi")
    assert disc.input_names == ()
    assert disc.params == {"m": 1.0, "R": 0.3, "g": 9.81}
    x = disc.operating_point(1.0)
    np.testing.assert_array_equal(disc.rhs(x), disc.rhs(x, np.zeros(0)))
    assert disc.input_power(x, np.zeros(0)) == 0.0
    batch = np.tile(x, (5, 1))
    np.testing.assert_allclose(disc.rhs(batch), np.tile(disc.rhs(x), (5, 1)), atol=1e-15)
    sym = RollingDisc.symbolic()
    assert [s.name for s in sym.state] == list(disc.state_names)
    assert "RollingDisc" in repr(RollingDisc(R=0.5)) and "R=0.5" in repr(RollingDisc(R=0.5))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"m": 0.0}, "m=0.0"),
        ({"R": -0.3}, "R=-0.3"),
        ({"g": float("nan")}, "g=nan"),
        ({"R": float("inf")}, "R=inf"),
        ({"radius": 1.0}, "'radius'"),
        ({"m": "heavy"}, "'heavy'"),
    ],
)
def test_bad_parameters(kwargs: dict[str, Any], fragment: str) -> None:
    """Invalid parameters raise InvalidParameterError naming the value."""
    with pytest.raises(InvalidParameterError) as info:
        RollingDisc(**kwargs)
    assert fragment in str(info.value)


def test_bad_states_and_inputs() -> None:
    """Wrong shapes, NaN states and a non-empty input are domain errors."""
    disc = RollingDisc()
    with pytest.raises(InvalidStateError, match=r"\(7,\)"):
        disc.rhs(np.zeros(7))
    bad = disc.operating_point(1.0)
    bad[3] = np.nan
    with pytest.raises(InvalidStateError, match="theta"):
        disc.rhs(bad)
    with pytest.raises(InvalidInputError, match=r"\(1,\)"):
        disc.rhs(disc.operating_point(1.0), [1.0])
    with pytest.raises(InvalidInputError, match="speed=nan"):
        disc.operating_point(float("nan"))
    with pytest.raises(InvalidStateError, match="one state"):
        disc.jacobian(np.zeros((2, 8)))
