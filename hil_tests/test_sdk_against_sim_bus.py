"""dynamixel_sdk, the official client, against `nervo sim-bus` on a pty.

Every test starts the real command in a subprocess and talks to it through the SDK exactly as
to a U2D2 with servos behind it. The SDK uses wall-clock timeouts (34 ms and more a reply), so
nothing here asserts on time: a test waits for a state (a servo reaching its goal) with a
generous bound and asserts on the state.
"""
from __future__ import annotations

import json
import signal
import time

import pytest

from nervo.host.servo import servo_tools
from nervo.host.bodies.manifest import BODIES_DIR, load_manifest

N = 12
# Reply timeouts budget this much "USB latency" (dynamixel_sdk's formula: 2 x latency + 2 ms):
# the sim-bus shares two cores with other work, and a 34 ms deadline is missed now and then.
LATENCY_MS = 50.0
ADDR_TORQUE, ADDR_GOAL, ADDR_PRESENT, ADDR_HW_ERROR = 64, 116, 132, 70


def wait_until(fn, timeout_s=5.0):
    t_end = time.monotonic() + timeout_s
    while True:
        v = fn()
        if v or time.monotonic() > t_end:
            return v
        time.sleep(0.02)


@pytest.fixture
def bus12(tmp_path, start_sim_bus, many_servo_manifest):
    m = many_servo_manifest(tmp_path / "bus12.json", N)
    return start_sim_bus(str(m))


def test_protocol2_ping_read_write_sync_bulk_on_12_ids(bus12, dxl, open_sdk_port):
    port = open_sdk_port(dxl, bus12.port)
    ph = dxl.PacketHandler(2.0)
    for sid in range(1, N + 1):
        model, comm, err = ph.ping(port, sid)
        assert (model, comm, err) == (1200, dxl.COMM_SUCCESS, 0)
    _, comm, _ = ph.ping(port, N + 1)
    assert comm == dxl.COMM_RX_TIMEOUT
    found, comm = ph.broadcastPing(port)
    assert comm == dxl.COMM_SUCCESS and sorted(found) == list(range(1, N + 1))
    assert all(v == [1200, 0x26] for v in found.values())

    # sync write: torque on everywhere, then one goal per servo
    sw = dxl.GroupSyncWrite(port, ph, ADDR_TORQUE, 1)
    for sid in range(1, N + 1):
        assert sw.addParam(sid, [1])
    assert sw.txPacket() == dxl.COMM_SUCCESS
    goals = {sid: 2048 + 40 * sid - 260 for sid in range(1, N + 1)}
    sw = dxl.GroupSyncWrite(port, ph, ADDR_GOAL, 4)
    for sid, g in goals.items():
        sw.addParam(sid, list(g.to_bytes(4, "little")))
    assert sw.txPacket() == dxl.COMM_SUCCESS

    sr = dxl.GroupSyncRead(port, ph, ADDR_PRESENT, 4)
    for sid in goals:
        sr.addParam(sid)

    def all_there():
        return sr.txRxPacket() == dxl.COMM_SUCCESS and all(
            sr.getData(sid, ADDR_PRESENT, 4) == g for sid, g in goals.items())
    assert wait_until(all_there), {sid: sr.getData(sid, ADDR_PRESENT, 4) for sid in goals}

    assert sr.fastSyncRead() == dxl.COMM_SUCCESS
    assert {sid: sr.getData(sid, ADDR_PRESENT, 4) for sid in goals} == goals

    br = dxl.GroupBulkRead(port, ph)
    for sid in range(1, N + 1):
        if sid % 3 == 0:
            assert br.addParam(sid, 0, 2)              # model number
        elif sid % 3 == 1:
            assert br.addParam(sid, ADDR_PRESENT, 4)
        else:
            assert br.addParam(sid, 146, 1)            # present temperature
    for read in (br.txRxPacket, br.fastBulkRead):
        assert read() == dxl.COMM_SUCCESS
        for sid in range(1, N + 1):
            if sid % 3 == 0:
                assert br.getData(sid, 0, 2) == 1200
            elif sid % 3 == 1:
                assert br.getData(sid, ADDR_PRESENT, 4) == goals[sid]
            else:
                assert 20 <= br.getData(sid, 146, 1) <= 30

    # single read/write, reg write + action
    assert ph.write4ByteTxRx(port, 5, ADDR_GOAL, 2100) == (dxl.COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 5, ADDR_GOAL) == (2100, dxl.COMM_SUCCESS, 0)
    assert ph.regWriteTxRx(port, 6, 65, 1, [1]) == (dxl.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 6, 65) == (0, dxl.COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 6, 69) == (1, dxl.COMM_SUCCESS, 0)   # registered
    assert ph.action(port, 6) == dxl.COMM_SUCCESS   # the SDK waits for no status here
    assert wait_until(lambda: ph.read1ByteTxRx(port, 6, 65)[0] == 1)
    port.closePort()

    lines = [json.loads(x) for x in bus12.log_path.read_text().splitlines()]
    times = [r["t_s"] for r in lines if "t_s" in r]
    assert times == sorted(times) and len(lines) > 40
    assert {r["from"] for r in lines if "from" in r} == {"host", "servo"}


