"""Rates of named coordinates on every model, whatever its state layout (issue #22, item 1).

The tyre unicycle appends its slip speeds after eq. 54's states; the flywheel-speed limit,
the run summary's peak flywheel speeds and the sweep columns ``peak_<coordinate>_dot`` must
read the rates of the named coordinates (``alpha``, ``beta``), not the states at an offset.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from appell.control.limits import Saturated
from appell.control.pd import PD
from appell.errors import InvalidStateError
from appell.maneuver.metrics import flywheel_rates
from appell.models.protocol import coordinate_rate
from appell.models.tyre_unicycle import TyreUnicycle
from appell.models.unicycle import Unicycle
from appell.scenario import Scenario
from appell.simulate import simulate


def _states(model, n=5, seed=3):
    rng = np.random.default_rng(seed)
    x = np.tile(model.operating_point(speed=4.0), (n, 1))
    x += rng.normal(scale=0.3, size=x.shape)
    return x


@pytest.mark.parametrize("cls", [Unicycle, TyreUnicycle])
def test_motor_rates_are_the_named_coordinates_rates(cls):
    """The limits' rate law (eq. 19) equals the rhs entries of alpha and beta at any state."""
    model = cls()
    x = _states(model)
    f = model.rhs(x, np.zeros((len(x), model.n_inputs)))
    rates = flywheel_rates(model, x)  # the compiled limits' law, run as NumPy code
    assert set(rates) == {"M_b", "M_s"}
    for inp, coordinate in model.motor_coordinates.items():
        np.testing.assert_allclose(rates[inp], f[:, model.state_index(coordinate)], rtol=1e-12, atol=1e-12)
    # and the bound Saturated law reads the same numbers
    sat = Saturated(PD(), flywheel_rate_limit=30.0).bind(model)
    r = sat._rates(x)
    np.testing.assert_allclose(r[:, 1], rates["M_b"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(r[:, 2], rates["M_s"], rtol=1e-12, atol=1e-12)


def test_coordinate_rate_refuses_what_is_not_a_coordinate():
    with pytest.raises(InvalidStateError, match="'v_sx' is not a coordinate of TyreUnicycle"):
        coordinate_rate(TyreUnicycle, "v_sx")
    with pytest.raises(InvalidStateError, match="'sigma1' is not a coordinate"):
        coordinate_rate(Unicycle, "sigma1")


def test_flywheel_limit_holds_on_the_tyre_model_as_on_the_no_slip_model():
    """flywheel_rate = 30 rad/s: both models keep their flywheels near 30 rad/s (before: 500 on the tyre)."""
    peaks = {}
    for cls in (Unicycle, TyreUnicycle):
        model = cls()
        x0 = model.operating_point(speed=5.0)
        x0[model.state_index("theta")] = 0.2
        sol = simulate(model, x0, 1.0, 1e-3, controller=Saturated(PD(), 5.0, 30.0))
        peaks[cls.__name__] = float(np.max(np.abs(sol["alpha_dot"])))
    # the body may back-drive a flywheel a little past its limit; without the limit law it runs off
    assert peaks["Unicycle"] < 40.0
    assert peaks["TyreUnicycle"] < 40.0, peaks


def _tyre_scenario(**limits):
    return Scenario.model_validate(
        {
            "model": {"name": "unicycle"},
            "tyre": {"law": "linear"},
            "controller": {"type": "pd"},
            "operating_point": {"speed": 5.0},
            "initial": {"theta_deg": 3.0},
            "solver": {"t_final": 0.5, "dt": 1e-3},
            "limits": limits,
        }
    )


def test_summary_peak_flywheel_speeds_on_the_tyre_model_are_those_of_the_samples():
    sc = _tyre_scenario(torque_Nm=5.0, flywheel_rate=30.0)
    sol = sc.run()
    act = sc.summary(sol)["actuators"]
    for inp, rate in (("M_b", "alpha_dot"), ("M_s", "beta_dot")):
        assert act["peak_flywheel_rate"][inp] == pytest.approx(float(np.max(np.abs(sol[rate]))), rel=1e-12)


def test_sweep_peak_flywheel_columns_on_the_tyre_model_are_those_of_the_samples():
    from appell.sweep import evaluate, spec_from_dict
    from appell.sweep.spec import SETTLE_DT

    spec = spec_from_dict(
        {
            "base": {
                "tyre": {"law": "linear"},
                "operating_point": {"speed": 5.0},
                "solver": {"t_final": 0.5},
                "limits": {"flywheel_rate": 30.0},
            },
            "axes": {"initial.theta_deg": {"values": [3.0, 8.0]}},
        }
    )
    df = evaluate(spec, threads=1)
    for i, row in df.iterrows():
        sol = spec.scenario(i).run()
        steps = np.rint(sol.t / float(sol.meta["dt"])).astype(np.int64)
        keep = (steps % int(round(SETTLE_DT / float(sol.meta["dt"]))) == 0) | (np.arange(len(sol.t)) == len(sol.t) - 1)
        for column, rate in (("peak_alpha_dot", "alpha_dot"), ("peak_beta_dot", "beta_dot")):
            assert row[column] == pytest.approx(float(np.max(np.abs(np.asarray(sol[rate])[keep]))), rel=1e-9)


def test_a_declared_flywheel_that_is_not_a_coordinate_is_refused():
    from appell.control.limits import motor_coordinates
    from appell.errors import ModelDefinitionError

    class OffsetUnicycle(Unicycle):
        motor_coordinates: ClassVar[dict[str, str]] = {"M_b": "sigma5", "M_s": "beta"}

    with pytest.raises(ModelDefinitionError, match=r"motor_coordinates\['M_b'\] = 'sigma5' is not a coordinate"):
        motor_coordinates(OffsetUnicycle)
    assert motor_coordinates(Unicycle) == {"M_b": "alpha", "M_s": "beta"}
