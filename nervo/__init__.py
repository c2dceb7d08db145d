"""Nervo: evolve a gait for a servo robot with the nervous-system model of the thesis.

`nervo.host` holds evolution, the GP compiler, upload and the host's commands (never names
`nervo.sim`, so it runs without MuJoCo); `nervo.sim` holds MuJoCo worlds, batch evaluation, the
simulated Dynamixel bus and the virtual robot (`pip install 'nervo[sim]'`); `nervo.cli` is the
`nervo` command; `nervo._nvcore` is the compiled C core shared with the firmware
(docs/architecture.md).
"""

__version__ = "0.1.0"
