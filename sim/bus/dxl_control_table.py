"""The control tables of the simulated DYNAMIXEL servos: XL330-M288-T, XL430-W250-T (Protocol
2.0) and AX-12A (Protocol 1.0).

The tables themselves are nervo.host.servo.control_table (host/servo/control_table.py), the one
table the host tools and the simulator share; this module gives the simulator its names for them.
"""
from __future__ import annotations

from nervo.host.servo.control_table import (  # noqa: F401 - re-exported
    AX_12A, BY_MODEL_NUMBER, EEPROM, HW_ELECTRICAL_SHOCK, HW_INPUT_VOLTAGE, HW_MOTOR_ENCODER,
    HW_OVERHEATING, HW_OVERLOAD, MODEL_ALIASES, MODELS, RAM, XL330_M288, XL430_W250, Item,
    Model, find_model)
