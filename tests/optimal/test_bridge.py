"""The CasADi bridge (issue #25, item 1): a model's equations as CasADi functions, equal to its numerics."""

from __future__ import annotations

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

from appell.errors import InvalidInputError  # noqa: E402
from appell.mechanics import _implicit_runtime as rt  # noqa: E402
from appell.models.registry import available_models, create_model  # noqa: E402
from appell.optimal import casadi_residual, casadi_rhs, interval_integrator  # noqa: E402

SHIPPED = sorted(available_models())


def _random_states(model, n=6, seed=0):
    """States scattered about the operating point (completed onto the constraint manifold)."""
    rng = np.random.default_rng(seed)
    x0 = model.operating_point()
    out = []
    for _ in range(n):
        x = x0 + 0.15 * rng.standard_normal(model.n_states)
        if model.form == "implicit":
            x = model.complete_configuration(x)
        out.append((x, 2.0 * rng.standard_normal(model.n_inputs)))
    return out


def _close(a, b, tol=1e-12):
    # 1e-12 relative to the size of the vector (the tyre models' rates reach 1e3)
    return np.max(np.abs(a - b)) <= tol * max(1.0, np.max(np.abs(a)))


def test_every_shipped_model_is_covered():
    assert {"unicycle", "rolling_disc", "whipple", "tyre_unicycle", "tyre_unicycle_mf_lag"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_casadi_rhs_agrees_with_model_rhs(name):
    model = create_model(name)
    f = casadi_rhs(model)
    assert f.name_in() == ["x", "u", "p"] and f.size1_out(0) == model.n_states
    for x, u in _random_states(model):
        expected = model.rhs(x, u)
        got = np.asarray(f(x, u, model.p)).ravel()
        assert _close(expected, got), (name, np.max(np.abs(expected - got)))


def test_parameters_enter_in_the_model_order():
    # a changed parameter changes the CasADi rhs exactly as it changes the model's
    base = create_model("unicycle")
    name = base.parameters[0].name
    changed = create_model("unicycle", **{name: 1.3 * base.params[name]})
    f = casadi_rhs(base)
    x, u = _random_states(base, n=1, seed=3)[0]
    assert _close(changed.rhs(x, u), np.asarray(f(x, u, changed.p)).ravel())
    assert not _close(base.rhs(x, u), np.asarray(f(x, u, changed.p)).ravel(), tol=1e-6)


@pytest.mark.parametrize("name", SHIPPED)
def test_residual_vanishes_on_the_motion_and_is_the_appell_equations_off_it(name):
    model = create_model(name)
    r = casadi_residual(model)
    rng = np.random.default_rng(1)
    sigma = [model.state_names.index(s) for s in model.sigma_names]
    for x, u in _random_states(model, n=3):
        xdot = model.rhs(x, u)
        assert np.max(np.abs(np.asarray(r(x, xdot, u, model.p)))) <= 1e-10 * max(1.0, np.max(np.abs(xdot)))
        # off the motion: the first rows are M (sigma' - sigma'_true), the rest q' - q'_true
        other = xdot + rng.standard_normal(model.n_states)
        got = np.asarray(r(x, other, u, model.p)).ravel()
        M = model.mass_matrix(x)
        expected_dyn = M @ (other[sigma] - xdot[sigma])
        q = [i for i in range(model.n_states) if i not in sigma]
        assert np.allclose(got[: len(sigma)], expected_dyn, rtol=1e-9, atol=1e-9)
        assert np.allclose(np.sort(got[len(sigma) :]), np.sort(other[q] - xdot[q]), atol=1e-10)


def test_implicit_residual_against_the_numeric_assembly():
    # the Whipple bicycle: M, F of appell.mechanics._implicit_runtime give the same residual
    model = create_model("whipple")
    r = casadi_residual(model)
    fn = model._implicit()
    lay = fn.layout
    rng = np.random.default_rng(2)
    for x, u in _random_states(model, n=3, seed=5):
        xdot = rng.standard_normal(model.n_states)
        M, F, qd, _ = rt._assemble(fn, x, u, model.p)
        expected = np.concatenate([M @ xdot[lay["sigma_idx"]] - F, xdot[lay["q_idx"]] - qd])
        assert np.allclose(np.asarray(r(x, xdot, u, model.p)).ravel(), expected, rtol=1e-10, atol=1e-10)


def test_interval_integrator_is_rk4_of_the_rhs(unicycle):
    F = interval_integrator(unicycle, 0.02, steps=2)
    assert F.name() == "F" and F.name_in() == ["x", "u", "p"]
    x = unicycle.initial_state(speed=5.0, theta=0.05)
    u = np.array([0.3, -0.2, 0.1])

    def rk4(x, h):
        k1 = unicycle.rhs(x, u)
        k2 = unicycle.rhs(x + 0.5 * h * k1, u)
        k3 = unicycle.rhs(x + 0.5 * h * k2, u)
        k4 = unicycle.rhs(x + h * k3, u)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    expected = rk4(rk4(x, 0.01), 0.01)
    assert np.allclose(np.asarray(F(x, u, unicycle.p)).ravel(), expected, rtol=1e-12, atol=1e-12)
    # and it is the motion: a fine scipy integration agrees to the RK4 error
    from scipy.integrate import solve_ivp

    ref = solve_ivp(lambda t, y: unicycle.rhs(y, u), (0, 0.02), x, rtol=1e-12, atol=1e-12).y[:, -1]
    assert np.max(np.abs(np.asarray(F(x, u, unicycle.p)).ravel() - ref)) < 1e-6


@pytest.mark.parametrize("dt, steps", [(0.0, 1), (-0.1, 1), (float("nan"), 1), (0.1, 0), (0.1, 1.5)])
def test_interval_integrator_refuses_bad_intervals(unicycle, dt, steps):
    with pytest.raises(InvalidInputError, match=r"dt|steps"):
        interval_integrator(unicycle, dt, steps)
