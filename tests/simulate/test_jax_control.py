"""Issue #27 item 5: the JAX backend runs what numba runs — ``Sampled`` and the path follower.

``Sampled`` keeps per-run memory in its run-time array ``g`` (its sample counter, held
command and delay line), which the JAX program carries from step to step; the path follower
loops on run-time values (its O(1) projection steps with a ``break``, the window search over
run-time bounds, the index walks of its cell lookup), which become ``lax.while_loop`` with
flags. Both agree with ``simulate_batch(..., method="rk4", save="final")`` to 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jax")

from test_jax_backend import _assert_same_runs, _shipped_models, _short_runs

from appell.errors import InvalidInputError
from appell.simulate import simulate_batch
from appell.simulate.jax_backend import simulate_batch_jax, translate_kernel


def _sampled(kind: str, model):
    """The controller of ``kind`` around ``model``'s default law (``None``: it has none)."""
    from appell.control import Sampled
    from appell.control.limits import Saturated

    law = model.default_controller()
    if law is None or model.n_inputs == 0:
        return None
    if kind == "sampled":
        return Sampled(law, rate_hz=500.0)
    if kind == "sampled-delay":
        return Sampled(law, rate_hz=500.0, delay_samples=1)
    assert kind == "sampled-saturated"
    return Sampled(Saturated(law, torque_limit=0.2), rate_hz=250.0, delay_samples=1)


def test_sampled_agrees_with_numba(unicycle):
    """``Sampled(PD(), 500 Hz, 1 sample late)`` on JAX: its memory carried per run, to 1e-12.

    The backend once refused it ("per-run memory"). The hold and the delay change the runs
    (they differ from the continuous PD by far more than rounding), and JAX follows them.
    """
    from appell.control import PD, Sampled

    rng = np.random.default_rng(4)
    X0 = np.stack([unicycle.initial_state(speed=5.0, theta=a, gamma=-a) for a in rng.uniform(-0.1, 0.1, 4)])
    gains = np.array(unicycle.pd_default_gains) * rng.uniform(0.8, 1.2, size=(4, 6))  # each run its own
    law = Sampled(PD(), rate_hz=500.0, delay_samples=1)
    ref = simulate_batch(unicycle, X0, 0.3, 1e-3, law, method="rk4", save="final", lanes=False, gains=gains)
    got = simulate_batch_jax(unicycle, X0, t_final=0.3, dt=1e-3, controller=law, gains=gains)
    assert np.all(ref.status == "finished")
    _assert_same_runs(ref, got)
    continuous = simulate_batch_jax(unicycle, X0, t_final=0.3, dt=1e-3, controller=PD(), gains=gains)
    assert np.max(np.abs(continuous.x_final - got.x_final)) > 1e-6
    # without the metrics the loop calls the law elsewhere (at each step's start): the same runs
    bare = simulate_batch_jax(unicycle, X0, t_final=0.3, dt=1e-3, controller=law, metrics=False, gains=gains)
    np.testing.assert_allclose(bare.x_final, ref.x_final, rtol=1e-12, atol=1e-12)


def test_sampled_with_an_estimator_is_refused(unicycle):
    """An estimator's kernel (the EKF draws its sensor noise with numba's generator) stays on numba."""
    from appell.control import PD, Sampled
    from appell.estimation.ekf import EstimatorKernel

    class Offset:
        def kernel(self, model, rate_hz):
            src = (
                "@njit(**_JIT)\n"
                "def estimate(t, k, x, p, g, o, u_prev, xs, lg):\n"
                "    for i in range(N_STATES):\n"
                "        xs[i] = x[i]\n"
            )
            return EstimatorKernel(src, np.zeros(1), "offset", ())

    law = Sampled(PD(), rate_hz=100.0, estimator=Offset())
    with pytest.raises(InvalidInputError, match=r"cannot run Sampled.*estimator.*random generator.*simulate_batch"):
        simulate_batch_jax(unicycle, unicycle.initial_state(5.0), t_final=0.01, dt=1e-3, controller=law)


def test_translate_kernel_run_time_loops():
    """``while`` on run-time values, ``break``/``continue`` under run-time branches, run-time ``range``
    bounds and ``int()`` of run-time values translate to the numba semantics (checked under ``vmap``:
    each run leaves its loops on its own iteration)."""
    import jax

    from appell.control.limits import PyJit

    src = (
        "@njit(**_JIT)\n"
        "def search(x, j0, j1):\n"
        "    best = 1e300\n"
        "    ja = j0\n"
        "    for jj in range(j0, j1):\n"
        "        d = (x[1] - jj) * (x[1] - jj)\n"
        "        if d < best:\n"
        "            best = d\n"
        "            ja = jj\n"
        "    return ja\n"
        "\n"
        "@njit(**_JIT)\n"
        "def k(x, out):\n"
        "    i = int(x[0])\n"
        "    while i > 0 and x[1] < i:\n"
        "        i -= 1\n"
        "    out[0] = i\n"
        "    j = 0\n"
        "    s = 0.0\n"
        "    for it in range(N):\n"
        "        if it == 1:\n"
        "            continue\n"
        "        s += x[2] * it\n"
        "        if s > 3.0:\n"
        "            out[2] = it\n"
        "            break\n"
        "        j = it\n"
        "    out[1] = j + s\n"
        "    if x[2] > 10.0:\n"
        "        out[3] = search(x, int(x[0]) - 2, int(x[0]) + 3)\n"
        "    else:\n"
        "        out[3] = -1.0\n"
    )
    plain: dict = {"np": np, "njit": PyJit(), "_JIT": {}, "N": 6}
    exec(src, plain)
    cases = np.array([[5.7, 2.5, 0.2], [3.2, 9.0, 1.0], [-2.5, 0.0, 11.0], [7.9, 6.1, 12.0], [0.0, 1.0, 0.7]])
    want = np.zeros((len(cases), 4))
    for row, x in zip(want, cases):
        plain["k"](x, row)
    with jax.enable_x64(True):
        f = translate_kernel(src, ("k",), {"k": "out"}, {"N": 6})["k"]
        got = np.asarray(jax.jit(jax.vmap(f))(cases, np.zeros((len(cases), 4))))
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0.0)  # to an FMA's rounding
    # the runs leave the loops on different iterations (out[2] = 0: no break), two of them search
    assert len(set(want[:, 0])) == 5 and set(want[:, 2]) == {0.0, 2.0, 3.0} and set(want[:, 3]) == {-1.0, 0.0, 6.0}


