"""The lane (structure-of-arrays) kernels against the per-run kernels.

* ``rhs_lanes``, ``control_lanes`` and ``power_lanes`` — derived from the scalar kernels by
  :func:`appell.simulate.jit.lanes.lane_function` — equal the scalar ``rhs``, ``control``
  and ``power_coeffs`` bit for bit when these use the same (vectorizable) trigonometry of
  :mod:`appell.simulate.jit.vmath`, and the libm-based per-run kernels to 1e-13 relative
  (an ulp of the trigonometry, amplified by the equations at angles up to 1.2 rad), at
  random states, inputs and parameter sets (unicycle with PD and state feedback; rolling
  disc).
* ``simulate_batch`` on the lane kernels agrees with the per-run kernel (``lanes=False``):
  the same statuses, end times and step counts, every float to 1e-14 relative, for a batch
  that is not a multiple of the block size, with runs that fall early, varied parameters
  and gains.
* The automatic choice, the ``lanes=`` switch and its errors; straight-line code only is
  rewritten; a kernel that is not (a tyre model's rhs, the path follower) runs on the lanes
  by its scalar kernel lane by lane, bit for bit the per-run kernel's results.
* On x86-64 the rhs lane loop is vectorized (packed-double instructions in its machine code).
"""

from __future__ import annotations

import math
import platform
import re

import numpy as np
import pytest

from appell.control import PD, StateFeedback
from appell.errors import InvalidInputError
from appell.simulate import simulate_batch
from appell.simulate.jit.lanes import LANES, LaneFormatError, lane_function
from appell.simulate.jit.module import JIT_OPTIONS, model_module
from appell.simulate.runner import lane_module_of, run_module_of
from appell.simulate.solvers.rk4 import RK4

DEG = math.pi / 180


