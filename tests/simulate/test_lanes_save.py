"""Trajectories on the lane kernels (issue #27 item 4): ``simulate_batch(save="all", lanes=True)``.

The lanes save the samples the per-run fixed-step loop saves — ``t = 0``, every
``save_every``-th step, the last step, the step a run fell at, the last finite state before
a non-finite step — with the same times and counts, and states and inputs equal to the
per-run kernels' to rounding (the lanes' trigonometry is an ulp from libm's). A
trajectory batch left to choose (``lanes=None``) keeps the per-run kernels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.control import PD
from appell.errors import InvalidInputError
from appell.models.unicycle import Unicycle
from appell.simulate import simulate_batch


@pytest.fixture(scope="module")
def unicycle() -> Unicycle:
    return Unicycle()


def _batch(model: Unicycle, save_every: int, lanes: bool | None):
    angles = [(5, 5), (15, 10), (-15, 15), (10, -15), (2, 2), (18, 0), (-8, 12), (12, 3), (1, -4)]
    X0 = np.stack([model.initial_state(speed=5.0, theta=math.radians(a), gamma=math.radians(b)) for a, b in angles])
    base = np.asarray(PD().bind(model).gains, dtype=float)
    # weak gains fall, a huge one blows up (non-finite), the others finish; 9 runs: two blocks, one padded
    factors = (1.0, 0.02, 0.05, 1e7, 1.0, 0.01, 0.8, 0.03, 1.2)
    G = np.stack([base * f for f in factors])
    return simulate_batch(
        model, X0, 2.0, 1e-3, controller=PD(), gains=G, save="all", save_every=save_every, lanes=lanes, fall_angle=0.4
    )


@pytest.mark.parametrize("save_every", [1, 7, 10])
def test_lanes_save_the_per_run_samples(unicycle: Unicycle, save_every: int) -> None:
    lanes = _batch(unicycle, save_every, True)
    per_run = _batch(unicycle, save_every, False)
    assert lanes.meta["kernel"] == "lanes" and per_run.meta["kernel"] == "per-run"
    assert set(per_run.status) == {"finished", "fell", "non-finite"}  # every way a run ends
    assert list(lanes.status) == list(per_run.status)
    assert np.array_equal(lanes.n_saved, per_run.n_saved)
    assert np.array_equal(lanes.n_steps, per_run.n_steps)
    for i in range(len(lanes.status)):
        k = int(per_run.n_saved[i])
        assert k >= 2
        assert np.array_equal(lanes.t[i, :k], per_run.t[i, :k])
        if per_run.status[i] == "non-finite":
            # its last finite state (1e44 after one step of a 1e7-times gain) amplifies an ulp: the start only
            k = 1
        scale_x = np.maximum(1.0, np.abs(per_run.x[i, :k]))
        scale_u = np.maximum(1.0, np.abs(per_run.u[i, :k]))
        assert np.max(np.abs(lanes.x[i, :k] - per_run.x[i, :k]) / scale_x) <= 1e-12
        assert np.max(np.abs(lanes.u[i, :k] - per_run.u[i, :k]) / scale_u) <= 1e-9
        n = int(per_run.n_saved[i])
        assert np.all(np.isnan(lanes.t[i, n:]))  # nothing past the run's samples
        # the last sample is the run's end (its fall, its last finite state, t_final)
        assert lanes.t[i, n - 1] == pytest.approx(float(lanes.t_end[i]), abs=1e-12)


def test_trajectory_batch_keeps_per_run_kernels_by_default(unicycle: Unicycle) -> None:
    res = _batch(unicycle, 10, None)
    assert res.meta["kernel"] == "per-run"
    assert "lanes=True" in res.meta["lanes_reason"]


def test_lanes_refuse_an_adaptive_trajectory_batch(unicycle: Unicycle) -> None:
    X0 = np.tile(unicycle.initial_state(speed=5.0, theta=0.05), (4, 1))
    with pytest.raises(InvalidInputError, match="no lane kernel"):
        simulate_batch(unicycle, X0, 0.1, 1e-3, controller=PD(), method="dop853", save="all", lanes=True)


def test_one_lane_module_serves_every_path_follower_design(unicycle: Unicycle) -> None:
    """The path follower's array grows with its path and profile; its lane module does not (no compile per speed)."""
    from appell.control.pathfollow import PathFollower
    from appell.maneuver import route
    from appell.simulate.runner import lane_module_of
    from appell.simulate.solvers.rk4 import RK4

    designs = [
        PathFollower(route("iso_lane_change", cruise=v).path, route("iso_lane_change", cruise=v).speed)
        for v in (2.5, 4.0)
    ]
    bound = [d.bind(unicycle) for d in designs]
    sizes = {len(b.kernel().gains) for b in bound}
    assert len(sizes) == 2  # two array sizes...
    mods = {lane_module_of(unicycle, RK4(), b).__name__ for b in bound}
    assert len(mods) == 1  # ...one module
