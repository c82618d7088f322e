"""Divergence is not a fall, on every model and every path (issue #22, item 7).

A run whose integration blew up ends ``"non-finite"`` with the step and the state that blew
up (``meta["divergence"]``, the message), on the per-run kernels, the lane kernels and the
Python references; a genuine fall is still ``"fell"``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.control.pd import PD
from appell.models.bicycle import WhippleBicycle
from appell.models.rolling_disc import RollingDisc
from appell.models.tyre_unicycle import TyreUnicycle
from appell.models.unicycle import Unicycle
from appell.simulate import simulate, simulate_batch
from appell.simulate.events import MAX_ANGLE_STEP, find_divergence


def _tyre_start():
    model = TyreUnicycle()
    x0 = model.operating_point(speed=5.0)
    x0[model.state_index("theta")] = 0.05
    return model, x0


@pytest.mark.parametrize("method", ["rk4", "rk4-python"])
def test_a_tyre_run_that_blows_up_is_not_a_fall(method):
    """dt = 8 ms is too coarse for the tyre's slip: the wheel spins up to 1e5 rad/s and gamma jumps 165 deg.

    Before, this run ended 'fell' at t = 0.16 s (|gamma| = 165 deg < 180 deg).
    """
    model, x0 = _tyre_start()
    sol = simulate(model, x0, 1.0, 8e-3, controller=PD(), method=method)
    assert sol.status == "non-finite", sol.message
    d = sol.meta["divergence"]
    assert (d["rule"], d["step"], d["state"]) == ("angle-step", 20, "gamma")
    assert d["t"] == pytest.approx(0.16) and d["value"] * 8e-3 > MAX_ANGLE_STEP
    assert "diverged at step 20 (t = 0.16 s)" in sol.message and "gamma" in sol.message
    assert "not a fall" in sol.message
    # the saved trajectory shows it: the wheel at 1e5 rad/s, gamma jumping in the last step
    assert np.max(np.abs(sol["sigma2"])) > 1e4
    assert math.degrees(abs(sol["gamma"][-1] - sol["gamma"][-2])) > 100.0


def test_batches_report_the_same_divergence_per_run():
    model, x0 = _tyre_start()
    calm = model.operating_point(speed=5.0)
    batch = simulate_batch(model, np.stack([x0, calm]), 1.0, 8e-3, controller=PD())
    assert batch.status[0] == "non-finite"
    assert batch.meta["divergence"][0]["step"] == 20 and batch.meta["divergence"][0]["state"] == "gamma"
    assert "diverged at step 20" in batch.meta["messages"][0]
    saved = simulate_batch(model, x0, 1.0, 8e-3, controller=PD(), save="all")
    assert saved.solution(0).meta["divergence"]["state"] == "gamma"


def test_the_lane_kernels_report_divergence_not_falls():
    """The unicycle at dt = 10 ms: lanes and per-run kernels agree run by run, none 'fell'."""
    model = Unicycle()
    X = np.tile(model.operating_point(speed=5.0), (8, 1))
    X[:, model.state_index("theta")] = np.linspace(0.05, 0.4, 8)
    lanes = simulate_batch(model, X, 2.0, 1e-2, controller=PD())
    per_run = simulate_batch(model, X, 2.0, 1e-2, controller=PD(), lanes=False)
    assert lanes.meta["kernel"] == "lanes"
    assert list(lanes.status) == list(per_run.status) == ["non-finite"] * 8
    rules = {d["rule"] for d in lanes.meta["divergence"].values()}
    assert "angle-step" in rules  # runs that ended 'fell' before
    keys = ("rule", "step", "state")
    for i, d in lanes.meta["divergence"].items():
        assert tuple(d[k] for k in keys) == tuple(per_run.meta["divergence"][i][k] for k in keys)


def test_a_huge_torque_spins_the_tyre_up_until_the_run_diverges():
    model, x0 = _tyre_start()
    sol = simulate(model, x0, 1.0, 1e-3, u=[5e3, 0.0, 0.0])
    assert sol.status == "non-finite", sol.message
    d = sol.meta["divergence"]
    assert (d["rule"], d["state"], d["step"]) == ("magnitude", "sigma2", 46)
    assert "diverged at step 46 (t = 0.046 s): |sigma2| = " in sol.message


def test_a_resolved_spin_up_is_a_fall_not_a_divergence():
    """200 N m spins the wheel to 3500 rad/s and the body falls: the same at dt/4, so it is the model's answer."""
    model, x0 = _tyre_start()
    ends = []
    for dt in (1e-3, 2.5e-4):
        sol = simulate(model, x0, 0.5, dt, u=[200.0, 0.0, 0.0])
        assert sol.status == "fell", sol.message
        assert np.max(np.abs(sol["sigma2"])) > 3000.0
        ends.append(sol.t[-1])
    assert ends[0] == pytest.approx(ends[1], abs=1e-3)


