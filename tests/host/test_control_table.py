"""host/servo/control_table.py: the control tables built from host/servo/data/dxl_models.json, and
the firmware's generated header (firmware/app/nv_dxl_models.h) held to them by an independent
reading of the items."""
from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from nervo.host.servo import control_table as ct
from nervo.host.servo import servo_map
from nervo.sim.bus import dxl_control_table

ROOT = Path(__file__).resolve().parents[2]


def test_the_simulator_reads_the_host_table():
    assert dxl_control_table.MODELS is ct.MODELS
    assert dxl_control_table.XL330_M288 is ct.XL330_M288
    assert dxl_control_table.find_model("AX-12") is ct.AX_12A


def test_units_and_sign_magnitude():
    assert ct.XL330_M288.item("return_delay_time").in_unit(250) == 500.0
    assert ct.XL330_M288.item("present_position").in_unit(2048) == pytest.approx(180.0)
    assert ct.AX_12A.item("present_position").in_unit(512) == pytest.approx(150.0)
    speed = ct.AX_12A.item("present_speed")
    assert speed.in_unit(100) == pytest.approx(11.1)
    assert speed.in_unit(100 | 0x400) == pytest.approx(-11.1)     # bit 10: clockwise
    assert ct.XL330_M288.item("present_current").unit == "mA"
    assert ct.XL430_W250.item("present_load").unit == "%"
    assert ct.XL330_M288.item("hardware_error_status").in_unit(4) is None


def test_bounds_fixed_and_set_by_other_items():
    goal = ct.XL330_M288.item("goal_position")
    limits = {"min_position_limit": 1000, "max_position_limit": 3000}
    assert goal.bounds(limits.__getitem__) == (1000, 3000)
    assert set(goal.bound_items()) == set(limits)
    pwm = ct.XL330_M288.item("goal_pwm")
    assert pwm.bounds({"pwm_limit": 500}.__getitem__) == (-500, 500)
    assert ct.XL330_M288.item("id").bounds(None) == (0, 252)
    # a read-only item: the range of its size
    assert ct.XL330_M288.item("present_position").bounds(None) == (-(1 << 31), (1 << 31) - 1)
    assert ct.AX_12A.item("present_position").bounds(None) == (0, 0xFFFF)


def test_decode_from_a_read_span():
    m = ct.XL330_M288
    data = bytearray(20)
    data[132 - 120:136 - 120] = (-5 & 0xFFFFFFFF).to_bytes(4, "little")
    assert m.item("present_position").decode(bytes(data), 120) == -5


def test_servo_map_models_are_the_known_models():
    assert set(servo_map.MODELS) == set(ct.KNOWN_MODELS)
    for number, m in servo_map.MODELS.items():
        k = ct.KNOWN_MODELS[number]
        assert (m.name, m.protocol, m.center_ticks) == (k.name, k.protocol, k.center_count)
        if k.table is not None:
            assert k.table.model_number == number and k.table.protocol == k.protocol
            assert k.ticks_per_rad == pytest.approx(k.table.counts_per_rev / (2 * math.pi))


def _firmware_models():
    """firmware/app/nv_dxl_models.h's NV_DXL_MODELS (generated, committed): one dict a model."""
    src = (ROOT / "firmware/app/nv_dxl_models.h").read_text()
    keys = ("model", "proto", "name", "torque", "goal", "goal_bytes", "present",
            "present_bytes", "off_load", "off_velocity", "off_position", "velocity_bytes",
            "position_bytes", "velocity_sign_bit10", "load_sign_bit10", "rad_per_tick_q32",
            "ticks_per_rad_q16", "rad_s_per_unit_q32", "load_q32", "range_min", "range_max")
    out = []
    for body in re.findall(r"^\s*\{(\d+, \d, \"[^\"]+\",[^}]*)\}, \\$", src, re.M):
        vals = dict(zip(keys, [x.strip() for x in body.split(",")], strict=True))
        out.append({k: (v.strip('"') if k == "name" else
                        (v == "true") if v in ("true", "false") else int(v))
                    for k, v in vals.items()})
    return out


def test_the_firmware_addresses_agree_with_the_table():
    fw = _firmware_models()
    assert {m["model"] for m in fw} == set(ct.KNOWN_MODELS)
    for f in fw:
        k = ct.KNOWN_MODELS[f["model"]]
        assert (f["name"], f["proto"]) == (k.name, k.protocol)
        assert f["rad_per_tick_q32"] == round(2 * math.pi / k.counts_per_rev * 2 ** 32)
        assert f["ticks_per_rad_q16"] == round(k.ticks_per_rad * 2 ** 16)
        m = k.table
        if m is None:          # a model nervo has no full table of: the X series layout
            m = ct.XL330_M288
        assert f["torque"] == m.item("torque_enable").addr
        goal = m.item("goal_position")
        assert (f["goal"], f["goal_bytes"]) == (goal.addr, goal.size)
        load = m.item("present_current" if m.has("present_current") else "present_load")
        vel = m.item("present_velocity" if m.has("present_velocity") else "present_speed")
        pos = m.item("present_position")
        assert f["present"] + f["off_load"] == load.addr
        assert (f["present"] + f["off_velocity"], f["velocity_bytes"]) == (vel.addr, vel.size)
        assert (f["present"] + f["off_position"], f["position_bytes"]) == (pos.addr, pos.size)
        assert f["present"] + f["present_bytes"] >= max(load.end, vel.end, pos.end)
        assert f["velocity_sign_bit10"] == (vel.signbit == 10)
        assert f["load_sign_bit10"] == (load.signbit == 10)
        assert f["rad_s_per_unit_q32"] == pytest.approx(
            m.velocity_unit_rpm * 2 * math.pi / 60 * 2 ** 32, abs=1.0)


def test_the_servo_manifest_registers_agree_with_the_table():
    from nervo.host.bodies.servo_manifest import SERVO_REGISTERS

    for name, r in SERVO_REGISTERS.items():
        k = ct.KNOWN_MODELS[r.number]
        assert (k.name, k.protocol, k.center_count) == (name, r.protocol, r.center_ticks)
        goal = k.table.item("goal_position")
        if isinstance(goal.hi, int):
            assert (r.tick_min, r.tick_max) == (goal.lo, goal.hi)
        else:
            limits = (k.table.item(goal.lo).lo, k.table.item(goal.hi).hi)
            assert (r.tick_min, r.tick_max) == limits
        assert r.velocity_sign_bit10 == (k.table.has("present_speed"))
