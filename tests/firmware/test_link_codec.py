"""The host link: nervo.host.robot.link (Python) against firmware/core/nv_link.c (through
nervo._nvcore), on good frames and on a corpus of bad ones, and LinkClient against a fake
firmware that speaks the protocol as docs/host_link.md says."""
from __future__ import annotations

import struct
import zlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervo import _nvcore as c
from nervo.host.robot import link


def c_events(data: bytes) -> list:
    out = []
    for ev in c.link_decode(data):
        if ev[0] == "frame":
            out.append(link.Frame(ev[1], ev[2], ev[3], ev[4]))
        else:
            out.append(link.Refused(link.Err(ev[1]), ev[2], ev[3], ev[4], ev[5]))
    return out


payloads = st.one_of(st.binary(max_size=link.MAX_PAYLOAD),
                     st.lists(st.sampled_from([0, 1, 0xFF]), max_size=link.MAX_PAYLOAD).map(bytes),
                     st.integers(250, 256).map(lambda n: bytes([7]) * n))


@settings(max_examples=200, deadline=None)
@given(cmd=st.integers(0, 255), seq=st.integers(0, 0xFFFF), payload=payloads)
def test_python_and_c_encode_the_same_bytes_and_both_decode_them(cmd, seq, payload):
    wire = link.encode_frame(cmd, seq, payload)
    assert wire == c.link_encode(cmd, seq, payload)
    assert 0 not in wire[:-1] and wire[-1] == 0
    want = [link.Frame(link.VERSION, cmd, seq, payload)]
    assert link.Decoder().feed(wire) == want == c_events(wire)
    assert link.cobs_decode(wire[:-1]) == link.frame_bytes(cmd, seq, payload)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=700))
def test_cobs_matches_c(data):
    enc = link.cobs_encode(data)
    assert enc == c.cobs_encode(data)
    assert link.cobs_decode(enc) == data


def _raw(version=link.VERSION, cmd=1, seq=9, payload=b"abc", length=None, crc_fix=0):
    n = len(payload) if length is None else length
    body = b"NL" + struct.pack("<BBHH", version, cmd, seq, n) + payload
    return link.cobs_encode(body + struct.pack("<I", zlib.crc32(body) ^ crc_fix)) + b"\x00"


GOOD = link.encode_frame(link.Cmd.INFO, 5, b"ok")

CORPUS = {
    "truncated": (link.encode_frame(link.Cmd.UPLOAD_CHUNK, 3, bytes(range(1, 60)))[:30] + b"\x00",
                  link.Err.TRUNCATED),
    "truncated-short": (b"\x03NL\x00", link.Err.TRUNCATED),
    "oversized-length-field": (_raw(payload=bytes(10), length=300), link.Err.OVERSIZE),
    "oversized-bytes": (_raw(payload=bytes(400), length=400), link.Err.OVERSIZE),
    "bad-crc": (_raw(crc_fix=0x10), link.Err.CRC),
    "wrong-version": (_raw(version=3, seq=0), link.Err.VERSION),
    "protocol-1": (_raw(version=1, seq=0), link.Err.VERSION),
    "length-too-small": (_raw(payload=b"abcdef", length=2), link.Err.LENGTH),
    "length-too-large": (_raw(payload=b"ab", length=6), link.Err.TRUNCATED),
    "wrong-magic": (link.cobs_encode(b"XL" + bytes(10)) + b"\x00", link.Err.MAGIC),
}


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_corpus_frame_is_refused_with_its_code_by_both_and_the_next_frame_decodes(name):
    wire, code = CORPUS[name]
    py = link.Decoder().feed(wire + GOOD)
    assert py == c_events(wire + GOOD)
    assert isinstance(py[0], link.Refused) and py[0].code == code
    assert py[1] == link.Frame(link.VERSION, link.Cmd.INFO, 5, b"ok")


def test_wrong_version_refusal_keeps_seq_and_the_answer_names_both_versions():
    (ev,) = c_events(_raw(version=3, seq=0, cmd=link.Cmd.INFO))
    assert ev.header_known and ev.version == 3 and ev.seq == 0 and ev.cmd == link.Cmd.INFO
    text = c.link_version_text(3)
    assert text == link.version_text(3)
    assert "host speaks link protocol 3" in text and "this firmware speaks 2" in text
    reply = c.link_encode_error(0, link.Cmd.INFO, link.Err.VERSION, text)
    assert reply == link.encode_frame(link.Cmd.ERROR, 0, link.error_payload(link.Cmd.INFO, link.Err.VERSION, text))


def test_error_texts_match_c():
    for code in link.Err:
        assert c.link_strerror(int(code)) == link.ERROR_TEXT[code]


@settings(max_examples=100, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=80), st.just(b"\x00"), st.just(GOOD),
                          st.just(GOOD[:-3] + b"\x00")), max_size=12).map(b"".join))
def test_random_lines_give_the_same_events_in_python_and_c(line):
    assert link.Decoder().feed(line) == c_events(line)


