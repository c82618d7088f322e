"""Shapes of the tyre laws of appell.models.tyre (issue #14, item 2)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from appell.errors import InvalidParameterError, ScenarioError
from appell.models.tyre import DEFAULT_LOAD, LinearTyre, MagicFormulaTyre, scale_stiffness, tyre_from_dict

LAWS = [LinearTyre(), MagicFormulaTyre(), MagicFormulaTyre(mu=0.1, curvature_factor=-0.5, shape_factor=1.6)]


@pytest.mark.parametrize("tyre", LAWS)
def test_linear_region_slope_is_the_stiffness(tyre):
    h = 1e-7
    fx, _ = tyre.forces(h, 0.0)
    _, fy = tyre.forces(0.0, h)
    assert fx / h == pytest.approx(tyre.longitudinal_stiffness, rel=1e-6)
    assert fy / h == pytest.approx(tyre.cornering_stiffness, rel=1e-6)
    # stiffness proportional to the load (forces per unit normal load)
    fx2, _ = tyre.forces(h, 0.0, load=2 * tyre.nominal_load)
    assert fx2 / h == pytest.approx(2 * tyre.longitudinal_stiffness, rel=1e-6)


def test_camber_stiffness_slope():
    tyre = LinearTyre(camber_stiffness=0.8 * DEFAULT_LOAD)
    _, fy = tyre.forces(0.0, 0.0, camber=1e-3)
    assert fy / 1e-3 == pytest.approx(0.8 * DEFAULT_LOAD)


@pytest.mark.parametrize("tyre", LAWS[1:])
def test_magic_formula_saturates_at_mu_n(tyre):
    N = 50.0
    kappa = np.linspace(-3, 3, 200001)
    fx, _ = tyre.forces(kappa, 0.0, load=N)
    assert np.max(np.abs(fx)) <= tyre.mu * N * (1 + 1e-12)
    assert np.max(np.abs(fx)) == pytest.approx(tyre.mu * N, rel=1e-6)
    # the peak sits at lambda = C tan(pi / 2C) for E = 0; far beyond it the force falls to sin(C pi/2)
    _, fy = tyre.forces(0.0, 1e4, load=N)
    assert abs(fy) < tyre.mu * N


def test_magic_formula_peak_slip_for_e_zero():
    tyre = MagicFormulaTyre(curvature_factor=0.0)
    C = tyre.shape_factor
    lam_peak = C * math.tan(math.pi / (2 * C))
    kappa_peak = lam_peak * tyre.mu * tyre.nominal_load / tyre.longitudinal_stiffness
    fx, _ = tyre.forces(kappa_peak, 0.0)
    assert fx == pytest.approx(tyre.mu * tyre.nominal_load, rel=1e-12)
    lower, _ = tyre.forces(0.9 * kappa_peak, 0.0)
    upper, _ = tyre.forces(1.1 * kappa_peak, 0.0)
    assert lower < fx and upper < fx


def test_combined_slip_friction_circle():
    tyre = MagicFormulaTyre(mu=0.5)
    N = tyre.nominal_load
    # slips of equal normalised magnitude in every direction give the same resultant force
    lam = 2.0
    phi = np.linspace(0, 2 * np.pi, 73)
    kappa = lam * np.cos(phi) * tyre.mu * N / tyre.longitudinal_stiffness
    s_y = lam * np.sin(phi) * tyre.mu * N / tyre.cornering_stiffness
    fx, fy = tyre.forces(kappa, s_y)
    F = np.hypot(fx, fy)
    assert np.ptp(F) < 1e-9 * F.max()
    assert np.all(F <= tyre.mu * N)
    # the force points along the stiffness-weighted slip
    assert np.allclose((fx + 1j * fy) / F, np.exp(1j * phi), atol=1e-9)
    # longitudinal slip takes lateral force away (combined slip)
    _, fy_pure = tyre.forces(0.0, 0.02)
    _, fy_comb = tyre.forces(0.1, 0.02)
    assert abs(fy_comb) < 0.5 * abs(fy_pure)


def test_linear_tyre_has_no_saturation():
    tyre = LinearTyre()
    fx, _ = tyre.forces(1.0, 0.0)
    assert fx == pytest.approx(tyre.longitudinal_stiffness)


def test_slips_follow_pacejka_practical_definitions():
    tyre = LinearTyre(low_speed=1e-3)
    kappa, s_y = tyre.slips(0.2, -0.5, 5.0)
    assert kappa == pytest.approx(-0.2 / 5.0, rel=1e-6)
    assert s_y == pytest.approx(0.5 / 5.0, rel=1e-6)


def test_relaxation_length_lag_time_constant():
    from scipy.integrate import solve_ivp

    tyre = LinearTyre(relaxation_length=0.12, low_speed=1e-6)
    V = 4.0
    tau = tyre.relaxation_time(V)
    assert tau == pytest.approx(0.12 / 4.0)
    sol = solve_ivp(
        lambda t, y: [tyre.lagged_slip_rate(y[0], 0.05, V)],
        (0, 10 * tau),
        [0.0],
        rtol=1e-11,
        atol=1e-14,
        dense_output=True,
    )
    # a first-order lag reaches 1 - 1/e of a step after one time constant
    from scipy.optimize import brentq

    t63 = brentq(lambda t: sol.sol(t)[0] - 0.05 * (1 - math.exp(-1)), 1e-6, 10 * tau)
    assert t63 == pytest.approx(0.12 / V, rel=1e-6)
    with pytest.raises(InvalidParameterError, match="relaxation_length"):
        LinearTyre().lagged_slip_rate(0.0, 0.1, 1.0)


def test_rolling_moment_opposes_rolling():
    tyre = LinearTyre(rolling_resistance=0.02)
    assert tyre.rolling_moment(100.0, 0.15, 5.0) == pytest.approx(-0.02 * 0.15 * 100.0)
    assert tyre.rolling_moment(100.0, 0.15, -5.0) == pytest.approx(0.02 * 0.15 * 100.0)


def test_scale_stiffness_scales_only_stiffness_fields():
    tyre = MagicFormulaTyre(camber_stiffness=10.0)
    big = scale_stiffness(tyre, 1e4)
    assert big.cornering_stiffness == 1e4 * tyre.cornering_stiffness
    assert big.longitudinal_stiffness == 1e4 * tyre.longitudinal_stiffness
    assert big.camber_stiffness == 1e5
    assert (big.mu, big.shape_factor, big.nominal_load) == (tyre.mu, tyre.shape_factor, tyre.nominal_load)
    assert tyre.scaled(10.0) == scale_stiffness(tyre, 10.0)
    assert dataclasses.replace(tyre, cornering_stiffness=1.0).cornering_stiffness == 1.0
    with pytest.raises(InvalidParameterError, match="factor"):
        scale_stiffness(tyre, -1.0)


@pytest.mark.parametrize(
    ("field", "value"), [("mu", 0.0), ("cornering_stiffness", -1.0), ("curvature_factor", 1.0), ("mu", math.nan)]
)
def test_bad_law_values_name_the_field(field, value):
    cls = MagicFormulaTyre
    with pytest.raises(InvalidParameterError, match=field):
        cls(**{field: value})


def test_tyre_from_dict():
    tyre = tyre_from_dict({"law": "magic_formula", "mu": 0.1, "cornering_stiffness": 500})
    assert isinstance(tyre, MagicFormulaTyre)
    assert (tyre.mu, tyre.cornering_stiffness) == (0.1, 500.0)
    assert isinstance(tyre_from_dict({}), LinearTyre)


@pytest.mark.parametrize(
    ("section", "needle"),
    [
        ({"law": "brush"}, "law='brush'"),
        ({"law": "linear", "shape_factor": 1.3}, "'shape_factor'"),
        ({"mu": "high"}, "mu='high'"),
        ({"mu": True}, "mu=True"),
        ({"mu": -0.1}, "mu=-0.1"),
    ],
)
def test_tyre_from_dict_errors_are_one_line_naming_the_key(section, needle):
    with pytest.raises(ScenarioError) as info:
        tyre_from_dict(section)
    text = str(info.value)
    assert needle in text and "\n" not in text and text.startswith("[tyre]")
