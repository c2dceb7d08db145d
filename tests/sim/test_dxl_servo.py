"""One simulated servo (sim/bus/dxl_servo.py) and its control tables, without a bus."""
from __future__ import annotations

import math

import pytest

from nervo.sim.bus import dxl_servo as sv
from nervo.sim.bus.dxl_control_table import (AX_12A, HW_OVERHEATING, HW_OVERLOAD, MODELS, XL330_M288,
                                         XL430_W250, find_model)
from nervo.sim.bus.dxl_servo import DxlServo, FirstOrderPlant, ThermalModel


def u32(v: int) -> bytes:
    return (v & 0xFFFFFFFF).to_bytes(4, "little")


@pytest.mark.parametrize("model", list(MODELS.values()), ids=lambda m: m.name)
def test_tables_have_no_overlaps_and_defaults_in_range(model):
    owner = {}
    for it in model.items:
        assert it.end <= model.table_size
        for a in range(it.addr, it.end):
            assert a not in owner, f"{it.name} overlaps {owner[a]}"
            owner[a] = it.name
    s = DxlServo(model, 7)
    for it in model.items:
        if it.access == "RW" and isinstance(it.lo, int):
            assert it.lo <= s.get(it.name) <= it.hi, it.name
    numbers = {"XL330-M288-T": 1200, "XL430-W250-T": 1060, "AX-12A": 12}
    assert s.get("model_number") == numbers[model.name]
    assert s.id == 7 and s.get("return_delay_time") == 250
    assert s.return_delay_s == pytest.approx(500e-6)


def test_find_model_by_name_alias_and_number():
    assert find_model("XL330-M288") is XL330_M288
    assert find_model("xl430-w250-t") is XL430_W250
    assert find_model("12") is AX_12A
    with pytest.raises(KeyError, match="knows"):
        find_model("MX-106")


def test_baud_register_and_ax_formula():
    s = DxlServo(XL330_M288, 1, baud_bps=57600)
    assert s.get("baud_rate") == 1 and s.baud_bps == 57600
    assert DxlServo(XL330_M288, 1, baud_bps=4_000_000).get("baud_rate") == 6
    ax = DxlServo(AX_12A, 1, baud_bps=115200)   # 2 Mbps / (16 + 1) = 117647, within 3 %
    assert ax.get("baud_rate") == 16
    with pytest.raises(ValueError, match="cannot run at 4500000"):
        DxlServo(XL330_M288, 1, baud_bps=4_500_000)


def test_read_spans_items_and_refuses_past_the_table():
    s = DxlServo(XL330_M288, 3)
    err, data = s.read(0, 8)
    assert err == 0 and data[:2] == (1200).to_bytes(2, "little")
    assert data[6] == 0x26 and data[7] == 3
    assert s.read(14, 6) == (0, bytes(6))          # gap between items reads as zeros
    assert s.read(XL330_M288.table_size - 1, 2)[0] == sv.ERR_ACCESS
    assert s.read(0, 0)[0] == sv.ERR_DATA_LENGTH


def test_write_errors_protocol2():
    s = DxlServo(XL330_M288, 1)
    assert s.write(132, u32(0)) == sv.ERR_ACCESS            # Present Position is R
    assert s.write(14, b"\x00") == sv.ERR_ACCESS             # no item there
    assert s.write(116, b"\x00\x01") == sv.ERR_DATA_LENGTH   # half of Goal Position
    assert s.write(9, b"\xff") == sv.ERR_DATA_RANGE          # Return Delay 0..254
    assert s.write(116, u32(4096)) == sv.ERR_DATA_LIMIT      # above Max Position Limit
    assert s.write(48, u32(3000)) == 0                       # lower the limit (torque off)
    assert s.write(116, u32(3001)) == sv.ERR_DATA_LIMIT
    assert s.write(116, u32(3000)) == 0
    assert s.write(104, u32(-445)) == 0 and s.write(104, u32(-446)) == sv.ERR_DATA_LIMIT
    assert s.write(64, b"\x01") == 0
    assert s.write(7, b"\x05") == sv.ERR_ACCESS              # EEPROM locked by torque
    assert s.write(48, u32(4095)) == sv.ERR_ACCESS and s.id == 1
    assert s.write(64, b"\x00") == 0 and s.write(7, b"\x05") == 0 and s.id == 5