def test_protocol1_ax12a_on_12_ids(tmp_path, start_sim_bus, dxl, many_servo_manifest,
                                   open_sdk_port):
    m = many_servo_manifest(tmp_path / "ax.json", N, servo_model="AX-12A")
    bus = start_sim_bus(str(m), "--protocol", "1")
    port = open_sdk_port(dxl, bus.port)
    ph = dxl.PacketHandler(1.0)
    for sid in range(1, N + 1):
        assert ph.ping(port, sid) == (12, dxl.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 3, 25, 1) == (dxl.COMM_SUCCESS, 0)          # LED
    assert ph.read1ByteTxRx(port, 3, 25) == (1, dxl.COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 3, 30, 2000) == (dxl.COMM_SUCCESS, 0x08)    # Range Error
    sw = dxl.GroupSyncWrite(port, ph, 24, 1)
    for sid in range(1, N + 1):
        sw.addParam(sid, [1])
    assert sw.txPacket() == dxl.COMM_SUCCESS
    goals = {sid: 400 + 10 * sid for sid in range(1, N + 1)}
    sw = dxl.GroupSyncWrite(port, ph, 30, 2)
    for sid, g in goals.items():
        sw.addParam(sid, [g & 0xFF, g >> 8])
    assert sw.txPacket() == dxl.COMM_SUCCESS
    assert wait_until(lambda: all(ph.read2ByteTxRx(port, sid, 36)[0] == g
                                  for sid, g in goals.items()))
    # AX-12A has neither Sync Read nor Bulk Read (MX series only): the SDK says so or times out
    # (dynamixel_sdk 4.1.0's GroupBulkRead cannot run Protocol 1.0 at all: it passes 1.0's
    # bulkReadTx one argument too many, a TypeError; so the packet handler is called directly)
    assert ph.bulkReadTx(port, [2, 1, 36], 3) == dxl.COMM_SUCCESS
    assert ph.readRx(port, 1, 2)[1] == dxl.COMM_RX_TIMEOUT
    assert dxl.GroupSyncRead(port, ph, 36, 2).txRxPacket() == dxl.COMM_NOT_AVAILABLE
    port.closePort()


def test_eeprom_refused_while_torque_on_and_range_errors(start_sim_bus, dxl, open_sdk_port):
    bus = start_sim_bus("frog")
    port = open_sdk_port(dxl, bus.port)
    ph = dxl.PacketHandler(2.0)
    assert ph.write1ByteTxRx(port, 1, ADDR_TORQUE, 1) == (dxl.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 7, 9) == (dxl.COMM_SUCCESS, 7)           # Access Error
    assert ph.ping(port, 1)[1] == dxl.COMM_SUCCESS and ph.ping(port, 9)[1] == dxl.COMM_RX_TIMEOUT
    assert ph.write1ByteTxRx(port, 1, 9, 255) == (dxl.COMM_SUCCESS, 7)         # still locked
    assert ph.write1ByteTxRx(port, 1, ADDR_TORQUE, 0) == (dxl.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 9, 255) == (dxl.COMM_SUCCESS, 4)         # Data Range
    assert ph.write4ByteTxRx(port, 1, ADDR_GOAL, 5000) == (dxl.COMM_SUCCESS, 6)  # Data Limit
    assert ph.write2ByteTxRx(port, 1, ADDR_GOAL, 100) == (dxl.COMM_SUCCESS, 5)   # Data Length
    assert ph.write1ByteTxRx(port, 1, ADDR_PRESENT, 0) == (dxl.COMM_SUCCESS, 5)
    assert ph.write4ByteTxRx(port, 1, ADDR_PRESENT, 0) == (dxl.COMM_SUCCESS, 7)  # read only
    assert ph.write1ByteTxRx(port, 1, 7, 9) == (dxl.COMM_SUCCESS, 0)
    assert ph.ping(port, 9) == (1200, dxl.COMM_SUCCESS, 0)
    port.closePort()
    # Ctrl-C stops it cleanly: exit code 0, the port file removed, a summary on stderr
    assert bus.stop(signal.SIGINT) == 0
    assert not bus.port_file.exists() and "packets" in bus.proc.stderr.read()


