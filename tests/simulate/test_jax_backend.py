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
    """The translated pivoting elimination (non-symmetric M) and the sparse LDL^T solve give one sigma'."""
    import jax

    from appell.simulate.jit.emit import emit_rhs_dense

    cls = type(unicycle)
    n, m = unicycle.n_states, unicycle.n_inputs
    n_sigma = len(cls.sigma_names)
    consts = {"N_STATES": n, "N_INPUTS": m, "N_SIGMA": n_sigma, "N_PARAMS": len(cls.parameters)}
    dense_source = emit_rhs_dense(cls.numeric_code()["core_scalar"], n_sigma, n - n_sigma)
    rng = np.random.default_rng(11)
    with jax.enable_x64(True):
        ldlt = translate_kernel(cls.rhs_kernel_source(), ("rhs",), {"rhs": "out"}, consts)["rhs"]
        dense = jax.jit(translate_kernel(dense_source, ("rhs",), {"rhs": "out"}, consts)["rhs"])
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
    with pytest.raises(InvalidStateError, match="x0s has shape"):
        simulate_batch_jax(unicycle, np.zeros((2, 3)), t_final=0.1, dt=1e-3)
    with pytest.raises(InvalidInputError, match="compile"):
        simulate_batch_jax(unicycle, unicycle.initial_state(5.0), t_final=0.1, dt=1e-3, controller=lambda x: 0 * x[:3])
    with pytest.raises(InvalidInputError, match="whole number of steps"):
        simulate_batch_jax(unicycle, unicycle.initial_state(5.0), t_final=0.1005, dt=1e-3)


def test_saturated_agrees_with_numba(unicycle):
    """Issue #27 item 5: ``Saturated`` on JAX: its branches as selects, its layout offset a constant.

    The kernel reads the offset of its limits as ``int(g[-1])`` and slices ``g`` for the inner
    law; the backend once refused it ("branch or loop on run-time values"). Both limits bind
    here (the torque peaks at the limit in both backends) and the runs agree to 1e-12.
    """
    from appell.control import PD
    from appell.control.limits import Saturated

    X0, kw = _random_set2_runs(unicycle, seed=5, n_runs=6, tilt_deg=8.0, gain_range=(0.8, 1.2))
    limited = Saturated(PD(), torque_limit=1.5, flywheel_rate_limit=20.0)
    ref = simulate_batch(unicycle, X0, 0.5, 1e-3, limited, method="rk4", save="final", lanes=False, **kw)
    got = simulate_batch_jax(unicycle, X0, t_final=0.5, dt=1e-3, controller=limited, **kw)
    _assert_same_runs(ref, got)
    assert np.max(ref.peak_abs_u) == pytest.approx(1.5, abs=0)  # the torque limit binds
    assert np.max(got.peak_abs_u) == pytest.approx(1.5, abs=0)


@pytest.mark.slow
def test_path_follower_runs_on_jax(unicycle):
    """Issue #27 item 5: the path follower, once refused ("branch or loop on run-time values"), runs.

    Its projection steps with a ``break``, falls back to a window search over run-time bounds
    and walks its cell indices in ``while`` loops: all ``lax.while_loop`` with flags on JAX
    (tests/simulate/test_jax_control.py compares it with numba on every model and mode).
    """
    from appell.control.pathfollow import PathFollower, start_state
    from appell.maneuver import route

    rt = route("iso_lane_change")
    follower = PathFollower(rt.path, rt.speed, torque_limit=5.0).bind(unicycle)
    x0 = start_state(unicycle, rt.path, float(rt.speed.v[0]))
    ref = simulate_batch(unicycle, x0, 0.2, 1e-3, follower, method="rk4", save="final", lanes=False)
    got = simulate_batch_jax(unicycle, x0, t_final=0.2, dt=1e-3, controller=follower)
    _assert_same_runs(ref, got)


