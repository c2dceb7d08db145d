"""The simulated DYNAMIXEL bus: servos on one half-duplex line, in simulated time.

A host puts bytes on the line (`host_write`), the bus frames them into instruction packets
(Protocol 2.0 or 1.0), lets each addressed servo (sim/bus/dxl_servo.py) act on its packet when the
packet's last byte has arrived, and schedules the status packets on the line; the host takes the
bytes that have fully arrived by the clock's present time (`host_read`).

Timing model (docs/sim_bus.md): a byte takes 10 bit times (start, 8 data, stop) at the line's
baud; a servo starts its reply Return Delay Time (2 us a unit) after the instruction's last byte;
in a Sync Read, Bulk Read or broadcast Ping the servos answer one after the other, each its own
return delay after the previous reply ended; a Fast Sync/Bulk Read reply is one packet that starts
after the first servo's return delay. A partial packet is dropped after an inter-byte gap longer
than 1.5 ms (docs/field_notes.md). Time is a SimClock the caller advances (lockstep); the
standalone `nervo sim-bus` drives it from the wall clock (sim/bus/sim_bus_cli.py).

Packets are handled whole: the framer searches a buffer with bytes.find and checks a CRC with
the C core (nervo._nvcore.crc16_dxl); status packets are built by the C core too (dxl_status,
dxl_fast_reply), so the bytes a servo sends are the firmware's own encoding.
"""
from __future__ import annotations

import heapq
import json
from dataclasses import dataclass, field
from typing import IO, Iterable

import numpy as np

from nervo import _nvcore as nvc
from nervo.sim.bus import dxl_servo as sv
from nervo.sim.bus.dxl_servo import DxlServo

BROADCAST_ID = 0xFE
HDR2 = b"\xff\xff\xfd\x00"
HDR1 = b"\xff\xff"
MAX_LEN2 = 1024          # the longest 2.0 packet body accepted (dynamixel_sdk's RXPACKET_MAX_LEN)
BITS_PER_BYTE = 10
INTER_BYTE_TIMEOUT_S = 1.5e-3

INST_PING = 0x01
INST_READ = 0x02
INST_WRITE = 0x03
INST_REG_WRITE = 0x04
INST_ACTION = 0x05
INST_FACTORY_RESET = 0x06
INST_REBOOT = 0x08
INST_SYNC_READ = 0x82
INST_SYNC_WRITE = 0x83
INST_FAST_SYNC_READ = 0x8A
INST_BULK_READ = 0x92
INST_BULK_WRITE = 0x93
INST_FAST_BULK_READ = 0x9A


class SimClock:
    """Simulated time in integer nanoseconds, so lockstep runs are exactly repeatable."""

    def __init__(self, now_ns: int = 0) -> None:
        self.now_ns = int(now_ns)

    @property
    def now_s(self) -> float:
        return self.now_ns * 1e-9

    def advance_s(self, dt_s: float) -> None:
        self.now_ns += int(round(dt_s * 1e9))

    def set_ns(self, t_ns: int) -> None:
        if t_ns < self.now_ns:
            raise ValueError(f"time cannot go back: {t_ns} ns < now {self.now_ns} ns")
        self.now_ns = int(t_ns)


def byte_time_ns(baud: int) -> int:
    """Wire time of one byte: 10 bits (start, 8 data, stop) at `baud` bit/s."""
    return (BITS_PER_BYTE * 1_000_000_000) // int(baud)


@dataclass
class Packet:
    """An instruction packet as the servos see it (parameters unstuffed)."""

    proto: int
    id: int
    inst: int
    params: bytes
    raw: bytes
    end_ns: int             # when its last byte arrived
    line_baud: int          # the host's baud
    crc_ok: bool = True


@dataclass
class Fault:
    kind: str               # flip_bit | drop_reply | late_reply
    servo_id: int | None    # None: any servo
    count: int = 1
    delay_s: float = 0.0
    byte_index: int | None = None   # flip_bit: index from the start of the reply; None = last param
    bit: int = 0


@dataclass
class _Segment:
    start_ns: int
    data: bytes
    byte_ns: int
    sent: int = 0           # bytes already handed to the host

    @property
    def end_ns(self) -> int:
        return self.start_ns + len(self.data) * self.byte_ns


