"""nervo.host.servo: DYNAMIXEL servos: their data, control tables, the servo map, bench tools."""
