"""A corpus of bad command lines and files: every one is a one-line error with exit code 2.

Table-driven over every command (``report``, ``equations``, ``analyze``, ``simulate``,
``locus``, ``animate``, ``sweep``, ``study``). Each case runs in-process through
:func:`appell.cli.main` under an alarm (no hang), and checks: exit code 2, exactly one line
``error: ...`` on stderr containing the expected fragment, no traceback, and every file that
existed before (an earlier run's outputs among them) is unchanged.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from appell.cli import main

GOOD_SCENARIO = """
[operating_point]
speed = 5.0
[initial]
theta_deg = 5.0
[solver]
t_final = 0.05
[output]
name = "run"
figures = false
"""

GOOD_SWEEP = """
name = "tiny"
kind = "linear"
chunk_size = 2
[axes."operating_point.speed"]
values = [1.0, 2.0]
"""

LONG = "n" * 300

#: A path scenario: a straight line of ``length`` m, ``accel`` m/s^2 and ``extra`` in [path.speed].
_PATH_SCENARIO = """
[path]
segments = [{{ type = "line", length = {length} }}]
[path.speed]
cruise = 2.0
accel = {accel}
decel = 0.8
{extra}
[controller]
type = "path"
[solver]
method = "rk4"
t_final = 1.0
"""

#: Bad scenario files: (file body, fragment of the error line).
SCENARIOS: dict[str, tuple[str, str]] = {
    "invalid-toml": ("[solver\n", "invalid TOML"),
    "invalid-toml-value": ("[solver]\ndt = \n", "invalid TOML"),
    "duplicate-key": ("[solver]\ndt = 1e-3\ndt = 2e-3\n", "invalid TOML"),
    "empty": ("", "the scenario file is empty"),
    "only-comments": ("# nothing\n# here\n", "the scenario file is empty"),
    "unknown-section": ("[solvr]\ndt = 1e-3\n", "solvr: unknown key"),
    "unknown-top-key": ('colour = "red"\n', "colour: unknown key"),
    "unknown-solver-key": ("[solver]\nstep = 1e-3\n", "solver.step: unknown key"),
    "unknown-method": ('[solver]\nmethod = "euler"\n', "solver.method"),
    "unknown-method-lists-registered": ('[solver]\nmethod = "euler"\n', "choose one of dop853, dop853-compiled"),
    "method-not-a-string": ("[solver]\nmethod = 4\n", "solver.method"),
    "dt-zero": ("[solver]\ndt = 0.0\n", "solver.dt"),
    "dt-negative": ("[solver]\ndt = -1e-3\n", "solver.dt"),
    "dt-nan": ("[solver]\ndt = nan\n", "solver.dt"),
    "dt-inf": ("[solver]\ndt = inf\n", "solver"),
    "dt-denormal": ("[solver]\ndt = 1e-320\n", "steps"),
    "dt-string": ('[solver]\ndt = "fast"\n', "solver.dt"),
    "dt-above-t-final": ("[solver]\ndt = 2.0\nt_final = 1.0\n", "larger than t_final"),
    "t-final-zero": ("[solver]\nt_final = 0.0\n", "solver.t_final"),
    "t-final-nan": ("[solver]\nt_final = nan\n", "solver.t_final"),
    "t-final-huge": ("[solver]\nt_final = 1e9\n", "steps"),
    "t-final-bool": ("[solver]\nt_final = true\n", "solver.t_final"),
    "save-every-zero": ("[solver]\nsave_every = 0\n", "solver.save_every"),
    "save-every-2-64": ("[solver]\nsave_every = 18446744073709551616\n", "solver.save_every"),
    "save-every-float": ("[solver]\nsave_every = 1.5\n", "solver.save_every"),
    "rtol-zero": ('[solver]\nmethod = "dop853"\nrtol = 0.0\n', "solver.rtol"),
    "rtol-tiny": ('[solver]\nmethod = "dop853"\nrtol = 1e-300\n', "rtol=1e-300"),
    "atol-negative": ('[solver]\nmethod = "dop853"\natol = -1.0\n', "solver.atol"),
    "atol-inf": ('[solver]\nmethod = "dop853"\natol = inf\n', "atol"),
    "unknown-model": ('[model]\nname = "bicycle"\n', "model.name"),
    "unknown-parameter": ("[model]\nmass = 2.0\n", "model.mass: unknown key"),
    "parameter-zero": ("[model]\nm_w = 0.0\n", "model.m_w"),
    "parameter-negative": ("[model]\nR = -0.1\n", "model.R"),
    "parameter-nan": ("[model]\nm = nan\n", "model.m"),
    "parameter-string": ('[model]\nm = "heavy"\n', "model.m"),
    "parameter-huge-inertia": ("[model]\nJ_x = 1e308\n", "no rigid body"),
    "triangle-inequality": ("[model]\nJ_z = 0.5\n", "no rigid body"),
    "unknown-op-key": ("[operating_point]\nvelocity = 5.0\n", "operating_point.velocity: unknown key"),
    "op-speed-huge": ("[operating_point]\nspeed = 1e300\n", "operating_point.speed"),
    "op-speed-nan": ("[operating_point]\nspeed = nan\n", "operating_point.speed"),
    "op-speed-string": ('[operating_point]\nspeed = "fast"\n', "operating_point.speed"),
    "unknown-initial": ("[initial]\nlean = 0.1\n", "initial.lean: unknown key"),
    "initial-deg-of-non-angle": ("[initial]\nx_G_deg = 1.0\n", "initial.x_G_deg: unknown key"),
    "initial-both-units": ("[initial]\ntheta = 0.1\ntheta_deg = 5.0\n", "not both"),
    "initial-singular": ("[initial]\ntheta_deg = 90.0\n", "singularity"),
    "initial-beyond": ("[initial]\ngamma = 2.0\n", "singularity"),
    "initial-nan": ("[initial]\npsi = nan\n", "initial.psi"),
    "initial-string": ('[initial]\npsi = "a"\n', "initial.psi"),
    "initial-bool": ("[initial]\npsi = true\n", "initial.psi"),
    "gains-count": ("[controller]\ngains = [1.0, 2.0]\n", "controller.gains"),
    "gains-nan": ("[controller]\ngains = [nan, 15.0, 30.0, 15.0, 15.0, 15.0]\n", "gains[0] = nan"),
    "gains-inf": ("[controller]\ngains = [15.0, 15.0, inf, 15.0, 15.0, 15.0]\n", "gains[2] = inf"),
    "gains-strings": ('[controller]\ngains = ["a", "b", "c", "d", "e", "f"]\n', "controller.gains"),
    "controller-type": ('[controller]\ntype = "lqr"\n', "controller.type"),
    "controller-type-lists-registered": ('[controller]\ntype = "lqr"\n', "choose one of pd, default, none, path"),
    "fall-angle-90": ("[limits]\nfall_angle_deg = 90.0\n", "limits.fall_angle_deg"),
    "fall-angle-zero": ("[limits]\nfall_angle_deg = 0.0\n", "limits.fall_angle_deg"),
    "output-name-slash": ('[output]\nname = "../x"\n', "output.name"),
    "output-name-space": ('[output]\nname = "a b"\n', "output.name"),
    "output-csv-string": ('[output]\ncsv = "yes"\n', "output.csv"),
    "output-figures-int": ("[output]\nfigures = 1\n", "output.figures"),
    "dt-bool": ("[solver]\ndt = true\n", "solver.dt"),
    "parameter-numeric-string": ('[model]\nm_w = "2.0"\n', "model.m_w"),
    "op-bool": ("[operating_point]\nspeed = true\n", "operating_point.speed"),
    "section-not-table": ("solver = 3\n", "solver"),
    "disc-with-pd": ('[model]\nname = "rolling_disc"\n', "declares no PD law"),
    # refused at once with the estimate and the key to change (issue #22, item 8)
    "path-accel-tiny": (_PATH_SCENARIO.format(length=20.0, accel=1e-12, extra=""), "[path.speed].accel = 1e-12"),
    "path-spacing-tiny": (
        _PATH_SCENARIO.format(length=20.0, accel=0.5, extra="spacing = 1e-9"),
        "[path.speed].spacing = 1e-09 m on a path of 20 m: the speed profile has 2e+10 grid points",
    ),
    "path-1e9-m": (_PATH_SCENARIO.format(length=1e9, accel=0.5, extra=""), "on a path of 1e+09 m"),
    "route-cruise-tiny": (
        '[path]\nroute = "iso_lane_change"\ncruise = 1e-6\n[controller]\ntype = "path"\n',
        "cruise = 1e-06 m/s",
    ),
    "disc-unknown-op": (
        '[model]\nname = "rolling_disc"\n[controller]\ntype = "none"\n[operating_point]\nomega_b = 1.0\n',
        "operating_point.omega_b",
    ),
}

_PATH_RUN = '[controller]\ntype = "path"\n[solver]\nt_final = 1.0\n'
_LINE = '[path]\nsegments = [{ type = "line", length = 10.0 }]\n'
_SPEED = "[path.speed]\ncruise = 1.0\naccel = 1.0\ndecel = 1.0\n"
_WHIPPLE = '[model]\nname = "whipple"\n'
_NO_CONTROL = '[controller]\ntype = "none"\n'


def _path_option(line: str) -> str:
    """A path run on a 10 m line with one more ``[controller]`` key."""
    return _PATH_RUN.replace('"path"\n', f'"path"\n{line}\n') + _LINE + _SPEED


#: Issue #22 item 9: lax or non-finite values in the newer sections ([path], [path.speed],
#: routes, [limits], [tyre], the path follower's [controller] keys).
SCENARIOS.update(
    {
        "path-closed-string": (
            _PATH_RUN + '[path]\nwaypoints = [[0, 0], [5, 0], [5, 5]]\nclosed = "false"\n' + _SPEED,
            "[path].closed = 'false' is not a boolean",
        ),
        "path-segment-closed-int": (
            _PATH_RUN + '[path]\nsegments = [{ type = "waypoints", points = [[0, 0], [5, 0]], closed = 0 }]\n' + _SPEED,
            "segments[0].closed = 0 is not a boolean",
        ),
        "path-length-bool": (_PATH_RUN + _LINE.replace("10.0", "true") + _SPEED, "line length = True"),
        "path-length-string": (_PATH_RUN + _LINE.replace("10.0", '"10"') + _SPEED, "line length = '10'"),
        "path-start-bool": (_PATH_RUN + _LINE + "start = [true, 0.0]\n" + _SPEED, "[path].start[0] = True"),
        "path-heading-string": (_PATH_RUN + _LINE + 'heading_deg = "90"\n' + _SPEED, "[path].heading_deg = '90'"),
        "path-waypoint-bool": (
            _PATH_RUN + "[path]\nwaypoints = [[0, 0], [5, true], [5, 5]]\n" + _SPEED,
            "waypoints[1] = [5, True] is not a pair of numbers",
        ),
        "path-arc-angle-bool": (
            _PATH_RUN + '[path]\nsegments = [{ type = "arc", radius = 5.0, angle = true }]\n' + _SPEED,
            "arc angle = True",
        ),
        "speed-stops-float": (_PATH_RUN + _LINE + _SPEED + "stops = 5.0\n", "[path.speed].stops = 5.0 is not a list"),
        "speed-stops-string": (_PATH_RUN + _LINE + _SPEED + 'stops = "5"\n', "stops = '5' is not a list"),
        "speed-cruise-bool": (_PATH_RUN + _LINE + _SPEED.replace("cruise = 1.0", "cruise = true"), "cruise = True"),
        "speed-accel-string": (_PATH_RUN + _LINE + _SPEED.replace("accel = 1.0", 'accel = "1"'), "accel = '1'"),
        "speed-decel-inf": (_PATH_RUN + _LINE + _SPEED.replace("decel = 1.0", "decel = inf"), "decel = inf"),
        "speed-lateral-accel-nan": (_PATH_RUN + _LINE + _SPEED + "lateral_accel = nan\n", "lateral_accel = nan"),
        "route-name-int": (_PATH_RUN + "[path]\nroute = 3\n", "unknown route 3"),
        "route-cruise-bool": (_PATH_RUN + '[path]\nroute = "iso_lane_change"\ncruise = true\n', "cruise = True"),
        "route-cruise-string": (_PATH_RUN + '[path]\nroute = "iso_lane_change"\ncruise = "3"\n', "cruise = '3'"),
        "limits-torque-bool": ("[limits]\ntorque_Nm = true\n", "limits.torque_Nm: must be a number"),
        "limits-torque-inf": ("[limits]\ntorque_Nm = inf\n", "limits.torque_Nm: must be a finite positive limit"),
        "limits-torque-table-bool": (
            "[limits]\ntorque_Nm = { M_w = true }\n",
            "limits.torque_Nm: M_w: must be a number",
        ),
        "limits-rate-string": ('[limits]\nflywheel_rate = "300"\n', "limits.flywheel_rate: must be a number"),
        "limits-rate-nan": ("[limits]\nflywheel_rate = nan\n", "limits.flywheel_rate: must be a finite"),
        "limits-fall-angle-bool": ("[limits]\nfall_angle_deg = true\n", "limits.fall_angle_deg"),
        "controller-preview-bool": (_path_option("preview = true"), "controller.preview"),
        "controller-preview-inf": (_path_option("preview = inf"), "controller.preview"),
        "controller-preview-past-the-profile": (_path_option("preview = 1e9"), "preview=1e+09 s is longer than"),
        "controller-speed-gain-nan": (_path_option("speed_gain = nan"), "controller.speed_gain"),
        "controller-input-weight-inf": (_path_option("input_weight = inf"), "controller.input_weight"),
        "controller-hold-input-int": (_path_option("hold_input = 1"), "controller.hold_input"),
        "gains-bool": ("[controller]\ngains = [true, 15.0, 30.0, 15.0, 15.0, 15.0]\n", "controller.gains"),
        "tyre-mu-bool": ("[tyre]\nmu = true\n", "tyre.mu"),
        "tyre-mu-inf": ("[tyre]\nmu = inf\n", "tyre.mu"),
        "tyre-law-int": ("[tyre]\nlaw = 1\n", "tyre.law"),
    }
)

#: Issue #22 item 10: physically impossible values and options a section would silently ignore.
SCENARIOS.update(
    {
        "tyre-mu-absurd": ("[tyre]\nmu = 50.0\n", "tyre.mu: mu=50 is above its upper bound 5"),
        "tyre-mu-zero": ("[tyre]\nmu = 0.0\n", "tyre.mu"),
        "tyre-shape-factor-3": ('[tyre]\nlaw = "magic_formula"\nshape_factor = 3.0\n', "tyre.shape_factor"),
        "tyre-shape-factor-2": ('[tyre]\nlaw = "magic_formula"\nshape_factor = 2.0\n', "give a value below 2"),
        "tyre-shape-factor-1": ('[tyre]\nlaw = "magic_formula"\nshape_factor = 1.0\n', "give a value above 1"),
        "tyre-rolling-resistance-2": ("[tyre]\nrolling_resistance = 2.0\n", "tyre.rolling_resistance"),
        "tyre-rolling-resistance-negative": ("[tyre]\nrolling_resistance = -0.01\n", "tyre.rolling_resistance"),
        "rtol-one": ('[solver]\nmethod = "dop853"\nrtol = 1.0\n', "solver.rtol: rtol=1 is not below 1"),
        "rtol-five": ('[solver]\nmethod = "radau"\nrtol = 5.0\n', "solver.rtol"),
        "atol-ten": ('[solver]\nmethod = "dop853"\natol = 10.0\n', "solver.atol: atol=10 is not below 0.001"),
        # larger than the states a run starts from (1 deg = 17 mrad): ran silently 0.03 deg off
        "atol-0.9": ('[solver]\nmethod = "dop853"\natol = 0.9\n', "solver.atol: atol=0.9 is not below 0.001"),
        "rtol-with-rk4": ("[solver]\nrtol = 1e-6\n", "solver.rtol: rtol does not apply to method = 'rk4'"),
        "atol-with-rk4": ("[solver]\natol = 1e-9\n", "solver.atol"),
        "wheel-radius-tiny": ("[model]\nR = 1e-9\n", "model.R: R=1e-09 is below its lower bound 0.001 m"),
        "flywheel-radius-tiny": ("[model]\nr_b = 1e-9\n", "model.r_b"),
        "disc-radius-tiny": ('[model]\nname = "rolling_disc"\nR = 1e-9\n' + _NO_CONTROL, "model.R"),
        "bicycle-rF-tiny": (_WHIPPLE + "rF = 1e-9\n" + _NO_CONTROL, "model.rF: rF=1e-09"),
        "bicycle-rR-tiny": (_WHIPPLE + "rR = 1e-9\n" + _NO_CONTROL, "model.rR"),
        "bicycle-trail-behind-rear": (_WHIPPLE + "c = -2.0\n" + _NO_CONTROL, "model: parameter c=-2 m (trail)"),
        "bicycle-rider-below-ground": (_WHIPPLE + "zB = 0.3\n" + _NO_CONTROL, "model: parameter zB=0.3 m"),
        "bicycle-fork-below-ground": (_WHIPPLE + "zH = 0.1\n" + _NO_CONTROL, "model: parameter zH=0.1 m"),
        "gains-under-path": (_path_option("gains = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]"), "type = 'path' ignores them"),
        "gains-under-none": (
            '[controller]\ntype = "none"\ngains = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n',
            "controller.gains",
        ),
        "preview-under-pd": ("[controller]\npreview = 0.5\n", "controller.preview: preview is an option of the path"),
        "hold-input-under-default": ('[controller]\ntype = "default"\nhold_input = true\n', "controller.hold_input"),
        "limits-without-controller": (_NO_CONTROL + "[limits]\ntorque_Nm = 5.0\n", "type = 'none' applies none"),
        "limits-without-default-controller": (
            _WHIPPLE + '[controller]\ntype = "default"\n[limits]\ntorque_Nm = 5.0\n',
            "is none for whipple",
        ),
        "operating-point-under-path": (
            _PATH_RUN + _LINE + _SPEED + "[operating_point]\nspeed = 5.0\n",
            "operating_point.speed: a path run starts",
        ),
    }
)

#: Issue #24 items 3-4: [sensors] and [estimator] (noise densities, counts, rates, names).
_EKF = '[estimator]\ntype = "ekf"\n'
SCENARIOS.update(
    {
        "sensors-gyro-noise-negative": ("[sensors.imu]\ngyro_noise = -1e-4\n" + _EKF, "sensors.imu.gyro_noise"),
        "sensors-accel-noise-nan": ("[sensors.imu]\naccel_noise = nan\n" + _EKF, "sensors.imu.accel_noise"),
        "sensors-bias-walk-inf": ("[sensors.imu]\ngyro_bias_walk = inf\n" + _EKF, "sensors.imu.gyro_bias_walk"),
        "sensors-range-zero": ("[sensors.imu]\naccel_range = 0.0\n" + _EKF, "sensors.imu.accel_range"),
        "sensors-position-two": ("[sensors.imu]\nposition = [0.0, 0.1]\n" + _EKF, "sensors.imu.position"),
        "sensors-counts-zero": ("[sensors]\ncounts_per_rev = 0\n" + _EKF, "sensors.counts_per_rev"),
        "sensors-counts-float": ("[sensors]\ncounts_per_rev = 4096.5\n" + _EKF, "sensors.counts_per_rev"),
        "sensors-seed-negative": ("[sensors]\nseed = -1\n" + _EKF, "sensors.seed"),
        "sensors-noise-scale-negative": ("[sensors]\nnoise_scale = -1.0\n" + _EKF, "sensors.noise_scale"),
        "sensors-unknown-key": ("[sensors]\nmagnetometer = true\n" + _EKF, "sensors.magnetometer: unknown key"),
        "sensors-unknown-encoder": ('[sensors]\nencoders = ["pedal"]\n' + _EKF, "sensors.encoders[0]"),
        "sensors-unknown-body": ('[sensors.imu]\nbody = "saddle"\n' + _EKF, "sensors.imu.body"),
        "sensors-without-estimator": ("[sensors]\n", "sensors: the readings reach the controller"),
        "estimator-type": ('[estimator]\ntype = "ukf"\n', "estimator.type: unknown estimator type"),
        "estimator-process-noise-negative": (_EKF + "process_noise = -0.1\n", "estimator.process_noise"),
        "estimator-process-noise-inf": (_EKF + "process_noise = inf\n", "estimator.process_noise"),
        "estimator-substeps-zero": (_EKF + "substeps = 0\n", "estimator.substeps"),
        "estimator-without-sampling": (_EKF, "estimator: the EKF steps once per sample"),
    }
)

#: A plan file (``appell plan``, issue #25): the lane change of the issue, with ``{plan}``,
#: ``{end}`` and ``{limits}`` lines added to its sections.
_PLAN = """[model]
name = "unicycle"
{model}
[plan]
t_final = 6.0
{plan}
[plan.start]
speed = 5.0
[plan.end]
y_G = 3.5
{end}
[limits]
torque_Nm = 5.0
{limits}
{extra}
"""


def _plan(model: str = "", plan: str = "", end: str = "", limits: str = "", extra: str = "") -> str:
    return _PLAN.format(model=model, plan=plan, end=end, limits=limits, extra=extra)


#: Bad plan files: (file body, fragment of the error line).
_G = "[[plan.gates]]\n"
PLANS: dict[str, tuple[str, str]] = {
    "empty": ("", "the plan file is empty"),
    "invalid-toml": ("[plan\n", "invalid TOML"),
    "no-plan-section": ("[limits]\ntorque_Nm = 5.0\n", "plan: Field required"),
    "unknown-section": (_plan(extra="[solver]\ndt = 1e-3"), "solver: unknown key"),
    "unknown-plan-key": (_plan(plan="horizon = 3.0"), "plan.horizon: unknown key"),
    "objective": (_plan(plan='objective = "speed"'), "plan.objective"),
    "t-final-missing": ("[plan]\n[plan.end]\ny_G = 3.5\n", "plan.t_final: Field required"),
    "t-final-bool": (_plan().replace("t_final = 6.0", "t_final = true"), "plan.t_final"),
    "t-final-nan": (_plan().replace("t_final = 6.0", "t_final = nan"), "plan.t_final"),
    "intervals-float": (_plan(plan="intervals = 10.5"), "plan.intervals"),
    "intervals-two": (_plan(plan="intervals = 2"), "plan.intervals"),
    "substeps-zero": (_plan(plan="substeps = 0"), "plan.substeps"),
    "end-unknown-state": (_plan(end="lateral = 3.5"), "'lateral' is neither an operating-point keyword"),
    "end-deg-of-length": (_plan(end="x_G_deg = 3.5"), "'x_G_deg' is neither"),
    "end-string": (_plan(end='psi = "left"'), "plan.end.psi"),
    "start-nan": (_plan().replace("speed = 5.0", "speed = nan", 1), "plan.start.speed"),
    "start-beyond-lean": (
        _plan(limits="lean_deg = 20.0").replace("speed = 5.0", "speed = 5.0\ntheta_deg = 30.0", 1),
        "outside its bound",
    ),
    "torque-negative": (_plan().replace("torque_Nm = 5.0", "torque_Nm = -1.0"), "limits.torque_Nm"),
    "torque-unknown-input": (
        _plan().replace("torque_Nm = 5.0", "torque_Nm = { M_x = 1.0 }"),
        "'M_x' is not one of the inputs",
    ),
    "lean-90": (_plan(limits="lean_deg = 90.0"), "limits.lean_deg"),
    "limits-unknown-key": (_plan(limits="lean = 20.0"), "limits.lean: unknown key"),
    "corridor-reversed": (_plan(extra="[limits.states]\ny_G = [4.0, -1.0]"), "limits.states: y_G: the lower bound 4"),
    "corridor-not-a-pair": (_plan(extra="[limits.states]\ny_G = 4.0"), "limits.states.y_G"),
    "corridor-unknown-state": (_plan(extra="[limits.states]\nlane = [0.0, 4.0]"), "'lane' is not a state"),
    "corridor-excludes-end": (_plan(extra="[limits.states]\ny_G = [-1.0, 3.0]"), "plan.end: y_G = 3.5 m lies outside"),
    "weighted-nothing": (
        _plan(plan='objective = "weighted"\ntime_weight = 0.0\neffort_weight = 0.0'),
        "nothing to minimise",
    ),
    "model-unknown": (_plan().replace('name = "unicycle"', 'name = "bike"'), "model.name"),
    "model-parameter-string": (_plan(model='m = "heavy"'), "model.m"),
    "model-implicit": (
        '[model]\nname = "whipple"\n[plan]\nt_final = 2.0\n[plan.end]\nspeed = 5.0\n',
        "has implicit equations of motion",
    ),
    "model-parameter-unknown": (_plan(model="mass = 2.0"), "model: unknown parameter 'mass'"),
    "replay-dt-negative": (_plan(extra="[replay]\ndt = -1.0"), "replay.dt"),
    "replay-dt-not-dividing": (_plan(extra="[replay]\ndt = 0.007"), "does not divide the plan's substep 0.025 s"),
    "output-figures-int": (_plan(extra="[output]\nfigures = 1"), "output.figures"),
    # [[plan.gates]]: a lateral window at a position along x (issue #25, item 2); _G opens a gate
    "gate-empty-window": (_plan(extra=_G + "x = 10.0\ny_min = 1.0\ny_max = 0.5"), "plan.gates.0.y_max: the window"),
    "gate-unknown-key": (_plan(extra=_G + "x = 10.0\ny_min = 0.0\ny_max = 1.0\nwidth = 2.0"), "gates.0.width: unknown"),
    "gate-missing-x": (_plan(extra=_G + "y_min = 0.0\ny_max = 1.0"), "plan.gates.0.x: Field required"),
    "gate-x-bool": (_plan(extra=_G + "x = true\ny_min = 0.0\ny_max = 1.0"), "plan.gates.0.x"),
    "gate-y-inf": (_plan(extra=_G + "x = 10.0\ny_min = -inf\ny_max = 1.0"), "plan.gates.0.y_min"),
    "gates-not-a-list": (_plan(plan="gates = 3"), "plan.gates"),
    "gate-beyond-reach": (_plan(extra=_G + "x = 100.0\ny_min = 0.0\ny_max = 1.0"), "beyond the run's reach"),
    "gate-at-start": (_plan(extra=_G + "x = 0.1\ny_min = -1.0\ny_max = 1.0"), "is at the start"),
    "gates-on-one-node": (
        _plan(extra=_G + "x = 10.0\ny_min = 0.0\ny_max = 2.0\n" + _G + "x = 10.1\ny_min = 0.0\ny_max = 2.0"),
        "falls on the same shooting node as gate 0",
    ),
    # limits.friction_use: a tyre model's |F| / (mu N) (issue #25, item 2)
    "friction-use-no-tyre": (_plan(limits="friction_use = 0.5"), "limits.friction_use: model 'unicycle' has no tyre"),
    "friction-use-negative": (_plan(limits="friction_use = -0.5"), "limits.friction_use"),
    "friction-use-bool": (_plan(limits="friction_use = true"), "limits.friction_use"),
    "friction-use-huge": (_plan(limits="friction_use = 100.0"), "limits.friction_use"),
    # an impossible lane change ends with the limits that bind, not a traceback
    "infeasible": (
        _plan(plan="intervals = 12\nsubsteps = 2").replace("torque_Nm = 5.0", "torque_Nm = 0.02"),
        "the plan is infeasible",
    ),
}

#: Issue #24 item 5: a [motors.<input>] table (DC motors): every key strict, finite, of its sign.
_MOTOR = (
    "resistance = 0.6\ninductance = 3e-4\ntorque_constant = 0.05\ngear_ratio = 4.0\nrotor_inertia = 1e-5\n"
    "voltage_limit = 24.0\ncurrent_limit = 25.0\n"
)


def _motor(key: str, value: str, motor: str = "M_b") -> str:
    """A ``[motors.<motor>]`` table with ``key = value`` in place of the good value (or added)."""
    lines = [line for line in _MOTOR.splitlines() if not line.startswith(f"{key} =")]
    return f"[motors.{motor}]\n" + "\n".join([*lines, f"{key} = {value}"]) + "\n"


SCENARIOS.update(
    {
        "motors-resistance-negative": (_motor("resistance", "-0.6"), "motors.M_b.resistance"),
        "motors-resistance-zero": (_motor("resistance", "0.0"), "motors.M_b.resistance"),
        "motors-resistance-nan": (_motor("resistance", "nan"), "motors.M_b.resistance"),
        "motors-inductance-negative": (_motor("inductance", "-1e-4"), "motors.M_b.inductance"),
        "motors-torque-constant-inf": (_motor("torque_constant", "inf"), "motors.M_b.torque_constant"),
        "motors-gear-ratio-bool": (_motor("gear_ratio", "true"), "motors.M_b.gear_ratio"),
        "motors-rotor-inertia-negative": (_motor("rotor_inertia", "-1e-5"), "motors.M_b.rotor_inertia"),
        "motors-voltage-limit-negative": (_motor("voltage_limit", "-24.0"), "motors.M_b.voltage_limit"),
        "motors-current-limit-inf": (_motor("current_limit", "inf"), "motors.M_b.current_limit"),
        "motors-current-limit-string": (_motor("current_limit", '"25"'), "motors.M_b.current_limit"),
        "motors-unknown-key": (_motor("friction", "0.1"), "motors.M_b.friction: unknown key"),
        "motors-missing-key": ("[motors.M_b]\nresistance = 0.6\n", "motors.M_b.inductance"),
        "motors-unknown-input": (_motor("resistance", "0.6", motor="M_x"), "motors.M_x: unicycle has inputs"),
        "motors-not-a-table": ("[motors]\nM_b = 5.0\n", "motors.M_b"),
        "motors-empty": ("[motors]\n", "motors: an empty [motors] section puts a motor on no input"),
        "motors-without-shaft-speed": (
            _WHIPPLE + _motor("resistance", "0.6", motor="T_delta"),
            "motors.T_delta: a DCMotor on input 'T_delta': 'whipple' declares no flywheel or relative rate",
        ),
        "motors-without-controller": (_NO_CONTROL + _motor("resistance", "0.6"), "type = 'none' applies none"),
    }
)

#: Issue #24: the [sampling] section (sampled-data control), strict like the others.
SCENARIOS.update(
    {
        "sampling-rate-zero": ("[sampling]\nrate_hz = 0.0\n", "sampling.rate_hz"),
        "sampling-rate-negative": ("[sampling]\nrate_hz = -500.0\n", "sampling.rate_hz"),
        "sampling-rate-inf": ("[sampling]\nrate_hz = inf\n", "sampling.rate_hz"),
        "sampling-rate-nan": ("[sampling]\nrate_hz = nan\n", "sampling.rate_hz"),
        "sampling-rate-string": ('[sampling]\nrate_hz = "500"\n', "sampling.rate_hz"),
        "sampling-rate-bool": ("[sampling]\nrate_hz = true\n", "sampling.rate_hz"),
        "sampling-rate-missing": ("[sampling]\ndelay_samples = 1\n", "sampling.rate_hz: Field required"),
        "sampling-delay-negative": ("[sampling]\nrate_hz = 500.0\ndelay_samples = -1\n", "sampling.delay_samples"),
        "sampling-delay-float": ("[sampling]\nrate_hz = 500.0\ndelay_samples = 1.0\n", "sampling.delay_samples"),
        "sampling-delay-bool": ("[sampling]\nrate_hz = 500.0\ndelay_samples = true\n", "sampling.delay_samples"),
        "sampling-unknown-key": ("[sampling]\nrate_hz = 500.0\nrate = 1\n", "sampling.rate: unknown key"),
        "sampling-not-a-table": ("sampling = 500.0\n", "sampling"),
        "sampling-dt-does-not-divide": (
            "[solver]\ndt = 1e-3\nt_final = 0.05\n[sampling]\nrate_hz = 300.0\n",
            "solver.dt: dt = 0.001 s does not divide the sample period",
        ),
        "sampling-adaptive-method": (
            '[solver]\nmethod = "dop853"\n[sampling]\nrate_hz = 500.0\n',
            "solver.method: [sampling] holds the command",
        ),
        "sampling-python-method": ('[solver]\nmethod = "rk4-python"\n[sampling]\nrate_hz = 500.0\n', "solver.method"),
        "sampling-without-controller": (
            _NO_CONTROL + "[sampling]\nrate_hz = 500.0\n",
            "sampling.rate_hz: [sampling] samples the controller, but type = 'none'",
        ),
    }
)

#: The NMPC's keys (issue #25): a [controller] type = "nmpc" section with ``extra`` lines.
_NMPC = '[controller]\ntype = "nmpc"\n'
SCENARIOS.update(
    {
        "nmpc-horizon-under-pd": ("[controller]\nhorizon_s = 1.0\n", "controller.horizon_s: horizon_s is an option"),
        "nmpc-mode-under-default": ('[controller]\ntype = "default"\nmode = "rti"\n', "controller.mode"),
        "nmpc-mode-unknown": (_NMPC + 'mode = "fast"\n', "controller.mode"),
        "nmpc-mode-number": (_NMPC + "mode = 1\n", "controller.mode"),
        "nmpc-horizon-zero": (_NMPC + "horizon_s = 0.0\n", "controller.horizon_s"),
        "nmpc-horizon-inf": (_NMPC + "horizon_s = inf\n", "controller.horizon_s"),
        "nmpc-horizon-huge": (_NMPC + "horizon_s = 1e6\n", "controller.horizon_s"),
        "nmpc-intervals-float": (_NMPC + "intervals = 50.5\n", "controller.intervals"),
        "nmpc-intervals-zero": (_NMPC + "intervals = 0\n", "controller.intervals"),
        "nmpc-intervals-huge": (_NMPC + "intervals = 100000\n", "controller.intervals"),
        "nmpc-rate-bool": (_NMPC + "rate_hz = true\n", "controller.rate_hz"),
        "nmpc-rate-negative": (_NMPC + "rate_hz = -50.0\n", "controller.rate_hz"),
        "nmpc-rate-not-whole-steps": (_NMPC + "rate_hz = 30.0\n", "controller.rate_hz: the control period"),
        "nmpc-rate-above-solver": (_NMPC + "rate_hz = 5000.0\n", "controller.rate_hz"),
        "nmpc-gains": (_NMPC + "gains = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]\n", "type = 'nmpc' ignores them"),
        "nmpc-adaptive-solver": (
            _NMPC + '[solver]\nmethod = "dop853"\nt_final = 0.05\n',
            "solver.method: the NMPC holds its input",
        ),
        "nmpc-flywheel-limit-negative": (_NMPC + "[limits]\nflywheel_rate = -100.0\n", "limits.flywheel_rate"),
        "nmpc-unknown-key": (_NMPC + "horizon = 1.0\n", "controller.horizon: unknown key"),
        "nmpc-plan-missing": (_NMPC + 'plan = "no-plan.npz"\n', "controller.plan: 'no-plan.npz': no such file"),
        "nmpc-plan-number": (_NMPC + "plan = 3\n", "controller.plan"),
        "nmpc-plan-under-pd": ('[controller]\nplan = "plan.npz"\n', "controller.plan: plan is an option of the NMPC"),
        "nmpc-plan-not-a-plan": (_NMPC + 'plan = "."\n', "controller.plan: '.': no such file (or not a file)"),
    }
)

#: Bad sweep files.
SWEEPS: dict[str, tuple[str, str]] = {
    "nmpc-base": (
        'kind = "simulate"\n[base.controller]\ntype = "nmpc"\n[axes."initial.theta_deg"]\nvalues = [1.0, 2.0]\n',
        "base.controller.type: the NMPC",
    ),
    "invalid-toml": ("[axes\n", "invalid TOML"),
    "empty": ("", "axes"),
    "no-axes": ('name = "x"\n', "axes"),
    # every offending key is named, not just the first (issue #22 review: "(and 1 more)")
    "no-axes-and-unknown-key": ('kind = "linear"\nnam = 3\n', "axes: Field required (and 1 more: nam unknown key)"),
    "empty-axes": ("[axes]\n", "axes"),
    "unknown-axis": ('[axes."initial.lean"]\nvalues = [1.0]\n', "unknown axis"),
    "unknown-section": ('[axes."modle.m_w"]\nvalues = [1.0]\n', "unknown axis"),
    "bad-path": ('[axes."m_w"]\nvalues = [1.0]\n', "unknown axis"),
    "gain-index": ('[axes."controller.gains[6]"]\nvalues = [1.0]\n', "unknown axis"),
    "two-units": (
        '[axes."initial.theta"]\nvalues = [0.1]\n[axes."initial.theta_deg"]\nvalues = [20.0]\n',
        "same quantity",
    ),
    "link-other-unit": ('[axes."initial.psi_deg"]\nvalues = [1.0]\nlink = ["initial.psi"]\n', "same quantity"),
    "link-same": ('[axes."initial.psi_deg"]\nvalues = [1.0]\nlink = ["initial.psi_deg"]\n', "same quantity"),
    "link-unknown": ('[axes."initial.psi_deg"]\nvalues = [1.0]\nlink = ["initial.nope"]\n', "unknown axis"),
    "gain-twice": (
        '[axes."controller.p_w"]\nvalues = [1.0]\n[axes."controller.gains[0]"]\nvalues = [2.0]\n',
        "same quantity",
    ),
    "values-and-range": ('[axes."initial.psi_deg"]\nvalues = [1.0]\nstart = 0.0\nstop = 1.0\nnum = 2\n', "exactly one"),
    "range-missing-num": ('[axes."initial.psi_deg"]\nstart = 0.0\nstop = 1.0\n', "missing num"),
    "num-zero": ('[axes."initial.psi_deg"]\nstart = 0.0\nstop = 1.0\nnum = 0\n', "num"),
    "num-huge": ('[axes."initial.psi_deg"]\nstart = 0.0\nstop = 1.0\nnum = 1000000000\n', "of memory"),
    "num-astronomic": ('[axes."initial.psi_deg"]\nstart = 0.0\nstop = 1.0\nnum = 10000000000000\n', "num"),
    "runs-1e10": (
        '[axes."initial.psi_deg"]\nstart = 0.0\nstop = 1.0\nnum = 100000\n'
        '[axes."initial.theta_deg"]\nstart = 0.0\nstop = 1.0\nnum = 100000\n',
        "1e+10 runs",
    ),
    "values-empty": ('[axes."initial.psi_deg"]\nvalues = []\n', "values"),
    "values-nan": ('[axes."initial.psi_deg"]\nvalues = [nan]\n', "finite"),
    "values-strings": ('[axes."initial.psi_deg"]\nvalues = ["a"]\n', "values"),
    "uniform-empty": (
        'samples = 3\n[axes."model.m_w"]\ndistribution = "uniform"\nlow = 2.0\nhigh = 2.0\n',
        "empty range",
    ),
    "uniform-no-high": ('samples = 3\n[axes."model.m_w"]\ndistribution = "uniform"\nlow = 2.0\n', "low and high"),
    "normal-no-std": ('samples = 3\n[axes."model.m_w"]\ndistribution = "normal"\nmean = 2.0\n', "mean and std"),
    "normal-std-zero": ('samples = 3\n[axes."model.m_w"]\ndistribution = "normal"\nmean = 2.0\nstd = 0.0\n', "std"),
    "distribution-unknown": ('samples = 3\n[axes."model.m_w"]\ndistribution = "beta"\n', "distribution"),
    "no-samples": ('[axes."model.m_w"]\ndistribution = "normal"\nmean = 2.0\nstd = 0.1\n', "need samples"),
    "samples-no-random": ('samples = 3\n[axes."model.m_w"]\nvalues = [1.0]\n', "no axis has a distribution"),
    "samples-negative": (
        'samples = -1\n[axes."model.m_w"]\ndistribution = "normal"\nmean = 2.0\nstd = 0.1\n',
        "samples",
    ),
    "samples-1e9": (
        'samples = 1000000000\n[axes."model.m_w"]\ndistribution = "normal"\nmean = 2.0\nstd = 0.1\n',
        "of memory",
    ),
    "seed-negative": ('seed = -1\n[axes."model.m_w"]\nvalues = [1.0]\n', "seed"),
    "chunk-float": ('chunk_size = 2.5\n[axes."model.m_w"]\nvalues = [1.0]\n', "chunk_size"),
    "values-bools": ('[axes."model.m_w"]\nvalues = [true]\n', "values"),
    "relative-string": ('[axes."model.m_w"]\nvalues = [1.0]\nrelative = "yes"\n', "relative"),
    "chunk-zero": ('chunk_size = 0\n[axes."model.m_w"]\nvalues = [1.0]\n', "chunk_size"),
    "kind-unknown": ('kind = "fast"\n[axes."model.m_w"]\nvalues = [1.0]\n', "kind"),
    "linear-initial": (
        'kind = "linear"\n[axes."initial.psi_deg"]\nvalues = [1.0]\n',
        "does not change the linearization",
    ),
    "unknown-metric": ('metrics = ["spin"]\n[axes."model.m_w"]\nvalues = [1.0]\n', "metrics[0]"),
    "relative-zero-base": ('[axes."initial.psi_deg"]\nvalues = [1.0]\nrelative = true\n', "nonzero base value"),
    "singular-extreme": ('[axes."initial.theta_deg"]\nvalues = [10.0, 95.0]\n', "95"),
    "parameter-extreme": ('[axes."model.m_w"]\nvalues = [1.0, -1.0]\n', "model.m_w"),
    "triangle-extreme": ('[axes."model.J_z"]\nvalues = [0.02, 5.0]\n', "no rigid body"),
    "band-90": ('settle_band_deg = 90.0\n[axes."model.m_w"]\nvalues = [1.0]\n', "settle_band_deg"),
    "base-missing": ('base = "nope.toml"\n[axes."model.m_w"]\nvalues = [1.0]\n', "base"),
    "base-invalid": ('[base.solver]\ndt = -1.0\n[axes."model.m_w"]\nvalues = [1.0]\n', "base.solver.dt"),
    "name-slash": ('name = "a/b"\n[axes."model.m_w"]\nvalues = [1.0]\n', "name"),
    # issue #22 items 9-10: sweep axes into impossible values, ignored options, lax types
    "axis-radius-tiny": ('[axes."model.R"]\nvalues = [0.2, 1e-9]\n', "model.R"),
    "axis-shape-factor": (
        '[base.tyre]\nlaw = "magic_formula"\n[axes."tyre.shape_factor"]\nvalues = [1.3, 2.5]\n',
        "tyre.shape_factor",
    ),
    "axis-mu-absurd": ('[base.tyre]\nmu = 0.8\n[axes."tyre.mu"]\nvalues = [0.8, 20.0]\n', "tyre.mu"),
    "axis-rtol-rk4": ('[axes."solver.rtol"]\nvalues = [1e-6]\n', "rtol does not apply"),
    "axis-trail": (
        'kind = "linear"\n[base.model]\nname = "whipple"\n[base.controller]\ntype = "none"\n'
        '[axes."model.c"]\nvalues = [0.08, -2.0]\n',
        "trail",
    ),
    "axis-torque-limit-no-controller": (
        '[base.controller]\ntype = "none"\n[axes."limits.torque_Nm"]\nvalues = [1.0, 5.0]\n',
        "applies none",
    ),
    "values-inf": ('[axes."model.m_w"]\nvalues = [1.0, inf]\n', "finite"),
    "band-inf": ('settle_band_deg = inf\n[axes."model.m_w"]\nvalues = [1.0]\n', "settle_band_deg"),
    "base-limits-bool": ('[base.limits]\ntorque_Nm = true\n[axes."model.m_w"]\nvalues = [1.0]\n', "torque_Nm"),
}


def _tiny_npz(path: Path, meta: dict | str | None = None, **arrays: object) -> None:
    """A 0.2 s unicycle run as ``Solution.to_npz`` writes it.

    ``meta``: a dict (dumped as JSON) or the JSON text itself; ``arrays`` replace (or, None, remove) entries.
    """
    from appell.models.unicycle import INPUT_NAMES, STATE_NAMES, TABLE_2

    t = np.linspace(0.0, 0.2, 21)
    x = np.zeros((len(t), len(STATE_NAMES)))
    entries: dict[str, object] = {
        "t": t,
        "x": x,
        "u": np.zeros((len(t), 3)),
        "status": "finished",
        "message": "ok",
        "state_names": np.array(STATE_NAMES),
        "input_names": np.array(INPUT_NAMES),
        "meta": meta
        if isinstance(meta, str)
        else json.dumps(meta or {"model": "Unicycle", "params": dict(TABLE_2), "controller": "none"}),
    }
    for key, value in arrays.items():
        if value is None:
            entries.pop(key)
        else:
            entries[key] = value
    with open(path, "wb") as fh:
        np.savez(fh, **entries)


def _unicycle_meta(**changes: object) -> str:
    from appell.models.unicycle import TABLE_2

    meta: dict[str, object] = {"model": "Unicycle", "model_name": "unicycle", "params": dict(TABLE_2)}
    meta.update(changes)
    return json.dumps(meta)


def _malformed_runs() -> dict[str, tuple[dict[str, object], str]]:
    """Run files whose arrays or metadata do not fit together (issue #22, item 13).

    Name -> (entries replaced in a good run, fragment of the error naming the array and shapes).
    """
    from appell.models.unicycle import STATE_NAMES, TABLE_2

    t = np.linspace(0.0, 0.2, 21)
    five = np.array(STATE_NAMES[:5])
    return {
        "x-few-columns": ({"x": np.zeros((21, 5))}, "x has 5 columns (shape (21, 5)) but state_names names 14"),
        "x-fewer-than-model": (
            {"x": np.zeros((21, 5)), "state_names": five},
            "x has 5 state columns and lacks sigma6, theta",
        ),
        "x-1d": ({"x": np.zeros(21)}, "x has shape (21,); it must be 2-D, (21, 14)"),
        "x-text": ({"x": np.full((21, 14), "a")}, "x holds <U1 values, not real numbers"),
        "t-x-lengths": ({"t": np.linspace(0.0, 0.2, 10)}, "t has 10 samples but x has 21 rows"),
        "t-2d": ({"t": np.zeros((21, 2))}, "t has shape (21, 2)"),
        "t-empty": ({"t": np.zeros(0), "x": np.zeros((0, 14)), "u": np.zeros((0, 3))}, "t has shape (0,)"),
        "t-nan": ({"t": np.where(np.arange(21) == 5, np.nan, t)}, "t[5] = nan is not a finite time"),
        "t-inf": ({"t": np.where(np.arange(21) == 20, np.inf, t)}, "t[20] = inf is not a finite time"),
        "t-decreasing": ({"t": t[::-1]}, "t is not increasing (t[0] = 0.2 s, then t[1] = 0.19 s)"),
        "u-rows": ({"u": np.zeros((5, 3))}, "t has 21 samples but u has 5 rows"),
        "u-columns": ({"u": np.zeros((21, 2))}, "u has 2 columns (shape (21, 2)) but input_names names 3"),
        "no-x": ({"x": None}, "(no x)"),
        "no-u-and-x": ({"u": None, "x": None}, "(no u, x)"),
        "names-scalar": ({"state_names": np.array("theta")}, "state_names must be a 1-D array of names"),
        "names-twice": ({"state_names": np.array([*STATE_NAMES[:-1], "theta"])}, "the column names repeat theta"),
        "meta-not-json": ({"meta": "{model"}, "the metadata 'meta' is not JSON"),
        "meta-list": ({"meta": "[1, 2]"}, "the metadata is a JSON list, not an object"),
        "model-number": ({"meta": json.dumps({"model": 3})}, "meta['model'] = 3 is not a model name"),
        "params-list": ({"meta": _unicycle_meta(params=[1.0, 2.0])}, "meta['params'] is a list"),
        "params-text": ({"meta": _unicycle_meta(params={**TABLE_2, "m": "heavy"})}, "meta['params']['m'] = 'heavy'"),
        "params-bool": ({"meta": _unicycle_meta(params={"m": True})}, "meta['params']['m'] = True"),
        "params-nan": ({"meta": _unicycle_meta(params={"m": float("nan")})}, "meta['params']['m'] = nan"),
        "params-unknown": ({"meta": _unicycle_meta(params={"mass": 3.0})}, "names 'mass', not a parameter of"),
        "params-negative": ({"meta": _unicycle_meta(params={"m": -1.0})}, "m=-1.0 must be positive"),
        "status-unknown": ({"status": "exploded"}, "status 'exploded' is not one of finished, fell"),
        # a step that gives NaN ends a run "non-finite": a finished run with NaN states is damaged
        "finished-with-nan": (
            {"x": np.where(np.arange(21)[:, None] >= 10, np.nan, np.zeros((21, 14)))},
            "status 'finished' but x[10, 0] (sigma1 at t = 0.1 s) is nan",
        ),
    }


MALFORMED_RUNS = _malformed_runs()


def _files(tmp: Path) -> None:
    """Input files shared by the cases, and an earlier run's outputs that nothing may change."""
    (tmp / "good.toml").write_text(GOOD_SCENARIO)
    (tmp / "open-loop.toml").write_text(GOOD_SCENARIO + '[controller]\ntype = "none"\n')
    (tmp / "ekf-motors.toml").write_text(  # issue #26: an EKF loop inside the motors does not export
        GOOD_SCENARIO + '[sampling]\nrate_hz = 500.0\n[sensors]\n[estimator]\ntype = "ekf"\n[motors.M_b]\n'
        "resistance = 0.6\ninductance = 3e-4\ntorque_constant = 0.05\ngear_ratio = 4.0\nrotor_inertia = 1e-5\n"
        "voltage_limit = 24.0\ncurrent_limit = 25.0\n"
    )
    (tmp / "sweep.toml").write_text(GOOD_SWEEP)
    (tmp / "afile").write_text("a regular file")
    (tmp / "adir.toml").mkdir()
    os.mkfifo(tmp / "fifo.toml")
    (tmp / "binary.toml").write_bytes(b"\x00\xff\xfe\x80binary")
    _tiny_npz(tmp / "run.npz")
    _tiny_npz(tmp / "run.html")  # an NPZ named .html
    data = (tmp / "run.npz").read_bytes()
    (tmp / "truncated.npz").write_bytes(data[: len(data) // 2])
    (tmp / "junk.npz").write_bytes(os.urandom(2000))
    (tmp / "empty.npz").write_bytes(b"")
    (tmp / "binary.csv").write_bytes(b"\x00\xff\xfe\x80\x81" * 100)
    (tmp / "text.csv").write_text("a,b\n1,2\n")
    (tmp / "letters.csv").write_text("t,theta\n0.0,abc\n")
    (tmp / "empty.csv").write_text("")
    for name, (entries, _) in MALFORMED_RUNS.items():
        _tiny_npz(tmp / f"bad-{name}.npz", **entries)
    (tmp / "bad-meta.csv").write_text("# status: finished\n# meta: [1, 2]\nt,theta\n0.0,0.1\n")
    (tmp / "bad-t.csv").write_text("# status: finished\nt,theta\n0.1,0.0\n0.0,0.1\n")
    (tmp / "twice.csv").write_text("# status: finished\nt,theta,theta\n0.0,0.1,0.2\n")
    _tiny_npz(tmp / "bogus-model.npz", meta={"model": "Bogus", "params": {}})
    np.savez(tmp / "other.npz", a=np.zeros(3))
    (tmp / "pickled.npz").write_bytes(b"PK\x03\x04" + b"\x00" * 100)
    (tmp / "adir.npz").mkdir()
    out = tmp / "out"
    out.mkdir()
    (out / "run.csv").write_text("earlier run")
    (out / "report.html").write_text("earlier report")
    study = tmp / "studyfile"
    study.write_text("not a folder")
    (tmp / "lockdir" / ".lock").mkdir(parents=True)  # a folder where the lock file goes
    for name, (body, _) in SCENARIOS.items():
        (tmp / f"sc-{name}.toml").write_text(body)
    for name, (body, _) in SWEEPS.items():
        (tmp / f"sw-{name}.toml").write_text(body)
    for name, (body, _) in PLANS.items():
        (tmp / f"pl-{name}.toml").write_text(body)


#: Command lines: (arguments with {tmp}, fragment of the error line).
COMMANDS: dict[str, tuple[list[str], str]] = {
    # --- usage, all commands
    "no-such-command": (["frobnicate"], "No such command"),
    "report-extra-arg": (["report", "extra"], "unexpected extra argument"),
    "report-bad-option": (["report", "--bogus"], "No such option"),
    "report-out-file": (["report", "--out", "{tmp}/afile"], "is not a folder"),
    "report-out-in-file": (["report", "--out", "{tmp}/afile/report"], "is a file, not a folder"),
    "report-out-long": (["report", "--out", "{tmp}/" + LONG], "too long"),
    "equations-two-formats": (["equations", "--latex", "--text"], "choose one of"),
    "equations-three-formats": (["equations", "--latex", "--text", "--c"], "choose one of"),
    "equations-out-dir": (["equations", "--out", "{tmp}/out"], "is a folder"),
    "equations-out-in-file": (["equations", "--out", "{tmp}/afile/eq.txt"], "is a file, not a folder"),
    "equations-out-long": (["equations", "--out", "{tmp}/" + LONG], "too long"),
    "equations-bad-option": (["equations", "--pdf"], "No such option"),
    "equations-model-unknown": (["equations", "--model", "bicycle"], "unknown model 'bicycle'"),
    "equations-c-implicit": (["equations", "--model", "whipple", "--c"], "implicit form"),
    "report-model-no-report": (
        ["report", "--model", "rolling_disc", "--out", "{tmp}/rep"],
        "reports on unicycle (cao2024), whipple (meijaard2007)",
    ),
    "report-model-unknown": (["report", "--model", "nope", "--out", "{tmp}/rep"], "unknown model 'nope'"),
    # --- analyze
    "analyze-speed-nan": (["analyze", "--speed", "nan"], "--speed"),
    "analyze-speed-inf": (["analyze", "--speed", "inf"], "--speed"),
    "analyze-speed-huge": (["analyze", "--speed", "1e300"], "--speed"),
    "analyze-speed-text": (["analyze", "--speed", "fast"], "--speed"),
    "analyze-omega-b-nan": (["analyze", "--omega-b", "nan"], "--omega-b"),
    "analyze-omega-s-huge": (["analyze", "--omega-s", "1e300"], "--omega-s"),
    "analyze-op-unknown": (["analyze", "--op", "velocity=1"], "no operating-point keyword"),
    "analyze-op-no-value": (["analyze", "--op", "speed"], "NAME=VALUE"),
    "analyze-rate-zero": (["analyze", "--rate", "0"], "--rate 0: give a positive finite sample rate"),
    "analyze-rate-negative": (["analyze", "--rate", "-100"], "--rate -100"),
    "analyze-rate-nan": (["analyze", "--rate", "nan"], "--rate nan"),
    "analyze-rate-inf": (["analyze", "--rate", "inf"], "--rate inf"),
    "analyze-rate-text": (["analyze", "--rate", "fast"], "--rate"),
    "analyze-delay-negative": (["analyze", "--delay", "-1"], "--delay -1: give a whole number of samples"),
    "analyze-delay-float": (["analyze", "--delay", "1.5"], "--delay"),
    "analyze-delay-huge": (["analyze", "--delay", "100000"], "--delay 100000: give a whole number"),
    "analyze-op-text": (["analyze", "--op", "speed=fast"], "is not a number"),
    "analyze-param-zero": (["analyze", "--param", "m_w=0"], "--param m_w=0"),
    "analyze-param-negative": (["analyze", "--param", "R=-1"], "--param R=-1"),
    "analyze-param-nan": (["analyze", "--param", "m=nan"], "not finite"),
    "analyze-param-inf": (["analyze", "--param", "m=inf"], "not finite"),
    "analyze-param-unknown": (["analyze", "--param", "mass=1"], "unknown parameter"),
    "analyze-param-no-value": (["analyze", "--param", "m_w"], "NAME=VALUE"),
    "analyze-param-text": (["analyze", "--param", "m_w=heavy"], "is not a number"),
    "analyze-param-empty-value": (["analyze", "--param", "m_w="], "is not a number"),
    "analyze-triangle-z": (["analyze", "--param", "J_z=0.5"], "no rigid body"),
    "analyze-triangle-x": (["analyze", "--param", "J_x=1.0"], "no rigid body"),
    "analyze-triangle-y": (["analyze", "--param", "J_y=1.0"], "no rigid body"),
    "analyze-J-x-1e308": (["analyze", "--param", "J_x=1e308"], "no rigid body"),
    "analyze-m-w-1e308": (["analyze", "--param", "m_w=1e308"], "non-finite"),
    "analyze-gains-count": (["analyze", "--gains", "1,2"], "give 6 numbers"),
    "analyze-gains-text": (["analyze", "--gains", "a,b,c,d,e,f"], "must be numbers"),
    "analyze-gains-nan": (["analyze", "--gains", "nan,1,1,1,1,1"], "p_w = nan"),
    "analyze-gains-inf": (["analyze", "--gains", "1,inf,1,1,1,1"], "d_w = inf"),
    "analyze-gains-1e308": (["analyze", "--gains", "1e308,1,1,1,1,1"], "magnitude"),
    "analyze-gains-1e13": (["analyze", "--gains", "1,1,1,1,1,1e13"], "d_s"),
    "analyze-gains-empty": (["analyze", "--gains", ""], "give 6 numbers"),
    "analyze-model-unknown": (["analyze", "--model", "bicycle"], "bicycle"),
    "analyze-disc-gains": (["analyze", "--model", "rolling_disc", "--gains", "1,1,1,1,1,1"], "declares no PD law"),
    "analyze-disc-omega": (["analyze", "--model", "rolling_disc", "--omega-b", "3"], "no operating-point keyword"),
    "analyze-disc-param": (["analyze", "--model", "rolling_disc", "--param", "m_w=1"], "unknown parameter"),
    "analyze-extra-arg": (["analyze", "now"], "unexpected extra argument"),
    "analyze-radius-tiny": (["analyze", "--param", "R=1e-9"], "R=1e-09 is below its lower bound 0.001 m"),
    "analyze-bicycle-rF-tiny": (["analyze", "--model", "whipple", "--param", "rF=1e-9"], "--param rF=1e-09"),
    "analyze-bicycle-trail": (["analyze", "--model", "whipple", "--param", "c=-3"], "c=-3 m (trail)"),
    "analyze-bicycle-rider-below-ground": (["analyze", "--model", "whipple", "--param", "zB=0.5"], "zB=0.5 m"),
    # --- locus
    "locus-vmax-huge": (["locus", "--vmax", "1e300", "--out", "{tmp}/out"], "--vmax"),
    "locus-vmax-zero": (["locus", "--vmax", "0", "--out", "{tmp}/out"], "--vmax"),
    "locus-vmax-negative": (["locus", "--vmax", "-5", "--out", "{tmp}/out"], "--vmax"),
    "locus-vmax-nan": (["locus", "--vmax", "nan", "--out", "{tmp}/out"], "--vmax"),
    "locus-n-one": (["locus", "--n", "1", "--out", "{tmp}/out"], "--n 1"),
    "locus-n-huge": (["locus", "--n", "100000000", "--out", "{tmp}/out"], "--n 100000000"),
    "locus-n-negative": (["locus", "--n", "-3", "--out", "{tmp}/out"], "--n -3"),
    "locus-n-float": (["locus", "--n", "2.5", "--out", "{tmp}/out"], "--n"),
    "locus-omega-nan": (["locus", "--omega-b", "nan", "--out", "{tmp}/out"], "--omega-b"),
    "locus-op-speed-unknown": (["locus", "--op", "lean=1", "--out", "{tmp}/out"], "no operating-point keyword"),
    "locus-param-bad": (["locus", "--param", "g=-9.81", "--out", "{tmp}/out"], "--param g=-9.81"),
    "locus-triangle": (["locus", "--param", "J_z=1", "--out", "{tmp}/out"], "no rigid body"),
    "locus-out-file": (["locus", "--out", "{tmp}/afile"], "is not a folder"),
    "locus-out-in-file": (["locus", "--out", "{tmp}/afile/x"], "is a file, not a folder"),
    "locus-model-unknown": (["locus", "--model", "nope", "--out", "{tmp}/out"], "nope"),
    # --- simulate: arguments and files
    "simulate-missing": (["simulate", "{tmp}/missing.toml", "--out", "{tmp}/out"], "no such scenario file"),
    "simulate-unknown-name": (["simulate", "table9", "--out", "{tmp}/out"], "shipped scenarios"),
    "simulate-folder": (["simulate", "{tmp}/adir.toml", "--out", "{tmp}/out"], "is a folder"),
    "simulate-fifo": (["simulate", "{tmp}/fifo.toml", "--out", "{tmp}/out"], "not a regular file"),
    "simulate-binary": (["simulate", "{tmp}/binary.toml", "--out", "{tmp}/out"], "not a text file"),
    "simulate-long-name": (["simulate", "{tmp}/" + LONG + ".toml", "--out", "{tmp}/out"], "longer than 255"),
    "simulate-out-file": (["simulate", "{tmp}/good.toml", "--out", "{tmp}/afile"], "is not a folder"),
    # --- export c (issue #26)
    "export-out-file": (["export", "c", "{tmp}/good.toml", "--out", "{tmp}/afile"], "exists and is not a folder"),
    "export-out-in-file": (["export", "c", "{tmp}/good.toml", "--out", "{tmp}/afile/c"], "is a file, not a folder"),
    "export-missing": (["export", "c", "{tmp}/missing.toml", "--out", "{tmp}/ex"], "no such scenario file"),
    "export-unknown-name": (["export", "c", "table9", "--out", "{tmp}/ex"], "shipped scenarios"),
    "export-open-loop": (["export", "c", "{tmp}/open-loop.toml", "--out", "{tmp}/ex"], "there is no law to export"),
    "export-ekf-in-motors": (
        ["export", "c", "{tmp}/ekf-motors.toml", "--out", "{tmp}/ex"],
        "an estimator exports only in the outermost Sampled loop",
    ),
    "export-unknown-language": (["export", "rust", "{tmp}/good.toml"], "No such command"),
    "export-no-scenario": (["export", "c"], "Missing argument"),
    "simulate-out-in-file": (["simulate", "{tmp}/good.toml", "--out", "{tmp}/afile/o"], "is a file, not a folder"),
    "simulate-no-argument": (["simulate"], "Missing argument"),
    "simulate-bad-option": (["simulate", "{tmp}/good.toml", "--fast"], "No such option"),
    # --- animate
    "animate-out-is-input": (["animate", "{tmp}/run.npz", "--out", "{tmp}/run.npz"], "is the input run itself"),
    "animate-out-is-input-dotted": (["animate", "{tmp}/run.npz", "--out", "{tmp}/./run.npz"], "is the input run"),
    "animate-html-named-npz": (["animate", "{tmp}/run.html"], "is the input run itself"),
    "animate-missing": (["animate", "{tmp}/nope.npz"], "does not exist"),
    "animate-truncated": (["animate", "{tmp}/truncated.npz", "--out", "{tmp}/a.html"], "truncated.npz"),
    "animate-junk": (["animate", "{tmp}/junk.npz", "--out", "{tmp}/a.html"], "junk.npz"),
    "animate-empty": (["animate", "{tmp}/empty.npz", "--out", "{tmp}/a.html"], "empty.npz"),
    "animate-zip-header": (["animate", "{tmp}/pickled.npz", "--out", "{tmp}/a.html"], "pickled.npz"),
    "animate-other-npz": (["animate", "{tmp}/other.npz", "--out", "{tmp}/a.html"], "other.npz"),
    "animate-binary-csv": (["animate", "{tmp}/binary.csv", "--out", "{tmp}/a.html"], "binary.csv"),
    "animate-text-csv": (["animate", "{tmp}/text.csv", "--out", "{tmp}/a.html"], "text.csv"),
    "animate-letters-csv": (["animate", "{tmp}/letters.csv", "--out", "{tmp}/a.html"], "letters.csv"),
    "animate-empty-csv": (["animate", "{tmp}/empty.csv", "--out", "{tmp}/a.html"], "empty.csv"),
    "animate-folder": (["animate", "{tmp}/adir.npz", "--out", "{tmp}/a.html"], "not a regular file"),
    "animate-out-folder": (["animate", "{tmp}/run.npz", "--out", "{tmp}/out"], "is a folder"),
    "animate-out-in-file": (["animate", "{tmp}/run.npz", "--out", "{tmp}/afile/a.html"], "is a file, not a folder"),
    "animate-gif-and-mp4": (["animate", "{tmp}/run.npz", "--gif", "--mp4"], "choose one of"),
    "animate-fps-zero": (["animate", "{tmp}/run.npz", "--fps", "0"], "--fps 0"),
    "animate-fps-negative": (["animate", "{tmp}/run.npz", "--fps", "-5"], "--fps -5"),
    "animate-fps-text": (["animate", "{tmp}/run.npz", "--fps", "fast"], "--fps"),
    "animate-no-argument": (["animate"], "Missing argument"),
    "animate-csv-meta-list": (["animate", "{tmp}/bad-meta.csv", "--out", "{tmp}/a.html"], "JSON list, not an object"),
    "animate-csv-t-decreasing": (["animate", "{tmp}/bad-t.csv", "--out", "{tmp}/a.html"], "t is not increasing"),
    "animate-csv-column-twice": (["animate", "{tmp}/twice.csv", "--out", "{tmp}/a.html"], "names repeat theta"),
    "animate-model-unknown": (["animate", "{tmp}/bogus-model.npz", "--out", "{tmp}/a.html"], "'Bogus' is not a regis"),
    # --- animate and equations: a format flag and an --out suffix that disagree (issue #22, item 5)
    "animate-gif-into-html": (
        ["animate", "{tmp}/run.npz", "--gif", "--out", "{tmp}/x.html"],
        "--out {tmp}/x.html: the suffix .html is for an HTML page, but --gif writes a GIF; use --out x.gif, "
        "or leave out --gif",
    ),
    "animate-mp4-into-html": (
        ["animate", "{tmp}/run.npz", "--mp4", "--out", "{tmp}/x.htm"],
        "the suffix .htm is for an HTML page, but --mp4 writes an MP4 video; use --out x.mp4",
    ),
    "animate-html-into-gif": (
        ["animate", "{tmp}/run.npz", "--out", "{tmp}/x.gif"],
        "but by default the command writes an HTML page; use --out x.html, or add --gif",
    ),
    "animate-html-into-mp4": (["animate", "{tmp}/run.npz", "--out", "{tmp}/x.MP4"], "or add --mp4 to write an MP4"),
    "animate-gif-into-mp4": (
        ["animate", "{tmp}/run.npz", "--gif", "--out", "{tmp}/x.mp4"],
        "use --out x.gif, or give --mp4 instead of --gif",
    ),
    "animate-mp4-into-gif": (
        ["animate", "{tmp}/run.npz", "--mp4", "--out", "{tmp}/x.gif"],
        "use --out x.mp4, or give --gif instead of --mp4",
    ),
    "animate-gif-into-png": (
        ["animate", "{tmp}/run.npz", "--gif", "--out", "{tmp}/x.png"],
        "the suffix .png is not one of .html/.htm (the default), .gif (--gif), .mp4 (--mp4); --gif writes a GIF",
    ),
    "animate-html-no-suffix": (
        ["animate", "{tmp}/run.npz", "--out", "{tmp}/anim"],
        "no suffix; give one of .html/.htm (the default)",
    ),
    "animate-gif-into-npz": (["animate", "{tmp}/run.npz", "--gif", "--out", "{tmp}/y.npz"], "use --out y.gif"),
    "equations-latex-into-c": (
        ["equations", "--latex", "--out", "{tmp}/eq.c"],
        "the suffix .c is for C code, but --latex writes LaTeX; use --out eq.tex, or give --c instead of --latex",
    ),
    "equations-c-into-tex": (["equations", "--c", "--out", "{tmp}/eq.tex"], "but --c writes C code; use --out eq.c"),
    "equations-c-into-txt": (["equations", "--c", "--out", "{tmp}/eq.txt"], "the suffix .txt is for plain text"),
    "equations-text-into-tex": (
        ["equations", "--out", "{tmp}/eq.tex"],
        "but by default the command writes plain text; use --out eq.txt, or add --latex",
    ),
    "equations-text-flag-into-h": (["equations", "--text", "--out", "{tmp}/eq.h"], "give --c instead of --text"),
    "equations-latex-into-txt": (["equations", "--latex", "--out", "{tmp}/eq.txt"], "give --text instead of --latex"),
    # --- sweep: arguments
    "sweep-missing": (["sweep", "{tmp}/nope.toml", "--out", "{tmp}/sw"], "no such sweep file"),
    "sweep-unknown-name": (["sweep", "basin-nope", "--out", "{tmp}/sw"], "shipped sweeps"),
    "sweep-fifo": (["sweep", "{tmp}/fifo.toml", "--out", "{tmp}/sw"], "not a regular file"),
    "sweep-folder": (["sweep", "{tmp}/adir.toml", "--out", "{tmp}/sw"], "is a folder"),
    "sweep-binary": (["sweep", "{tmp}/binary.toml", "--out", "{tmp}/sw"], "not a text file"),
    "sweep-long-name": (["sweep", "{tmp}/" + LONG, "--out", "{tmp}/sw"], "longer than 255"),
    "sweep-workers-zero": (["sweep", "{tmp}/sweep.toml", "--workers", "0"], "--workers 0"),
    "sweep-chunk-zero": (["sweep", "{tmp}/sweep.toml", "--chunk-size", "0"], "--chunk-size 0"),
    "sweep-out-file": (["sweep", "{tmp}/sweep.toml", "--out", "{tmp}/afile"], "is not a folder"),
    "sweep-out-in-file": (["sweep", "{tmp}/sweep.toml", "--out", "{tmp}/afile/sw"], "is a file, not a folder"),
    "sweep-scheduler-garbage": (["sweep", "{tmp}/sweep.toml", "--scheduler", "not an address"], "--scheduler"),
    "sweep-scheduler-http": (["sweep", "{tmp}/sweep.toml", "--scheduler", "http://x:1"], "--scheduler"),
    "sweep-scheduler-unreachable": (
        ["sweep", "{tmp}/sweep.toml", "--out", "{tmp}/sw", "--scheduler", "tcp://127.0.0.1:9", "--no-progress"],
        "cannot connect",
    ),
    "sweep-lock-is-folder": (
        ["sweep", "{tmp}/sweep.toml", "--out", "{tmp}/lockdir", "--no-progress"],
        "lockdir/.lock: cannot create the lock file",
    ),
    # --- study
    "study-lock-is-folder": (["study", "lane-change", "--out", "{tmp}/lockdir"], "cannot create the lock file"),
    "study-unknown": (["study", "basins"], "unknown study"),
    "study-out-file": (["study", "basin", "--out", "{tmp}/studyfile"], "is not a folder"),
    "study-out-in-file": (["study", "basin", "--out", "{tmp}/studyfile/x"], "is a file, not a folder"),
    "study-workers-zero": (["study", "basin", "--workers", "0", "--out", "{tmp}/st"], "--workers 0"),
    "study-scheduler-garbage": (["study", "basin", "--scheduler", "localhost", "--out", "{tmp}/st"], "--scheduler"),
    "study-no-argument": (["study"], "Missing argument"),
    "study-nmpc-basin-workers": (
        ["study", "nmpc-basin", "--workers", "2", "--out", "{tmp}/st"],
        "leave --scheduler and --workers out",
    ),
    "study-nmpc-basin-flywheel": (
        ["study", "nmpc-basin", "--flywheel-rate-limit", "100", "--out", "{tmp}/st"],
        "--flywheel-rate-limit: the study 'nmpc-basin' does not take this option",
    ),
    "study-nmpc-basin-grid-one": (["study", "nmpc-basin", "--grid", "1", "--out", "{tmp}/st"], "n = 1 points"),
    "study-nmpc-basin-torque-zero": (
        ["study", "nmpc-basin", "--torque-limit", "0", "--out", "{tmp}/st"],
        "--torque-limit 0 N m",
    ),
    "study-grid-not-taken": (
        ["study", "robustness", "--grid", "3", "--out", "{tmp}/st"],
        "--grid: the study 'robustness' does not take this option",
    ),
    "study-sample-rate-delays-text": (
        ["study", "sample-rate", "--delays", "x", "--out", "{tmp}/st"],
        "--delays 'x': 'x' is not a number",
    ),
    "study-sample-rate-delays-negative": (
        ["study", "sample-rate", "--delays", "0,-1", "--out", "{tmp}/st"],
        "-1 is not a delay from 0 to 1000",
    ),
    "study-sample-rate-noise-zero": (
        ["study", "sample-rate", "--noise-scales", "0", "--out", "{tmp}/st"],
        "--noise-scales '0': 0 is not a positive finite scale",
    ),
    "study-sample-rate-noise-without-sensors": (
        ["study", "sample-rate", "--noise-scales", "1,2", "--out", "{tmp}/st"],
        "noise scale 2 multiplies the sensors' noise, but the scenario has no [sensors]",
    ),
    "study-sample-rate-bad-scenario": (
        ["study", "sample-rate", "--scenario", "no-such-scenario", "--out", "{tmp}/st"],
        "no-such-scenario",
    ),
    "study-basin-delays": (
        ["study", "basin", "--delays", "1", "--out", "{tmp}/st"],
        "--delays: the study 'basin' does not take this option",
    ),
    "study-lane-change-torque-limit": (
        ["study", "lane-change", "--torque-limit", "3", "--out", "{tmp}/st"],
        "--torque-limit: the study 'lane-change' does not take this option",
    ),
    "study-lane-change-grid-2000": (
        ["study", "lane-change", "--grid", "2000", "--out", "{tmp}/st"],
        "4e+06 runs needs about 7.45 GiB of memory, above the budget of 3.73 GiB (APPELL_MEMORY_LIMIT); "
        "use a smaller grid (--grid or grid=, now 2000)",
    ),
    "study-lane-change-offsets-1e6": (
        ["study", "lane-change", "--offsets", "1000000", "--out", "{tmp}/st"],
        "fewer offsets (--offsets or offsets=, now 1000000)",
    ),
    "study-lane-change-offsets-1e9": (
        ["study", "lane-change", "--offsets", "1000000000", "--out", "{tmp}/st"],
        "has 3.6e+10 runs",
    ),
}
for _name, (_body, _fragment) in SCENARIOS.items():
    COMMANDS[f"scenario-{_name}"] = (["simulate", f"{{tmp}}/sc-{_name}.toml", "--out", "{tmp}/out"], _fragment)
for _name, (_body, _fragment) in SWEEPS.items():
    COMMANDS[f"sweep-file-{_name}"] = (["sweep", f"{{tmp}}/sw-{_name}.toml", "--out", "{tmp}/sw"], _fragment)
for _name, (_body, _fragment) in PLANS.items():
    COMMANDS[f"plan-file-{_name}"] = (["plan", f"{{tmp}}/pl-{_name}.toml", "--out", "{tmp}/pl"], _fragment)
COMMANDS["plan-no-such-file"] = (["plan", "{tmp}/nothing.toml", "--out", "{tmp}/pl"], "no such plan file")
for _name, (_entries, _fragment) in MALFORMED_RUNS.items():
    COMMANDS[f"animate-run-{_name}"] = (["animate", f"{{tmp}}/bad-{_name}.npz", "--out", "{tmp}/a.html"], _fragment)


def _snapshot(tmp: Path) -> dict[str, bytes | None]:
    snap: dict[str, bytes | None] = {}
    for p in sorted(tmp.rglob("*")):
        if p.is_fifo():
            snap[str(p)] = b"<fifo>"
        elif p.is_file():
            snap[str(p)] = p.read_bytes()
        else:
            snap[str(p)] = None
    return snap


@pytest.fixture(scope="module")
def corpus_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("corpus")
    _files(tmp)
    return tmp


class _Hang(Exception):
    pass


def _alarm(signum, frame):  # pragma: no cover - only on a hang
    raise _Hang("the command did not finish within 60 s")


def test_the_corpus_is_large():
    assert len(COMMANDS) >= 150
    commands = {args[0] for args, _ in COMMANDS.values()}
    assert {"report", "equations", "analyze", "simulate", "locus", "animate", "sweep", "study"} <= commands


@pytest.mark.parametrize("case", sorted(COMMANDS))
def test_bad_input_is_one_line_and_exit_2(case, corpus_dir, capsys, monkeypatch):
    monkeypatch.setattr("appell.sweep.run.SCHEDULER_TIMEOUT", "2s")
    monkeypatch.setenv("APPELL_MEMORY_LIMIT", "4G")
    args, fragment = COMMANDS[case]
    argv = [a.replace("{tmp}", str(corpus_dir)) for a in args]
    fragment = fragment.replace("{tmp}", str(corpus_dir))
    before = _snapshot(corpus_dir)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(60)
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    err = capsys.readouterr().err
    assert code == 2, f"exit {code}: {err}"
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ") and "Traceback" not in err
    assert fragment in lines[0], lines[0]
    after = _snapshot(corpus_dir)
    changed = [k for k, v in before.items() if after.get(k, b"<gone>") != v]
    assert not changed, f"changed: {changed}"
    if not case.startswith("sweep-scheduler-unreachable"):
        assert set(after) == set(before), f"new files: {sorted(set(after) - set(before))}"


@pytest.mark.parametrize("case", sorted(MALFORMED_RUNS))
def test_solution_load_refuses_a_malformed_run(case, corpus_dir):
    """The library raises the error the CLI prints: naming the file, the array and the shapes."""
    import re

    from appell.errors import InvalidInputError
    from appell.simulate import Solution

    _, fragment = MALFORMED_RUNS[case]
    path = corpus_dir / f"bad-{case}.npz"
    with pytest.raises(InvalidInputError, match=re.escape(fragment)) as info:
        Solution.load(path)
    assert str(path) in str(info.value)


def test_solution_load_still_reads_good_and_foreign_runs(tmp_path):
    """The checks refuse only what does not fit: a good run, NaN states and a user's unregistered model load."""
    from appell.errors import InvalidInputError
    from appell.simulate import Solution

    _tiny_npz(tmp_path / "good.npz")
    good = Solution.load(tmp_path / "good.npz")
    assert good.x.shape == (21, 14) and good.u.shape == (21, 3) and good.t[-1] == pytest.approx(0.2)
    x = np.zeros((21, 14))
    x[10:] = np.nan  # a run that blew up may end non-finite; the animation skips those samples
    _tiny_npz(tmp_path / "nan.npz", x=x, status="non-finite")
    assert np.isnan(Solution.load(tmp_path / "nan.npz").x[-1]).all()
    _tiny_npz(tmp_path / "mine.npz", meta={"model": "MyVehicle", "params": {"k": 2.0}})
    assert Solution.load(tmp_path / "mine.npz").meta["params"] == {"k": 2.0}
    good.to_csv(tmp_path / "good.csv")
    assert Solution.load(tmp_path / "good.csv").x.shape == (21, 14)
    (tmp_path / "bad.csv").write_text("# meta: {not json\nt,theta\n0.0,0.1\n")
    with pytest.raises(InvalidInputError, match="the '# meta:' line is not JSON"):
        Solution.load(tmp_path / "bad.csv")


def test_animate_writes_the_format_its_flag_and_suffix_agree_on(corpus_dir, tmp_path, capsys):
    """The suffix check lets the agreeing pairs through: .htm is HTML, --gif .GIF is a GIF."""
    main(["animate", str(corpus_dir / "run.npz"), "--out", str(tmp_path / "a.htm"), "--fps", "10"])
    assert (tmp_path / "a.htm").read_bytes().lstrip().lower().startswith(b"<!doctype html")
    main(["animate", str(corpus_dir / "run.npz"), "--gif", "--out", str(tmp_path / "a.GIF"), "--fps", "10"])
    assert (tmp_path / "a.GIF").read_bytes()[:6] == b"GIF89a"
    main(["equations", "--latex", "--out", str(tmp_path / "eq.tex")])
    assert "\\begin{align}" in (tmp_path / "eq.tex").read_text()
