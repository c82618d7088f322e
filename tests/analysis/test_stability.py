"""Eigenvalues, critical speeds, root loci, transfer functions, controllability (4.1, C–D)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.analysis import (
    controllability,
    critical_speed,
    critical_speed_closed_form,
    eigen_analysis,
    open_loop_polynomial,
    root_locus,
    tilt_eigenvalues,
    transfer_functions,
    transfer_functions_closed_form,
)
from appell.errors import InvalidInputError
from appell.models.unicycle import TABLE_2, Unicycle


def test_open_loop_eigenvalues_at_5_m_s(unicycle):
    ea = eigen_analysis(unicycle, speed=5.0)
    pitch = sorted(m.eigenvalue.real for m in ea.by_label("pitch"))
    tilt = sorted(m.eigenvalue.imag for m in ea.by_label("tilt/yaw"))
    assert pitch == pytest.approx([-7.2494, 7.2494], abs=5e-5)
    assert tilt == pytest.approx([-14.5776, 14.5776], abs=5e-5)
    assert all(abs(m.eigenvalue.real) < 1e-9 for m in ea.by_label("tilt/yaw"))
    # ten zero eigenvalues (eq. 62)
    assert np.sum(np.abs(ea.eigenvalues) < 1e-6) == 10


def test_eigenvectors_and_labels(unicycle):
    """Appendix C: the pitch pair has no tilt component and the tilt pair no pitch one."""
    ea = eigen_analysis(unicycle, speed=5.0)
    iθ, iγ = unicycle.state_index("theta"), unicycle.state_index("gamma")
    for m in ea.by_label("pitch"):
        assert abs(m.eigenvector[iθ]) < 1e-9 and abs(m.eigenvector[iγ]) > 1e-3
        np.testing.assert_allclose(ea.A @ m.eigenvector, m.eigenvalue * m.eigenvector, atol=1e-8)
    for m in ea.by_label("tilt/yaw"):
        assert abs(m.eigenvector[iγ]) < 1e-9 and abs(m.eigenvector[iθ]) > 1e-3


@pytest.mark.parametrize("point", [(5.0, 0.0, 0.0), (3.0, 30.0, 30.0), (7.0, 100.0, -40.0)])
def test_characteristic_polynomial_eq_66_trace_and_zero_sum(unicycle, point):
    A, _ = unicycle.linearize(*point)
    a = lambda i, j: A[i - 1, j - 1]  # noqa: E731
    eq66 = [
        1.0,
        0.0,
        -(a(1, 3) * a(3, 1) + a(1, 4) * a(4, 1) + a(3, 4) * a(4, 3) + a(1, 7) + a(4, 8)),
        -(a(1, 3) * a(3, 4) * a(4, 1) + a(1, 4) * a(3, 1) * a(4, 3)),
        a(1, 3) * a(3, 1) * a(4, 8) + a(1, 7) * a(3, 4) * a(4, 3) + a(1, 7) * a(4, 8),
    ]
    poly = open_loop_polynomial(A, unicycle)
    np.testing.assert_allclose(poly, eq66, rtol=1e-9, atol=1e-9 * max(abs(c) for c in eq66))
    assert np.trace(A) == pytest.approx(0.0, abs=1e-12)
    ea = eigen_analysis(unicycle, *point)
    assert abs(np.sum(ea.nonzero_eigenvalues)) < 1e-8
    # full characteristic polynomial = quartic * lambda^10 (eqs. 62, 66)
    full = np.poly(A)
    np.testing.assert_allclose(full[:5], eq66, rtol=1e-6, atol=1e-6 * max(abs(c) for c in eq66))


def test_eq_62_at_rest_flywheels(unicycle):
    A, _ = unicycle.linearize(5.0)
    a = lambda i, j: A[i - 1, j - 1]  # noqa: E731
    for name in ((1, 4), (2, 1), (2, 3), (3, 4), (4, 1), (4, 3)):
        assert a(*name) == 0.0
    lam = eigen_analysis(unicycle, 5.0).nonzero_eigenvalues
    want = [math.sqrt(a(4, 8)), -math.sqrt(a(4, 8))]
    tilt = np.sqrt(complex(a(1, 3) * a(3, 1) + a(1, 7)))
    for w in [*want, tilt, -tilt]:  # eq. 63
        assert np.min(np.abs(lam - w)) < 1e-9


def test_critical_speeds_of_the_paper(unicycle):
    assert critical_speed(unicycle) == pytest.approx(1.51, abs=0.005)
    assert critical_speed(unicycle, omega_b=30.0, omega_s=30.0) == pytest.approx(1.34, abs=0.005)
    assert critical_speed(unicycle, omega_b=100.0, omega_s=100.0) == 0.0


def test_numeric_critical_speed_agrees_with_eq_64():
    rng = np.random.default_rng(3)
    for _ in range(3):
        params = {k: v * rng.uniform(0.7, 1.3) for k, v in TABLE_2.items()}
        params["J_y"] = params["J_x"]  # a rigid body: the triangle inequality of the inertias holds
        model = Unicycle(**params)
        closed = critical_speed_closed_form(model)
        numeric = critical_speed(model, closed_form=False)
        assert numeric == pytest.approx(closed, rel=1e-6)
        # just below it the tilt pair has a positive real root, just above none
        assert np.max(tilt_eigenvalues(model, 0.99 * closed).real) > 1e-3
        assert np.max(tilt_eigenvalues(model, 1.01 * closed).real) < 1e-8


def test_oscillation_frequency_at_10_m_s(unicycle):
    tilt = tilt_eigenvalues(unicycle, 10.0)
    assert abs(tilt[0].imag) / (2 * math.pi) == pytest.approx(4.8, abs=0.05)


def test_root_locus_data_and_speed(unicycle):
    rl = root_locus(unicycle, v_max=10.0, n=1000)
    assert rl.pitch.shape == (1000, 2) and rl.tilt.shape == (1000, 2)
    # the pitch pair does not depend on v* at omega* = 0 (section 4.1)
    np.testing.assert_allclose(rl.pitch.real, np.tile([-7.24938, 7.24938], (1000, 1)), atol=1e-4)
    below = rl.speeds < rl.critical_speed - 1e-3
    above = rl.speeds > rl.critical_speed + 1e-3
    assert np.all(np.max(rl.tilt[below].real, axis=1) > 0)
    assert np.all(np.abs(rl.tilt[above].real) < 1e-8)
    # omega* = 100: tilt complex with negative real part over the whole range (Fig. 5)
    rl100 = root_locus(unicycle, 100.0, 100.0, v_min=0.1, v_max=10.0, n=50)
    assert np.all(rl100.tilt.real < 0) and np.all(np.abs(rl100.tilt.imag) > 0)
    assert np.all(np.isreal(rl100.pitch))


def test_transfer_functions_state_space_vs_closed_form(unicycle):
    ss = transfer_functions(unicycle, speed=5.0)
    cf = transfer_functions_closed_form(unicycle, speed=5.0)
    for key, info in ss.items():
        other = cf[key]
        assert info.is_zero == other.is_zero, key
        if info.is_zero:
            continue
        w = np.array([0.3j, 2.0j, 10.0 + 1.0j, 50.0j])
        np.testing.assert_allclose(info.tf(w), other.tf(w), rtol=1e-7)
        np.testing.assert_allclose(np.sort_complex(info.zeros), np.sort_complex(other.zeros), atol=1e-6)
    assert ss[("M_s", "psi")].non_minimum_phase
    assert [k for k, i in ss.items() if i.non_minimum_phase] == [("M_s", "psi")]
    pitch = ss[("M_w", "gamma")].poles
    assert np.sort(pitch.real) == pytest.approx([-7.2494, 7.2494], abs=1e-4)
    assert ss[("M_w", "theta")].is_zero and ss[("M_w", "psi")].is_zero


def test_not_controllable_at_the_linear_level(unicycle):
    A, B = unicycle.linearize(5.0)
    c = controllability(A, B, unicycle.state_names)
    assert c.rank == 11 and not c.controllable
    assert len(c.uncontrollable_eigenvalues) == 3
    assert np.all(np.abs(c.uncontrollable_eigenvalues) < 1e-6)
    # the uncontrollable directions are invariant and untouched by B
    U = c.uncontrollable_directions
    assert np.allclose(U.T @ B, 0, atol=1e-9)


def test_bad_input_in_analysis(unicycle):
    with pytest.raises(InvalidInputError, match="omega_b"):
        critical_speed(unicycle, omega_b=float("nan"))
    with pytest.raises(InvalidInputError, match="v_max"):
        root_locus(unicycle, v_max=-1.0)


# ---------------------------------------------------------------- mode labels (issue 22, item 3)
def _conjugate_groups(modes):
    """Pairs of modes whose eigenvalues are complex conjugates."""
    complex_modes = [m for m in modes if abs(m.eigenvalue.imag) > 1e-9]
    return [
        (a, b)
        for i, a in enumerate(complex_modes)
        for b in complex_modes[i + 1 :]
        if abs(a.eigenvalue - b.eigenvalue.conjugate()) < 1e-9 * max(1.0, abs(a.eigenvalue))
    ]


def test_conjugate_pair_shares_its_label_where_the_flywheels_mix_the_modes(unicycle):
    """v* = 0.4 m/s, omega* = 50 rad/s: the pair -4.48 +- 1.08i once got 'tilt/yaw' and 'pitch'."""
    from appell.analysis.linear import MIXED_LABEL, MODE_MIX_THRESHOLD

    ea = eigen_analysis(unicycle, 0.4, 50.0, 50.0)
    (a, b), *_ = _conjugate_groups(ea.modes)
    assert a.eigenvalue == pytest.approx(complex(-4.4794, 1.0840), abs=1e-4) or a.eigenvalue == pytest.approx(
        complex(-4.4794, -1.0840), abs=1e-4
    )
    assert a.label == b.label
    # its eigenvector is 38 % pitch, 62 % tilt (|gamma| / (|gamma| + |theta|)): mixed, and said so
    iγ, iθ = unicycle.state_index("gamma"), unicycle.state_index("theta")
    share = abs(a.eigenvector[iγ]) / (abs(a.eigenvector[iγ]) + abs(a.eigenvector[iθ]))
    assert MODE_MIX_THRESHOLD < share < 1 - MODE_MIX_THRESHOLD
    assert a.label == MIXED_LABEL
    for m in ea.modes:  # every eigenvector is one of A
        np.testing.assert_allclose(ea.A @ m.eigenvector, m.eigenvalue * m.eigenvector, atol=1e-8)


def test_analyze_command_prints_one_label_for_the_pair(capsys):
    from appell.cli import main

    try:
        main(["analyze", "--speed", "0.4", "--omega-b", "50", "--omega-s", "50"])
    except SystemExit as exc:
        assert not exc.code
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if "4.4794" in line]
    assert len(rows) == 2, out
    labels = {row.split("│")[1].strip() for row in rows}
    assert labels == {"pitch+tilt"}, out


@pytest.mark.parametrize("seed", range(3))
def test_conjugate_members_always_share_labels(unicycle, seed):
    """Property: at random speeds and spin rates, the members of every conjugate pair agree."""
    rng = np.random.default_rng(seed)
    n_pairs = 0
    for _ in range(40):
        v, wb, ws = rng.uniform(0.0, 10.0), rng.uniform(-120.0, 120.0), rng.uniform(-120.0, 120.0)
        if rng.random() < 0.5:
            ws = wb  # the stability map's diagonal
        ea = eigen_analysis(unicycle, v, wb, ws)
        assert len(ea.modes) == 4
        for a, b in _conjugate_groups(ea.modes):
            n_pairs += 1
            assert a.label == b.label, (v, wb, ws, a, b)
        assert {m.label for m in ea.modes} <= {"pitch", "tilt/yaw", "pitch+tilt"}
    assert n_pairs > 10  # the property was exercised


def test_stability_map_has_no_island_from_labelling(unicycle):
    """The map's colour (tilt_max_re) and its classification (tilt_stable) agree at every point,
    and at each spin rate the tilt is stable on one interval of speeds above v*_cr."""
    from appell.analysis import linear_metrics
    from appell.analysis.stability import NEUTRAL_TOLERANCE

    speeds = np.linspace(0.0, 10.0, 101)
    for w in np.linspace(0.0, 100.0, 11):
        d = linear_metrics(unicycle, speeds, omega_b=w, omega_s=w)
        # unstable is painted red (Re > 0), stable blue or white (Re <= neutral)
        assert (d["tilt_max_re"][~d["tilt_stable"]] > 0).all(), w
        assert (d["tilt_max_re"][d["tilt_stable"]] <= NEUTRAL_TOLERANCE * 1e3).all(), w
        stable = d["tilt_stable"]
        first = int(np.argmax(stable))
        assert stable[first:].all(), (w, stable)  # no island below the boundary
        vcr = critical_speed(unicycle, w, w)
        assert speeds[first] >= vcr - 1e-12 and (first == 0 or speeds[first - 1] < vcr)


def test_root_locus_split_never_separates_a_conjugate_pair(unicycle):
    """At v* = 0, omega* = 50 rad/s the roots are +-4.62 +- 0.49i: each pair stays together."""
    from appell.analysis import pitch_tilt_pairs

    pitch, tilt = pitch_tilt_pairs(unicycle, [0.0], 50.0, 50.0)
    np.testing.assert_allclose(pitch[0], [4.62205 - 0.48938j, 4.62205 + 0.48938j], atol=1e-5)
    np.testing.assert_allclose(tilt[0], [-4.62205 - 0.48938j, -4.62205 + 0.48938j], atol=1e-5)
    speeds = np.linspace(0.0, 10.0, 41)
    for wb, ws in ((40.0, -40.0), (55.0, 55.0), (60.0, -60.0), (-50.0, -25.0), (100.0, 100.0)):
        for pair in pitch_tilt_pairs(unicycle, speeds, wb, ws):
            conjugate = np.abs(pair[:, 0] - np.conj(pair[:, 1])) < 1e-8
            real = (np.abs(pair.imag) < 1e-9).all(axis=1)
            assert (conjugate | real).all(), (wb, ws, pair[~(conjugate | real)])
