"""The compiled rhs kernel of the tyre-contact unicycle (issue #14, item 4).

``M - pi n^T`` is not symmetric, so the kernel solves it with the dense pivoting
elimination and permutes the result into the model's state order; it must equal
``model.rhs`` (NumPy's LAPACK solve of the same generated matrices) at random states, and
the compiled fixed-step and adaptive solvers must follow their Python references on it.
"""

from __future__ import annotations

import numpy as np
import pytest

from appell.models.tyre import LinearTyre, scale_stiffness
from appell.models.tyre_unicycle import LaggedTyreUnicycle, TyreUnicycle


def _random_states(model: TyreUnicycle, rng: np.random.Generator, count: int) -> np.ndarray:
    x0 = model.initial_state(speed=5.0, theta=0.1, gamma=0.1, psi=0.1)
    X = x0 + 0.3 * rng.normal(size=(count, model.n_states))
    X[:, 6:8] = rng.uniform(-0.6, 0.6, size=(count, 2))  # theta, gamma away from pi/2
    X[:, 14:16] = rng.normal(scale=0.5, size=(count, 2))  # slipping
    return X


@pytest.mark.parametrize("factor", [1.0, 1e4])
def test_compiled_rhs_equals_model_rhs(factor):
    from appell.simulate.jit.module import model_module, model_reason

    model = TyreUnicycle(tyre=scale_stiffness(LinearTyre(mu=0.5), factor))
    assert model_reason(model) is None
    assert type(model).rhs_kernel_variant() == "dense"
    mod = model_module(model)
    rng = np.random.default_rng(14)
    X = _random_states(model, rng, 50)
    U = rng.normal(scale=2.0, size=(50, 3))
    ref = model.rhs(X, U)
    outs = np.empty_like(X)
    core = model._functions()["core_scalar"]
    sigma = [0, 1, 2, 3, 4, 5, 14, 15]
    for x, u, r, out in zip(X, U, ref, outs):
        mod.rhs(x, u, model.p, out)
        M, F, _qd = core(x, u, model.p)
        # backward stable: the kernel's sigma' solves M s = F to rounding
        s = out[sigma]
        assert np.max(np.abs(M @ s - F)) / (np.max(np.abs(M)) * np.max(np.abs(s)) + np.max(np.abs(F))) < 1e-14
        # forward (normwise): 1e-12 for the default tyre; the stiffened tyre's M - pi n^T has
        # a condition number ~1e7, and two pivoting solves then differ by ~ cond * eps
        bound = max(1e-12, 20 * np.finfo(float).eps * np.linalg.cond(M))
        assert np.max(np.abs(out - r)) / (1.0 + np.max(np.abs(r))) < bound
        # q' is not solved for: the same expressions, to an ulp (the kernels fuse multiply-adds)
        np.testing.assert_allclose(np.delete(out, sigma), np.delete(r, sigma), rtol=4e-16, atol=1e-15)
    # the parallel batch kernel of the model module uses the same rhs
    many = np.empty_like(X)
    mod.rhs_many(X, U, model.p[None, :], many)
    np.testing.assert_array_equal(many, outs)


def test_the_kernel_writes_every_state_in_the_model_order():
    from appell.mechanics.numeric import state_layout

    source = TyreUnicycle.rhs_kernel_source()
    # the layout follows from the names: [sigma1..6, v_sx, v_sy; q'] solved, slips stored last
    layout = state_layout(TyreUnicycle.state_names, TyreUnicycle.sigma_names)
    assert layout.tolist() == [0, 1, 2, 3, 4, 5, 8, 9, 10, 11, 12, 13, 14, 15, 6, 7]
    for k in range(16):
        assert f"    out[{k}] = buf[{int(layout[k])}]" in source
    assert sorted(layout.tolist()) == list(range(16))  # a permutation: nothing lost or doubled
    lagged = state_layout(LaggedTyreUnicycle.state_names, LaggedTyreUnicycle.sigma_names)
    assert lagged.tolist()[16:] == [16, 17]  # the lag rates follow the coordinates' rates


@pytest.mark.parametrize(("method", "reference"), [("rk4", "rk4-python"), ("dop853", "dop853-scipy")])
def test_compiled_solvers_follow_their_references_on_the_tyre_model(method, reference):
    from appell.analysis.stiff_limit import SET2
    from appell.control import PD
    from appell.simulate import simulate

    model = TyreUnicycle()
    x0 = model.initial_state(**SET2)
    tol = {} if method == "rk4" else {"rtol": 1e-9, "atol": 1e-11}  # rk4 refuses tolerances it would ignore
    fast = simulate(model, x0, 0.2, 1e-3, PD(), method=method, save_every=20, **tol)
    slow = simulate(model, x0, 0.2, 1e-3, PD(), method=reference, save_every=20, **tol)
    assert (fast.meta["backend"], slow.meta["backend"]) == ("compiled", reference.split("-")[1])
    np.testing.assert_allclose(fast.t, slow.t)
    bound = 1e-10 if method == "rk4" else 1e-8  # same steps / same algorithm up to rounding
    assert np.max(np.abs(fast.x - slow.x) / (1.0 + np.abs(slow.x))) < bound
