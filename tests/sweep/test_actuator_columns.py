"""Actuator use in every sweep row (issue #13): saturation fractions and peak flywheel speeds.

A sweep row (batched compiled solver, samples every 0.01 s) is compared with the same run
simulated alone (:meth:`appell.scenario.Scenario.run`) and read from its saved trajectory.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.maneuver.metrics import saturation_fractions
from appell.sweep import evaluate, metrics_from_solution, spec_from_dict
from appell.sweep.spec import SETTLE_DT


def _spec(limits: dict | None = None, axes: dict | None = None):
    base: dict = {"operating_point": {"speed": 5.0}, "solver": {"t_final": 3.0}}
    if limits is not None:
        base["limits"] = limits
    return spec_from_dict(
        {
            "base": base,
            "axes": axes or {"initial.theta_deg": {"values": [1.0, 15.0]}, "model.m": {"values": [2.0, 4.0]}},
        }
    )


def _every_10ms(sol) -> np.ndarray:
    """The samples a sweep keeps: every SETTLE_DT, plus the last one."""
    dt = float(sol.meta["dt"])
    steps = np.rint(sol.t / dt).astype(np.int64)
    every = int(round(SETTLE_DT / dt))
    return (steps % every == 0) | (np.arange(len(sol.t)) == len(sol.t) - 1)


def test_saturation_fraction_of_a_row_equals_the_saved_trajectory():
    spec = _spec({"torque_Nm": 5.0})
    cols = [f"saturated_fraction_{n}" for n in ("M_w", "M_b", "M_s")]
    assert set(cols) <= set(spec.metric_columns)
    assert {"peak_alpha_dot", "peak_beta_dot"} <= set(spec.metric_columns)
    df = evaluate(spec, threads=1)
    fractions = df[cols].to_numpy()
    # the runs differ: some motors never saturate, some always, some part of the time
    assert np.any(fractions == 0.0) and np.any((fractions > 0.0) & (fractions < 1.0))
    for i, row in df.iterrows():
        sol = spec.scenario(i).run()
        keep = _every_10ms(sol)
        direct = saturation_fractions(sol.u[keep], [5.0, 5.0, 5.0])
        ref = metrics_from_solution(sol, spec)
        assert row["status"] == sol.status
        for j, c in enumerate(cols):
            assert row[c] == pytest.approx(direct[j], abs=1e-12), (i, c)
            assert row[c] == pytest.approx(ref[c], abs=1e-12), (i, c)
        # peak flywheel speeds: the derived rates alpha', beta' (eq. 19) of the saved run
        for c, rate in (("peak_alpha_dot", "alpha_dot"), ("peak_beta_dot", "beta_dot")):
            assert row[c] == pytest.approx(float(np.max(np.abs(np.asarray(sol[rate])[keep]))), rel=1e-9), (i, c)
        # the single run's summary over all steps bounds the 10 ms samples' peak
        assert row["peak_alpha_dot"] <= sol.meta["actuators"]["peak_flywheel_rate"]["M_b"] + 1e-9


def test_columns_follow_the_limits_of_the_sweep():
    free = _spec()
    assert not [c for c in free.metric_columns if c.startswith("saturated_fraction_")]
    assert {"peak_alpha_dot", "peak_beta_dot"} <= set(free.metric_columns)
    one = _spec({"torque_Nm": {"M_b": 4.0}})
    assert [c for c in one.metric_columns if c.startswith("saturated_")] == ["saturated_fraction_M_b"]
    swept = _spec(axes={"limits.torque_Nm": {"values": [2.0, 6.0]}})
    assert [c for c in swept.metric_columns if c.startswith("saturated_")] == [
        "saturated_fraction_M_w",
        "saturated_fraction_M_b",
        "saturated_fraction_M_s",
    ]
    # a sweep that lists its metrics still records the actuator columns (and keeps the samples)
    listed = spec_from_dict(
        {
            "base": {"solver": {"t_final": 1.0}, "limits": {"torque_Nm": 5.0}},
            "axes": {"initial.theta_deg": {"values": [1.0]}},
            "metrics": ["peak_torques"],
        }
    )
    assert "settle_time" not in listed.metric_columns and listed.needs_trajectories
    assert "saturated_fraction_M_w" in listed.metric_columns and "peak_beta_dot" in listed.metric_columns


def test_torque_limit_axis_gives_each_run_its_own_fraction():
    spec = _spec(axes={"limits.torque_Nm": {"values": [0.5, 50.0]}, "initial.theta_deg": {"values": [10.0]}})
    df = evaluate(spec, threads=1).set_index("limits.torque_Nm")
    assert df.loc[50.0, "saturated_fraction_M_b"] == 0.0 and df.loc[0.5, "saturated_fraction_M_b"] > 0.0
    for limit in (0.5, 50.0):
        sol = spec.scenario(int(np.nonzero(spec.design()["limits.torque_Nm"] == limit)[0][0])).run()
        keep = _every_10ms(sol)
        assert df.loc[limit, "saturated_fraction_M_b"] == pytest.approx(
            float(np.mean(np.abs(sol.u[keep, 1]) >= limit * (1 - 1e-6))), abs=1e-12
        )
        assert math.isfinite(df.loc[limit, "peak_alpha_dot"])


def test_batch_actuator_columns_need_saved_samples():
    from appell.control import PD
    from appell.control.limits import Saturated
    from appell.errors import InvalidInputError
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate, simulate_batch
    from appell.sweep import batch_actuator_columns

    model = Unicycle()
    ctrl = Saturated(PD(), torque_limit=3.0).bind(model)
    X0 = np.stack([model.initial_state(speed=5.0, theta=math.radians(a), gamma=math.radians(a)) for a in (2, 12)])
    res = simulate_batch(model, X0, 2.0, 1e-3, controller=ctrl, save="all", save_every=10)
    got = batch_actuator_columns(res, [3.0, 3.0, 3.0])
    for i in range(2):
        sol = simulate(model, X0[i], 2.0, 1e-3, controller=ctrl, save_every=10)
        sat = saturation_fractions(sol.u, [3.0, 3.0, 3.0])
        assert got["saturated_fraction_M_b"][i] == pytest.approx(sat[1], abs=1e-12)
        assert got["peak_beta_dot"][i] == pytest.approx(float(np.max(np.abs(sol["beta_dot"]))), rel=1e-9)
    assert got["saturated_fraction_M_b"][0] < got["saturated_fraction_M_b"][1]
    final = simulate_batch(model, X0, 2.0, 1e-3, controller=ctrl)
    with pytest.raises(InvalidInputError, match="save='all'"):
        batch_actuator_columns(final, [3.0, 3.0, 3.0])
