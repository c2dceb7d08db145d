"""The simulated bus (sim/bus/dxl_bus.py) in simulated time: framing, byte timing, return delay,
status return level, every instruction of both protocols, every error code, faults, the log.

Instruction packets are built by the C core (nervo._nvcore, the firmware's own builders) and
replies are decoded by its parser, so these tests also hold the bus to the firmware's bytes.
"""
from __future__ import annotations

import io
import json

import numpy as np
import pytest

from nervo import _nvcore as c
from nervo.sim.bus import dxl_servo as sv
from nervo.sim.bus.dxl_bus import (BROADCAST_ID, DxlBus, SimClock, byte_time_ns, fast_bulk_reply)
from nervo.sim.bus.dxl_control_table import AX_12A, XL330_M288, XL430_W250
from nervo.sim.bus.dxl_servo import DxlServo

US = 1000  # ns


def u32(v: int) -> bytes:
    return (v & 0xFFFFFFFF).to_bytes(4, "little")


def make_bus(n=3, model=XL330_M288, baud=1_000_000, rd=None, **kw):
    servos = [DxlServo(model, k + 1, baud_bps=baud) for k in range(n)]
    if rd is not None:
        for s in servos:
            s.set("return_delay_time", rd)
    return DxlBus(servos, protocol=model.protocol, baud=baud, **kw), servos


def replies(bus, wait_s=0.01, proto=2):
    bus.advance_s(wait_s)
    frames, counts = c.dxl_parse(bus.host_read(), proto)
    return [f["status"] for f in frames], counts


def ask(bus, pkt, wait_s=0.01, proto=2):
    bus.host_write(pkt)
    return replies(bus, wait_s, proto)


# ---- timing ---------------------------------------------------------------------------------

def test_byte_time_is_ten_bits():
    assert byte_time_ns(1_000_000) == 10 * US
    assert byte_time_ns(57600) == 173611
    bus, _ = make_bus(1)
    assert bus.wire_time_s(204) == pytest.approx(2.04e-3)   # docs/field_notes.md: 12-servo cycle


def test_ping_reply_arrives_after_wire_time_and_return_delay():
    bus, _ = make_bus(1)                     # return delay 250 -> 500 us
    ping = c.dxl_ping(2, 1)                  # 10 bytes, 100 us at 1 Mbps
    reply = bytes.fromhex("FFFFFD0001070055 00B00426DED4".replace(" ", ""))
    bus.host_write(ping)
    done = (100 + 500 + 140) * US
    bus.advance_to_ns(done - 1)              # the last byte is still on the wire
    assert bus.host_read() == reply[:-1]
    bus.advance_to_ns(done)
    assert bus.host_read() == reply[-1:]
    assert bus.idle()


def test_return_delay_zero_and_baud_scale_the_timing():
    bus, _ = make_bus(1, baud=57600, rd=0)
    bus.host_write(c.dxl_ping(2, 1))
    t = 24 * byte_time_ns(57600)
    bus.advance_to_ns(t - 1)
    assert len(bus.host_read()) == 13
    bus.advance_to_ns(t)
    assert len(bus.host_read()) == 1


def test_sync_read_costs_one_return_delay_per_servo():
    bus, servos = make_bus(3)                 # 500 us each
    pkt = c.dxl_sync_read(132, 4, bytes([1, 2, 3]))
    bus.host_write(pkt)
    t = len(pkt) * 10 * US
    for k in range(3):
        t += 500 * US + 15 * 10 * US          # a status with 4 data bytes is 15 bytes
    bus.advance_to_ns(t - 1)
    assert len(bus.host_read()) == 3 * 15 - 1
    bus.advance_to_ns(t)
    assert bus.host_read()[-1:] and bus.idle()


def test_fast_sync_read_is_one_packet_after_one_return_delay():
    bus, _ = make_bus(3)
    pkt = c.dxl_sync_read(132, 4, bytes([3, 1, 2]), True)
    bus.host_write(pkt)
    want = c.dxl_fast_reply(bytes([3, 1, 2]), bytes(3), u32(2048) * 3, 4)
    bus.advance_to_ns((len(pkt) + len(want)) * 10 * US + 500 * US)
    got = bus.host_read()
    assert got == want
    split = c.dxl_fast_reply_split(got, bytes([3, 1, 2]), 4)
    assert [d["id"] for d in split] == [3, 1, 2]


