"""The flywheel rates' trig-free bounds, and the limits' tests that skip the rates below them.

The path follower and :class:`~appell.control.limits.Saturated` evaluate a flywheel's rate
(eq. 19: sines and cosines of the body's pitch on the unicycle) only where a bound of it
without trigonometric functions reaches the rate limit. These tests check the bound against
the rate at states far from any motion (every angle, large rates) and that the limits come
out as a law that always evaluates the rates gives them: below, at and beyond the limit.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import sympy as sm
from numba import njit

from appell.control.limits import Saturated, motor_coordinates, rate_bound
from appell.control.pathfollow import PathFollower, start_state
from appell.control.pd import PD
from appell.maneuver import route
from appell.maneuver.metrics import flywheel_rates
from appell.mechanics._runtime import namespace_source
from appell.models.protocol import coordinate_rate
from appell.models.tyre_unicycle import TyreUnicycle
from appell.models.unicycle import Unicycle

LIMIT = 300.0  # rad/s, the benchmark's flywheel rate limit


@pytest.mark.parametrize("cls", [Unicycle, TyreUnicycle])
def test_the_bound_holds_at_every_angle_and_has_no_trigonometry(cls) -> None:
    sym = cls.symbolic()
    state, params = list(sym.state), list(sym.params)
    rng = np.random.default_rng(7)
    n = 2000
    X = rng.normal(scale=50.0, size=(n, len(state)))
    X[:, len(cls.sigma_names) :] = rng.uniform(-math.pi, math.pi, size=(n, len(state) - len(cls.sigma_names)))
    p = cls().p
    for inp, coord in motor_coordinates(cls).items():
        rate = coordinate_rate(cls, coord)
        bound = rate_bound(rate)
        assert bound is not None and not bound.has(sm.sin, sm.cos), (inp, bound)
        f = sm.lambdify([state, params], [rate, bound], "numpy")
        r, b = (np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in f(X.T, p))
        assert np.all(np.abs(r) <= b), (inp, float(np.max(np.abs(r) - b)))
        # not loose: within a factor of the number of terms (3 on the unicycle) of the rate's size
        assert np.median(b / np.maximum(np.abs(r), 1e-9)) < 3.0


def test_the_bound_of_a_sum_of_trigonometric_terms_and_where_there_is_none() -> None:
    s, w, g = sm.symbols("s w g", real=True)
    assert (
        sm.simplify(rate_bound(sm.sin(g) ** 2 * s - 3 * sm.cos(g) * w) - (sm.Abs(s) + 3 * sm.Abs(w)) * (1 + 1e-12)) == 0
    )
    assert rate_bound(s / sm.cos(g)) is None  # 1 / cos is not at most 1
    assert rate_bound(sm.sqrt(1 - sm.sin(g) ** 2) * s) is None
    assert rate_bound(sm.sin(g) * (s + w)) is None  # not written expanded: its rounding is not the sum's
    positive = sm.Symbol("m", positive=True)
    assert rate_bound(positive * sm.sin(g) * s) is None  # Abs would drop the sign a run may give it


def _at_rate(model, x, target: float, inp: str = "M_b") -> np.ndarray:
    """``x`` with the balancing flywheel's rate moved to ``target`` (its own pseudo-velocity)."""
    x = np.array(x, dtype=float)
    i = model.state_names.index("sigma5")
    x[i] += target - flywheel_rates(model, x[None, :])[inp][0]
    return x


def _states_around_the_limit(model, x0):
    # far below, below with a bound above the limit (pitch nonzero), at and beyond, both signs
    rates = [0.5 * LIMIT, LIMIT * (1 - 1e-9), np.nextafter(LIMIT, 0.0), LIMIT, LIMIT * (1 + 1e-9), 1.5 * LIMIT]
    nan = np.array(x0, dtype=float)
    nan[model.state_names.index("sigma1")] = np.nan  # a state that is not a number: no block either way
    out = [nan]
    for sign in (1.0, -1.0):
        for r in rates:
            for pitch in (0.0, 0.4):
                x = np.array(x0, dtype=float)
                x[model.state_names.index("gamma")] = pitch
                x[model.state_names.index("sigma1")] += 40.0  # a rate term the bound takes at full size
                out.append(_at_rate(model, x, sign * r))
    return out