def test_missing_jax_is_a_domain_error(monkeypatch):
    """Without jax the error names the extra to install."""
    import sys

    from appell.simulate import jax_backend

    monkeypatch.setitem(sys.modules, "jax", None)
    assert not jax_backend.available()
    assert jax_backend.jax_devices() == []
    with pytest.raises(InvalidInputError, match=r"appell\[jax\]"):
        jax_backend._jax()


# ---------------------------------------------------------------------------- every shipped model
def _shipped_models() -> list[str]:
    from importlib.metadata import entry_points

    return sorted(ep.name for ep in entry_points(group="appell.models"))


def _short_runs(model, n_runs: int = 3):
    """``n_runs`` starts at 4 m/s with the model's fall angles tilted by a few degrees."""
    tilts = np.radians([0.0, 2.0, -1.5, 3.0])[:n_runs]
    return np.stack(
        [
            model.initial_state(speed=4.0, **{name: (k + 1) * a for k, name in enumerate(model.fall.states)})
            for a in tilts
        ]
    )


def _agreement_on_short_runs(name: str, t_final: float = 0.2, torque_limit: float | None = None) -> None:
    from appell.models.registry import create_model

    model = create_model(name)
    X0 = _short_runs(model)
    controller = model.default_controller()
    if torque_limit is not None:
        from appell.control.limits import Saturated

        if controller is None or model.n_inputs == 0:
            pytest.skip(f"{name} has no controller to saturate")
        controller = Saturated(controller, torque_limit=torque_limit)
    ref = simulate_batch(model, X0, t_final, 1e-3, controller, method="rk4", save="final", lanes=False)
    got = simulate_batch_jax(model, X0, t_final=t_final, dt=1e-3, controller=controller)
    assert np.all(ref.status == "finished"), ref.status
    _assert_same_runs(ref, got)
    # the derivative's slots are the model's states: the rates at the end are the model's own rhs
    u = np.zeros(model.n_inputs) if controller is None else None
    for i in range(len(X0)):
        want = model.rhs(got.x_final[i], got.u_final[i] if u is None else u)
        np.testing.assert_allclose(got.xdot_final[i], want, rtol=1e-10, atol=1e-10)


def test_tyre_model_agrees_with_numba():
    """Issue #22 item 2: the tyre-contact unicycle on JAX is its numba kernel, to 1e-12.

    Its state appends the slip speeds after eq. 54's coordinates, so its kernel writes the
    derivative in its own order; the backend once rebuilt the pivoting solve in the
    ``[sigma'; q']`` order, which put the slip-speed rates into the coordinate slots: the
    runs differed after one step and all "fell" within 0.2 s.
    """
    _agreement_on_short_runs("tyre_unicycle")


@pytest.mark.slow
def test_divergence_is_reported_as_the_numba_kernels_report_it():
    """Issue #22 item 7 on the JAX backend: a blown-up tyre run is not a fall, with its step and state.

    dt = 8 ms is too coarse for the tyre's slip (gamma jumps 165 deg in step 20); the JAX
    backend once called this run 'fell'.
    """
    from appell.control.pd import PD
    from appell.models.tyre_unicycle import TyreUnicycle

    model = TyreUnicycle()
    x0 = model.operating_point(speed=5.0)
    x0[model.state_index("theta")] = 0.05
    X0 = np.stack([x0, model.operating_point(speed=5.0)])
    ref = simulate_batch(model, X0, 1.0, 8e-3, controller=PD())
    got = simulate_batch_jax(model, X0, t_final=1.0, dt=8e-3, controller=PD())
    assert list(got.status) == list(ref.status) == ["non-finite", "finished"]
    d, r = got.meta["divergence"][0], ref.meta["divergence"][0]
    # the same rule, step and state; the blown-up value agrees to rounding amplified by the blow-up
    assert {k: v for k, v in d.items() if k != "value"} == {k: v for k, v in r.items() if k != "value"}
    assert d["value"] == pytest.approx(r["value"], rel=1e-8)
    assert got.meta["divergence"][0]["state"] == "gamma" and got.meta["divergence"][0]["step"] == 20
    assert got.meta["messages"][0] == ref.meta["messages"][0]


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n in _shipped_models() if n != "tyre_unicycle"])
def test_every_shipped_model_agrees_with_numba(name):
    """Every model of the ``appell.models`` entry points (bicycle and rolling disc included)."""
    _agreement_on_short_runs(name)