def _random(model, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = rng.normal(scale=2.0, size=(n, model.n_states))
    for name in model.fall.states:  # angles away from the singular 90 degrees
        x[:, model.state_names.index(name)] = rng.uniform(-1.2, 1.2, size=n)
    u = rng.normal(scale=3.0, size=(n, model.n_inputs))
    p = model.p[None, :] * rng.uniform(0.7, 1.3, size=(n, len(model.p)))
    return x, u, p


def _lanes(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a.T)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """Largest difference relative to max(1, |b|) (NaN where both are NaN counts as equal)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    both = np.isnan(a) & np.isnan(b)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    return float(np.max(np.where(both, 0.0, np.abs(a - b) / np.maximum(1.0, np.abs(b))), initial=0.0))


def _with_vmath(dispatcher):
    """The scalar kernel's Python source compiled with the lane kernels' sin/cos/tan."""
    import types

    import numba

    from appell.simulate.jit import vmath

    fn = dispatcher.py_func
    glb = dict(fn.__globals__, sin=vmath.sin, cos=vmath.cos, tan=vmath.tan)
    options = {k: v for k, v in JIT_OPTIONS.items() if k != "cache"}  # the kernels' own (FMA contraction)
    return numba.njit(**options)(types.FunctionType(fn.__code__, glb, fn.__name__))


@pytest.mark.parametrize("which", ["pd", "state_feedback"])
def test_lane_functions_against_scalar_kernels(unicycle, which):
    rng = np.random.default_rng(11)
    ctrl = PD().bind(unicycle) if which == "pd" else StateFeedback(rng.normal(size=(3, 14)), rng.normal(size=14))
    ctrl = ctrl.bind(unicycle)
    lanes = lane_module_of(unicycle, RK4(), ctrl)
    scalar = run_module_of(unicycle, RK4(), ctrl)
    g = ctrl.kernel().gains
    # the numba kernels the lanes are generated from (on the C tier, rhs and power_coeffs call C)
    base = model_module(unicycle)
    numba_kernels = {n: getattr(base, f"{n}_numba", None) or getattr(scalar, n) for n in ("rhs", "power_coeffs")}
    numba_kernels["control"] = scalar.control
    same_trig = {name: _with_vmath(fn) for name, fn in numba_kernels.items()}
    for _ in range(4):
        x, u, p = _random(unicycle, rng, LANES)
        out, uo, co = np.empty((14, LANES)), np.empty((3, LANES)), np.empty((3, LANES))
        lanes.rhs_lanes(_lanes(x), _lanes(u), _lanes(p), out)
        lanes.control_lanes_checked(0.25, _lanes(x), _lanes(p), _lanes(np.tile(g, (LANES, 1))), uo)
        lanes.power_lanes(_lanes(x), _lanes(p), co)
        for fns, exact in ((same_trig, True), ({n: getattr(scalar, n) for n in same_trig}, False)):
            ref, uref, cref = np.empty((LANES, 14)), np.empty((LANES, 3)), np.empty((LANES, 3))
            for i in range(LANES):
                fns["rhs"](x[i], u[i], p[i], ref[i])
                fns["control"](0.25, x[i], p[i], g, uref[i])
                fns["power_coeffs"](x[i], p[i], cref[i])
            assert np.isfinite(ref).all()
            if exact:  # the rewriting into lanes changes no operation
                assert np.array_equal(out.T, ref) and np.array_equal(uo.T, uref) and np.array_equal(co.T, cref)
            else:  # libm's sin/cos/tan against vmath's: an ulp or two, amplified by 1/cos at |angle| ~ 1.2
                assert _rel(out.T, ref) < 1e-13 and _rel(uo.T, uref) < 1e-13 and _rel(co.T, cref) < 1e-13


def test_lane_rhs_of_another_model():
    from appell.models.rolling_disc import RollingDisc

    disc = RollingDisc()
    rng = np.random.default_rng(3)
    ctrl = disc.default_controller()
    from appell.control.base import as_controller

    ctrl = as_controller(ctrl, disc)
    lanes = lane_module_of(disc, RK4(), ctrl)
    base = model_module(disc)
    x, u, p = _random(disc, rng, LANES)
    ref = np.empty((LANES, disc.n_states))
    for i in range(LANES):
        base.rhs_checked(x[i], u[i], p[i], ref[i])
    out = np.empty((disc.n_states, LANES))
    lanes.rhs_lanes(_lanes(x), _lanes(u), _lanes(p), out)
    assert _rel(out.T, ref) < 1e-13
    exact = _with_vmath(getattr(base, "rhs_numba", None) or base.rhs)  # the lanes' source (C tier: rhs is C)
    for i in range(LANES):
        exact(x[i], u[i], p[i], ref[i])
    assert np.array_equal(out.T, ref)


def test_lane_batch_agrees_with_per_run_batch(unicycle):
    rng = np.random.default_rng(5)
    N = 3 * LANES + 5  # a partial last block
    X0 = np.array([unicycle.initial_state(5.0, *rng.uniform(-8, 8, 3) * DEG) for _ in range(N)])
    X0[:4, 0] = rng.uniform(7.0, 9.0, 4)  # a tilt rate that makes these fall early (fall_angle = 0.3 rad)
    X0[LANES + 2, 0] = -8.0
    params = {"h": rng.uniform(0.15, 0.25, N), "m": rng.uniform(3.0, 5.0, N)}
    gains = np.tile(PD().bind(unicycle).gains, (N, 1)) * rng.uniform(0.8, 1.2, (N, 6))
    kw = dict(params=params, gains=gains, fall_angle=0.3)
    per_run = simulate_batch(unicycle, X0, 1.5, 1e-3, lanes=False, **kw)
    lanes = simulate_batch(unicycle, X0, 1.5, 1e-3, **kw)
    assert lanes.meta["kernel"] == "lanes" and per_run.meta["kernel"] == "per-run"
    counts = lanes.counts()
    assert counts["fell"] >= 4 and counts["finished"] >= N - 8, counts
    fell = lanes.status_code == 1
    assert np.all(lanes.t_end[fell] < 1.5) and np.all(lanes.t_end[~fell] == 1.5)
    for name in ("status_code", "t_end", "n_steps", "n_fev", "n_rejected"):
        assert np.array_equal(getattr(lanes, name), getattr(per_run, name)), name
    # per run the rhs is C (the C tier), on the lanes numba's straight-line form: the same arithmetic
    # compiled twice (other FMA contractions), an ulp a step, larger in the falling runs' rates
    for name in ("x_final", "u_final", "xdot_final", "peak_abs_x", "peak_abs_u", "energy_abs", "energy_net"):
        assert _rel(getattr(lanes, name), getattr(per_run, name)) < 1e-12, name
    assert lanes.meta["messages"] == per_run.meta["messages"]


def test_lane_batch_with_state_feedback_and_open_loop(unicycle):
    rng = np.random.default_rng(9)
    X0 = np.array([unicycle.initial_state(5.0, *rng.uniform(-4, 4, 3) * DEG) for _ in range(LANES + 1)])
    K = np.zeros((3, 14))
    K[1, 0], K[1, 6] = 15.0, 30.0  # M_b = -(15 sigma1 + 30 theta)
    for ctrl in (StateFeedback(K, np.zeros(14)), None):
        a = simulate_batch(unicycle, X0, 0.3, 1e-3, controller=ctrl)
        b = simulate_batch(unicycle, X0, 0.3, 1e-3, controller=ctrl, lanes=False)
        assert a.meta["kernel"] == "lanes"
        assert _rel(a.x_final, b.x_final) < 1e-14 and _rel(a.energy_net, b.energy_net) < 1e-14


def test_lane_switch_and_fallbacks(unicycle):
    x0 = np.tile(unicycle.initial_state(5.0, 0.1, 0.1, 0.1), (4, 1))
    # trajectories: on the lanes when asked (issue #27), the per-run kernels when left to choose
    kept = simulate_batch(unicycle, x0, 0.1, 1e-3, save="all", lanes=True)
    assert kept.meta["kernel"] == "lanes" and np.array_equal(kept.n_saved, [101] * 4)
    assert simulate_batch(unicycle, x0, 0.1, 1e-3, save="all").meta["kernel"] == "per-run"
    with pytest.raises(InvalidInputError, match="no lane kernel"):
        simulate_batch(unicycle, x0, 0.1, 1e-3, method="dop853", lanes=True)
    with pytest.raises(InvalidInputError, match="lanes="):
        simulate_batch(unicycle, x0, 0.1, 1e-3, lanes="yes")
    res = simulate_batch(unicycle, x0, 0.1, 1e-3, method="dop853")
    assert res.meta["kernel"] == "per-run" and "no lane kernel" in res.meta["lanes_reason"]
    from appell.control.pathfollow import PathFollower
    from appell.maneuver import route

    rt = route("iso_lane_change")
    # branches, no registered lane form: its scalar kernel lane by lane (issue #27 item 4), the
    # per-run results to rounding (the unicycle's rhs on the lanes is numba's straight-line form,
    # per run the C tier's)
    follower = PathFollower(rt.path, rt.speed, torque_limit=5.0)
    res = simulate_batch(unicycle, x0, 0.1, 1e-3, controller=follower)
    assert res.meta["kernel"] == "lanes"
    forced = simulate_batch(unicycle, x0, 0.1, 1e-3, controller=follower, lanes=False)
    assert forced.meta["kernel"] == "per-run"
    assert _rel(res.x_final, forced.x_final) < 1e-13 and _rel(res.u_final, forced.u_final) < 1e-13
    # called lane by lane without numba's counting (the follower creates no array), its arguments
    # in the workspace rows; a law that allocates keeps the counting
    per_lane = lane_module_of(unicycle, RK4(), follower.bind(unicycle))
    assert per_lane.control_lanes.targetoptions.get("_nrt", True) is False
    from appell.simulate.jit.lanes import _per_lane_control

    assert "_NORC_RHS" in _per_lane_control(True) and "_NORC" not in _per_lane_control(False)
    few = simulate_batch(unicycle, x0[:3], 0.1, 1e-3)  # below LANE_MIN_RUNS: one run at a time
    assert few.meta["kernel"] == "per-run" and "below 4" in few.meta["lanes_reason"]
    one = simulate_batch(unicycle, x0[:1], 0.1, 1e-3, lanes=True)  # forced: a block with 7 padding lanes
    assert one.meta["kernel"] == "lanes" and _rel(one.x_final, few.x_final[:1]) < 1e-14


@pytest.mark.parametrize("inner", ["pd", "state_feedback"])
def test_saturated_lane_form_against_the_scalar_kernel(unicycle, inner):
    from appell.control.limits import Saturated

    rng = np.random.default_rng(21)
    law = PD() if inner == "pd" else StateFeedback(rng.normal(scale=20.0, size=(3, 14)), np.zeros(14))
    # the flywheel limit of 0.5 rad/s is exceeded by most random states: the blocking is exercised
    ctrl = Saturated(law, torque_limit=[4.0, 2.0, 3.0], flywheel_rate_limit=0.5).bind(unicycle)
    lanes = lane_module_of(unicycle, RK4(), ctrl)
    scalar = run_module_of(unicycle, RK4(), ctrl)
    g = ctrl.kernel().gains
    limits = np.array([4.0, 2.0, 3.0])
    seen = {"clipped": 0, "blocked": 0}
    for _ in range(6):
        x, _, p = _random(unicycle, rng, LANES)
        uo = np.empty((3, LANES))
        lanes.control_lanes_checked(0.25, _lanes(x), _lanes(p), _lanes(np.tile(g, (LANES, 1))), uo)
        ref = np.empty((LANES, 3))
        for i in range(LANES):
            scalar.control(0.25, x[i], p[i], g, ref[i])
        # the saturation and the blocking are the same decisions; the inner law an ulp from libm's trigonometry
        assert np.array_equal(np.abs(uo.T) == limits, np.abs(ref) == limits)
        assert np.array_equal(uo.T == 0.0, ref == 0.0)
        assert _rel(uo.T, ref) < 1e-13
        seen["clipped"] += int(np.sum(np.abs(ref[:, :]) == limits))
        seen["blocked"] += int(np.sum(ref[:, 1:] == 0.0))
    assert seen["clipped"] > 10 and seen["blocked"] > 10, seen


def test_saturated_lane_batch_agrees_with_per_run_batch(unicycle):
    from appell.control.limits import Saturated

    rng = np.random.default_rng(3)
    N = 2 * LANES + 3
    X0 = np.array([unicycle.initial_state(5.0, *rng.uniform(-10, 10, 3) * DEG) for _ in range(N)])
    torque_only = Saturated(PD(), torque_limit=2.0)
    a = simulate_batch(unicycle, X0, 3.0, 1e-3, controller=torque_only)
    b = simulate_batch(unicycle, X0, 3.0, 1e-3, controller=torque_only, lanes=False)
    assert a.meta["kernel"] == "lanes" and b.meta["kernel"] == "per-run"
    counts = a.counts()
    assert counts["fell"] >= 3 and counts["finished"] >= 3, counts  # 2 N m cannot hold every start
    assert np.max(a.peak_abs_u) == 2.0
    for name in ("status_code", "t_end", "n_steps"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name in ("x_final", "u_final", "peak_abs_x", "peak_abs_u", "energy_abs"):
        assert _rel(getattr(a, name), getattr(b, name)) < 1e-13, name
    # a top flywheel speed switches each flywheel torque off and on (bang-bang): a switch one
    # step apart would show, so this checks the same decisions at every step
    rate_limited = Saturated(PD(), torque_limit=3.0, flywheel_rate_limit=8.0)
    c = simulate_batch(unicycle, X0, 3.0, 1e-3, controller=rate_limited)
    d = simulate_batch(unicycle, X0, 3.0, 1e-3, controller=rate_limited, lanes=False)
    assert c.meta["kernel"] == "lanes"
    assert np.array_equal(c.status_code, d.status_code) and np.array_equal(c.t_end, d.t_end)
    assert _rel(c.x_final, d.x_final) < 1e-11
    without = simulate_batch(unicycle, X0, 3.0, 1e-3, controller=Saturated(PD(), torque_limit=3.0))
    assert np.nanmax(np.abs(without.x_final - c.x_final)) > 1.0  # the limit acted


def test_lane_function_rewrites_straight_line_code_only():
    src = "@njit(**_JIT)\ndef f(x, p, out):\n    a = x[0]\n    b = exp(a) * p[1]\n    out[0] = b + log(b)\n"
    lane, n_work = lane_function(src, "f_lanes", {"x": "O_XS", "p": "O_P", "out": "O_K"})
    # exp(a) in a loop of libm calls, the product in an arithmetic one, log(b) in a second call loop
    assert lane.count("for l in range(LANES)") == 4 and n_work == 3  # _lt0, b, _lt1 cross loops
    L = LANES  # rows are LANES apart in the block buffer
    ns = {"LANES": L, "O_XS": 0, "O_P": L, "O_K": 3 * L, "O_W": 4 * L, "exp": math.exp, "log": math.log}
    ns |= {"njit": lambda **k: lambda f: f, "_JIT": {}}
    exec(lane, ns)
    S = np.zeros(7 * L)
    S[0:2] = (0.3, -0.7)  # x[0] of lanes 0 and 1
    S[2 * L : 3 * L] = 1.0
    S[2 * L : 2 * L + 2] = (2.0, 3.0)  # p[1]
    ns["f_lanes"](S)
    assert S[3 * L] == math.exp(0.3) * 2.0 + math.log(math.exp(0.3) * 2.0)
    assert S[3 * L + 1] == math.exp(-0.7) * 3.0 + math.log(math.exp(-0.7) * 3.0)
    loop = "def g(x, out):\n    for i in range(3):\n        out[i] = x[i]\n"
    with pytest.raises(LaneFormatError, match="unsupported statement"):
        lane_function(loop, "g", {"x": "O_XS", "out": "O_K"})
    with pytest.raises(LaneFormatError, match="non-constant index"):
        lane_function("def g(x, out):\n    out[0] = x[x[0]]\n", "g", {"x": "O_XS", "out": "O_K"})


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86-64 instruction names")
def test_rhs_lane_loop_is_vectorized(unicycle):
    import numba

    lanes = lane_module_of(unicycle, RK4(), PD().bind(unicycle))
    options = {k: v for k, v in JIT_OPTIONS.items() if k != "cache"}
    fn = numba.njit(**options)(lanes.rhs_lanes_s.py_func)  # a fresh compile to read its assembly
    S = np.zeros(lanes.N_ROWS * LANES)
    fn(S)
    asm = next(iter(fn.inspect_asm().values()))
    packed = len(re.findall(r"^\s+v\w+pd\s", asm, re.M))  # packed-double AVX instructions
    scalar = len(re.findall(r"^\s+v\w+sd\s", asm, re.M))
    assert packed > 200 and packed > scalar, (packed, scalar)


def test_a_saturated_law_inside_another_is_refused():
    from appell.control.limits import Saturated

    with pytest.raises(InvalidInputError, match=r"Saturated\(Saturated\(\.\.\.\)\): give the torque"):
        Saturated(Saturated(PD(), torque_limit=1.0), torque_limit=2.0)


@pytest.mark.parametrize("name", ["tyre_unicycle", "tyre_unicycle_mf_lag"])
def test_tyre_models_on_the_lanes_equal_the_per_run_kernel(name):
    """Issue #27 item 4: the tyre models run on the lane kernels, bit for bit the per-run kernel.

    Their rhs is not straight-line code (the tyre component's scratch arrays); the lanes once
    refused them ("the model's rhs is not straight-line code") and the batch ran per run.
    The lanes call the model's own scalar kernel lane by lane.
    """
    from appell.models.registry import create_model

    model = create_model(name)
    X0 = np.stack([model.operating_point(speed=4.0)] * 11)  # not a multiple of LANES: a padded block
    X0[:, model.state_index("theta")] = np.linspace(-0.06, 0.06, 11)
    lanes = simulate_batch(model, X0, 0.3, 1e-3)
    per_run = simulate_batch(model, X0, 0.3, 1e-3, lanes=False)
    assert lanes.meta["kernel"] == "lanes" and per_run.meta["kernel"] == "per-run"
    assert list(lanes.status) == list(per_run.status)
    np.testing.assert_array_equal(lanes.n_steps, per_run.n_steps)
    for name_ in ("x_final", "u_final", "xdot_final", "peak_abs_x", "peak_abs_u", "energy_abs", "energy_net"):
        np.testing.assert_array_equal(getattr(lanes, name_), getattr(per_run, name_), err_msg=name_)


def test_path_follower_on_the_lanes_with_gains_per_run(unicycle):
    """Issue #27 item 4: a lane-change batch (torque limits per run) on the lanes = the per-run kernel.

    The follower's run-time array holds its tables; the lanes copy each lane's array once per
    block (not at every call), so each lane must see its own limits: the runs that differ
    only in their torque limit end apart, and each equals its per-run twin.
    """
    from appell.control.pathfollow import PathFollower, start_state
    from appell.maneuver import route

    rt = route("iso_lane_change")
    follower = PathFollower(rt.path, rt.speed, flywheel_rate_limit=300.0).bind(unicycle)
    limits = np.linspace(0.001, 0.01, 11)  # N m, 11 runs: a full block and a padded one
    X0 = np.stack([start_state(unicycle, rt.path, rt.speed.v_start, lateral=0.02)] * len(limits))
    G = np.repeat(limits[:, None], unicycle.n_inputs, axis=1)
    lanes = simulate_batch(unicycle, X0, 0.5, 1e-3, controller=follower, gains=G)
    per_run = simulate_batch(unicycle, X0, 0.5, 1e-3, controller=follower, gains=G, lanes=False)
    assert lanes.meta["kernel"] == "lanes" and per_run.meta["kernel"] == "per-run"
    assert list(lanes.status) == list(per_run.status)
    assert _rel(lanes.x_final, per_run.x_final) < 1e-13 and _rel(lanes.u_final, per_run.u_final) < 1e-13
    assert np.ptp(per_run.peak_abs_u[:, 0]) > 1e-3  # the limits bind differently run by run
    np.testing.assert_allclose(np.max(lanes.peak_abs_u, axis=1), np.max(per_run.peak_abs_u, axis=1), rtol=1e-13)
