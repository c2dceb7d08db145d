"""The host link, host side: frames, COBS and a client over pyserial.

Byte for byte the same codec as firmware/core/nv_link.c (docs/host_link.md); the tests in
tests/firmware/test_link_*.py hold the two against each other. `nervo upload` and
`nervo robot` use :class:`LinkClient`.

A frame before framing (little-endian)::

    0  2  magic b"NL"
    2  1  protocol version (VERSION)
    3  1  command (request; request | 0x80 in its reply; 0xFF error reply; 0x40 telemetry)
    4  2  sequence number
    6  2  payload length n (<= MAX_PAYLOAD)
    8  n  payload
    8+n 4 CRC-32 (zlib.crc32) of bytes 0 .. 8+n-1

On the wire: COBS-encoded, then one 0x00.
"""
from __future__ import annotations

import collections
import enum
import struct
import time
import zlib
from dataclasses import dataclass, field
from typing import Callable, Protocol

from nervo.host.errors import DeviceError

MAGIC = b"NL"
VERSION = 2   # 2: the retry rule compares a CRC of the request; INFO has the boot slot,
              # each slot's state and the running gait's CRC (docs/host_link.md)
HEADER_BYTES = 8
CRC_BYTES = 4
MAX_PAYLOAD = 256
MAX_FRAME = HEADER_BYTES + MAX_PAYLOAD + CRC_BYTES
MAX_CHUNK = MAX_PAYLOAD - 4
MAX_WIRE = MAX_FRAME + MAX_FRAME // 254 + 2   # COBS overhead and the 0x00 (NV_LINK_MAX_WIRE)
REPLY = 0x80


class Cmd(enum.IntEnum):
    INFO = 0x01
    UPLOAD_BEGIN = 0x02
    UPLOAD_CHUNK = 0x03
    UPLOAD_COMMIT = 0x04
    ACTIVATE = 0x05
    START = 0x06
    STOP = 0x07
    ESTOP = 0x08
    TELEMETRY = 0x09
    SERVO_MAP_GET = 0x0A
    SERVO_MAP_SET = 0x0B
    STATUS = 0x0C
    TELEMETRY_DATA = 0x40
    ERROR = 0xFF


class Err(enum.IntEnum):
    """Error codes, as nv_link_err_t."""

    TRUNCATED = 1
    OVERSIZE = 2
    CRC = 3
    MAGIC = 4
    VERSION = 5
    LENGTH = 6
    SEQUENCE = 7
    COMMAND = 8
    PAYLOAD = 9
    STATE = 10
    OFFSET = 11
    IMAGE = 12
    STORAGE = 13
    BUSY = 14


ERROR_TEXT = {
    Err.TRUNCATED: "frame truncated: fewer bytes than its header, length and CRC need",
    Err.OVERSIZE: "frame too large for this firmware (payload above 256 bytes)",
    Err.CRC: "frame CRC-32 mismatch: bytes were lost or changed on the line",
    Err.MAGIC: "not a Nervo link frame (magic 'NL' missing): wrong port or program?",
    Err.VERSION: "link protocol version mismatch",
    Err.LENGTH: "frame longer than its length field says",
    Err.SEQUENCE: "sequence number out of order: start again with 0",
    Err.COMMAND: "unknown command",
    Err.PAYLOAD: "payload has the wrong size or a bad value",
    Err.STATE: "command not valid now",
    Err.OFFSET: "upload chunk at the wrong offset",
    Err.IMAGE: "uploaded image failed verification",
    Err.STORAGE: "storage failed",
    Err.BUSY: "robot is running: stop it first",
}


# --- COBS ---------------------------------------------------------------------------------

