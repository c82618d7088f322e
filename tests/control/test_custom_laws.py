"""User-written laws compiled into the solver loops, and the one check of PD gains.

A numba-compilable ``law(t, x, params)`` (:class:`CompiledFunction`) and sympy expressions
of the states (:class:`SymbolicController`) run compiled and agree with the Python
reference of the same law; a plain callable falls back to the reference with a note.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sm

from appell.control import PD, CompiledFunction, StateFeedback, SymbolicController
from appell.errors import InvalidInputError
from appell.models.rolling_disc import RollingDisc
from appell.simulate import simulate, simulate_batch

DEG = math.pi / 180
GAINS = [15.0, 15.0, 30.0, 15.0, 15.0, 15.0]


def balance_law(t, x, params):
    """A PD-like law on pitch, tilt and yaw using the pseudo-velocities, plus a time term."""
    return np.array(
        [
            params[0] * x[7] + params[1] * x[3],
            params[2] * x[6] + params[3] * x[0] + 0.1 * np.sin(5.0 * t),
            params[4] * x[8] + params[5] * x[2],
        ]
    )


def _sympy_law() -> SymbolicController:
    s1, s3, s4, th, ga, ps, t = sm.symbols("sigma1 sigma3 sigma4 theta gamma psi t")
    pw, dw, pb, db, p_s, ds = sm.symbols("pw dw pb db ps ds")
    exprs = [pw * ga + dw * s4, pb * th + db * s1 + sm.Rational(1, 10) * sm.sin(5 * t), p_s * ps + ds * s3]
    return SymbolicController(exprs, gains=dict(zip(["pw", "dw", "pb", "db", "ps", "ds"], GAINS)))


def _close(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


@pytest.mark.parametrize("method", ["rk4", "dop853"])
@pytest.mark.slow
def test_user_laws_run_compiled_and_match_the_reference(unicycle, method):
    x0 = unicycle.initial_state(5.0, 3 * DEG, 3 * DEG, 3 * DEG)
    reference = {"rk4": "rk4-python", "dop853": "dop853-scipy"}[method]
    user = CompiledFunction(balance_law, GAINS)
    symbolic = _sympy_law()
    runs = {}
    for label, law in (("numba", user), ("sympy", symbolic)):
        fast = simulate(unicycle, x0, 0.2, 1e-3, law, method=method)
        assert fast.meta["backend"] == "compiled", fast.meta.get("backend_reason")
        runs[label] = fast
    if method == "rk4":  # the same steps: compiled and reference agree to rounding
        for law, fast in ((user, runs["numba"]), (symbolic, runs["sympy"])):
            ref = simulate(unicycle, x0, 0.2, 1e-3, law, method=reference)
            assert ref.meta["backend"] == "python"
            assert _close(fast.x, ref.x) < 1e-12 and _close(fast.u, ref.u) < 1e-12
    # the two forms of one law agree with each other
    assert _close(runs["numba"].x, runs["sympy"].x) < 1e-12
    bound = symbolic.bind(unicycle)
    np.testing.assert_allclose(bound.law(0.3, x0), balance_law(0.3, x0, np.array(GAINS)), rtol=1e-14, atol=1e-14)


def test_symbolic_law_jacobian_and_batched_gains(unicycle):
    law = _sympy_law().bind(unicycle)
    x = unicycle.initial_state(5.0, 0.2, -0.1, 0.3)
    K = law.jacobian(x)
    K_fd = np.array([(law(x + e) - law(x - e)) / 2e-7 for e in np.eye(14) * 1e-7]).T
    np.testing.assert_allclose(K, K_fd, atol=1e-6)
    X0 = np.repeat(unicycle.initial_state(5.0, 3 * DEG)[None], 2, axis=0)
    G = np.array([GAINS, [12.0, 14.0, 28.0, 15.0, 13.0, 15.0]])
    res = simulate_batch(unicycle, X0, 0.2, 1e-3, controller=law, gains=G)
    other = SymbolicController(_sympy_law().expressions, gains=dict(zip(law.gain_names, G[1])))
    one = simulate(unicycle, X0[1], 0.2, 1e-3, other)
    np.testing.assert_array_equal(res.x_final[1], one.x[-1])


def test_plain_callable_uses_the_reference_with_a_note(unicycle):
    def law(x):
        return np.zeros(3)

    sol = simulate(unicycle, unicycle.initial_state(5.0), 0.01, 1e-3, law)
    assert sol.meta["backend"] == "python"
    assert "100x slower" in sol.meta["backend_reason"] and "CompiledFunction" in sol.meta["backend_reason"]
    with pytest.raises(InvalidInputError, match="cannot compile"):
        simulate_batch(unicycle, unicycle.initial_state(5.0), 0.01, 1e-3, controller=law)


def test_symbolic_law_refuses_unknown_symbols(unicycle):
    with pytest.raises(InvalidInputError, match="'k_unknown'"):
        SymbolicController([sm.Symbol("k_unknown"), 0, 0]).bind(unicycle)
    with pytest.raises(InvalidInputError, match="3 inputs"):
        SymbolicController([0]).bind(unicycle)


def test_pd_gains_are_checked_in_one_place(unicycle):
    with pytest.raises(InvalidInputError, match="gain p_w=nan"):
        PD(p_w=float("nan"))
    X0 = unicycle.initial_state(5.0)
    with pytest.raises(InvalidInputError, match="gain p_w=nan"):
        simulate_batch(unicycle, X0, 0.01, 1e-3, gains=[float("nan"), 1, 1, 1, 1, 1])
    with pytest.raises(InvalidInputError, match=r"unknown PD gain 'p_x'.*p_w, d_w, p_b, d_b, p_s, d_s"):
        PD(p_x=1.0).bind(unicycle)
    with pytest.raises(InvalidInputError, match="7 gains"):
        PD(*range(7)).bind(unicycle)
    with pytest.raises(InvalidInputError, match=r"expected \(6,\) or \(N, 6\)"):
        simulate_batch(unicycle, X0, 0.01, 1e-3, gains=[1.0, 2.0])
    with pytest.raises(InvalidInputError, match="declares no PD channels"):
        PD().bind(RollingDisc())
    with pytest.raises(InvalidInputError, match="not bound"):
        PD()(X0)
    # keyword gains fill the rest from the model's defaults (72)
    pd = PD(p_w=12.0, d_s=9.0).bind(unicycle)
    assert pd.gains == (12.0, 15.0, 30.0, 15.0, 15.0, 9.0) and pd.p_w == 12.0


def test_state_feedback_refuses_the_wrong_shape(unicycle):
    law = StateFeedback(np.zeros((2, 14)), np.zeros(14))
    with pytest.raises(InvalidInputError, match=r"\(3, 14\)"):
        simulate(unicycle, unicycle.initial_state(5.0), 0.01, 1e-3, law)
