"""`nervo bench bus`: the wire arithmetic against docs/field_notes.md, the JSON fields, and that
the bytes the firmware really put on the simulated bus per tick are the ones the arithmetic counts.
Rates are in simulated time (lockstep); nothing here depends on the machine's speed."""
import json

import pytest

from nervo.cli import main
from nervo.sim.bus import bench_bus as bb


def test_wire_bytes_match_field_notes_12_servos():
    # docs/field_notes.md "Bus budget": sync write 74 B, fast sync read 26 B + 104 B reply (4-byte
    # present position), 204 B ~ 2.0 ms ~ 490 Hz at 1 Mbps, return delay 0
    assert bb.sync_write_bytes(12, 4) == 74
    assert bb.fast_sync_read_request_bytes(12) == 26
    assert bb.fast_sync_read_reply_bytes(12, 4) == 104
    assert bb.cycle_bytes(12, present_bytes=4)["total"] == 204
    assert bb.wire_cycle_us(12, 1_000_000, present_bytes=4) == pytest.approx(2040.0)
    assert bb.wire_limit_hz(12, 1_000_000, present_bytes=4) == pytest.approx(490.2, abs=0.1)


def test_wire_limit_counts_return_delay_once_and_scales_with_baud():
    base = bb.wire_cycle_us(8, 1_000_000)
    # the 10-byte present block the firmware reads: 54 + 22 + 120 B
    assert bb.cycle_bytes(8) == {"sync_write": 54, "fast_sync_read_request": 22,
                                 "fast_sync_read_reply": 120, "total": 196}
    assert base == pytest.approx(1960.0)
    assert bb.wire_cycle_us(8, 1_000_000, return_delay_us=500) == pytest.approx(2460.0)
    assert bb.wire_cycle_us(8, 2_000_000) == pytest.approx(980.0)
    with pytest.raises(ValueError):
        bb.wire_cycle_us(0, 1_000_000)


def test_sync_read_fallback_costs_a_status_packet_and_a_return_delay_per_servo():
    # n status packets of 11 + 10 bytes instead of one chained 8 + 14 n reply
    assert bb.sync_read_reply_bytes(8, 10) == 168
    assert bb.cycle_bytes(8, read="sync_read")["total"] == 54 + 22 + 168
    assert bb.wire_cycle_us(8, 1_000_000, return_delay_us=500, read="sync_read") == \
        pytest.approx(2440.0 + 8 * 500)
    with pytest.raises(ValueError):
        bb.cycle_bytes(8, read="bulk")


@pytest.fixture(scope="module")
def bench_result():
    pytest.importorskip("mujoco")
    from nervo.host.errors import NervoError
    from nervo.sim.robot.firmware_build import find_firmware

    try:
        find_firmware()
    except NervoError as exc:
        pytest.skip(f"no posix firmware: {exc}")
    return bb


def test_bench_bus_json_and_measured_bytes(bench_result, capsys):
    assert main(["bench", "bus", "quadruped_xl330", "--servos", "8,12", "--seconds", "0.1",
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["baud"] == 1_000_000
    assert [c["servos"] for c in res["cases"]] == [8, 12]
    for c in res["cases"]:
        assert {"servos", "loop_hz", "wire_limit_hz", "ratio", "bytes_per_cycle"} <= set(c)
        n = c["servos"]
        assert c["wire_bytes_per_cycle"] == bb.cycle_bytes(n)["total"]
        assert c["wire_limit_hz"] == pytest.approx(bb.wire_limit_hz(n, 1_000_000), abs=0.01)
        # what the firmware put on the bus and got back, per tick, is exactly that packet set
        assert c["bytes_per_cycle"] == pytest.approx(c["wire_bytes_per_cycle"], abs=0.5)
        assert c["ticks"] > 10
        # simulated time: the loop cannot beat the wire, and it got close to it
        assert 0.9 <= c["ratio"] <= 1.0 + 1e-6
        assert c["ratio"] == pytest.approx(c["loop_hz"] / c["wire_limit_hz"], abs=1e-3)
    assert res["cases"][0]["added_servos"] == 0 and res["cases"][1]["added_servos"] == 4


def test_bench_bus_rejects_bad_options(capsys):
    assert main(["bench", "bus", "quadruped_xl330", "--servos", "8,x"]) == 2
    assert "--servos" in capsys.readouterr().err
    assert main(["bench", "bus", "quadruped_xl330", "--servos", "20"]) == 2
    assert main(["bench", "bus", "quadruped_xl330", "--baud", "12345"]) == 2


def test_bench_bus_at_57600_keeps_fast_sync_read(bench_result, capsys):
    # At 57600 bit/s a byte takes 174 us, so a request's own time on the wire and the Sync
    # Writes still queued ahead of it (arming writes goals, Torque Enable, goals: 24 ms) are
    # longer than the bus margin. The firmware's timeouts used to leave both out: the START
    # probe timed out, every servo fell back to Sync Read, and reads timed out at arming while
    # the writes were still going out, so the loop re-armed over and over (nv_dxl.c send()).
    assert main(["bench", "bus", "quadruped_xl330", "--servos", "8", "--baud", "57600",
                 "--seconds", "0.4", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["baud"] == 57600
    (c,) = res["cases"]
    assert c["read"] == "fast_sync_read"          # the probe at START succeeded
    assert c["firmware_state"] == 2               # running, not re-arming in soft start
    assert c["wire_limit_hz"] == pytest.approx(bb.wire_limit_hz(8, 57600), abs=0.01)
    assert c["bytes_per_cycle"] == pytest.approx(c["wire_bytes_per_cycle"], abs=0.5)
    assert c["ticks"] >= 10
    assert 0.9 <= c["ratio"] <= 1.0 + 1e-6
