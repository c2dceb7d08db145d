"""`nervo dashboard [RUNS_DIR] [--robot-port P]`: the command around host/dashboard.py (the page's
server and the robot's session; docs/dashboard.md)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from nervo.host.cli_args import int_range, positive_int
from nervo.host.dashboard import DEFAULT_PORT, HOST, Dashboard, RobotSession
from nervo.host.errors import DeviceError, InputError, UsageError
from nervo.host.robot import link, robot_port


def cmd_dashboard(args) -> int:
    if args.runs_dir is None and args.robot_port is None:
        raise UsageError("give a RUNS_DIR (e.g. runs/), --robot-port PORT, or both")
    if args.runs_dir is not None and not Path(args.runs_dir).is_dir():
        raise InputError(f"{args.runs_dir}: no such directory (give the folder your runs write "
                       f"to, e.g. nervo evolve ... --out runs/NAME, then nervo dashboard runs)")
    robot = None
    if args.robot_port is not None:
        robot = RobotSession(args.robot_port, args.baud)
        try:
            robot.open()        # robot_port.connect's DeviceError says what is wrong
        except link.RemoteError as exc:
            robot.close()
            raise DeviceError(robot_port.remote_error_text(exc)) from None
        except link.LinkTimeout:
            robot.close()
            raise DeviceError(robot_port.no_answer_text(args.robot_port, args.baud,
                                                     "TELEMETRY")) from None
    try:
        dash = Dashboard(args.runs_dir, args.port, robot)
    except OSError as exc:
        if robot is not None:
            robot.close()
        raise DeviceError(f"cannot serve on {HOST}:{args.port}: {exc.strerror}; choose another "
                       f"--port") from None
    print(f"nervo dashboard on {dash.url} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps({"url": dash.url, "runs_dir": args.runs_dir,
                          "robot_port": args.robot_port}), flush=True)
    try:
        dash.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        dash.shutdown()
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "dashboard", help="a live page for runs and a robot, on localhost",
        description="Serve a live page on 127.0.0.1: fitness curves, rate and ETA, the best "
                    "gait and its GIF for the runs under RUNS_DIR; telemetry and START / STOP "
                    "/ ESTOP for a robot on --robot-port. See docs/dashboard.md.")
    p.add_argument("runs_dir", nargs="?", metavar="RUNS_DIR",
                   help="a run directory, or a folder of them (nervo evolve --out DIR)")
    p.add_argument("--port", type=int_range(0, 65535), default=DEFAULT_PORT,
                   help=f"the page's TCP port on 127.0.0.1 (default {DEFAULT_PORT}; 0: any free "
                        f"port)")
    p.add_argument("--robot-port", metavar="PORT",
                   help="the robot's serial port or the virtual robot's link (--link-file)")
    p.add_argument("--baud", type=positive_int, default=robot_port.DEFAULT_BAUD,
                   help=f"the robot link's baud rate (default {robot_port.DEFAULT_BAUD})")
    p.add_argument("--json", action="store_true",
                   help="print the page's address as one JSON object once it serves")
    p.set_defaults(func=cmd_dashboard)
