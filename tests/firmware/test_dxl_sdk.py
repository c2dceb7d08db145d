"""The C DYNAMIXEL packets (firmware/core/nv_dxl.c) against dynamixel_sdk's, byte for byte.

dynamixel_sdk runs on a fake PortHandler that keeps what the SDK writes and hands it what a
C-built servo reply says, so both directions are checked: C instruction == SDK instruction,
and the SDK accepts (and decodes) the C status packets; the C parser decodes SDK packets.
"""
from __future__ import annotations

import dynamixel_sdk as sdk
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nervo import _nvcore as c


class CapturePort(sdk.PortHandler):
    """A PortHandler without a serial port: writes are captured, reads come from `replies`."""

    def __init__(self) -> None:
        super().__init__("/dev/null")
        self.written: list[bytes] = []
        self.replies = bytearray()
        self.baudrate = 1_000_000
        self.tx_time_per_byte = 0.01

    def clearPort(self) -> None:
        pass

    def writePort(self, packet) -> int:
        self.written.append(bytes(packet))
        return len(packet)

    def readPort(self, length: int) -> bytes:
        out = bytes(self.replies[:length])
        del self.replies[:length]
        return out

    def setPacketTimeout(self, packet_length) -> None:
        pass

    def setPacketTimeoutMillis(self, msec) -> None:
        pass

    def isPacketTimeout(self) -> bool:
        return not self.replies


ph2 = sdk.PacketHandler(2.0)
ph1 = sdk.PacketHandler(1.0)

# Bytes that exercise stuffing: FF FF FD appears often.
stuffy = st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x55, 0x01]), min_size=1, max_size=24).map(bytes)


def sdk_tx(fn, *args, proto=2) -> bytes:
    port = CapturePort()
    getattr(ph2 if proto == 2 else ph1, fn)(port, *args)
    assert len(port.written) == 1
    return port.written[0]


def sdk_stuffed(wire: bytes) -> bytes:
    """The packet dynamixel_sdk means to send: its own addStuffing, then its own CRC.

    dynamixel_sdk 4.1.0's txPacket calls addStuffing(txpacket) and drops the result; when
    stuffing lengthens the packet, addStuffing builds a new list, so the SDK puts the
    *unstuffed* packet on the wire (docs/dynamixel.md). Its stuffer itself follows the
    e-manual, so it is the oracle here; for packets without FF FF FD this is the wire bytes.
    """
    pkt = ph2.addStuffing(list(wire))
    crc = ph2.updateCRC(0, pkt, len(pkt) - 2)
    pkt[-2], pkt[-1] = crc & 0xFF, crc >> 8
    return bytes(pkt)


def test_ping_and_read_vectors_match_sdk_and_field_notes():
    assert c.dxl_ping(2, 1) == bytes.fromhex("FFFFFD0001030001194E") == _sdk_ping_bytes(1)
    assert c.dxl_read(2, 1, 132, 4) == bytes.fromhex("FFFFFD000107000284000400 1D15".replace(" ", ""))
    assert c.dxl_read(2, 1, 132, 4) == sdk_tx("readTx", 1, 132, 4)


def _sdk_ping_bytes(dxl_id: int) -> bytes:
    port = CapturePort()
    port.replies += c.dxl_status(2, dxl_id, 0, bytes([0xB0, 0x04, 0x26]))
    model, result, error = ph2.ping(port, dxl_id)
    assert (model, result, error) == (1200, sdk.COMM_SUCCESS, 0)
    return port.written[0]


def test_c_status_packets_are_what_the_sdk_accepts():
    # ping reply of ID 1, model 1200, firmware 0x26 (docs/field_notes.md vector)
    reply = c.dxl_status(2, 1, 0, bytes([0xB0, 0x04, 0x26]))
    assert reply == bytes.fromhex("FFFFFD0001070055 00B00426DED4".replace(" ", ""))
    # a read reply whose data needs stuffing, decoded by the SDK
    port = CapturePort()
    port.replies += c.dxl_status(2, 3, 0, bytes([0xFF, 0xFF, 0xFD, 0x7F]))
    data, result, error = ph2.readTxRx(port, 3, 132, 4)
    assert result == sdk.COMM_SUCCESS and error == 0
    assert bytes(data) == bytes([0xFF, 0xFF, 0xFD, 0x7F])
    # the hardware-error (Alert) bit comes through as the SDK reads it
    port = CapturePort()
    port.replies += c.dxl_status(2, 3, 0x80, b"")
    result, error = ph2.reboot(port, 3)
    assert result == sdk.COMM_SUCCESS and error == 0x80
    assert port.written[0] == c.dxl_reboot(3)


@settings(max_examples=150, deadline=None)
@given(dxl_id=st.integers(0, 252), addr=st.integers(0, 0xFFFF), data=stuffy)
def test_write_matches_sdk_including_stuffing(dxl_id, addr, data):
    ours = c.dxl_write(2, dxl_id, addr, data)
    assert ours == sdk_stuffed(sdk_tx("writeTxOnly", dxl_id, addr, len(data), list(data)))
    frames, counts = c.dxl_parse(ours)
    assert len(frames) == 1 and counts["bad_crc"] == 0
    assert frames[0]["params"] == addr.to_bytes(2, "little") + data


@settings(max_examples=100, deadline=None)
@given(ids=st.lists(st.integers(0, 252), min_size=1, max_size=12, unique=True),
       addr=st.integers(0, 0xFFFF), length=st.integers(0, 0xFFFF), fast=st.booleans())
