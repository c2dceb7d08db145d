"""`nervo servo ...`: bring-up tools for DYNAMIXEL servos, through dynamixel_sdk.

  scan              try every baud and both protocols; list ID, model and firmware
  set-id            change a servo's ID
  set-baud          change a servo's baud (then check it answers at the new one)
  set-return-delay  change Return Delay Time (2 us units on the wire; given here in us)
  calibrate         record each joint's zero count and direction into a copy of a manifest
  latency           check the USB serial latency timer (Linux), which makes sync reads time out

They run the same against real servos and against `nervo sim-bus` (docs/sim_bus.md).
EEPROM items (ID, baud, return delay) cannot be written while torque is on (X series, e-manual
"Control Table"); the tools refuse rather than switch a robot's torque off, unless --torque-off.
"""
from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from nervo.host.atomic import write_atomic
from nervo.host.cli import CliError

# Bauds a PC serial port (and dynamixel_sdk's PortHandler) can be set to.
# 2.0 (X series Baud Rate values 0..6) and 1.0 (AX-12A: 2 Mbit/s / (value + 1), the rates a PC
# port reaches within 3 %).
# 9600 (X value 0) is left out of the default 2.0 scan: its broadcast ping alone takes 4.5 s.
SCAN_BAUDS = {2: (57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000),
              1: (1_000_000, 500_000, 115200, 57600, 19200, 9600)}
X_BAUD_VALUES = {9600: 0, 57600: 1, 115200: 2, 1_000_000: 3, 2_000_000: 4, 3_000_000: 5,
                 4_000_000: 6, 4_500_000: 7}

# Addresses shared by a protocol's servo families (e-manual control tables): X series for 2.0,
# AX/MX(1.0) for 1.0. sim/dxl_control_table.py holds the full tables; the tools need only these.
ADDR = {
    2: {"model": 0, "firmware": 6, "id": 7, "baud": 8, "return_delay": 9, "drive_mode": 10,
        "torque": 64, "present_position": 132, "present_position_size": 4},
    1: {"model": 0, "firmware": 2, "id": 3, "baud": 4, "return_delay": 5, "torque": 24,
        "present_position": 36, "present_position_size": 2},
}
MODEL_NAMES = {1200: "XL330-M288-T", 1060: "XL430-W250-T", 1020: "XM430-W350", 12: "AX-12A",
               18: "AX-18A", 300: "AX-12W", 29: "MX-28", 1190: "XL330-M077-T", 1090: "2XL430-W250"}
CENTER_COUNT = {2: 2048, 1: 512}

SYSFS_USB_SERIAL = "/sys/bus/usb-serial/devices"


@dataclass
class Found:
    protocol: int
    baud: int
    id: int
    model_number: int
    firmware: int | None

    @property
    def model(self) -> str:
        return MODEL_NAMES.get(self.model_number, f"model {self.model_number}")


def _sdk():
    try:
        import dynamixel_sdk
    except ImportError as exc:  # pragma: no cover - installed with nervo
        raise CliError("dynamixel_sdk is missing: pip install dynamixel-sdk") from exc
    return dynamixel_sdk


def latency_timer_path(port: str, sysfs: str = SYSFS_USB_SERIAL) -> Path | None:
    """The latency_timer file of a USB serial port (FTDI, as in the U2D2), or None."""
    name = os.path.basename(os.path.realpath(port))
    p = Path(sysfs) / name / "latency_timer"
    return p if p.is_file() else None


def check_latency_timer(port: str, sysfs: str = SYSFS_USB_SERIAL) -> tuple[int | None, str | None]:
    """(latency_ms or None, a warning or None). FTDI adapters wait up to latency_timer ms
    (16 by default) before passing received bytes to the PC; a Sync Read then costs that much
    per call, and dynamixel_sdk's timeouts assume it (FIELD_NOTES)."""
    p = latency_timer_path(port, sysfs)
    if p is None:
        return None, None
    try:
        ms = int(p.read_text().strip())
    except (OSError, ValueError):
        return None, f"cannot read {p}"
    if ms > 1:
        return ms, (f"{port}: USB latency timer is {ms} ms, so every reply waits up to {ms} ms; "
                    f"set it to 1 ms with: echo 1 | sudo tee {p}  (or a udev rule: "
                    'ACTION=="add", SUBSYSTEM=="usb-serial", DRIVER=="ftdi_sio", '
                    'ATTR{latency_timer}="1")')
    return ms, None


