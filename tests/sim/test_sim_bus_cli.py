"""`nervo sim-bus` pieces that need no pty: servos from a manifest, the control channel."""
from __future__ import annotations

import json
import os
import termios
import tty

import pytest

from nervo.host.errors import InputError
from nervo.sim.bus.dxl_bus import DxlBus
from nervo.sim.bus.sim_bus import ControlChannel, line_baud, servos_for_body


def test_servos_for_body_defaults_and_models(tmp_path):
    man, servos = servos_for_body("frog")
    assert [s.id for s in servos] == [1, 2, 3, 4]
    assert {s.model.name for s in servos} == {"XL330-M288-T"}
    assert all(s.baud_bps == 1_000_000 for s in servos)
    _, ax = servos_for_body("frog", protocol=1, baud=57600)
    assert {s.model.name for s in ax} == {"AX-12A"} and ax[0].baud_bps == 57143
    raw = json.loads(man.path.read_text())
    raw["mjcf"] = str(man.mjcf_path)
    raw["joints"][1]["servo_model"] = "XL430-W250"
    p = tmp_path / "m.json"
    p.write_text(json.dumps(raw))
    _, mixed = servos_for_body(str(p))
    assert [s.model.name for s in mixed] == ["XL330-M288-T", "XL430-W250-T", "XL330-M288-T",
                                             "XL330-M288-T"]
    raw["joints"][1]["servo_model"] = "AX-12A"
    p.write_text(json.dumps(raw))
    with pytest.raises(InputError, match="mix Protocol 1.0 and 2.0"):
        servos_for_body(str(p))
    with pytest.raises(InputError, match="speaks Protocol 2.0"):
        servos_for_body("frog", protocol=1, model="XL330-M288-T")
    with pytest.raises(InputError, match="cannot run at 12345"):
        servos_for_body("frog", baud=12345)
    with pytest.raises(InputError, match="unknown body"):
        servos_for_body("no_such_body")


def test_control_channel_commands_and_version(tmp_path):
    _, servos = servos_for_body("frog")
    bus = DxlBus(servos, protocol=2)
    ch = ControlChannel(str(tmp_path / "ctl"), bus)
    try:
        assert ch.command(b'{"v": 2, "cmd": "state"}')["error"].startswith("control version 2")
        assert not ch.command(b"not json")["ok"]
        ok = ch.command(b'{"v": 1, "cmd": "fault", "kind": "drop_reply", "id": 2}')
        assert ok == {"ok": True}
        assert bus._faults[0].kind == "drop_reply"
        assert "unknown fault" in ch.command(b'{"v": 1, "cmd": "fault", "kind": "melt"}')["error"]
        ch.command(b'{"v": 1, "cmd": "servo", "id": 3, "temperature_c": 88, "blocked": true}')
        assert servos[2].temperature_c == 88 and servos[2].plant.blocked
        assert not ch.command(b'{"v": 1, "cmd": "servo", "id": 9}')["ok"]
        ch.command(b'{"v": 1, "cmd": "unplug", "id": 4}')
        assert 4 in bus._unplugged
        state = ch.command(b'{"v": 1, "cmd": "state"}')
        assert [s["id"] for s in state["servos"]] == [1, 2, 3, 4]
    finally:
        ch.close()
    assert not os.path.exists(tmp_path / "ctl")


def test_line_baud_reads_the_clients_setting_on_a_pty():
    m, s = os.openpty()
    try:
        tty.setraw(s)
        attr = termios.tcgetattr(s)
        attr[4] = attr[5] = termios.B57600
        termios.tcsetattr(s, termios.TCSANOW, attr)
        assert line_baud(m) == 57600     # one termios for both ends of a pty
    finally:
        os.close(m)
        os.close(s)