# ---- framing --------------------------------------------------------------------------------

def test_junk_split_packets_and_inter_byte_timeout():
    bus, _ = make_bus(1, rd=0)
    ping = c.dxl_ping(2, 1)
    st, _ = ask(bus, b"\x00\xff\x12" + ping)
    assert [s["id"] for s in st] == [1] and bus.counters.junk_bytes == 3
    bus.host_write(ping[:5])
    bus.advance_s(1e-3)                       # a 1 ms pause: the servo keeps the bytes
    st, _ = ask(bus, ping[5:])
    assert len(st) == 1
    bus.host_write(ping[:5])
    bus.advance_s(2e-3)                       # 2 ms > 1.5 ms: the partial packet is dropped
    st, _ = ask(bus, ping[5:])
    assert st == [] and bus.counters.gap_drops == 1
    st, _ = ask(bus, ping)
    assert len(st) == 1
    for b in c.dxl_read(2, 1, 132, 4):         # one byte a write, as a byte-at-a-time UART
        bus.host_write(bytes([b]))
    st, _ = replies(bus)
    assert st[0]["data"] == u32(2048)


def test_stuffed_and_unstuffed_parameters():
    bus, servos = make_bus(1, rd=0)
    for k in range(4):                        # Indirect Data 1..4 -> Profile Acceleration
        servos[0].write(168 + 2 * k, (108 + k).to_bytes(2, "little"))
    # FF FF FD in the data: the C builder stuffs it, the servo unstuffs it
    pkt = c.dxl_write(2, 1, 208, b"\xff\xff\xfd\x00")
    assert b"\xff\xff\xfd\xfd" in pkt
    st, _ = ask(bus, pkt)
    assert st[0]["error"] == 0 and servos[0].read(108, 4)[1] == b"\xff\xff\xfd\x00"
    st, _ = ask(bus, c.dxl_read(2, 1, 108, 4))    # the reply is stuffed, the C parser unstuffs
    assert st[0]["data"] == b"\xff\xff\xfd\x00"
    # the same kind of data unstuffed, LEN and CRC over it (dynamixel_sdk 4.1.0's packets)
    body = bytes([0xFF, 0xFF, 0xFD, 0x00, 1, 9, 0, 3, 208, 0, 0xFF, 0xFF, 0xFD, 0x01])
    st, _ = ask(bus, body + c.crc16_dxl(body).to_bytes(2, "little"))
    assert st[0]["error"] == 0 and servos[0].read(108, 4)[1] == b"\xff\xff\xfd\x01"


# ---- Protocol 2.0 instructions --------------------------------------------------------------

def test_ping_read_write_protocol2():
    bus, servos = make_bus(3, rd=0)
    st, _ = ask(bus, c.dxl_ping(2, 2))
    assert st[0]["data"] == bytes([0xB0, 0x04, 0x26]) and st[0]["id"] == 2
    st, _ = ask(bus, c.dxl_ping(2, BROADCAST_ID))
    assert [s["id"] for s in st] == [1, 2, 3]
    st, _ = ask(bus, c.dxl_read(2, 3, 0, 2))
    assert st[0]["data"] == (1200).to_bytes(2, "little")
    st, _ = ask(bus, c.dxl_write(2, 3, 65, b"\x01"))
    assert st[0]["error"] == 0 and servos[2].get("led") == 1
    st, _ = ask(bus, c.dxl_ping(2, 9))
    assert st == []
    st, _ = ask(bus, c.dxl_write(2, BROADCAST_ID, 65, b"\x00"))
    assert st == [] and [s.get("led") for s in servos] == [0, 0, 0]


def test_write_that_changes_the_id_answers_under_the_old_one():
    bus, servos = make_bus(1, rd=0)
    st, _ = ask(bus, c.dxl_write(2, 1, 7, b"\x05"))
    assert st[0]["id"] == 1 and servos[0].id == 5
    assert ask(bus, c.dxl_ping(2, 5))[0][0]["id"] == 5