class ServoPort:
    """dynamixel_sdk's PortHandler whose reply timeout uses the port's real latency.

    The SDK budgets 2 x 16 ms of USB latency + 2 ms for every reply; on a port whose latency
    timer is 1 ms (or a pty) that makes a scan of 254 IDs take 9 s a baud. latency_ms replaces
    the 16 (the SDK's LATENCY_TIMER) in that sum.
    """

    def __init__(self, path: str, baud: int, protocol: int, *, latency_ms: float = 16.0) -> None:
        sdk = _sdk()
        lat = float(latency_ms)

        class _Port(sdk.PortHandler):
            def setPacketTimeout(self, packet_length):  # noqa: N802 - SDK API
                self.packet_start_time = self.getCurrentTime()
                self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * lat + 2.0

        self.path = path
        self.protocol = protocol
        self.port = _Port(path)
        self.ph = sdk.PacketHandler(float(protocol))
        self.sdk = sdk
        try:
            ok = self.port.openPort()
        except Exception as exc:  # pyserial raises SerialException / OSError
            from nervo.host.robot_port import port_open_error

            raise CliError(port_open_error(path, exc)) from exc
        if not ok:
            raise CliError(f"cannot open {path}")
        self.set_baud(baud)
        self.port.clearPort()   # a late reply from an earlier session must not be read as ours

    # A reply cut or late on the line (a busy PC, a USB-serial adapter's latency) is worth one
    # more try: reads and writes of a control-table byte are idempotent.
    _RETRIES = 2

    def _txrx(self, fn, *args):
        out = fn(self.port, *args)
        comm = out[-2]
        for _ in range(self._RETRIES):
            if comm not in (self.sdk.COMM_RX_CORRUPT, self.sdk.COMM_RX_TIMEOUT):
                break
            self.port.clearPort()
            out = fn(self.port, *args)
            comm = out[-2]
        return out

    def set_baud(self, baud: int) -> None:
        if not self.port.setBaudRate(baud):
            raise CliError(f"{self.path}: {baud} bit/s is not a rate the serial port can be set "
                           "to; use one of 9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000")
        self.baud = baud

    def close(self) -> None:
        self.port.closePort()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def result_text(self, comm: int, err: int = 0) -> str | None:
        if comm != self.sdk.COMM_SUCCESS:
            return self.ph.getTxRxResult(comm)
        if err:
            return self.ph.getRxPacketError(err)
        return None

    def ping(self, sid: int) -> tuple[int, int | None]:
        """(model_number, firmware) or raises CliError."""
        model, comm, err = self.ph.ping(self.port, sid)
        if comm != self.sdk.COMM_SUCCESS:
            raise CliError(f"no servo {sid} answers at {self.baud} bit/s, Protocol "
                           f"{self.protocol}.0 ({self.ph.getTxRxResult(comm)}); run "
                           f"`nervo servo scan --port {self.path}`")
        fw, comm, err = self.ph.read1ByteTxRx(self.port, sid, ADDR[self.protocol]["firmware"])
        return model, (fw if comm == self.sdk.COMM_SUCCESS else None)

    def read(self, sid: int, addr: int, size: int) -> int:
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx, 4: self.ph.read4ByteTxRx}[size]
        value, comm, err = self._txrx(fn, sid, addr)
        msg = self.result_text(comm, err & 0x7F if self.protocol == 2 else err)
        if msg:
            raise CliError(f"servo {sid}: reading address {addr}: {msg}")
        if size == 4 and value >= 1 << 31:
            value -= 1 << 32
        return value

    def write1(self, sid: int, addr: int, value: int, what: str) -> None:
        comm, err = self._txrx(self.ph.write1ByteTxRx, sid, addr, value)
        if self.protocol == 2:
            err &= 0x7F   # the alert bit reports a hardware error, not a refusal
        msg = self.result_text(comm, err)
        if msg:
            hint = ""
            if self.protocol == 2 and err == 7:
                hint = " (EEPROM is locked while torque is on: give --torque-off)"
            raise CliError(f"servo {sid}: writing {what} = {value}: {msg}{hint}")

    def prepare_eeprom_write(self, sid: int, torque_off: bool) -> None:
        a = ADDR[self.protocol]
        if self.read(sid, a["torque"], 1):
            if not torque_off:
                raise CliError(f"servo {sid} has torque on, and its EEPROM (ID, baud, return "
                               "delay) is locked while it is; give --torque-off to switch it off "
                               "first (the joint goes limp)")
            self.write1(sid, a["torque"], 0, "Torque Enable")


