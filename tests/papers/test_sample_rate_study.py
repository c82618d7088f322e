"""The sample-rate study (issue #24, item 6): sampled runs over (rate, delay, noise scale) on Dask."""

from __future__ import annotations

import json

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.papers.cao2024.sampling_study import default_rates, noise_scaled, sample_rate, sample_rate_spec


def test_the_study_brackets_the_linear_minimum_and_its_rows_are_single_runs(tmp_path):
    from appell.sweep import local_cluster

    with local_cluster(1) as cluster:
        res = sample_rate(
            tmp_path / "s", rates=[150.0, 250.0, 500.0], delays=(0, 1), scheduler=cluster.scheduler_address,
            progress=False,
        )  # fmt: skip
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert s == json.loads(json.dumps(res.summary, default=float))
    zoh, late = s["delays"]["0"], s["delays"]["1"]
    # the linear minimum (203 Hz, 408 Hz) lies between the last failing and the first settling rate
    assert zoh["noise-1"]["lowest_settled_rate_hz"] == 250.0 and 150.0 < zoh["linear_minimum_hz"] < 250.0
    assert late["noise-1"]["lowest_settled_rate_hz"] == 500.0 and 250.0 < late["linear_minimum_hz"] < 500.0
    assert zoh["noise-1"]["success"] == {"150": False, "250": True, "500": True}
    df = res.data["noise-1"]
    spec = sample_rate_spec(rates=[150.0, 250.0, 500.0], delays=(0, 1))
    for i, row in df.iterrows():
        sol = spec.scenario(int(row["run_id"]) if "run_id" in row else i).run()
        assert sol.meta["controller"].startswith("Sampled(")
        assert row["status"] == sol.status
    assert all(p.exists() for p in res.figures)
    assert "0 delay: 250 Hz (linear 203 Hz)" in s["headline"]


def test_each_rate_takes_its_own_step():
    spec = sample_rate_spec(rates=[300.0, 700.0], delays=(0,))
    for i, rate in enumerate((300.0, 700.0)):
        sc = spec.scenario(i)
        assert sc.sampling.rate_hz == rate
        ratio = 1.0 / (rate * sc.solver.dt)
        assert sc.solver.dt <= 1e-3 and abs(ratio - round(ratio)) < 1e-9


def test_a_noise_scale_needs_noise_to_scale():
    spec = sample_rate_spec(rates=[500.0], delays=(0,))
    assert noise_scaled(spec.base, 1.0) is spec.base
    with pytest.raises(InvalidInputError, match=r"noise scale 2 multiplies the sensors' noise, but"):
        sample_rate_spec(rates=[500.0], delays=(0,), noise_scale=2.0)
    for bad in (0.0, -1.0, float("inf"), float("nan"), True):
        with pytest.raises(InvalidInputError, match="positive finite"):
            noise_scaled(spec.base, bad)

    class _Section:
        def __init__(self, density):
            self.density = density

        def noise_scaled(self, scale):
            return _Section(self.density * scale)

    class _Base:
        sensors = _Section(0.01)

        def model_copy(self, update):
            out = _Base()
            out.sensors = update["sensors"]
            return out

    # a section that offers noise_scaled gets the scale
    assert noise_scaled(_Base(), 3.0).sensors.density == pytest.approx(0.03)


def test_default_rates_are_whole_hertz_between_the_ends():
    rates = default_rates(12)
    assert rates[0] == 100.0 and rates[-1] == 2000.0 and len(rates) == 12
    assert all(float(r).is_integer() for r in rates) and np.all(np.diff(rates) > 0)
    with pytest.raises(InvalidInputError):
        sample_rate_spec(rates=[500.0], delays=(-1,))
