"""The EKF of issue #24: the compiled step against its NumPy reference, and the closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ekf_loop import loop_module, run

from appell.control import PD
from appell.errors import InvalidInputError
from appell.estimation import EKF, consistency
from appell.estimation.kernel import block_offsets
from appell.sensors import IMU, Encoder, SensorSet, default_sensors

ENCODERS = tuple(Encoder(n) for n in ("wheel", "balance", "steer"))


def _quiet_sensors():
    # no noise and no bias walk: both forms read the same numbers (quantization and bias kept)
    return SensorSet((IMU(gyro_noise=0.0, accel_noise=0.0, gyro_bias_walk=0.0, accel_bias_walk=0.0),), ENCODERS)


def _memory(ekf, model, g, rate_hz):
    """The bias estimates and the true biases in a block after a run."""
    bound = ekf.bound_sensors(model)
    st = ekf.settings(model, rate_hz)
    nb = bound.n_bias
    off, _ = block_offsets(len(bound.constants()), len(bound.names), nb, len(st["keep"]), model.n_states + nb)
    z = g[off["z"] : off["z"] + model.n_states + nb]
    return z[model.n_states :], g[off["bias_true"] : off["bias_true"] + nb]


def test_compiled_step_matches_the_numpy_reference(unicycle):
    """The numba estimate(...) and EKFReference take the same steps (noise off) along a moving state."""
    ekf = EKF(unicycle, _quiet_sensors(), rate_hz=500.0)
    ker = ekf.kernel()
    mod = loop_module(unicycle, PD().bind(unicycle).kernel().source, ker.source)
    ref = ekf.reference()
    g = np.concatenate([ker.block, np.zeros(len(ker.log_names))])
    lg = len(ker.block)
    x = unicycle.initial_state(speed=5.0, theta=0.1, gamma=0.1, psi=0.1)
    u = np.zeros(3)
    worst = 0.0
    for k in range(40):
        xs = mod.estimator_only(x, unicycle.p, g, 0, lg, u, k)
        xr, log = ref.step(k / 500.0, k, x, u)
        worst = max(worst, float(np.abs(xs - xr).max()), float(np.abs(g[lg:] - log).max()))
        u = np.array([0.2 * math.sin(k), -0.3, 0.1])
        for _ in range(2):  # the truth moves on (RK4, 1 ms)
            k1 = unicycle.rhs(x, u)
            k2 = unicycle.rhs(x + 5e-4 * k1, u)
            k3 = unicycle.rhs(x + 5e-4 * k2, u)
            k4 = unicycle.rhs(x + 1e-3 * k3, u)
            x = x + 1e-3 / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert worst < 1e-8
    assert ker.log_names[-1] == "ekf_nis" and ker.log_names[:3] == ("gyro_x", "gyro_y", "gyro_z")


def test_the_rhs_jacobian_of_the_step_is_exact(unicycle):
    """The generated df/dx of the kernel equals the model's symbolic Jacobian (finite differences: a check)."""
    ekf = EKF(unicycle, rate_hz=500.0)
    mod = loop_module(unicycle, PD().bind(unicycle).kernel().source, ekf.kernel().source)
    x = unicycle.initial_state(speed=4.0, theta=0.2, gamma=-0.1, psi=0.3)
    x[:6] += [0.3, -0.2, 0.1, 0.4, 0.2, -0.1]
    u = np.array([0.4, -0.2, 0.3])
    A_flat = np.zeros(14 * 14)  # the step's matrices are flat, row-major
    mod._ekf_jacobian(x, u, unicycle.p, A_flat, np.zeros(6), np.zeros(1000), np.zeros(6))
    A = A_flat.reshape(14, 14)
    A_ref, _ = unicycle.jacobian(x, u)
    assert np.allclose(A, A_ref, rtol=1e-10, atol=1e-10)
    eps = 1e-6
    fd = np.stack([(unicycle.rhs(x + eps * e, u) - unicycle.rhs(x - eps * e, u)) / (2 * eps) for e in np.eye(14)], 1)
    assert np.abs(A - fd).max() < 1e-5