def test_sync_read_and_fast_sync_read_match_sdk(ids, addr, length, fast):
    ours = c.dxl_sync_read(addr, length, bytes(ids), fast)
    assert ours == sdk_tx("syncReadTx", addr, length, list(ids), len(ids), fast)


@settings(max_examples=100, deadline=None)
@given(ids=st.lists(st.integers(0, 252), min_size=1, max_size=8, unique=True),
       addr=st.integers(0, 0x3FF), width=st.sampled_from([1, 2, 4]), data=st.data())
def test_sync_write_matches_sdk_including_stuffing(ids, addr, width, data):
    payload = data.draw(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x12]), min_size=width * len(ids),
                                 max_size=width * len(ids)).map(bytes))
    param = []
    for k, i in enumerate(ids):
        param += [i] + list(payload[k * width:(k + 1) * width])
    ours = c.dxl_sync_write(2, addr, width, bytes(ids), payload)
    assert ours == sdk_stuffed(sdk_tx("syncWriteTxOnly", addr, width, param, len(param)))


def test_fast_sync_read_vector_from_field_notes():
    assert c.dxl_sync_read(132, 4, bytes([3, 7, 4]), True) == bytes.fromhex(
        "FFFFFD00FE0A008A840004000307 0420F2".replace(" ", ""))


def test_fast_sync_read_reply_is_what_the_sdk_decodes():
    ids = [3, 7, 4]
    data = bytes([1, 2, 3, 4, 0xFF, 0xFF, 0xFD, 0xFD, 9, 10, 11, 12])
    reply = c.dxl_fast_reply(bytes(ids), bytes([0, 0, 0]), data, 4)
    port = CapturePort()
    group = sdk.GroupSyncRead(port, ph2, 132, 4)
    for i in ids:
        assert group.addParam(i)
    port.replies += reply
    assert group.fastSyncRead() == sdk.COMM_SUCCESS
    assert port.written[0] == c.dxl_sync_read(132, 4, bytes(ids), True)
    for k, i in enumerate(ids):
        assert group.getData(i, 132, 4) == int.from_bytes(data[4 * k:4 * k + 4], "little")
    # and our own split gives the same, unstuffed
    split = c.dxl_fast_reply_split(reply, bytes(ids), 4)
    assert [s["data"] for s in split] == [data[0:4], data[4:8], data[8:12]]


def test_c_parser_reads_sdk_packets_after_noise():
    line = b"\x00\xff\x13\xff\xff\xfd" + sdk_stuffed(
        sdk_tx("writeTxOnly", 7, 0x1FF, 4, [0xFF, 0xFF, 0xFD, 0x00]))
    frames, counts = c.dxl_parse(line)
    assert len(frames) == 1
    assert frames[0]["id"] == 7 and frames[0]["inst"] == 0x03
    assert frames[0]["params"] == bytes([0xFF, 0x01, 0xFF, 0xFF, 0xFD, 0x00])
    assert counts["junk_bytes"] == 6


# --- Protocol 1.0 ---------------------------------------------------------------------------

def test_protocol_1_packets_match_sdk():
    port = CapturePort()
    # the SDK's 1.0 ping reads the model number (address 0) after the ping: AX-12A is 12
    port.replies += c.dxl_status(1, 1, 0, b"") + c.dxl_status(1, 1, 0, bytes([12, 0]))
    model, result, error = ph1.ping(port, 1)
    assert (model, result, error) == (12, sdk.COMM_SUCCESS, 0)
    assert port.written[0] == c.dxl_ping(1, 1) == bytes.fromhex("FFFF010201FB")
    assert port.written[1] == c.dxl_read(1, 1, 0, 2)
    assert c.dxl_read(1, 1, 0x2B, 1) == sdk_tx("readTx", 1, 0x2B, 1, proto=1)
    assert c.dxl_write(1, 5, 30, bytes([0x00, 0x02])) == sdk_tx("writeTxOnly", 5, 30, 2, [0, 2], proto=1)
    ids, d = bytes([0, 1, 2, 3]), bytes(range(16))
    param = []
    for k, i in enumerate(ids):
        param += [i] + list(d[4 * k:4 * k + 4])
    assert c.dxl_sync_write(1, 0x1E, 4, ids, d) == sdk_tx("syncWriteTxOnly", 0x1E, 4, param, len(param), proto=1)


def test_protocol_1_status_read_by_sdk():
    port = CapturePort()
    port.replies += c.dxl_status(1, 4, 0x04, bytes([0x20, 0x01]))   # overheating bit
    data, result, error = ph1.readTxRx(port, 4, 36, 2)
    assert result == sdk.COMM_SUCCESS and error == 0x04 and list(data) == [0x20, 0x01]
    frames, _ = c.dxl_parse(c.dxl_status(1, 4, 0x04, bytes([0x20, 0x01])), 1)
    assert frames[0]["status"]["alert"] is True


def test_builders_refuse_reserved_ids_and_bad_arguments():
    with pytest.raises(ValueError):
        c.dxl_ping(2, 0xFD)
    with pytest.raises(ValueError):
        c.dxl_read(2, 300, 0, 1)
    with pytest.raises(ValueError):
        c.dxl_sync_write(2, 116, 4, bytes([1, 2]), bytes(7))


def test_timeout_formula():
    # 12-servo Sync Read of 4 bytes at 1 Mbps, return delay 500 us, margin 1 ms
    assert c.dxl_timeout_us(baud=1_000_000, return_delay_us=500, margin_us=1000,
                            reply_bytes=12 * 15, n_replies=12) == 12 * 500 + 1800 + 1000
