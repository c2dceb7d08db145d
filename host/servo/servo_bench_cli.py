"""The command side of host/servo/servo_bench.py, for `nervo servo` (host/servo/servo_cli.py):
table, get, set, torque, led, goal, reboot, factory-reset and monitor (docs/servo_tools.md)."""
from __future__ import annotations

import json
import math
import sys
import time

from nervo.host.cli_args import float_range, int_range
from nervo.host.errors import DeviceError, InputError
from nervo.host.servo import control_table as ct
from nervo.host.servo.servo_bench import (RESET_KEEP, MonitorView, _instruction_done, _ping_again,
                                          find_item, monitor, monitor_items, parse_int,
                                          plot_monitor, position_limits, read_table, shown,
                                          write_checked)
from nervo.host.servo.servo_tools import ServoPort, parse_ids
from nervo.host.servo.servo_tools_cli import _open, add_common, warn

# Items `set` leaves to the actions that check the servo still answers afterwards
_USE_INSTEAD = {"id": "set-id", "baud_rate": "set-baud"}


# ---- actions ----------------------------------------------------------------------------------
def _header(sp: ServoPort, sid: int, model: ct.Model, fw: int | None) -> dict:
    return {"id": sid, "model": model.name, "model_number": model.model_number,
            "firmware": fw, "protocol": sp.protocol, "baud": sp.baud}


def cmd_table(args) -> int:
    with _open(args) as sp:
        model = sp.model_of(args.id)
        fw = sp.read_item(args.id, model.item("firmware_version"))
        rows = read_table(sp, args.id, model, indirect=args.all)
        head = _header(sp, args.id, model, fw)
    if args.json:
        print(json.dumps({**head, "items": rows}, indent=2))
        return 0
    print(f"servo {args.id}: {model.name} (model {model.model_number}, firmware {fw}), "
          f"Protocol {sp.protocol}.0 at {sp.baud} bit/s")
    print(f"{'addr':>4}  {'name':<24} {'size':>4} {'access':<6} {'area':<6} {'raw':>11}  "
          f"{'value':<22} range")
    for r in rows:
        rng = f"{r['min']}..{r['max']}" if "min" in r else ""
        print(f"{r['addr']:>4}  {r['name']:<24} {r['size']:>4} {r['access']:<6} {r['area']:<6} "
              f"{r['raw']:>11}  {r['shown']:<22} {rng}".rstrip())
    return 0


def cmd_get(args) -> int:
    with _open(args) as sp:
        model = sp.model_of(args.id)
        items = [find_item(model, n) for n in args.items]
        values = sp.read_items(args.id, items)
    if args.json:
        print(json.dumps({it.name: {"raw": values[it.name], "value": it.in_unit(values[it.name]),
                                    "unit": it.unit} for it in items}, indent=2))
        return 0
    for it in items:
        s = shown(model, it, values[it.name])
        print(f"{it.name} = {values[it.name]}" + (f" ({s})" if s else ""))
    return 0


def cmd_set(args) -> int:
    with _open(args) as sp:
        model = sp.model_of(args.id)
        item = find_item(model, args.item)
        if item.name in _USE_INSTEAD:
            raise InputError(f"use `nervo servo {_USE_INSTEAD[item.name]}` to change {item.name}: "
                           "it checks the servo answers at the new value")
        value = parse_int(args.value, item.name)
        before = sp.read_item(args.id, item)
        got = write_checked(sp, args.id, model, item, value, torque_off=args.torque_off)
    s = shown(model, item, got)
    print(f"servo {args.id}: {item.name} = {got}" + (f" ({s})" if s else "")
          + f", was {before}")
    return 0


def _on_off(args, name: str) -> int:
    value = {"on": 1, "off": 0}[args.state]
    with _open(args) as sp:
        model = sp.model_of(args.id)
        got = write_checked(sp, args.id, model, model.item(name), value)
    print(f"servo {args.id}: {name} {'on' if got else 'off'}")
    return 0


def cmd_torque(args) -> int:
    return _on_off(args, "torque_enable")


def cmd_led(args) -> int:
    return _on_off(args, "led")


def goal_ticks(args, item: ct.Item, present: int) -> int:
    """The goal in ticks from --ticks, --deg, --by-ticks or --by-deg."""
    if args.ticks is not None:
        return args.ticks
    if args.by_ticks is not None:
        return present + args.by_ticks
    if args.deg is not None:
        return int(round(args.deg / item.scale))
    return present + int(round(args.by_deg / item.scale))


