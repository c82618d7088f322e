"""The slipping-contact unicycle and its stiff limit (issue #14, items 1, 3, 6)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from appell.analysis.stiff_limit import (
    SET2,
    slow_eigenvalue_error,
    stiff_limit_figure,
    stiff_limit_table,
    stiff_reference,
)
from appell.control import PD
from appell.errors import InvalidInputError, InvalidParameterError
from appell.models.registry import create_model, model_class
from appell.models.tyre import LinearTyre, MagicFormulaTyre
from appell.models.tyre_unicycle import (
    LaggedMagicFormulaTyreUnicycle,
    LaggedTyreUnicycle,
    MagicFormulaTyreUnicycle,
    TyreUnicycle,
)
from appell.models.unicycle import Unicycle

D8, D15 = math.radians(8.0), math.radians(15.0)
#: a second parameter set: heavier, taller body on a larger wheel
OTHER = {"m": 4.0, "h": 0.4, "R": 0.2, "J_y": 0.15, "J_x": 0.13, "m_w": 2.5}  # a rigid body: J_y <= J_x + J_z


@pytest.fixture(scope="module")
def tyre_model():
    return TyreUnicycle()


@pytest.fixture(scope="module")
def mf_model():
    return TyreUnicycle(tyre=MagicFormulaTyre())


def _general_state(model):
    x = model.operating_point(speed=4.0, omega_b=3.0, omega_s=-2.0)
    x[[0, 2, 3, 6, 7, 8, 14, 15]] = [0.3, -0.2, 0.4, 0.12, -0.1, 0.5, 0.05, -0.08]
    return x


def test_registry_and_dispatch():
    assert model_class("tyre_unicycle") is TyreUnicycle
    assert model_class("tyre_unicycle_mf") is MagicFormulaTyreUnicycle
    assert model_class("tyre_unicycle_lag") is LaggedTyreUnicycle
    assert model_class("tyre_unicycle_mf_lag") is LaggedMagicFormulaTyreUnicycle
    assert type(create_model("tyre_unicycle", mu=0.3)) is TyreUnicycle
    m = TyreUnicycle(tyre=MagicFormulaTyre(mu=0.2), cornering_stiffness=123.0, R=0.2)
    assert type(m) is MagicFormulaTyreUnicycle
    assert (m.params["mu"], m.params["cornering_stiffness"], m.params["R"]) == (0.2, 123.0, 0.2)
    assert m.tyre.cornering_stiffness == 123.0
    assert len(m.state_names) == 16 and m.state_names[14:] == ("v_sx", "v_sy")
    assert m.state_names[:14] == Unicycle.state_names


def test_pickle_round_trip(mf_model):
    again = pickle.loads(pickle.dumps(mf_model))
    assert type(again) is MagicFormulaTyreUnicycle and again.params == mf_model.params


def test_construction_errors():
    with pytest.raises(InvalidParameterError, match=r"relaxation_length=0\.0 m does not fit LaggedTyreUnicycle"):
        LaggedTyreUnicycle(relaxation_length=0.0)
    with pytest.raises(InvalidParameterError, match="shape_factor"):
        TyreUnicycle(shape_factor=1.3)  # not a field of the linear law
    with pytest.raises(InvalidParameterError, match="derived for MagicFormulaTyre"):
        MagicFormulaTyreUnicycle(tyre=LinearTyre())
    with pytest.raises(InvalidParameterError, match="mu="):
        TyreUnicycle(mu=-1.0)
    with pytest.raises(InvalidInputError, match="theta"):
        TyreUnicycle().initial_state(speed=1.0, theta=2.0)


@pytest.mark.slow
def test_straight_running_is_an_equilibrium_without_rolling_resistance():
    m = TyreUnicycle(rolling_resistance=0.0)
    for v in (0.0, 2.0, 5.0):
        xd = m.rhs(m.operating_point(speed=v, omega_b=1.0, omega_s=2.0))
        expect = np.zeros(16)
        expect[9], expect[11], expect[12], expect[13] = v, v / m.params["R"], 1.0, 2.0
        assert np.allclose(xd, expect, atol=1e-12)


@pytest.mark.parametrize("which", ["linear", "mf"])
@pytest.mark.slow
def test_jacobian_is_exact(which, tyre_model, mf_model):
    m = tyre_model if which == "linear" else mf_model
    x, u = _general_state(m), np.array([0.7, -0.4, 0.3])
    A, B = m.jacobian(x, u)
    h = 1e-6
    An = np.stack([(m.rhs(x + h * e, u) - m.rhs(x - h * e, u)) / (2 * h) for e in np.eye(16)], axis=1)
    Bn = np.stack([(m.rhs(x, u + h * e) - m.rhs(x, u - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
    assert np.max(np.abs(A - An)) < 1e-6 * np.max(np.abs(A))
    assert np.max(np.abs(B - Bn)) < 1e-6 * np.max(np.abs(B))
    Ab, Bb = m.jacobian_batch(np.stack([x, x]), np.stack([u, u]))
    assert np.allclose(Ab[1], A) and np.allclose(Bb[0], B)


def test_power_balance_is_exact_pointwise(mf_model):
    m = mf_model
    x, u = _general_state(m), np.array([0.7, -0.4, 0.3])
    xd = m.rhs(x, u)
    h = 1e-6
    dE = (m.energy(x + h * xd) - m.energy(x - h * xd)) / (2 * h)
    pb = m.power_balance(x, u)
    assert pb["P_slip"] < 0 and pb["P_roll"] < 0
    assert dE == pytest.approx(float(pb["P_motor"] + pb["P_slip"] + pb["P_roll"]), rel=1e-7)


def test_contact_centre_speed_matches_geometry(tyre_model):
    """V_cx against the derivative of the contact centre C = (x_G - R s_psi s_th, y_G + R c_psi s_th, 0)."""
    m = tyre_model
    x = _general_state(m)
    R = m.params["R"]

    def C(x):
        th, psi = x[6], x[8]
        return np.array([x[9] - R * np.sin(psi) * np.sin(th), x[10] + R * np.cos(psi) * np.sin(th)])

    xd = m.rhs(x)
    h = 1e-6
    vC = (C(x + h * xd) - C(x - h * xd)) / (2 * h)
    psi = x[8]
    assert m.contact(x)["V_cx"] == pytest.approx(vC @ [np.cos(psi), np.sin(psi)], rel=1e-8)


def test_normal_force_from_the_vertical_momentum_balance(mf_model):
    """N = m_tot (g + z_com'') with z_com'' by finite differences of an accurate run."""
    m = mf_model
    p = m.params
    m_B = p["m"] + p["m_b"] + p["m_s"]
    m_tot = m_B + p["m_w"]
    assert m.contact(m.operating_point(speed=0.0))["N"] == pytest.approx(m_tot * p["g"])
    x0, u = _general_state(m), np.array([0.7, -0.4, 0.3])

    def z_com(x):
        th, ga = x[..., 6], x[..., 7]
        return (m_tot * p["R"] * np.cos(th) + m_B * p["h"] * np.cos(th) * np.cos(ga)) / m_tot

    h = 1e-4
    sol = solve_ivp(
        lambda t, x: m.rhs(x, u), (0, 2 * h), x0, method="DOP853", rtol=1e-13, atol=1e-13, t_eval=[0, h, 2 * h]
    )
    z = z_com(sol.y.T)
    zdd = (z[2] - 2 * z[1] + z[0]) / h**2
    N_mid = m.contact(sol.y.T[1], u)["N"]
    assert N_mid == pytest.approx(m_tot * (p["g"] + zdd), rel=1e-5)
    assert abs(N_mid - m_tot * p["g"]) > 1.0  # a dynamic state: N is not the weight


def test_friction_report_errors(tyre_model):
    x = np.stack([tyre_model.operating_point(speed=5.0)] * 3)
    with pytest.raises(InvalidInputError, match="threshold"):
        tyre_model.friction_report([0, 1, 2], x, np.zeros((3, 3)), threshold=1.5)
    with pytest.raises(InvalidInputError, match="t has 2 samples"):
        tyre_model.friction_report([0, 1], x, np.zeros((3, 3)))
    rep = tyre_model.friction_report([0, 1, 2], x, np.zeros((3, 3)))
    assert rep["max_friction_use"] == 0.0 and math.isnan(rep["slip_onset_time"])


def test_derived_columns(tyre_model):
    m = tyre_model
    x = np.stack([_general_state(m), m.operating_point(speed=5.0)])
    u = np.zeros((2, 3))
    d = m.derived_columns(x, u)
    for key in m.derived_units:
        assert key in d and d[key].shape == (2,)
    assert d["friction_use"][0] == pytest.approx(np.hypot(d["F_x"][0], d["F_y"][0]) / (m.params["mu"] * d["N"][0]))
    assert d["slip_velocity_y"][0] == x[0, 15]
    assert d["theta_dot"][1] == 0.0 and d["speed"][1] == pytest.approx(5.0)
    assert m.unit("F_y") == "N" and m.unit("v_sx") == "m/s"


@pytest.mark.parametrize("params", [{}, OTHER], ids=["table2", "other"])
@pytest.mark.parametrize("tyre", [LinearTyre(rolling_resistance=0.0), MagicFormulaTyre(rolling_resistance=0.0, mu=0.5)])
def test_stiff_limit_slow_eigenvalues(params, tyre):
    ref = Unicycle(**params)
    stiff = TyreUnicycle(tyre=tyre.scaled(1e4), **params)
    for v, wb, ws in [(0.5, 0.0, 0.0), (2.0, 0.0, 0.0), (5.0, 0.0, 0.0), (8.0, 0.0, 0.0), (5.0, 10.0, -20.0)]:
        w0 = np.linalg.eigvals(ref.linearize(speed=v, omega_b=wb, omega_s=ws)[0])
        w = np.linalg.eigvals(stiff.linearize(speed=v, omega_b=wb, omega_s=ws)[0])
        err, fast = slow_eigenvalue_error(w, w0)
        assert err < 1e-3, (v, wb, ws, err)
        assert len(fast) == 2 and np.all(fast.real < -1e4)
    # and the soft tyre is measurably different (the test can fail)
    soft = TyreUnicycle(tyre=tyre, **params)
    w0 = np.linalg.eigvals(ref.linearize(speed=5.0)[0])
    assert slow_eigenvalue_error(np.linalg.eigvals(soft.linearize(speed=5.0)[0]), w0)[0] > 1e-2


def test_stiff_limit_set2_trajectory():
    ref = Unicycle()
    x0 = ref.initial_state(**SET2)
    t = np.linspace(0.0, 5.0, 501)
    _, x_ref = stiff_reference(ref, x0, 5.0, PD(), t_eval=t)
    # the no-slip Radau reference agrees with today's dop853 run
    from appell.simulate import simulate

    sol = simulate(ref, x0, 5.0, dt=0.01, controller=PD(), method="dop853-scipy")
    assert np.max(np.abs(sol.x[:, 6:9] - x_ref[:, 6:9])) < 1e-6
    stiff = TyreUnicycle(tyre=LinearTyre(rolling_resistance=0.0).scaled(1e4))
    _, x = stiff_reference(stiff, TyreUnicycle.from_no_slip(x0), 5.0, PD(), t_eval=t)
    assert np.max(np.abs(x[:, 6:9] - x_ref[:, 6:9])) < 1e-3
    assert np.max(np.abs(x[:, 14:])) < 1e-4  # the slip velocities stay tiny


def test_stiff_limit_table_and_figure(tmp_path):
    rows = stiff_limit_table(factors=(1.0, 1e2, 1e4), speeds=(2.0, 5.0), trajectory=False)
    errs = [r["eig_error_v5"] for r in rows]
    assert errs[0] > 10 * errs[1] > 100 * errs[2]  # first-order convergence in 1/stiffness
    assert rows[-1]["eig_error_v2"] < 1e-3 and np.isnan(rows[-1]["trajectory_error"])
    fig = stiff_limit_figure(rows, tmp_path / "stiff.png")
    assert (tmp_path / "stiff.png").stat().st_size > 0
    assert len(fig.axes) == 2


def test_rolling_resistance_shifts_the_equilibrium_pitch():
    """Steady running at 5 m/s with rolling resistance: the motor torque that holds the speed
    pitches the body forward by asin(f_r R N / (m_B g h)) (moment balances of wheel and body)."""
    f_r = 0.02
    m = TyreUnicycle(tyre=LinearTyre(rolling_resistance=f_r))
    p = m.params
    v = 5.0

    def residual(z):
        gamma, M_w, v_sx = z
        x = m.operating_point(speed=v)
        x[7], x[14] = gamma, v_sx
        x[1] = (v - v_sx) / p["R"]  # keep the contact centre at speed v
        xd = m.rhs(x, [M_w, 0.0, 0.0])
        return [xd[1], xd[3], xd[14]]

    gamma, M_w, v_sx = fsolve(residual, [0.0, 0.1, 0.0], xtol=1e-14)
    assert np.max(np.abs(residual([gamma, M_w, v_sx]))) < 1e-10
    m_B = p["m"] + p["m_b"] + p["m_s"]
    N = (m_B + p["m_w"]) * p["g"]
    rolling = f_r * p["R"] * N * math.tanh(p["R"] * (v - v_sx) / p["R"] / p["low_speed"])
    assert M_w == pytest.approx(rolling, rel=1e-9)
    assert gamma == pytest.approx(math.asin(rolling / (m_B * p["g"] * p["h"])), rel=1e-9)
    assert gamma > math.radians(0.5)  # ~0.8 deg forward
    assert abs(v_sx) < 1e-12  # no traction is needed at steady speed


def _run(model, x0, t_final):
    from appell.simulate import simulate

    return simulate(model, x0, t_final, dt=0.01, controller=PD(), method="dop853-scipy")


@pytest.mark.slow
def test_energy_balance_with_slipping():
    """E(T) - E(0) = motor work + slip work + rolling-resistance work (both <= 0), set 3 on ice."""
    m = TyreUnicycle(tyre=MagicFormulaTyre(mu=0.1))
    ctrl = PD().bind(m)
    x0 = m.initial_state(speed=5.0, theta=D15, gamma=D15, psi=D15)

    def f(_t, y):
        x = y[:16]
        u = ctrl(x)
        pb = m.power_balance(x, u)
        return np.concatenate([m.rhs(x, u), [pb["P_motor"], pb["P_slip"], pb["P_roll"]]])

    sol = solve_ivp(f, (0.0, 5.0), np.concatenate([x0, np.zeros(3)]), method="DOP853", rtol=1e-11, atol=1e-11)
    W_motor, W_slip, W_roll = sol.y[16:, -1]
    dE = m.energy(sol.y[:16, -1]) - m.energy(x0)
    scale = max(abs(W_motor), abs(W_slip) + abs(W_roll), abs(dE))
    assert W_slip < -1.0 and W_roll < -1.0  # it does slip and roll
    assert abs(dE - (W_motor + W_slip + W_roll)) < 1e-6 * scale


@pytest.mark.slow
def test_ice_slips_and_asphalt_matches_no_slip():
    ref = Unicycle()
    x0 = ref.initial_state(speed=5.0, theta=D15, gamma=D15, psi=D15)
    base = _run(ref, x0, 10.0)
    out = {}
    for mu in (0.1, 0.8):
        m = TyreUnicycle(tyre=MagicFormulaTyre(mu=mu))
        sol = _run(m, TyreUnicycle.from_no_slip(x0), 10.0)
        out[mu] = (sol, m.friction_report(sol.t, sol.x, sol.u))
    sol, rep = out[0.1]
    assert rep["max_friction_use"] > 0.999 and 0.0 < rep["slip_onset_time"] < 10.0
    assert rep["max_abs_slip_ratio"] > 0.5  # the wheel spins on ice
    assert np.max(np.abs(sol.x[:, 6:9] - base.x[:, 6:9])) > 0.05  # ice changes the run
    sol, rep = out[0.8]
    assert math.isnan(rep["slip_onset_time"]) and rep["max_friction_use"] < 0.5
    assert rep["min_normal_force"] > 0.5 * 68.67
    assert np.max(np.abs(sol.x[:, 6:9] - base.x[:, 6:9])) < 0.02  # about 5 % of the 15 deg start


@pytest.fixture(scope="module")
def lagged_model():
    return TyreUnicycle(tyre=MagicFormulaTyre(relaxation_length=0.1))


@pytest.mark.slow
def test_relaxation_length_adds_lag_states(lagged_model):
    m = lagged_model
    assert type(m) is LaggedMagicFormulaTyreUnicycle and m.n_states == 18
    assert m.state_names[16:] == ("kappa_lag", "s_y_lag") and m.params["relaxation_length"] == 0.1
    x = np.concatenate([_general_state(TyreUnicycle()), [0.01, -0.02]])
    u = np.array([0.7, -0.4, 0.3])
    xd = m.rhs(x, u)
    c = m.contact(x, u)
    V_ref = math.hypot(c["V_cx"], m.params["low_speed"])
    # sigma s_lag' = V_ref (s - s_lag), s = -v_s / V_ref (Pacejka 2012, ch. 7)
    assert xd[16] == pytest.approx(V_ref * (c["kappa"] - x[16]) / 0.1, rel=1e-12)
    assert xd[17] == pytest.approx(V_ref * (c["s_y"] - x[17]) / 0.1, rel=1e-12)
    # the force follows the lagged slip, not the kinematic one
    fx, fy = m.tyre.forces(x[16], x[17], -x[6], load=c["N"])
    assert (c["F_x"], c["F_y"]) == (pytest.approx(fx, rel=1e-12), pytest.approx(fy, rel=1e-12))
    A, _ = m.jacobian(x, u)
    h = 1e-6
    An = np.stack([(m.rhs(x + h * e, u) - m.rhs(x - h * e, u)) / (2 * h) for e in np.eye(18)], axis=1)
    assert np.max(np.abs(A - An)) < 1e-6 * np.max(np.abs(A))
    # lag time constant relaxation_length / V_ref
    assert -1.0 / A[16, 16] == pytest.approx(0.1 / V_ref, rel=1e-9)
    # the energy balance still holds
    dE = (m.energy(x + h * xd) - m.energy(x - h * xd)) / (2 * h)
    pb = m.power_balance(x, u)
    assert dE == pytest.approx(float(pb["P_motor"] + pb["P_slip"] + pb["P_roll"]), rel=1e-7)
    assert m.from_no_slip(np.zeros(14)).shape == (18,)


def test_stiff_limit_table_trajectory_column():
    (row,) = stiff_limit_table(factors=(1e4,), speeds=(5.0,), trajectory=True, t_final=2.0)
    assert row["trajectory_error"] < 1e-3 and row["eig_error_v5"] < 1e-3
    assert row["fast_mode"] < -1e6


@pytest.mark.parametrize("name", ["tyre_unicycle_lag", "tyre_unicycle_mf_lag"])
def test_lagged_models_construct_from_the_registry(name):
    """Issue #22: the shipped lagged entry points build with no arguments, with the relaxation
    length their parameter table declares (the default law had none, and was refused)."""
    cls = model_class(name)
    declared = next(p.default for p in cls.parameters if p.name == "relaxation_length")
    model = create_model(name)
    assert declared > 0
    assert model.tyre.relaxation_length == model.params["relaxation_length"] == declared
    assert model.n_states == 18
