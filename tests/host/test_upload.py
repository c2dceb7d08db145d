"""`nervo upload GAIT --port PORT`: against the firmware's own link server (C, over RAM) and a
Python fake robot, both on a pty opened by pyserial like a board."""
import json

import pytest
import serial

from fake_robot import CBoard, PtyRobot, PyBoard
from nervo.host.robot import link, robot_port
from nervo.host.gait.bench_gait import bench_gait
from nervo.cli import main
from nervo.host.gait.gait_image import body_hash

FAST = ["--timeout", "0.3", "--retries", "2"]


@pytest.fixture(scope="module")
def gaits(tmp_path_factory):
    d = tmp_path_factory.mktemp("gaits")
    a, _ = bench_gait(height=4, seed=1)
    b, _ = bench_gait(height=5, seed=2)
    a.save(d / "a.nvg")
    b.save(d / "b.nvg")
    return d / "a.nvg", d / "b.nvg"


def test_upload_to_the_firmware_link_server_stores_the_exact_image(gaits, capsys):
    a, _ = gaits
    with PtyRobot(CBoard()) as robot:
        assert main(["upload", str(a), "--port", robot.path, "--json", *FAST]) == 0
        rep = json.loads(capsys.readouterr().out)
        slot, seq, stored = robot.board.boot_slot()
    assert stored == a.read_bytes()
    assert (rep["slot"], rep["sequence"]) == (slot, seq)
    assert rep["bytes"] == len(stored) and rep["body"] == "bench-quadruped-8j"


def test_upload_prints_slot_and_sequence_and_activates(gaits, capsys):
    a, b = gaits
    board = PyBoard()
    board.preload(a.read_bytes(), slot=0, seq=7)
    with PtyRobot(board) as robot:
        assert main(["upload", str(b), "--port", robot.path, *FAST]) == 0
    out = capsys.readouterr()
    assert "slot 1, sequence 9, active now" in out.out     # 8 at COMMIT, 9 once activated
    assert board.info.active_slot == 1 and board.slots[1][1] == b.read_bytes()
    assert board.slots[0] == (7, a.read_bytes(), True)    # the old gait kept for fallback
    assert "upload" in out.err                             # tqdm's bar went to stderr


def test_a_corrupt_file_is_refused_before_anything_is_sent(gaits, tmp_path, capsys):
    a, _ = gaits
    bad = bytearray(a.read_bytes())
    bad[100] ^= 0xFF
    path = tmp_path / "bad.nvg"
    path.write_bytes(bad)
    with PtyRobot(PyBoard()) as robot:
        assert main(["upload", str(path), "--port", robot.path, *FAST]) == 1
        assert robot.received == b""
    err = capsys.readouterr().err
    assert "CRC-32 mismatch" in err and "Nothing was sent" in err


def test_a_gait_for_another_body_is_refused_naming_both(gaits, capsys):
    a, _ = gaits
    board = PyBoard(body_hash=body_hash("frog"), n_joints=4, n_terminals=30)
    with PtyRobot(board) as robot:
        assert main(["upload", str(a), "--port", robot.path, *FAST]) == 1
    err = capsys.readouterr().err
    assert "body signature mismatch" in err
    assert "'bench-quadruped-8j'" in err and "'frog'" in err
    assert link.Cmd.UPLOAD_BEGIN not in board.commands


def test_a_lost_chunk_ack_is_retried_and_nothing_is_written_twice(gaits, capsys):
    a, _ = gaits
    board = PyBoard()
    board.drop_replies = {(link.Cmd.UPLOAD_CHUNK, 2), (link.Cmd.UPLOAD_CHUNK, 5)}
    with PtyRobot(board) as robot:
        assert main(["upload", str(a), "--port", robot.path, "--json", *FAST]) == 0
    rep = json.loads(capsys.readouterr().out)
    offsets = [off for off, _ in board.writes]
    assert offsets == sorted(set(offsets))                 # each chunk written once, in order
    assert board.slots[rep["slot"]][1] == a.read_bytes()