def cmd_goal(args) -> int:
    with _open(args) as sp:
        sid = args.id
        model = sp.model_of(sid)
        goal = model.item("goal_position")
        present_item = model.item("present_position")
        present = sp.read_item(sid, present_item)
        target = goal_ticks(args, goal, present)
        lo, hi = position_limits(sp, sid, model)
        if not lo <= target <= hi:
            raise InputError(f"goal {target} ticks ({target * goal.scale:.1f} deg) is outside the "
                           f"servo's limits {lo}..{hi} ({lo * goal.scale:.1f}.."
                           f"{hi * goal.scale:.1f} deg); give a goal inside them")
        torque = model.item("torque_enable")
        if args.torque_on:
            write_checked(sp, sid, model, torque, 1)
        elif not sp.read_item(sid, torque):
            warn(f"servo {sid} has its torque off: the goal is stored but the horn does not move "
                 "(give --torque-on, or `nervo servo torque on`)")
        write_checked(sp, sid, model, goal, target)
        reached = None
        if args.wait > 0:
            tol = max(1, math.ceil(args.tolerance_deg / goal.scale))
            t_end = time.monotonic() + args.wait
            while True:
                present = sp.read_item(sid, present_item)
                if abs(present - target) <= tol:
                    reached = True
                    break
                if time.monotonic() > t_end:
                    reached = False
                    break
                time.sleep(0.02)
    line = f"servo {sid}: goal_position = {target} ({target * goal.scale:.2f} deg)"
    if reached is not None:
        line += f", present {present} ({present * goal.scale:.2f} deg)"
    print(line)
    if reached is False:
        raise DeviceError(f"servo {sid} did not reach {target} within {args.wait} s (present "
                       f"{present}): check the torque, the load and the Hardware Error Status")
    return 0


def cmd_reboot(args) -> int:
    with _open(args) as sp:
        sid = args.id
        model = sp.model_of(sid)
        if sp.protocol == 1:
            raise InputError(f"{model.name} (Protocol 1.0) has no Reboot instruction; switch its "
                           "power off and on")
        hw_item = model.item("hardware_error_status")
        hw = sp.read_item(sid, hw_item)
        if sp.read_item(sid, model.item("torque_enable")) and not args.yes:
            raise InputError(f"servo {sid} holds torque, and a reboot lets its joint go limp; "
                           "support the joint and give --yes")
        comm, err = sp.ph.reboot(sp.port, sid)
        _instruction_done(sp, sid, "reboot", comm, err)
        _ping_again(sp, sid)
        hw_after = sp.read_item(sid, hw_item)
    print(f"servo {sid} rebooted: Hardware Error Status 0x{hw:02x} -> 0x{hw_after:02x}, "
          "torque off")
    return 0


def cmd_factory_reset(args) -> int:
    if not args.yes:
        raise InputError("factory reset sets every EEPROM item (limits, modes, offsets, and with "
                       "--keep none the ID and baud) back to its initial value; give --yes")
    with _open(args) as sp:
        sid = args.id
        model = sp.model_of(sid)
        if sp.protocol == 1 and args.keep != "none":
            raise InputError(f"{model.name}'s Factory Reset (Protocol 1.0) resets the ID and baud "
                           "too; give --keep none")
        keep_id = args.keep in ("id", "id-baud")
        keep_baud = args.keep == "id-baud"
        new_id = sid if keep_id else model.item("id").default
        new_baud = sp.baud if keep_baud else model.baud_bps(model.item("baud_rate").default)
        if new_id != sid and new_baud == sp.baud:
            try:
                sp.ping(new_id)
            except DeviceError:
                pass
            else:
                fix = " or give --keep id" if model.protocol == 2 else ""
                raise InputError(f"ID {new_id} is taken on this bus: after the reset servo {sid} "
                               f"would answer as ID {new_id} too; disconnect the other "
                               f"servo{fix}")
        if model.protocol == 2:
            sp.prepare_eeprom_write(sid, args.torque_off)
            comm, err = sp.ph.factoryReset(sp.port, sid, RESET_KEEP[args.keep])
        else:
            comm, err = sp.ph.factoryReset(sp.port, sid)
        _instruction_done(sp, sid, "factory reset", comm, err)
        sp.set_baud(new_baud)
        _ping_again(sp, new_id)
    print(f"servo {sid} reset to its factory values: now ID {new_id} at {new_baud} bit/s "
          f"(Protocol {sp.protocol}.0)")
    return 0


def cmd_monitor(args) -> int:
    if not 0 < args.rate_hz <= 1000:
        raise InputError(f"--rate-hz {args.rate_hz}: give a rate above 0 and at most 1000 Hz")
    if not args.seconds > 0:
        raise InputError(f"--seconds {args.seconds}: give a duration above 0")
    ids = parse_ids(args.id, "--id")
    with _open(args) as sp:
        model_of = {sid: sp.model_of(sid) for sid in ids}
        items_of = {sid: monitor_items(m, args.fields) for sid, m in model_of.items()}
        view = MonitorView(model_of, items_of, as_json=args.json)
        rec = monitor(sp, items_of, rate_hz=args.rate_hz, seconds=args.seconds, emit=view)
    n = len(rec["t_s"])
    span = rec["t_s"][-1] - rec["t_s"][0] if n > 1 else 0.0
    got_hz = (n - 1) / span if span > 0 else 0.0
    print(f"monitor: {n} samples of {len(ids)} servo(s) in {span:.2f} s: {got_hz:.1f} Hz "
          f"(asked {args.rate_hz:g} Hz), {rec['failed']} failed reads", file=sys.stderr)
    if args.plot:
        plot_monitor(rec, items_of, args.plot,
                     f"nervo servo monitor {args.port}: {args.rate_hz:g} Hz asked, "
                     f"{got_hz:.1f} Hz got")
        print(f"monitor: wrote {args.plot}", file=sys.stderr)
    return 0 if rec["failed"] == 0 else 1


