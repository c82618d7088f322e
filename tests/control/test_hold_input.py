"""Sampled-data control: a controller that holds its input over each RK4 step (issue #13).

With ``hold_input=True`` the path follower holds its input (a zero-order hold at the solver's
step, as a digital controller at 1/dt). The compiled RK4 then calls the law once a step; its Python
reference must hold the input the same way, the input must really be constant over each
step, and the held and the continuous law must differ only by O(dt).
"""

from __future__ import annotations

import numpy as np
import pytest

from appell.control.pathfollow import PathFollower, start_state
from appell.errors import InvalidInputError
from appell.maneuver import route
from appell.models.unicycle import Unicycle
from appell.simulate import simulate


@pytest.fixture(scope="module")
def setup():
    model = Unicycle()
    rt = route("iso_lane_change")
    held = PathFollower(rt.path, rt.speed, torque_limit=5.0, hold_input=True).bind(model)
    cont = PathFollower(rt.path, rt.speed, torque_limit=5.0).bind(model)  # the default: every stage
    x0 = start_state(model, rt.path, rt.speed.v_start, lateral=0.05)
    return model, held, cont, x0


def test_compiled_and_reference_hold_the_same_input(setup):
    model, held, _, x0 = setup
    a = simulate(model, x0, 0.3, 1e-3, controller=held, method="rk4")
    b = simulate(model, x0, 0.3, 1e-3, controller=held, method="rk4-python")
    assert a.meta["backend"] != b.meta["backend"]
    assert np.max(np.abs(a.u)) > 0.01
    np.testing.assert_allclose(a.x, b.x, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-10, atol=1e-10)


def test_the_held_input_is_constant_over_each_step(setup):
    """One RK4 step with the input of its start, held: the kernel's step, exactly."""
    model, held, _, x0 = setup
    dt = 1e-3
    sol = simulate(model, x0, 0.05, dt, controller=held, method="rk4")
    k = 20
    t, x = sol.t[k], sol.x[k]
    u = held.law(t, x)

    def f(xx: np.ndarray) -> np.ndarray:
        return model.rhs(xx, u)

    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    np.testing.assert_allclose(sol.x[k + 1], x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-11, atol=1e-12)


def test_held_and_continuous_laws_differ_by_order_dt(setup):
    model, held, cont, x0 = setup
    gaps = []
    for dt in (2e-3, 1e-3):
        a = simulate(model, x0, 2.0, dt, controller=held, method="rk4")
        b = simulate(model, x0, 2.0, dt, controller=cont, method="rk4")
        gaps.append(np.max(np.abs(a.x[-1, :3] - b.x[-1, :3])))
    assert 0 < gaps[1] < 5e-3  # rad, after 2 s of the lane change (measured 1.4e-3)
    assert 1.8 < gaps[0] / gaps[1] < 2.2  # first order in dt (the hold delays the input by dt/2 on average)


def test_an_adaptive_solver_refuses_a_held_input(setup):
    model, held, cont, x0 = setup
    with pytest.raises(InvalidInputError, match="hold_input"):
        simulate(model, x0, 0.1, 1e-3, controller=held, method="dop853")
    sol = simulate(model, x0, 0.1, 1e-3, controller=cont, method="dop853")
    assert sol.status == "finished"
