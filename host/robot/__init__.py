"""nervo.host.robot: talking to the robot: the host link, its port, upload, telemetry, flash."""
