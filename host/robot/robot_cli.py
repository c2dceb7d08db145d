"""`nervo robot info|start|stop|estop|telemetry --port PORT [--json] [--plot out.png]`.

The robot's commands over the host link (docs/host_link.md). `telemetry` asks the firmware for
a stream (TELEMETRY with a period), prints each record as a table row or a JSON line for
--seconds, then stops the stream; --plot draws goal against present joint positions and the
oscillator outputs (matplotlib, Agg: no display needed).

The records: host/robot/telemetry.py.
"""
from __future__ import annotations

import json

from nervo.host.robot import link, robot_port
from nervo.host.cli_args import add_link_arguments, float_range, int_range, plot_file
from nervo.host.robot.telemetry import plot_telemetry, stream_telemetry
from nervo.host.errors import DeviceError, InputError

def _row(rec: dict) -> str:
    if rec["kind"] == "stop":
        return f"-- stopped at tick {rec['tick']}: {rec['text'] or rec['stop_reason']}"
    if rec["kind"] == "imu":
        return (f"{'':>8s} {'':>9s} {'imu':>10s} pitch {rec['pitch_deg']:+7.2f} deg, roll "
                f"{rec['roll_deg']:+7.2f} deg, rates {rec['pitch_rate_dps']:+8.2f} / "
                f"{rec['roll_rate_dps']:+8.2f} deg/s; {rec['imu_fails']} failed reads")
    b = rec["bus"]
    joints = "  ".join(f"{g:+.3f}/{x:+.3f}" for g, x in zip(rec["goal_rad"], rec["present_rad"]))
    return (f"{rec['tick']:>8d} {rec['time_us'] / 1e6:>9.3f} {rec['state']:>10s} "
            f"{rec['tick_us']:>7d} {rec['overruns']:>4d} {b['timeouts']:>5d} {b['corrupt']:>5d}  "
            f"{joints}")


def _header(n_joints: int) -> str:
    joints = "  ".join(f"{'j' + str(j) + ' goal/pres':>13s}" for j in range(n_joints))
    return (f"{'tick':>8s} {'time_s':>9s} {'state':>10s} {'tick_us':>7s} {'over':>4s} "
            f"{'t/out':>5s} {'bad':>5s}  {joints}   (rad)")


def _print_info(d: dict) -> None:
    body = d["body"] or ("none loaded" if d["body_hash"] == "0x00000000" else "not in bodies/")
    print(f"board {d['board']}, firmware {d['firmware']}, link protocol {d['link_version']}")
    print(f"state {d['run_state']} (last stop: {d['stop_reason']})")
    if d["active_slot"] is None:
        print("running gait: none loaded")
    else:
        print(f"running gait: from slot {d['active_slot']}, CRC-32 {d['active_crc32']}, body "
              f"{body} (hash {d['body_hash']}), {d['joints']} joints, {d['terminals']} sensor "
              "terminals")
    print(f"boot gait: {'none' if d['boot_slot'] is None else 'slot ' + str(d['boot_slot'])}")
    for s in d["slots"]:
        if s["valid"]:
            what = {"stored": "stored, not activated (a reset does not boot it)",
                    "bootable": "activated"}.get(s["state"], s["state"])
            print(f"  slot {s['slot']}: sequence {s['sequence']}, {s['bytes']} bytes, "
                  f"CRC-32 {s['crc32']}, {what}")
        else:
            print(f"  slot {s['slot']}: empty")


_ACTIONS = {"start": ("START", "start"), "stop": ("STOP", "stop"), "estop": ("ESTOP", "estop")}