def test_reg_write_action_reboot_factory_reset():
    bus, servos = make_bus(2, rd=0)
    for sid in (1, 2):
        st, _ = ask(bus, c.dxl_packet(2, sid, 0x04, bytes([65, 0, 1])))
        assert st[0]["error"] == 0
    assert [s.get("led") for s in servos] == [0, 0]
    st, _ = ask(bus, c.dxl_packet(2, BROADCAST_ID, 0x05, b""))
    assert st == [] and [s.get("led") for s in servos] == [1, 1]
    st, _ = ask(bus, c.dxl_packet(2, 1, 0x05, b""))
    assert st[0]["err_num"] == sv.ERR_INSTRUCTION          # nothing registered
    st, _ = ask(bus, c.dxl_reboot(1))
    assert st[0]["error"] == 0 and servos[0].get("led") == 0
    servos[1].set("id", 2)
    servos[1].set("return_delay_time", 0)
    servos[1].set("baud_rate", 3)
    st, _ = ask(bus, c.dxl_packet(2, 2, 0x06, bytes([0x02])))  # keep ID and baud
    assert st[0]["error"] == 0 and servos[1].get("return_delay_time") == 250
    st, _ = ask(bus, c.dxl_packet(2, 2, 0x06, bytes([0x07])))
    assert st[0]["err_num"] == sv.ERR_DATA_RANGE


def test_sync_write_bulk_write_bulk_read_fast_bulk_read():
    bus, servos = make_bus(3, rd=0)
    ids = bytes([1, 2, 3])
    ask(bus, c.dxl_sync_write(2, 64, 1, ids, b"\x01\x01\x01"))
    assert all(s.torque_on for s in servos)
    ask(bus, c.dxl_sync_write(2, 116, 4, ids, u32(1000) + u32(2000) + u32(3000)))
    assert [s.get("goal_position") for s in servos] == [1000, 2000, 3000]
    # bulk write: a different item per servo
    p = bytes([1, 65, 0, 1, 0, 1]) + bytes([3, 116, 0, 4, 0]) + u32(2500)
    st, _ = ask(bus, c.dxl_packet(2, BROADCAST_ID, 0x93, p))
    assert st == [] and servos[0].get("led") == 1 and servos[2].get("goal_position") == 2500
    req = bytes([2, 0, 0, 2, 0]) + bytes([1, 116, 0, 4, 0]) + bytes([3, 146, 0, 1, 0])
    st, _ = ask(bus, c.dxl_packet(2, BROADCAST_ID, 0x92, req))
    assert [(s["id"], s["data"]) for s in st] == [
        (2, (1200).to_bytes(2, "little")), (1, u32(1000)), (3, bytes([25]))]
    bus.host_write(c.dxl_packet(2, BROADCAST_ID, 0x9A, req))
    bus.advance_s(0.01)
    want = fast_bulk_reply([(0, 2, (1200).to_bytes(2, "little")), (0, 1, u32(1000)),
                            (0, 3, bytes([25]))])
    assert bus.host_read() == want
    frames, counts = c.dxl_parse(want, 2)
    assert counts["bad_crc"] == 0 and frames[0]["id"] == BROADCAST_ID


def test_fast_bulk_reply_matches_the_c_fast_sync_reply_for_equal_lengths():
    ids, data = bytes([3, 7, 4]), bytes(range(12))
    want = c.dxl_fast_reply(ids, bytes(3), data, 4)
    got = fast_bulk_reply([(0, i, data[4 * k:4 * k + 4]) for k, i in enumerate(ids)])
    assert got == want


def test_status_return_level_controls_replies():
    bus, servos = make_bus(1, rd=0)
    servos[0].write(68, b"\x01")
    assert ask(bus, c.dxl_write(2, 1, 65, b"\x01"))[0] == []
    assert len(ask(bus, c.dxl_read(2, 1, 65, 1))[0]) == 1
    assert len(ask(bus, c.dxl_sync_read(65, 1, b"\x01"))[0]) == 1
    servos[0].write(68, b"\x00")
    assert ask(bus, c.dxl_read(2, 1, 65, 1))[0] == []
    assert ask(bus, c.dxl_sync_read(65, 1, b"\x01", True))[0] == []
    assert len(ask(bus, c.dxl_ping(2, 1))[0]) == 1


