"""Friction use on a tyre model (issue #25, item 2: limits "friction use on a tyre model")."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")

from appell.errors import InvalidInputError
from appell.models.registry import create_model
from appell.optimal import Problem, casadi_friction_use, plan


@pytest.fixture(scope="module")
def tyre():
    return create_model("tyre_unicycle")


def test_the_bridge_gives_the_tyre_models_own_friction_use(tyre):
    use, square = casadi_friction_use(tyre), casadi_friction_use(tyre, squared=True)
    rng = np.random.default_rng(3)
    x0 = np.asarray(tyre.operating_point(speed=5.0))
    for _ in range(5):
        x = x0 + 0.05 * rng.standard_normal(tyre.n_states)
        u = rng.standard_normal(tyre.n_inputs)
        expected = float(tyre.friction_use(x[None], u[None])[0])
        assert expected > 0.01  # the slips are not zero: a real force
        assert float(use(x, u, tyre.p)) == pytest.approx(expected, rel=1e-10)
        assert float(square(x, u, tyre.p)) == pytest.approx(expected**2, rel=1e-10)


def test_a_no_slip_model_has_no_friction_use_to_limit(unicycle):
    problem = Problem(t_final=6.0, start={"speed": 5.0}, end={"y_G": 3.5}, limits={"friction_use": 0.5})
    with pytest.raises(InvalidInputError, match=r"limits\.friction_use: model 'unicycle' has no tyre contact"):
        plan(unicycle, problem)


#: A short, hard lane change of the tyre unicycle: 0.3 m in 1 s at 5 m/s (free: peak use 0.52).
#: The tyre's slip dynamics are stiff (an eigenvalue near -275 1/s): RK4 substeps of 5 ms.
SHORT = {"t_final": 1.0, "intervals": 10, "substeps": 20, "start": {"speed": 5.0}, "end": {"y_G": 0.3}}


@pytest.mark.slow
def test_a_friction_use_limit_holds_along_the_plan(tyre):
    free = plan(tyre, Problem(**SHORT, limits={"torque_Nm": 5.0}))
    assert tyre.friction_use(free.x, free.u).max() > 0.5  # measured 0.518
    limited = plan(tyre, Problem(**SHORT, limits={"torque_Nm": 5.0, "friction_use": 0.4}))  # about 35 s CPU
    assert limited.status == "Solve_Succeeded"
    use = tyre.friction_use(limited.x, limited.u)  # on every substep, by the model's own contact
    assert use.max() <= 0.4 + 1e-6 and use.max() > 0.399  # it binds
    assert limited.x[-1, tyre.state_index("y_G")] == pytest.approx(0.3, abs=1e-6)
    assert limited.limits["friction_use"] == 0.4
