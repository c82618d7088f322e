"""The settling time of a batch (``simulate_batch(settle=SettleBand(...))``) against saved samples.

* On the lane kernels (tracked while integrating) and on the per-run kernels (read from the
  samples they save) it equals :func:`appell.sweep.rows._settle_time` — the sweep's reading —
  on a ``save="all"`` batch saved every ``every`` steps, exactly, for random runs that fall,
  that never leave the band (0.0), that settle, and that are outside at their last sample
  (NaN); with ``every`` dividing the steps and not.
* ``SettleBand.rates``: the peaks of ``|x_i'|`` over the same samples equal the rhs at the
  saved samples to 1e-12.
* Asking for it changes nothing else: the lane results are bit for bit those without it,
  and ``save="all"`` keeps the caller's ``save_every``.
* ``SettleBand.torque_limits``: the fractions of the same samples at each input's torque
  limit equal :func:`appell.maneuver.metrics.saturation_fractions` on the saved inputs, exactly,
  on the lane kernels (a ``Saturated`` law) and on the per-run kernels.
* Bad bands are refused with the value in the message.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.models import create_model
from appell.simulate import SettleBand, simulate_batch
from appell.sweep.rows import _settle_time

DEG = math.pi / 180
FALL = 40 * DEG


@pytest.fixture(scope="module")
def model():
    return create_model("unicycle")


def _starts(model, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X0 = np.zeros((n, model.n_states))
    for name, scale in (("theta", 30 * DEG), ("gamma", 30 * DEG)):
        X0[:, model.state_names.index(name)] = rng.uniform(-scale, scale, n)
    X0[0] = 0.0  # never leaves the band
    X0[1] = 0.0
    X0[1, model.state_names.index("theta")] = 3 * DEG  # settles within a band of 2 degrees
    return X0


def _weak_gains(model, n: int, seed: int) -> np.ndarray:
    """Gain sets from the defaults down to ones too weak to hold the tilt (runs that fall)."""
    rng = np.random.default_rng(seed)
    g = np.asarray(type(model).pd_default_gains, dtype=float)
    scale = rng.uniform(0.3, 1.0, size=(n, len(g)))
    scale[:2] = 1.0
    return g[None, :] * scale


def _reference(model, res_all, band: SettleBand) -> np.ndarray:
    idx = [model.state_names.index(s) for s in band.states]
    return np.array(
        [
            _settle_time(
                res_all.t[i, : res_all.n_saved[i]],
                res_all.x[i, : res_all.n_saved[i]][:, idx],
                band.band,
                res_all.status[i] == "finished",
            )
            for i in range(res_all.n_runs)
        ]
    )


@pytest.mark.parametrize("every", [10, 7])
def test_kernel_settle_time_equals_the_saved_samples(model, every):
    N, t_final = 43, 2.0  # not a multiple of the block size
    X0, G = _starts(model, N, every), _weak_gains(model, N, every)
    band = SettleBand(("theta", "gamma"), 2 * DEG, every, rates=("alpha", "beta"))
    common = dict(gains=G, fall_angle=FALL)
    lanes = simulate_batch(model, X0, t_final, 1e-3, settle=band, **common)
    per_run = simulate_batch(model, X0, t_final, 1e-3, settle=band, lanes=False, **common)
    saved = simulate_batch(model, X0, t_final, 1e-3, save="all", save_every=every, lanes=False, **common)
    assert lanes.meta["kernel"] == "lanes" and per_run.meta["kernel"] == "per-run"
    assert lanes.t is None and per_run.t is None  # final states only, as asked
    ref = _reference(model, saved, band)
    np.testing.assert_array_equal(lanes.settle_time, ref)
    np.testing.assert_array_equal(per_run.settle_time, ref)
    finished = saved.status == "finished"
    # every case occurs: falls, never outside, settled later, outside at the end
    assert np.count_nonzero(~finished) >= 3
    assert ref[0] == 0.0 and 0.0 < ref[1] < t_final
    assert np.count_nonzero(finished & np.isnan(ref)) >= 3
    assert np.all(np.isnan(ref[~finished]))
    # the settling time is a sample time: a multiple of every steps
    settled = ref[np.isfinite(ref)]
    assert np.allclose(np.rint(settled / 1e-3) % every, 0)
    # peaks of the flywheel rates over the same samples (and each run's last)
    rate = np.empty((N, 2))
    for i in range(N):
        k = int(saved.n_saved[i])
        f = model._rhs_unchecked(saved.x[i, :k], saved.u[i, :k])
        rate[i] = np.max(np.abs(f[:, [model.state_names.index("alpha"), model.state_names.index("beta")]]), axis=0)
    assert np.max(np.abs(lanes.sample_rate_peak - rate) / np.maximum(1.0, rate)) < 1e-12
    assert np.max(np.abs(per_run.sample_rate_peak - rate) / np.maximum(1.0, rate)) < 1e-12
    assert np.all(rate[2:].max(axis=1) > 10.0)  # real numbers, not zeros


def test_settle_leaves_the_other_results_unchanged(model):
    N = 19
    X0, G = _starts(model, N, 3), _weak_gains(model, N, 3)
    band = SettleBand(("theta", "gamma", "psi"), 1 * DEG, 10, rates=("alpha",))
    plain = simulate_batch(model, X0, 1.0, 1e-3, gains=G, fall_angle=FALL)
    got = simulate_batch(model, X0, 1.0, 1e-3, gains=G, fall_angle=FALL, settle=band)
    assert plain.meta["kernel"] == got.meta["kernel"] == "lanes"
    for name in ("status_code", "t_end", "x_final", "u_final", "xdot_final", "peak_abs_x", "peak_abs_u"):
        np.testing.assert_array_equal(getattr(got, name), getattr(plain, name))
    np.testing.assert_array_equal(got.n_steps, plain.n_steps)
    assert np.all(np.isnan(plain.settle_time)) and plain.sample_rate_peak is None
    assert got.sample_rate_peak.shape == (N, 1) and got.meta["settle"]["every"] == 10
    # save="all" keeps the caller's samples (the per-run kernels save every gcd(4, 10) = 2 steps)
    all4 = simulate_batch(model, X0, 1.0, 1e-3, gains=G, fall_angle=FALL, save="all", save_every=4)
    both = simulate_batch(model, X0, 1.0, 1e-3, gains=G, fall_angle=FALL, save="all", save_every=4, settle=band)
    np.testing.assert_array_equal(both.n_saved, all4.n_saved)
    for name in ("t", "x", "u", "x_final", "peak_abs_x"):
        np.testing.assert_array_equal(getattr(both, name), getattr(all4, name))
    np.testing.assert_array_equal(both.settle_time, got.settle_time)


@pytest.mark.parametrize("every", [10, 7])
def test_kernel_saturated_fractions_equal_the_saved_samples(model, every):
    from appell.control import PD
    from appell.control.limits import Saturated
    from appell.maneuver.metrics import saturation_fractions

    N, t_final = 29, 2.0
    X0 = _starts(model, N, 40 + every)
    X0[:, model.state_names.index("theta")] *= 0.4  # within +-12 degrees: some runs hold, some fall
    limits = {"M_w": 2.0, "M_b": 1.5}  # M_s unlimited
    law = Saturated(PD(), torque_limit=[2.0, 1.5, math.inf])
    band = SettleBand(("theta", "gamma"), 2 * DEG, every, torque_limits=limits)
    common = dict(controller=law, fall_angle=FALL)
    lanes = simulate_batch(model, X0, t_final, 1e-3, settle=band, **common)
    per_run = simulate_batch(model, X0, t_final, 1e-3, settle=band, lanes=False, **common)
    saved = simulate_batch(model, X0, t_final, 1e-3, save="all", save_every=every, lanes=False, **common)
    assert lanes.meta["kernel"] == "lanes" and per_run.meta["kernel"] == "per-run"
    ref = np.array([saturation_fractions(saved.u[i, : saved.n_saved[i]], [2.0, 1.5, math.inf]) for i in range(N)])
    np.testing.assert_array_equal(lanes.saturated_fraction, ref)
    np.testing.assert_array_equal(per_run.saturated_fraction, ref)
    counts = lanes.counts()
    assert counts["fell"] >= 3 and counts["finished"] >= 3, counts
    assert np.all(ref[:, 2] == 0.0) and np.any(ref[:, 1] > 0.2) and np.any(ref[:, 0] == 0.0)
    assert lanes.meta["settle"]["torque_limits"] == limits


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(states=("theta",), band=0.1, torque_limits={"M_w": 0.0}), "M_w=0.0"),
        (dict(states=("theta",), band=0.1, torque_limits={"M_w": "x"}), "M_w='x'"),
        (dict(states=("theta",), band=0.1, torque_limits=[5.0]), "must map input names to limits"),
        (dict(states=(), band=0.1), "states=()"),
        (dict(states=("theta",), band=0.0), "band=0.0"),
        (dict(states=("theta",), band=-1.0), "band=-1.0"),
        (dict(states=("theta",), band=math.inf), "band=inf"),
        (dict(states=("theta",), band="wide"), "band='wide'"),
        (dict(states=("theta",), band=0.1, every=0), "every=0"),
        (dict(states=("theta",), band=0.1, every=2.5), "every=2.5"),
    ],
)
def test_bad_settle_bands_are_refused(kwargs, message):
    with pytest.raises(InvalidInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        SettleBand(**kwargs)


def test_unknown_settle_state_is_refused(model):
    X0 = np.zeros((4, model.n_states))
    with pytest.raises(InvalidInputError, match="'tilt' is not a state of Unicycle"):
        simulate_batch(model, X0, 0.1, 1e-3, settle=SettleBand(("theta", "tilt"), 0.1, 10))
    with pytest.raises(InvalidInputError, match="'omega' is not a state"):
        simulate_batch(model, X0, 0.1, 1e-3, settle=SettleBand("theta", 0.1, 10, rates="omega"))
    with pytest.raises(InvalidInputError, match="must be a SettleBand"):
        simulate_batch(model, X0, 0.1, 1e-3, settle=0.1)
    with pytest.raises(InvalidInputError, match="torque limit for 'M_x': Unicycle has inputs M_w, M_b, M_s"):
        simulate_batch(model, X0, 0.1, 1e-3, settle=SettleBand("theta", 0.1, 10, torque_limits={"M_x": 1.0}))
    assert SettleBand("theta", 0.1).states == ("theta",)
