"""`nervo flash`: the loader each board takes and its arguments (a fake loader on PATH records
them), the reset-to-bootloader touch (on a pty, whose line settings the test reads back), and
the port found by USB VID:PID."""
import os
import pty
import stat
import termios
from types import SimpleNamespace

import pytest

from nervo.host.robot import flash as fl
from nervo.cli import main


@pytest.fixture
def fake_loaders(tmp_path, monkeypatch):
    """bossac and teensy_loader_cli on PATH that write their arguments to a log, one per line."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    log = tmp_path / "loader.log"
    for name in ("bossac", "teensy_loader_cli"):
        exe = bindir / name
        exe.write_text("#!/bin/sh\n"
                       f'printf "%s\\n" "$(basename "$0")" "$@" > "{log}"\n'
                       'exit "${FAKE_LOADER_RC:-0}"\n')
        exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("PATH", f"{bindir}{os.pathsep}{os.environ['PATH']}")
    return log


@pytest.fixture
def board_pty():
    """A pty standing in for the board's USB serial port; the test keeps the slave open so the
    line settings the touch made stay readable after it closes its own descriptor."""
    master, slave = pty.openpty()
    path = os.ttyname(slave)
    attr = termios.tcgetattr(slave)
    attr[4] = attr[5] = termios.B115200
    termios.tcsetattr(slave, termios.TCSANOW, attr)
    yield path, slave
    os.close(master)
    os.close(slave)


def _image(tmp_path, suffix):
    img = tmp_path / f"nervo{suffix}"
    img.write_bytes(bytes(range(64)))
    return img


def test_openrb150_touches_1200_baud_then_runs_bossac(tmp_path, fake_loaders, board_pty, capsys):
    port, slave = board_pty
    img = _image(tmp_path, ".bin")
    assert main(["flash", "--board", "openrb150", "--port", port, "--image", str(img),
                 "--wait-s", "0.2"]) == 0
    assert termios.tcgetattr(slave)[5] == termios.B1200   # the touch set 1200 baud
    args = fake_loaders.read_text().splitlines()
    assert args == ["bossac", f"--port={port}", "-U", "-i", "-e", "-w", "-v", "--offset=0x2000",
                    str(img), "-R"]
    assert "flashed ROBOTIS OpenRB-150" in capsys.readouterr().out


def test_teensy41_touches_134_baud_then_runs_teensy_loader_cli(tmp_path, fake_loaders, board_pty):
    port, slave = board_pty
    img = _image(tmp_path, ".hex")
    assert main(["flash", "--board", "teensy41", "--port", port, "--image", str(img)]) == 0
    assert termios.tcgetattr(slave)[5] == termios.B134
    assert fake_loaders.read_text().splitlines() == ["teensy_loader_cli", "--mcu=TEENSY41", "-w",
                                                     "-v", str(img)]


def test_the_port_is_found_by_usb_vid_pid(tmp_path, fake_loaders, board_pty, monkeypatch):
    port, slave = board_pty
    ports = [SimpleNamespace(device="/dev/ttyUSB9", vid=0x0403, pid=0x6001),   # an FTDI adapter
             SimpleNamespace(device=port, vid=0x2F5D, pid=0x2202)]
    monkeypatch.setattr("serial.tools.list_ports.comports", lambda: ports)
    img = _image(tmp_path, ".bin")
    assert main(["flash", "--board", "openrb150", "--image", str(img), "--wait-s", "0.2"]) == 0
    assert f"--port={port}" in fake_loaders.read_text().splitlines()
    assert termios.tcgetattr(slave)[5] == termios.B1200


def test_no_board_and_two_boards_are_clear_errors(tmp_path, fake_loaders, monkeypatch, capsys):
    img = _image(tmp_path, ".bin")
    monkeypatch.setattr("serial.tools.list_ports.comports", lambda: [])
    assert main(["flash", "--board", "openrb150", "--image", str(img)]) == 1
    assert "no ROBOTIS OpenRB-150 found (USB 2F5D:2202)" in capsys.readouterr().err
    two = [SimpleNamespace(device=f"/dev/ttyACM{k}", vid=0x2F5D, pid=0x2202) for k in (0, 1)]
    monkeypatch.setattr("serial.tools.list_ports.comports", lambda: two)
    assert main(["flash", "--board", "openrb150", "--image", str(img)]) == 1
    assert "choose one with --port" in capsys.readouterr().err
    assert not fake_loaders.exists()   # the loader never ran


def test_wrong_image_kind_missing_loader_and_loader_failure(tmp_path, fake_loaders, board_pty,
                                                            monkeypatch, capsys):
    port, _ = board_pty
    hexfile = _image(tmp_path, ".hex")
    assert main(["flash", "--board", "openrb150", "--port", port, "--image", str(hexfile)]) == 1
    assert "takes a .bin image" in capsys.readouterr().err
    monkeypatch.setenv("FAKE_LOADER_RC", "3")
    assert main(["flash", "--board", "teensy41", "--port", port, "--image", str(hexfile)]) == 1
    assert "teensy_loader_cli failed (exit 3)" in capsys.readouterr().err
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert main(["flash", "--board", "teensy41", "--port", port, "--image", str(hexfile)]) == 1
    assert "apt-get install -y teensy-loader-cli" in capsys.readouterr().err


def test_openrb150_bootloader_that_never_appears(tmp_path, fake_loaders, monkeypatch, capsys):
    calls = {"n": 0}

    def comports():   # the board is there for the touch, then gone for good
        calls["n"] += 1
        return [SimpleNamespace(device="/nonexistent/ttyACM0", vid=0x2F5D, pid=0x2202)] \
            if calls["n"] == 1 else []

    monkeypatch.setattr("serial.tools.list_ports.comports", comports)
    monkeypatch.setattr(fl, "touch", lambda port, baud: None)
    img = _image(tmp_path, ".bin")
    assert main(["flash", "--board", "openrb150", "--image", str(img), "--wait-s", "0.3"]) == 1
    assert "bootloader did not show up" in capsys.readouterr().err
    assert not fake_loaders.exists()
