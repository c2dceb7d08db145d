"""The command side of host/servo/servo_tools.py, for `nervo servo` (host/servo/servo_cli.py):
scan, set-id, set-baud, set-return-delay, calibrate and latency, and the options every
`nervo servo` action shares (docs/servo_tools.md)."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from nervo.host.atomic import write_atomic
from nervo.host.bodies.manifest import ManifestError, load_manifest
from nervo.host.cli_args import (ArgumentTypeError, add_hidden_alias, float_range, int_range,
                                 positive_int)
from nervo.host.errors import DeviceError, InputError, UsageError
from nervo.host.servo.servo_tools import (CENTER_COUNT, COMMON, ScanProgress, ServoPort,
                                          baud_register_value, check_latency_timer, parse_ids,
                                          scan, scan_until)


def _ids(text: str) -> range | tuple[int, ...]:
    """argparse type of scan's --ids: parse_ids's text, as a range when it is one."""
    try:
        got = parse_ids(text)
    except InputError as exc:
        raise ArgumentTypeError(str(exc)) from None
    return range(got[0], got[-1] + 1) if got == tuple(range(got[0], got[-1] + 1)) else got


def _latency_for(args) -> float:
    if args.latency_ms is not None:
        return args.latency_ms
    ms, _ = check_latency_timer(args.port)
    return float(ms) if ms is not None else 16.0


def warn(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr)


def cmd_scan(args) -> int:
    protocols = (args.protocol,) if args.protocol else (2, 1)
    bauds = {p: tuple(args.baud) for p in protocols} if args.baud else None
    _, latency_warning = check_latency_timer(args.port)
    if latency_warning:
        warn(latency_warning)
    if args.expect is not None and args.expect < 1:
        raise InputError(f"--expect {args.expect}: give the number of servos you expect (1 or more)")
    ids = args.ids if args.ids else range(0, 253)
    progress = None if args.quiet else ScanProgress()
    t0 = time.monotonic()
    try:
        found = scan(args.port, protocols=protocols, bauds=bauds, ids=ids,
                     latency_ms=_latency_for(args), progress=progress,
                     done=scan_until(args.expect, ids if args.ids else None))
    finally:
        if progress:
            progress.close()
    if progress:
        print(f"scan: {len(found)} found in {time.monotonic() - t0:.1f} s", file=sys.stderr)
    if args.json:
        print(json.dumps([{**f.__dict__, "model": f.model} for f in found], indent=2))
    elif not found:
        print(f"no servo answered on {args.port} (protocols {', '.join(map(str, protocols))}; "
              "check power, the data cable and the TTL/RS-485 adapter)")
    else:
        print(f"{'protocol':>8} {'baud':>8} {'id':>4}  {'model':<14} firmware")
        for f in found:
            fw = "?" if f.firmware is None else str(f.firmware)
            print(f"{f.protocol:>7}.0 {f.baud:>8} {f.id:>4}  {f.model:<14} {fw}")
    if not found:
        return 1
    if args.expect is not None and len(found) < args.expect:
        warn(f"found {len(found)} of the {args.expect} servos expected")
        return 1
    return 0


def _open(args) -> ServoPort:
    return ServoPort(args.port, args.baud, args.protocol or 2, latency_ms=_latency_for(args))


def cmd_set_id(args) -> int:
    if not 0 <= args.new_id <= (252 if (args.protocol or 2) == 2 else 253):
        raise InputError(f"--new-id {args.new_id}: IDs are 0..252 (2.0) or 0..253 (1.0)")
    with _open(args) as sp:
        sp.ping(args.id)
        try:
            sp.ping(args.new_id)
            raise InputError(f"ID {args.new_id} is already taken on this bus; pick another")
        except DeviceError:     # no servo answers at the new ID: it is free
            pass
        sp.prepare_eeprom_write(args.id, args.torque_off)
        sp.write1(args.id, COMMON[sp.protocol]["id"].addr, args.new_id, "ID")
        sp.ping(args.new_id)
    _report(args, {"id": args.new_id, "previous_id": args.id},
            f"servo {args.id} is now ID {args.new_id}")
    return 0


def cmd_set_baud(args) -> int:
    if args.new_baud is None:
        raise UsageError("servo set-baud needs --new-baud BPS, the rate to move the servo to")
    with _open(args) as sp:
        sp.ping(args.id)
        value = baud_register_value(sp.protocol, args.new_baud)
        sp.prepare_eeprom_write(args.id, args.torque_off)
        sp.write1(args.id, COMMON[sp.protocol]["baud_rate"].addr, value, "Baud Rate")
        sp.set_baud(args.new_baud)
        sp.ping(args.id)
    _report(args, {"id": args.id, "baud": args.new_baud, "register": value},
            f"servo {args.id} now runs at {args.new_baud} bit/s (Baud Rate register = {value})")
    return 0


def cmd_set_return_delay(args) -> int:
    if args.us % 2:
        raise InputError(f"--us {args.us}: Return Delay Time is 0..508 us in steps of 2 us")
    with _open(args) as sp:
        sp.ping(args.id)
        sp.prepare_eeprom_write(args.id, args.torque_off)
        addr = COMMON[sp.protocol]["return_delay_time"].addr
        sp.write1(args.id, addr, args.us // 2, "Return Delay Time")
        got = sp.read(args.id, addr, 1)
    print(f"servo {args.id}: Return Delay Time = {got} ({2 * got} us)")
    return 0


def cmd_latency(args) -> int:
    ms, warn = check_latency_timer(args.port)
    doc = {"port": args.port, "latency_timer_ms": ms, "ok": warn is None, "warning": warn}
    if ms is None and warn is None:
        _report(args, doc, f"{args.port}: not a USB serial port with a latency timer "
                           "(nothing to check)")
        return 0
    if warn:
        if args.json:
            print(json.dumps(doc))
        print(f"warning: {warn}", file=sys.stderr)
        return 1
    _report(args, doc, f"{args.port}: USB latency timer {ms} ms (good)")
    return 0


def cmd_calibrate(args) -> int:
    """Two poses: `--pose zero` (every joint at its manifest zero) records the counts;
    `--pose positive` (every joint moved a little toward its positive angle) records each
    direction. Without --pose it asks for both poses in turn."""
    try:
        man = load_manifest(args.body)
    except ManifestError as exc:
        raise InputError(str(exc)) from exc
    out = Path(args.out)
    if out.resolve() == Path(man.path).resolve():
        raise InputError(f"--out {out} is the shipped manifest; write the calibrated copy elsewhere")
    raw = json.loads(out.read_text()) if (args.pose == "positive" and out.is_file()) \
        else json.loads(Path(man.path).read_text())
    proto = args.protocol or 2
    present = COMMON[proto]["present_position"]
    poses = [args.pose] if args.pose else ["zero", "positive"]
    with _open(args) as sp:
        for pose in poses:
            if not args.pose:
                what = ("at its zero angle (the manifest's 0 rad)" if pose == "zero" else
                        "a little toward its positive angle")
                input(f"Put every joint {what} by hand, torque off, then press Enter: ")
            counts = {}
            for name, sid in zip(man.joint_names, man.servo_ids):
                counts[name] = sp.read_item(sid, present)
            cal = raw.setdefault("servo_calibration", {"protocol": proto, "joints": {}})
            joints = cal.setdefault("joints", {})
            for name, sid in zip(man.joint_names, man.servo_ids):
                j = joints.setdefault(name, {"servo_id": sid})
                if pose == "zero":
                    j["zero_count"] = counts[name]
                    j["zero_offset_counts"] = counts[name] - CENTER_COUNT[proto]
                else:
                    if "zero_count" not in j:
                        raise InputError(f"{out}: no zero pose recorded for {name}; run "
                                       "--pose zero first")
                    delta = counts[name] - j["zero_count"]
                    if abs(delta) < args.min_counts:
                        raise DeviceError(f"joint {name} (servo {sid}) moved {delta} counts between "
                                       f"the poses; move it at least {args.min_counts} counts")
                    j["direction"] = 1 if delta > 0 else -1
    # the copy lives elsewhere: point its MJCF at the body's file
    raw["mjcf"] = str(man.mjcf_path)
    write_atomic(out, json.dumps(raw, indent=2) + "\n")
    joints = raw["servo_calibration"]["joints"]
    _report(args, {"out": str(out), "joints": joints}, f"wrote {out}: " + ", ".join(
        f"{n} zero {j.get('zero_count')} dir {j.get('direction', '?')}"
        for n, j in joints.items()))
    return 0


def _report(args, doc: dict, text: str) -> None:
    """A command's result on stdout: one JSON object with --json, else the sentence."""
    print(json.dumps(doc) if getattr(args, "json", False) else text)