@dataclass
class BusCounters:
    packets: int = 0
    bad_crc: int = 0
    junk_bytes: int = 0
    gap_drops: int = 0
    replies: int = 0
    faults_applied: int = 0
    refused: int = 0
    by_inst: dict[int, int] = field(default_factory=dict)


class PacketFramer:
    """Byte stream -> instruction packets, for one protocol; whole chunks at a time."""

    def __init__(self, proto: int, counters: BusCounters) -> None:
        if proto not in (1, 2):
            raise ValueError(f"protocol must be 1 or 2, got {proto}")
        self.proto = proto
        self.buf = bytearray()
        self.last_end_ns = 0
        self.counters = counters

    def feed(self, data: bytes, start_ns: int, byte_ns: int, line_baud: int | None,
             gap_timeout_ns: int) -> list[Packet]:
        if self.buf and start_ns - self.last_end_ns > gap_timeout_ns:
            # the servos' receivers time out on a silent line and drop what they had
            self.counters.gap_drops += 1
            self.buf.clear()
        base = start_ns - len(self.buf) * byte_ns   # time of buf[0] as if contiguous
        self.buf += data
        self.last_end_ns = start_ns + len(data) * byte_ns
        out: list[Packet] = []
        pos = 0
        buf = self.buf
        while True:
            pkt_or_skip = self._one(buf, pos, base, byte_ns, line_baud)
            if pkt_or_skip is None:
                break
            pkt, pos = pkt_or_skip
            if pkt is not None:
                out.append(pkt)
        if pos:
            del buf[:pos]
        return out

    def _one(self, buf: bytearray, pos: int, base: int, byte_ns: int, line_baud):
        if self.proto == 2:
            i = buf.find(HDR2, pos)
            if i < 0:
                keep = max(pos, len(buf) - 3)   # a header may straddle the chunk boundary
                self.counters.junk_bytes += keep - pos
                return (None, keep) if keep > pos else None
            self.counters.junk_bytes += i - pos
            if len(buf) < i + 7:
                return (None, i) if i > pos else None
            length = buf[i + 5] | (buf[i + 6] << 8)
            if length < 3 or length > MAX_LEN2:
                return None, i + 1
            total = 7 + length
            if len(buf) < i + total:
                return (None, i) if i > pos else None
            raw = bytes(buf[i:i + total])
            crc = raw[-2] | (raw[-1] << 8)
            ok = nvc.crc16_dxl(raw[:-2]) == crc
            # Unstuff instruction + parameters: FF FF FD FD -> FF FF FD (e-manual "Byte
            # Stuffing"). An unstuffed FF FF FD x (x != FD) passes through unchanged, which
            # also accepts dynamixel_sdk 4.1.0's unstuffed packets (docs/dynamixel.md).
            body = raw[7:-2].replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")
            pkt = Packet(2, raw[4], body[0], body[1:], raw, base + (i + total) * byte_ns,
                         line_baud, ok)
            return pkt, i + total
        # Protocol 1.0: FF FF ID LEN INST PARAM... CHK
        i = buf.find(HDR1, pos)
        if i < 0:
            keep = max(pos, len(buf) - 1)
            self.counters.junk_bytes += keep - pos
            return (None, keep) if keep > pos else None
        self.counters.junk_bytes += i - pos
        if len(buf) < i + 4:
            return (None, i) if i > pos else None
        if buf[i + 2] == 0xFF:        # FF FF FF ...: the first FF was junk
            return None, i + 1
        length = buf[i + 3]
        if length < 2:
            return None, i + 1
        total = 4 + length
        if len(buf) < i + total:
            return (None, i) if i > pos else None
        raw = bytes(buf[i:i + total])
        ok = (~sum(raw[2:-1]) & 0xFF) == raw[-1]
        pkt = Packet(1, raw[2], raw[4], raw[5:-1], raw, base + (i + total) * byte_ns, line_baud, ok)
        return pkt, i + total


def fast_bulk_reply(parts: list[tuple[int, int, bytes]]) -> bytes:
    """A Fast Bulk Read reply: one packet, never stuffed, { ERR ID DATA CRC_k } per servo, where
    CRC_k covers every byte of the packet before it (as in the Fast Sync Read reply)."""
    body_len = 1 + sum(4 + len(d) for _, _, d in parts)
    out = bytearray(HDR2 + bytes([BROADCAST_ID]) + body_len.to_bytes(2, "little"))
    out.append(0x55)
    for err, sid, data in parts:
        out += bytes([err, sid]) + data
        crc = nvc.crc16_dxl(bytes(out))
        out += crc.to_bytes(2, "little")
    return bytes(out)


