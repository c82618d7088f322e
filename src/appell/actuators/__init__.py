"""Actuators between the control law and the vehicle: DC motors with back-EMF and supply limits (issue #24).

:class:`DCMotor` describes one motor (winding resistance and inductance, torque constant,
gear ratio, rotor inertia, supply voltage and current limits); :class:`Actuated` wraps any
compiled controller so that the torque it commands goes through the motors of the inputs it
names (the others stay ideal): each motor delivers what it can at the speed its shaft turns.
A scenario's ``[motors]`` section (one table per input) builds the same loop. See
:mod:`appell.actuators.motors` for the electrical model and docs/prototype.md for the sizing
of the paper's unicycle.
"""

from __future__ import annotations

from appell.actuators.motors import (
    MOTOR_COLUMNS,
    Actuated,
    DCMotor,
    motor_columns,
    motor_report,
    motor_summary_line,
    shaft_speeds,
    write_motor_csv,
)

__all__ = [
    "MOTOR_COLUMNS",
    "Actuated",
    "DCMotor",
    "motor_columns",
    "motor_report",
    "motor_summary_line",
    "shaft_speeds",
    "write_motor_csv",
]
