"""`nervo servo-map get|set --port PORT [--from-manifest BODY | --file map.json] [--json]`.

Reads or writes the servo map stored on a board (the codec: host/servo/servo_map.py,
docs/servo_map.md). `set --from-manifest BODY` derives a map from bodies/BODY/manifest.json;
`--file map.json` gives a map in the JSON that `get --json` prints, or, with --from-manifest,
overrides any of the derived fields.

This is a top-level command, not `nervo robot servo-map`: host/robot/robot_cli.py takes a fixed
list of actions and has no hook for sub-commands.
"""
from __future__ import annotations

import json
from dataclasses import replace

from nervo.host.robot import link, robot_port
from nervo.host.cli_args import add_link_arguments
from nervo.host.errors import DeviceError, InputError, UsageError
from nervo.host.bodies.manifest import ManifestError
from nervo.host.servo.servo_map import (MODELS, ServoMap, ServoMapError, check_within_manifest,
                                  from_dict, from_manifest, load_body, read_json)


def _print_map(m: ServoMap) -> None:
    print(f"stop mode {m.stop_mode}, max joint speed {m.max_speed_rad_s:g} rad/s, soft start "
          f"{m.soft_start_speed_rad_s:g} rad/s, bus fail limit {m.bus_fail_limit}, watchdog "
          f"{m.watchdog_ms} ms, return delay {m.return_delay_us} us")
    print(f"{'joint':>5s} {'name':>10s} {'id':>3s} {'dir':>3s} {'model':>11s} {'proto':>5s} "
          f"{'baud':>8s} {'zero':>6s} {'min':>6s} {'max':>6s}")
    for k, j in enumerate(m.joints):
        model = MODELS[j.model].name if j.model in MODELS else str(j.model)
        print(f"{k:>5d} {j.name or '-':>10s} {j.servo_id:>3d} {j.direction:>+3d} {model:>11s} "
              f"{j.protocol:>5d} {j.baud_bps:>8d} {j.zero_ticks:>6d} {j.min_ticks:>6d} "
              f"{j.max_ticks:>6d}")


def build_map(args) -> ServoMap:
    """The map `set` sends, from --from-manifest and/or --file."""

    if not args.from_manifest and not args.file:
        raise UsageError("servo-map set needs --from-manifest BODY or --file map.json (or both: "
                         "the file then overrides the derived fields)")
    overrides = read_json(args.file) if args.file else None
    try:
        if args.from_manifest:
            try:
                manifest, servo_fields = load_body(args.from_manifest)
            except (ManifestError, OSError) as exc:
                raise InputError(f"--from-manifest {args.from_manifest}: {exc}") from None
            if servo_fields is not None:
                # a servo body's manifest names every joint's servo: take it as written,
                # then let the file override it
                m = from_manifest(manifest, servo_fields)
                m = from_dict(overrides, m, args.file) if overrides else m
            else:
                m = from_manifest(manifest, overrides)
            m.check()
            check_within_manifest(m, manifest)
            return m
        m = from_dict(overrides, None, args.file)
        m.check()
        return m
    except ServoMapError as exc:
        raise InputError(f"servo map refused before sending: {exc}") from None


def cmd_servo_map(args) -> int:

    new = build_map(args) if args.action == "set" else None
    robot = robot_port.connect(args.port, args.baud, timeout_s=args.timeout)
    try:
        try:
            if new is not None:
                payload = new.pack()
                robot.client.servo_map_set(payload)
                back = robot.client.servo_map_get()
                if back != payload:
                    raise DeviceError("the firmware stored a different servo map than was sent "
                                   "(SERVO_MAP_GET differs): run the command again")
            else:
                back = robot.client.servo_map_get()
        except link.RemoteError as exc:
            if exc.code == link.Err.STATE and args.action == "get":
                raise DeviceError("no servo map on the board yet: set one with nervo servo-map set "
                               f"--port {args.port} --from-manifest BODY") from None
            raise DeviceError(robot_port.remote_error_text(exc)) from None
        except (link.LinkTimeout, link.PortError) as exc:
            raise DeviceError(robot_port.link_failure(
                exc, args.port, args.baud, "SERVO_MAP_SET" if new else "SERVO_MAP_GET")) from None
        try:
            got = ServoMap.unpack(back)
        except ServoMapError as exc:
            raise DeviceError(f"the firmware's servo map cannot be read by this nervo: {exc}") from None
        if new is not None:   # keep the manifest's joint names for the printout
            got = replace(got, joints=[replace(g, name=n.name)
                                       for g, n in zip(got.joints, new.joints)])
        if args.json:
            print(json.dumps(got.to_dict()))
        else:
            if new is not None:
                print(f"servo map set on {args.port}:")
            _print_map(got)
        return 0
    finally:
        robot.close()


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "servo-map", help="read or write the robot's servo map (which servo drives each joint)",
        description="Read (get) or write (set) the servo map stored on a board running Nervo "
                    "firmware. START is refused until a map is set. set derives the map from a "
                    "body's manifest (--from-manifest) and/or reads it from a JSON file "
                    "(--file, the format get --json prints). docs/servo_map.md.")
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    for action, text in (("get", "read the stored map"),
                         ("set", "write a map from a manifest and/or a JSON file")):
        q = sub.add_parser(action, help=text, description=f"nervo servo-map {action}: {text}.")
        add_link_arguments(q)
        q.add_argument("--json", action="store_true",
                       help="print the stored map as one JSON object")
        if action == "set":
            src = q.add_argument_group("where the map comes from")
            src.add_argument("--from-manifest", metavar="BODY", default=None,
                             help="derive it from bodies/BODY/manifest.json (or a manifest path)")
            src.add_argument("--file", metavar="MAP.json", default=None,
                             help="a map in JSON; with --from-manifest, fields that override it")
        else:
            q.set_defaults(from_manifest=None, file=None)
        q.set_defaults(func=cmd_servo_map, action=action)

