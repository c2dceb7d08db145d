"""nervo.host.gait: the gait image, its build and C header, the C controller from Python."""
