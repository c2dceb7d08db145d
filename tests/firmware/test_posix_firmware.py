"""The firmware built for the PC (build/posix/nervo-fw) end to end: the host link on a pty
through nervo.host.robot.link.LinkClient, the servo bus on a socket to simulated servos, and, in
lockstep, the clock owned by this test (docs/hil_clock.md). No assertion on wall-clock speed:
timeouts only guard against a hang."""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading
import time
import zlib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import fw_robot  # noqa: E402
from nervo.host.robot.link import Err, Info, LinkClient, RemoteError  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
FW = ROOT / "build" / "posix" / "nervo-fw"


@pytest.fixture(scope="module")
def firmware() -> Path:
    # NERVO_FW_POSIX runs the tests against another build (e.g. one with sanitizers)
    if os.environ.get("NERVO_FW_POSIX"):
        return Path(os.environ["NERVO_FW_POSIX"])
    if shutil.which("make") is None or shutil.which("cc") is None:
        pytest.skip("needs make and a C compiler to build the posix firmware")
    subprocess.run(["make", "-s", "firmware-posix"], cwd=ROOT, check=True, timeout=300)
    return FW


class LockstepSim(threading.Thread):
    """The simulator side: owns the time, answers the bus before every clock reply, and the
    IMU (protocol 2): `imu` None answers `none`, "fail" answers `fail`, 4 ints a reading."""

    def __init__(self, clock: socket.socket, bus: socket.socket, servos: fw_robot.FakeServos):
        super().__init__(daemon=True)
        self.clock, self.bus, self.servos = clock, bus, servos
        self.now_us = 5_000_000
        self.waits = 0
        self.version: int | None = None
        self.imu: tuple[int, int, int, int] | str | None = None
        self.imu_reads = 0
        self.error: str | None = None
        self.bus.setblocking(False)

    def _service_bus(self) -> None:
        while True:
            try:
                data = self.bus.recv(4096)
            except BlockingIOError:
                return
            if not data:
                return
            reply = self.servos.feed(data)
            if reply:
                self.bus.sendall(reply)

    def run(self) -> None:
        f = self.clock.makefile("rwb", buffering=0)
        for raw in f:
            line = raw.decode().split()
            self._service_bus()
            if line in (["nvclock", "1"], ["nvclock", "2"]):
                self.version = int(line[1])
                f.write(f"time 0 {self.now_us}\n".encode())
            elif len(line) == 2 and line[0] == "imu" and self.version == 2:
                imu = self.imu
                answer = "none" if imu is None else imu if isinstance(imu, str) else \
                    " ".join(str(int(v)) for v in imu)
                self.imu_reads += 1
                f.write(f"imu {line[1]} {answer}\n".encode())
            elif len(line) == 3 and line[0] == "wait":
                seq, deadline = int(line[1]), int(line[2])
                if deadline < self.now_us:
                    self.error = f"deadline {deadline} in the past (now {self.now_us})"
                self.now_us = max(self.now_us, deadline)
                self.waits += 1
                f.write(f"time {seq} {self.now_us}\n".encode())
            else:
                self.error = f"unexpected clock line {raw!r}"
                return


def start_fw(fw: Path, storage: Path, *, lockstep: bool, servos: fw_robot.FakeServos):
    master, slave = os.openpty()
    bus_fw, bus_sim = socket.socketpair()
    args = [str(fw), "--link", os.ttyname(slave), "--bus-fd", str(bus_fw.fileno()),
            "--storage", str(storage)]
    fds = [bus_fw.fileno()]
    sim = None
    clock_fw = clock_sim = None
    if lockstep:
        clock_fw, clock_sim = socket.socketpair()
        args += ["--clock-fd", str(clock_fw.fileno())]
        fds.append(clock_fw.fileno())
    proc = subprocess.Popen(args, pass_fds=fds, stderr=subprocess.PIPE)
    os.close(slave)
    bus_fw.close()
    if lockstep:
        clock_fw.close()
        sim = LockstepSim(clock_sim, bus_sim, servos)
        sim.start()
    else:
        bus_sim.close()
    client = LinkClient(fw_robot.FdPort(master), timeout_s=2.0, retries=2)
    return proc, client, sim, master


def stop_fw(proc, master):
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    os.close(master)


