"""`nervo servo table|get|set|torque|led|goal|reboot|factory-reset|monitor`: a servo on the bench.

What DYNAMIXEL Wizard 2 does with one servo, from the command line and through dynamixel_sdk:
read the whole control table (names, raw values, units, ranges), read and write items by name,
switch torque and LED, jog the horn, reboot, factory-reset, and watch chosen items live with a
plot of them over time. Every fact about an item (address, size, access, area, range, unit)
comes from host/servo/control_table.py, the table the simulated servos (`nervo sim-bus`) read too,
so every command runs the same against a real servo and against the simulator
(docs/servo_tools.md).

Writes are checked here before they reach the servo, with the servo's own rules (a read-only
item, a value outside its range or outside a limit another item sets, EEPROM locked while the
torque is on), so a mistake gets a message that names the item and the allowed values rather
than the servo's bare error number.
"""
from __future__ import annotations

import difflib
import json
import math
import sys
import time

from nervo.host.servo import control_table as ct
from nervo.host.servo.servo_tools import ServoPort, _open, add_common, parse_ids, warn
from nervo.host.errors import DeviceError, InputError
from nervo.host.cli_args import float_range, int_range

# X series Operating Mode (address 11), e-manual "Operating Mode"
OPERATING_MODES = {0: "current", 1: "velocity", 3: "position", 4: "extended position",
                   5: "current-based position", 16: "PWM"}
POSITION_MODES = (3, 4, 5)
# items whose raw value is better shown as what it codes
_CODED = {"operating_mode": OPERATING_MODES,
          "status_return_level": {0: "ping only", 1: "ping and read", 2: "all"},
          "torque_enable": {0: "off", 1: "on"}, "led": {0: "off", 1: "on"}}
# Items `set` leaves to the actions that check the servo still answers afterwards
_USE_INSTEAD = {"id": "set-id", "baud_rate": "set-baud"}


# ---- items by name -----------------------------------------------------------------------------
def find_item(model: ct.Model, name: str) -> ct.Item:
    """An item by name ("goal_position", "Goal Position", "goal-position"); InputError naming the
    nearest items when the model has none of that name."""
    key = name.strip().lower().replace(" ", "_").replace("-", "_")
    if model.has(key):
        return model.item(key)
    near = difflib.get_close_matches(key, list(model.by_name), n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(near)}?" if near else ""
    raise InputError(f"{model.name} has no item {name!r}{hint} (`nervo servo table` lists them)")


def shown(model: ct.Model, item: ct.Item, raw: int) -> str:
    """raw as the user reads it: in the item's unit, or what the code means."""
    if item.name == "baud_rate":
        bps = model.baud_bps(raw)
        return f"{bps} bit/s" if bps else "not a standard rate"
    if item.name in _CODED:
        return _CODED[item.name].get(raw, "")
    if item.name in ("hardware_error_status", "shutdown", "alarm_led") and raw:
        return f"0x{raw:02x}"
    v = item.in_unit(raw)
    return "" if v is None else f"{v:.6g} {item.unit}"


def item_record(model: ct.Model, item: ct.Item, raw: int, values: dict[str, int]) -> dict:
    """One item as `table --json` and `get --json` print it."""
    rec = {"addr": item.addr, "name": item.name, "size": item.size, "access": item.access,
           "area": item.area, "raw": raw, "value": item.in_unit(raw), "unit": item.unit,
           "shown": shown(model, item, raw)}
    if item.writable:
        rec["min"], rec["max"] = item.bounds(lambda n: values[n])
    return rec


def table_items(model: ct.Model, *, indirect: bool = False) -> list[ct.Item]:
    return [it for it in model.items if indirect or not it.name.startswith("indirect_")]


def read_table(sp: ServoPort, sid: int, model: ct.Model, *, indirect: bool = False) -> list[dict]:
    """Every item of the servo's control table, read in a few Reads, as item_record()s."""
    items = table_items(model, indirect=indirect)
    values = sp.read_items(sid, items)
    for it in items:   # a bound names another item: read it too when it is not listed
        for n in it.bound_items():
            if n not in values:
                values[n] = sp.read_item(sid, model.item(n))
    return [item_record(model, it, values[it.name], values) for it in items]