def test_a_step_that_gives_nan_names_its_step_and_state():
    disc = RollingDisc()
    sol = simulate(disc, disc.initial_state(speed=2.0, theta=0.05), 200.0, 0.5)
    assert sol.status == "non-finite"
    d = sol.meta["divergence"]
    assert d["state"] in disc.state_names and f"step {d['step']}" in sol.message


def test_the_bicycle_diverges_too():
    bike = WhippleBicycle()
    sol = simulate(bike, bike.initial_state(speed=6.0, phi=0.1), 4.0, 0.2)
    assert sol.status == "non-finite", sol.message
    assert sol.meta["divergence"]["state"] in bike.state_names


@pytest.mark.parametrize(
    ("cls", "dt", "start"),
    [
        (Unicycle, 1e-3, {"theta": 0.3}),
        (Unicycle, 5e-2, {"theta": 0.5}),
        (TyreUnicycle, 5e-3, {"theta": 0.3}),
        (RollingDisc, 1e-2, {"theta": 0.3}),
        (WhippleBicycle, 1e-2, {"phi": 0.1}),
    ],
)
def test_genuine_falls_still_fall(cls, dt, start):
    model = cls()
    if cls is WhippleBicycle:
        x0 = model.initial_state(speed=2.0, **start)
    elif cls is RollingDisc:
        x0 = model.initial_state(speed=0.3, **start)
    else:
        x0 = model.operating_point(speed=2.0)
        x0[model.state_index("theta")] = start["theta"]
    sol = simulate(model, x0, 10.0, dt)  # open loop: it falls over
    assert sol.status == "fell", sol.message
    assert "divergence" not in sol.meta


def test_the_rule_on_final_states():
    model = Unicycle()
    x = model.operating_point(speed=5.0)
    f = model.rhs(x, np.zeros(3))
    fall = [model.state_index("theta"), model.state_index("gamma")]
    kw = {"steps": 10, "t_end": 0.01, "fall_indices": fall}
    assert find_divergence(model, x, f, code=1, dt=1e-3, **kw) is None
    # the flywheel angles spin fast legitimately: cyclic angles are not checked
    fast = f.copy()
    fast[model.state_index("alpha")] = 1e4
    assert find_divergence(model, x, fast, code=0, dt=1e-3, **kw) is None
    fast[model.state_index("gamma")] = 1.5 / 1e-3
    d = find_divergence(model, x, fast, code=1, dt=1e-3, **kw)
    assert d is not None and (d.rule, d.state, d.step) == ("angle-step", "gamma", 10)
    assert find_divergence(model, x, fast, code=1, dt=None, **kw) is None  # adaptive: no step rule
    huge = x.copy()
    huge[model.state_index("sigma2")] = 1e13
    d = find_divergence(model, huge, f, code=0, dt=1e-3, **kw)
    assert d is not None and (d.rule, d.state) == ("magnitude", "sigma2")
    nan = f.copy()
    nan[model.state_index("sigma4")] = np.nan
    d = find_divergence(model, x, nan, code=2, dt=1e-3, **kw)
    assert d is not None and (d.rule, d.state, d.step) == ("non-finite", "sigma4", 11)
