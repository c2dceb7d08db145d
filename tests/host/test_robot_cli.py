"""`nervo robot info|start|stop|estop|telemetry` against the fake robot on a pty."""
import json
import struct

import pytest

from fake_robot import PtyRobot, PyBoard
from nervo.host.robot import link
from nervo.host.gait.bench_gait import bench_gait
from nervo.cli import main
from nervo.host.robot.telemetry import parse_telemetry


@pytest.fixture(scope="module")
def gait_bytes():
    image, _ = bench_gait(height=3, seed=4)
    return image.to_bytes()


@pytest.fixture
def board(gait_bytes):
    b = PyBoard(board="fakebot")
    b.preload(gait_bytes, slot=1, seq=5)
    return b


def test_info_json_reports_board_state_and_slots(board, capsys):
    with PtyRobot(board) as robot:
        assert main(["robot", "info", "--port", robot.path, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["board"] == "fakebot" and d["firmware"] == "0.1.0" and d["run_state"] == "idle"
    assert d["active_slot"] == 1 and d["joints"] == 8
    assert d["slots"][1]["valid"] and d["slots"][1]["sequence"] == 5 and not d["slots"][0]["valid"]


def test_start_stop_estop_change_the_robot_state(board, capsys):
    with PtyRobot(board) as robot:
        assert main(["robot", "start", "--port", robot.path, "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["run_state"] == "running"
        assert main(["robot", "stop", "--port", robot.path]) == 0
        assert "STOP done: state stopped" in capsys.readouterr().out
        board.commands.clear()
        assert main(["robot", "estop", "--port", robot.path, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["run_state"] == "e-stopped"
    assert board.commands[0] == link.Cmd.ESTOP        # nothing is asked before stopping
    assert board.info.stop_reason == 2


def test_start_without_a_gait_says_so(capsys):
    with PtyRobot(PyBoard()) as robot:
        assert main(["robot", "start", "--port", robot.path]) == 1
    assert "no gait loaded" in capsys.readouterr().err


def test_telemetry_streams_json_lines_and_plots(board, tmp_path, capsys):
    board.info.run_state = 2
    png = tmp_path / "t.png"
    with PtyRobot(board) as robot:
        assert main(["robot", "telemetry", "--port", robot.path, "--json", "--seconds", "0.4",
                     "--period-ms", "10", "--plot", str(png)]) == 0
    lines = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
    samples = [r for r in lines if r["kind"] == "sample"]
    assert len(samples) >= 5
    assert all(len(r["goal_rad"]) == 8 and len(r["osc"]) == 8 for r in samples)
    assert [r["tick"] for r in samples] == sorted(r["tick"] for r in samples)
    assert board.telemetry_period_ms == 0                 # the stream was stopped at the end
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_telemetry_table_has_a_header_and_rows(board, capsys):
    with PtyRobot(board) as robot:
        assert main(["robot", "telemetry", "--port", robot.path, "--seconds", "0.2"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:4] == ["tick", "time_s", "state", "tick_us"]
    assert len(out) >= 3 and "idle" in out[1]


def test_sample_record_layout_matches_the_firmware():
    """nv_app_loop.c: 28-byte header, then goal, present, oscillator (Q16) and load per joint."""
    head = struct.pack("<BBBBIIHHIIHH", 1, 2, 0, 2, 77, 123456, 400, 1, 9, 3, 0, 4)
    joints = struct.pack("<iiih", 1 << 15, -(1 << 16), 3 << 16, -7)
    joints += struct.pack("<iiih", 0, 1 << 14, -(1 << 15), 100)
    rec = parse_telemetry(head + joints)
    assert rec["tick"] == 77 and rec["time_us"] == 123456 and rec["state"] == "running"
    assert rec["tick_us"] == 400 and rec["bus"] == {"timeouts": 9, "corrupt": 3, "alerts": 0,
                                                    "status_errors": 4}
    assert rec["goal_rad"] == [0.5, 0.0] and rec["present_rad"] == [-1.0, 0.25]
    assert rec["osc"] == [3.0, -0.5] and rec["load_raw"] == [-7, 100]
    stop = parse_telemetry(bytes([2, 3, 4, 5]) + struct.pack("<I", 9) + b"bus silent")
    assert stop == {"kind": "stop", "tick": 9, "state": "stopped",
                    "stop_reason": "a servo stopped answering", "servo_id": 5, "text": "bus silent"}
    with pytest.raises(ValueError, match="expected"):
        parse_telemetry(head + joints[:-1])
    with pytest.raises(ValueError, match="kind"):
        parse_telemetry(b"\x09")


def test_plot_only_with_telemetry(capsys):
    assert main(["robot", "info", "--port", "/dev/null", "--plot", "x.png"]) == 2
    assert "unrecognized arguments: --plot" in capsys.readouterr().err
