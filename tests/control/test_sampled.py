"""Sampled-data control (issue #24, item 1): the compiled sample-and-hold loop, its memory and its log."""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.control import PD, Sampled
from appell.control.sampled import EstimatorKernel, step_for_rate
from appell.errors import InvalidInputError
from appell.simulate import simulate, simulate_batch


def _x0(model):
    return model.initial_state(speed=5.0, theta=math.radians(8.0), gamma=math.radians(8.0), psi=math.radians(8.0))


def _reference_run(model, law, x0, t_final, dt, rate_hz, delay):
    """The sampled loop written out independently: RK4 with the command of sample k - delay held."""
    rhs = model._rhs_unchecked
    per_sample = round(1.0 / (rate_hz * dt))
    n_steps = round(t_final / dt)
    x = np.array(x0, dtype=float)
    queue = [np.zeros(model.n_inputs)] * delay  # commands computed but not yet applied
    xs, us = [x.copy()], []
    held = np.zeros(model.n_inputs)
    for step in range(n_steps):
        if step % per_sample == 0:
            queue.append(np.asarray(law(x), dtype=float))
            held = queue.pop(0)
        us.append(held.copy())
        k1 = rhs(x, held)
        k2 = rhs(x + 0.5 * dt * k1, held)
        k3 = rhs(x + 0.5 * dt * k2, held)
        k4 = rhs(x + dt * k3, held)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x.copy())
    return np.array(xs), np.array(us)


@pytest.mark.parametrize(("rate", "delay", "dt"), [(250.0, 0, 1e-3), (1000.0, 2, 2.5e-4)])
def test_compiled_loop_matches_an_independent_sample_and_hold(unicycle, rate, delay, dt):
    law = PD().bind(unicycle)
    x0 = _x0(unicycle)
    sol = simulate(unicycle, x0, 0.25, dt, controller=Sampled(PD(), rate, delay))
    assert sol.meta["backend"] == "compiled"
    xs, us = _reference_run(unicycle, law, x0, 0.25, dt, rate, delay)
    np.testing.assert_allclose(sol.x, xs, rtol=1e-9, atol=1e-10)
    # the saved input at a step start is the command held over that step
    np.testing.assert_allclose(sol.u[:-1], us, rtol=1e-9, atol=1e-12)
    # a delayed loop applies nothing until the first command arrives
    first = delay * 4
    assert np.all(sol.u[:first] == 0.0)
    assert np.all(np.abs(sol.u[first]) > 0)


def test_command_is_held_between_samples_and_logged(unicycle):
    sol = simulate(unicycle, _x0(unicycle), 0.2, 1e-3, controller=Sampled(PD(), 100.0, 1))
    cmd = sol["M_b_cmd"]
    # ten steps per sample: the command changes only at t_k = k / 100
    changes = np.flatnonzero(np.diff(cmd) != 0.0) + 1
    assert len(changes) > 5
    np.testing.assert_allclose(sol.t[changes] * 100.0, np.round(sol.t[changes] * 100.0), atol=1e-9)
    np.testing.assert_array_equal(cmd, sol["M_b"])  # without motors the held command is the applied input
    assert "theta_est" not in sol.meta["derived"]  # no estimator: no estimate columns
    # the command of sample k is the law on the state at t_{k-1} (one sample late)
    law = PD().bind(unicycle)
    k = 7
    i_prev, i_now = round((k - 1) * 10), round(k * 10)
    np.testing.assert_allclose(sol.u[i_now], law(sol.x[i_prev]), rtol=1e-12)


def test_sampling_changes_the_run_and_a_slow_loop_falls(unicycle):
    x0 = _x0(unicycle)
    fast = simulate(unicycle, x0, 4.0, 1e-3, controller=Sampled(PD(), 1000.0))
    cont = simulate(unicycle, x0, 4.0, 1e-3, controller=PD())
    slow = simulate(unicycle, x0, 4.0, 1e-3, controller=Sampled(PD(), 100.0))
    assert fast.status == cont.status == "finished"
    i = unicycle.state_names.index("theta")
    # 1 kHz is close to continuous, not equal (the hold is a half-sample lag)
    gap = np.max(np.abs(fast.x[:, i] - cont.x[:, i]))
    assert 0.0 < gap < 2e-3
    assert slow.status != "finished" or np.max(np.abs(slow.u)) > 100.0