def test_write_is_all_or_nothing_across_items():
    s = DxlServo(XL330_M288, 1)
    # LED (65) is fine, 66..67 belong to no item: nothing at all is written
    assert s.write(65, b"\x01\x00\x00") == sv.ERR_ACCESS
    assert s.get("led") == 0
    assert s.write(64, b"\x01\x01") == 0 and s.torque_on and s.get("led") == 1


def test_ax12a_rules():
    s = DxlServo(AX_12A, 1)
    assert s.write(24, b"\x01") == 0
    assert s.write(5, b"\x0a") == 0                          # AX: EEPROM writable, torque on
    assert s.write(30, (1024).to_bytes(2, "little")) == sv.ERR1_RANGE
    assert s.write(8, (800).to_bytes(2, "little")) == 0      # CCW Angle Limit 800
    assert s.write(30, (900).to_bytes(2, "little")) == sv.ERR1_ANGLE
    assert s.write(36, b"\x00\x00") == sv.ERR1_RANGE         # read only
    assert s.write(47, b"\x01") == 0                         # Lock
    assert s.write(5, b"\x00") == sv.ERR1_RANGE
    assert s.write(47, b"\x00") == sv.ERR1_RANGE             # only a power cycle unlocks
    s.power_cycle()
    assert s.write(5, b"\x00") == 0 and s.get("return_delay_time") == 0


def test_reg_write_and_action():
    s = DxlServo(XL330_M288, 1)
    assert s.action() == sv.ERR_INSTRUCTION
    assert s.reg_write(65, b"\x01") == 0
    assert s.get("registered_instruction") == 1 and s.get("led") == 0
    assert s.action() == 0 and s.get("led") == 1 and s.get("registered_instruction") == 0
    assert s.reg_write(9, b"\xff") == sv.ERR_DATA_RANGE and s.registered is None


def test_factory_reset_options_and_reboot():
    s = DxlServo(XL330_M288, 1)
    for name, v in (("id", 9), ("baud_rate", 3), ("return_delay_time", 0)):
        s.set(name, v)
    assert s.factory_reset(sv.RESET_KEEP_ID_BAUD) == 0
    assert (s.id, s.get("baud_rate"), s.get("return_delay_time")) == (9, 3, 250)
    s.set("baud_rate", 4)
    assert s.factory_reset(sv.RESET_KEEP_ID) == 0 and (s.id, s.get("baud_rate")) == (9, 1)
    assert s.factory_reset(sv.RESET_ALL) == 0 and s.id == 1
    assert s.factory_reset(0x42) == sv.ERR_DATA_RANGE
    s.set("return_delay_time", 4)
    s.set("led", 1)
    s.reboot()
    assert s.get("return_delay_time") == 4 and s.get("led") == 0   # EEPROM kept, RAM reset


def test_plant_moves_toward_goal_at_limited_speed():
    s = DxlServo(XL330_M288, 1)
    s.write(64, b"\x01")
    s.write(116, u32(3072))                  # +90 degrees
    s.step(0.05)
    max_step = 103.0 / 60.0 * 4096 * 0.05    # no-load speed for 50 ms, in counts
    moved = s.get("present_position") - 2048
    assert 0 < moved <= max_step + 1
    assert s.get("moving") == 1 and s.get("present_velocity") > 0
    for _ in range(100):
        s.step(0.01)
    assert s.get("present_position") == 3072 and s.get("moving") == 0
    s.write(112, u32(100))                   # Profile Velocity 22.9 rev/min
    s.write(116, u32(2048))
    s.step(0.05)
    assert 3072 - s.get("present_position") <= 100 * 0.229 / 60 * 4096 * 0.05 + 1


def test_torque_off_does_not_move_and_drive_mode_reverses():
    s = DxlServo(XL330_M288, 1)
    s.write(116, u32(3000))
    s.step(0.5)
    assert s.get("present_position") == 2048
    s.write(10, b"\x01")                     # Drive Mode: reverse
    s.write(20, u32(100))                    # Homing Offset
    s.plant.position_rad = 0.1
    s.step(0.0)
    assert s.get("present_position") == 2048 - round(0.1 * 4096 / (2 * math.pi)) + 100


