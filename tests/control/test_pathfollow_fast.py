"""The O(1) projection of the compiled path follower (issue #13): same answers, less work.

The fast projection (segment steps from the segment at ``s_ref(t)``, the window search only
as a fallback) must give the Frenet errors of a brute-force projection on the sampled path
(every segment of the window around ``s_ref``, in NumPy), and the runs of the shipped
scenarios must be those of the brute-force reference (``projection="window"``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.control.pathfollow import HEADER, PathFollower, start_state
from appell.errors import InvalidInputError
from appell.maneuver import route
from appell.models.unicycle import Unicycle
from appell.motion.trim import turn_spec
from appell.simulate import simulate


@pytest.fixture(scope="module")
def model() -> Unicycle:
    return Unicycle()


def _tables(ctrl: PathFollower) -> dict[str, np.ndarray]:
    """The sampled path and the time table, read back from the kernel's ``g``."""
    g = ctrl.kernel().gains
    n_s, n_t, n_nc, m = int(g[0]), int(g[2]), len(ctrl.reduced_names) - 2, len(ctrl.gain_names)
    o = HEADER + n_nc + 3 * m
    px, py, ph = (g[o + k * n_s : o + (k + 1) * n_s] for k in range(3))
    o_ts = o + 6 * n_s
    return {"px": px, "py": py, "ph": ph, "ds": g[1], "win": g[7], "ts": g[o_ts : o_ts + n_t], "dt": g[3]}


def _brute_force(tab: dict[str, np.ndarray], t: float, xp: float, yp: float, psi: float) -> np.ndarray:
    """(s, e_y, e_psi, s_ref): the nearest point over every segment of the window, in NumPy."""
    ds, win = tab["ds"], tab["win"]
    n_s = len(tab["px"])
    tt = np.arange(len(tab["ts"])) * tab["dt"]
    s_ref = float(np.interp(t, tt, tab["ts"]))
    j0 = max(0, int((s_ref - win) / ds))
    j1 = min(n_s - 1, int((s_ref + win) / ds) + 1)
    j = np.arange(j0, j1)
    ax, ay = tab["px"][j], tab["py"][j]
    bx, by = tab["px"][j + 1] - ax, tab["py"][j + 1] - ay
    tau = np.clip(((xp - ax) * bx + (yp - ay) * by) / (bx * bx + by * by), 0.0, 1.0)
    d = (xp - ax - tau * bx) ** 2 + (yp - ay - tau * by) ** 2
    k = int(np.argmin(d))
    ja, wa = j0 + k, tau[k]
    hx = tab["px"][ja] * (1 - wa) + tab["px"][ja + 1] * wa
    hy = tab["py"][ja] * (1 - wa) + tab["py"][ja + 1] * wa
    hh = tab["ph"][ja] * (1 - wa) + tab["ph"][ja + 1] * wa
    e_y = -(xp - hx) * math.sin(hh) + (yp - hy) * math.cos(hh)
    e_psi = (psi - hh + math.pi) % (2 * math.pi) - math.pi
    return np.array([(ja + wa) * ds, e_y, e_psi, s_ref])


def _state(model, spec, xp: float, yp: float, psi: float, lean: float) -> np.ndarray:
    """A state whose contact point P = G - R z2 (eq. 8) is (xp, yp)."""
    names = model.state_names
    x = np.array(model.operating_point(speed=2.0), dtype=float)
    R = model.params[spec.wheel_radius]
    x[names.index(spec.lean)] = lean
    x[names.index(spec.heading)] = psi
    x[names.index(spec.position[0])] = xp + R * math.sin(lean) * math.sin(psi)
    x[names.index(spec.position[1])] = yp - R * math.sin(lean) * math.cos(psi)
    return x


@pytest.mark.parametrize(
    "name",
    [
        "iso_lane_change",
        "figure_eight",
        pytest.param("delivery", marks=pytest.mark.slow),
        pytest.param("clothoid_entry", marks=pytest.mark.slow),
    ],
)
def test_fast_projection_matches_brute_force(model, name):
    """Random contact points near the shipped paths: the same (s, e_y, e_psi) to 1e-9."""
    rt = route(name)
    ctrl = PathFollower(rt.path, rt.speed).bind(model)
    assert ctrl.projection == "fast"
    tab = _tables(ctrl)
    spec = turn_spec(model)
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    tt = np.arange(len(tab["ts"])) * tab["dt"]
    worst = np.zeros(3)
    n_far = 0
    for _ in range(400):
        t = rng.uniform(0.0, rt.speed.duration + 2.0)
        s_ref = float(np.interp(t, tt, tab["ts"]))
        s0 = float(np.clip(s_ref + rng.uniform(-1.2, 1.2), 0.0, rt.path.length))  # along-track error
        x0, y0, h0, _k = (float(np.asarray(a).reshape(-1)[0]) for a in rt.path.evaluate(np.array([s0])))
        off = rng.uniform(-0.5, 0.5)  # lateral error
        xp, yp = x0 - off * math.sin(h0), y0 + off * math.cos(h0)
        psi = h0 + rng.uniform(-0.6, 0.6) + 2 * math.pi * rng.integers(-1, 2)
        x = _state(model, spec, xp, yp, psi, rng.uniform(-0.3, 0.3))
        fast = ctrl.frenet(t, x)
        ref = _brute_force(tab, t, xp, yp, psi)
        assert fast[3] == pytest.approx(ref[3], abs=1e-12)
        worst = np.maximum(worst, np.abs(fast[:3] - ref[:3]))
        n_far += abs(ref[0] - s_ref) > 1.0
    assert np.all(worst < 1e-9), worst
    assert n_far > 0  # the samples reach far along-track, where the steps do the work


