"""`nervo servo ...`: bring-up tools for DYNAMIXEL servos, through dynamixel_sdk.

  scan              try every baud and both protocols; list ID, model and firmware
  table             the whole control table of a servo: names, raw values, units, ranges
  get / set         read or write control-table items by name (ranges and access checked)
  torque / led      switch a servo's torque or LED
  goal              jog a servo to a position, in degrees or ticks, inside its limits
  reboot            restart a servo (Protocol 2.0): clears a latched hardware error
  factory-reset     every EEPROM item back to its initial value (needs --yes)
  monitor           a live table of chosen items at a stated rate, and a plot of them
  set-id            change a servo's ID
  set-baud          change a servo's baud (then check it answers at the new one)
  set-return-delay  change Return Delay Time (2 us units on the wire; given here in us)
  calibrate         record each joint's zero count and direction into a copy of a manifest
  latency           check the USB serial latency timer (Linux), which makes sync reads time out

They run the same against real servos and against `nervo sim-bus` (docs/sim_bus.md). The
control-table facts come from host/servo/control_table.py, the table the simulator reads too
(docs/servo_tools.md).
EEPROM items (ID, baud, return delay) cannot be written while torque is on (X series, e-manual
"Control Table"); the tools refuse rather than switch a robot's torque off, unless --torque-off.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from nervo.host.servo import control_table as ct
from nervo.host.servo import dxl_data
from nervo.host.errors import DependencyError, DeviceError, InputError
from nervo.host.robot.robot_port import port_open_error

# Bauds a PC serial port (and dynamixel_sdk's PortHandler) can be set to.
# 2.0 (X series Baud Rate values 0..6) and 1.0 (AX-12A: 2 Mbit/s / (value + 1), the rates a PC
# port reaches within 3 %).
# 9600 (X value 0) is left out of the default 2.0 scan: its broadcast ping alone takes 4.5 s.
SCAN_BAUDS = {2: (57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000),
              1: (1_000_000, 500_000, 115200, 57600, 19200, 9600)}
# X series Baud Rate register values (host/servo/data/dxl_models.json; the XL430 takes them all)
X_BAUD_VALUES = {bps: v for v, bps in dxl_data.x_baud_codes().items()}

# What every model of a protocol has at the same address (before the model is known)
COMMON = ct.COMMON
MODEL_NAMES = ct.MODEL_NAMES
CENTER_COUNT = {2: ct.XL330_M288.center_count, 1: ct.AX_12A.center_count}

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
        raise DependencyError("dynamixel_sdk is missing: pip install dynamixel-sdk") from exc
    return dynamixel_sdk


def latency_timer_path(port: str, sysfs: str = SYSFS_USB_SERIAL) -> Path | None:
    """The latency_timer file of a USB serial port (FTDI, as in the U2D2), or None."""
    name = os.path.basename(os.path.realpath(port))
    p = Path(sysfs) / name / "latency_timer"
    return p if p.is_file() else None


def check_latency_timer(port: str, sysfs: str = SYSFS_USB_SERIAL) -> tuple[int | None, str | None]:
    """(latency_ms or None, a warning or None). FTDI adapters wait up to latency_timer ms
    (16 by default) before passing received bytes to the PC; a Sync Read then costs that much
    per call, and dynamixel_sdk's timeouts assume it (docs/field_notes.md)."""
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
            raise DeviceError(port_open_error(path, exc)) from exc
        if not ok:
            raise DeviceError(f"cannot open {path}")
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
            raise DeviceError(f"{self.path}: {baud} bit/s is not a rate the serial port can be set "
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
        """(model_number, firmware) or raises DeviceError."""
        model, comm, err = self._txrx(self.ph.ping, sid)
        if comm != self.sdk.COMM_SUCCESS:
            raise DeviceError(f"no servo {sid} answers at {self.baud} bit/s, Protocol "
                           f"{self.protocol}.0 ({self.ph.getTxRxResult(comm)}); run "
                           f"`nervo servo scan --port {self.path}`")
        fw, comm, err = self._txrx(self.ph.read1ByteTxRx, sid,
                                   COMMON[self.protocol]["firmware_version"].addr)
        return model, (fw if comm == self.sdk.COMM_SUCCESS else None)

    def read(self, sid: int, addr: int, size: int) -> int:
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx, 4: self.ph.read4ByteTxRx}[size]
        value, comm, err = self._txrx(fn, sid, addr)
        msg = self.result_text(comm, err & 0x7F if self.protocol == 2 else err)
        if msg:
            raise DeviceError(f"servo {sid}: reading address {addr}: {msg}")
        if size == 4 and value >= 1 << 31:
            value -= 1 << 32
        return value

    def read_bytes(self, sid: int, addr: int, length: int) -> bytes:
        """length bytes of the control table from addr, in one Read."""
        data, comm, err = self._txrx(self.ph.readTxRx, sid, addr, length)
        msg = self.result_text(comm, err & 0x7F if self.protocol == 2 else err)
        if msg:
            raise DeviceError(f"servo {sid}: reading {length} bytes at address {addr}: {msg}")
        return bytes(data)

    def write(self, sid: int, addr: int, data: bytes, what: str, shown=None) -> None:
        """Write bytes at addr; DeviceError with the servo's reason when it refuses."""
        if len(data) == 1:
            comm, err = self._txrx(self.ph.write1ByteTxRx, sid, addr, data[0])
        else:
            comm, err = self._txrx(self.ph.writeTxRx, sid, addr, len(data), list(data))
        if self.protocol == 2:
            err &= 0x7F   # the alert bit reports a hardware error, not a refusal
        msg = self.result_text(comm, err)
        if msg:
            hint = ""
            if self.protocol == 2 and err == 7:
                hint = " (EEPROM is locked while torque is on: give --torque-off)"
            value = int.from_bytes(data, "little") if shown is None else shown
            raise DeviceError(f"servo {sid}: writing {what} = {value}: {msg}{hint}")

    def write1(self, sid: int, addr: int, value: int, what: str) -> None:
        self.write(sid, addr, bytes([value]), what)

    # ---- by item (host/servo/control_table.py) --------------------------------------------------
    def model_of(self, sid: int) -> ct.Model:
        """The control table of servo sid (from its Model Number); DeviceError if nervo has none."""
        number, _ = self.ping(sid)
        m = ct.BY_MODEL_NUMBER.get(number)
        if m is None or m.protocol != self.protocol:
            name = MODEL_NAMES.get(number, f"model {number}")
            raise DeviceError(f"servo {sid} is a {name} (model number {number}), whose control "
                           "table nervo does not hold; it knows "
                           + ", ".join(f"{x.name} ({x.model_number})"
                                       for x in ct.MODELS.values()))
        return m

    def read_item(self, sid: int, item: ct.Item) -> int:
        return item.decode(self.read_bytes(sid, item.addr, item.size), item.addr)

    def read_items(self, sid: int, items) -> dict[str, int]:
        """Raw values of items, read in as few Reads as the gaps between them allow."""
        out: dict[str, int] = {}
        for start, end, group in spans(items):
            data = self.read_bytes(sid, start, end - start)
            for it in group:
                out[it.name] = it.decode(data, start)
        return out

    def write_item(self, sid: int, item: ct.Item, value: int) -> None:
        raw = (int(value) & ((1 << (8 * item.size)) - 1)).to_bytes(item.size, "little")
        self.write(sid, item.addr, raw, item.name, shown=value)

    def prepare_eeprom_write(self, sid: int, torque_off: bool) -> None:
        torque = COMMON[self.protocol]["torque_enable"]
        if self.read(sid, torque.addr, 1):
            if not torque_off:
                raise InputError(f"servo {sid} has torque on, and its EEPROM items (ID, baud, "
                               "return delay, limits, modes) are locked while it is; give "
                               "--torque-off to switch it off first (the joint goes limp)")
            self.write1(sid, torque.addr, 0, "Torque Enable")


