"""`nervo servo table/get/set/torque/led/goal/reboot/factory-reset/monitor/scan` against
`nervo sim-bus`, on Protocol 2.0 (XL330-M288-T) and 1.0 (AX-12A).

Every command runs in this process through nervo's CLI (dynamixel_sdk on the pty); what it did is
checked through a second, independent path: dynamixel_sdk's own reads, or the bus's control
socket. Nothing asserts on wall-clock time.
"""
from __future__ import annotations

import json
import logging

import pytest

from nervo.host.servo import control_table as ct

# Reply timeouts budget this much "USB latency" (2 x latency + 2 ms a reply): the sim-bus
# shares two cores with other work, and a 100 ms deadline is missed now and then.
LATENCY_MS = 100.0
LOG = logging.getLogger(__name__)


def servo(capsys, cmd: str, *args: str) -> tuple[int, str, str]:
    from nervo.cli import main

    capsys.readouterr()
    rc = main(["servo", cmd, "--latency-ms", str(LATENCY_MS), *args])
    out, err = capsys.readouterr()
    if rc:   # pytest shows the log of a test that fails: what each refusal said
        LOG.info("$ nervo servo %s %s: exit %d: %s", cmd, " ".join(args), rc, err.strip())
    return rc, out, err


@pytest.fixture
def frog(start_sim_bus, dxl, open_sdk_port):
    bus = start_sim_bus("frog")
    port = open_sdk_port(dxl, bus.port)
    bus.sdk = (port, dxl.PacketHandler(2.0))
    yield bus
    port.closePort()


def sdk_read(bus, sid, item):
    """item of servo sid, read by dynamixel_sdk itself (a reply late on a loaded machine is
    read again)."""
    port, ph = bus.sdk
    fn = {1: ph.read1ByteTxRx, 2: ph.read2ByteTxRx, 4: ph.read4ByteTxRx}[item.size]
    for _ in range(3):
        value, comm, _ = fn(port, sid, item.addr)
        if comm == 0:
            return value
    raise AssertionError(f"the SDK could not read {item.name}")


class Sdk:
    def __init__(self, port, ph):
        self.sdk = (port, ph)


X = ct.XL330_M288


def test_table_and_get_protocol2(frog, capsys):
    rc, out, _ = servo(capsys, "table", "--port", frog.port, "--id", "2", "--json")
    assert rc == 0
    t = json.loads(out)
    assert (t["id"], t["model"], t["model_number"], t["protocol"]) == (2, "XL330-M288-T", 1200, 2)
    by = {r["name"]: r for r in t["items"]}
    assert list(by) == [it.name for it in X.items if not it.name.startswith("indirect")]
    assert by["id"]["raw"] == 2 and by["baud_rate"]["shown"] == "1000000 bit/s"
    assert by["present_input_voltage"]["value"] == pytest.approx(5.0)
    assert (by["goal_position"]["min"], by["goal_position"]["max"]) == (0, 4095)
    rc, out, _ = servo(capsys, "table", "--port", frog.port, "--id", "2")
    assert rc == 0 and "return_delay_time" in out and "500 us" in out
    rc, out, _ = servo(capsys, "get", "--port", frog.port, "--id", "2", "present_position",
                       "Present Temperature")
    assert out.splitlines() == ["present_position = 2048 (180 deg)",
                                "present_temperature = 25 (25 degC)"]


def test_set_checks_access_range_and_the_eeprom_lock(frog, capsys):
    p = ["--port", frog.port, "--id", "3"]
    assert servo(capsys, "set", *p, "profile_velocity", "100")[0] == 0
    assert sdk_read(frog, 3, X.item("profile_velocity")) == 100
    rc, _, err = servo(capsys, "set", *p, "present_position", "5")
    assert rc == 1 and "read-only" in err
    rc, _, err = servo(capsys, "set", *p, "max_position_limit", "5000")
    assert rc == 1 and "outside 0..4095" in err
    assert servo(capsys, "set", *p, "max_position_limit", "3000")[0] == 0
    rc, _, err = servo(capsys, "set", *p, "goal_position", "3500")
    assert rc == 1 and "set by min_position_limit and max_position_limit" in err
    assert sdk_read(frog, 3, X.item("goal_position")) == 2048        # nothing was written
    assert servo(capsys, "torque", *p, "on")[0] == 0
    assert sdk_read(frog, 3, X.item("torque_enable")) == 1
    rc, _, err = servo(capsys, "set", *p, "return_delay_time", "0")
    assert rc == 1 and "--torque-off" in err
    rc, out, _ = servo(capsys, "set", *p, "return_delay_time", "0", "--torque-off")
    assert rc == 0 and "return_delay_time = 0 (0 us), was 250" in out
    assert sdk_read(frog, 3, X.item("torque_enable")) == 0
    rc, _, err = servo(capsys, "set", *p, "id", "9")
    assert rc == 1 and "set-id" in err