def test_hardware_errors_need_a_reboot(start_sim_bus, dxl, open_sdk_port):
    bus = start_sim_bus("frog", "--overload-after-s", "0.2")
    port = open_sdk_port(dxl, bus.port)
    ph = dxl.PacketHandler(2.0)
    # overheating: the thermal model starts from a hot motor
    assert ph.write1ByteTxRx(port, 2, ADDR_TORQUE, 1) == (dxl.COMM_SUCCESS, 0)
    bus.control(cmd="servo", id=2, temperature_c=90.0)
    assert wait_until(lambda: ph.read1ByteTxRx(port, 2, ADDR_HW_ERROR)[0] == 0x04)
    value, comm, err = ph.read1ByteTxRx(port, 2, ADDR_TORQUE)
    assert (value, comm, err) == (0, dxl.COMM_SUCCESS, 0x80)                  # alert bit
    assert ph.write1ByteTxRx(port, 2, ADDR_TORQUE, 1) == (dxl.COMM_SUCCESS, 0x80 | 1)
    bus.control(cmd="servo", id=2, temperature_c=30.0)
    assert ph.read1ByteTxRx(port, 2, ADDR_HW_ERROR)[0] == 0x04                # still latched
    assert ph.reboot(port, 2) == (dxl.COMM_SUCCESS, 0x80)
    assert ph.read1ByteTxRx(port, 2, ADDR_HW_ERROR) == (0, dxl.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 2, ADDR_TORQUE, 1) == (dxl.COMM_SUCCESS, 0)

    # overload: a stalled horn held at saturated torque for 0.2 s
    bus.control(cmd="servo", id=3, blocked=True)
    assert ph.write1ByteTxRx(port, 3, ADDR_TORQUE, 1) == (dxl.COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 3, ADDR_GOAL, 3000) == (dxl.COMM_SUCCESS, 0)
    assert wait_until(lambda: ph.read1ByteTxRx(port, 3, ADDR_HW_ERROR)[0] == 0x20)
    bus.control(cmd="servo", id=3, blocked=False)
    assert ph.reboot(port, 3)[0] == dxl.COMM_SUCCESS
    assert ph.read1ByteTxRx(port, 3, ADDR_HW_ERROR) == (0, dxl.COMM_SUCCESS, 0)
    state = bus.control(cmd="state")
    assert [s["hw_error"] for s in state["servos"]] == [0, 0, 0, 0]
    port.closePort()


def answered_again(call, ok, what: str, within_s: float = 10.0):
    """The first result of call() that ok() accepts, retried for up to within_s of wall time.
    nervo sim-bus runs its simulation at real time, so a fault lasting 0.2 s of simulated time
    lasts longer on a loaded machine: wait for its end rather than sleep a fixed time."""
    end = time.monotonic() + within_s
    while True:
        r = call()
        if ok(r):
            return r
        assert time.monotonic() < end, f"{what}: still {r} after {within_s} s"
        time.sleep(0.05)


def test_faults_seen_by_the_sdk(start_sim_bus, dxl, open_sdk_port):
    bus = start_sim_bus("frog")
    port = open_sdk_port(dxl, bus.port)
    ph = dxl.PacketHandler(2.0)
    bus.control(cmd="fault", kind="drop_reply", id=2)
    assert ph.ping(port, 2)[1] == dxl.COMM_RX_TIMEOUT
    assert ph.ping(port, 2)[1] == dxl.COMM_SUCCESS
    bus.control(cmd="fault", kind="flip_bit", id=2)
    assert ph.read4ByteTxRx(port, 2, ADDR_PRESENT)[1] == dxl.COMM_RX_CORRUPT
    assert ph.read4ByteTxRx(port, 2, ADDR_PRESENT)[1] == dxl.COMM_SUCCESS
    bus.control(cmd="fault", kind="late_reply", id=1, delay_s=0.3)
    assert ph.ping(port, 1)[1] == dxl.COMM_RX_TIMEOUT
    # the late bytes were flushed: once the servo answers again, it answers right
    assert answered_again(lambda: ph.ping(port, 1), lambda r: r[1] == dxl.COMM_SUCCESS,
                          "ping after the late reply")[:2] == (1200, dxl.COMM_SUCCESS)

    sr = dxl.GroupSyncRead(port, ph, ADDR_PRESENT, 4)
    for sid in (1, 2, 3, 4):
        sr.addParam(sid)
    bus.control(cmd="unplug", id=3)
    assert ph.ping(port, 3)[1] == dxl.COMM_RX_TIMEOUT
    assert sr.fastSyncRead() != dxl.COMM_SUCCESS
    assert sr.txRxPacket() == dxl.COMM_RX_TIMEOUT
    bus.control(cmd="replug", id=3)
    assert sr.fastSyncRead() == dxl.COMM_SUCCESS

    assert ph.write1ByteTxRx(port, 4, ADDR_TORQUE, 1) == (dxl.COMM_SUCCESS, 0)
    bus.control(cmd="brownout", duration_s=0.2)
    assert ph.ping(port, 4)[1] == dxl.COMM_RX_TIMEOUT
    r = answered_again(lambda: ph.read1ByteTxRx(port, 4, ADDR_TORQUE),
                       lambda r: r[1] == dxl.COMM_SUCCESS, "read after the brown-out")
    assert r == (0, dxl.COMM_SUCCESS, 0)  # RAM was lost: torque off
    port.closePort()


