"""Sweeps over sampled-data control (issue #24): ``sampling.*`` axes, one batch per rate and delay."""

from __future__ import annotations

import numpy as np
import pytest

from appell.errors import ScenarioError
from appell.sweep import evaluate, spec_from_dict


def _spec(axes: dict, sampling: dict | None = None, solver: dict | None = None):
    base: dict = {
        "operating_point": {"speed": 5.0},
        "initial": {"theta_deg": 8.0, "gamma_deg": 8.0, "psi_deg": 8.0},
        "solver": {"t_final": 2.0, **(solver or {})},
        "sampling": sampling or {"rate_hz": 500.0},
    }
    return spec_from_dict({"name": "sampled", "kind": "simulate", "base": base, "axes": axes})


def test_a_rate_axis_runs_each_rate_with_its_own_step_and_matches_single_runs():
    spec = _spec({"sampling.rate_hz": {"values": [60.0, 300.0, 1000.0]}, "sampling.delay_samples": {"values": [0, 1]}})
    df = evaluate(spec, threads=1)
    assert len(df) == 6
    for i, row in df.iterrows():
        sc = spec.scenario(i)
        # a base without [solver] dt: each run takes the step of its own rate
        assert sc.solver.dt == pytest.approx(sc.sampling.step())
        assert isinstance(sc.sampling.delay_samples, int)
        sol = sc.run()
        assert row["status"] == sol.status, (i, row["sampling.rate_hz"], row["sampling.delay_samples"])
        assert row["t_end"] == pytest.approx(float(sol.t[-1]), abs=1e-9)
        if sol.status == "finished":
            assert row["peak_M_b"] == pytest.approx(float(np.max(np.abs(sol["M_b"]))), rel=1e-9)
    fast = df[df["sampling.rate_hz"] == 1000.0]
    slow = df[df["sampling.rate_hz"] == 60.0]
    assert set(fast["status"]) == {"finished"}
    assert set(slow["status"]) != {"finished"}


def test_a_given_step_that_does_not_divide_a_rate_on_the_axis_is_refused():
    spec_args = ({"sampling.rate_hz": {"values": [250.0, 300.0]}},)
    with pytest.raises(ScenarioError, match=r"axes.sampling.rate_hz: sampling.rate_hz = 300 .*solver.dt"):
        _spec(*spec_args, solver={"dt": 1e-3}).check_design()


def test_a_sampling_axis_is_not_a_linear_axis():
    with pytest.raises(ScenarioError, match="sampling"):
        spec_from_dict({"kind": "linear", "axes": {"sampling.rate_hz": {"values": [100.0, 200.0]}}})


def test_a_chosen_step_survives_copies_and_a_spec_built_from_a_scenario():
    from appell.scenario import Scenario

    sc = Scenario.model_validate({"sampling": {"rate_hz": 300.0}, "solver": {"t_final": 1.0}})
    assert sc.step_chosen and "dt" not in sc.model_dump()["solver"]
    assert Scenario.model_validate(sc) is sc and sc.step_chosen  # an instance is kept as it is
    assert sc.model_copy().step_chosen
    spec = spec_from_dict({"kind": "simulate", "base": sc, "axes": {"sampling.rate_hz": {"values": [300.0, 700.0]}}})
    assert spec.base.step_chosen
    steps = [spec.scenario(i).solver.dt for i in range(2)]
    assert steps == pytest.approx([1 / 1200, 1 / 1400])
    given = Scenario.model_validate({"sampling": {"rate_hz": 500.0}, "solver": {"dt": 1e-3, "t_final": 1.0}})
    assert not given.step_chosen and given.model_dump()["solver"]["dt"] == 1e-3