def test_every_protocol2_error_code_and_the_alert_bit():
    bus, servos = make_bus(1, rd=0)
    s = servos[0]
    codes = {}
    codes[sv.ERR_INSTRUCTION] = ask(bus, c.dxl_packet(2, 1, 0x10, b""))[0]      # Clear: not here
    bad = bytearray(c.dxl_ping(2, 1))
    bad[-1] ^= 1
    codes[sv.ERR_CRC] = ask(bus, bytes(bad))[0]
    codes[sv.ERR_DATA_RANGE] = ask(bus, c.dxl_write(2, 1, 9, b"\xff"))[0]
    codes[sv.ERR_DATA_LENGTH] = ask(bus, c.dxl_write(2, 1, 116, b"\x00"))[0]
    codes[sv.ERR_DATA_LIMIT] = ask(bus, c.dxl_write(2, 1, 116, u32(5000)))[0]
    codes[sv.ERR_ACCESS] = ask(bus, c.dxl_write(2, 1, 132, u32(0)))[0]
    s.temperature_c = 99.0
    bus.advance_s(0.001)
    codes[sv.ERR_RESULT_FAIL] = ask(bus, c.dxl_write(2, 1, 64, b"\x01"))[0]
    for code, st in codes.items():
        assert len(st) == 1 and st[0]["err_num"] == code, code
    assert codes[sv.ERR_RESULT_FAIL][0]["alert"] and not codes[sv.ERR_ACCESS][0]["alert"]
    st, _ = ask(bus, c.dxl_read(2, 1, 70, 1))
    assert st[0]["alert"] and st[0]["err_num"] == 0 and st[0]["data"] == bytes([0x04])


# ---- Protocol 1.0 ---------------------------------------------------------------------------

def test_protocol1_instructions_and_error_bits():
    bus, servos = make_bus(3, model=AX_12A, rd=0)
    st, _ = ask(bus, c.dxl_ping(1, 2), proto=1)
    assert st[0]["id"] == 2 and st[0]["data"] == b""
    st, _ = ask(bus, c.dxl_read(1, 2, 0, 3), proto=1)
    assert st[0]["data"] == bytes([12, 0, 0x18])
    st, _ = ask(bus, c.dxl_write(1, 1, 25, b"\x01"), proto=1)
    assert st[0]["error"] == 0 and servos[0].get("led") == 1
    ask(bus, c.dxl_sync_write(1, 30, 2, bytes([1, 2, 3]), bytes([0, 1, 0, 2, 0, 3])), proto=1)
    assert [s.get("goal_position") for s in servos] == [256, 512, 768]
    st, _ = ask(bus, c.dxl_packet(1, 3, 0x04, bytes([25, 1])), proto=1)
    assert st[0]["error"] == 0 and servos[2].get("registered") == 1
    assert ask(bus, c.dxl_packet(1, BROADCAST_ID, 0x05, b""), proto=1)[0] == []
    assert servos[2].get("led") == 1
    st, _ = ask(bus, c.dxl_write(1, 1, 30, (2000).to_bytes(2, "little")), proto=1)
    assert st[0]["error"] == sv.ERR1_RANGE
    st, _ = ask(bus, c.dxl_packet(1, 1, 0x92, b"\x00"), proto=1)     # no Bulk Read on AX
    assert st[0]["error"] == sv.ERR1_INSTRUCTION
    bad = bytearray(c.dxl_ping(1, 1))
    bad[-1] ^= 0x40
    st, _ = ask(bus, bytes(bad), proto=1)
    assert st[0]["error"] == sv.ERR1_CHECKSUM
    servos[1].set("return_delay_time", 9)
    st, _ = ask(bus, c.dxl_packet(1, 2, 0x06, b""), proto=1)          # Reset
    assert st[0]["error"] == 0 and servos[1].get("return_delay_time") == 250 and servos[1].id == 1
    servos[0].write(24, b"\x01")
    servos[0].temperature_c = 90.0
    bus.advance_s(0.001)
    st, _ = ask(bus, c.dxl_read(1, 1, 24, 1), proto=1)
    assert st[0]["error"] == sv.ERR1_OVERHEAT and st[0]["data"] == b"\x00"


# ---- bus-level behaviour --------------------------------------------------------------------

def test_servo_at_another_baud_does_not_hear():
    bus, servos = make_bus(2, rd=0)
    servos[1].set("baud_rate", 1)            # 57600
    bus.host_write(c.dxl_ping(2, BROADCAST_ID))   # at the bus's 1 Mbps
    st, _ = replies(bus)
    assert [s["id"] for s in st] == [1]
    bus.host_write(c.dxl_ping(2, BROADCAST_ID), line_baud=57600)
    st, _ = replies(bus, 0.05)
    assert [s["id"] for s in st] == [2]


def test_mixed_protocols_are_refused():
    with pytest.raises(ValueError, match="one protocol a bus"):
        DxlBus([DxlServo(XL330_M288, 1), DxlServo(AX_12A, 2)], protocol=2)