def add_baud(q, help_text: str = "the servo's present baud in bit/s (default 1000000)") -> None:
    """--baud (and its old name --baud-rate, hidden)."""
    q.add_argument("--baud", type=positive_int, default=1_000_000, help=help_text)
    add_hidden_alias(q, "--baud-rate", dest="baud", type=positive_int)


def add_common(q, *, with_id=True, torque_off=True, many_ids=False) -> None:
    """The options every `nervo servo` action shares: the port, protocol, latency, --json, and
    (with_id) the servo's ID (many_ids: a list, parse_ids's text) and present baud."""
    q.add_argument("--port", required=True,
                   help="serial port, e.g. /dev/ttyUSB0 or a sim-bus pty")
    q.add_argument("--protocol", type=int, choices=(1, 2), default=None,
                   help="1 or 2 (scan: both by default; others: 2)")
    q.add_argument("--latency-ms", type=float_range(0.0, 1000.0, lo_open=True), default=None,
                   help="USB latency used in reply timeouts (default: the port's latency "
                        "timer, else 16 as dynamixel_sdk)")
    if not any("--json" in a.option_strings for a in q._actions):
        q.add_argument("--json", action="store_true", help="print the result as JSON")
    if with_id:
        if many_ids:
            q.add_argument("--id", required=True, help="servo IDs, e.g. 1 or 1,2,3 or 1-4")
        else:
            q.add_argument("--id", type=int_range(0, 253), required=True,
                           help="the servo's present ID")
        add_baud(q)
        if torque_off:
            q.add_argument("--torque-off", action="store_true",
                           help="switch torque off first if needed (EEPROM is locked while on)")