def check_value(model: ct.Model, item: ct.Item, value: int, read) -> None:
    """error unless the servo would take value for item: writable, in range (a range set by
    other items is read through read(name) -> raw)."""
    if not item.writable:
        raise InputError(f"{item.name} is read-only ({model.name}, address {item.addr}); the "
                       "items you can write are the RW ones of `nervo servo table`")
    lo, hi = item.bounds(read)
    if not lo <= value <= hi:
        named = [b for b in (item.lo, item.hi) if isinstance(b, str)]
        why = f" (set by {' and '.join(b.lstrip('-') for b in named)})" if named else ""
        lo_s, hi_s = shown(model, item, lo), shown(model, item, hi)
        units = f" = {lo_s} .. {hi_s}" if lo_s and hi_s else ""
        raise InputError(f"{item.name} {value} is outside {lo}..{hi}{units}{why}; give a value "
                       "inside that range")


def write_checked(sp: ServoPort, sid: int, model: ct.Model, item: ct.Item, value: int, *,
                  torque_off: bool = False) -> int:
    """Check, write and read back one item; returns the value read back."""
    check_value(model, item, value, lambda n: sp.read_item(sid, model.item(n)))
    if item.area == ct.EEPROM and model.protocol == 2:
        sp.prepare_eeprom_write(sid, torque_off)
    try:
        sp.write_item(sid, item, value)
    except DeviceError as exc:
        if item.name == "torque_enable" and model.has("hardware_error_status"):
            hw = sp.read_item(sid, model.item("hardware_error_status"))
            if hw:
                raise DeviceError(f"{exc}; its Hardware Error Status is 0x{hw:02x}, which keeps the "
                               f"torque off: fix the cause, then `nervo servo reboot --id {sid}`"
                               ) from None
        raise
    return sp.read_item(sid, item)


