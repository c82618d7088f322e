"""The NMPC (issue #25, item 3): limits kept, angles recovered, held at its rate, recorded, cached C."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from appell.control import NMPC
from appell.errors import InvalidInputError
from appell.registry import controller
from appell.simulate import simulate

ANGLES = ("theta", "gamma", "psi")


@pytest.fixture(scope="module")
def table3_set2_run(unicycle):
    """5 s from the Table 3 set 2 start (8 deg) under 5 N m limits, RTI at 50 Hz, compiled C."""
    ctrl = NMPC(unicycle, 1.0, 50, 50.0, limits=5.0, mode="rti", reference={"speed": 5.0})
    x0 = unicycle.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    return simulate(unicycle, x0, 5.0, 1e-3, ctrl, method="rk4")


def test_rti_keeps_the_limits_and_recovers_the_angles_by_4_s(unicycle, table3_set2_run):
    sol = table3_set2_run
    assert sol.status == "finished"
    u = np.asarray(sol.u)
    assert np.max(np.abs(u)) <= 5.0 + 1e-9
    assert np.max(np.abs(u)) > 4.9  # the limits bind: the start needs more than 5 N m
    t, x = np.asarray(sol.t), np.asarray(sol.x)
    idx = [unicycle.state_names.index(s) for s in ANGLES]
    assert np.degrees(np.abs(x[t >= 4.0][:, idx]).max()) < 0.5
    assert np.degrees(np.abs(x[0, idx]).min()) > 7.9


def test_the_input_is_held_at_the_control_rate(table3_set2_run):
    sol = table3_set2_run
    t, u = np.asarray(sol.t), np.asarray(sol.u)
    # 20 solver steps of 1 ms per 50 Hz sample: every row of a sample repeats its first
    samples = np.floor(t / 0.02 + 1e-9).astype(int)
    for k in range(0, 200, 7):
        rows = u[samples == k]
        assert len(rows) >= 20 and np.all(rows == rows[0])
    assert not np.all(u[samples == 0][0] == u[samples == 1][0])


def test_every_control_step_is_recorded(table3_set2_run):
    rec = table3_set2_run.meta["nmpc"]
    times = np.asarray(rec["solve_time_s"])
    # one solve per sample: t = 0, 0.02, ..., 5.0 (the last for the final saved sample)
    assert len(times) == 251 and np.all(times > 0)
    assert rec["iterations"] == [1] * 251  # RTI: one SQP iteration per step
    assert sum(rec["status_counts"].values()) == 251
    assert rec["mode"] == "rti" and rec["rate_hz"] == 50.0 and rec["compiled"] is True
    json.dumps(rec)  # JSON-ready (saved with the solution)


def test_converged_mode_iterates_and_keeps_the_limits(unicycle):
    ctrl = NMPC(unicycle, 1.0, 50, 50.0, limits=5.0, mode="converged", reference={"speed": 5.0})
    x0 = unicycle.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    sol = simulate(unicycle, x0, 1.0, 1e-3, ctrl, method="rk4")
    rec = sol.meta["nmpc"]
    assert max(rec["iterations"]) > 1
    assert np.max(np.abs(np.asarray(sol.u))) <= 5.0 + 1e-9
    idx = [unicycle.state_names.index(s) for s in ANGLES]
    x = np.asarray(sol.x)
    assert np.abs(x[-1, idx]).max() < np.abs(x[0, idx]).max() / 2


def test_flywheel_speed_limits_are_constraints(unicycle):
    # unlimited, the steering flywheel reaches 23 rad/s from this start; limited to 12 it stays there
    ctrl = NMPC(unicycle, 1.0, 50, 50.0, limits={"torque": 5.0, "flywheel_rate": 12.0}, reference={"speed": 5.0})
    x0 = unicycle.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    sol = simulate(unicycle, x0, 4.0, 1e-3, ctrl, method="rk4")
    d = unicycle.derived_columns(np.asarray(sol.x), np.asarray(sol.u))
    # enforced at the nodes, linearized: between them it may overshoot a little
    assert np.abs(d["beta_dot"]).max() <= 12.0 * 1.02
    assert np.abs(d["beta_dot"]).max() > 11.0
    assert np.max(np.abs(np.asarray(sol.u))) <= 5.0 + 1e-9
    idx = [unicycle.state_names.index(s) for s in ANGLES]
    assert np.degrees(np.abs(np.asarray(sol.x)[-1, idx]).max()) < 0.5


def test_the_registry_and_the_scenario_build_it(unicycle, tmp_path):
    c = controller("nmpc", unicycle)
    assert isinstance(c, NMPC) and c.horizon_s == 1.0 and c.intervals == 50 and c.mode == "rti"
    with pytest.raises(InvalidInputError, match="takes no gains"):
        controller("nmpc", unicycle, (1.0,))
    from appell.scenario import load_scenario

    path = tmp_path / "nmpc.toml"
    path.write_text(
        '[operating_point]\nspeed = 4.0\n[controller]\ntype = "nmpc"\nhorizon_s = 0.8\nintervals = 40\n'
        'rate_hz = 25.0\nmode = "converged"\n[limits]\ntorque_Nm = 4.0\nflywheel_rate = 50.0\n[solver]\nt_final = 0.1\n'
        '[output]\nname = "n"\nfigures = false\n'
    )
    sc = load_scenario(path)
    _, _, law = sc.build()
    assert isinstance(law, NMPC)
    assert (law.horizon_s, law.intervals, law.rate_hz, law.mode) == (0.8, 40, 25.0, "converged")
    assert np.allclose(law.torque_limits, 4.0)  # the [limits] torques are its constraints, no wrapper
    assert law._d_rate_limit.tolist() == [50.0, 50.0]  # and the flywheel speeds (M_b's and M_s's)
    assert law.reference == {"speed": 4.0}


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"mode": "fast"}, "mode"),
        ({"horizon_s": 0.0}, "horizon_s"),
        ({"horizon_s": float("nan")}, "horizon_s"),
        ({"intervals": 0}, "intervals"),
        ({"intervals": 2.5}, "intervals"),
        ({"rate_hz": -1.0}, "rate_hz"),
        ({"limits": {"torque": 5.0, "flywheel_rate": -1.0}}, "flywheel_rate"),
        ({"limits": {"torque": 5.0, "flywheel_rate": {"M_w": 10.0}}}, "flywheel"),
        ({"limits": {"voltage": 5.0}}, "voltage"),
        ({"limits": -1.0}, "positive"),
        ({"weights": {"x_G": 1.0}}, "x_G"),
    ],
)
def test_bad_options_are_refused(unicycle, kwargs, fragment):
    with pytest.raises(InvalidInputError, match=fragment):
        NMPC(unicycle, **kwargs)


def test_an_unbound_nmpc_says_so():
    with pytest.raises(InvalidInputError, match="not bound"):
        NMPC().law(0.0, np.zeros(14))


def test_appell_simulate_runs_an_nmpc_scenario_and_reports_its_solve_times(tmp_path, capsys):
    from appell.cli import main
    from appell.simulate import Solution

    path = tmp_path / "nmpc.toml"
    path.write_text(
        '[operating_point]\nspeed = 5.0\n[initial]\ntheta_deg = 3.0\n[controller]\ntype = "nmpc"\n'
        '[limits]\ntorque_Nm = 5.0\n[solver]\nt_final = 0.2\n[output]\nname = "n"\nfigures = false\n'
    )
    try:
        main(["simulate", str(path), "--out", str(tmp_path / "out")])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = " ".join(capsys.readouterr().out.split())
    assert code == 0
    assert "NMPC (rti, 50 Hz): 11 control steps" in out and "QP status: success 11" in out
    sol = Solution.load(tmp_path / "out" / "n.npz")
    assert len(sol.meta["nmpc"]["solve_time_s"]) == 11


def test_the_uncompiled_functions_give_the_same_inputs(unicycle):
    x = unicycle.initial_state(speed=5.0, theta=0.05, gamma=-0.03, psi=0.02)
    compiled = NMPC(unicycle, 0.5, 25, 50.0, limits=5.0, reference={"speed": 5.0})
    virtual = NMPC(unicycle, 0.5, 25, 50.0, limits=5.0, reference={"speed": 5.0}, compile=False)
    a, b = compiled(x), virtual(x)
    assert np.allclose(a, b, rtol=1e-8, atol=1e-10) and np.abs(a).max() > 0.1