def scan(path: str, *, protocols=(2, 1), bauds: dict[int, tuple[int, ...]] | None = None,
         ids=range(0, 253), latency_ms: float = 16.0, progress=None) -> list[Found]:
    """Every servo that answers, at every baud of every protocol."""
    found: list[Found] = []
    for proto in protocols:
        rates = (bauds or {}).get(proto) or SCAN_BAUDS[proto]
        with ServoPort(path, rates[0], proto, latency_ms=latency_ms) as sp:
            for baud in rates:
                sp.set_baud(baud)
                if progress:
                    progress(proto, baud)
                if proto == 2:
                    # one broadcast Ping: every servo answers in turn (e-manual, Protocol 2.0)
                    data, comm = sp.ph.broadcastPing(sp.port)
                    for sid in sorted(data):
                        if sid in ids:
                            model, fw = data[sid]
                            found.append(Found(2, baud, sid, model, fw))
                    continue
                for sid in ids:   # 1.0 has no broadcast ping: one ID at a time
                    if sid > 253:
                        continue
                    model, comm, err = sp.ph.ping(sp.port, sid)
                    if comm == sp.sdk.COMM_SUCCESS:
                        fw, comm2, _ = sp.ph.read1ByteTxRx(sp.port, sid, ADDR[1]["firmware"])
                        found.append(Found(1, baud, sid, model,
                                           fw if comm2 == sp.sdk.COMM_SUCCESS else None))
    return found


def _ids(text: str) -> range:
    """argparse type of --ids: an ID or a range A-B."""
    from nervo.host.cli_args import ArgumentTypeError

    try:
        if "-" in text:
            a, b = (int(x) for x in text.split("-", 1))
        else:
            a = b = int(text)
    except ValueError:
        raise ArgumentTypeError(f"{text!r}: give an ID or a range such as 0-252") from None
    if not 0 <= a <= b <= 253:
        raise ArgumentTypeError(f"{text!r}: IDs are 0..252 (Protocol 2.0) or 0..253 (1.0)")
    return range(a, b + 1)


def _latency_for(args) -> float:
    if args.latency_ms is not None:
        return args.latency_ms
    ms, _ = check_latency_timer(args.port)
    return float(ms) if ms is not None else 16.0


def cmd_scan(args) -> int:
    protocols = (args.protocol,) if args.protocol else (2, 1)
    bauds = {p: tuple(args.baud) for p in protocols} if args.baud else None
    _, warn = check_latency_timer(args.port)
    if warn:
        print(f"warning: {warn}", file=sys.stderr)
    found = scan(args.port, protocols=protocols, bauds=bauds, ids=args.ids,
                 latency_ms=_latency_for(args))
    if args.json:
        print(json.dumps([{**f.__dict__, "model": f.model} for f in found], indent=2))
        return 0 if found else 1
    if not found:
        print(f"no servo answered on {args.port} (protocols {', '.join(map(str, protocols))}; "
              "check power, the data cable and the TTL/RS-485 adapter)")
        return 1
    print(f"{'protocol':>8} {'baud':>8} {'id':>4}  {'model':<14} firmware")
    for f in found:
        fw = "?" if f.firmware is None else str(f.firmware)
        print(f"{f.protocol:>7}.0 {f.baud:>8} {f.id:>4}  {f.model:<14} {fw}")
    return 0


def _open(args) -> ServoPort:
    return ServoPort(args.port, args.baud, args.protocol or 2, latency_ms=_latency_for(args))