def test_info_payload_packed_by_c_reads_in_python():
    fields = {"fw_major": 0, "fw_minor": 4, "fw_patch": 2, "run_state": 2, "stop_reason": 0,
              "active_slot": 1, "n_joints": 8, "n_terminals": 12, "body_name_hash": 0x89ABCDEF,
              "board": "teensy41",
              "slots": [{"valid": False}, {"valid": True, "seq": 3, "len": 1500, "crc": 0x1234}]}
    p = c.link_info_pack(fields)
    info = link.Info.unpack(p)
    assert (info.fw_minor, info.active_slot, info.body_name_hash, info.board) == (4, 1, 0x89ABCDEF, "teensy41")
    assert info.slots[1] == link.SlotInfo(True, 3, 1500, 0x1234) and not info.slots[0].valid
    assert info.max_chunk == link.MAX_CHUNK
    assert info.pack() == p
    with pytest.raises(ValueError):
        link.Info.unpack(p[:-1])
    # protocol 2: the boot slot, each slot's state, the running gait's CRC
    fields.update(boot_slot=1, active_crc=0xFEEDF00D,
                  slots=[{"valid": True, "state": link.SLOT_STORED, "seq": 4},
                         {"valid": True, "seq": 3, "len": 1500, "crc": 0x1234}])
    p = c.link_info_pack(fields)
    info = link.Info.unpack(p)
    assert (info.boot_slot, info.active_crc) == (1, 0xFEEDF00D)
    assert info.slots[0].state == link.SLOT_STORED and info.slots[1].state == link.SLOT_BOOTABLE
    assert len(p) == 49 + len("teensy41") and info.pack() == p


# --- the client against a fake firmware ----------------------------------------------------

class FakeFirmware:
    """Answers like the firmware should: sessions open with seq 0, a repeated seq gets the last
    reply again, uploads are acked with the next offset. drop_replies loses replies on the way."""

    def __init__(self, drop_replies=()):
        self.dec = link.Decoder()
        self.out = bytearray()
        self.last_seq = None
        self.last_reply = b""
        self.drop = set(drop_replies)
        self.n_replies = 0
        self.image = bytearray()
        self.size = 0
        self.acted = []

    def write(self, data: bytes) -> int:
        for ev in self.dec.feed(data):
            self._handle(ev)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self.out[:size])
        del self.out[:size]
        return out

    def _send(self, wire: bytes) -> None:
        self.n_replies += 1
        self.last_reply = wire
        if self.n_replies not in self.drop:
            self.out += wire

    def _handle(self, ev) -> None:
        if isinstance(ev, link.Refused):
            self._send(link.encode_frame(link.Cmd.ERROR, max(ev.seq, 0), link.error_payload(max(ev.cmd, 0), ev.code)))
            return
        if ev.seq != 0 and self.last_seq is not None and ev.seq == self.last_seq:
            self.n_replies += 1
            if self.n_replies not in self.drop:
                self.out += self.last_reply
            return
        if ev.seq != 0 and (self.last_seq is None or ev.seq != self.last_seq + 1):
            self._send(link.encode_frame(link.Cmd.ERROR, ev.seq, link.error_payload(ev.cmd, link.Err.SEQUENCE)))
            return
        self.last_seq = ev.seq
        self.acted.append(ev.cmd)
        reply = b""
        if ev.cmd == link.Cmd.INFO:
            reply = link.Info(board="fake").pack()
        elif ev.cmd == link.Cmd.UPLOAD_BEGIN:
            self.size, _ = struct.unpack("<II", ev.payload)
            self.image = bytearray()
            reply = struct.pack("<HB", 100, 1)
        elif ev.cmd == link.Cmd.UPLOAD_CHUNK:
            (off,) = struct.unpack_from("<I", ev.payload)
            assert off == len(self.image)
            self.image += ev.payload[4:]
            reply = struct.pack("<I", len(self.image))
        elif ev.cmd == link.Cmd.UPLOAD_COMMIT:
            reply = struct.pack("<BI", 1, 2)
        elif ev.cmd == link.Cmd.START:
            self._send(link.encode_frame(link.Cmd.ERROR, ev.seq, link.error_payload(ev.cmd, link.Err.STATE, "no gait loaded")))
            return
        self._send(link.encode_frame(ev.cmd | link.REPLY, ev.seq, reply))


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        self.t += 0.01
        return self.t


def test_client_uploads_and_retries_a_lost_reply_without_the_firmware_acting_twice():
    fw = FakeFirmware(drop_replies={4})   # the ack of the third request (2nd chunk) is lost
    cl = link.LinkClient(fw, timeout_s=0.05, clock=FakeClock())
    assert cl.info().board == "fake"
    image = bytes(range(256)) * 2
    seen = []
    slot, seq = cl.upload(image, progress=lambda done, total: seen.append(done))
    assert (slot, seq) == (1, 2)
    assert bytes(fw.image) == image   # the retried chunk was not appended twice
    assert seen[-1] == len(image)
    assert fw.acted.count(link.Cmd.UPLOAD_CHUNK) == 6