def spans(items, max_len: int = 128, max_gap: int = 16):
    """[(start, end, items)]: items grouped into reads of at most max_len bytes, a new read
    where the gap between two items passes max_gap bytes."""
    out: list[tuple[int, int, list]] = []
    for it in sorted(items, key=lambda x: x.addr):
        if out and it.addr - out[-1][1] <= max_gap and it.end - out[-1][0] <= max_len:
            start, end, group = out[-1]
            out[-1] = (start, max(end, it.end), group + [it])
        else:
            out.append((it.addr, it.end, [it]))
    return out


# A scan of this many IDs or fewer pings each again after a lost reply (Protocol 1.0)
FEW_IDS = 32


def scan(path: str, *, protocols=(2, 1), bauds: dict[int, tuple[int, ...]] | None = None,
         ids=range(0, 253), latency_ms: float = 16.0, progress=None,
         done=None) -> list[Found]:
    """Every servo that answers, at every baud of every protocol.

    progress(protocol, baud, ids_tried, ids_total, found) is called before each baud and, in
    Protocol 1.0 (one ping an ID), after every ID; done(found) -> True ends the scan early
    (scan_until gives the usual one)."""
    found: list[Found] = []
    ids = tuple(ids)
    for proto in protocols:
        rates = (bauds or {}).get(proto) or SCAN_BAUDS[proto]
        with ServoPort(path, rates[0], proto, latency_ms=latency_ms) as sp:
            for baud in rates:
                if done is not None and done(found):
                    return found
                sp.set_baud(baud)
                if progress:
                    progress(proto, baud, 0, len(ids), found)
                if proto == 2:
                    # one broadcast Ping: every servo answers in turn (e-manual, Protocol 2.0)
                    data, comm = sp.ph.broadcastPing(sp.port)
                    for sid in sorted(data):
                        if sid in ids:
                            model, fw = data[sid]
                            found.append(Found(2, baud, sid, model, fw))
                    continue
                fw_addr = COMMON[1]["firmware_version"].addr
                # a few IDs are pinged again after a lost reply (a late reply is no missing
                # servo); the whole range is not, as every absent ID would cost three timeouts
                ping = sp._txrx if len(ids) <= FEW_IDS else (lambda fn, *a: fn(sp.port, *a))
                for k, sid in enumerate(ids):   # 1.0 has no broadcast ping: one ID at a time
                    if sid > 253:
                        continue
                    model, comm, err = ping(sp.ph.ping, sid)
                    if comm == sp.sdk.COMM_SUCCESS:
                        fw, comm2, _ = sp._txrx(sp.ph.read1ByteTxRx, sid, fw_addr)
                        found.append(Found(1, baud, sid, model,
                                           fw if comm2 == sp.sdk.COMM_SUCCESS else None))
                        if done is not None and done(found):
                            return found
                    if progress:
                        progress(proto, baud, k + 1, len(ids), found)
    return found


