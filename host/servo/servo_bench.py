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
from nervo.host.servo.servo_tools import ServoPort
from nervo.host.errors import DeviceError, InputError

# X series Operating Mode (address 11), e-manual "Operating Mode"
OPERATING_MODES = {0: "current", 1: "velocity", 3: "position", 4: "extended position",
                   5: "current-based position", 16: "PWM"}
POSITION_MODES = (3, 4, 5)
# items whose raw value is better shown as what it codes
_CODED = {"operating_mode": OPERATING_MODES,
          "status_return_level": {0: "ping only", 1: "ping and read", 2: "all"},
          "torque_enable": {0: "off", 1: "on"}, "led": {0: "off", 1: "on"}}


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


RESET_KEEP = {"none": 0xFF, "id": 0x01, "id-baud": 0x02}   # e-manual, Protocol 2.0 "Factory Reset"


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
