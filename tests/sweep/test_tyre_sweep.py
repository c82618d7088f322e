"""Sweeps over a [tyre] base scenario: tyre.* axes and the friction-report columns (issue #14)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.cli import main
from appell.errors import ScenarioError
from appell.models.tyre_unicycle import MagicFormulaTyreUnicycle
from appell.scenario import load_scenario
from appell.sweep import load, load_sweep, spec_from_dict
from appell.sweep.rows import evaluate, metrics_from_solution
from appell.sweep.spec import TYRE_METRICS, resolve_path


def _base(t_final: float = 0.5, **solver: float) -> dict:
    base = load_scenario("table3-set3-asphalt").model_dump(mode="json")
    base["solver"].update(t_final=t_final, dt=2e-3, **solver)
    return base


def _same(a, b) -> bool:
    if isinstance(b, (str, bool, np.bool_)):
        return bool(a == b)
    if math.isnan(b):
        return math.isnan(a)
    return abs(a - b) <= 1e-9 * max(1.0, abs(b))


def test_tyre_rows_equal_the_single_runs_summary():
    spec = spec_from_dict(
        {
            "name": "mu-speed",
            "base": _base(),
            "axes": {"tyre.mu": {"values": [0.1, 0.8]}, "operating_point.speed": {"values": [4.0, 5.0]}},
        }
    )
    assert set(TYRE_METRICS) <= set(spec.metric_columns)
    df = evaluate(spec)
    assert df["slipped"].dtype == bool
    for i in range(spec.n_runs):
        sc = spec.scenario(i)
        sol = sc.run()  # one compiled simulate, the run `appell simulate` makes
        summary = sc.summary(sol)["tyre"]
        assert summary["mu"] == df["tyre.mu"][i]
        for c in TYRE_METRICS:
            ref = summary[c]
            ref = math.nan if ref is None else ref  # slip_onset_time without slip
            assert _same(df[c][i], ref), (i, c, df[c][i], ref)
        # every other column as the reference metrics of a full solution
        full = metrics_from_solution(sol, spec)
        for c in spec.metric_columns:
            assert _same(df[c][i], full[c]), (i, c)
    # ice slides from the first steps, asphalt does not (a number that can fail)
    ice, dry = df[df["tyre.mu"] == 0.1], df[df["tyre.mu"] == 0.8]
    assert ice["slipped"].all() and (ice["max_friction_use"] >= 0.99).all()
    assert not dry["slipped"].any() and dry["slip_onset_time"].isna().all()


@pytest.mark.slow
def test_relaxation_length_axis_changes_the_law_family_and_batches_per_family():
    spec = spec_from_dict(
        {"name": "lag", "base": _base(0.3), "axes": {"tyre.relaxation_length": {"values": [0.0, 0.05]}}}
    )
    classes = [spec.scenario(i).model_class() for i in range(2)]
    assert classes[0] is MagicFormulaTyreUnicycle and classes[1].lagged
    df = evaluate(spec)
    for i in range(2):
        sc = spec.scenario(i)
        summary = sc.summary(sc.run())["tyre"]
        for c in ("max_friction_use", "slip_fraction", "min_normal_force", "max_abs_slip_angle"):
            assert _same(df[c][i], summary[c]), (i, c)
    # the lag changes the run: the two rows differ
    assert abs(df["max_abs_slip_angle"][0] - df["max_abs_slip_angle"][1]) > 1e-6


def test_tyre_columns_read_the_saved_steps_of_the_run():
    """With [solver] save_every = 3 the friction report is over every third step, as `appell simulate` saves."""
    axes = {"tyre.mu": {"values": [0.1]}}
    every3 = spec_from_dict({"name": "s3", "base": _base(save_every=3), "axes": axes})
    every1 = spec_from_dict({"name": "s1", "base": _base(), "axes": axes})
    a, b = evaluate(every3), evaluate(every1)
    sc = every3.scenario(0)
    summary = sc.summary(sc.run())["tyre"]
    assert sc.solver.save_every == 3
    for c in ("max_friction_use", "slip_fraction", "slip_onset_time", "min_normal_force"):
        assert _same(a[c][0], summary[c]), c
    # the other columns do not depend on save_every (peaks over all steps, settling every 0.01 s)
    for c in every1.metric_columns:
        if c not in TYRE_METRICS:
            assert _same(a[c][0], b[c][0]), c


def test_tyre_axis_paths():
    cls = MagicFormulaTyreUnicycle
    assert resolve_path("tyre.mu", cls).canonical == "tyre.mu"
    assert resolve_path("tyre.shape_factor", cls).section == "tyre"
    with pytest.raises(ValueError, match=r"sweep it as tyre\.mu"):
        resolve_path("model.mu", cls)
    # relative axes scale the law's value (its default when the [tyre] section leaves it out)
    spec = spec_from_dict(
        {
            "name": "rel",
            "base": _base(),
            "axes": {"tyre.cornering_stiffness": {"values": [0.5, 2.0], "relative": True}},
        }
    )
    default = cls.tyre_class().cornering_stiffness
    assert np.allclose(spec.design()["tyre.cornering_stiffness"], [0.5 * default, 2.0 * default])
    assert spec.scenario(1).make_model().params["cornering_stiffness"] == pytest.approx(2.0 * default)


ICE = 'base = "table3-set3-ice"\n'
BAD = {
    "unknown-tyre-field": (
        'base = "table3-set3-ice"\n[axes."tyre.grip"]\nvalues = [0.3]\n',
        "axes.tyre.grip",
        "unknown axis",
    ),
    "tyre-field-in-model": (
        'base = "table3-set3-ice"\n[axes."model.mu"]\nvalues = [0.3]\n',
        "axes.model.mu",
        "tyre.mu",
    ),
    "no-tyre-section": ('base = "table3-set3"\n[axes."tyre.mu"]\nvalues = [0.3]\n', "axes.tyre.mu", "[tyre] section"),
    "linear-kind": (ICE + 'kind = "linear"\n[axes."tyre.mu"]\nvalues = [0.3]\n', "axes.tyre.mu", 'kind = "simulate"'),
    "negative-mu": (ICE + '[axes."tyre.mu"]\nvalues = [-0.5, 0.3]\n', "axes.tyre.mu", "tyre.mu"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_tyre_axis_is_one_line_exit_2(capsys, tmp_path, case):
    body, key, words = BAD[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(f'name = "bad"\n{body}')
    with pytest.raises(ScenarioError) as info:
        load_sweep(path)
    assert f": {key}:" in str(info.value) and words in str(info.value), str(info.value)
    try:
        main(["sweep", str(path), "--out", str(tmp_path / "o"), "--no-progress"])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and key in lines[0], err
    assert not (tmp_path / "o").exists()


def test_shipped_tyre_friction_sweep():
    spec = load_sweep("tyre-friction")
    assert spec.model_class is MagicFormulaTyreUnicycle
    assert spec.axis_names == ("tyre.mu", "operating_point.speed") and spec.n_runs == 101 * 101
    d = spec.design()
    assert d["tyre.mu"].min() == 0.1 and d["tyre.mu"].max() == 0.8
    assert spec.tyre_columns == TYRE_METRICS
    # its last run is the set-3 scenario at mu = 0.8, 7.5 m/s
    sc = spec.scenario(spec.n_runs - 1)
    assert sc.tyre["mu"] == 0.8 and sc.operating_point.speed == 7.5 and sc.initial.theta_deg == 15.0


def test_appell_sweep_on_a_tyre_base_writes_the_tyre_columns(capsys, tmp_path):
    path = tmp_path / "mu.toml"
    path.write_text(
        'name = "mu"\nbase = "table3-set3-ice"\n[axes."tyre.mu"]\nvalues = [0.1, 0.8]\n'
        '[axes."solver.t_final"]\nvalues = [0.2]\n'
    )
    try:
        main(["sweep", str(path), "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress"])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    assert code == 0, capsys.readouterr().err
    df = load(tmp_path / "o", require_complete=True)
    assert list(df["tyre.mu"]) == [0.1, 0.8]
    assert list(df["slipped"]) == [True, False]
    assert df["max_friction_use"][0] > 0.99 > df["max_friction_use"][1]
    assert (df["min_normal_force"] > 60.0).all()


def test_linear_sweep_on_a_tyre_base_approaches_the_no_slip_sweep():
    """A kind = "linear" sweep linearizes the [tyre] model of each run (its law, its PD law bound to it).

    With the stiffnesses scaled by 1e4 the closed loop's slowest root (the largest real part)
    is the no-slip one to 1e-3 (issue #14's stiff limit); the tyre modes are fast and damped.
    """
    from appell.models.tyre import LinearTyre

    stiff = LinearTyre()
    tyre = {
        "law": "linear",
        "mu": 0.8,
        "rolling_resistance": 0.0,  # it damps the tilt a little (-0.348 against -0.345 at 3 m/s)
        "longitudinal_stiffness": 1e4 * stiff.longitudinal_stiffness,
        "cornering_stiffness": 1e4 * stiff.cornering_stiffness,
        "camber_stiffness": 1e4 * stiff.camber_stiffness,
    }
    common = {"kind": "linear", "metrics": ["closed_loop"], "axes": {"operating_point.speed": {"values": [3.0, 5.0]}}}
    base = {"model": {"name": "unicycle"}, "controller": {"type": "pd"}}
    rows = evaluate(spec_from_dict({"name": "tyre-linear", "base": {**base, "tyre": tyre}, **common}))
    no_slip = evaluate(spec_from_dict({"name": "no-slip-linear", "base": base, **common}))
    np.testing.assert_allclose(rows["closed_max_re"], no_slip["closed_max_re"], atol=1e-3)
    assert np.all(no_slip["closed_max_re"] < 0)  # the PD law (72) stabilizes straight running