# ---- the parsers --------------------------------------------------------------------------------
def add_parsers(sub) -> None:
    q = sub.add_parser("table", help="read a servo's whole control table",
                       description="Every item of the servo's control table: address, name, "
                                   "size, access, area, raw value, value in its unit, range.")
    add_common(q, torque_off=False)
    q.add_argument("--all", action="store_true", help="include the indirect addresses and data")
    q.set_defaults(func=cmd_table)

    q = sub.add_parser("get", help="read control-table items by name")
    add_common(q, torque_off=False)
    q.add_argument("items", nargs="+", metavar="ITEM", help="item names, e.g. present_position")
    q.set_defaults(func=cmd_get)

    q = sub.add_parser("set", help="write a control-table item by name (range checked)")
    add_common(q)
    q.add_argument("item", metavar="ITEM", help="item name, e.g. profile_velocity")
    q.add_argument("value", metavar="VALUE", help="raw register value (`table` shows units)")
    q.set_defaults(func=cmd_set)

    for name, fn, what in (("torque", cmd_torque, "torque"), ("led", cmd_led, "LED")):
        q = sub.add_parser(name, help=f"switch a servo's {what} on or off")
        add_common(q, torque_off=False)
        q.add_argument("state", choices=("on", "off"))
        q.set_defaults(func=fn)

    q = sub.add_parser("goal", help="jog a servo: a goal position inside its limits",
                       description="Write Goal Position, in degrees (the unit `table` shows, "
                                   "raw x 360/4096 on X series, x 300/1024 on the AX-12A) or "
                                   "ticks, absolute or relative to the present position. "
                                   "Refused outside the servo's position limits.")
    add_common(q, torque_off=False)
    g = q.add_mutually_exclusive_group(required=True)
    g.add_argument("--deg", type=float_range(-3600.0, 3600.0), help="absolute goal in degrees")
    g.add_argument("--ticks", type=int_range(-(1 << 31), (1 << 31) - 1), help="absolute goal in ticks")
    g.add_argument("--by-deg", type=float_range(-3600.0, 3600.0), help="move this many degrees from where it is")
    g.add_argument("--by-ticks", type=int_range(-(1 << 31), (1 << 31) - 1), help="move this many ticks from where it is")
    q.add_argument("--torque-on", action="store_true", help="switch the torque on first")
    q.add_argument("--wait", type=float_range(0.0, 3600.0), default=0.0,
                   help="wait up to this many seconds for the horn to arrive (default: no wait)")
    q.add_argument("--tolerance-deg", type=float_range(0.0, 360.0, lo_open=True), default=1.0,
                   help="arrived when this close (default 1 degree)")
    q.set_defaults(func=cmd_goal)

    q = sub.add_parser("reboot", help="restart a servo (Protocol 2.0); clears hardware errors")
    add_common(q, torque_off=False)
    q.add_argument("--yes", action="store_true",
                   help="reboot even if it holds torque (its joint goes limp)")
    q.set_defaults(func=cmd_reboot)

    q = sub.add_parser("factory-reset", help="reset a servo's EEPROM to factory values",
                       description="Factory Reset: every EEPROM item back to its initial value. "
                                   "Needs --yes. Protocol 2.0 can keep the ID, or the ID and "
                                   "baud (the default); the AX-12A resets both (--keep none).")
    add_common(q)
    q.add_argument("--keep", choices=tuple(RESET_KEEP), default="id-baud",
                   help="what survives the reset (default id-baud)")
    q.add_argument("--yes", action="store_true", help="yes, reset it")
    q.set_defaults(func=cmd_factory_reset)

    q = sub.add_parser("monitor", help="watch items of servos live, and plot them",
                       description="Read the chosen items of each servo at --rate-hz for "
                                   "--seconds (Ctrl-C ends it early): a live table on a "
                                   "terminal, one line a sample otherwise, JSON lines with "
                                   "--json; --plot draws them over time.")
    add_common(q, torque_off=False, many_ids=True)
    q.set_defaults(func=cmd_monitor)
    q.add_argument("--fields", default=None,
                   help="comma-separated items (default: present position, velocity, "
                        "current or load, temperature, voltage)")
    q.add_argument("--rate-hz", type=float_range(0.0, 1000.0, lo_open=True), default=10.0, help="samples a second (default 10)")
    q.add_argument("--seconds", type=float_range(0.0, 86400.0, lo_open=True), default=10.0, help="how long (default 10)")
    q.add_argument("--plot", default=None, metavar="FILE", help="write a plot (PNG, SVG, PDF)")
