"""LinkClient's reading and retry rules (docs/host_link.md), each test named after the bug it
holds down. The firmware end is the C link server (nv_link_server.c through nervo._nvcore)
behind a port that behaves like pyserial: read(n) waits for n bytes or its timeout. Time is a
fake clock, so "waited the timeout" is counted, never measured."""
from __future__ import annotations

import struct
import zlib

import pytest

from nervo import _nvcore as c
from nervo.host.robot import link

READ_TIMEOUT_S = 0.05


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class SerialLike:
    """pyserial's contract over the C server: in_waiting, and read(n) returns n bytes at once
    if they are there, else what came by the end of its timeout (counted in .timeouts)."""

    def __init__(self, clock: Clock, *, board=None, damage=lambda k, data: data):
        self.clock = clock
        self.board = board if board is not None else c.link_server_new(8192)
        self.out = bytearray()
        self.writes: list[bytes] = []
        self.damage = damage
        self.timeouts = 0
        self.extra = b""          # bytes the "firmware" sends right after its next reply

    @property
    def in_waiting(self) -> int:
        return len(self.out)

    def write(self, data: bytes) -> int:
        self.writes.append(bytes(data))
        data = self.damage(len(self.writes), bytes(data))
        self.out += c.link_server_feed(self.board, data) + self.extra
        self.extra = b""
        return len(data)

    def read(self, size: int = 1) -> bytes:
        if len(self.out) < size:
            self.timeouts += 1
            self.clock.t += READ_TIMEOUT_S
        out = bytes(self.out[:size])
        del self.out[:size]
        return out


def client(port: SerialLike, **kw) -> link.LinkClient:
    return link.LinkClient(port, timeout_s=1.0, clock=port.clock, **kw)


def test_bug_request_waited_the_full_read_timeout_for_every_reply():
    port = SerialLike(Clock())
    cl = client(port)
    cl.info()
    image = bytes((i * 29 + 5) & 0xFF for i in range(2000))
    assert cl.upload(image) == (0, 1)
    cl.activate(0)
    assert c.link_server_boot_slot(port.board) == (0, 2, image)
    # every reply was taken as soon as it was there: no read ever sat out its timeout
    # (the old read(256) waited READ_TIMEOUT_S on each of the 12 replies)
    assert port.timeouts == 0 and port.clock.t == 0.0


def test_bug_frames_after_the_reply_in_the_same_read_were_dropped():
    port = SerialLike(Clock())
    cl = client(port)
    recs = [bytes([1, k]) * 10 for k in range(3)]
    # the reply and, in the same burst, two records and the first half of a third
    third = link.encode_frame(link.Cmd.TELEMETRY_DATA, 2, recs[2])
    port.extra = (link.encode_frame(link.Cmd.TELEMETRY_DATA, 0, recs[0])
                  + link.encode_frame(link.Cmd.TELEMETRY_DATA, 1, recs[1]) + third[:7])
    cl.info()
    assert cl.telemetry == recs[:2]
    port.out += third[7:]
    assert cl.read_telemetry(0.2) == recs
    assert cl.telemetry == []


def test_bug_frames_after_the_reply_are_kept_for_the_next_request():
    port = SerialLike(Clock())
    cl = client(port)
    cl.info()
    # a late duplicate of the INFO reply and a telemetry record arrive with the next reply
    rec = b"\x01" * 28
    port.extra = link.encode_frame(link.Cmd.TELEMETRY_DATA, 0, rec)
    cl.info()
    assert cl.telemetry == [rec]
    assert cl.info().board == "python-ram"


def flip_in(write_numbers):
    """Damage the frames of the given writes: one bit flipped inside the COBS data."""
    def damage(k, data):
        if k not in write_numbers:
            return data
        b = bytearray(data)
        i = len(b) - 4
        b[i] ^= 0x10 if b[i] not in (0x10,) else 0x20
        return bytes(b)
    return damage


def frame_seqs(writes):
    out = []
    for w in writes:
        for ev in link.Decoder().feed(w):
            out.append((ev.cmd, ev.seq) if isinstance(ev, link.Frame) else ("bad", ev.seq))
    return out


