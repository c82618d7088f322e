"""Sweep rows with the settling time tracked in the kernels equal the saved-samples path.

:func:`appell.sweep.rows._simulate_rows` reads ``settle_time`` and the peak flywheel speeds
(``peak_alpha_dot``, ``peak_beta_dot``) from ``simulate_batch(save="final", settle=...)``
— the lane kernels — when no other column needs the samples; with
``_SETTLE_IN_KERNEL = False`` it saves every 0.01 s and reads them as before. The rows of
a small basin sweep and of a sweep with falls, runs that never leave the band, settle, or
end outside it are the same: ``settle_time`` exactly, every other float to 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest

import appell.sweep.rows as sweep_rows
from appell.papers.cao2024.studies import basin_specs
from appell.sweep import evaluate, spec_from_dict


def _varied():
    return spec_from_dict(
        {
            "base": {
                "operating_point": {"speed": 5.0},
                "controller": {"type": "pd", "gains": [15.0, 15.0, 30.0, 15.0, 2.0, 1.0]},
                "solver": {"t_final": 3.0},
                "limits": {"fall_angle_deg": 40.0},
            },
            "settle_band_deg": 2.0,
            "axes": {
                "initial.theta_deg": {"values": [-35.0, -8.0, 0.0, 3.0]},
                "initial.gamma_deg": {"values": [-30.0, 0.0, 1.0]},
            },
        }
    )


def _both(spec, monkeypatch):
    new = evaluate(spec)
    monkeypatch.setattr(sweep_rows, "_SETTLE_IN_KERNEL", False)
    old = evaluate(spec)
    monkeypatch.setattr(sweep_rows, "_SETTLE_IN_KERNEL", True)
    return new, old


def _assert_same_rows(new, old):
    assert list(new.columns) == list(old.columns)
    np.testing.assert_array_equal(new["status"].to_numpy(), old["status"].to_numpy())
    np.testing.assert_array_equal(new["settle_time"].to_numpy(float), old["settle_time"].to_numpy(float))
    for c in new.columns:
        if c in ("status", "settle_time") or new[c].dtype.kind != "f":
            continue
        a, b = new[c].to_numpy(float), old[c].to_numpy(float)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        ok = ~np.isnan(b)
        assert np.max(np.abs(a[ok] - b[ok]) / np.maximum(1.0, np.abs(b[ok])), initial=0.0) < 1e-12, c


@pytest.mark.parametrize("key", ["theta-gamma", "theta-psi"])
def test_basin_rows_are_those_of_the_saved_samples(key, monkeypatch):
    spec = basin_specs(n=3, t_final=2.0)[key]
    assert spec.needs_trajectories and {"peak_alpha_dot", "peak_beta_dot"} <= set(spec.metric_columns)
    new, old = _both(spec, monkeypatch)
    _assert_same_rows(new, old)
    assert len(new) == 9 and np.all(new["peak_alpha_dot"].iloc[[0, 8]] > 100.0)


def test_settle_cases_of_a_sweep_are_those_of_the_saved_samples(monkeypatch):
    new, old = _both(_varied(), monkeypatch)
    _assert_same_rows(new, old)
    st, status = new["settle_time"].to_numpy(float), new["status"].to_numpy()
    assert np.count_nonzero(status == "fell") == 2 and np.all(np.isnan(st[status == "fell"]))
    assert np.count_nonzero(st == 0.0) == 2  # theta0 = 0: never outside the band
    np.testing.assert_allclose(st[[10, 11]], [1.52, 1.47], atol=1e-12)  # settled
    assert np.count_nonzero((status == "finished") & np.isnan(st)) == 6  # outside at the end


def _spy(monkeypatch) -> list[dict]:
    import appell.simulate

    calls: list[dict] = []
    real = appell.simulate.simulate_batch

    def spy(*args, **kwargs):
        res = real(*args, **kwargs)
        calls.append({"save": kwargs.get("save"), "settle": kwargs.get("settle"), "kernel": res.meta["kernel"]})
        return res

    monkeypatch.setattr(appell.simulate, "simulate_batch", spy)
    return calls


def test_the_basin_runs_on_the_lanes(monkeypatch):
    calls = _spy(monkeypatch)
    evaluate(basin_specs(n=3, t_final=0.5)["theta-gamma"])
    assert [(c["save"], c["kernel"]) for c in calls] == [("final", "lanes")]
    band = calls[0]["settle"]
    assert band.states == ("theta", "gamma", "psi") and band.every == 10 and band.rates == ("alpha", "beta")


def test_a_torque_limited_sweep_rowss_on_the_lanes_with_the_saved_samples_rows(monkeypatch):
    limited = spec_from_dict(
        {
            "base": {"operating_point": {"speed": 5.0}, "solver": {"t_final": 2.0}, "limits": {"torque_Nm": 2.0}},
            "axes": {"initial.theta_deg": {"values": [1.0, 6.0, 9.0, 12.0, 25.0]}},
        }
    )
    assert "saturated_fraction_M_w" in limited.metric_columns
    calls = _spy(monkeypatch)
    new = evaluate(limited)  # the saturated fractions counted in the lane kernels at the 0.01 s samples
    assert [(c["save"], c["kernel"]) for c in calls] == [("final", "lanes")]
    assert dict(calls[0]["settle"].torque_limits) == {"M_w": 2.0, "M_b": 2.0, "M_s": 2.0}
    monkeypatch.setattr(sweep_rows, "_SETTLE_IN_KERNEL", False)
    old = evaluate(limited)
    assert [(c["save"], c["kernel"]) for c in calls[1:]] == [("all", "per-run")]
    _assert_same_rows(new, old)
    sat = new["saturated_fraction_M_b"].to_numpy(float)
    assert sat[0] == 0.0 and np.all(sat[2:] > 0.05), sat  # 2 N m bites from 9 degrees on
    assert set(new["status"]) == {"finished", "fell"}
