"""`nervo robot info|start|stop|estop|telemetry --port PORT [--json] [--plot out.png]`.

The robot's commands over the host link (docs/host_link.md). `telemetry` asks the firmware for
a stream (TELEMETRY with a period), prints each record as a table row or a JSON line for
--seconds, then stops the stream; --plot draws goal against present joint positions and the
oscillator outputs (matplotlib, Agg: no display needed).

Telemetry records (TELEMETRY_DATA payloads, firmware/app/nv_app_loop.c), little-endian:
    sample (byte 0 = 1): state u8, stop reason u8, joints u8, ticks u32, tick start us u32,
        tick us u16, overruns u16, bus timeouts u32, corrupt replies u32, alerts u16,
        status errors u16 (28 bytes), then per joint: goal rad Q16 i32, present rad Q16 i32,
        oscillator output Q16 i32, load raw i16 (14 bytes).
    stop (byte 0 = 2): state u8, reason u8, servo ID u8 (0xFF: none), ticks u32, text.
"""
from __future__ import annotations

import json
import struct
import time
from pathlib import Path

from nervo.host import link, robot_port
from nervo.host.fixed import from_q16
from nervo.host.errors import DeviceError, InputError

TELEM_SAMPLE = 1
TELEM_STOP = 2
TELEM_IMU = 3
SAMPLE_HEADER = struct.Struct("<BBBBIIHHIIHH")   # 28 bytes
SAMPLE_JOINT = struct.Struct("<iiih")             # 14 bytes
STOP_HEADER = struct.Struct("<BBBBI")             # 8 bytes
IMU_RECORD = struct.Struct("<BBxxIhhhhIH")        # 22 bytes (docs/firmware.md "Telemetry")
DEG16 = 16.0                                      # BNO055 units: 1/16 degree (per second)


def _state_name(s: int) -> str:
    states = link.Info.RUN_STATES
    return states[s] if s < len(states) else f"state {s}"


def parse_telemetry(p: bytes) -> dict:
    """One TELEMETRY_DATA payload as a dict; ValueError if it is not a record this nervo reads."""
    if not p:
        raise ValueError("empty telemetry record")
    if p[0] == TELEM_SAMPLE:
        if len(p) < SAMPLE_HEADER.size:
            raise ValueError(f"telemetry sample of {len(p)} bytes, shorter than its header")
        (_, state, reason, nj, ticks, t_us, tick_us, overruns, timeouts, corrupt, alerts,
         status_errors) = SAMPLE_HEADER.unpack_from(p)
        if len(p) != SAMPLE_HEADER.size + nj * SAMPLE_JOINT.size:
            raise ValueError(f"telemetry sample of {len(p)} bytes for {nj} joints, expected "
                             f"{SAMPLE_HEADER.size + nj * SAMPLE_JOINT.size}")
        joints = [SAMPLE_JOINT.unpack_from(p, SAMPLE_HEADER.size + j * SAMPLE_JOINT.size)
                  for j in range(nj)]
        return {
            "kind": "sample", "tick": ticks, "time_us": t_us, "state": _state_name(state),
            "stop_reason": robot_port.STOP_REASONS.get(reason, f"reason {reason}"),
            "tick_us": tick_us, "overruns": overruns,
            "bus": {"timeouts": timeouts, "corrupt": corrupt, "alerts": alerts,
                    "status_errors": status_errors},
            "goal_rad": [round(from_q16(g), 5) for g, _, _, _ in joints],
            "present_rad": [round(from_q16(x), 5) for _, x, _, _ in joints],
            "osc": [round(from_q16(o), 5) for _, _, o, _ in joints],
            "load_raw": [ld for _, _, _, ld in joints],
        }
    if p[0] == TELEM_STOP:
        if len(p) < STOP_HEADER.size:
            raise ValueError(f"telemetry stop record of {len(p)} bytes, shorter than 8")
        _, state, reason, servo, ticks = STOP_HEADER.unpack_from(p)
        return {"kind": "stop", "tick": ticks, "state": _state_name(state),
                "stop_reason": robot_port.STOP_REASONS.get(reason, f"reason {reason}"),
                "servo_id": None if servo == 0xFF else servo,
                "text": p[STOP_HEADER.size:].decode("ascii", "replace")}
    if p[0] == TELEM_IMU:
        if len(p) != IMU_RECORD.size:
            raise ValueError(f"telemetry IMU record of {len(p)} bytes, expected {IMU_RECORD.size}")
        _, state, ticks, pitch, roll, pitch_rate, roll_rate, fails, fail_run = \
            IMU_RECORD.unpack(p)
        return {"kind": "imu", "tick": ticks, "state": _state_name(state),
                "pitch_deg": pitch / DEG16, "roll_deg": roll / DEG16,
                "pitch_rate_dps": pitch_rate / DEG16, "roll_rate_dps": roll_rate / DEG16,
                "raw_deg16": [pitch, roll, pitch_rate, roll_rate],
                "imu_fails": fails, "imu_fails_in_a_row": fail_run}
    raise ValueError(f"unknown telemetry record kind {p[0]}")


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