def test_pd_on_the_estimate_at_500_hz_with_a_sample_of_delay_stays_up(unicycle):
    """Table 3 set 2's start, 4 s: the loop stays up, the lean estimate is within 0.25 deg RMS, biases tracked."""
    x0 = unicycle.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    ekf = EKF(unicycle, default_sensors(unicycle, seed=0), process_noise=0.05)
    out = run(unicycle, PD(), ekf, x0, 4.0, 1e-3, 500.0, 1)
    assert out["finished"]
    lean_error = np.degrees(out["x_est"][:-1, 6] - out["x"][:-1, 6])
    assert np.sqrt(np.mean(lean_error**2)) < 0.25
    assert abs(math.degrees(out["x"][-1, 6])) < 2.0  # from 8 deg towards upright
    report = consistency(out["log"][1:, -1], 9)
    assert 0.5 * 9 < report["mean_nis"] < 2.0 * 9
    # the gyro biases of the tilt and pitch axes (0.3, -0.2 deg/s) are found to a few hundredths
    # of a deg/s (gravity shows them); the one about the body's z axis is weakly observable
    g = np.concatenate([ekf.kernel(unicycle, 500.0).block, np.zeros(10)])
    mod = out["module"]
    ck = PD().bind(unicycle).kernel()
    mod.run_loop(x0, unicycle.p, ck.gains, g, 0, len(g) - 10, 10, 1e-3, 4000, 2, 1, math.radians(80))
    est, true = _memory(ekf, unicycle, g, 500.0)
    assert np.abs(np.degrees(est[:2] - true[:2])).max() < 0.05


def test_seed_reproduces_the_readings(unicycle):
    x0 = unicycle.initial_state(speed=5.0, theta=0.05)
    runs = [
        run(unicycle, PD(), EKF(unicycle, default_sensors(unicycle, seed=s)), x0, 0.2, 1e-3, 500.0, 0)
        for s in (3, 3, 4)
    ]
    assert np.array_equal(runs[0]["log"], runs[1]["log"])
    assert not np.array_equal(runs[0]["log"], runs[2]["log"])


def test_the_implicit_bicycle_is_refused_clearly():
    from appell.models.bicycle import WhippleBicycle

    with pytest.raises(InvalidInputError, match="implicit form"):
        EKF(WhippleBicycle(), rate_hz=500.0).kernel()


@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"rate_hz": -5.0}, "rate_hz"),
        ({"rate_hz": float("inf")}, "rate_hz"),
        ({"process_noise": -1.0}, "process_noise"),
        ({"process_noise": float("nan")}, "process_noise"),
        ({"substeps": 0}, "substeps"),
        ({"initial_std": (1.0,)}, "initial_std"),
        ({"sensors": "imu"}, "SensorSet"),
        ({"calibrated_bias": 1}, "calibrated_bias"),
    ],
)
def test_bad_ekf_values_are_refused(unicycle, kwargs, word):
    with pytest.raises(InvalidInputError, match=word):
        EKF(unicycle, **kwargs)


def test_rate_mismatch_with_the_loop_is_refused(unicycle):
    with pytest.raises(InvalidInputError, match="500 Hz"):
        EKF(unicycle, rate_hz=500.0).kernel(unicycle, 1000.0)


def test_the_step_solves_only_the_jacobian_columns_that_can_be_nonzero(unicycle):
    """The solved columns cover every nonzero column of the exact df/dx's sigma rows; unknown stores give all."""
    from appell.estimation.kernel import jacobian_columns

    bound = EKF(unicycle, rate_hz=500.0).bound_sensors(unicycle)
    cols = jacobian_columns(bound.sources.rhs_jacobian, 14)
    assert 0 < len(cols) < 14  # the cyclic coordinates' columns are not solved
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = unicycle.initial_state(speed=4.0, theta=0.2, gamma=-0.1, psi=0.3)
        x += rng.uniform(-0.3, 0.3, 14)
        A_ref, _ = unicycle.jacobian(x, rng.uniform(-1, 1, 3))
        nonzero = set(np.nonzero(np.abs(A_ref[:6]).max(axis=0) > 0)[0])
        assert nonzero <= set(cols)
    assert jacobian_columns("    for k in range(3):\n        dr[0, k] = 1.0\n", 14) == tuple(range(14))
    assert jacobian_columns("    dr[1, 4] = x[0]\n    dr[0, 2] += 1.0\n", 14) == (2, 4)