def test_faults_drop_flip_late_unplug_brownout():
    bus, servos = make_bus(3, rd=0)
    bus.inject("drop_reply", 2)
    st, _ = ask(bus, c.dxl_ping(2, BROADCAST_ID))
    assert [s["id"] for s in st] == [1, 3]
    bus.inject("flip_bit", 1)
    st, counts = ask(bus, c.dxl_ping(2, 1))
    assert st == [] and counts["bad_crc"] == 1
    bus.inject("late_reply", 3, delay_s=0.02)
    bus.host_write(c.dxl_ping(2, 3))
    bus.advance_s(0.019)
    assert bus.host_read() == b""
    bus.advance_s(0.002)
    assert len(c.dxl_parse(bus.host_read(), 2)[0]) == 1
    bus.unplug(2)
    assert ask(bus, c.dxl_ping(2, 2))[0] == []
    pkt = c.dxl_sync_read(132, 4, bytes([1, 2, 3]), True)
    bus.host_write(pkt)
    bus.advance_s(0.01)
    short = bus.host_read()
    assert short[5:7] == (1 + 3 * 8).to_bytes(2, "little") and len(short) == 8 + 8
    servos[1].set("led", 1)
    bus.replug(2)
    assert servos[1].get("led") == 0 and len(ask(bus, c.dxl_ping(2, 2))[0]) == 1
    servos[0].write(64, b"\x01")
    bus.brownout(0.01)
    assert not servos[0].torque_on
    assert ask(bus, c.dxl_ping(2, 1), wait_s=0.002)[0] == []
    bus.advance_s(0.01)
    assert len(ask(bus, c.dxl_ping(2, 1))[0]) == 1
    assert bus.counters.faults_applied == 3


def test_flip_bit_with_a_generator_is_repeatable():
    def run():
        bus, _ = make_bus(1, rd=0, rng=np.random.default_rng(7))
        bus.inject("flip_bit", None, count=3)
        out = []
        for _ in range(3):
            bus.host_write(c.dxl_ping(2, 1))
            bus.advance_s(0.01)
            out.append(bus.host_read())
        return out
    a, b = run(), run()
    assert a == b and all(x != bytes.fromhex("FFFFFD000107005500B00426DED4") for x in a)


def test_bus_log_is_time_ordered_json_lines_and_repeatable():
    def run():
        log = io.StringIO()
        bus, _ = make_bus(4, log=log)
        for _ in range(3):
            bus.host_write(c.dxl_sync_read(132, 4, bytes([1, 2, 3, 4])))
            bus.advance_s(0.005)
            bus.host_read()
            bus.host_write(c.dxl_sync_write(2, 116, 4, bytes([1, 2, 3, 4]), u32(2048) * 4))
            bus.advance_s(0.001)
        bus.flush_log()
        return log.getvalue()
    text = run()
    recs = [json.loads(x) for x in text.splitlines()]
    assert [r["t_s"] for r in recs] == sorted(r["t_s"] for r in recs)
    assert sum(r["from"] == "servo" for r in recs) == 12
    assert sum(r["from"] == "host" for r in recs) == 6
    assert recs[0]["inst"] == 0x82 and recs[1]["from"] == "servo"
    assert run() == text


def test_servos_step_in_simulated_time():
    bus, servos = make_bus(1, rd=0)
    ask(bus, c.dxl_write(2, 1, 64, b"\x01"))
    ask(bus, c.dxl_write(2, 1, 116, u32(3000)))
    clock = bus.clock
    t0 = clock.now_ns
    bus.advance_s(1.0)
    assert clock.now_ns - t0 == 1_000_000_000
    st, _ = ask(bus, c.dxl_read(2, 1, 132, 4))
    assert st[0]["data"] == u32(3000)
    with pytest.raises(ValueError, match="cannot go back"):
        SimClock(5).set_ns(4)


def test_xl430_load_register_and_broadcast_ping_of_a_mixed_x_bus():
    servos = [DxlServo(XL330_M288, 1), DxlServo(XL430_W250, 2)]   # factory baud 57600
    bus = DxlBus(servos, protocol=2, baud=57600)
    st, _ = ask(bus, c.dxl_ping(2, BROADCAST_ID))
    assert [int.from_bytes(s["data"][:2], "little") for s in st] == [1200, 1060]
    servos[1].plant.external_load = 0.5
    servos[1].write(64, b"\x01")
    bus.advance_s(0.01)
    st, _ = ask(bus, c.dxl_read(2, 2, 126, 2))
    assert int.from_bytes(st[0]["data"], "little", signed=True) == 500   # 0.1 % units


