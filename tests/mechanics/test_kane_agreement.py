"""The Gibbs-Appell unicycle against an independent Kane's-method derivation.

``kane_unicycle.derive_kane`` builds the unicycle of the seed paper (sections 2-3) with
:class:`sympy.physics.mechanics.KanesMethod` (rolling constraints eqs. 10-11 as
nonholonomic velocity constraints); the project's ``Unicycle.rhs`` (eqs. 19, 51) must
agree with it to round-off at random states, inputs and parameters. The Kane model
itself is validated by the open-loop eigenvalues of section 4.1.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pytest
from kane_unicycle import PARAM_NAMES, TABLE_2, KaneUnicycle, derive_kane

from appell.models.unicycle import Unicycle

RTOL = 1e-10
ABS_FLOOR = 1e-9  # absolute floor on the norm of xdot in the relative error


@pytest.fixture(scope="module")
def kane() -> KaneUnicycle:
    """The Kane model, derived once per session."""
    return derive_kane()


def _random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n random states in the order of eq. 54 and inputs (eq. 55)."""
    x = np.empty((n, 14))
    x[:, 0:4] = rng.uniform(-5.0, 5.0, (n, 4))  # sigma1..sigma4
    x[:, 4:6] = rng.uniform(-50.0, 50.0, (n, 2))  # flywheel rates sigma5, sigma6
    x[:, 6:8] = rng.uniform(-1.0, 1.0, (n, 2))  # theta, gamma
    x[:, 8] = rng.uniform(-10.0, 10.0, n)  # psi
    x[:, 9:11] = rng.uniform(-100.0, 100.0, (n, 2))  # x_G, y_G
    x[:, 11:14] = rng.uniform(-10.0, 10.0, (n, 3))  # phi, alpha, beta
    u = rng.uniform(-5.0, 5.0, (n, 3))
    return x, u


def _max_rel_error(
    kane: KaneUnicycle, params: Mapping[str, float], x: np.ndarray, u: np.ndarray
) -> tuple[float, int, np.ndarray]:
    """Largest relative error of Unicycle.rhs against the Kane rhs over the rows of x."""
    model = Unicycle(**params)
    worst, worst_i, worst_diff = 0.0, -1, np.zeros(14)
    for i in range(len(x)):
        ref = kane.rhs(x[i], u[i], params)
        got = model.rhs(x[i], u[i])
        diff = got - ref
        err = float(np.linalg.norm(diff) / max(np.linalg.norm(ref), ABS_FLOOR))
        if err >= worst:
            worst, worst_i, worst_diff = err, i, diff
    return worst, worst_i, worst_diff


def test_agreement_table2(kane: KaneUnicycle) -> None:
    """Table 2 parameters, 60 random states and torques."""
    rng = np.random.default_rng(20240611)
    x, u = _random_states(rng, 60)
    worst, i, diff = _max_rel_error(kane, TABLE_2, x, u)
    assert worst <= RTOL, f"max rel. error {worst:.3e} at x={x[i]}, u={u[i]}: diff={diff}"


def test_agreement_random_parameters(kane: KaneUnicycle) -> None:
    """Each Table 2 parameter scaled by uniform(0.5, 1.5); 12 sets x 6 states."""
    rng = np.random.default_rng(7)
    for _ in range(12):
        params = {k: TABLE_2[k] * rng.uniform(0.5, 1.5) for k in PARAM_NAMES}
        # a rigid body: the triangle inequality |J_x - J_y| <= J_z holds (Unicycle refuses others)
        params["J_z"] = max(params["J_z"], 1.01 * abs(params["J_x"] - params["J_y"]))
        x, u = _random_states(rng, 6)
        worst, i, diff = _max_rel_error(kane, params, x, u)
        assert worst <= RTOL, f"max rel. error {worst:.3e} with params={params} at x={x[i]}, u={u[i]}: diff={diff}"


def test_kane_straight_running_eigenvalues(kane: KaneUnicycle) -> None:
    """Section 4.1 at v* = 5 m/s: pitch +-7.2494, tilt +-14.5776i (eq. 63)."""
    v = 5.0
    x_star = np.zeros(14)
    x_star[1] = v / TABLE_2["R"]
    u0 = np.zeros(3)

    def f(x: np.ndarray) -> np.ndarray:
        return kane.rhs(x, u0, TABLE_2)

    f0 = f(x_star)
    np.testing.assert_allclose(f0[:6], 0.0, atol=1e-12)  # equilibrium of eq. 57
    step = 1e-6
    eye = np.eye(14)
    jac = np.column_stack([(f(x_star + step * e) - f(x_star - step * e)) / (2 * step) for e in eye])
    eig = np.linalg.eigvals(jac)
    for target in (7.2494, -7.2494, 14.5776j, -14.5776j):
        closest = eig[np.argmin(np.abs(eig - target))]
        assert abs(closest - target) < 5e-5, f"no eigenvalue near {target}: {eig}"
    nonzero = eig[np.abs(eig) > 1e-3]
    assert len(nonzero) == 4, f"expected four nonzero eigenvalues (eq. 62), got {nonzero}"