def test_the_innovation_variance_is_a_balanced_tree_the_export_sums_alike():
    """h P h^T is summed as a tree split at n // 2 (depth log2 n, not a chain on the channels'
    critical path); the exported C's recursion splits the same way, so the two round alike."""
    from appell.estimation.kernel import innovation_tree

    assert innovation_tree(1, lambda f: f"t{f}") == "t0"
    assert innovation_tree(5, lambda f: f"t{f}") == "((t0 + t1) + (t2 + (t3 + t4)))"

    def depth(n: int) -> int:
        return 0 if n == 1 else 1 + max(depth(n // 2), depth(n - n // 2))

    assert depth(18) == 5
    rng = np.random.default_rng(1)
    terms = rng.standard_normal(18) * 10.0 ** rng.integers(-8, 8, 18)
    tree = eval(innovation_tree(18, lambda f: f"terms[{f}]"))  # our own generated sum

    def c_tree(a: np.ndarray) -> float:  # appell_ekf_tree of appell.export, in Python
        return float(a[0]) if len(a) == 1 else c_tree(a[: len(a) // 2]) + c_tree(a[len(a) // 2 :])

    assert tree == c_tree(terms)
    assert abs(tree - math.fsum(terms)) <= 1e-14 * float(np.abs(terms).sum())


def test_a_bound_loop_binds_once_but_a_retuned_filter_or_rate_binds_anew(unicycle):
    """simulate binds its controller again: a bound loop is itself (its kernel kept), unless the
    EKF's settings, the rate or the motors changed since, which then take effect."""
    from appell.actuators import Actuated, DCMotor
    from appell.control import Sampled
    from appell.simulate import simulate

    ekf = EKF(unicycle)
    c = Sampled(PD(), 500.0, 1, estimator=ekf).bind(unicycle)
    assert c.bind(unicycle) is c
    x0 = unicycle.initial_state(speed=5.0, theta=0.14, gamma=0.14, psi=0.14)
    first = simulate(unicycle, x0, 0.4, 1e-3, controller=c)
    ekf.process_noise = 5.0  # a user tunes the filter and reruns the same bound loop
    assert c.bind(unicycle) is not c
    second = simulate(unicycle, x0, 0.4, 1e-3, controller=c)
    assert not np.array_equal(first["theta_est"], second["theta_est"])
    assert np.array_equal(
        second["theta_est"],
        simulate(
            unicycle, x0, 0.4, 1e-3, controller=Sampled(PD(), 500.0, 1, estimator=EKF(unicycle, process_noise=5.0))
        )["theta_est"],
    )
    motor = DCMotor(0.6, 3e-4, 0.05, 4.0, 1e-5, 48.0, 50.0)
    law = Actuated(Sampled(PD(), 500.0, 1), {"M_b": motor}).bind(unicycle)
    assert law.bind(unicycle) is law
    law.motors["M_w"] = motor
    assert law.bind(unicycle) is not law


def test_the_estimator_source_takes_a_list_and_a_jacobian_without_solved_columns(unicycle):
    import ast
    import re

    from appell.estimation.kernel import estimator_source

    ekf = EKF(unicycle, rate_hz=500.0)
    bound = ekf.bound_sensors(unicycle)
    src = bound.sources
    sizes = (14, 6, bound.n_bias, len(bound.names), len(bound.constants()), 1)
    states = list(ekf.filter_states(unicycle))
    full = estimator_source(src.kernel, src.rhs_jacobian, *sizes, states)
    assert full == estimator_source(src.kernel, src.rhs_jacobian, *sizes, tuple(states))
    none = re.sub(r"^(\s+)dr\[[^\]]*\] [-+*/]?= .*$", r"\1pass", src.rhs_jacobian, flags=re.M)
    ast.parse(estimator_source(src.kernel, none, *sizes, states))  # valid source, nothing substituted
