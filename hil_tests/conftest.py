"""Fixtures for hardware-in-the-loop tests: `nervo sim-bus` in a subprocess on a pty.

SimBus starts the real command (the same one a user runs), waits for its --port-file, and
talks to its --control-socket to inject faults; teardown sends SIGTERM and waits.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NERVO = [sys.executable, "-m", "nervo"]


def many_servo_manifest(path: Path, n: int, *, servo_model: str | None = None) -> Path:
    """A manifest with n joints (servo IDs 1..n) reusing the frog's MJCF: the bus only needs the
    joints' servo IDs, and a thesis body has at most 6."""
    frog = json.loads((ROOT / "bodies/frog/manifest.json").read_text())
    raw = dict(frog)
    raw["name"] = f"bus{n}"
    raw["mjcf"] = str(ROOT / "bodies/frog" / frog["mjcf"])
    raw["joints"] = [{"name": f"j{k + 1}", "servo_id": k + 1, "lo_rad": -1.0, "hi_rad": 1.0,
                      "gain": 1.0} for k in range(n)]
    raw["start_pose"] = {"root_pitch_rad": 0.0, "joints_rad": {f"j{k + 1}": 0.0 for k in range(n)}}
    if servo_model:
        raw["servo_model"] = servo_model
    path.write_text(json.dumps(raw, indent=2))
    return path


class SimBus:
    def __init__(self, tmp: Path, body: str, *extra: str) -> None:
        self.port_file = tmp / "port"
        self.ctl_path = str(tmp / "ctl")
        self.log_path = tmp / "bus.jsonl"
        cmd = [*NERVO, "sim-bus", body, "--port-file", str(self.port_file), "--control-socket",
               self.ctl_path, "--bus-log", str(self.log_path), *extra]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
        deadline = time.monotonic() + 20.0
        while not self.port_file.exists():
            if self.proc.poll() is not None:
                raise RuntimeError(f"sim-bus exited: {self.proc.stderr.read()}")
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("sim-bus did not write its port file within 20 s")
            time.sleep(0.02)
        self.port = self.port_file.read_text().strip()
        self._sock: socket.socket | None = None

    def control(self, **req) -> dict:
        if self._sock is None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self._sock.connect(self.ctl_path)
            self._file = self._sock.makefile("rb")
        self._sock.sendall((json.dumps({"v": 1, **req}) + "\n").encode())
        reply = json.loads(self._file.readline())
        assert reply.get("ok"), reply
        return reply

    def stop(self, sig: int = signal.SIGTERM) -> int:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@pytest.fixture
def start_sim_bus(tmp_path):
    buses: list[SimBus] = []

    def start(body: str, *extra: str) -> SimBus:
        d = tmp_path / f"bus{len(buses)}"
        d.mkdir()
        b = SimBus(d, body, *extra)
        buses.append(b)
        return b

    yield start
    for b in buses:
        b.stop()


@pytest.fixture
def dxl():
    import dynamixel_sdk

    return dynamixel_sdk


def open_sdk_port(sdk, path: str, baud: int = 1_000_000, latency_ms: float = 50.0):
    """An SDK PortHandler whose reply timeouts budget latency_ms instead of the SDK's 16 ms:
    the SDK's deadlines are wall-clock, and a busy 2-core machine sometimes runs the sim-bus
    process late. Everything else is the SDK's own code."""

    class Port(sdk.PortHandler):
        def setPacketTimeout(self, packet_length):  # noqa: N802 - SDK API
            self.packet_start_time = self.getCurrentTime()
            self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * latency_ms + 2.0

    port = Port(path)
    assert port.openPort()
    assert port.setBaudRate(baud)
    return port


@pytest.fixture(name="many_servo_manifest")
def _many_servo_manifest_fixture():
    return many_servo_manifest


@pytest.fixture(name="open_sdk_port")
def _open_sdk_port_fixture():
    return open_sdk_port


def pytest_configure(config):
    config.addinivalue_line("markers", "hil: runs a nervo sim-bus (or virtual robot) subprocess")
    os.environ.setdefault("PYTHONUNBUFFERED", "1")


@pytest.fixture(scope="module")
def firmware():
    """The posix firmware the virtual robot runs (built when its sources are newer), or a skip."""
    from nervo.host.errors import NervoError
    from nervo.sim.robot.firmware_build import find_firmware

    try:
        return find_firmware()
    except NervoError as exc:
        pytest.skip(f"no posix firmware: {exc}")