# ---- bad input from the line never raises ---------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as hst  # noqa: E402

INSTS = [0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08, 0x10, 0x82, 0x83, 0x8A, 0x92, 0x93, 0x9A, 0x55]


@settings(max_examples=150, deadline=None)
@given(proto=hst.sampled_from([1, 2]), sid=hst.sampled_from([1, 2, 3, 0xFE, 0xFC, 0]),
       inst=hst.sampled_from(INSTS), params=hst.binary(max_size=40), junk=hst.binary(max_size=12))
def test_random_packets_and_junk_never_raise(proto, sid, inst, params, junk):
    model = XL330_M288 if proto == 2 else AX_12A
    bus, servos = make_bus(3, model=model, rd=0)
    pkt = c.dxl_packet(proto, sid, inst, params)
    bus.host_write(junk + pkt + junk[:3])
    bus.advance_s(0.02)
    out = bus.host_read()
    frames, counts = c.dxl_parse(out, proto)
    assert counts["bad_crc"] == 0                   # whatever the servos send is well formed
    assert all(f["id"] in (1, 2, 3, 0xFE) for f in frames)
    for s in servos:
        assert s.read(0, 2)[1] == model.model_number.to_bytes(2, "little")


def test_unbuildable_replies_are_refused_quietly():
    bus, _ = make_bus(3, rd=0)
    st, _ = ask(bus, c.dxl_sync_read(0, 0, bytes([1, 2]), True))      # 0 bytes: Data Length
    assert len(st) == 1 and st[0]["err_num"] == sv.ERR_DATA_LENGTH
    st, _ = ask(bus, c.dxl_sync_read(0, 2000, bytes([1, 2, 3]), True))  # 6 kB: no packet
    assert st == [] and bus.counters.refused == 1
    assert len(ask(bus, c.dxl_ping(2, 1))[0]) == 1


def test_a_late_reply_does_not_hold_back_the_hosts_next_packet():
    bus, _ = make_bus(2, rd=0)
    bus.inject("late_reply", 1, delay_s=0.05)
    bus.host_write(c.dxl_ping(2, 1))
    bus.advance_s(0.001)
    assert bus.host_read() == b""                 # the host gives up on servo 1 ...
    end = bus.host_write(c.dxl_ping(2, 2))        # ... and asks servo 2 at once
    assert end == bus.clock.now_ns + 10 * 10 * US
    # replies never overlap (no collision model): servo 2 queues behind the late one
    bus.advance_s(0.001)
    assert bus.host_read() == b""
    bus.advance_s(0.05)
    assert [f["id"] for f in c.dxl_parse(bus.host_read(), 2)[0]] == [1, 2]


def test_sync_writes_in_log_reads_back_the_goals_a_host_sent(tmp_path):
    """The bus log helper the HIL tests use: every (id, value) of a Sync Write at one address,
    with its time; other addresses and other instructions are left out."""
    import json

    from nervo import _nvcore
    from nervo.sim.bus.dxl_bus import sync_writes_in_log

    goals = _nvcore.dxl_sync_write(2, 116, 4, bytes([1, 2]), (2048).to_bytes(4, "little") +
                                   (-5).to_bytes(4, "little", signed=True))
    other = _nvcore.dxl_sync_write(2, 64, 1, bytes([1, 2]), b"\x01\x01")
    log = tmp_path / "bus.jsonl"
    log.write_text("\n".join(json.dumps(r) for r in (
        {"t_s": 0.5, "from": "host", "proto": 2, "id": 254, "bytes": goals.hex(), "inst": 0x83},
        {"t_s": 0.6, "from": "host", "proto": 2, "id": 254, "bytes": other.hex(), "inst": 0x83},
        {"t_s": 0.7, "from": "servo", "proto": 2, "id": 1, "bytes": goals.hex()},
        {"t_s": 0.8, "event": "brownout", "duration_s": 0.1})) + "\n")
    assert sync_writes_in_log(log, 116) == [(0.5, 1, 2048), (0.5, 2, -5)]
    assert sync_writes_in_log(log, 64) == [(0.6, 1, 1), (0.6, 2, 1)]
