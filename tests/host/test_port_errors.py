"""Bug: every link command crashed with serial.SerialException when the port was shared or its
other end went away (`robot info`, `robot estop`, `robot telemetry`, `upload`, `servo-map get`);
in 5 of 6 runs `robot estop` beside a telemetry stream delivered the stop but showed a
traceback. Now ports are opened exclusively, a busy port names the process that holds it, and a
port that fails under a request is one line saying so (docs/host_link.md "Ports")."""
import subprocess
import sys

import pytest
import serial

from fake_robot import PtyRobot, PyBoard
from nervo.host.robot import link
from nervo.host.gait.bench_gait import bench_gait
from nervo.cli import main

# pyserial's own text when the other end of a port goes away (serialposix.py read())
GONE = ("device reports readiness to read but returned no data (device disconnected or "
        "multiple access on port?)")


@pytest.fixture(scope="module")
def gait_file(tmp_path_factory):
    image, _ = bench_gait(height=3, seed=4)
    path = tmp_path_factory.mktemp("g") / "g.nvg"
    image.save(path)
    return path


class VanishingPort:
    """A real pyserial port on the fake robot's pty whose other end goes away after `reads`
    reads: then every read and write raises pyserial's SerialException, as on a board that was
    unplugged or a port another program took."""

    def __init__(self, port, reads: int):
        self.port, self.left = port, reads

    @property
    def in_waiting(self):
        return self.port.in_waiting

    def write(self, data):
        if self.left < 0:
            raise serial.SerialException("write failed: [Errno 5] Input/output error")
        return self.port.write(data)

    def read(self, size=1):
        self.left -= 1
        if self.left < 0:
            raise serial.SerialException(GONE)
        return self.port.read(size)

    def close(self):
        self.port.close()


def _one_clean_line(err: str) -> str:
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.startswith("nervo: error")]
    assert "Traceback" not in err and "SerialException" not in err, err
    assert len(lines) == 1, err
    return lines[0]


@pytest.mark.parametrize("reads", [0, 4, 40])
@pytest.mark.parametrize("cmd", [["robot", "info"], ["robot", "estop"],
                                 ["robot", "telemetry", "--seconds", "0.5"],
                                 ["upload", "GAIT"], ["servo-map", "get"]])
def test_a_port_whose_other_end_goes_away_is_one_line(cmd, reads, gait_file, monkeypatch, capsys):
    board = PyBoard(board="fakebot")
    board.preload(gait_file.read_bytes(), slot=1, seq=5)
    real = link.open_serial
    monkeypatch.setattr(link, "open_serial",
                        lambda p, baud=115200, timeout_s=0.05: VanishingPort(real(p, baud), reads))
    argv = [str(gait_file) if a == "GAIT" else a for a in cmd]
    with PtyRobot(board) as robot:
        rc = main([*argv, "--port", robot.path, "--timeout", "0.3"])
    out = capsys.readouterr()
    if rc == 0:
        # the command finished before the port went away (INFO needs a few reads); a
        # telemetry stream reads until its end, so it always meets the failure
        assert reads > 0 and cmd[1:2] != ["telemetry"] and "Traceback" not in out.err
        return
    line = _one_clean_line(out.err)
    if reads > 0 and "firmware refused SERVO_MAP_GET" in line:
        return   # the fake board has no servo map: refused before the port went away
    assert robot.path in line and "went away" in line, line
    if cmd[1:2] == ["estop"]:
        assert "cut its servo power" in line


def test_a_busy_port_names_the_process_that_holds_it(capsys):
    with PtyRobot(PyBoard(board="fakebot")) as robot:
        holder = subprocess.Popen(
            [sys.executable, "-c", "import serial, sys, time\n"
             "s = serial.Serial(sys.argv[1], exclusive=True)\nprint('held', flush=True)\n"
             "time.sleep(60)", robot.path], stdout=subprocess.PIPE, text=True)
        try:
            assert holder.stdout.readline().strip() == "held"
            for cmd in (["robot", "info"], ["robot", "estop"], ["servo-map", "get"]):
                rc = main([*cmd, "--port", robot.path, "--timeout", "0.3"])
                line = _one_clean_line(capsys.readouterr().err)
                assert rc != 0 and f"{robot.path} is busy" in line, line
                assert f"pid {holder.pid} (" in line and "python" in line, line
        finally:
            holder.kill()
            holder.wait()
        # and our own exclusive open: a second open of a port we hold is refused
        first = link.open_serial(robot.path)
        try:
            with pytest.raises(serial.SerialException, match="exclusively lock"):
                link.open_serial(robot.path)
        finally:
            first.close()
