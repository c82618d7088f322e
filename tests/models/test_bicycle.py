"""The Whipple bicycle through the implicit Gibbs–Appell engine, against the benchmark.

References: J. P. Meijaard, J. M. Papadopoulos, A. Ruina, A. L. Schwab (2007), Proc. R. Soc. A
463, 1955–1982. The canonical matrices of its eq. A1 (printed to 14 digits, typed in below) are
the reference for the canonical matrices computed from the engine's linearization; the
eigenvalue reference at 0…10 m/s is computed from those printed matrices (eq. 5.3), not from
the printed Table 2; the self-stable speeds are section 6's printed 4.29238 and 6.02426 m/s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from appell.analysis import bicycle_eigen_analysis, bicycle_eigenvalues, self_stable_speeds
from appell.errors import InvalidInputError, InvalidParameterError, InvalidStateError
from appell.models.bicycle import BENCHMARK, WhippleBicycle, canonical_matrices
from appell.simulate import CompiledModel, simulate, simulate_batch

# Meijaard et al. 2007, eq. A1 (benchmark parameters, Table 1)
M_A1 = np.array([[80.81722, 2.31941332208709], [2.31941332208709, 0.29784188199686]])
C1_A1 = np.array([[0.0, 33.86641391492494], [-0.85035641456978, 1.68540397397560]])
K0_A1 = np.array([[-80.95, -2.59951685249872], [-2.59951685249872, -0.80329488458618]])
K2_A1 = np.array([[0.0, 76.59734589573222], [0.0, 2.65431523794604]])
# section 6: the speed range of self-stability
WEAVE_SPEED = 4.29238
CAPSIZE_SPEED = 6.02426


@pytest.fixture(scope="module")
def bike() -> WhippleBicycle:
    model = WhippleBicycle()
    model.rhs(model.operating_point(5.0))
    return model


def _eig_from_canonical(M, C1, K0, K2, v: float, g: float = 9.81) -> np.ndarray:
    """Eigenvalues of eq. 5.3 in first-order form, sorted as bicycle_eigenvalues sorts them."""
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ (g * K0 + v**2 * K2), -v * Minv @ C1]])
    ev = np.linalg.eigvals(A)
    return ev[np.lexsort((-ev.imag, -ev.real))]


def _random_states(model: WhippleBicycle, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.zeros((n, model.n_states))
    x[:, 0:2] = rng.uniform(-0.6, 0.6, (n, 2))  # phi, delta
    x[:, 2:7] = rng.uniform(-3.0, 3.0, (n, 5))  # psi, wheel angles, x, y
    x[:, 8:11] = rng.uniform(-5.0, 5.0, (n, 3))  # phi', delta', theta_R'
    return model.complete_configuration(x), rng.uniform(-3.0, 3.0, (n, 3))


# --------------------------------------------------------------------------- linear benchmark
def test_implicit_form_chosen(bike):
    assert bike.form == "implicit"
    assert WhippleBicycle.symbolic().form == "implicit"


def test_canonical_matrices_match_eq_A1(bike):
    cm = canonical_matrices(bike)
    for key, ref in (("M", M_A1), ("C1", C1_A1), ("K0", K0_A1), ("K2", K2_A1)):
        assert np.max(np.abs(cm[key] - ref)) < 1e-10, key


def test_eigenvalues_match_benchmark(bike):
    speeds = np.arange(0.0, 10.0 + 1e-9, 1.0)
    ev = bicycle_eigenvalues(bike, speeds)
    for k, v in enumerate(speeds):
        ref = _eig_from_canonical(M_A1, C1_A1, K0_A1, K2_A1, v)
        assert np.max(np.abs(ev[k] - ref)) < 1e-8, v


#: Meijaard et al. (2007), Table 2: the benchmark's printed eigenvalues (14 decimals).
#: Weave pair (Re, Im) at v = 1 ... 10 m/s and the real capsize and castering roots at v = 0 ... 10.
TABLE2_WEAVE = {
    1: (3.52696170990070, 0.80774027519930),
    2: (2.68234517512745, 1.68066296590675),
    3: (1.70675605663975, 2.31582447384325),
    4: (0.41325331521125, 3.07910818603206),
    5: (-0.77534188219585, 4.46486771378823),
    6: (-1.52644486584142, 5.87673060598709),
    7: (-2.13875644258362, 7.19525913329805),
    8: (-2.69348683581097, 8.46037971396931),
    9: (-3.21675402252485, 9.69377351531791),
    10: (-3.72016840437287, 10.90681139476287),
}
TABLE2_REAL = {
    1: (-3.13423125066578, -7.11008014637442),
    2: (-3.07158645641514, -8.67387984831735),
    3: (-2.63366137253667, -10.35101467245920),
    4: (-1.42944427361326, -12.15861426576447),
    5: (-0.32286642900409, -14.07838969279822),
    6: (-0.00406690076970, -16.08537123098026),
    7: (0.10268170574766, -18.15788466125262),
    8: (0.14327879765713, -20.27940894394569),
    9: (0.15790184030917, -22.43788559040858),
    10: (0.16105338653172, -24.62459635017404),
}
#: At rest the four roots are real: +-3.13164324790656 and +-5.53094371765393.
TABLE2_REST = (-5.53094371765393, -3.13164324790656, 3.13164324790656, 5.53094371765393)


def test_eigenvalues_match_table_2(bike):
    """The engine's lean/steer eigenvalues equal the benchmark's printed Table 2 to 1e-8 at v = 0 ... 10 m/s."""
    rest = np.sort(bicycle_eigenvalues(bike, [0.0])[0].real)
    np.testing.assert_allclose(rest, TABLE2_REST, atol=1e-8, rtol=0)
    for v in range(1, 11):
        ev = bicycle_eigenvalues(bike, [float(v)])[0]
        re, im = TABLE2_WEAVE[v]
        expected = [complex(re, im), complex(re, -im), *TABLE2_REAL[v]]
        for z in expected:
            assert np.min(np.abs(ev - z)) < 1e-8, (v, z, ev)


def test_self_stable_speeds(bike):
    weave, capsize = self_stable_speeds(bike)
    assert abs(weave - WEAVE_SPEED) < 1e-5
    assert abs(capsize - CAPSIZE_SPEED) < 1e-5


def test_mode_labels(bike):
    at5 = bicycle_eigen_analysis(bike, 5.0)
    assert at5.stable
    assert len(at5.of("weave")) == 2 and np.all(np.abs(at5.of("weave").imag) > 1.0)
    assert at5.of("castering")[0].real < -10.0
    assert -1.0 < at5.of("capsize")[0].real < 0.0
    assert not bicycle_eigen_analysis(bike, 3.0).stable
    assert bicycle_eigen_analysis(bike, 8.0).of("capsize")[0].real > 0.0


def test_linearization_folds_the_pitch(bike):
    A, B = bike.linearize(5.0)
    assert A.shape == (11, 11) and B.shape == (11, 3)
    assert np.all(A[:, bike.state_index("pitch")] == 0.0)
    # at a leaned, steered state the folded and plain Jacobians differ through d(pitch)/d(phi, delta)
    x = bike.initial_state(4.0, phi=0.2, delta=0.3)
    A_plain, _ = bike.jacobian(x)
    A_fold, _ = bike.constrained_jacobian(x)
    assert np.max(np.abs(A_plain - A_fold)) > 1e-6


def test_complex_step_jacobian_matches_finite_differences(bike):
    rng = np.random.default_rng(11)
    x, u = _random_states(bike, rng, 1)
    x, u = x[0], u[0]
    A, B = bike.jacobian(x, u)
    h = 1e-6
    for j in (0, 1, 7, 9):
        e = np.zeros(11)
        e[j] = h
        fd = (bike.rhs(x + e, u) - bike.rhs(x - e, u)) / (2 * h)
        assert np.max(np.abs(fd - A[:, j])) < 1e-5 * (1 + np.max(np.abs(A[:, j])))
    e = np.zeros(3)
    e[1] = h
    fd = (bike.rhs(x, u + e) - bike.rhs(x, u - e)) / (2 * h)
    assert np.max(np.abs(fd - B[:, 1])) < 1e-6 * (1 + np.max(np.abs(B[:, 1])))


# --------------------------------------------------------------------------- nonlinear model
def test_configuration_completion(bike):
    x = bike.initial_state(3.0, phi=0.4, delta=-0.5)
    assert abs(bike.front_contact_height(x)) < 1e-13
    assert abs(x[bike.state_index("pitch")]) > 1e-4  # leaning and steering pitches the frame
    assert bike.operating_point(5.0)[bike.state_index("pitch")] == pytest.approx(0.0, abs=1e-14)
    with pytest.raises(InvalidStateError, match="configuration constraints"):
        bike.complete_configuration(np.r_[np.zeros(7), 40.0, np.zeros(3)] + np.r_[1.5, 1.5, np.zeros(9)])


def test_rhs_batched_matches_single(bike):
    rng = np.random.default_rng(5)
    x, u = _random_states(bike, rng, 6)
    batch = bike.rhs(x, u)
    for i in range(6):
        np.testing.assert_allclose(bike.rhs(x[i], u[i]), batch[i], rtol=1e-13, atol=1e-13)


def test_energy_rate_equals_input_power(bike):
    rng = np.random.default_rng(8)
    x, u = _random_states(bike, rng, 4)
    for xi, ui in zip(x, u):
        f = bike.rhs(xi, ui)
        # dE/dt = grad E . f (finite differences of the energy along f)
        h = 1e-6
        dE = (bike.energy(xi + h * f) - bike.energy(xi - h * f)) / (2 * h)
        assert dE == pytest.approx(bike.input_power(xi, ui), rel=1e-6, abs=1e-6)


@pytest.mark.slow
def test_compiled_rhs_matches_numpy(bike):
    rng = np.random.default_rng(2)
    x, u = _random_states(bike, rng, 50)
    cm = CompiledModel(bike)
    assert cm.solve_variant == "implicit"
    ref = bike.rhs(x, u)
    np.testing.assert_allclose(cm.rhs(x, u), ref, rtol=1e-12, atol=1e-11)
    np.testing.assert_allclose(cm.rhs(x[3], u[3]), ref[3], rtol=1e-12, atol=1e-11)


@pytest.mark.parametrize("method", ["rk4", "dop853"])
def test_lean_perturbation_decays_at_5_and_grows_at_3(bike, method):
    stable = simulate(bike, bike.initial_state(5.0, phi=0.05), 10.0, dt=1e-2, method=method)
    assert stable.meta["backend"] == "compiled"
    assert stable.status == "finished"
    phi = stable.x[:, bike.state_index("phi")]
    assert abs(phi[-1]) < 0.1 * 0.05
    unstable = simulate(bike, bike.initial_state(3.0, phi=0.05), 10.0, dt=1e-2, method=method)
    assert unstable.status == "fell" or np.max(np.abs(unstable.x[:, 0])) > 1.0


def test_energy_and_constraint_over_10_s(bike):
    x0 = bike.initial_state(4.5, phi=0.2, delta=0.1, delta_dot=0.5)
    sol = simulate(bike, x0, 10.0, dt=1e-3, method="dop853", rtol=1e-11, atol=1e-12)
    assert sol.status == "finished"
    E = bike.energy(sol.x)
    assert np.max(np.abs(E - E[0])) < 1e-10 * abs(E[0])
    # the holonomic constraint is kept by its velocity form (no projection): only drift remains
    h = bike.front_contact_height(sol.x)
    assert np.max(np.abs(h)) < 1e-11
    assert abs(sol.x[:, bike.state_index("pitch")]).max() > 1e-4  # the pitch really moved


def test_simulate_batch_open_loop(bike):
    X0 = np.stack([bike.initial_state(5.0, phi=0.05), bike.initial_state(3.0, phi=0.05)])
    res = simulate_batch(bike, X0, t_final=10.0, dt=1e-2, controller=None)
    assert list(res.status) == ["finished", "fell"]
    single = simulate(bike, X0[0], 10.0, dt=1e-2, method="rk4")
    np.testing.assert_allclose(res.x_final[0], single.x[-1], rtol=1e-12, atol=1e-12)
    # a rear-wheel torque: the motor work equals the change of T + V (ideal rolling)
    driven = simulate_batch(bike, X0[:1], t_final=2.0, dt=1e-3, controller=None, u=[0.0, 0.0, -2.0])
    gain = bike.energy(driven.x_final[0]) - bike.energy(X0[0])
    assert gain > 1.0
    assert driven.energy_net[0] == pytest.approx(gain, rel=1e-6)


# --------------------------------------------------------------------------- parameters
def test_parameter_checks():
    with pytest.raises(InvalidParameterError, match="positive definite"):
        WhippleBicycle(IBxz=10.0)
    with pytest.raises(InvalidParameterError, match="lam"):
        WhippleBicycle(lam=2.0)
    assert WhippleBicycle(zB=-1.0, IBxz=-1.0).params["zB"] == -1.0
    assert WhippleBicycle().params == BENCHMARK


def test_operating_point_errors(bike):
    with pytest.raises(InvalidInputError):
        bike.initial_state(5.0, phi=math.pi / 2)
    with pytest.raises(InvalidInputError):
        canonical_matrices(bike, speed=0.0)


def test_bicycleparameters_cross_check():
    bp = pytest.importorskip("bicycleparameters")
    from bicycleparameters.bicycle import benchmark_par_to_canonical
    from bicycleparameters.parameter_dicts import meijaard2007_browser_jason

    for par in (dict(BENCHMARK), dict(meijaard2007_browser_jason)):
        model = WhippleBicycle.from_bicycleparameters(par)
        ref = benchmark_par_to_canonical(dict(par))
        ours = canonical_matrices(model)
        for key, r in zip(("M", "C1", "K0", "K2"), ref):
            r = np.asarray(r, dtype=float)
            assert np.max(np.abs(ours[key] - r)) < 1e-10 * (1 + np.max(np.abs(r))), key
    assert bp is not None


def test_from_bicycleparameters_missing():
    with pytest.raises(InvalidParameterError, match="lacks"):
        WhippleBicycle.from_bicycleparameters({"w": 1.0})


# --------------------------------------------------------------------------- Kane cross-check
@pytest.mark.slow
def test_rhs_matches_kane(bike):
    from kane_bicycle import derive_kane

    kane = derive_kane()
    rng = np.random.default_rng(3)
    x, u = _random_states(bike, rng, 20)
    ours = bike.rhs(x, u)
    for i in range(len(x)):
        ref = kane.rhs(x[i], u[i], bike.params)
        assert np.max(np.abs(ours[i] - ref)) < 1e-10 * max(1.0, np.max(np.abs(ref)))


def test_symbolic_linearization_refused_for_implicit():
    from appell.errors import ModelDefinitionError
    from appell.mechanics.linearize import linearize_symbolic

    with pytest.raises(ModelDefinitionError, match="implicit"):
        linearize_symbolic(WhippleBicycle.symbolic(), {})


def test_eigenvalue_figure(bike):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from appell.analysis import plot_bicycle_eigenvalues

    fig = plot_bicycle_eigenvalues(bike, np.linspace(0.0, 10.0, 41))
    ax = fig.axes[0]
    assert "self-stable" in " ".join(t.get_text() for t in ax.get_legend().get_texts())
    plt.close(fig)
    with pytest.raises(InvalidInputError):
        bicycle_eigenvalues(bike, [np.nan])


# ------------------------------------------------- states are checked (issue 22, item 11)
@pytest.mark.parametrize("lean", [math.pi / 2, -math.pi / 2, math.pi / 2 - 1e-9, 3 * math.pi / 2])
def test_rhs_at_a_lean_of_pi_over_2_is_singular_not_nan(bike, lean):
    from appell.errors import SingularKinematicsError

    x = bike.operating_point(5.0)
    x[bike.state_index("phi")] = lean
    with pytest.raises(SingularKinematicsError, match=r"phi=.*singular configuration of whipple: a wheel lies flat"):
        bike.rhs(x)
    X = np.stack([bike.operating_point(5.0), x])
    with pytest.raises(SingularKinematicsError, match=r"x\[1\]"):
        bike.rhs(X)
    with pytest.raises(SingularKinematicsError):
        bike.jacobian(x)
    # just off the singularity the rhs is finite, and the check lets it through
    x[bike.state_index("phi")] = math.pi / 2 - 1e-3
    assert np.all(np.isfinite(bike.rhs(x)))


def test_simulate_refuses_a_front_wheel_off_the_ground(bike):
    from appell.errors import InvalidStateError

    x0 = bike.operating_point(5.0)
    x0[bike.state_index("delta")] = 0.2  # steered with the pitch of the straight run: front wheel lifted
    height = float(bike.front_contact_height(x0))
    assert height == pytest.approx(-4.63e-4, rel=1e-2)
    with pytest.raises(InvalidStateError, match=r"x0 .*front wheel's lowest point is 0.000463 m above the ground"):
        simulate(bike, x0, 0.1, dt=1e-3)
    with pytest.raises(InvalidStateError, match=r"complete_configuration\(x0\)"):
        simulate(bike, x0, 0.1, dt=1e-3, method="dop853")
    good = bike.complete_configuration(x0)
    assert abs(float(bike.front_contact_height(good))) < 1e-12
    assert simulate(bike, good, 0.1, dt=1e-3).status == "finished"


def test_simulate_batch_refuses_a_front_wheel_off_the_ground_per_row_parameters(bike):
    from appell.errors import InvalidStateError

    good = bike.initial_state(5.0, phi=0.05, delta=0.2)
    lifted = good.copy()
    lifted[bike.state_index("pitch")] += 0.01  # rear frame pitched: front wheel lifted
    with pytest.raises(InvalidStateError, match=r"X0\[1\] .*above the ground.*complete_configuration\(X0\)"):
        simulate_batch(bike, np.stack([good, lifted]), 0.1, dt=1e-3, controller=None)
    pressed = good.copy()
    pressed[bike.state_index("pitch")] -= 0.01
    with pytest.raises(InvalidStateError, match=r"X0\[1\] .*below the ground"):
        simulate_batch(bike, np.stack([good, pressed]), 0.1, dt=1e-3, controller=None)
    # a batch over a parameter: each row completed with its own front wheel radius is accepted ...
    other = WhippleBicycle(rF=0.30)
    mine = other.initial_state(5.0, phi=0.05, delta=0.2)
    assert abs(mine[bike.state_index("pitch")] - good[bike.state_index("pitch")]) > 1e-6
    X0, P = np.stack([good, mine]), np.stack([bike.p, other.p])
    res = simulate_batch(bike, X0, 0.1, dt=1e-3, controller=None, params=P)
    assert list(res.status) == ["finished", "finished"]
    # ... and checked against the wrong parameters it is off the ground
    with pytest.raises(InvalidStateError, match=r"X0\[1\]"):
        simulate_batch(bike, X0, 0.1, dt=1e-3, controller=None)
