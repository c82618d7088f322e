"""Nonlinear simulation (section 4.3): RK4 order, adaptive agreement, energy, Table 3, falls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.control import PD
from appell.errors import InvalidInputError, InvalidStateError
from appell.simulate import Solution, simulate

DEG = math.pi / 180
TABLE_3 = {1: (1.0, 1.0, 1.0), 2: (8.0, 8.0, 8.0), 3: (15.0, 15.0, 15.0)}


def test_api_as_written(unicycle):
    x0 = unicycle.initial_state(speed=5.0, theta=0.14, gamma=0.14, psi=0.14)
    sol = simulate(unicycle, x0, t_final=0.5, dt=1e-3, controller=PD(), method="rk4")
    assert sol.t.shape == (501,) and sol.x.shape == (501, 14) and sol.u.shape == (501, 3)
    assert sol.status == "finished"
    np.testing.assert_array_equal(sol["theta"], sol.x[:, 6])
    np.testing.assert_allclose(sol["M_b"], sol.u[:, 1])
    np.testing.assert_allclose(sol.u, PD().bind(unicycle)(sol.x), rtol=1e-12)
    assert x0[1] == pytest.approx(5.0 / 0.15) and x0[6] == 0.14


def test_rk4_converges_with_order_four(unicycle):
    x0 = unicycle.initial_state(speed=5.0, theta=8 * DEG, gamma=8 * DEG, psi=8 * DEG)
    # reference: the adaptive 8th-order solver at a tight tolerance
    ref = simulate(unicycle, x0, 1.0, 1e-2, controller=PD(), method="dop853", rtol=1e-13, atol=1e-14).x[-1]
    # the closed loop has a pole at -405 1/s: stay inside RK4's stability region
    dts = [0.001, 0.0005, 0.00025, 0.000125]
    errs = [np.max(np.abs(simulate(unicycle, x0, 1.0, dt, controller=PD(), method="rk4").x[-1] - ref)) for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 3.7 < slope < 4.3, (slope, errs)


def test_adaptive_agrees_with_rk4_at_small_steps(unicycle):
    x0 = unicycle.initial_state(speed=5.0, theta=8 * DEG, gamma=8 * DEG, psi=8 * DEG)
    rk = simulate(unicycle, x0, 3.0, 2.5e-4, controller=PD(), method="rk4", save_every=4)
    dp = simulate(unicycle, x0, 3.0, 1e-3, controller=PD(), method="dop853", rtol=1e-11, atol=1e-12)
    assert dp.status == "finished" and len(dp.t) == len(rk.t)
    np.testing.assert_allclose(dp.t, rk.t, atol=1e-12)
    scale = np.max(np.abs(rk.x), axis=0) + 1e-3
    assert np.max(np.abs(dp.x - rk.x) / scale) < 1e-6


def test_energy_is_conserved_open_loop(unicycle):
    """u = 0: ideal rolling does no work (design notes); the first 2 s stay regular."""
    x0 = unicycle.initial_state(speed=5.0, theta=1e-3, gamma=1e-8, psi=0.0)
    sol = simulate(unicycle, x0, 2.0, 1e-3)
    assert sol.status == "finished"
    assert np.max(np.abs(sol["gamma"])) > 0.01  # the pitch has started to fall
    E = unicycle.energy(sol.x)
    drift = np.max(np.abs(E - E[0])) / abs(E[0])
    print(f"relative energy drift of RK4 at dt=1e-3 over 2 s: {drift:.2e}")
    assert drift < 1e-8


def test_energy_balance_with_the_motors(unicycle):
    """dE/dt equals the motors' power along a closed-loop run (trapezoid integral)."""
    x0 = unicycle.initial_state(speed=5.0, theta=8 * DEG, gamma=8 * DEG, psi=8 * DEG)
    sol = simulate(unicycle, x0, 2.0, 5e-4, controller=PD())
    E = unicycle.energy(sol.x)
    P = unicycle.input_power(sol.x, sol.u)
    work = np.concatenate([[0.0], np.cumsum(0.5 * (P[1:] + P[:-1]) * np.diff(sol.t))])
    assert np.max(np.abs(E - E[0] - work)) < 1e-4 * np.max(np.abs(work))


@pytest.mark.slow
@pytest.mark.parametrize("set_no", [1, 2, 3])
def test_table_3_runs_return_upright(unicycle, set_no):
    th, ga, ps = (a * DEG for a in TABLE_3[set_no])
    x0 = unicycle.initial_state(speed=5.0, theta=th, gamma=ga, psi=ps)
    sol = simulate(unicycle, x0, t_final=20.0, dt=1e-3, controller=PD(), method="rk4")
    assert sol.status == "finished"
    assert abs(sol["theta"][-1]) < 0.1 * DEG and abs(sol["gamma"][-1]) < 0.1 * DEG
    assert abs(sol["psi"][-1]) < 0.1 * DEG
    # heads along +x0, and the speed settles away from 5 m/s (no speed tracking)
    assert sol["x_G"][-1] > 50.0
    speed_end = sol["speed"][-1000:]
    assert np.ptp(speed_end) < 0.05 and abs(speed_end[-1] - 5.0) > 0.1