def test_fast_projection_keeps_the_figure_eight_branch(model):
    """At the self-crossing of the figure-eight the projection stays on the branch of s_ref."""
    rt = route("figure_eight")
    ctrl = PathFollower(rt.path, rt.speed).bind(model)
    spec = turn_spec(model)
    tab = _tables(ctrl)
    tt = np.arange(len(tab["ts"])) * tab["dt"]
    L = rt.path.length
    checked = 0
    s_grid = np.arange(len(tab["ph"])) * tab["ds"]
    for s_cross in (0.5 * L, L):  # the path crosses itself at the origin, half-way and at the end
        psi = float(np.interp(s_cross, s_grid, tab["ph"]))
        t = float(np.interp(s_cross - 0.3, tab["ts"], tt))
        for dy in (-0.05, 0.0, 0.05):
            x = _state(model, spec, 0.0, dy, psi, 0.0)
            fast = ctrl.frenet(t, x)
            assert abs(fast[0] - (s_cross - 0.3)) < 1.0  # not the other branch, half a loop away
            ref = _brute_force(tab, t, 0.0, dy, x[model.state_names.index(spec.heading)])
            np.testing.assert_allclose(fast[:3], ref[:3], atol=1e-9)
            checked += 1
    assert checked == 6


@pytest.mark.slow
def test_fast_and_window_runs_agree(model):
    """A closed-loop second of the lane change: the fast projection reproduces the reference run."""
    rt = route("iso_lane_change")
    fast = PathFollower(rt.path, rt.speed, torque_limit=5.0, flywheel_rate_limit=300.0).bind(model)
    ref = PathFollower(rt.path, rt.speed, torque_limit=5.0, flywheel_rate_limit=300.0, projection="window")
    ref = ref.bind(model)
    assert fast.kernel().source == ref.kernel().source  # one compiled module: the mode is in g
    x0 = start_state(model, rt.path, rt.speed.v_start, lateral=0.05)
    a = simulate(model, x0, 1.0, 1e-3, controller=fast)
    b = simulate(model, x0, 1.0, 1e-3, controller=ref)
    assert np.max(np.abs(a.u)) > 0.01  # the offset is being corrected
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["iso_lane_change", "figure_eight"])
def test_shipped_scenarios_unchanged(model, name):
    """The whole shipped runs: fast projection and brute-force reference give the same trajectory."""
    from appell.maneuver.follow import follow

    sol_f, met_f = follow(model, name, torque_limit=5.0, flywheel_rate_limit=300.0)
    sol_w, met_w = follow(model, name, torque_limit=5.0, flywheel_rate_limit=300.0, projection="window")
    assert sol_f.status == sol_w.status == "finished"
    np.testing.assert_allclose(sol_f.x, sol_w.x, rtol=0, atol=1e-9)
    for key in ("max_cross_track", "closure_error", "all_gates_passed"):
        if key in met_w:
            assert met_f[key] == pytest.approx(met_w[key], abs=1e-9)


def test_projection_option_is_checked():
    rt = route("iso_lane_change")
    with pytest.raises(InvalidInputError, match=r"projection='nearest'.*'fast'"):
        PathFollower(rt.path, rt.speed, projection="nearest")


def test_a_path_a_speed_profile_and_a_model_with_inputs_are_required():
    """A float for the speed, a bare segment for the path, a model with nothing to steer: domain errors."""
    from appell.maneuver import Line
    from appell.models.registry import create_model

    rt = route("iso_lane_change")
    with pytest.raises(InvalidInputError, match=r"speed=3\.0 is not a SpeedProfile"):
        PathFollower(rt.path, 3.0)
    with pytest.raises(InvalidInputError, match=r"path=Line\(.*is not a Path"):
        PathFollower(Line(10.0), rt.speed)
    with pytest.raises(InvalidInputError, match=r"cannot steer 'rolling_disc': the model has no inputs"):
        PathFollower(rt.path, rt.speed).bind(create_model("rolling_disc"))