def cmd_set_id(args) -> int:
    if not 0 <= args.new_id <= (252 if (args.protocol or 2) == 2 else 253):
        raise CliError(f"--new-id {args.new_id}: IDs are 0..252 (2.0) or 0..253 (1.0)")
    with _open(args) as sp:
        sp.ping(args.id)
        try:
            sp.ping(args.new_id)
            raise CliError(f"ID {args.new_id} is already taken on this bus; pick another")
        except CliError as exc:
            if "already taken" in str(exc):
                raise
        sp.prepare_eeprom_write(args.id, args.torque_off)
        sp.write1(args.id, ADDR[sp.protocol]["id"], args.new_id, "ID")
        sp.ping(args.new_id)
    _report(args, {"id": args.new_id, "previous_id": args.id},
            f"servo {args.id} is now ID {args.new_id}")
    return 0


def baud_register_value(protocol: int, bps: int) -> int:
    if protocol == 2:
        if bps not in X_BAUD_VALUES:
            raise CliError(f"--new-baud {bps}: X-series servos run at "
                           + ", ".join(str(b) for b in X_BAUD_VALUES))
        return X_BAUD_VALUES[bps]
    value = round(2_000_000 / bps) - 1
    if value < 0 or value > 254 or abs(2_000_000 / (value + 1) - bps) > 0.03 * bps:
        raise CliError(f"--new-baud {bps}: an AX-12A runs at 2000000 / (n + 1) bit/s, n = 0..254")
    return value


def cmd_set_baud(args) -> int:
    if args.new_baud is None:
        from nervo.host.errors import UsageError

        raise UsageError("servo set-baud needs --new-baud BPS, the rate to move the servo to")
    with _open(args) as sp:
        sp.ping(args.id)
        value = baud_register_value(sp.protocol, args.new_baud)
        sp.prepare_eeprom_write(args.id, args.torque_off)
        sp.write1(args.id, ADDR[sp.protocol]["baud"], value, "Baud Rate")
        sp.set_baud(args.new_baud)
        sp.ping(args.id)
    _report(args, {"id": args.id, "baud": args.new_baud, "register": value},
            f"servo {args.id} now runs at {args.new_baud} bit/s (Baud Rate register = {value})")
    return 0


