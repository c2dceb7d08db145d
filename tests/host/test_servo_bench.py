"""nervo servo table/get/set/goal/monitor pieces, on a port object backed by one simulated
servo's memory (the round trips through dynamixel_sdk and `nervo sim-bus` are in hil_tests/)."""
from __future__ import annotations

import io
import json

import pytest

from nervo.host.servo import control_table as ct
from nervo.host.servo import servo_bench as sb
from nervo.host.errors import DeviceError, NervoError
from nervo.host.servo.servo_tools import ServoPort, parse_ids, scan_until, spans


class MemoryPort(ServoPort):
    """ServoPort's item methods over DxlServo memory: no SDK, no line."""

    def __init__(self, servo) -> None:     # noqa: D107 - no port to open
        self.servo = servo
        self.protocol = servo.protocol
        self.reads = 0

    def read_bytes(self, sid, addr, length):
        self.reads += 1
        err, data = self.servo.read(addr, length)
        if err:
            raise DeviceError(f"error {err}")
        return data

    def read(self, sid, addr, size):
        return int.from_bytes(self.read_bytes(sid, addr, size), "little")

    def write(self, sid, addr, data, what, shown=None):
        err = self.servo.write(addr, data)
        if err:
            raise DeviceError(f"servo {sid}: writing {what}: error {err}")


@pytest.fixture
def xl330():
    from nervo.sim.bus.dxl_servo import DxlServo

    return MemoryPort(DxlServo(ct.XL330_M288, 1))


def test_find_item_by_name_and_suggestions():
    assert sb.find_item(ct.XL330_M288, "Goal Position").name == "goal_position"
    assert sb.find_item(ct.XL330_M288, "goal-position").name == "goal_position"
    with pytest.raises(NervoError, match="did you mean goal_position"):
        sb.find_item(ct.XL330_M288, "goal_postion")
    with pytest.raises(NervoError, match="no item 'present_load'"):
        sb.find_item(ct.XL330_M288, "present_load")   # an XL430 item: the XL330 has current


def test_check_value_refuses_read_only_and_out_of_range(xl330):
    m = ct.XL330_M288
    read = lambda n: xl330.read_item(1, m.item(n))   # noqa: E731
    with pytest.raises(NervoError, match="read-only"):
        sb.check_value(m, m.item("present_position"), 5, read)
    with pytest.raises(NervoError, match=r"outside 0\.\.252"):
        sb.check_value(m, m.item("id"), 300, read)
    sb.write_checked(xl330, 1, m, m.item("max_position_limit"), 3000)
    with pytest.raises(NervoError, match=r"outside 0\.\.3000 .*set by min_position_limit and "
                                       r"max_position_limit"):
        sb.check_value(m, m.item("goal_position"), 3500, read)
    sb.check_value(m, m.item("goal_position"), 2900, read)


def test_eeprom_write_with_torque_on_needs_torque_off(xl330):
    m = ct.XL330_M288
    sb.write_checked(xl330, 1, m, m.item("torque_enable"), 1)
    with pytest.raises(NervoError, match="--torque-off"):
        sb.write_checked(xl330, 1, m, m.item("return_delay_time"), 0)
    assert sb.write_checked(xl330, 1, m, m.item("return_delay_time"), 0, torque_off=True) == 0
    assert xl330.servo.get("torque_enable") == 0


def test_read_table_is_every_item_with_units_and_ranges(xl330):
    rows = sb.read_table(xl330, 1, ct.XL330_M288)
    names = [r["name"] for r in rows]
    assert names == [it.name for it in ct.XL330_M288.items if not it.name.startswith("indirect")]
    by = {r["name"]: r for r in rows}
    assert by["model_number"]["raw"] == 1200 and "min" not in by["model_number"]
    assert by["return_delay_time"]["value"] == 500.0 and by["return_delay_time"]["unit"] == "us"
    assert by["baud_rate"]["shown"] == "57600 bit/s"       # the factory baud
    assert by["operating_mode"]["shown"] == "position"
    assert (by["goal_velocity"]["min"], by["goal_velocity"]["max"]) == (-445, 445)
    assert xl330.reads <= 4           # a few spans, not one read an item
    assert len(sb.read_table(xl330, 1, ct.XL330_M288, indirect=True)) == len(ct.XL330_M288.items)


def test_spans_group_near_items_within_a_read():
    m = ct.XL330_M288
    got = spans([m.item("present_position"), m.item("present_velocity"),
                 m.item("present_temperature"), m.item("id")])
    assert [(a, b) for a, b, _ in got] == [(7, 8), (128, 147)]
    assert all(b - a <= 128 for a, b, _ in spans(m.items))


def test_ids_lists_and_scan_stop_rule():
    assert parse_ids("1,2,5-7") == (1, 2, 5, 6, 7)
    with pytest.raises(NervoError, match="--ids"):
        parse_ids("1,x")
    found = [type("F", (), {"id": i}) for i in (1, 3)]
    assert scan_until(expect=2)(found) and not scan_until(expect=3)(found)
    assert scan_until(ids=(1, 3))(found) and not scan_until(ids=(1, 2))(found)
    assert scan_until() is None


def test_monitor_samples_at_the_rate_on_a_simulated_clock(xl330):
    m = ct.XL330_M288
    t = [0.0]

    def clock():
        return t[0]

    def sleep(dt):
        t[0] += dt
        xl330.servo.step(dt)

    items = {1: sb.monitor_items(m, "present_position,present_temperature")}
    out = io.StringIO()
    view = sb.MonitorView({1: m}, items, as_json=True, stream=out)
    sb.write_checked(xl330, 1, m, m.item("torque_enable"), 1)
    sb.write_checked(xl330, 1, m, m.item("goal_position"), 2300)
    rec = sb.monitor(xl330, items, rate_hz=20, seconds=1.0, emit=view, clock=clock, sleep=sleep)
    assert rec["t_s"] == pytest.approx([k / 20 for k in range(20)])
    pos = rec["values"][1]["present_position"]
    assert pos[0] == pytest.approx(180.0) and pos[-1] == pytest.approx(2300 * 360 / 4096)
    assert all(b >= a for a, b in zip(pos, pos[1:]))     # it moves toward the goal
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    assert len(lines) == 20 and lines[-1]["id"] == 1
    assert lines[-1]["present_position"] == pytest.approx(pos[-1])


def test_monitor_view_lines_without_a_terminal():
    m = ct.AX_12A
    items = {3: sb.monitor_items(m, None)}
    assert [it.name for it in items[3]] == ["present_position", "present_speed", "present_load",
                                            "present_temperature", "present_voltage"]
    out = io.StringIO()
    view = sb.MonitorView({3: m}, items, as_json=False, stream=out)
    view(0.0, {3: {"present_position": 512, "present_speed": 0x400 | 10, "present_load": 5,
                   "present_temperature": 30, "present_voltage": 120}})
    view(0.1, {3: None})
    head, first, second = out.getvalue().splitlines()
    assert head.split()[:3] == ["t_s", "3.present_position[deg]", "3.present_speed[rev/min]"]
    assert first.split() == ["0.000", "150", "-1.11", "0.5", "30", "12"]
    assert second.split() == ["0.100", "-", "-", "-", "-", "-"]


def test_plot_monitor_writes_a_png(tmp_path):
    m = ct.XL330_M288
    items = {1: sb.monitor_items(m, "present_position")}
    rec = {"t_s": [0.0, 0.1], "values": {1: {"present_position": [180.0, None]}}, "failed": 1}
    sb.plot_monitor(rec, items, str(tmp_path / "m.png"), "t")
    assert (tmp_path / "m.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