def _expected(model, u_free: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The limits' rule with the rates evaluated: no torque that spins a flywheel at its top speed further."""
    rates = flywheel_rates(model, x[None, :])
    u = u_free.copy()
    for k, name in enumerate(model.input_names):
        if name in rates:
            r = rates[name][0]
            if (r >= LIMIT and u[k] > 0) or (r <= -LIMIT and u[k] < 0):
                u[k] = 0.0
    return u


def _without_bounds(monkeypatch) -> None:
    """The models' rates as having no trig-free bound (-1): the kernels must evaluate them always."""
    from appell.control import limits

    real = limits._motor_rates_law

    def no_bounds(model, *, bounds=False):
        src = real(model, bounds=bounds)
        return re.sub(r"^(    u\[\d+\] = ).*$", r"\g<1>-1.0", src, flags=re.M) if bounds and src else src

    monkeypatch.setattr(limits, "_motor_rates_law", no_bounds)


@pytest.mark.parametrize("bounds", [True, False])
def test_the_path_follower_limits_as_with_the_rates(bounds, monkeypatch) -> None:
    if not bounds:
        _without_bounds(monkeypatch)
    model = Unicycle()
    rt = route("iso_lane_change")
    limited = PathFollower(rt.path, rt.speed, torque_limit=5.0, flywheel_rate_limit=LIMIT).bind(model)
    free = PathFollower(rt.path, rt.speed, torque_limit=5.0).bind(model)
    assert ("b1 = -1.0" in limited.kernel().source) != bounds  # without bounds: always the rates
    control = limited._kernel_function("control")  # numba, as the batches run it
    g = limited.kernel().gains
    x0 = start_state(model, rt.path, rt.speed.v_start)
    blocked = 0
    for x in _states_around_the_limit(model, x0):
        want = _expected(model, free.law(0.5, x), x)
        u = np.zeros(model.n_inputs)
        control(0.5, np.ascontiguousarray(x), model.p, g, u)
        np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(limited.law(0.5, x), want, rtol=1e-12, atol=1e-12)
        blocked += int(np.any((want == 0.0) & (free.law(0.5, x) != 0.0)))
    assert blocked >= 4  # the limit engaged at and beyond it (a test that cannot fail otherwise)


@pytest.mark.parametrize("bounds", [True, False])
def test_saturated_limits_as_with_the_rates(bounds, monkeypatch) -> None:
    if not bounds:
        _without_bounds(monkeypatch)
    model = Unicycle()
    sat = Saturated(PD(), torque_limit=50.0, flywheel_rate_limit=LIMIT).bind(model)
    assert ("b < 0.0" in sat.kernel().source) and (("-1.0" in sat.kernel().source) != bounds)
    kernel = sat.kernel()
    assert kernel is not None
    ns = {"np": np, "njit": njit, "_JIT": {}, "_NORC": {}, "_NORC_RHS": {}}
    ns |= {"N_STATES": model.n_states, "N_INPUTS": model.n_inputs}
    exec(compile(namespace_source(True) + kernel.source, "<Saturated>", "exec"), ns)
    free = PD().bind(model)
    blocked = 0
    for x in _states_around_the_limit(model, model.operating_point(speed=4.0)):
        u_free = np.clip(free.law(0.0, x), -50.0, 50.0)
        want = _expected(model, u_free, x)
        u = np.zeros(model.n_inputs)
        ns["control"](0.0, np.ascontiguousarray(x), model.p, kernel.gains, u)
        np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
        blocked += int(np.any((want == 0.0) & (u_free != 0.0)))
    assert blocked >= 4