def test_batch_runs_each_keep_their_own_memory(unicycle):
    x0 = _x0(unicycle)
    c = Sampled(PD(), 250.0, 1)
    gains = np.array([[15, 15, 30, 15, 15, 15], [15, 15, 40, 15, 15, 15], [10, 15, 30, 15, 15, 12.0]])
    res = simulate_batch(unicycle, np.stack([x0] * 3), 1.0, 1e-3, controller=c, gains=gains, save="all")
    assert res.meta["kernel"] == "per-run"
    for i, row in enumerate(gains):
        one = simulate(unicycle, x0, 1.0, 1e-3, controller=Sampled(PD(*row), 250.0, 1))
        k = int(res.n_saved[i])
        # the single run's loop is C, the batch's numba: the same arithmetic to rounding (the
        # compilers contract multiply-adds differently), which the flywheels' rates carry to 1e-11
        np.testing.assert_allclose(res.x[i, :k], one.x, rtol=1e-10, atol=1e-10)
    with pytest.raises(InvalidInputError, match="lane kernels"):
        simulate_batch(unicycle, np.stack([x0] * 8), 0.1, 1e-3, controller=c, lanes=True)
    # a final-state batch of 8 (the lanes' default) falls back to the per-run kernel
    eight = simulate_batch(unicycle, np.stack([x0] * 8), 0.1, 1e-3, controller=c)
    assert eight.meta["kernel"] == "per-run" and np.all(eight.status == "finished")
    assert "memory" in eight.meta["lanes_reason"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"method": "rk4-python"}, "compiled loop"),
        ({"method": "dop853"}, "fixed-step"),
        ({"rate": 300.0}, r"dt=0.001 s does not divide .* use dt=0.0008333333333"),
    ],
)
def test_runs_the_loop_cannot_take_are_refused(unicycle, kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        simulate(
            unicycle, _x0(unicycle), 0.1, 1e-3, controller=Sampled(PD(), kwargs.get("rate", 500.0)),
            method=kwargs.get("method", "rk4"),
        )  # fmt: skip


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((0.0,), "positive finite"),
        ((math.inf,), "positive finite"),
        ((math.nan,), "positive finite"),
        (("500",), "not a number"),
        ((True,), "not a number"),
        ((500.0, -1), "negative"),
        ((500.0, 1.5), "not an integer"),
    ],
)
def test_bad_rates_and_delays_are_refused(args, match):
    with pytest.raises(InvalidInputError, match=match):
        Sampled(PD(), *args)


def test_nesting_and_python_laws_are_refused(unicycle):
    with pytest.raises(InvalidInputError, match="one Sampled"):
        Sampled(Sampled(PD(), 100.0), 100.0)
    from appell.control import PythonLaw

    with pytest.raises(InvalidInputError, match="compiled only"):
        simulate(unicycle, _x0(unicycle), 0.1, 1e-3, controller=Sampled(PythonLaw(lambda x: np.zeros(3)), 100.0))


def test_step_for_rate_divides_the_period():
    assert step_for_rate(500.0) == pytest.approx(1e-3)
    assert step_for_rate(300.0) == pytest.approx(1 / 1200)
    assert step_for_rate(2000.0) == pytest.approx(5e-4)
    for rate in (123.0, 777.0, 45.0):
        dt = step_for_rate(rate)
        assert dt <= 1e-3 and abs(1 / (rate * dt) - round(1 / (rate * dt))) < 1e-9


class _OffsetEstimator:
    """A stand-in estimator: the law sees the true state plus a fixed offset; it logs the true lean."""

    def __init__(self, offset: float) -> None:
        self.offset = offset

    def kernel(self, model, rate_hz):
        i = model.state_names.index("theta")
        src = f"""
@njit(**_JIT)
def estimate(t, k, x, p, g, o, u_prev, xs, lg):
    for i in range(N_STATES):
        xs[i] = x[i]
    xs[{i}] = x[{i}] + g[o]
    g[o + 1] = g[o + 1] + 1.0  # the estimator's own memory: samples seen
    if lg >= 0:
        g[lg] = x[{i}]
        g[lg + 1] = u_prev[1]
"""
        return EstimatorKernel(src, np.array([self.offset, 0.0]), "offset", ("lean_true", "M_b_prev"))


def test_an_estimator_is_called_per_sample_and_its_log_becomes_columns(unicycle):
    c = Sampled(PD(), 100.0, 0, estimator=_OffsetEstimator(0.01))
    sol = simulate(unicycle, _x0(unicycle), 0.3, 1e-3, controller=c)
    np.testing.assert_allclose(sol["theta_est"], sol["lean_true"] + 0.01, rtol=0, atol=1e-15)
    # at the samples the logged lean is the true one
    on_sample = np.isclose(sol.t * 100.0, np.round(sol.t * 100.0))
    np.testing.assert_allclose(sol["lean_true"][on_sample], sol["theta"][on_sample], rtol=1e-14)
    # the law saw the estimate: its command is the PD law on it
    law = PD().bind(unicycle)
    j = np.flatnonzero(on_sample)[5]
    xs = sol.x[j].copy()
    xs[unicycle.state_names.index("theta")] += 0.01
    np.testing.assert_allclose(sol.u[j], law(xs), rtol=1e-12)
    # u_prev is the command held over the previous interval
    np.testing.assert_allclose(sol["M_b_prev"][j], sol["M_b"][j - 1], rtol=1e-14)