def scan_until(expect: int | None = None, ids=None):
    """A scan's done(): at least `expect` servos found, or every one of `ids` found (None:
    scan everything)."""
    want = set(ids) if ids is not None else None

    def done(found: list[Found]) -> bool:
        if expect is not None and len(found) >= expect:
            return True
        return want is not None and want <= {f.id for f in found}
    return done if (expect is not None or want is not None) else None


class ScanProgress:
    """Scan progress on stderr: one line a baud, and on a terminal the ID count as it goes."""

    def __init__(self, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.t0 = time.monotonic()
        self._last = None

    def __call__(self, proto, baud, tried, total, found) -> None:
        key = (proto, baud)
        elapsed = time.monotonic() - self.t0
        if key != self._last:
            self._last = key
            if self.tty:
                self.stream.write("\n")
            self.stream.write(f"scan: Protocol {proto}.0 at {baud} bit/s, {len(found)} found "
                              f"so far ({elapsed:.1f} s)" + ("" if self.tty else "\n"))
        elif self.tty:
            self.stream.write(f"\rscan: Protocol {proto}.0 at {baud} bit/s: ID {tried}/{total}, "
                              f"{len(found)} found ({elapsed:.1f} s)")
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self._last is not None:
            self.stream.write("\n")
        self.stream.flush()


def parse_ids(text: str, what: str = "--ids") -> tuple[int, ...]:
    """IDs as "3", "0-252" or "1,2,5-7" (sorted, no repeats)."""
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
            else:
                a = b = int(part)
        except ValueError as exc:
            raise InputError(f"{what} {text!r}: give IDs such as 3, 1,2,3 or a range 0-252") \
                from exc
        if not 0 <= a <= b <= 253:
            raise InputError(f"{what} {text!r}: IDs are 0..252 (Protocol 2.0) or 0..253 (1.0)")
        out.update(range(a, b + 1))
    return tuple(sorted(out))


def baud_register_value(protocol: int, bps: int) -> int:
    if protocol == 2:
        if bps not in X_BAUD_VALUES:
            raise InputError(f"--new-baud {bps}: X-series servos run at "
                           + ", ".join(str(b) for b in X_BAUD_VALUES))
        return X_BAUD_VALUES[bps]
    value = dxl_data.ax_baud_value(bps)
    if value is None:
        ax = dxl_data.table()["baud_codes"]["ax"]
        raise InputError(f"--new-baud {bps}: an AX-12A runs at {ax['numerator_bps']} / (n + 1) "
                         f"bit/s, n = 0..{ax['max_value']}")
    return value