def cobs_encode(data: bytes) -> bytes:
    """COBS without the delimiter; a full 254-byte block at the end gets no extra code byte."""
    out = bytearray([0])
    code_at, code = 0, 1
    n = len(data)
    for i, b in enumerate(data):
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
            continue
        out.append(b)
        code += 1
        if code == 0xFF:
            out[code_at] = code
            if i + 1 < n:
                code_at, code = len(out), 1
                out.append(0)
            else:
                return bytes(out)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of cobs_encode (no delimiter in data). Raises ValueError on a cut block."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise ValueError("COBS data holds a 0x00")
        end = i + code
        if end > n:
            raise ValueError("COBS block cut short")
        out += data[i + 1:end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


# --- frames -------------------------------------------------------------------------------

def frame_bytes(cmd: int, seq: int, payload: bytes = b"", *, version: int = VERSION) -> bytes:
    """The frame before COBS: header, payload, CRC."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes is above the maximum {MAX_PAYLOAD}")
    head = MAGIC + struct.pack("<BBHH", version, cmd, seq & 0xFFFF, len(payload))
    body = head + bytes(payload)
    return body + struct.pack("<I", zlib.crc32(body))


def encode_frame(cmd: int, seq: int, payload: bytes = b"", *, version: int = VERSION) -> bytes:
    """One frame as it goes on the wire: COBS of frame_bytes(...) followed by 0x00."""
    return cobs_encode(frame_bytes(cmd, seq, payload, version=version)) + b"\x00"


@dataclass(frozen=True)
class Frame:
    version: int
    cmd: int
    seq: int
    payload: bytes


@dataclass(frozen=True)
class Refused:
    """A frame the decoder refused; version/cmd/seq are -1 unless header_known."""

    code: Err
    header_known: bool
    version: int = -1
    cmd: int = -1
    seq: int = -1


class Decoder:
    """Byte-at-a-time decoder with the same states and verdicts as nv_link_rx_feed."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._code = 0
        self._left = 0
        self._overflow = False

    def _restart(self) -> None:
        self._buf.clear()
        self._code = 0
        self._left = 0
        self._overflow = False

    def _refuse(self, code: Err) -> Refused:
        b = self._buf
        known = len(b) >= 6 and b[0:2] == MAGIC
        r = Refused(code, known, b[2], b[3], b[4] | (b[5] << 8)) if known else Refused(code, False)
        self._restart()
        return r

    def _check(self) -> Frame | Refused:
        b, n = self._buf, len(self._buf)
        if n >= 2 and b[0:2] != MAGIC:
            return self._refuse(Err.MAGIC)
        if n < HEADER_BYTES + CRC_BYTES:
            return self._refuse(Err.TRUNCATED)
        if b[2] != VERSION:
            return self._refuse(Err.VERSION)
        length = b[6] | (b[7] << 8)
        if length > MAX_PAYLOAD:
            return self._refuse(Err.OVERSIZE)
        want = HEADER_BYTES + length + CRC_BYTES
        if n < want:
            return self._refuse(Err.TRUNCATED)
        if n > want:
            return self._refuse(Err.LENGTH)
        if zlib.crc32(bytes(b[:want - 4])) != struct.unpack_from("<I", b, want - 4)[0]:
            return self._refuse(Err.CRC)
        f = Frame(b[2], b[3], b[4] | (b[5] << 8), bytes(b[HEADER_BYTES:HEADER_BYTES + length]))
        self._restart()
        return f

    def _emit(self, v: int) -> None:
        if len(self._buf) < MAX_FRAME:
            self._buf.append(v)
        else:
            self._overflow = True

    def feed_byte(self, v: int) -> Frame | Refused | None:
        if v == 0:
            if self._overflow:
                return self._refuse(Err.OVERSIZE)
            if not self._buf and self._code == 0:
                return None
            if self._left:
                return self._refuse(Err.TRUNCATED)
            return self._check()
        if self._left == 0:
            if self._code not in (0, 0xFF):
                self._emit(0)
            self._code, self._left = v, v - 1
        else:
            self._emit(v)
            self._left -= 1
        return None

    def feed(self, data: bytes) -> list[Frame | Refused]:
        out = []
        for v in data:
            r = self.feed_byte(v)
            if r is not None:
                out.append(r)
        return out


def version_text(host_version: int) -> str:
    """What the firmware answers a frame of another version (nv_link_version_text)."""
    hint = ": update the firmware" if host_version > VERSION else ": update nervo on the host"
    return f"host speaks link protocol {host_version}, this firmware speaks {VERSION}{hint}"


def error_payload(req_cmd: int, code: int, text: str | None = None) -> bytes:
    if text is None:
        text = ERROR_TEXT.get(Err(code), "unknown error")
    return bytes([code, req_cmd]) + text.encode("ascii", "replace")[: MAX_PAYLOAD - 2]


# --- payloads -----------------------------------------------------------------------------

SLOT_EMPTY, SLOT_STORED, SLOT_BOOTABLE = 0, 1, 2   # nv_link_slot_state
SLOT_STATES = ("empty", "stored", "bootable")


@dataclass
class SlotInfo:
    valid: bool = False
    seq: int = 0
    len: int = 0
    crc: int = 0    # the image's own CRC-32, its last 4 bytes: names the gait in the slot
    # SLOT_STORED: committed by an upload, never activated (boot never takes it);
    # SLOT_BOOTABLE: activated at some time. A valid slot given without a state is bootable.
    state: int | None = None

    def __post_init__(self) -> None:
        if self.state is None:
            self.state = SLOT_BOOTABLE if self.valid else SLOT_EMPTY


@dataclass
class Info:
    """INFO reply (docs/host_link.md): 49 bytes + the board name (protocol 2)."""

    link_version: int = VERSION
    fw_major: int = 0
    fw_minor: int = 0
    fw_patch: int = 0
    run_state: int = 0
    stop_reason: int = 0
    active_slot: int = 0xFF
    body_name_hash: int = 0
    n_joints: int = 0
    n_terminals: int = 0
    slots: list[SlotInfo] = field(default_factory=lambda: [SlotInfo(), SlotInfo()])
    max_chunk: int = MAX_CHUNK
    max_payload: int = MAX_PAYLOAD
    board: str = ""
    boot_slot: int = 0xFF          # the slot a reset boots (0xFF: none)
    active_crc: int = 0            # the running gait's own CRC-32 (0: none loaded)

    FIXED = 49

    RUN_STATES = ("idle", "soft start", "running", "stopped", "e-stopped")

    @classmethod
    def unpack(cls, p: bytes) -> "Info":
        # bytes after the board name are ignored: room for a later firmware to append fields
        # without a new link protocol version (docs/host_link.md "INFO reply")
        n = cls.FIXED
        if len(p) < n or p[n - 1] > 16 or len(p) < n + p[n - 1]:
            raise ValueError(f"INFO payload of {len(p)} bytes is shorter than {n} + board name "
                             "length")
        slots = []
        for k in range(2):
            state, seq, ln, crc = struct.unpack_from("<BIII", p, 13 + 13 * k)
            if state > SLOT_BOOTABLE:
                raise ValueError(f"INFO: slot {k} has state {state}, not 0..2")
            slots.append(SlotInfo(state != SLOT_EMPTY, seq, ln, crc, state))
        return cls(p[0], p[1], p[2], p[3], p[4], p[5], p[6], struct.unpack_from("<I", p, 7)[0],
                   p[11], p[12], slots, *struct.unpack_from("<HH", p, 39),
                   p[n:n + p[n - 1]].decode("ascii", "replace"), p[43],
                   struct.unpack_from("<I", p, 44)[0])

    def pack(self) -> bytes:
        board = self.board.encode("ascii")[:16]
        out = bytes([self.link_version, self.fw_major, self.fw_minor, self.fw_patch,
                     self.run_state, self.stop_reason, self.active_slot])
        out += struct.pack("<IBB", self.body_name_hash, self.n_joints, self.n_terminals)
        for s in self.slots[:2]:
            out += struct.pack("<BIII", s.state if s.valid else SLOT_EMPTY, s.seq, s.len, s.crc)
        out += struct.pack("<HHBI", self.max_chunk, self.max_payload, self.boot_slot,
                           self.active_crc)
        return out + bytes([len(board)]) + board


@dataclass
class Status:
    """STATUS reply (docs/host_link.md): the run state and why the loop last stopped, with
    the text INFO has no room for."""

    run_state: int = 0
    stop_reason: int = 0
    stop_servo_id: int | None = None   # the servo behind a servo alert or a silent bus
    stop_error_byte: int = 0           # its last status error byte
    ticks: int = 0
    text: str = ""

    HEADER = struct.Struct("<BBBBI")

    @classmethod
    def unpack(cls, p: bytes) -> "Status":
        if len(p) < cls.HEADER.size:
            raise ValueError(f"STATUS payload of {len(p)} bytes is shorter than {cls.HEADER.size}")
        state, reason, servo, err, ticks = cls.HEADER.unpack_from(p)
        return cls(state, reason, None if servo == 0xFF else servo, err, ticks,
                   p[cls.HEADER.size:].decode("ascii", "replace"))

    def pack(self) -> bytes:
        servo = 0xFF if self.stop_servo_id is None else self.stop_servo_id
        return (self.HEADER.pack(self.run_state, self.stop_reason, servo, self.stop_error_byte,
                                 self.ticks) + self.text.encode("ascii", "replace"))


# --- client -------------------------------------------------------------------------------

class RemoteError(DeviceError):
    """The firmware answered with an error reply."""

    def __init__(self, code: int, req_cmd: int, text: str):
        self.code, self.req_cmd, self.text = code, req_cmd, text
        name = Err(code).name if code in Err._value2member_map_ else str(code)
        super().__init__(f"firmware refused {_cmd_name(req_cmd)}: {text} (error {name})")


class LinkTimeout(DeviceError):
    """No reply after every retry."""


class PortError(Exception):
    """The serial port failed under a request: its other end went away (the board was
    unplugged or reset, a pty closed) or another program took it. The text says which."""


def _cmd_name(c: int) -> str:
    return Cmd(c).name if c in Cmd._value2member_map_ else f"command 0x{c:02X}"


class Port(Protocol):
    """What LinkClient needs of a port: pyserial's Serial has it. A port whose read(size)
    blocks until size bytes come (pyserial) must also have `in_waiting` (bytes ready now);
    without it, read(size) must return what is there, up to size, waiting at most briefly."""

    def write(self, data: bytes) -> int | None: ...

    def read(self, size: int = 1) -> bytes: ...


def open_serial(port: str, baud: int = 115200, timeout_s: float = 0.05):
    """A pyserial port for LinkClient (USB CDC ignores the baud rate), opened exclusively on
    POSIX (pyserial's exclusive=True: an flock on the device), so a second program on the same
    port is refused at open instead of stealing replies (docs/host_link.md)."""
    import os

    import serial  # pyserial, imported here so the codec needs nothing

    kw = {"exclusive": True} if os.name == "posix" else {}
    return serial.Serial(port, baudrate=baud, timeout=timeout_s, **kw)


def port_failure_text(exc: BaseException, doing: str) -> str:
    """The one line for a port that failed under a request (pyserial's SerialException is an
    OSError)."""
    text = str(exc) or type(exc).__name__
    if "readiness to read but returned no data" in text or "disconnected" in text.lower():
        why = "its other end went away (board unplugged or reset, or another program on the port)"
    else:
        why = text
    return f"the serial port failed while {doing}: {why}"


# Error codes the firmware's decoder gives a frame it could not read (docs/host_link.md "How a
# frame is checked"): the request was damaged or cut on the line and never acted on, so it is
# sent again with the same sequence number. VERSION is left out: resending cannot change it.
LINE_ERRORS = frozenset({Err.TRUNCATED, Err.OVERSIZE, Err.CRC, Err.MAGIC, Err.LENGTH})


class LinkClient:
    """Requests and replies over a port, with sequence numbers and retries.

    The first request opens a session with seq 0. A reply that does not come within
    timeout_s is asked for again with the same seq: the firmware resends its last reply
    without acting twice (docs/host_link.md), so a retried UPLOAD_CHUNK is safe. The same
    holds for an error reply saying the firmware's decoder refused the frame (LINE_ERRORS:
    bad CRC, truncated, ...): the request is sent again, up to line_retries times, and only
    then raised as RemoteError.

    Reads take what the port holds (pyserial's in_waiting, at least 1 byte) and a request
    returns as soon as its reply frame is decoded. Frames that came in the same read after
    the reply stay queued: telemetry records go to self.telemetry at once, anything else is
    looked at by the next request.
    """

    def __init__(self, port: Port, *, timeout_s: float = 1.0, retries: int = 3,
                 clock: Callable[[], float] = time.monotonic, line_retries: int = 3):
        self.port = port
        self.timeout_s = timeout_s
        self.retries = retries
        self.line_retries = line_retries
        self.clock = clock
        self.decoder = Decoder()
        self.seq: int | None = None
        self.telemetry: list[bytes] = []   # TELEMETRY_DATA payloads that arrived meanwhile
        self.refused: list[Refused] = []   # frames from the firmware that failed to decode
        self.line_resends = 0              # requests sent again after a LINE_ERRORS reply
        self._queue: collections.deque[Frame | Refused] = collections.deque()

    def _next_seq(self) -> int:
        self.seq = 0 if self.seq is None else (1 if self.seq == 0xFFFF else self.seq + 1)
        return self.seq

    def _read_some(self) -> bytes:
        """What the port holds now. A pyserial port's read(n) waits for n bytes or its timeout,
        so asking for 256 made every reply wait the whole timeout: ask for in_waiting (at least
        1, which returns as soon as a byte comes). A port without in_waiting (see Port) returns
        what it has, so it is asked for a whole frame's worth."""
        try:
            if not hasattr(self.port, "in_waiting"):
                return self.port.read(MAX_WIRE)
            try:
                waiting = self.port.in_waiting or 1
            except OSError:
                waiting = 1
            return self.port.read(waiting)
        except OSError as exc:   # pyserial's SerialException is an OSError
            raise PortError(port_failure_text(exc, "reading a reply")) from None

    def _write(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except OSError as exc:
            raise PortError(port_failure_text(exc, "sending a request")) from None

    def _pump(self) -> bool:
        """One read into the queue; False if nothing came."""
        chunk = self._read_some()
        if not chunk:
            return False
        self._queue.extend(self.decoder.feed(chunk))
        return True

    def _sort_queue(self) -> None:
        """Telemetry and refused frames out of the queue into their lists; replies stay."""
        keep: collections.deque[Frame | Refused] = collections.deque()
        for ev in self._queue:
            if isinstance(ev, Refused):
                self.refused.append(ev)
            elif ev.cmd == Cmd.TELEMETRY_DATA:
                self.telemetry.append(ev.payload)
            else:
                keep.append(ev)
        self._queue = keep

    def request(self, cmd: int, payload: bytes = b"") -> bytes:
        """Send one request, return its reply payload; raise RemoteError or LinkTimeout."""
        seq = self._next_seq()
        # the leading 0x00 ends whatever noise the firmware's decoder holds (it ignores an
        # empty frame), so one bad byte on the line never costs the next request
        wire = b"\x00" + encode_frame(cmd, seq, payload)
        tries = line_tries = 0
        while tries <= self.retries:
            tries += 1
            self._write(wire)
            deadline = self.clock() + self.timeout_s
            resend = False
            while not resend:
                if not self._queue:
                    # the deadline is checked on every read, so a steady telemetry stream
                    # cannot keep a request without a reply waiting forever
                    if self.clock() >= deadline:
                        break
                    self._pump()
                    continue
                while self._queue:
                    ev = self._queue.popleft()
                    if isinstance(ev, Refused):
                        self.refused.append(ev)
                        continue
                    if ev.cmd == Cmd.TELEMETRY_DATA:
                        self.telemetry.append(ev.payload)
                        continue
                    if ev.cmd == Cmd.ERROR and ev.payload and ev.payload[0] in LINE_ERRORS:
                        # Our frame (or noise just before it) reached the decoder damaged: it
                        # was not acted on. The seq can be the damaged one, so any such reply
                        # while we wait counts; resending is safe either way, since a
                        # request that did arrive intact is answered again, not acted twice.
                        if line_tries < self.line_retries:
                            line_tries += 1
                            self.line_resends += 1
                            tries -= 1          # a refused frame is not a lost reply
                            resend = True
                            break
                        if ev.seq != seq:
                            continue
                        # the firmware never accepted this seq: reopen the session next time
                        self.seq = None
                        self._sort_queue()
                        raise self._remote_error(ev, cmd)
                    if ev.seq != seq:
                        continue   # a late reply to an earlier try
                    if ev.cmd == Cmd.ERROR:
                        if ev.payload and ev.payload[0] == Err.SEQUENCE:
                            self.seq = None   # the firmware rebooted: reopen next time
                        self._sort_queue()
                        raise self._remote_error(ev, cmd)
                    if ev.cmd == (cmd | REPLY):
                        self._sort_queue()
                        return ev.payload
        raise LinkTimeout(f"no reply to {_cmd_name(cmd)} after {self.retries + 1} tries of "
                          f"{self.timeout_s:g} s: is the board connected and running Nervo firmware?")

    @staticmethod
    def _remote_error(ev: Frame, cmd: int) -> RemoteError:
        code = ev.payload[0] if ev.payload else 0
        req = ev.payload[1] if len(ev.payload) > 1 else cmd
        return RemoteError(code, req, ev.payload[2:].decode("ascii", "replace"))

    def info(self) -> Info:
        return Info.unpack(self.request(Cmd.INFO))

    def status(self) -> Status:
        """STATUS: state, stop reason and its text. A firmware older than STATUS answers
        RemoteError with Err.COMMAND; INFO's stop_reason code is all it has."""
        return Status.unpack(self.request(Cmd.STATUS))

    def upload(self, image: bytes, progress: Callable[[int, int], None] | None = None
               ) -> tuple[int, int]:
        """UPLOAD_BEGIN, chunks (each ack must name the next offset), UPLOAD_COMMIT.
        Returns (slot, slot sequence)."""
        reply = self.request(Cmd.UPLOAD_BEGIN, struct.pack("<II", len(image), zlib.crc32(image)))
        if len(reply) != 3:
            raise ValueError(f"UPLOAD_BEGIN reply of {len(reply)} bytes, expected 3")
        max_chunk, _slot = struct.unpack("<HB", reply)
        max_chunk = max(1, min(max_chunk, MAX_CHUNK))
        off = 0
        while off < len(image):
            data = image[off:off + max_chunk]
            ack = self.request(Cmd.UPLOAD_CHUNK, struct.pack("<I", off) + data)
            (nxt,) = struct.unpack("<I", ack)
            if nxt != off + len(data):
                raise ValueError(f"chunk at {off} acknowledged with offset {nxt}, "
                                 f"expected {off + len(data)}")
            off = nxt
            if progress:
                progress(off, len(image))
        slot, slot_seq = struct.unpack("<BI", self.request(Cmd.UPLOAD_COMMIT))
        return slot, slot_seq

    def activate(self, slot: int) -> None:
        self.request(Cmd.ACTIVATE, bytes([slot]))

    def start(self) -> None:
        self.request(Cmd.START)

    def stop(self) -> None:
        self.request(Cmd.STOP)

    def estop(self) -> None:
        self.request(Cmd.ESTOP)

    def set_telemetry(self, period_ms: int) -> None:
        self.request(Cmd.TELEMETRY, struct.pack("<H", period_ms))

    def read_frames(self) -> list:
        """One read of what the port holds, decoded (Frame and Refused); PortError if the port
        failed. For streams read outside a request (telemetry)."""
        return self.decoder.feed(self._read_some())

    def read_telemetry(self, duration_s: float) -> list[bytes]:
        """Collect TELEMETRY_DATA payloads for duration_s (after set_telemetry(period_ms)),
        with those that arrived during earlier requests first. The record layout is the
        control loop's (firmware/app); this returns the payloads as they came."""
        self._sort_queue()
        deadline = self.clock() + duration_s
        while self.clock() < deadline:
            if self._pump():
                self._sort_queue()
        out, self.telemetry = self.telemetry, []
        return out

    def servo_map_get(self) -> bytes:
        return self.request(Cmd.SERVO_MAP_GET)

    def servo_map_set(self, payload: bytes) -> None:
        self.request(Cmd.SERVO_MAP_SET, payload)
