"""Sampled-data stability (issue #24, item 2) against an exact discretization written here, and the nonlinear runs."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy.linalg import expm

from appell.analysis import minimum_sample_rate, sampled_stability
from appell.analysis.sampled import sampled_loop
from appell.control import PD
from appell.errors import InvalidInputError

#: The paper's closed block of eq. 71 (what the PD law and the dynamics couple).
BLOCK = ("sigma1", "sigma3", "sigma4", "theta", "gamma", "psi")


def _independent_radius(A, B, K, rate, delay):
    """Spectral radius of x_{k+1} = Phi x_k + Gamma K x_{k-delay}, written over the state history."""
    n, m = B.shape
    T = 1.0 / rate
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = A, B
    E = expm(aug * T)
    Phi, Gamma = E[:n, :n], E[:n, n:]
    size = n * (delay + 1)  # z_k = (x_k, x_{k-1}, ..., x_{k-delay})
    M = np.zeros((size, size))
    M[:n, :n] += Phi
    M[:n, delay * n : (delay + 1) * n] += Gamma @ K
    for j in range(1, delay + 1):
        M[j * n : (j + 1) * n, (j - 1) * n : j * n] = np.eye(n)
    return np.max(np.abs(np.linalg.eigvals(M)))


def _independent_minimum(model, delay):
    x = model.operating_point(speed=5.0)
    law = PD().bind(model)
    A, B = model.jacobian(x, law(x))
    K = law.jacobian(x)
    idx = [model.state_names.index(s) for s in BLOCK]
    A, B, K = A[np.ix_(idx, idx)], B[idx], K[:, idx]
    lo, hi = 20.0, 5000.0
    assert _independent_radius(A, B, K, lo, delay) > 1 and _independent_radius(A, B, K, hi, delay) < 1
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if _independent_radius(A, B, K, mid, delay) < 1:
            hi = mid
        else:
            lo = mid
    return hi


@pytest.mark.parametrize("delay", [0, 1])
def test_minimum_rate_agrees_with_an_independent_exact_discretization(unicycle, delay):
    got = minimum_sample_rate(unicycle, PD(), delay_samples=delay, speed=5.0)
    ref = _independent_minimum(unicycle, delay)
    assert got == pytest.approx(ref, rel=5e-3)
    # the numbers: about 200 Hz with the hold alone, about twice with one sample of delay
    assert 150.0 < got / (1 + delay) < 250.0
    assert sampled_stability(unicycle, PD(), 1.02 * got, delay, speed=5.0) < 1.0
    assert sampled_stability(unicycle, PD(), 0.98 * got, delay, speed=5.0) > 1.0


def test_the_reduced_loop_is_the_closed_block_of_eq_71(unicycle):
    loop = sampled_loop(unicycle, PD(), speed=5.0)
    assert loop.states == BLOCK
    # at a fast rate the discrete eigenvalues tend to exp(lambda T) of the continuous ones (the
    # hold adds O((lambda T)^2), 1e-7 here)
    T = 1e-6
    mu = np.linalg.eigvals(loop.discrete_matrix(1.0 / T))
    expected = np.exp(loop.continuous_eigenvalues * T)
    np.testing.assert_allclose(np.sort(np.abs(mu)), np.sort(np.abs(expected)), rtol=1e-6)


def test_bad_rates_delays_and_unstable_loops_are_refused(unicycle):
    for rate in (0.0, -1.0, math.inf, math.nan, "500", True):
        with pytest.raises(InvalidInputError, match="rate_hz"):
            sampled_stability(unicycle, PD(), rate, speed=5.0)
    for delay in (-1, 1.5, True):
        with pytest.raises(InvalidInputError, match="delay_samples"):
            minimum_sample_rate(unicycle, PD(), delay, speed=5.0)
    with pytest.raises(InvalidInputError, match="not stable"):
        minimum_sample_rate(unicycle, PD(1.0, 1.0, 1.0, 1.0, 1.0, 1.0), speed=5.0)
    with pytest.raises(InvalidInputError, match=r"unknown|keyword"):
        sampled_stability(unicycle, PD(), 500.0, velocity=5.0)


def _table3_set2(**sampling):
    from appell.scenario import Scenario, shipped_scenarios

    data = tomllib.loads(shipped_scenarios()["table3-set2"].read_text())
    data["solver"].pop("dt")  # the sampled run takes a step that divides its period
    if sampling:
        data["sampling"] = sampling
    return Scenario.model_validate(data)


@pytest.mark.parametrize("delay", [0, 1])
def test_table3_set2_stays_up_above_the_minimum_rate_and_not_below(unicycle, delay):
    minimum = minimum_sample_rate(unicycle, PD(), delay_samples=delay, speed=5.0)
    continuous = _table3_set2().run()
    peak = np.max(np.abs(continuous.u))
    above = _table3_set2(rate_hz=float(round(1.5 * minimum)), delay_samples=delay).run()
    below = _table3_set2(rate_hz=float(round(0.9 * minimum)), delay_samples=delay).run()
    assert above.status == "finished"
    assert np.max(np.abs(above.u)) < 1.2 * peak
    assert np.degrees(np.max(np.abs(above["theta"][-1000:]))) < 0.05  # settled, as the continuous run
    # below the minimum: it falls, or chatters to hundreds of N m
    assert below.status != "finished" or np.max(np.abs(below.u)) > 100 * peak


def test_analyze_prints_the_spectral_radius_and_the_minimum_rate(capsys, unicycle):
    from appell.cli import main

    def run(*args):
        try:
            main(list(args))
            code = 0
        except SystemExit as exc:
            code = int(exc.code or 0)
        return code, " ".join(capsys.readouterr().out.split())  # rich wraps long lines

    code, out = run("analyze", "--speed", "5", "--rate", "500", "--delay", "1")
    assert code == 0
    rho = sampled_stability(unicycle, PD(), 500.0, 1, speed=5.0)
    lowest = minimum_sample_rate(unicycle, PD(), 1, speed=5.0)
    assert f"spectral radius {rho:.6f} (stable)" in out
    assert f"minimum sample rate, 1 sample of delay: {lowest:.1f} Hz" in out
    code, out = run("analyze", "--speed", "5", "--rate", "150")  # below 203 Hz: unstable
    assert code == 0 and "(unstable)" in out and "0 samples of delay: 203.5 Hz" in out
