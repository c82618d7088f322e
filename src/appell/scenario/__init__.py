"""Scenario files: one simulation described in TOML and validated by a typed model.

Example (the paper's Table 3, set 2)::

    [model]
    name = "unicycle"    # a registered model (appell.models.registry); the default
    m_w = 2.0            # any subset of the model's parameters (SI units)

    [operating_point]
    speed = 5.0          # v* (m/s)
    omega_b = 0.0        # flywheel rates (rad/s)
    omega_s = 0.0

    [initial]            # eq. 73; states by name in radians, angles also as <name>_deg
    theta_deg = 8.0
    gamma_deg = 8.0
    psi_deg = 8.0

    [controller]
    type = "pd"          # the model's PD law (eqs. 67-68), "default" or "none"
    gains = [15.0, 15.0, 30.0, 15.0, 15.0, 15.0]   # (p_w, d_w, p_b, d_b, p_s, d_s), eq. 72

    [solver]
    method = "rk4"
    dt = 1e-3
    t_final = 20.0

    [limits]
    fall_angle_deg = 80.0  # the model's fall condition (default: the model's limit)
    torque_Nm = 5.0        # torque saturation of every motor (or {M_w = 5.0, ...} per motor)
    flywheel_rate = 300.0  # top flywheel speed (rad/s) of the motors the model declares flywheels for

Path following (issue #13): a ``[path]`` section — a shipped route by name
(``route = "iso_lane_change"``) or an inline path table (``start``, ``heading_deg``,
``segments`` or ``waypoints``, and a ``[path.speed]`` sub-table; see
:func:`appell.motion.paths.path_from_dict`) — with ``[controller] type = "path"``
(:class:`appell.control.PathFollower`). The run starts in the steady motion at the path's
start (``[operating_point]`` does not apply; ``[initial]`` values replace states of it).

A tyre contact (issue #14): a ``[tyre]`` section runs the unicycle on a slipping tyre
(:class:`appell.models.tyre_unicycle.TyreUnicycle`, 16 states) instead of rolling without
slipping. Its keys are the fields of the law (:func:`appell.models.tyre.tyre_from_dict`)::

    [tyre]
    law = "magic_formula"     # or "linear"
    mu = 0.1                  # friction coefficient (ice)
    longitudinal_stiffness = 1030.05   # N, at the nominal load
    cornering_stiffness = 686.7        # N/rad
    rolling_resistance = 0.015
    relaxation_length = 0.0   # m; > 0 adds the two lag states

``[model] name`` stays ``"unicycle"`` (the law picks the variant) or names the matching
``tyre_unicycle*`` variant. The PD law (72) runs unchanged (the tyre model keeps eq. 54's
states first); the path follower is designed on the no-slip model with the same parameters
and acts on the 14 states the two models share
(:class:`appell.control.no_slip_design.NoSlipDesign`). The run's ``meta["tyre"]`` (and
``Scenario.summary(solution)["tyre"]``) holds the friction report: peak friction use, slip
onset, time fraction sliding, smallest normal force (:func:`tyre_summary`).

Sampled-data control (issue #24): a ``[sampling]`` section runs the law as a digital
controller (:class:`appell.control.sampled.Sampled`, around the law and its ``[limits]``)::

    [sampling]
    rate_hz = 500.0        # the law's sample rate (Hz)
    delay_samples = 1      # samples of computation delay (default 0)

It needs ``method = "rk4"`` and a step ``dt`` that divides the sample period; without ``[solver]
dt`` the run takes the largest step <= 1 ms that does.

Motors (issue #24): one ``[motors.<input>]`` table per input puts a DC motor
(:class:`appell.actuators.DCMotor`; keys ``resistance``, ``inductance``, ``torque_constant``,
``gear_ratio``, ``rotor_inertia``, ``voltage_limit``, ``current_limit``, all required) between
the controller and that input; the controller is wrapped last in
:class:`appell.actuators.Actuated`, the run gains the motor columns and ``meta["motors"]`` says
which motor saturated when (docs/prototype.md).

Every section whose keys belong to a model (``[model]``, ``[operating_point]``,
``[initial]``, the number of PD gains) is validated against the protocol the model
declares (:class:`appell.models.base.Model`): an unknown key or an out-of-range value
gives one line naming the key.

    [output]
    name = "table3-set2"

An empty file (nothing but whitespace and comments) is refused rather than run with all
defaults; so are a path that is not a regular file (a folder, a FIFO), non-UTF-8 text, lax
types (``t_final = true``, ``csv = "yes"``), a ``t_final`` that is not a whole number of steps
``dt``, more than 1e10 steps, and a solution larger than the memory budget
(``$APPELL_MEMORY_LIMIT``, 4 GB by default). The newer sections are as strict (issue #22):
``closed = "false"``, ``torque_Nm = true``, ``preview = true``, ``stops = 5.0`` and ``inf``/``nan``
in any gain, weight, preview, limit or tolerance are refused, as are physically impossible values
(a radius below 1 mm, tyre ``mu`` outside (0, 5], ``rtol``/``atol >= 1``, ...) and options the
chosen sections would silently ignore (``gains`` under a path controller, ``[limits]`` with no
controller, ``[operating_point]`` in a path run, ``rtol`` with ``rk4``). See
``docs/failure-modes.md``.
"""

# the old module's names, where each now lives (re-exported: ``from appell.scenario import ...``
# and ``appell.scenario.X`` keep working)
from appell.scenario.checks import _check_ignored as _check_ignored
from appell.scenario.checks import _check_sections as _check_sections
from appell.scenario.checks import _checking_model as _checking_model
from appell.scenario.checks import _checking_models as _checking_models
from appell.scenario.checks import _select_model_class as _select_model_class
from appell.scenario.checks import initial_states as initial_states
from appell.scenario.checks import sections_key as sections_key
from appell.scenario.core import Scenario, tyre_summary
from appell.scenario.files import format_validation_error, load_scenario, more_errors, shipped_scenarios
from appell.scenario.files import read_toml as read_toml
from appell.scenario.files import resolve_input_file as resolve_input_file
from appell.scenario.sections import FIXED_STEP_METHODS as FIXED_STEP_METHODS
from appell.scenario.sections import MAX_SAVE_EVERY as MAX_SAVE_EVERY
from appell.scenario.sections import MAX_STEPS as MAX_STEPS
from appell.scenario.sections import ControllerSection as ControllerSection
from appell.scenario.sections import FiniteFloat, NonNegativeFloat, PositiveFloat, SBool, SFloat, SInt
from appell.scenario.sections import Initial as Initial
from appell.scenario.sections import Limits as Limits
from appell.scenario.sections import ModelSection as ModelSection
from appell.scenario.sections import OperatingPoint as OperatingPoint
from appell.scenario.sections import OutputSection as OutputSection
from appell.scenario.sections import SolverSection as SolverSection
from appell.scenario.sections import _SectionError as _SectionError

__all__ = [
    "FiniteFloat",
    "NonNegativeFloat",
    "PositiveFloat",
    "SBool",
    "SFloat",
    "SInt",
    "Scenario",
    "format_validation_error",
    "load_scenario",
    "more_errors",
    "shipped_scenarios",
    "tyre_summary",
]