def servo_cli(cmd: str, *args: str) -> int:
    """`nervo servo CMD ...` in this process, with the tests' latency budget."""
    from nervo.cli import main

    return main(["servo", cmd, "--latency-ms", str(LATENCY_MS), *args])


def test_servo_tools_scan_set_and_calibrate(tmp_path, start_sim_bus, capsys, open_sdk_port):
    bus = start_sim_bus("frog")
    assert servo_cli("set-baud", "--port", bus.port, "--id", "2", "--new-baud", "57600") == 0
    assert servo_cli("set-id", "--port", bus.port, "--id", "4", "--new-id", "7") == 0
    assert servo_cli("set-return-delay", "--port", bus.port, "--id", "1", "--us", "0") == 0
    found = servo_tools.scan(bus.port, protocols=(2,), latency_ms=LATENCY_MS)  # every baud
    got = sorted((f.id, f.baud, f.model, f.firmware) for f in found)
    assert got == [(1, 1_000_000, "XL330-M288-T", 0x26), (2, 57600, "XL330-M288-T", 0x26),
                   (3, 1_000_000, "XL330-M288-T", 0x26), (7, 1_000_000, "XL330-M288-T", 0x26)]
    capsys.readouterr()
    assert servo_cli("scan", "--port", bus.port, "--protocol", "2", "--baud", "57600") == 0
    assert "57600    2  XL330-M288-T" in capsys.readouterr().out
    # EEPROM locked with torque on: the tool refuses and says how to proceed
    import dynamixel_sdk as dxl
    port = open_sdk_port(dxl, bus.port)
    dxl.PacketHandler(2.0).write1ByteTxRx(port, 1, ADDR_TORQUE, 1)
    port.closePort()
    assert servo_cli("set-id", "--port", bus.port, "--id", "1", "--new-id", "9") == 1
    assert "--torque-off" in capsys.readouterr().err
    assert servo_cli("set-id", "--port", bus.port, "--id", "1", "--new-id", "9",
                     "--torque-off") == 0

    # calibrate a frog whose servos are IDs 1..4 at 1 Mbps: a fresh bus
    bus2 = start_sim_bus("frog")
    out = tmp_path / "frog_cal.json"
    for k, q in enumerate((0.05, -0.02, 0.0, 0.1)):
        bus2.control(cmd="servo", id=k + 1, position_rad=q)
    assert servo_cli("calibrate", "frog", "--port", bus2.port, "--out", str(out),
                     "--pose", "zero") == 0
    for k, q in enumerate((0.25, -0.3, 0.2, -0.1)):
        bus2.control(cmd="servo", id=k + 1, position_rad=q)
    assert servo_cli("calibrate", "frog", "--port", bus2.port, "--out", str(out),
                     "--pose", "positive") == 0
    cal = json.loads(out.read_text())["servo_calibration"]["joints"]
    man = load_manifest(out)       # still a valid manifest
    assert [cal[n]["direction"] for n in man.joint_names] == [1, -1, 1, -1]
    assert [cal[n]["zero_offset_counts"] for n in man.joint_names] == [33, -13, 0, 65]
    capsys.readouterr()
    assert servo_cli("calibrate", "frog", "--port", bus2.port, "--pose", "zero",
                     "--out", str(BODIES_DIR / "frog/manifest.json")) == 1
    assert "shipped manifest" in capsys.readouterr().err


def test_scan_protocol1_finds_ax12a_at_its_baud(tmp_path, start_sim_bus, many_servo_manifest):
    m = many_servo_manifest(tmp_path / "ax3.json", 3, servo_model="AX-12A")
    bus = start_sim_bus(str(m), "--protocol", "1", "--baud", "115200")
    found = servo_tools.scan(bus.port, protocols=(1,), ids=range(0, 6), latency_ms=LATENCY_MS)
    assert sorted((f.id, f.baud, f.model) for f in found) == [
        (1, 115200, "AX-12A"), (2, 115200, "AX-12A"), (3, 115200, "AX-12A")]