def parse_int(text: str, what: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise InputError(f"{what} {text!r}: give a whole number (raw register value; 0x.. for "
                       "hex)") from None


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


def position_limits(sp: ServoPort, sid: int, model: ct.Model) -> tuple[int, int]:
    """The goal range the servo's own limits allow; DeviceError when it is not in a position
    mode."""
    if model.protocol == 2:
        mode = sp.read_item(sid, model.item("operating_mode"))
        if mode not in POSITION_MODES:
            raise DeviceError(f"servo {sid} is in operating mode {mode} "
                           f"({OPERATING_MODES.get(mode, 'unknown')}), not a position mode; "
                           f"set it with `nervo servo set --id {sid} operating_mode 3 "
                           "--torque-off`")
        v = sp.read_items(sid, [model.item("min_position_limit"),
                                model.item("max_position_limit")])
        return v["min_position_limit"], v["max_position_limit"]
    v = sp.read_items(sid, [model.item("cw_angle_limit"), model.item("ccw_angle_limit")])
    lo, hi = v["cw_angle_limit"], v["ccw_angle_limit"]
    if lo == 0 and hi == 0:
        raise DeviceError(f"servo {sid} is in wheel mode (both angle limits 0): it takes no goal "
                       "position; set cw_angle_limit and ccw_angle_limit first")
    return lo, hi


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


def _ping_again(sp: ServoPort, sid: int, within_s: float = 3.0):
    """Ping until the servo answers (it takes a moment to restart)."""
    t_end = time.monotonic() + within_s
    while True:
        try:
            return sp.ping(sid)
        except DeviceError:
            if time.monotonic() > t_end:
                raise
            time.sleep(0.05)


def _instruction_done(sp: ServoPort, sid: int, what: str, comm: int, err: int) -> None:
    """DeviceError if the servo refused a Reboot or Factory Reset. A lost status packet is not a
    refusal (the servo may have restarted before it went out): the ping that follows tells."""
    if comm in (sp.sdk.COMM_RX_TIMEOUT, sp.sdk.COMM_RX_CORRUPT):
        return
    msg = sp.result_text(comm, err & 0x7F if sp.protocol == 2 else err)
    if msg:
        raise DeviceError(f"servo {sid}: {what}: {msg}")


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


RESET_KEEP = {"none": 0xFF, "id": 0x01, "id-baud": 0x02}   # e-manual, Protocol 2.0 "Factory Reset"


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


# ---- monitor ----------------------------------------------------------------------------------
DEFAULT_MONITOR = ("present_position", "present_velocity", "present_speed", "present_current",
                   "present_load", "present_temperature", "present_input_voltage",
                   "present_voltage")


def monitor_items(model: ct.Model, fields: str | None) -> list[ct.Item]:
    if fields:
        return [find_item(model, f) for f in fields.split(",") if f.strip()]
    return [model.item(n) for n in DEFAULT_MONITOR if model.has(n)]


def monitor(sp: ServoPort, items_of: dict[int, list[ct.Item]], *, rate_hz: float,
            seconds: float, emit=None, clock=time.monotonic, sleep=time.sleep) -> dict:
    """Read each servo's items every 1/rate_hz s for `seconds`: {"t_s": [...], "values":
    {sid: {name: [value in unit or raw, or None after a failed read]}}, "failed": n}.
    emit(t_s, {sid: {name: raw}}) is called after every sample."""
    period = 1.0 / rate_hz
    out = {"t_s": [], "values": {sid: {it.name: [] for it in its}
                                 for sid, its in items_of.items()}, "failed": 0}
    t0 = clock()
    k = 0
    try:
        while k * period < seconds:
            wait = t0 + k * period - clock()
            if wait > 0:
                sleep(wait)
            t = clock() - t0
            raw_of: dict[int, dict[str, int] | None] = {}
            for sid, its in items_of.items():
                try:
                    raw_of[sid] = sp.read_items(sid, its)
                except DeviceError:
                    raw_of[sid] = None
                    out["failed"] += 1
            out["t_s"].append(t)
            for sid, its in items_of.items():
                for it in its:
                    raw = raw_of[sid][it.name] if raw_of[sid] is not None else None
                    v = None if raw is None else it.in_unit(raw)
                    out["values"][sid][it.name].append(raw if v is None else v)
            if emit:
                emit(t, raw_of)
            # a late sample does not make the next ones crowd in: skip to the next slot
            k = max(k + 1, int((clock() - t0) / period) + 1)
    except KeyboardInterrupt:
        pass
    return out


class MonitorView:
    """What monitor prints: a table redrawn in place on a terminal, else one line a sample;
    with --json one JSON object a servo a sample."""

    def __init__(self, model_of: dict[int, ct.Model], items_of: dict[int, list[ct.Item]], *,
                 as_json: bool, stream=None) -> None:
        self.model_of, self.items_of, self.as_json = model_of, items_of, as_json
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty() and not as_json
        self.drawn = 0

    def _cell(self, sid: int, it: ct.Item, raw: int | None) -> str:
        if raw is None:
            return "-"
        v = it.in_unit(raw)
        return str(raw) if v is None else f"{v:.4g}"

    def __call__(self, t: float, raw_of) -> None:
        w = self.stream
        if self.as_json:
            for sid, raw in raw_of.items():
                rec = {"t_s": round(t, 4), "id": sid}
                for it in self.items_of[sid]:
                    r = None if raw is None else raw[it.name]
                    v = None if r is None else it.in_unit(r)
                    rec[it.name] = r if v is None else round(v, 6)
                w.write(json.dumps(rec) + "\n")
        elif self.tty:
            if self.drawn:
                w.write(f"\x1b[{self.drawn}A")
            lines = [f"t = {t:7.2f} s"]
            for sid, raw in raw_of.items():
                cells = "  ".join(
                    f"{it.name}={self._cell(sid, it, None if raw is None else raw[it.name])}"
                    f"{' ' + it.unit if it.unit else ''}" for it in self.items_of[sid])
                lines.append(f"  servo {sid:>3}: {cells}")
            for ln in lines:
                w.write("\x1b[2K" + ln + "\n")
            self.drawn = len(lines)
        else:
            if not self.drawn:
                cols = ["t_s"] + [f"{sid}.{it.name}" + (f"[{it.unit}]" if it.unit else "")
                                  for sid, its in self.items_of.items() for it in its]
                w.write(" ".join(cols) + "\n")
                self.drawn = 1
            cells = [f"{t:.3f}"] + [self._cell(sid, it, None if raw is None else raw[it.name])
                                    for sid, raw in raw_of.items() for it in self.items_of[sid]]
            w.write(" ".join(cells) + "\n")
        w.flush()


def plot_monitor(rec: dict, items_of: dict[int, list[ct.Item]], path: str, title: str) -> None:
    """One panel an item, one line a servo, over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names: list[ct.Item] = []
    for its in items_of.values():
        for it in its:
            if it.name not in {n.name for n in names}:
                names.append(it)
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 1.8 + 1.6 * len(names)), sharex=True,
                             squeeze=False)
    for ax, it in zip(axes[:, 0], names):
        for sid in items_of:
            ys = rec["values"][sid].get(it.name)
            if ys is not None:
                ax.plot(rec["t_s"], [math.nan if y is None else y for y in ys],
                        label=f"servo {sid}")
        ax.set_ylabel(f"{it.name}\n({it.unit or 'raw'})", fontsize="small")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize="small", ncol=min(len(items_of), 6))
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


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