def test_bug_a_frame_refused_by_the_decoder_used_up_its_sequence_number():
    # writes: 1 INFO, 2 UPLOAD_BEGIN, 3 chunk 0, 4 chunk 1 (damaged), 5 its resend, ...
    port = SerialLike(Clock(), damage=flip_in({4}))
    cl = client(port)
    cl.info()
    image = bytes((i * 13 + 1) & 0xFF for i in range(600))
    assert cl.upload(image) == (0, 1)          # no RemoteError: resent transparently
    cl.activate(0)
    assert c.link_server_boot_slot(port.board) == (0, 2, image)
    assert cl.line_resends == 1
    seqs = frame_seqs(port.writes)
    assert seqs[3] == seqs[4] == (link.Cmd.UPLOAD_CHUNK, 3)   # the same frame, the same seq
    assert [s for _, s in seqs] == [0, 1, 2, 3, 3, 4, 5, 6]   # 6: ACTIVATE
    assert cl.refused == []


def test_bug_line_errors_are_retried_only_a_bounded_number_of_times():
    port = SerialLike(Clock(), damage=flip_in(set(range(2, 100))))
    cl = client(port, line_retries=2)
    cl.info()
    with pytest.raises(link.RemoteError) as e:
        cl.start()
    assert e.value.code == link.Err.CRC
    assert len(port.writes) == 1 + 3           # the first try and two resends
    assert cl.seq is None                      # the refused seq was never taken: reopen
    port.damage = flip_in(set())
    assert cl.info().board == "python-ram"
    assert frame_seqs(port.writes[-1:]) == [(link.Cmd.INFO, 0)]


def test_real_refusals_still_raise_at_once():
    port = SerialLike(Clock())
    cl = client(port)
    cl.info()
    with pytest.raises(link.RemoteError) as e:
        cl.start()                             # this board serves no robot commands
    assert e.value.code == link.Err.COMMAND
    with pytest.raises(link.RemoteError) as e:
        cl.upload(bytes(9000))                 # larger than a slot
    assert e.value.code == link.Err.PAYLOAD
    assert len(port.writes) == 3 and cl.line_resends == 0


def test_info_slot_crc_is_the_gait_image_crc_not_the_residue():
    port = SerialLike(Clock())
    cl = client(port)
    body = bytes(range(200))
    image = body + struct.pack("<I", zlib.crc32(body))   # as a gait image ends
    cl.info()
    cl.upload(image)
    s = cl.info().slots[0]
    assert s.crc == zlib.crc32(body) != 0x2144DF1C
    assert zlib.crc32(image) == 0x2144DF1C               # what INFO reported before the fix


def test_info_with_bytes_after_the_board_name_still_parses():
    info = link.Info(board="posix", run_state=2)
    assert link.Info.unpack(info.pack() + b"\x05later") == info
    with pytest.raises(ValueError):
        link.Info.unpack(info.pack()[:-1])


def test_status_payload_round_trip():
    s = link.Status(3, 3, 7, 0x80, 12345, "a servo reported a hardware error [servo ID 7]")
    assert link.Status.unpack(s.pack()) == s
    assert link.Status.unpack(bytes([0, 0, 0xFF, 0]) + bytes(4)).stop_servo_id is None
    with pytest.raises(ValueError):
        link.Status.unpack(b"\x00" * 7)


def test_a_telemetry_stream_does_not_hold_a_request_past_its_timeout():
    class Chatty:
        """Sends telemetry records forever and never answers."""

        def __init__(self):
            self.k = 0

        def write(self, data):
            return len(data)

        def read(self, size=1):
            self.k += 1
            return link.encode_frame(link.Cmd.TELEMETRY_DATA, self.k & 0xFFFF, b"\x01" * 28)

    clock = Clock()

    def tick():
        clock.t += 0.01
        return clock.t

    cl = link.LinkClient(Chatty(), timeout_s=0.1, retries=1, clock=tick)
    with pytest.raises(link.LinkTimeout):
        cl.info()
    assert 10 <= len(cl.telemetry) <= 30
