"""nervo.sim.bus: the simulated DYNAMIXEL bus: servos, control tables, the bus on a pty."""