def plot_telemetry(records: list[dict], path: str) -> None:
    """Goal (solid) and present (dashed) positions per joint, and the oscillator outputs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = [r for r in records if r["kind"] == "sample" and r["goal_rad"]]
    if not samples:
        raise ValueError("no telemetry samples with joints to plot")
    t0 = samples[0]["time_us"]
    t = [((r["time_us"] - t0) & 0xFFFFFFFF) / 1e6 for r in samples]
    nj = len(samples[0]["goal_rad"])
    # an IMU record follows its sample: put it at that sample's time
    time_of_tick = {r["tick"]: tt for r, tt in zip(samples, t)}
    imu = [(time_of_tick[r["tick"]], r) for r in records
           if r["kind"] == "imu" and r["tick"] in time_of_tick]
    if imu:
        fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        ti = [x for x, _ in imu]
        ax3.plot(ti, [r["pitch_deg"] for _, r in imu], label="pitch")
        ax3.plot(ti, [r["roll_deg"] for _, r in imu], label="roll")
        ax3.set_ylabel("IMU (deg)")
        ax3.legend(loc="upper right", fontsize="small")
    else:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j in range(nj):
        color = f"C{j % 10}"
        ax1.plot(t, [r["goal_rad"][j] for r in samples], color=color, label=f"joint {j}")
        ax1.plot(t, [r["present_rad"][j] for r in samples], color=color, linestyle="--")
        ax2.plot(t, [r["osc"][j] for r in samples], color=color)
    ax1.set_ylabel("position (rad)\ngoal solid, present dashed")
    ax1.legend(loc="upper right", fontsize="small", ncol=min(nj, 4))
    ax2.set_ylabel("oscillator output\ny_ext - y_flex")
    (ax3 if imu else ax2).set_xlabel("time (s)")
    for r in records:
        if r["kind"] == "stop":
            ax1.set_title(f"stopped at tick {r['tick']}: {r['text'] or r['stop_reason']}")
    fig.tight_layout()
    from nervo.host.atomic import atomic_path

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format=Path(path).suffix[1:].lower() or "png")
    finally:
        plt.close(fig)


def stream_telemetry(robot: robot_port.Robot, *, seconds: float, period_ms: int,
                     emit, clock=time.monotonic) -> list[dict]:
    """Start the stream, hand each record to emit(rec) for `seconds`, stop the stream."""
    client = robot.client
    client.set_telemetry(period_ms)
    records: list[dict] = []
    bad = 0

    def take(payload: bytes) -> None:
        nonlocal bad
        try:
            rec = parse_telemetry(payload)
        except ValueError as exc:
            bad += 1
            if bad == 1:
                robot_port.warn(f"telemetry record skipped: {exc}")
            return
        records.append(rec)
        emit(rec)

    for p in client.telemetry:      # records that came with the reply
        take(p)
    client.telemetry.clear()
    end = clock() + seconds
    try:
        while clock() < end:
            for ev in client.read_frames():
                if isinstance(ev, link.Frame) and ev.cmd == link.Cmd.TELEMETRY_DATA:
                    take(ev.payload)
    except KeyboardInterrupt:
        pass
    finally:
        try:
            client.set_telemetry(0)
        except (link.LinkTimeout, link.RemoteError, link.PortError):
            robot_port.warn("could not stop the telemetry stream; it stops when the board resets")
    for p in client.telemetry:      # records that arrived while the stream was stopped
        take(p)
    client.telemetry.clear()
    return records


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


def add_link_arguments(q) -> None:
    """--port, --baud, --timeout and --json: every command that talks to a board."""
    from nervo.host.cli_args import add_port_argument, float_range, positive_int

    add_port_argument(q)
    q.add_argument("--baud", type=positive_int, default=robot_port.DEFAULT_BAUD,
                   help=f"baud rate (default {robot_port.DEFAULT_BAUD}; USB CDC ignores it)")
    q.add_argument("--timeout", type=float_range(0.0, 60.0, lo_open=True), default=1.0,
                   help="seconds per reply, > 0 (default 1)")


ACTION_HELP = {"info": "the firmware, its gait slots and its state",
               "start": "start the loaded gait", "stop": "stop the gait (servos hold)",
               "estop": "emergency stop: torque off at once",
               "telemetry": "stream samples for --seconds (a table, JSON lines or a plot)"}


def add_parser(subparsers) -> None:
    from nervo.host.cli_args import float_range, int_range, plot_file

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