def test_client_collects_telemetry_records_and_skips_garbage():
    rec = bytes(range(1, 30))

    class Streaming:
        def __init__(self):
            self.out = bytearray(b"\x13\x37\x00" + link.encode_frame(link.Cmd.TELEMETRY_DATA, 0, rec)
                                 + link.encode_frame(link.Cmd.TELEMETRY_DATA, 1, rec)[:-4] + b"\x00"
                                 + link.encode_frame(link.Cmd.TELEMETRY_DATA, 2, rec))

        def write(self, data):
            return len(data)

        def read(self, size=1):
            out = bytes(self.out[:size])
            del self.out[:size]
            return out

    cl = link.LinkClient(Streaming(), clock=FakeClock())
    recs = cl.read_telemetry(0.5)
    assert recs == [rec, rec]
    # "13 37 00" is a COBS block cut short, like the frame cut before its CRC
    assert [r.code for r in cl.refused] == [link.Err.TRUNCATED, link.Err.TRUNCATED]


def test_client_raises_the_firmware_error_with_its_text():
    cl = link.LinkClient(FakeFirmware(), timeout_s=0.05, clock=FakeClock())
    with pytest.raises(link.RemoteError, match="no gait loaded") as e:
        cl.start()
    assert e.value.code == link.Err.STATE


def test_client_times_out_with_a_hint():
    class Silent:
        def write(self, data):
            return len(data)

        def read(self, size=1):
            return b""

    cl = link.LinkClient(Silent(), timeout_s=0.05, retries=1, clock=FakeClock())
    with pytest.raises(link.LinkTimeout, match="is the board connected"):
        cl.info()


# --- the client against the firmware's own link server (nv_link_server.c) ------------------

class CServerPort:
    """The C link server behind a port; drop_replies loses whole reply batches."""

    def __init__(self, drop_replies=()):
        self.board = c.link_server_new(8192)
        self.out = bytearray()
        self.drop = set(drop_replies)
        self.writes = 0

    def write(self, data: bytes) -> int:
        self.writes += 1
        rep = c.link_server_feed(self.board, data)
        if self.writes not in self.drop:
            self.out += rep
        return len(data)

    def read(self, size: int = 1) -> bytes:
        out = bytes(self.out[:size])
        del self.out[:size]
        return out


def test_client_uploads_to_the_c_server_and_the_image_boots():
    port = CServerPort(drop_replies={3})   # the first chunk's ack is lost: a retry follows
    cl = link.LinkClient(port, timeout_s=0.05, clock=FakeClock())
    info = cl.info()
    assert info.board == "python-ram" and not info.slots[0].valid
    image = bytes((i * 7 + 3) & 0xFF for i in range(1000))
    slot, seq = cl.upload(image)
    assert (slot, seq) == (0, 1)
    # COMMIT stores the image; only ACTIVATE makes it the boot gait (docs/storage.md)
    assert c.link_server_boot_slot(port.board) is None
    info = cl.info()
    # INFO gives the image's own CRC: its last 4 bytes (for a gait image, its CRC-32)
    crc = struct.unpack("<I", image[-4:])[0]
    assert info.slots[0] == link.SlotInfo(True, 1, len(image), crc, link.SLOT_STORED)
    assert info.boot_slot == 0xFF
    cl.activate(0)
    assert c.link_server_boot_slot(port.board) == (0, 2, image)
    assert cl.info().slots[0] == link.SlotInfo(True, 2, len(image), crc, link.SLOT_BOOTABLE)
    # a second upload goes to the other slot and is stored; ACTIVATE makes it the boot gait
    assert cl.upload(image[::-1]) == (1, 3)
    assert c.link_server_boot_slot(port.board)[:2] == (0, 2)
    cl.activate(1)
    assert c.link_server_boot_slot(port.board)[2] == image[::-1]
    cl.activate(0)
    assert c.link_server_boot_slot(port.board)[:2] == (0, 5)
    with pytest.raises(link.RemoteError) as e:
        cl.start()   # this board serves no robot commands
    assert e.value.code == link.Err.COMMAND


def test_c_server_answers_another_version_with_both_versions():
    board = c.link_server_new()
    for other in (1, 3):
        rep = c.link_server_feed(board, link.encode_frame(link.Cmd.INFO, 0, b"", version=other))
        (ev,) = link.Decoder().feed(rep)
        assert ev.cmd == link.Cmd.ERROR and ev.payload[0] == link.Err.VERSION
        assert ev.payload[2:].decode() == link.version_text(other)


def test_c_server_refuses_an_upload_larger_than_a_slot():
    cl = link.LinkClient(CServerPort(), timeout_s=0.05, clock=FakeClock())
    with pytest.raises(link.RemoteError, match="larger than a storage slot"):
        cl.upload(bytes(5000))