def cmd_set_return_delay(args) -> int:
    if args.us % 2:
        raise CliError(f"--us {args.us}: Return Delay Time is 0..508 us in steps of 2 us")
    with _open(args) as sp:
        sp.ping(args.id)
        sp.prepare_eeprom_write(args.id, args.torque_off)
        sp.write1(args.id, ADDR[sp.protocol]["return_delay"], args.us // 2, "Return Delay Time")
        got = sp.read(args.id, ADDR[sp.protocol]["return_delay"], 1)
    _report(args, {"id": args.id, "return_delay_us": 2 * got, "register": got},
            f"servo {args.id}: Return Delay Time = {got} ({2 * got} us)")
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
    from nervo.host.manifest import ManifestError, load_manifest

    try:
        man = load_manifest(args.body)
    except ManifestError as exc:
        raise CliError(str(exc)) from exc
    out = Path(args.out)
    if out.resolve() == Path(man.path).resolve():
        raise CliError(f"--out {out} is the shipped manifest; write the calibrated copy elsewhere")
    raw = json.loads(out.read_text()) if (args.pose == "positive" and out.is_file()) \
        else json.loads(Path(man.path).read_text())
    proto = args.protocol or 2
    a = ADDR[proto]
    poses = [args.pose] if args.pose else ["zero", "positive"]
    with _open(args) as sp:
        for pose in poses:
            if not args.pose:
                what = ("at its zero angle (the manifest's 0 rad)" if pose == "zero" else
                        "a little toward its positive angle")
                input(f"Put every joint {what} by hand, torque off, then press Enter: ")
            counts = {}
            for name, sid in zip(man.joint_names, man.servo_ids):
                counts[name] = sp.read(sid, a["present_position"], a["present_position_size"])
            cal = raw.setdefault("servo_calibration", {"protocol": proto, "joints": {}})
            joints = cal.setdefault("joints", {})
            for name, sid in zip(man.joint_names, man.servo_ids):
                j = joints.setdefault(name, {"servo_id": sid})
                if pose == "zero":
                    j["zero_count"] = counts[name]
                    j["zero_offset_counts"] = counts[name] - CENTER_COUNT[proto]
                else:
                    if "zero_count" not in j:
                        raise CliError(f"{out}: no zero pose recorded for {name}; run "
                                       "--pose zero first")
                    delta = counts[name] - j["zero_count"]
                    if abs(delta) < args.min_counts:
                        raise CliError(f"joint {name} (servo {sid}) moved {delta} counts between "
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


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("servo", help="servo bring-up: scan, set-id, set-baud, calibrate",
                              description=__doc__.split("\n\n")[0])
    from nervo.host.cli_args import (add_hidden_alias, float_range, int_range, output_file,
                                     positive_int)

    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
    sub = p.add_subparsers(dest="servo_cmd", metavar="SERVO_COMMAND", required=True)
    servo_id = int_range(0, 253)

    def baud(q) -> None:
        q.add_argument("--baud", type=positive_int, default=1_000_000,
                       help="the servo's present baud (default 1000000)")
        add_hidden_alias(q, "--baud-rate", dest="baud", type=positive_int)

    def common(q, *, with_id=True):
        q.add_argument("--port", required=True,
                       help="serial port, e.g. /dev/ttyUSB0 or a sim-bus pty")
        q.add_argument("--protocol", type=int, choices=(1, 2), default=None,
                       help="1 or 2 (scan: both by default; others: 2)")
        q.add_argument("--latency-ms", type=float_range(0.0, 1000.0, lo_open=True), default=None,
                       help="USB latency used in reply timeouts (default: the port's latency "
                            "timer, else 16 as dynamixel_sdk)")
        q.add_argument("--json", action="store_true", help="print the result as JSON")
        if with_id:
            q.add_argument("--id", type=servo_id, required=True, help="the servo's present ID")
            baud(q)
            q.add_argument("--torque-off", action="store_true",
                           help="switch torque off first if needed (EEPROM is locked while on)")

    q = sub.add_parser("scan", help="find servos at every baud and both protocols")
    common(q, with_id=False)
    q.add_argument("--baud", type=positive_int, action="append", default=None,
                   help="only this baud (repeatable); default: every standard baud")
    q.add_argument("--ids", default="0-252", type=_ids, help="ID range, e.g. 1-20 (default 0-252)")
    q.set_defaults(func=cmd_scan)

    q = sub.add_parser("set-id", help="change a servo's ID")
    common(q)
    q.add_argument("--new-id", type=servo_id, required=True)
    q.set_defaults(func=cmd_set_id)

    q = sub.add_parser("set-baud", help="change a servo's baud")
    common(q)
    q.add_argument("--new-baud", type=positive_int, default=None,
                   help="new baud in bit/s (required)")
    add_hidden_alias(q, "--to", dest="new_baud", type=positive_int)
    q.set_defaults(func=cmd_set_baud)

    q = sub.add_parser("set-return-delay", help="change a servo's Return Delay Time")
    common(q)
    q.add_argument("--us", type=int_range(0, 508), required=True, help="delay in us (0..508, even)")
    q.set_defaults(func=cmd_set_return_delay)

    q = sub.add_parser("calibrate", help="record zero counts and directions into a manifest copy")
    q.add_argument("body", help="body name or manifest path")
    common(q, with_id=False)
    baud(q)
    q.add_argument("--out", required=True, type=output_file,
                   help="calibrated manifest copy (never the shipped one)")
    q.add_argument("--pose", choices=("zero", "positive"), default=None,
                   help="record one pose non-interactively (default: ask for both)")
    q.add_argument("--min-counts", type=positive_int, default=20,
                   help="least movement between the poses that sets a direction (default 20)")
    q.set_defaults(func=cmd_calibrate)

    q = sub.add_parser("latency", help="check the USB serial latency timer (Linux)")
    q.add_argument("--port", required=True)
    q.add_argument("--json", action="store_true", help="print the result as JSON")
    q.set_defaults(func=cmd_latency)
