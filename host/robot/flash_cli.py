"""`nervo flash --board openrb150|teensy41 [--port P] [--image FILE]`: the command around
host/robot/flash.py (the build, the touch and the board's loader; docs/boards/openrb150.md and
teensy41.md, "Flashing")."""
from __future__ import annotations

import json
from pathlib import Path

from nervo.host.cli_args import float_range
from nervo.host.errors import DeviceError
from nervo.host.robot.flash import BOARDS, FlashError, flash


def cmd_flash(args) -> int:
    try:
        cmd = flash(args.board, port=args.port, image=args.image, build=not args.no_build,
                    wait_s=args.wait_s)
    except FlashError as exc:
        raise DeviceError(str(exc)) from None
    if getattr(args, "json", False):
        print(json.dumps({"board": args.board, "flashed": True, "command": cmd}))
    else:
        print(f"flashed {BOARDS[args.board].title}: {' '.join(cmd)}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser(
        "flash", help="build the firmware for a board and flash it with the board's own loader",
        description="Build the firmware image for a board (make board-BOARD, against the "
                    "vendor's core) and flash it: bossac after the 1200-baud touch on the "
                    "OpenRB-150, teensy_loader_cli after the 134-baud touch on the Teensy 4.1. "
                    "The port is found by the board's USB VID:PID unless --port gives it.")
    p.add_argument("--board", required=True, choices=tuple(BOARDS))
    p.add_argument("--port", default=None, help="the board's serial port (default: by USB ID)")
    p.add_argument("--image", type=Path, default=None,
                   help="flash this image instead of building one (.bin for openrb150, .hex for "
                        "teensy41)")
    p.add_argument("--no-build", action="store_true",
                   help="flash build/boards/BOARD/ as it is, without running make")
    p.add_argument("--wait-s", type=float_range(0.0, 600.0, lo_open=True), default=10.0,
                   help="how long to wait for the bootloader's port after the touch (default 10)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=cmd_flash)