def test_a_cable_pulled_mid_upload_leaves_the_previous_gait_active(gaits, capsys):
    a, b = gaits
    board = PyBoard()
    board.preload(a.read_bytes(), slot=0, seq=3)
    board.silent_after_chunks = 4
    with PtyRobot(board) as robot:
        assert main(["upload", str(b), "--port", robot.path, "--timeout", "0.1",
                     "--retries", "1"]) == 1
    err = capsys.readouterr().err
    assert "upload stopped at byte 256 of" in err
    assert "the running gait (slot 0, CRC-32 0x" in err and "slot 0 stays the boot gait" in err
    assert board.info.active_slot == 0 and board.slots[1] is None


def test_a_refused_commit_says_the_previous_gait_stays(gaits, capsys):
    a, b = gaits
    board = PyBoard()
    board.preload(a.read_bytes(), slot=1, seq=2)
    board.fail_commit = "storage write failed"
    with PtyRobot(board) as robot:
        assert main(["upload", str(b), "--port", robot.path, *FAST]) == 1
    err = capsys.readouterr().err
    assert "storage write failed" in err and "the running gait (slot 1, CRC-32" in err
    assert "slot 1 stays the boot gait" in err
    assert board.info.active_slot == 1


def test_a_running_robot_is_asked_to_stop_first(gaits, capsys):
    a, b = gaits
    board = PyBoard()
    board.preload(a.read_bytes())
    board.info.run_state = 2
    with PtyRobot(board) as robot:
        assert main(["upload", str(b), "--port", robot.path, *FAST]) == 1
    assert "nervo robot stop" in capsys.readouterr().err


def test_silence_is_wrong_port_or_firmware_not_running(gaits, capsys):
    a, _ = gaits
    board = PyBoard()
    board.silent = True
    with PtyRobot(board) as robot:
        assert main(["upload", str(a), "--port", robot.path, "--timeout", "0.1",
                     "--retries", "1"]) == 1
    err = capsys.readouterr().err
    assert "no answer to INFO" in err and "wrong port or baud rate" in err


def test_a_firmware_of_another_link_version_is_named(gaits, capsys):
    a, _ = gaits
    with PtyRobot(PyBoard(version=link.VERSION + 1)) as robot:
        assert main(["upload", str(a), "--port", robot.path, "--timeout", "0.1",
                     "--retries", "1"]) == 1
    err = capsys.readouterr().err
    assert f"the firmware speaks {link.VERSION + 1}, this nervo speaks {link.VERSION}" in err


def test_port_errors_say_how_to_fix_them(gaits, capsys):
    a, _ = gaits
    assert main(["upload", str(a), "--port", "/dev/ttyNERVO_NONE"]) == 1
    assert "serial port /dev/ttyNERVO_NONE not found" in capsys.readouterr().err
    exc = serial.SerialException(13, "could not open port /dev/ttyACM0: [Errno 13] Permission denied")
    text = robot_port.port_open_error("/dev/ttyACM0", exc)
    assert "dialout" in text and "usermod" in text


def test_a_chunk_damaged_on_the_line_is_resent_without_restarting_the_upload(gaits, capsys):
    a, _ = gaits
    board = PyBoard()
    board.damage_chunks = {3}
    with PtyRobot(board) as robot:
        assert main(["upload", str(a), "--port", robot.path, "--json", *FAST]) == 0
    out = capsys.readouterr()
    rep = json.loads(out.out)
    assert rep["restarts"] == 0 and "starting the upload again" not in out.err
    assert board.slots[rep["slot"]][1] == a.read_bytes()
    assert board.commands.count(link.Cmd.UPLOAD_BEGIN) == 1


def test_line_damage_every_time_gives_up_and_keeps_the_old_gait(gaits, capsys):
    a, b = gaits
    board = PyBoard()
    board.preload(a.read_bytes(), slot=0, seq=1)
    board.damage_chunks = set(range(1, 200))
    with PtyRobot(board) as robot:
        assert main(["upload", str(b), "--port", robot.path, *FAST]) == 1
    err = capsys.readouterr().err
    assert "CRC" in err and "the running gait (slot 0, CRC-32" in err
    assert "slot 0 stays the boot gait" in err
    assert board.commands.count(link.Cmd.UPLOAD_BEGIN) == 3
