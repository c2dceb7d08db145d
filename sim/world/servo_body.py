"""The servo bodies' names of the body loader (sim/world/body.py).

load_body loads every body, thesis or servo (the manifest's sensor model decides); a servo body's
loader, its MJCF edits (servo housings, joint parameters, servo actuators, onboard sensors) and
ServoBody live in sim/world/body.py, its fall rule (the torso tilt) in sim/world/fall.py's
FallRule. This module keeps the names callers import.
"""
from __future__ import annotations

from nervo.sim.world.body import (IMU_SITE, SERVO_GEOM_PREFIX, ServoBody,  # noqa: F401
                                  load_servo_body)
from nervo.sim.world.fall import ServoFallRule  # noqa: F401  (the older name, one rule)

__all__ = ["IMU_SITE", "SERVO_GEOM_PREFIX", "ServoBody", "ServoFallRule", "load_servo_body"]