def test_overload_when_torque_stays_saturated():
    s = DxlServo(XL330_M288, 1, overload_after_s=0.5)
    s.plant.blocked = True
    s.write(64, b"\x01")
    s.write(116, u32(3000))
    for _ in range(4):
        s.step(0.1)
    assert s.hw_error == 0 and s.torque_on
    s.step(0.1)
    s.step(0.01)
    assert s.hw_error == HW_OVERLOAD and not s.torque_on
    assert s.get("hardware_error_status") == HW_OVERLOAD
    assert s.status_error(0) == sv.ERR_ALERT
    assert s.write(64, b"\x01") == sv.ERR_RESULT_FAIL
    s.plant.blocked = False
    s.reboot()
    s.step(0.01)
    assert s.hw_error == 0 and s.status_error(0) == 0 and s.write(64, b"\x01") == 0


def test_thermal_model_overheats_and_shutdown_mask_decides_torque():
    th = ThermalModel(ambient_c=25.0, tau_s=10.0, heat_c_per_s=10.0)
    s = DxlServo(XL430_W250, 1, thermal=th, overload_after_s=1e9)
    s.plant.external_load = 1.0
    s.write(64, b"\x01")
    t = 0.0
    while not s.hw_error and t < 60:
        s.step(0.1)
        t += 0.1
    # settles toward 25 + 10 * 10 = 125 C, and crosses the 72 C limit on the way
    assert s.hw_error == HW_OVERHEATING and not s.torque_on
    assert s.temperature_c > 72 and s.get("present_temperature") >= 72 and 3 < t < 10
    # with overheating left out of Shutdown, the bit is set but the torque stays on
    s2 = DxlServo(XL430_W250, 1)
    s2.write(63, b"\x20")                    # overload only
    s2.write(64, b"\x01")
    s2.temperature_c = 90.0
    s2.step(0.01)
    assert s2.hw_error == HW_OVERHEATING and s2.torque_on


def test_protocol1_error_bits_follow_the_fault():
    s = DxlServo(AX_12A, 1)
    s.write(24, b"\x01")
    s.temperature_c = 80.0
    s.step(0.01)
    assert s.status_error(0) == sv.ERR1_OVERHEAT and not s.torque_on
    assert s.status_error(sv.ERR1_RANGE) == sv.ERR1_OVERHEAT | sv.ERR1_RANGE
    s.temperature_c = 30.0
    s.step(0.01)
    assert s.status_error(0) == 0            # AX: the bit follows the temperature


def test_status_return_level():
    s = DxlServo(XL330_M288, 1)
    assert [s.replies_to(k) for k in ("ping", "read", "write")] == [True, True, True]
    s.write(68, b"\x01")
    assert [s.replies_to(k) for k in ("ping", "read", "write")] == [True, True, False]
    s.write(68, b"\x00")
    assert [s.replies_to(k) for k in ("ping", "read", "write")] == [True, False, False]


def test_indirect_address_reads_and_writes_the_named_bytes():
    s = DxlServo(XL330_M288, 1)
    base, data, n = XL330_M288.indirect
    assert (base, data, n) == (168, 208, 20)
    for k in range(4):                       # Indirect Data 1..4 -> Present Position
        assert s.write(base + 2 * k, (132 + k).to_bytes(2, "little")) == 0
    for k in range(4):                       # 5..8 -> Goal Position
        assert s.write(base + 2 * (4 + k), (116 + k).to_bytes(2, "little")) == 0
    s.plant.position_rad = 0.5
    s.step(0.0)
    assert s.read(data, 4)[1] == s.read(132, 4)[1]
    assert s.write(data + 4, u32(2500)) == 0 and s.get("goal_position") == 2500
    assert s.write(data, b"\x00") == sv.ERR_ACCESS           # stands for a read-only byte
    s.write(base + 2 * 8, (7).to_bytes(2, "little"))         # Indirect Data 9 -> ID
    s.write(64, b"\x01")
    assert s.write(data + 8, b"\x09") == sv.ERR_ACCESS       # EEPROM lock still applies
    assert s.write(base, (50).to_bytes(2, "little")) == sv.ERR_DATA_RANGE   # below 64


def test_first_order_plant_alone():
    p = FirstOrderPlant(0.0, tau_s=0.02)
    st = p.step(0.01, 1.0, True, 10.0)
    assert st.position_rad == pytest.approx(0.1) and st.velocity_rad_s == pytest.approx(10.0)
    for _ in range(200):
        st = p.step(0.01, 1.0, True, 10.0)
    assert st.position_rad == pytest.approx(1.0, abs=1e-9)
    p.blocked = True
    assert p.step(0.01, 2.0, True, 10.0).load == 1.0
    assert p.step(0.01, 2.0, False, 10.0).load == 0.0
