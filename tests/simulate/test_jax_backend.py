"""The JAX backend (``appell[jax]``) against the numba path: the same runs, to rounding."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jax")

from appell.errors import InvalidInputError, InvalidStateError
from appell.simulate import simulate_batch
from appell.simulate.jax_backend import simulate_batch_jax, translate_kernel

#: Agreement of the final states, relative to max(1, |x|) (the flywheel angles grow to
#: hundreds of radians, where 1e-12 absolute is below one ulp).
TOL = 1e-12


def _assert_same_runs(a, b, tol: float = TOL) -> None:
    np.testing.assert_array_equal(a.status_code, b.status_code)
    np.testing.assert_array_equal(a.n_steps, b.n_steps)
    np.testing.assert_array_equal(a.t_end, b.t_end)
    for name in ("x_final", "u_final", "xdot_final", "peak_abs_x", "peak_abs_u"):
        ref, got = getattr(a, name), getattr(b, name)
        assert ref.shape == got.shape
        if ref.size == 0:  # a model without inputs
            continue
        np.testing.assert_array_equal(np.isnan(ref), np.isnan(got))
        err = np.abs(ref - got) / np.maximum(1.0, np.abs(ref))
        assert np.nanmax(err) <= tol, f"{name}: max relative difference {np.nanmax(err):.3g}"
    for name in ("energy_abs", "energy_net"):
        ref, got = getattr(a, name), getattr(b, name)
        np.testing.assert_array_equal(np.isnan(ref), np.isnan(got))
        if not np.all(np.isnan(ref)):
            err = np.abs(ref - got) / np.maximum(1.0, np.abs(ref))
            assert np.nanmax(err) <= tol, f"{name}: max relative difference {np.nanmax(err):.3g}"


def _random_set2_runs(unicycle, seed: int, n_runs: int, tilt_deg: float, gain_range: tuple[float, float]):
    rng = np.random.default_rng(seed)
    tilt = np.radians(rng.uniform(-tilt_deg, tilt_deg, size=(n_runs, 3)))  # set 2 is 8 deg each
    X0 = np.stack([unicycle.initial_state(speed=5.0, theta=a, gamma=b, psi=c) for a, b, c in tilt])
    gains = np.array(unicycle.pd_default_gains) * rng.uniform(*gain_range, size=(n_runs, 6))
    params = unicycle.p * rng.uniform(0.9, 1.1, size=(n_runs, len(unicycle.p)))
    return X0, {"params": params, "gains": gains}


@pytest.mark.slow
def test_agrees_with_numba_on_100_random_runs(unicycle):
    """Issue #15: 100 random runs around Table 3 set 2 (angles, gains, parameters) agree to 1e-12.

    The per-run kernels (libm trigonometry) are the reference; the lane kernels' vectorizable
    sin/cos differ by an ulp. Both compilers fuse multiplies and adds into FMAs, each where it
    chooses, so the two programs round differently: agreement is to rounding, not bit for bit.
    """
    X0, kw = _random_set2_runs(unicycle, 20261216, 100, 12.0, (0.5, 1.5))
    ref = simulate_batch(unicycle, X0, 2.0, 1e-3, method="rk4", save="final", lanes=False, **kw)
    got = simulate_batch_jax(unicycle, X0, t_final=2.0, dt=1e-3, **kw)
    assert np.all(ref.status == "finished")
    _assert_same_runs(ref, got)
    assert got.meta["backend"] == "jax" and got.meta["method"] == "rk4"


@pytest.mark.slow
def test_falling_runs_fall_on_the_same_step(unicycle):
    """Runs that fall (up to 30 deg, weak gains) end with the same status on the same step.

    Their final state is taken while the unicycle tumbles, where a rounding difference grows by
    orders of magnitude within the 2 s: the runs that finish agree to 1e-12, the fallen ones to 1e-8.
    """
    X0, kw = _random_set2_runs(unicycle, 20260315, 100, 30.0, (0.2, 1.5))
    ref = simulate_batch(unicycle, X0, 2.0, 1e-3, method="rk4", save="final", lanes=False, **kw)
    got = simulate_batch_jax(unicycle, X0, t_final=2.0, dt=1e-3, **kw)
    fell = ref.status == "fell"
    assert 5 <= int(np.sum(fell)) <= 95, f"the sample should hold both outcomes; {int(np.sum(fell))} fell"
    assert list(got.status) == list(ref.status)
    np.testing.assert_array_equal(ref.n_steps, got.n_steps)
    np.testing.assert_array_equal(ref.t_end, got.t_end)
    err = np.abs(ref.x_final - got.x_final) / np.maximum(1.0, np.abs(ref.x_final))
    assert np.max(err[~fell]) <= TOL
    assert np.max(err[fell]) <= 1e-8


@pytest.mark.slow
def test_state_feedback_agrees(unicycle):
    """An LQR full-state feedback (StateFeedback kernel with loops and += stores)."""
    from appell.control.design import lqr_full_state

    sf = lqr_full_state(unicycle, speed=5.0).controller
    rng = np.random.default_rng(7)
    X0 = np.stack([unicycle.initial_state(speed=5.0, theta=t, gamma=-t) for t in rng.uniform(-0.2, 0.2, 12)])
    ref = simulate_batch(unicycle, X0, 1.0, 1e-3, controller=sf, lanes=False)
    got = simulate_batch_jax(unicycle, X0, t_final=1.0, dt=1e-3, controller=sf)
    assert np.all(ref.status == "finished")
    _assert_same_runs(ref, got)
    # the translated kernel is the law itself: u_final = u* - K (x - x*) from NumPy
    np.testing.assert_allclose(got.u_final, sf(got.x_final), rtol=1e-12, atol=1e-12)


@pytest.mark.slow
def test_generic_model_rolling_disc():
    """The backend knows no model by name: the rolling disc (open loop) agrees too."""
    from appell.models.registry import create_model

    disc = create_model("rolling_disc")
    rng = np.random.default_rng(3)
    X0 = np.tile(disc.initial_state(speed=3.0), (10, 1))
    X0[:, disc.state_names.index("theta")] += rng.uniform(-0.4, 0.4, 10)
    ref = simulate_batch(disc, X0, 1.5, 1e-3, controller=None, lanes=False)
    got = simulate_batch_jax(disc, X0, t_final=1.5, dt=1e-3, controller=None)
    _assert_same_runs(ref, got)


def test_dense_elimination_matches_ldlt(unicycle):
    """The pivoting elimination (non-symmetric M) and the sparse LDL^T solve give one sigma'."""
    import jax

    from appell.simulate.jax_backend import _dense_rhs

    cls = type(unicycle)
    n, m = unicycle.n_states, unicycle.n_inputs
    consts = {"N_STATES": n, "N_INPUTS": m, "N_SIGMA": len(cls.sigma_names), "N_PARAMS": len(cls.parameters)}
    rng = np.random.default_rng(11)
    with jax.enable_x64(True):
        ldlt = translate_kernel(cls.rhs_kernel_source(), ("rhs",), {"rhs": "out"}, consts)["rhs"]
        dense = _dense_rhs(cls, consts)
        for _ in range(5):
            x = unicycle.initial_state(speed=rng.uniform(0, 5), theta=rng.uniform(-1, 1), gamma=rng.uniform(-1, 1))
            x[:6] += rng.normal(size=6)
            u = rng.normal(size=m)
            args = [jax.numpy.asarray(v) for v in (x, u, unicycle.p, np.zeros(n))]
            a = np.asarray(ldlt(*args))
            b = np.asarray(dense(*args))
            np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-12)
            np.testing.assert_allclose(a, unicycle.rhs(x, u), rtol=1e-11, atol=1e-12)