@pytest.mark.slow
@pytest.mark.parametrize("name", _shipped_models())
def test_every_shipped_model_saturated_agrees_with_numba(name):
    """Issue #27 item 5: ``Saturated`` around each shipped model's default law, JAX vs numba to 1e-12."""
    _agreement_on_short_runs(name, torque_limit=0.2)


def test_translate_kernel_branches_and_mutating_calls():
    """Branches on run-time values and functions writing their arguments translate exactly.

    The source runs as plain Python (the numba semantics) and as the jitted translation,
    at inputs that take every branch.
    """
    import jax

    from appell.control.limits import PyJit

    src = (
        "@njit(**_JIT)\n"
        "def solve2(A, b):\n"
        "    if abs(A[1, 0]) > abs(A[0, 0]):\n"
        "        for j in range(2):\n"
        "            tmp = A[0, j]\n"
        "            A[0, j] = A[1, j]\n"
        "            A[1, j] = tmp\n"
        "        tmp = b[0]\n"
        "        b[0] = b[1]\n"
        "        b[1] = tmp\n"
        "    fac = A[1, 0] / A[0, 0]\n"
        "    if fac != 0.0:\n"
        "        A[1, 1] -= fac * A[0, 1]\n"
        "        b[1] -= fac * b[0]\n"
        "    b[1] = b[1] / A[1, 1]\n"
        "    b[0] = (b[0] - A[0, 1] * b[1]) / A[0, 0]\n"
        "\n"
        "@njit(**_JIT)\n"
        "def k(x, out):\n"
        "    A = np.empty((2, 2))\n"
        "    A[0, 0] = x[0]\n"
        "    A[0, 1] = 1.0\n"
        "    A[1, 0] = x[1]\n"
        "    A[1, 1] = 3.0\n"
        "    b = np.zeros(2)\n"
        "    b[0] = 1.0\n"
        "    b[1] = x[2]\n"
        "    solve2(A, b)\n"
        "    out[0] = b[0]\n"
        "    out[1] = b[1]\n"
        "    if x[2] > 0.0 and not x[0] > 1.0:\n"
        "        out[2] = 1.0\n"
        "    elif x[2] > 0.0 or x[1] < -1.0:\n"
        "        s = 2.0\n"
        "        out[2] = s\n"
        "    else:\n"
        "        out[2] = -1.0 if x[1] > 0.0 else -2.0\n"
        "    if N > 2:\n"
        "        out[3] = A[1, 1]\n"
    )
    plain: dict = {"np": np, "njit": PyJit(), "_JIT": {}, "N": 3, "abs": abs}
    exec(src, plain)
    with jax.enable_x64(True):
        f = jax.jit(translate_kernel(src, ("k",), {"k": "out"}, {"N": 3})["k"])
        cases = [
            (2.0, 0.5, 1.0),
            (0.5, 2.0, 1.0),
            (0.5, 0.0, 1.0),
            (2.0, -3.0, -1.0),
            (2.0, 0.5, -1.0),
            (0.5, -0.5, -2.0),
        ]
        seen = set()
        for case in cases:
            x = np.array(case)
            want = np.zeros(4)
            plain["k"](x, want)
            seen.add(want[2])
            np.testing.assert_allclose(np.asarray(f(x, np.zeros(4))), want, rtol=1e-15, atol=0.0)
    assert seen == {1.0, 2.0, -1.0, -2.0}  # every branch was taken