def cmd_robot(args) -> int:

    action = args.action
    if action == "estop":
        return _estop(args)
    robot = robot_port.connect(args.port, args.baud, timeout_s=args.timeout)
    try:
        if action == "info":
            d = robot_port.info_dict(robot.info)
            print(json.dumps(d)) if args.json else _print_info(d)
            return 0
        if action in _ACTIONS:
            name, method = _ACTIONS[action]
            try:
                getattr(robot.client, method)()
                info = robot.client.info()
            except (link.RemoteError, link.LinkTimeout, link.PortError) as exc:
                raise DeviceError(robot_port.link_failure(exc, args.port, args.baud, name)) from None
            d = robot_port.info_dict(info)
            if args.json:
                print(json.dumps({"command": action, "run_state": d["run_state"],
                                  "stop_reason": d["stop_reason"]}))
            else:
                print(f"{name} done: state {d['run_state']}")
            return 0
        # telemetry
        header_done = [False]

        def emit(rec: dict) -> None:
            if args.json:
                print(json.dumps(rec), flush=True)
                return
            if not header_done[0] and rec["kind"] == "sample":
                print(_header(len(rec["goal_rad"])))
                header_done[0] = True
            print(_row(rec), flush=True)

        try:
            records = stream_telemetry(robot, seconds=args.seconds, period_ms=args.period_ms,
                                       emit=emit)
        except (link.RemoteError, link.LinkTimeout, link.PortError) as exc:
            raise DeviceError(robot_port.link_failure(exc, args.port, args.baud,
                                                   "TELEMETRY")) from None
        if not records:
            robot_port.warn(f"no telemetry in {args.seconds:g} s: the firmware sends samples "
                            "while a gait is loaded; is one uploaded (nervo upload)?")
        if args.plot:
            try:
                plot_telemetry(records, args.plot)
            except ValueError as exc:
                raise InputError(f"nothing to plot in {args.plot}: {exc}") from None
            if not args.json:
                print(f"wrote {args.plot}")
        return 0
    finally:
        robot.close()


def _estop(args) -> int:
    """ESTOP goes first, before INFO: stopping must not wait on anything else."""

    ser = robot_port.open_port(args.port, args.baud)
    client = link.LinkClient(ser, timeout_s=min(args.timeout, 0.3), retries=5)
    try:
        try:
            client.estop()
        except link.LinkTimeout:
            raise DeviceError(f"{robot_port.no_answer_text(args.port, args.baud, 'ESTOP')}. If the "
                           "robot moves, cut its servo power now") from None
        except (link.RemoteError, link.PortError) as exc:
            raise DeviceError(f"{robot_port.link_failure(exc, args.port, args.baud, 'ESTOP')}. If "
                           "the robot moves, cut its servo power now") from None
        try:
            d = robot_port.info_dict(client.info())
            state = d["run_state"]
        except (link.LinkTimeout, link.RemoteError, link.PortError, ValueError):
            state = "unknown (INFO failed after ESTOP)"
        if args.json:
            print(json.dumps({"command": "estop", "run_state": state}))
        else:
            print(f"ESTOP done: state {state}")
        return 0
    finally:
        close = getattr(ser, "close", None)
        if close:
            close()


ACTION_HELP = {"info": "the firmware, its gait slots and its state",
               "start": "start the loaded gait", "stop": "stop the gait (servos hold)",
               "estop": "emergency stop: torque off at once",
               "telemetry": "stream samples for --seconds (a table, JSON lines or a plot)"}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "robot", help="talk to the robot's firmware: info, start, stop, estop, telemetry",
        description="Commands to a robot running Nervo firmware, over its USB serial port.")
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    for action, text in ACTION_HELP.items():
        q = sub.add_parser(action, help=text, description=f"nervo robot {action}: {text}.")
        add_link_arguments(q)
        q.add_argument("--json", action="store_true",
                       help="one JSON object a line" if action == "telemetry"
                       else "one JSON object")
        if action == "telemetry":
            q.add_argument("--seconds", type=float_range(0.0, 86400.0, lo_open=True),
                           default=5.0, help="how long to stream, > 0 (default 5)")
            q.add_argument("--period-ms", type=int_range(1, 65535), default=20,
                           help="the firmware's sample period, 1..65535 (default 20)")
            q.add_argument("--plot", metavar="OUT.png", default=None, type=plot_file,
                           help="draw goal vs present positions and oscillator outputs")
        q.set_defaults(func=cmd_robot, action=action)