def test_led_and_goal_jog_inside_the_limits(frog, capsys):
    p = ["--port", frog.port, "--id", "1"]
    assert servo(capsys, "led", *p, "on")[0] == 0
    assert sdk_read(frog, 1, X.item("led")) == 1
    rc, out, err = servo(capsys, "goal", *p, "--deg", "200")
    assert rc == 0 and "torque off" in err                       # stored, does not move
    rc, out, _ = servo(capsys, "goal", *p, "--deg", "200", "--torque-on", "--wait", "10")
    assert rc == 0 and "goal_position = 2276" in out
    assert abs(sdk_read(frog, 1, X.item("present_position")) - 2276) <= 12
    rc, out, _ = servo(capsys, "goal", *p, "--by-ticks", "-100", "--wait", "10")
    assert rc == 0 and "goal_position = " in out
    assert abs(sdk_read(frog, 1, X.item("present_position")) - 2176) <= 12
    assert servo(capsys, "set", *p, "max_position_limit", "2500", "--torque-off")[0] == 0
    rc, _, err = servo(capsys, "goal", *p, "--deg", "230")
    assert rc == 1 and "outside the servo's limits 0..2500" in err
    assert sdk_read(frog, 1, X.item("goal_position")) != round(230 / X.item("goal_position").scale)
    assert servo(capsys, "set", *p, "operating_mode", "1")[0] == 0        # velocity mode
    rc, _, err = servo(capsys, "goal", *p, "--deg", "180")
    assert rc == 1 and "not a position mode" in err


def test_reboot_clears_a_hardware_error_and_factory_reset(frog, capsys):
    p = ["--port", frog.port, "--id", "2"]
    assert servo(capsys, "torque", *p, "on")[0] == 0
    frog.control(cmd="servo", id=2, temperature_c=90.0)
    hw = X.item("hardware_error_status")
    port, ph = frog.sdk
    for _ in range(200):
        if sdk_read(frog, 2, hw) == 0x04:
            break
    assert sdk_read(frog, 2, hw) == 0x04
    frog.control(cmd="servo", id=2, temperature_c=30.0)
    rc, _, err = servo(capsys, "torque", *p, "on")
    assert rc == 1 and "reboot" in err and "0x04" in err
    rc, out, _ = servo(capsys, "reboot", *p)
    assert rc == 0 and "0x04 -> 0x00" in out
    assert frog.control(cmd="state")["servos"][1]["hw_error"] == 0

    assert servo(capsys, "set", *p, "return_delay_time", "0")[0] == 0
    assert servo(capsys, "set", *p, "min_position_limit", "100")[0] == 0
    rc, _, err = servo(capsys, "factory-reset", *p)
    assert rc == 1 and "--yes" in err
    assert sdk_read(frog, 2, X.item("return_delay_time")) == 0
    rc, out, _ = servo(capsys, "factory-reset", *p, "--yes")
    assert rc == 0 and "now ID 2 at 1000000 bit/s" in out
    assert sdk_read(frog, 2, X.item("return_delay_time")) == 250
    assert sdk_read(frog, 2, X.item("min_position_limit")) == 0
    # --keep none: ID 1 and 57600 bit/s, where a scan finds it
    rc, out, _ = servo(capsys, "factory-reset", "--port", frog.port, "--id", "4", "--yes",
                       "--keep", "none")
    assert rc == 0 and "now ID 1 at 57600 bit/s" in out
    rc, out, _ = servo(capsys, "scan", "--port", frog.port, "--protocol", "2", "--baud", "57600",
                       "--json")
    assert [(f["id"], f["baud"]) for f in json.loads(out)] == [(1, 57600)]


def test_monitor_live_values_and_plot(frog, capsys, tmp_path):
    frog.control(cmd="servo", id=1, position_rad=0.5)
    frog.control(cmd="servo", id=3, position_rad=-0.25)
    png = tmp_path / "monitor.png"
    rc, out, err = servo(capsys, "monitor", "--port", frog.port, "--id", "1,3", "--fields",
                         "present_position,present_temperature", "--rate-hz", "5",
                         "--seconds", "1", "--json", "--plot", str(png))
    assert rc == 0
    lines = [json.loads(x) for x in out.splitlines()]
    ids = [r["id"] for r in lines]
    assert ids[:2] == [1, 3] and len(ids) % 2 == 0 and 2 <= len(ids) <= 12
    t = [r["t_s"] for r in lines[::2]]
    assert t == sorted(t)
    deg = 360 / 4096
    for r in lines:
        want = 2048 + (0.5 if r["id"] == 1 else -0.25) * 4096 / (2 * 3.141592653589793)
        assert r["present_position"] == pytest.approx(want * deg, abs=deg)
        assert r["present_temperature"] == 25
    assert "Hz (asked 5 Hz), 0 failed reads" in err
    assert png.read_bytes()[:4] == b"\x89PNG"
    rc, _, err = servo(capsys, "monitor", "--port", frog.port, "--id", "1", "--fields",
                       "present_load")
    assert rc == 1 and "no item 'present_load'" in err


