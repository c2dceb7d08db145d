"""host/servo/data/dxl_models.json through nervo.host.servo.dxl_data: the table loads, agrees with
itself, gives the values the hand-written tables gave, and the firmware's generated header is
checked."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from nervo.host.servo import dxl_data
from nervo.host.bodies.manifest import ManifestError, parse_body_spec

ROOT = Path(__file__).resolve().parents[2]
GEN = ROOT / "tools" / "gen_dxl_header.py"
HEADER = ROOT / "firmware" / "app" / "nv_dxl_models.h"

# what the code reads of every model's control table (its own or registers_as's)
FIRMWARE_ITEMS = ("torque_enable", "goal_position", "present_position")
TOOL_ITEMS = ("model_number", "firmware_version", "id", "baud_rate", "return_delay_time",
              "torque_enable", "led", "present_position")


def test_the_table_is_read_once():
    assert dxl_data.table() is dxl_data.table()
    assert dxl_data.models() is dxl_data.models()


def test_every_model_has_the_registers_the_code_reads():
    for m in dxl_data.models():
        for name in FIRMWARE_ITEMS + TOOL_ITEMS:
            assert m.has(name), (m.name, name)
        assert m.has("present_velocity") or m.has("present_speed"), m.name
        assert m.has("present_current") or m.has("present_load"), m.name
        if m.registers_as is not None:
            assert dxl_data.model(m.registers_as).raw_table is not None, m.name


def test_numbers_names_and_items_are_unique_and_items_do_not_overlap():
    ms = dxl_data.models()
    assert len({m.number for m in ms}) == len(ms)
    names = [n.upper() for m in ms for n in {m.name, m.emanual_name, *m.aliases}]
    assert len(set(names)) == len(names)
    for m in dxl_data.simulated_models():
        items = sorted(m.items(), key=lambda it: it["addr"])
        assert len({it["name"] for it in items}) == len(items), m.name
        for a, b in zip(items, items[1:]):
            assert a["addr"] + a["size"] <= b["addr"], (m.name, a["name"], b["name"])
        assert items[-1]["addr"] + items[-1]["size"] <= m.raw_table["size"]
        for it in items:
            assert "unit" not in it or it["unit"] in dxl_data.table()["units"], it


def test_baud_codes_are_unique_and_the_servo_map_uses_the_x_codes():
    x = dxl_data.x_baud_codes()
    assert len(set(x.values())) == len(x)
    assert dxl_data.servo_map_bauds_bps() == tuple(x[k] for k in range(len(x)))
    for m in dxl_data.models():
        values = m.baud_values()
        assert len(set(values.values())) == len(values), m.name
        assert values, m.name
    ax = dxl_data.table()["baud_codes"]["ax"]["tabulated_values"]
    assert len(set(ax)) == len(ax)


def test_units_agree_with_the_geometry():
    for m in dxl_data.simulated_models():
        _, deg = dxl_data.unit_scale(m.item("present_position")["unit"])
        assert deg * m.counts_per_rev == pytest.approx(360.0), m.name
        vel = m.item("present_velocity" if m.has("present_velocity") else "present_speed")
        assert dxl_data.unit_scale(vel["unit"]) == ("rev/min", m.velocity_unit_rpm), m.name
        goal = m.item("goal_position")
        hi = goal["hi"] if isinstance(goal["hi"], int) else m.item(goal["hi"])["hi"]
        assert hi == m.max_count, m.name
        assert m.item("model_number")["default"] == m.number, m.name
        if m.load["register"] == "current_ma":     # the count at the stall: the stall current
            assert m.load["counts_at_stall"] == round(m.physics["stall_current_a"] * 1000)


def test_the_values_the_old_tables_gave():
    xl330, xl430, ax = (dxl_data.model(k) for k in ("XL330-M288", "xl430-w250-t", 12))
    assert xl330.number == 1200 and xl330.protocol == 2 and ax.protocol == 1
    assert xl330.counts_per_rev == 4096.0 and xl330.center_count == 2048
    assert ax.counts_per_rev == pytest.approx(1024 * 360 / 300) and ax.max_count == 1023
    assert dxl_data.unit_scale("deg_ax") == ("deg", 300 / 1024)
    # the firmware's constants as they stood in nv_servo_map.c and servo_manifest.py
    assert (xl330.rad_per_tick_q32, xl330.ticks_per_rad_q16, xl330.rad_s_per_unit_q32) == \
        (6588397, 42722830, 102996854)
    assert (ax.rad_per_tick_q32, ax.ticks_per_rad_q16, ax.rad_s_per_unit_q32) == \
        (21961324, 12816849, 49924240)
    assert (xl330.load_unit_q32, xl430.load_unit_q32, ax.load_unit_q32) == \
        (1519308, 6012954, 6297606)
    assert dxl_data.model("XM430-W350").load_unit_q32 == 0
    assert dxl_data.x_baud_codes()[1] == 57600 and dxl_data.x_baud_codes()[3] == 1_000_000
    assert dxl_data.servo_map_bauds_bps()[7] == 4_500_000
    assert max(xl330.baud_values()) == 6 and max(xl430.baud_values()) == 7
    assert ax.baud_values()[1] == 1_000_000 and ax.baud_values()[34] == 57143
    assert dxl_data.ax_baud_value(57600) == 34 and dxl_data.ax_baud_value(250_000) == 7
    assert dxl_data.ax_baud_value(1_500_000) is None        # 2 M / 1 and 2 M / 2 are off by > 3 %
    assert xl330.ticks_per_rad == pytest.approx(4096 / (2 * math.pi))


def test_an_unknown_model_names_the_known_ones():
    with pytest.raises(KeyError, match="XL330-M288 \\(1200\\)"):
        dxl_data.model("MX-64")


def test_the_committed_header_is_the_generated_one(tmp_path):
    out = subprocess.run([sys.executable, str(GEN), "--out", str(tmp_path / "h.h"), "--check",
                          str(HEADER)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_the_header_check_reports_a_stale_header(tmp_path):
    stale = tmp_path / "nv_dxl_models.h"
    stale.write_text(HEADER.read_text().replace("6588397", "6588398", 1))
    out = subprocess.run([sys.executable, str(GEN), "--out", str(tmp_path / "h.h"), "--check",
                          str(stale)], capture_output=True, text=True)
    assert out.returncode == 1
    assert "differs from host/servo/data/dxl_models.json" in out.stderr
    assert "run make dxl-header" in out.stderr
    # the regenerated header is the committed one, so only the perturbed copy was stale
    assert (tmp_path / "h.h").read_text() == HEADER.read_text()


def test_body_specs():
    assert parse_body_spec("quadruped_xl330") == ("quadruped_xl330", None)
    assert parse_body_spec("quadruped_xl330:xl430") == ("quadruped_xl330", "xl430")
    path = ROOT / "bodies" / "quadruped_xl330" / "manifest.json"
    assert parse_body_spec(path) == (str(path), None)
    for bad in ("quadruped_xl330:", "quadruped_xl330:xl430:x", ":xl430"):
        with pytest.raises(ManifestError, match="give NAME or NAME:VARIANT"):
            parse_body_spec(bad)
    with pytest.raises(ManifestError, match="quadruped_xl330's variants are .*xl430"):
        parse_body_spec("quadruped_xl330::")