def test_a_run_time_loop_step_is_refused():
    """A ``range`` whose step is a run-time value has no translation: refused, naming it."""
    import jax

    src = "@njit(**_JIT)\ndef k(x, out):\n    for i in range(0, 8, int(x[0])):\n        out[0] += x[1]\n"
    with jax.enable_x64(True):
        f = jax.jit(translate_kernel(src, ("k",), {"k": "out"}, {})["k"])
        with pytest.raises(InvalidInputError, match="range step is a run-time value"):
            f(np.array([2.0, 1.0]), np.zeros(1))


def test_memory_outside_the_written_part_is_refused():
    """A kernel that changed ``g`` where the program read constants is refused after the run."""
    from appell.simulate._jax_state import check_memory

    G = np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    check_memory(G, G + np.array([0.0, 5.0, 0.0]), frozenset({1}), "Law()")  # its own memory: fine
    with pytest.raises(InvalidInputError, match=r"Law\(\) wrote its run-time array at g\[2\]"):
        check_memory(G, G + np.array([0.0, 5.0, 1.0]), frozenset({1}), "Law()")


@pytest.mark.slow
def test_motors_around_a_sampled_law_agree_with_numba(unicycle):
    """``Actuated(Sampled(PD()))``: the sampled law writes its memory through the view ``g[:o]`` the
    motors pass it (stored back into ``g`` on JAX); the motors' current limit binds."""
    from appell.actuators import Actuated, DCMotor
    from appell.control import PD, Sampled

    rng = np.random.default_rng(6)
    X0 = np.stack([unicycle.initial_state(speed=5.0, theta=a, gamma=-a) for a in rng.uniform(-0.1, 0.1, 4)])
    sampled = Sampled(PD(), rate_hz=500.0, delay_samples=1)
    weak = DCMotor(0.6, 3e-4, 0.05, 4.0, 1e-5, 24.0, 0.5)  # 0.5 A: 0.1 N m at the wheel
    law = Actuated(sampled, {"M_b": weak})
    ref = simulate_batch(unicycle, X0, 0.3, 1e-3, law, method="rk4", save="final", lanes=False)
    got = simulate_batch_jax(unicycle, X0, t_final=0.3, dt=1e-3, controller=law)
    _assert_same_runs(ref, got)
    alone = simulate_batch_jax(unicycle, X0, t_final=0.3, dt=1e-3, controller=sampled)
    assert np.max(np.abs(alone.x_final - got.x_final)) > 1e-6  # the motor changed the runs


# ---------------------------------------------------------------------------- every shipped model
@pytest.mark.slow
@pytest.mark.parametrize("kind", ["sampled", "sampled-delay", "sampled-saturated"])
@pytest.mark.parametrize("name", _shipped_models())
def test_every_shipped_model_sampled_agrees_with_numba(name, kind):
    """``Sampled`` (with and without delay, around ``Saturated``) of each shipped model's default law."""
    from appell.models.registry import create_model

    model = create_model(name)
    law = _sampled(kind, model)
    if law is None:
        pytest.skip(f"{name} has no default law to sample")
    X0 = _short_runs(model)
    ref = simulate_batch(model, X0, 0.2, 1e-3, law, method="rk4", save="final", lanes=False)
    got = simulate_batch_jax(model, X0, t_final=0.2, dt=1e-3, controller=law)
    assert np.all(ref.status == "finished"), ref.status
    _assert_same_runs(ref, got)


@pytest.mark.slow
@pytest.mark.parametrize("options", [{}, {"hold_input": True}, {"projection": "window"}], ids=str)
@pytest.mark.parametrize("name", _shipped_models())
def test_path_follower_agrees_with_numba(name, options):
    """The path follower (its default O(1) projection, a held input, the window search) over the
    ISO lane change, JAX vs numba to 1e-12 on every shipped model it binds to."""
    from appell.control.pathfollow import PathFollower, start_state
    from appell.maneuver import route
    from appell.models.registry import create_model
    from appell.motion.trim import turn_spec

    model = create_model(name)
    if model.n_inputs == 0:
        pytest.skip(f"{name} has no inputs to steer")
    rt = route("iso_lane_change")
    try:
        follower = PathFollower(rt.path, rt.speed, torque_limit=5.0, **options).bind(model)
    except InvalidInputError as exc:  # no isolated steady turns, no wheel radius: no follower
        pytest.skip(f"{name}: {exc}")
    spec = turn_spec(model)
    x0 = start_state(model, rt.path, float(rt.speed.v[0]))
    X0 = np.stack([x0, x0, x0])
    X0[1, model.state_names.index(spec.lean)] += 0.02
    X0[2, model.state_names.index(spec.heading)] += 0.05
    ref = simulate_batch(model, X0, 1.0, 1e-3, follower, method="rk4", save="final", lanes=False)
    got = simulate_batch_jax(model, X0, t_final=1.0, dt=1e-3, controller=follower)
    assert np.all(ref.status == "finished"), ref.status
    _assert_same_runs(ref, got)
