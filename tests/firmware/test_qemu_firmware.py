"""The bare-metal firmware (build/mps2/nervo-fw.elf) on qemu-system-arm's mps2-an386: it boots,
answers INFO on its link UART (UART1), takes a gait upload and runs the gait's ticks against
simulated servos on its bus UART (UART2). Both UARTs are unix sockets of QEMU's; UART0 is
stdout. No assertion on speed: the timeouts only guard against a hang."""
from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import fw_robot  # noqa: E402
from nervo.host.robot.link import Err, LinkClient, RemoteError  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
ELF = ROOT / "build" / "mps2" / "nervo-fw.elf"
QEMU = "qemu-system-arm"


@pytest.fixture(scope="module")
def elf() -> Path:
    if shutil.which(QEMU) is None or shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("needs qemu-system-arm and arm-none-eabi-gcc "
                    "(apt-get install -y qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    subprocess.run(["make", "-s", "firmware-qemu"], cwd=ROOT, check=True, timeout=300,
                   stdout=subprocess.DEVNULL)
    return ELF


def connect(path: Path, timeout_s: float = 30.0) -> socket.socket:
    end = time.monotonic() + timeout_s
    while True:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            s.connect(str(path))
            return s
        except OSError:
            s.close()
            if time.monotonic() > end:
                raise
            time.sleep(0.05)


class BusServer(threading.Thread):
    """The servos behind UART2, in real time."""

    def __init__(self, sock: socket.socket, servos: fw_robot.FakeServos):
        super().__init__(daemon=True)
        self.sock, self.servos = sock, servos
        self.stop = False

    def run(self) -> None:
        self.sock.settimeout(0.1)
        while not self.stop:
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                continue
            except OSError:
                return
            if not data:
                return
            reply = self.servos.feed(data)
            if reply:
                self.sock.sendall(reply)


def test_qemu_boots_answers_info_uploads_and_runs(elf, tmp_path):
    link_path, bus_path = tmp_path / "link.sock", tmp_path / "bus.sock"
    proc = subprocess.Popen(
        [QEMU, "-M", "mps2-an386", "-nographic", "-monitor", "none",
         "-semihosting-config", "enable=on,target=native",
         "-serial", "stdio",
         "-serial", f"unix:{link_path},server=on,wait=off",
         "-serial", f"unix:{bus_path},server=on,wait=off",
         "-kernel", str(elf)],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    bus = None
    try:
        link = connect(link_path)
        bus = BusServer(connect(bus_path), fw_robot.FakeServos({1: 2048 + 100, 2: 2048 - 100}))
        bus.start()
        client = LinkClient(fw_robot.SocketPort(link), timeout_s=3.0, retries=3)
        info = client.info()
        assert info.board == "mps2-an386"
        assert info.run_state == 0 and info.active_slot == 0xFF

        client.servo_map_set(fw_robot.servo_map(soft_speed=3.0))
        image = fw_robot.gait_image()
        slot, _seq = client.upload(image)
        client.activate(slot)
        assert client.info().n_joints == 2
        client.set_telemetry(50)
        client.start()

        end = time.monotonic() + 120
        samples = []
        while time.monotonic() < end:
            client.info()
            samples = fw_robot.telemetry_samples(client.telemetry)
            if samples and samples[-1]["state"] == fw_robot.RUNNING and samples[-1]["ticks"] > 100:
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f"the gait did not run 100 ticks; last samples {samples[-3:]}")
        run = [s for s in samples if s["state"] == fw_robot.RUNNING]
        assert all(-0.5001 <= s["goal_rad"][0] <= 0.5001 for s in run)
        assert bus.servos.torque(1) == 1 and bus.servos.goal_writes > 100

        bad = bytearray(image)
        bad[90] ^= 0x01
        with pytest.raises(RemoteError) as e:
            client.upload(bytes(bad))
        assert e.value.code == Err.IMAGE
        assert client.info().run_state == fw_robot.RUNNING

        client.estop()
        info = client.info()
        assert info.run_state == 4 and info.stop_reason == 2
        assert bus.servos.torque(1) == 0 and bus.servos.torque(2) == 0
    finally:
        if bus is not None:
            bus.stop = True
        proc.kill()
        out = proc.communicate(timeout=10)[0].decode(errors="replace")
    assert "nervo-fw 0.1.0 (mps2-an386)" in out