def test_scan_progress_and_early_stop(frog, capsys):
    rc, out, err = servo(capsys, "scan", "--port", frog.port, "--expect", "4")
    assert rc == 0 and out.count("XL330-M288-T") == 4
    assert "scan: Protocol 2.0 at 57600 bit/s" in err
    # found all four at 1 Mbps: no later baud, and no Protocol 1.0 ID by ID
    assert "at 2000000" not in err and "Protocol 1.0" not in err
    rc, out, err = servo(capsys, "scan", "--port", frog.port, "--ids", "2,3", "--json")
    assert rc == 0 and [f["id"] for f in json.loads(out)] == [2, 3]
    assert "Protocol 1.0" not in err
    rc, out, err = servo(capsys, "scan", "--port", frog.port, "--protocol", "2", "--baud",
                         "1000000", "--expect", "5")
    assert rc == 1 and "found 4 of the 5 servos expected" in err


def test_protocol1_ax12a_table_goal_reset(tmp_path, start_sim_bus, many_servo_manifest, capsys,
                                          dxl, open_sdk_port):
    m = many_servo_manifest(tmp_path / "ax3.json", 3, servo_model="AX-12A")
    bus = start_sim_bus(str(m), "--protocol", "1")
    p = ["--port", bus.port, "--protocol", "1", "--id", "2"]
    rc, out, _ = servo(capsys, "table", *p, "--json")
    assert rc == 0
    t = json.loads(out)
    assert (t["model"], t["protocol"]) == ("AX-12A", 1)
    assert [r["name"] for r in t["items"]] == [it.name for it in ct.AX_12A.items]
    by = {r["name"]: r for r in t["items"]}
    assert by["present_position"]["value"] == pytest.approx(150.0)
    assert by["baud_rate"]["shown"] == "1000000 bit/s"
    rc, out, _ = servo(capsys, "goal", *p, "--by-deg", "20", "--torque-on", "--wait", "10")
    assert rc == 0 and "goal_position = 580" in out
    port = open_sdk_port(dxl, bus.port)
    sdk = Sdk(port, dxl.PacketHandler(1.0))
    ax = ct.AX_12A
    assert abs(sdk_read(sdk, 2, ax.item("present_position")) - 580) <= 4
    rc, _, err = servo(capsys, "goal", *p, "--ticks", "1100")
    assert rc == 1 and "outside the servo's limits 0..1023" in err
    rc, _, err = servo(capsys, "reboot", *p)
    assert rc == 1 and "no Reboot instruction" in err
    assert servo(capsys, "set", *p, "return_delay_time", "0")[0] == 0   # AX: EEPROM not locked
    rc, _, err = servo(capsys, "factory-reset", *p, "--yes")
    assert rc == 1 and "--keep none" in err
    rc, _, err = servo(capsys, "factory-reset", *p, "--yes", "--keep", "none")
    assert rc == 1 and "ID 1 is taken" in err
    assert sdk_read(sdk, 2, ax.item("return_delay_time")) == 0    # refused: nothing reset
    p1 = ["--port", bus.port, "--protocol", "1", "--id", "1"]
    assert servo(capsys, "set", *p1, "return_delay_time", "0")[0] == 0
    rc, out, _ = servo(capsys, "factory-reset", *p1, "--yes", "--keep", "none")
    assert rc == 0 and "now ID 1 at 1000000 bit/s" in out
    assert sdk_read(sdk, 1, ax.item("return_delay_time")) == 250
    rc, out, err = servo(capsys, "monitor", *p1, "--rate-hz", "5", "--seconds", "0.5")
    assert rc == 0 and out.splitlines()[0].split()[1] == "1.present_position[deg]"
    rc, out, err = servo(capsys, "scan", "--port", bus.port, "--protocol", "1", "--ids", "1-3")
    assert rc == 0 and out.count("AX-12A") == 3
    assert "scan: Protocol 1.0 at 1000000 bit/s" in err and "500000" not in err
    port.closePort()