def test_a_sampling_section_wraps_the_law_and_picks_a_step():
    from appell.scenario import Scenario

    data = {
        "operating_point": {"speed": 5.0},
        "initial": {"theta_deg": 8.0},
        "solver": {"t_final": 0.3},
        "sampling": {"rate_hz": 300.0, "delay_samples": 1},
    }
    sc = Scenario.model_validate(data)
    assert sc.solver.dt == pytest.approx(1 / 1200)  # the largest step <= 1 ms dividing 1/300 s
    model, x0, controller = sc.build()
    assert isinstance(controller, Sampled)
    assert (controller.rate_hz, controller.delay_samples) == (300.0, 1)
    sol = sc.run()
    direct = simulate(model, x0, 0.3, 1 / 1200, controller=Sampled(PD(), 300.0, 1))
    np.testing.assert_array_equal(sol.x, direct.x)
    np.testing.assert_array_equal(sol["M_w_cmd"], direct["M_w_cmd"])
    # with [limits] the saturation sits inside the sampled loop (law -> Saturated -> Sampled)
    limited = Scenario.model_validate({**data, "limits": {"torque_Nm": 0.5}})
    c = limited.build()[2]
    assert type(c.inner).__name__ == "Saturated"
    assert np.max(np.abs(limited.run().u)) <= 0.5


def test_the_loop_counts_no_references_around_an_allocation_free_law_and_estimator(unicycle):
    """Sampled PD (with the EKF too), Saturated and motors compile without numba's counting; a stand-in keeps it."""
    from appell.actuators import Actuated, DCMotor
    from appell.control.limits import Saturated
    from appell.estimation import EKF
    from appell.simulate.jit.module import model_module
    from appell.simulate.runner import run_module_of
    from appell.simulate.solvers import RK4

    assert model_module(unicycle).RHS_ALLOCATION_FREE is True
    cases = {
        "pd": (Sampled(PD(), 500.0, 1), False),
        "ekf": (Sampled(PD(), 500.0, 1, estimator=EKF(unicycle)), False),
        "own estimator": (Sampled(PD(), 500.0, 1, estimator=_OffsetEstimator(0.01)), True),  # no flag: counted
        "saturated": (Saturated(PD(), torque_limit=5.0), False),
        "motors on the ekf": (
            Actuated(
                Sampled(PD(), 500.0, 1, estimator=EKF(unicycle)),
                {"M_b": DCMotor(0.2, 1e-4, 0.05, 5.0, 1e-5, 96.0, 40.0)},
            ),
            False,
        ),
    }
    for name, (law, counted) in cases.items():
        mod = run_module_of(unicycle, RK4(), law.bind(unicycle))
        nrt = mod.control.targetoptions.get("_nrt", True)
        assert nrt is counted, name
    # the EKF declares it: its workspace is the last entry of its block
    assert EKF(unicycle).kernel(unicycle, 500.0).allocation_free


def test_the_log_columns_are_gathered_when_read_and_equal_the_zero_order_hold(unicycle, monkeypatch):
    """A run's log columns cost nothing until read (a study reads a few of ~30); read, they are the
    sample at or before each save time, as an eager gather gives them."""
    from appell.simulate import solution as solution_module

    c = Sampled(PD(), 100.0, 0, estimator=_OffsetEstimator(0.01)).bind(unicycle)
    assert c.bind(unicycle) is c  # a run binds its controller again: nothing is rebuilt
    reads: list[str] = []
    real = solution_module.GatheredColumns.__getitem__
    monkeypatch.setattr(solution_module.GatheredColumns, "__getitem__", lambda s, k: reads.append(k) or real(s, k))
    sol = simulate(unicycle, _x0(unicycle), 0.3, 1e-3, controller=c)
    assert reads == []  # the run and its summary gathered none
    assert "theta_est" in sol.meta["derived"] and reads == []
    row = c.logging_gains(0.3)
    assert len(row) == len(c.kernel().gains) + c._log_width() * c.log_rows(0.3)  # the log's room, zeroed
    theta = sol["theta_est"]
    assert reads == ["theta_est"]
    # against the hold computed here: the sample k = floor(t * rate) of the true lean, plus the offset
    k = np.floor(sol.t * 100.0 + 1e-6).astype(int)
    samples = sol["theta"][np.searchsorted(sol.t, k / 100.0 - 1e-12)]
    np.testing.assert_allclose(theta, samples + 0.01, rtol=0, atol=1e-15)
    assert sol["theta_est"] is theta  # gathered once


def test_a_wrappers_row_is_allocated_with_the_log_and_equals_the_concatenation(unicycle):
    from appell.actuators import Actuated, DCMotor

    motor = DCMotor(0.6, 3e-4, 0.05, 4.0, 1e-5, 48.0, 50.0)
    law = Actuated(Sampled(PD(), 500.0, 1), {"M_b": motor}).bind(unicycle)
    row = law.inner.logging_gains(2.0)
    joined = np.concatenate([row, law._tail(), [float(len(row))]])
    np.testing.assert_array_equal(law.logging_gains(2.0), joined)
    assert law.bind(unicycle) is law
