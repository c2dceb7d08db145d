"""Servo tools pieces that need no bus (the bus-backed ones are in hil_tests/)."""
from __future__ import annotations

import json
from argparse import ArgumentTypeError

import pytest

from nervo.host.servo import servo_tools as st
from nervo.host.servo import servo_tools_cli as stc
from nervo.host.servo.servo_tools_cli import _ids
from nervo.cli import main
from nervo.host.errors import InputError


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
    with pytest.raises(InputError, match="X-series"):
        st.baud_register_value(2, 250000)


def test_id_ranges(capsys):
    assert _ids("3") == range(3, 4) and _ids("0-252") == range(0, 253)
    with pytest.raises(ArgumentTypeError):
        _ids("5-300")
    with pytest.raises(ArgumentTypeError):
        _ids("x")
    assert main(["servo", "scan", "--port", "/dev/null", "--ids", "5-300"]) == 2
    assert "--ids" in capsys.readouterr().err


def test_open_error_is_a_user_error(capsys):
    assert main(["servo", "scan", "--port", "/dev/nonexistent_port_h7"]) == 1
    assert "not found" in capsys.readouterr().err


def test_scan_json_stays_json_with_a_latency_warning(monkeypatch, capsys):
    """The USB-latency warning and the progress go to stderr: stdout is the JSON alone."""
    monkeypatch.setattr(stc, "check_latency_timer", lambda port: (16, "latency timer is 16 ms"))
    calls = {}

    def fake_scan(path, **kw):
        calls.update(kw)
        if kw["progress"]:
            kw["progress"](2, 57600, 0, 253, [])
        return [st.Found(2, 57600, 1, 1200, 38)]

    monkeypatch.setattr(stc, "scan", fake_scan)
    assert main(["servo", "scan", "--port", "/dev/ttyUSB9", "--latency-ms", "1", "--json"]) == 0
    out, err = capsys.readouterr()
    assert json.loads(out) == [{"protocol": 2, "baud": 57600, "id": 1, "model_number": 1200,
                                "firmware": 38, "model": "XL330-M288-T"}]
    assert "warning: latency timer is 16 ms" in err and "scan: Protocol 2.0 at 57600" in err
    assert calls["done"] is None          # nothing expected: the whole scan
    assert main(["servo", "scan", "--port", "/dev/ttyUSB9", "--expect", "2", "--quiet"]) == 1
    out, err = capsys.readouterr()
    assert "found 1 of the 2 servos expected" in err and "scan:" not in err
    assert calls["done"]([st.Found(2, 1, 1, 1, 1), st.Found(2, 1, 2, 1, 1)])