def test_open_loop_falls_and_stays_finite(unicycle):
    x0 = unicycle.initial_state(speed=5.0, theta=0.01, gamma=0.01)
    sol = simulate(unicycle, x0, 20.0, 1e-3)
    assert sol.status == "fell"
    assert np.all(np.isfinite(sol.x)) and sol.t[-1] < 20.0
    assert max(abs(sol["theta"][-1]), abs(sol["gamma"][-1])) >= 80 * DEG
    assert "fell" in sol.message
    dp = simulate(unicycle, x0, 20.0, 1e-3, method="dop853")
    assert dp.status == "fell" and np.all(np.isfinite(dp.x))
    assert dp.t[-1] == pytest.approx(sol.t[-1], abs=2e-3)


def test_solution_saves_csv_and_npz(unicycle, tmp_path):
    x0 = unicycle.initial_state(speed=5.0, theta=0.1)
    sol = simulate(unicycle, x0, 0.2, 1e-2, controller=PD())
    csv = sol.to_csv(tmp_path / "run.csv")
    npz = sol.to_npz(tmp_path / "run.npz")
    back = Solution.load(npz)
    np.testing.assert_array_equal(back.x, sol.x)
    assert back.status == sol.status and back.state_names == sol.state_names
    back_csv = Solution.load(csv)
    np.testing.assert_allclose(back_csv.x, sol.x, rtol=1e-15)
    np.testing.assert_allclose(back_csv.u, sol.u, rtol=1e-15)
    with pytest.raises(KeyError, match="available"):
        sol["nope"]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dt": 0.0}, "dt"),
        ({"dt": -1e-3}, "dt"),
        ({"t_final": 0.0}, "t_final"),
        ({"t_final": float("nan")}, "t_final"),
        ({"method": "euler"}, "euler"),
        ({"fall_angle": math.pi / 2}, "fall_angle"),
    ],
)
def test_bad_simulation_options(unicycle, kwargs, match):
    x0 = unicycle.initial_state(speed=5.0)
    args = {"t_final": 1.0, "dt": 1e-3} | kwargs
    with pytest.raises(InvalidInputError, match=match):
        simulate(unicycle, x0, **args)


def test_bad_initial_states(unicycle):
    with pytest.raises(InvalidStateError, match=r"\(14,\)"):
        simulate(unicycle, np.zeros(13), 1.0, 1e-3)
    x0 = unicycle.initial_state(speed=5.0)
    x0[3] = np.nan
    with pytest.raises(InvalidStateError, match="sigma4"):
        simulate(unicycle, x0, 1.0, 1e-3)
    with pytest.raises(InvalidInputError, match="singularity"):
        unicycle.initial_state(speed=1.0, theta=math.pi / 2)


@pytest.mark.parametrize("method", ["rk4", "rk4-python", "dop853", "dop853-scipy"])
def test_non_finite_runs_stop_with_finite_data(unicycle, method):
    """A torque that overflows the state ends the run with status non-finite, never NaN data."""
    x0 = unicycle.initial_state(speed=5.0)
    sol = simulate(unicycle, x0, 1.0, 1e-3, u=[0.0, 1e306, 0.0], method=method)
    assert sol.status == "non-finite" and np.all(np.isfinite(sol.x)) and len(sol.t) >= 1
    np.testing.assert_array_equal(sol.x[0], x0)


def test_non_finite_mid_run_keeps_the_regular_part(unicycle):
    def torque(t, x):
        return np.array([0.0, 1e306 if t >= 0.2 else 0.0, 0.0])

    x0 = unicycle.initial_state(speed=5.0, theta=0.01)
    sol = simulate(unicycle, x0, 1.0, 1e-3, u=torque, method="rk4")
    assert sol.status == "non-finite"
    assert 0.19 <= sol.t[-1] <= 0.2 and np.all(np.isfinite(sol.x))


def test_a_fallen_run_survives_csv_and_npz(unicycle, tmp_path):
    x0 = unicycle.initial_state(speed=5.0, theta=0.01, gamma=0.01)
    sol = simulate(unicycle, x0, 5.0, 1e-3)
    assert sol.status == "fell"
    for path in (sol.to_csv(tmp_path / "f.csv"), sol.to_npz(tmp_path / "f.npz")):
        back = Solution.load(path)
        assert back.status == "fell" and back.message == sol.message
        assert back.meta["params"] == unicycle.params
        np.testing.assert_allclose(back.x, sol.x, rtol=1e-15)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InvalidInputError, match="not a solution CSV"):
        Solution.load(tmp_path / "empty.csv")
    (tmp_path / "bad.csv").write_text("t,theta\n0.0,abc\n")
    with pytest.raises(InvalidInputError, match="not all numbers"):
        Solution.load(tmp_path / "bad.csv")


@pytest.mark.parametrize("method", ["rk4", "rk4-python", "dop853", "dop853-scipy"])
def test_every_solver_ends_exactly_at_t_final(unicycle, method):
    x0 = unicycle.initial_state(speed=5.0, theta=0.1)
    sol = simulate(unicycle, x0, 0.01, 1e-3, controller=PD(), method=method, save_every=3)
    assert sol.t[-1] == pytest.approx(0.01, abs=1e-15)
    np.testing.assert_allclose(sol.t, [0.0, 0.003, 0.006, 0.009, 0.01], atol=1e-15)
