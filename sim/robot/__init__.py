"""nervo.sim.robot: the virtual robot: the real firmware (posix or QEMU) on simulated servos."""