def wait_for(pred, what: str, timeout_s: float = 60.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


class SocketBus(threading.Thread):
    """Simulated servos behind a listening unix socket, in real time."""

    def __init__(self, path: Path, servos: fw_robot.FakeServos):
        super().__init__(daemon=True)
        self.servos = servos
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.listener.bind(str(path))
        self.listener.listen(1)
        self.listener.settimeout(30)

    def run(self) -> None:
        try:
            conn, _ = self.listener.accept()
        except OSError:
            return
        with conn:
            while True:
                try:
                    data = conn.recv(4096)
                except OSError:
                    return
                if not data:
                    return
                reply = self.servos.feed(data)
                if reply:
                    conn.sendall(reply)


def test_realtime_clock_bus_on_unix_socket(firmware, tmp_path):
    servos = fw_robot.FakeServos({1: 2048, 2: 2048})
    bus = SocketBus(tmp_path / "bus.sock", servos)
    bus.start()
    master, slave = os.openpty()
    proc = subprocess.Popen([str(firmware), "--link", os.ttyname(slave), "--bus",
                             str(tmp_path / "bus.sock"), "--storage", str(tmp_path / "st.bin")],
                            stderr=subprocess.PIPE)
    os.close(slave)
    try:
        client = LinkClient(fw_robot.FdPort(master), timeout_s=2.0, retries=2)
        info = client.info()
        assert info.board == "posix"
        assert info.run_state == 0 and info.active_slot == 0xFF
        assert (info.fw_major, info.fw_minor) == (0, 1)
        with pytest.raises(RemoteError) as e:
            client.start()
        assert e.value.code == Err.STATE and "no gait" in e.value.text
        client.servo_map_set(fw_robot.servo_map())
        slot, _ = client.upload(fw_robot.gait_image())
        client.activate(slot)
        client.start()
        wait_for(lambda: servos.goal_writes > 50, "50 goal writes on the socket bus")
        assert servos.torque(1) == 1
        client.estop()
        assert client.info().stop_reason == 2 and servos.torque(1) == 0
    finally:
        stop_fw(proc, master)


def test_lockstep_upload_run_refuse_stop_and_reboot(firmware, tmp_path):
    storage = tmp_path / "st.bin"
    servos = fw_robot.FakeServos({1: 2048 + 300, 2: 2048 - 200})
    proc, client, sim, master = start_fw(firmware, storage, lockstep=True, servos=servos)
    try:
        assert client.info().board == "posix"
        client.servo_map_set(fw_robot.servo_map())
        assert client.servo_map_get() == fw_robot.servo_map()
        image = fw_robot.gait_image()
        slot, seq = client.upload(image)
        client.activate(slot)
        info = client.info()
        assert info.active_slot == slot and info.n_joints == 2
        # the image's own CRC-32 (its last 4 bytes), not the CRC over it all (a constant)
        assert info.slots[slot].valid and info.slots[slot].crc == zlib.crc32(image[:-4])

        client.set_telemetry(20)
        client.start()

        def running_long_enough():
            client.info()   # lets telemetry frames arrive
            s = fw_robot.telemetry_samples(client.telemetry)
            return s and s[-1]["state"] == fw_robot.RUNNING and s[-1]["ticks"] > 300 and s

        samples = wait_for(running_long_enough, "300 ticks of the running gait")
        assert sim.error is None and sim.waits > 300
        # goals inside the joint ranges [-0.5, 0.5] and [-0.3, 0.6] rad (plus rounding)
        run = [s for s in samples if s["state"] == fw_robot.RUNNING]
        assert all(-0.5001 <= s["goal_rad"][0] <= 0.5001 for s in run)
        assert all(-0.3001 <= s["goal_rad"][1] <= 0.6001 for s in run)
        assert max(s["goal_rad"][0] for s in run) - min(s["goal_rad"][0] for s in run) > 0.1
        # the servos got those goals and followed them
        assert servos.torque(1) == 1 and servos.goal_writes > 600

        # a corrupted image is refused; the gait keeps running
        bad = bytearray(image)
        bad[80] ^= 0x10
        with pytest.raises(RemoteError) as e:
            client.upload(bytes(bad))
        assert e.value.code == Err.IMAGE and "CRC" in e.value.text
        # garbage on the line gets error replies and changes nothing
        os.write(master, b"\x03\x4e\x4c\x00junk\x00\x07\x01\x02\x03\x04\x05\x06\x00")
        t0 = client.info()
        assert t0.run_state == fw_robot.RUNNING and t0.active_slot == slot
        ticks_before = fw_robot.telemetry_samples(client.telemetry)[-1]["ticks"]
        wait_for(lambda: client.info() and
                 fw_robot.telemetry_samples(client.telemetry)[-1]["ticks"] > ticks_before + 50,
                 "ticks after the refused upload")

        client.stop()
        info = client.info()
        assert info.run_state == fw_robot.STOPPED and info.stop_reason == fw_robot.STOP_HOST
    finally:
        stop_fw(proc, master)

    # the storage file is the board's flash: a restart boots the same gait and servo map
    proc, client, sim, master = start_fw(firmware, storage, lockstep=True, servos=servos)
    try:
        info = client.info()
        assert info.active_slot == slot and info.n_joints == 2 and info.run_state == 0
        assert client.servo_map_get() == fw_robot.servo_map()
    finally:
        stop_fw(proc, master)


def start_fw_on_path(fw: Path, storage: Path, servos: fw_robot.FakeServos):
    """nervo-fw with its link on a pty master it inherits, so a host opens the slave by path
    (as `nervo servo-map --port` does); the bus and the clock in lockstep with LockstepSim."""
    import tty

    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    path = os.ttyname(slave)
    os.close(slave)
    bus_fw, bus_sim = socket.socketpair()
    clock_fw, clock_sim = socket.socketpair()
    proc = subprocess.Popen([str(fw), "--link-fd", str(master), "--bus-fd", str(bus_fw.fileno()),
                             "--clock-fd", str(clock_fw.fileno()), "--storage", str(storage)],
                            pass_fds=[master, bus_fw.fileno(), clock_fw.fileno()],
                            stderr=subprocess.PIPE)
    bus_fw.close()
    clock_fw.close()
    sim = LockstepSim(clock_sim, bus_sim, servos)
    sim.start()
    return proc, path, sim, master


def test_servo_map_cli_set_get_then_start_and_status(firmware, tmp_path, capsys):
    """Bug: START is refused until a servo map is set, and no command set one. `nervo servo-map
    set --from-manifest luxo` (servos 1 and 2, like fw_robot's gait) stores one, get returns the
    same map, and START then runs the gait on the fake servos. STATUS gives the stop text."""
    import json

    from nervo.host.robot import link
    from nervo.cli import main
    from nervo.host.bodies.manifest import load_manifest
    from nervo.host.servo.servo_map import from_manifest

    servos = fw_robot.FakeServos({1: 2048 - 100, 2: 2048 + 100})
    proc, path, sim, master = start_fw_on_path(firmware, tmp_path / "st.bin", servos)
    try:
        assert main(["servo-map", "get", "--port", path]) == 1
        assert "no servo map on the board" in capsys.readouterr().err
        over = tmp_path / "over.json"
        over.write_text(json.dumps({"watchdog_ms": 500, "joints": {"b2_b3": {"max_ticks": 3400}}}))
        assert main(["servo-map", "set", "--port", path, "--from-manifest", "luxo",
                     "--file", str(over), "--json"]) == 0
        set_out = json.loads(capsys.readouterr().out)
        want = from_manifest(load_manifest("luxo"),
                             {"watchdog_ms": 500, "joints": {"b2_b3": {"max_ticks": 3400}}})
        assert set_out == want.to_dict()
        assert set_out["joints"][1]["max_ticks"] == 3400 and set_out["watchdog_ms"] == 500
        assert set_out["joints"][0]["min_ticks"] == 2048 - 783   # -1.2 rad at 4096 a turn

        assert main(["servo-map", "get", "--port", path, "--json"]) == 0
        got = json.loads(capsys.readouterr().out)
        strip = [{k: v for k, v in j.items() if k != "name"} for j in set_out["joints"]]
        assert got == {**set_out, "joints": strip}

        # a map file alone (what get --json printed) sets the same bytes again
        (tmp_path / "map.json").write_text(json.dumps(got))
        assert main(["servo-map", "set", "--port", path, "--file", str(tmp_path / "map.json"),
                     "--json"]) == 0
        assert json.loads(capsys.readouterr().out) == got

        ser = link.open_serial(path)
        try:
            client = LinkClient(ser, timeout_s=2.0, retries=2)
            assert client.servo_map_get() == want.pack()
            # a gait with luxo's joint limits: the firmware refuses a map wider than the gait
            slot, _ = client.upload(fw_robot.gait_image(lo_rad=(-1.2, 0.0), hi_rad=(0.0, 2.2)))
            client.activate(slot)
            client.start()
            wait_for(lambda: servos.goal_writes > 50, "50 goal writes after START")
            assert client.info().run_state in (1, 2) and servos.torque(1) == 1
            st = client.status()
            assert st.stop_reason == 0 and st.text == "not stopped" and st.ticks > 0
            client.stop()
            st = client.status()
            assert (st.run_state, st.stop_reason) == (fw_robot.STOPPED, fw_robot.STOP_HOST)
            assert st.text == "stopped by the host (STOP)" and st.stop_servo_id is None
        finally:
            ser.close()
        assert sim.error is None
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        os.close(master)


def imu_gait_image() -> bytes:
    """fw_robot.gait_image's two joints reading 2J + 4 = 8 terminals: neuron 0 fed the IMU's
    pitch (terminal 4) * c0."""
    from nervo.host.gait.gait_image import GaitImage

    n = 4
    w = [[2.5 if (i // 2 == j // 2 and i != j) else 0.0 for j in range(n)] for i in range(n)]
    return GaitImage(body_name="biped2", servo_ids=[1, 2], n_terminals=8, step_us=10000,
                     tau_s=[0.25] * n, T_s=[3.0] * n, w=w, b=2.5, u0=1.0,
                     joint_lo_rad=[-0.5, -0.3], joint_hi_rad=[0.5, 0.6], joint_gain=[4.0, 4.0],
                     consts=[0.5, -1.0, 2.0, 0.125],
                     programs=[bytes([0x01, 0x04, 0x02, 0x00, 0x12]), b"", b"", b""]).to_bytes()


def test_lockstep_imu_gait_runs_on_a_simulated_imu_and_stops_when_it_fails(firmware, tmp_path):
    """Issue (IMU terminals on the firmware): clock protocol 2 carries the IMU. A body without
    one (`imu <seq> none`) refuses the IMU gait at START; with one, the gait runs, reading the
    IMU once per tick; bus_fail_limit (5) failed reads in a row stop it with reason 6."""
    servos = fw_robot.FakeServos({1: 2048 + 300, 2: 2048 - 200})
    proc, client, sim, master = start_fw(firmware, tmp_path / "st.bin", lockstep=True,
                                         servos=servos)
    try:
        client.servo_map_set(fw_robot.servo_map())
        assert sim.version == 2
        slot, _ = client.upload(imu_gait_image())
        client.activate(slot)
        with pytest.raises(RemoteError) as e:
            client.start()
        assert e.value.code == Err.STATE and "no IMU" in e.value.text, e.value.text
        assert "reads 8 terminals" in e.value.text
    finally:
        stop_fw(proc, master)
    assert sim.error is None

    proc, client, sim, master = start_fw(firmware, tmp_path / "st.bin", lockstep=True,
                                         servos=servos)
    sim.imu = (160, -80, 320, -16)
    try:
        client.set_telemetry(20)
        client.start()

        def running(n):
            client.info()
            s = fw_robot.telemetry_samples(client.telemetry)
            return s and s[-1]["state"] == fw_robot.RUNNING and s[-1]["ticks"] > n and s

        wait_for(lambda: running(150), "150 ticks of the IMU gait")
        st = client.status()
        # one IMU read per tick (and the one of START asking whether there is an IMU)
        assert st.ticks - 5 <= sim.imu_reads <= st.ticks + 5, (st.ticks, sim.imu_reads)
        sim.imu = "fail"
        wait_for(lambda: client.info().run_state == fw_robot.STOPPED, "the IMU stop")
        st = client.status()
        assert st.stop_reason == 6 and "IMU" in st.text, st.text
        assert sim.error is None
    finally:
        stop_fw(proc, master)