class DxlBus:
    """Servos on one line. Keyword options are the bus's; servos carry their own settings."""

    def __init__(self, servos: Iterable[DxlServo], *, protocol: int = 2, baud: int = 1_000_000,
                 clock: SimClock | None = None, log: IO[str] | None = None,
                 inter_byte_timeout_s: float = INTER_BYTE_TIMEOUT_S,
                 rng: np.random.Generator | None = None) -> None:
        self.servos = list(servos)
        for s in self.servos:
            if s.protocol != protocol:
                raise ValueError(f"servo {s.id} ({s.model.name}) speaks Protocol {s.protocol}.0, "
                                 f"but the bus runs Protocol {protocol}.0; use one protocol a bus")
        self.protocol = protocol
        self.baud = int(baud)
        self.clock = clock if clock is not None else SimClock()
        self.log = log
        self.gap_timeout_ns = int(inter_byte_timeout_s * 1e9)
        self.rng = rng
        self.counters = BusCounters()
        self._framer = PacketFramer(protocol, self.counters)
        self._rx: list[Packet] = []          # framed, waiting for their end time
        self._tx: list[_Segment] = []        # replies on the line, in time order
        self._line_free_ns = 0      # when the last byte anyone sent has left the line
        self._host_free_ns = 0      # when the host's last byte has left its UART
        self._unplugged: set[int] = set()
        self._power_off_until_ns = -1
        self._faults: list[Fault] = []
        self._servo_time_ns = self.clock.now_ns
        self._addressed = BROADCAST_ID
        self._reply_baud = self.baud
        self._log_heap: list = []
        self._log_seq = 0

    # ---- host side --------------------------------------------------------------------------
    def byte_ns(self, baud: int | None = None) -> int:
        return byte_time_ns(baud or self.baud)

    def wire_time_s(self, n_bytes: int, baud: int | None = None) -> float:
        return n_bytes * BITS_PER_BYTE / (baud or self.baud)

    def host_write(self, data: bytes, *, line_baud: int | None = None) -> int:
        """Put bytes on the line now, or after the host's previous write if that is still going
        out; returns the time the last byte arrives, in ns.

        line_baud is the host's baud (default: the bus's); only servos set to it (within 3 %)
        understand the bytes."""
        line_baud = line_baud or self.baud
        bns = byte_time_ns(line_baud)
        # the host's UART sends its writes one after another; it does not wait for a servo
        # that is still answering (half-duplex collisions are not modelled, docs/sim_bus.md)
        start = max(self.clock.now_ns, self._host_free_ns)
        end = start + len(data) * bns
        self._host_free_ns = end
        self._line_free_ns = max(self._line_free_ns, end)
        pkts = self._framer.feed(bytes(data), start, bns, line_baud, self.gap_timeout_ns)
        self._rx.extend(pkts)
        self._service(self.clock.now_ns)
        return end

    def host_read(self, max_bytes: int | None = None) -> bytes:
        """The reply bytes whose last bit has arrived by now."""
        self._service(self.clock.now_ns)
        now = self.clock.now_ns
        out = bytearray()
        while self._tx:
            seg = self._tx[0]
            if seg.start_ns > now:
                break
            n_done = min(len(seg.data), (now - seg.start_ns) // seg.byte_ns)
            if n_done > seg.sent:
                take = n_done - seg.sent
                if max_bytes is not None:
                    take = min(take, max_bytes - len(out))
                out += seg.data[seg.sent:seg.sent + take]
                seg.sent += take
            if seg.sent >= len(seg.data):
                self._tx.pop(0)
                continue
            break
        return bytes(out)

    def next_event_ns(self) -> int | None:
        """The next time something happens on the line (a packet to act on, a reply byte)."""
        times = [p.end_ns for p in self._rx]
        if self._tx:
            seg = self._tx[0]
            times.append(seg.start_ns + (seg.sent + 1) * seg.byte_ns)
        return min(times) if times else None

    def idle(self) -> bool:
        return not self._rx and not self._tx

    # ---- time -------------------------------------------------------------------------------
    def advance_s(self, dt_s: float) -> None:
        self.advance_to_ns(self.clock.now_ns + int(round(dt_s * 1e9)))

    def advance_to_ns(self, t_ns: int) -> None:
        """Move the clock to t_ns: servos step, and packets act at their own end times."""
        self.clock.set_ns(t_ns)
        self._service(t_ns)
        self._step_servos_to(t_ns)

    def _step_servos_to(self, t_ns: int) -> None:
        dt = t_ns - self._servo_time_ns
        if dt <= 0:
            return
        self._servo_time_ns = t_ns
        for s in self.servos:
            s.step(dt * 1e-9)

    def _service(self, now_ns: int) -> None:
        while self._rx and self._rx[0].end_ns <= now_ns:
            pkt = self._rx.pop(0)
            self._step_servos_to(max(pkt.end_ns, self._servo_time_ns))
            self._log_packet("host", pkt.end_ns, pkt.raw, pkt.proto, pkt.id, pkt.inst,
                             None if pkt.crc_ok else "bad_crc")
            self._execute(pkt)
        if self.log is not None and self._log_heap:
            self._flush_log(now_ns)

    # ---- faults -----------------------------------------------------------------------------
    def inject(self, kind: str, servo_id: int | None = None, *, count: int = 1,
               delay_s: float = 0.05, byte_index: int | None = None, bit: int = 0) -> None:
        """Arm a fault for the next `count` replies of `servo_id` (any servo if None).

        flip_bit flips `bit` of byte `byte_index` (default: the last byte before the CRC, so
        the host sees a bad CRC); drop_reply loses the reply; late_reply delays it by delay_s.
        """
        if kind not in ("flip_bit", "drop_reply", "late_reply"):
            raise ValueError(f"unknown fault {kind!r}: use flip_bit, drop_reply, late_reply, "
                             "or unplug()/replug()/brownout()")
        self._faults.append(Fault(kind, servo_id, count, delay_s, byte_index, bit))

    def unplug(self, servo_id: int) -> None:
        self._unplugged.add(servo_id)

    def replug(self, servo_id: int) -> None:
        """Plug a servo back: it powers up again (RAM lost), as a real hot-plug does."""
        if servo_id in self._unplugged:
            self._unplugged.discard(servo_id)
            for s in self.servos:
                if s.id == servo_id:
                    s.power_cycle()

    def brownout(self, duration_s: float = 0.05) -> None:
        """The supply dips: every servo resets (torque off, RAM lost) and is deaf for duration."""
        for s in self.servos:
            s.power_cycle()
        self._power_off_until_ns = self.clock.now_ns + int(duration_s * 1e9)
        self._log_event(self.clock.now_ns, "brownout", duration_s=duration_s)

    def _take_fault(self, servo_id: int) -> Fault | None:
        for f in self._faults:
            if f.servo_id is None or f.servo_id == servo_id:
                f.count -= 1
                if f.count <= 0:
                    self._faults.remove(f)
                self.counters.faults_applied += 1
                return f
        return None

    # ---- dispatch ---------------------------------------------------------------------------
    def _listening(self, pkt: Packet, t_ns: int) -> list[DxlServo]:
        if t_ns < self._power_off_until_ns:
            return []
        out = []
        for s in self.servos:
            if s.id in self._unplugged:
                continue
            b = s.baud_bps
            if b is None or abs(b - pkt.line_baud) > 0.03 * b:
                continue   # wrong baud: the servo's UART sees noise, not this packet
            out.append(s)
        return out

    def _servo(self, listening: list[DxlServo], sid: int) -> DxlServo | None:
        for s in listening:
            if s.id == sid:
                return s
        return None

    def _status(self, s: DxlServo, err: int, params: bytes = b"", sid: int | None = None) -> bytes:
        # sid: the ID the instruction addressed; a Write that changes the ID is answered
        # under the old one, as dynamixel_sdk (and Dynamixel Wizard) expect
        return nvc.dxl_status(self.protocol, s.id if sid is None else sid, s.status_error(err),
                              params)

    def _execute(self, pkt: Packet) -> None:
        c = self.counters
        c.packets += 1
        c.by_inst[pkt.inst] = c.by_inst.get(pkt.inst, 0) + 1
        listening = self._listening(pkt, pkt.end_ns)
        self._addressed = pkt.id
        self._reply_baud = pkt.line_baud
        if not pkt.crc_ok:
            c.bad_crc += 1
            s = self._servo(listening, pkt.id)
            # the addressed servo reports the CRC/checksum error (e-manual error tables)
            if s is not None and s.replies_to("write"):
                err = sv.ERR_CRC if self.protocol == 2 else sv.ERR1_CHECKSUM
                self._schedule(pkt, [(s, self._status(s, err))])
            return
        try:
            if self.protocol == 2:
                replies = self._execute2(pkt, listening)
            else:
                replies = self._execute1(pkt, listening)
        except ValueError:
            # a request whose reply cannot be built (a fast read of 0 bytes, a reply longer
            # than a packet can be): bad input from the line, so no reply, as a servo would
            self.counters.refused += 1
            self._log_event(pkt.end_ns, "refused", id=pkt.id, inst=pkt.inst)
            return
        if replies:
            self._schedule(pkt, replies)

    def _unicast_reply(self, s: DxlServo, kind: str, err: int, params: bytes = b""):
        sid = self._addressed
        return [(s, self._status(s, err, params, sid))] if s.replies_to(kind) else []

    def _execute2(self, pkt: Packet, listening: list[DxlServo]):
        inst, p, pid = pkt.inst, pkt.params, pkt.id
        bcast = pid == BROADCAST_ID
        s = None if bcast else self._servo(listening, pid)
        if not bcast and s is None:
            return []
        if inst == INST_PING:
            if bcast:
                return [(x, self._status(x, 0, x.ping_params()))
                        for x in sorted(listening, key=lambda x: x.id)]
            return [(s, self._status(s, 0, s.ping_params()))]
        if inst in (INST_READ, INST_WRITE, INST_REG_WRITE):
            if len(p) < (4 if inst == INST_READ else 3):
                return [] if bcast else self._unicast_reply(s, "write", sv.ERR_DATA_LENGTH)
            addr = p[0] | (p[1] << 8)
            if inst == INST_READ:
                if bcast:
                    return []
                err, data = s.read(addr, p[2] | (p[3] << 8))
                return self._unicast_reply(s, "read", err, data)
            targets = listening if bcast else [s]
            for x in targets:
                err = x.write(addr, p[2:]) if inst == INST_WRITE else x.reg_write(addr, p[2:])
            return [] if bcast else self._unicast_reply(s, "write", err)
        if inst == INST_ACTION:
            for x in (listening if bcast else [s]):
                err = x.action()
            return [] if bcast else self._unicast_reply(s, "write", err)
        if inst == INST_REBOOT:
            if bcast:
                for x in listening:
                    x.reboot()
                return []
            reply = self._unicast_reply(s, "write", 0)   # the status goes out, then it restarts
            s.reboot()
            return reply
        if inst == INST_FACTORY_RESET:
            if bcast:
                return []   # X series refuse a broadcast Factory Reset (no reply either)
            err = s.factory_reset(p[0] if p else sv.RESET_ALL)
            return self._unicast_reply(s, "write", err)
        if inst in (INST_SYNC_READ, INST_FAST_SYNC_READ):
            if not bcast or len(p) < 5:
                return []
            addr, n = p[0] | (p[1] << 8), p[2] | (p[3] << 8)
            if inst == INST_SYNC_READ:
                out = []
                for sid in p[4:]:
                    x = self._servo(listening, sid)
                    if x is not None and x.replies_to("read"):
                        err, data = x.read(addr, n)
                        out.append((x, self._status(x, err, data)))
                return out
            return self._fast_reply([(sid, addr, n) for sid in p[4:]], listening, sync=True)
        if inst == INST_SYNC_WRITE:
            if not bcast or len(p) < 5:
                return []
            addr, n = p[0] | (p[1] << 8), p[2] | (p[3] << 8)
            step = 1 + n
            for k in range(4, len(p) - step + 1, step):
                x = self._servo(listening, p[k])
                if x is not None:
                    x.write(addr, p[k + 1:k + step])
            return []
        if inst in (INST_BULK_READ, INST_FAST_BULK_READ):
            if not bcast:
                return []
            reqs = [(p[k], p[k + 1] | (p[k + 2] << 8), p[k + 3] | (p[k + 4] << 8))
                    for k in range(0, len(p) - 4, 5)]
            if inst == INST_FAST_BULK_READ:
                return self._fast_reply(reqs, listening, sync=False)
            out = []
            for sid, addr, n in reqs:
                x = self._servo(listening, sid)
                if x is not None and x.replies_to("read"):
                    err, data = x.read(addr, n)
                    out.append((x, self._status(x, err, data)))
            return out
        if inst == INST_BULK_WRITE:
            k = 0
            while bcast and k + 5 <= len(p):
                sid, addr, n = p[k], p[k + 1] | (p[k + 2] << 8), p[k + 3] | (p[k + 4] << 8)
                x = self._servo(listening, sid)
                if x is not None:
                    x.write(addr, p[k + 5:k + 5 + n])
                k += 5 + n
            return []
        return [] if bcast else self._unicast_reply(s, "write", sv.ERR_INSTRUCTION)

    def _fast_reply(self, reqs, listening, *, sync: bool):
        """One chained packet; it ends early at the first servo that is not there, so the host
        sees a packet shorter than its LEN (a timeout with bytes: COMM_RX_CORRUPT)."""
        parts, first = [], None
        for sid, addr, n in reqs:
            x = self._servo(listening, sid)
            if x is None or not x.replies_to("read"):
                break
            err, data = x.read(addr, n)
            if len(data) != n:
                data = bytes(n)
            parts.append((x.status_error(err), sid, data))
            first = first or x
        if first is None:
            return []
        if sync:
            n = reqs[0][2]
            pkt = nvc.dxl_fast_reply(bytes(i for _, i, _ in parts), bytes(e for e, _, _ in parts),
                                     b"".join(d for _, _, d in parts), n)
        else:
            pkt = fast_bulk_reply(parts)
        if len(parts) < len(reqs):
            # LEN promises every servo asked; only those up to the missing one sent their part
            want = 1 + sum(4 + r[2] for r in reqs)
            pkt = pkt[:5] + want.to_bytes(2, "little") + pkt[7:]
        return [(first, pkt)]

    def _execute1(self, pkt: Packet, listening: list[DxlServo]):
        inst, p, pid = pkt.inst, pkt.params, pkt.id
        bcast = pid == BROADCAST_ID
        s = None if bcast else self._servo(listening, pid)
        if not bcast and s is None:
            return []
        if inst == INST_PING:
            return [] if bcast else [(s, self._status(s, 0))]
        if inst == INST_READ:
            if bcast:
                return []
            if len(p) < 2:
                return self._unicast_reply(s, "read", sv.ERR1_INSTRUCTION)
            err, data = s.read(p[0], p[1])
            return self._unicast_reply(s, "read", err, data)
        if inst in (INST_WRITE, INST_REG_WRITE):
            if len(p) < 2:
                return [] if bcast else self._unicast_reply(s, "write", sv.ERR1_INSTRUCTION)
            for x in (listening if bcast else [s]):
                err = x.write(p[0], p[1:]) if inst == INST_WRITE else x.reg_write(p[0], p[1:])
            return [] if bcast else self._unicast_reply(s, "write", err)
        if inst == INST_ACTION:
            for x in (listening if bcast else [s]):
                err = x.action()
            return [] if bcast else self._unicast_reply(s, "write", err)
        if inst == INST_FACTORY_RESET:
            if bcast:
                return []
            reply = self._unicast_reply(s, "write", 0)
            s.factory_reset()
            return reply
        if inst == INST_SYNC_WRITE:
            if not bcast or len(p) < 3:
                return []
            addr, n = p[0], p[1]
            step = 1 + n
            for k in range(2, len(p) - step + 1, step):
                x = self._servo(listening, p[k])
                if x is not None:
                    x.write(addr, p[k + 1:k + step])
            return []
        # AX-12A has no Bulk Read (MX series only) and no Reboot: an unknown instruction
        return [] if bcast else self._unicast_reply(s, "write", sv.ERR1_INSTRUCTION)

    # ---- the line ---------------------------------------------------------------------------
    def _schedule(self, pkt: Packet, replies: list[tuple[DxlServo, bytes]]) -> None:
        """Put replies on the line: each after its servo's return delay, one after another."""
        t = pkt.end_ns
        for s, data in replies:
            # the reply goes out at the baud the instruction came in at (a Baud Rate write
            # takes effect after its status packet)
            bns = byte_time_ns(self._reply_baud)
            start = max(t + int(s.return_delay_s * 1e9), self._line_free_ns)
            f = self._take_fault(s.id) if self._faults else None
            note = None
            if f is not None:
                note = f"fault:{f.kind}"
                if f.kind == "drop_reply":
                    self._log_packet("servo", start, data, self.protocol, s.id, None, note)
                    t = start   # the next servo in a chain still gets its turn
                    continue
                if f.kind == "late_reply":
                    start += int(f.delay_s * 1e9)
                elif f.kind == "flip_bit":
                    i = f.byte_index if f.byte_index is not None else len(data) - 3
                    if f.byte_index is None and self.rng is not None:
                        i = int(self.rng.integers(0, len(data)))
                    b = bytearray(data)
                    b[i] ^= 1 << f.bit
                    data = bytes(b)
            seg = _Segment(start, data, bns)
            self._tx.append(seg)
            self._tx.sort(key=lambda g: g.start_ns)
            self._line_free_ns = max(self._line_free_ns, seg.end_ns)
            self.counters.replies += 1
            self._log_packet("servo", seg.end_ns, data, self.protocol, s.id, None, note)
            t = seg.end_ns

    # ---- bus log ----------------------------------------------------------------------------
    # Records wait in a heap until the clock passes their time, so the log is in time order
    # even though a reply is known (and scheduled) before its bytes are on the wire.
    def _log_packet(self, src: str, t_ns: int, raw: bytes, proto: int, pid: int,
                    inst: int | None, note: str | None) -> None:
        if self.log is None:
            return
        rec = {"t_s": round(t_ns * 1e-9, 9), "from": src, "proto": proto, "id": pid,
               "bytes": raw.hex()}
        if inst is not None:
            rec["inst"] = inst
        if note:
            rec["note"] = note
        self._log_seq += 1
        heapq.heappush(self._log_heap, (t_ns, self._log_seq, rec))

    def _log_event(self, t_ns: int, event: str, **kw) -> None:
        if self.log is not None:
            self._log_seq += 1
            heapq.heappush(self._log_heap, (t_ns, self._log_seq,
                                            {"t_s": round(t_ns * 1e-9, 9), "event": event, **kw}))

    def _flush_log(self, now_ns: int) -> None:
        h = self._log_heap
        while h and h[0][0] <= now_ns:
            self.log.write(json.dumps(heapq.heappop(h)[2]) + "\n")

    def flush_log(self) -> None:
        """Write every pending record, future ones included (at the end of a run)."""
        if self.log is not None:
            self._flush_log(1 << 62)

    # ---- convenience for lockstep callers ---------------------------------------------------
    def transact(self, data: bytes, *, wait_s: float, line_baud: int | None = None) -> bytes:
        """Write a packet, advance the clock by wait_s, return what came back (tests, benches)."""
        self.host_write(data, line_baud=line_baud)
        self.advance_s(wait_s)
        return self.host_read()


def sync_writes_in_log(path, addr: int) -> list[tuple[float, int, int]]:
    """(t_s, servo id, value) of every value a host's Protocol 2.0 Sync Write put at `addr`,
    read from a bus log (--bus-log): e.g. addr 116, Goal Position of the X series, gives
    every goal the firmware sent. Values are little-endian signed, of the write's length."""
    from pathlib import Path

    out = []
    for line in Path(path).read_text().splitlines():
        rec = json.loads(line)
        if rec.get("from") != "host" or rec.get("proto") != 2 or \
                rec.get("inst") != INST_SYNC_WRITE:
            continue
        frames, _ = nvc.dxl_parse(bytes.fromhex(rec["bytes"]))
        for f in frames:
            p = bytes(f["params"])
            if len(p) < 4 or int.from_bytes(p[0:2], "little") != addr:
                continue
            n = int.from_bytes(p[2:4], "little")
            for off in range(4, len(p) - n + 1, n + 1):
                out.append((rec["t_s"], p[off],
                            int.from_bytes(p[off + 1:off + 1 + n], "little", signed=True)))
    return out
