"""Servo tools pieces that need no bus (the bus-backed ones are in hil_tests/)."""
from __future__ import annotations

from argparse import ArgumentTypeError

import pytest

from nervo.host import servo_tools as st
from nervo.host.cli import CliError, main


def test_latency_timer_check(tmp_path):
    dev = tmp_path / "sys" / "ttyUSB0"
    dev.mkdir(parents=True)
    (dev / "latency_timer").write_text("16\n")
    ms, warn = st.check_latency_timer("/dev/ttyUSB0", sysfs=str(tmp_path / "sys"))
    assert ms == 16 and "echo 1 | sudo tee" in warn and "latency_timer" in warn
    (dev / "latency_timer").write_text("1\n")
    assert st.check_latency_timer("/dev/ttyUSB0", sysfs=str(tmp_path / "sys")) == (1, None)
    assert st.check_latency_timer("/dev/pts/3", sysfs=str(tmp_path / "sys")) == (None, None)


def test_baud_register_values():
    assert st.baud_register_value(2, 1_000_000) == 3
    assert st.baud_register_value(2, 57600) == 1
    assert st.baud_register_value(1, 1_000_000) == 1
    assert st.baud_register_value(1, 57600) == 34     # 2 Mbps / 35 = 57143
    with pytest.raises(CliError, match="X-series"):
        st.baud_register_value(2, 250000)


def test_id_ranges(capsys):
    assert st._ids("3") == range(3, 4) and st._ids("0-252") == range(0, 253)
    with pytest.raises(ArgumentTypeError):
        st._ids("5-300")
    with pytest.raises(ArgumentTypeError):
        st._ids("x")
    assert main(["servo", "scan", "--port", "/dev/null", "--ids", "5-300"]) == 2
    assert "--ids" in capsys.readouterr().err


def test_open_error_is_a_user_error(capsys):
    assert main(["servo", "scan", "--port", "/dev/nonexistent_port_h7"]) == 1
    assert "not found" in capsys.readouterr().err


def test_tool_addresses_agree_with_the_simulated_control_tables():
    from nervo.sim.dxl_control_table import AX_12A, XL330_M288, XL430_W250

    names = {"model": "model_number", "firmware": "firmware_version", "id": "id",
             "baud": "baud_rate", "return_delay": "return_delay_time", "torque": "torque_enable",
             "present_position": "present_position", "drive_mode": "drive_mode"}
    for proto, models in ((2, (XL330_M288, XL430_W250)), (1, (AX_12A,))):
        for m in models:
            for key, name in names.items():
                if key in st.ADDR[proto]:
                    assert st.ADDR[proto][key] == m.item(name).addr, (m.name, key)
            assert st.ADDR[proto]["present_position_size"] == m.item("present_position").size
            assert st.CENTER_COUNT[proto] == m.center_count
            assert st.MODEL_NAMES[m.model_number] == m.name
    for bps, value in st.X_BAUD_VALUES.items():
        if value in XL430_W250.baud_values:
            assert XL430_W250.baud_values[value] == bps