def test_translate_kernel_stores():
    """In-place stores, augmented stores and constant loops become functional updates."""
    import jax

    src = (
        "@njit(**_JIT)\n"
        "def k(x, out):\n"
        '    """doc"""\n'
        "    for i in range(N):\n"
        "        out[i] = 2.0 * x[i]\n"
        "        out[i] += sin(x[i])\n"
        "    s = 0.0\n"
        "    for i in range(N):\n"
        "        s += x[i]\n"
        "    out[N] = s\n"
    )
    with jax.enable_x64(True):
        f = jax.jit(translate_kernel(src, ("k",), {"k": "out"}, {"N": 3})["k"])
        x = np.array([0.1, -0.7, 2.0])
        got = np.asarray(f(x, np.zeros(4)))
    np.testing.assert_allclose(got, np.r_[2 * x + np.sin(x), x.sum()], rtol=1e-15)


def test_x64_is_scoped(unicycle):
    """The float64 setting does not leak into the user's JAX session."""
    import jax

    before = bool(jax.config.jax_enable_x64)
    X0 = unicycle.initial_state(speed=5.0, theta=0.1)
    res = simulate_batch_jax(unicycle, X0, t_final=0.01, dt=1e-3)
    assert res.x_final.dtype == np.float64
    assert bool(jax.config.jax_enable_x64) == before


def test_refusals(unicycle):
    """Bad input raises the domain errors, naming what is wrong."""
    from appell.models.registry import create_model

    with pytest.raises(InvalidStateError, match="x0s has shape"):
        simulate_batch_jax(unicycle, np.zeros((2, 3)), t_final=0.1, dt=1e-3)
    with pytest.raises(InvalidInputError, match="compile"):
        simulate_batch_jax(unicycle, unicycle.initial_state(5.0), t_final=0.1, dt=1e-3, controller=lambda x: 0 * x[:3])
    with pytest.raises(InvalidInputError, match="whole number of steps"):
        simulate_batch_jax(unicycle, unicycle.initial_state(5.0), t_final=0.1005, dt=1e-3)
    bike = create_model("whipple")
    with pytest.raises(InvalidInputError, match="implicit model"):
        simulate_batch_jax(bike, bike.initial_state(speed=5.0), t_final=0.01, dt=1e-3)


def test_refuses_branching_kernels(unicycle):
    """A controller kernel that branches on run-time values (torque limits) is refused by name."""
    from appell.control import PD
    from appell.control.limits import Saturated

    limited = Saturated(PD(), torque_limit=1.0)
    with pytest.raises(InvalidInputError, match="branch or loop on run-time values"):
        simulate_batch_jax(unicycle, unicycle.initial_state(5.0), t_final=0.01, dt=1e-3, controller=limited)


def test_missing_jax_is_a_domain_error(monkeypatch):
    """Without jax the error names the extra to install."""
    import sys

    from appell.simulate import jax_backend

    monkeypatch.setitem(sys.modules, "jax", None)
    assert not jax_backend.available()
    assert jax_backend.jax_devices() == []
    with pytest.raises(InvalidInputError, match=r"appell\[jax\]"):
        jax_backend._jax()
