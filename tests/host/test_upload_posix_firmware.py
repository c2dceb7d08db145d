"""`nervo upload` and `nervo robot` end to end against the real firmware: firmware/app over the
posix HAL (firmware/hal/posix), built here with gcc, its host link on a pty."""
import json
import os
import shutil
import struct
import subprocess
import time
import tty
import zlib
from pathlib import Path

import pytest

from nervo.host.robot import link, robot_port, upload
from nervo.host.gait.bench_gait import bench_gait
from nervo.cli import main
from nervo.host.errors import NervoError
from nervo.host.gait.gait_image import GaitImage

ROOT = Path(__file__).resolve().parents[2]
POSIX = ROOT / "firmware" / "hal" / "posix"
FAST = ["--timeout", "0.5", "--retries", "2"]

pytestmark = pytest.mark.skipif(
    shutil.which("gcc") is None or not (POSIX / "main_posix.c").is_file(),
    reason="gcc or the posix firmware port is missing")


@pytest.fixture(scope="module")
def firmware_bin(tmp_path_factory):
    out = tmp_path_factory.mktemp("fw") / "nervo-fw"
    srcs = [POSIX / "hal_posix.c", POSIX / "main_posix.c",
            *sorted((ROOT / "firmware" / "core").glob("*.c")),
            *sorted((ROOT / "firmware" / "app").glob("*.c"))]
    inc = [f"-I{ROOT / d}" for d in ("firmware/core", "firmware/hal", "firmware/app",
                                     "firmware/hal/posix")]
    subprocess.run(["gcc", "-std=c11", "-O1", "-D_POSIX_C_SOURCE=200809L", "-D_DEFAULT_SOURCE",
                    *inc, "-o", str(out), *map(str, srcs)], check=True)
    return out


class Firmware:
    """nervo-fw with its link on a pty master; `path` is the port the host opens."""

    def __init__(self, binary, storage):
        self.master, slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)
        self.proc = subprocess.Popen([str(binary), "--link-fd", str(self.master), "--storage",
                                      str(storage)], pass_fds=[self.master],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

    def close(self):
        self.proc.terminate()
        self.proc.wait(5)
        os.close(self.master)


@pytest.fixture
def fw(firmware_bin, tmp_path):
    running = []

    def start():
        f = Firmware(firmware_bin, tmp_path / "storage.bin")
        running.append(f)
        return f

    yield start
    for f in running:
        if f.proc.poll() is None:
            f.close()


@pytest.fixture(scope="module")
def gaits(tmp_path_factory):
    d = tmp_path_factory.mktemp("gaits")
    a, _ = bench_gait(height=4, seed=1)
    b, _ = bench_gait(height=6, seed=2)
    a.save(d / "a.nvg")
    b.save(d / "b.nvg")
    return d / "a.nvg", d / "b.nvg"


class CutCable:
    """A port that stops carrying bytes after n writes: the cable pulled mid-upload."""

    def __init__(self, port, n):
        self.port, self.left = port, n

    def write(self, data):
        if self.left <= 0:
            return len(data)
        self.left -= 1
        return self.port.write(data)

    def read(self, size=1):
        return self.port.read(size) if self.left > 0 else (time.sleep(0.01) or b"")

    def close(self):
        self.port.close()


class NoisyLine:
    """A port that flips one bit in the nth frame written: line noise the CRC-32 must catch."""

    def __init__(self, port, n):
        self.port, self.n, self.count = port, n, 0

    def write(self, data):
        self.count += 1
        if self.count == self.n:
            data = bytearray(data)
            k = len(data) - 10
            data[k] ^= 0x80 if data[k] != 0x80 else 0x40
        return self.port.write(bytes(data))

    def read(self, size=1):
        return self.port.read(size)

    def close(self):
        self.port.close()


def test_a_chunk_damaged_on_the_line_is_refused_by_the_firmware_and_resent_with_its_number(fw, gaits):
    _, b = gaits
    f = fw()
    data = b.read_bytes()
    # write 1 is INFO, 2 UPLOAD_BEGIN, 3.. the chunks: damage the second chunk
    robot = robot_port.connect(f.path, timeout_s=0.5, retries=2,
                               opener=lambda p, baud: NoisyLine(link.open_serial(p, baud), 4))
    rep = upload.upload(robot, data)
    robot.close()
    # the link client resends the damaged frame with the same sequence number: no restart
    assert rep["restarts"] == 0 and robot.client.line_resends == 1
    assert rep["active_slot"] == rep["slot"] == 0
    check = robot_port.connect(f.path, timeout_s=0.5)
    assert check.info.slots[0].len == len(data) and check.info.slots[0].valid
    assert check.info.slots[0].crc == zlib.crc32(data[:-4])  # the image's own CRC
    check.close()


def test_first_upload_activates_and_survives_a_restart(fw, gaits, capsys):
    a, _ = gaits
    f = fw()
    assert main(["robot", "info", "--port", f.path, "--json", *FAST[:2]]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["board"] == "posix" and d["active_slot"] is None
    assert main(["upload", str(a), "--port", f.path, "--json", *FAST]) == 0
    rep = json.loads(capsys.readouterr().out)
    image = GaitImage.load(a)
    # sequence 1 at COMMIT, 2 once ACTIVATE sealed it bootable
    assert (rep["slot"], rep["sequence"], rep["active_slot"]) == (0, 2, 0)
    assert rep["boot_slot"] == 0
    assert rep["firmware_body_hash"] == f"0x{image.body_hash:08X}"
    f.close()
    g = fw()                                    # power cycle: the same storage file
    assert main(["robot", "info", "--port", g.path, "--json", *FAST[:2]]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["active_slot"] == 0 and d["joints"] == image.n_joints
    assert d["slots"][0]["bytes"] == a.stat().st_size


def test_a_cut_upload_leaves_the_previous_gait_active_and_a_retry_succeeds(fw, gaits, capsys):
    a, b = gaits
    f = fw()
    assert main(["upload", str(a), "--port", f.path, "--json", *FAST]) == 0
    capsys.readouterr()
    data = b.read_bytes()
    # INFO, UPLOAD_BEGIN and 2 chunks get through, then nothing
    robot = robot_port.connect(f.path, timeout_s=0.2, retries=1,
                               opener=lambda p, baud: CutCable(link.open_serial(p, baud), 4))
    with pytest.raises(NervoError) as exc:
        upload.upload(robot, data)
    robot.close()
    assert "the running gait (slot 0, CRC-32 0x" in str(exc.value)
    assert "slot 0 stays the boot gait" in str(exc.value)
    assert main(["robot", "info", "--port", f.path, "--json", *FAST[:2]]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["active_slot"] == 0 and d["body_hash"] == f"0x{GaitImage.load(a).body_hash:08X}"
    assert main(["upload", str(b), "--port", f.path, "--json", *FAST]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert (rep["slot"], rep["sequence"], rep["active_slot"]) == (1, 4, 1)


def test_activating_the_boot_slot_again_after_a_cut_upload_succeeds(fw, gaits, capsys):
    # Bug: after an upload cut mid-way, ACTIVATE of the gait that runs and boots was refused
    # with a bare STATE error (nv_slots_activate refused every slot while an upload was open)
    a, b = gaits
    f = fw()
    assert main(["upload", str(a), "--port", f.path, "--json", *FAST]) == 0
    capsys.readouterr()
    robot = robot_port.connect(f.path, timeout_s=0.2, retries=1,
                               opener=lambda p, baud: CutCable(link.open_serial(p, baud), 4))
    with pytest.raises(NervoError):
        upload.upload(robot, b.read_bytes())
    robot.close()
    robot = robot_port.connect(f.path, timeout_s=0.5)
    robot.client.activate(0)
    robot.client.activate(0)                          # idempotent
    info = robot.client.info()
    assert info.active_slot == 0 and info.slots[0].valid and info.slots[0].seq == 2
    assert not info.slots[1].valid                    # the cut upload's slot
    robot.close()
    # upload b to the other slot, then activate back, then the same slot again
    assert main(["upload", str(b), "--port", f.path, "--json", *FAST]) == 0
    assert json.loads(capsys.readouterr().out)["active_slot"] == 1
    robot = robot_port.connect(f.path, timeout_s=0.5)
    robot.client.activate(0)
    robot.client.activate(0)
    info = robot.client.info()
    assert info.active_slot == 0 and [s.seq for s in info.slots] == [5, 4]
    robot.close()


# the posix port's storage (main_posix.c: 65536 bytes, erase block 1): two servo-map copies of
# 256 bytes, then two slots of (65536 - 512) / 2 bytes, each a 32-byte header block then the
# image (docs/storage.md, firmware/core/nv_slots.h)
SLOTS_OFFSET, SLOT_BYTES, DATA_OFF = 512, (65536 - 512) // 2, 32


def _seal_bad_gait_into_slot(storage: Path, slot: int) -> None:
    """Flip a bit of the gait image in `slot` (its own trailing CRC-32) and re-seal the slot
    header over it with the same sequence: valid to the slot store, refused by nv_gait_load, as
    a slot written by another firmware version would be."""
    mem = bytearray(storage.read_bytes())
    base = SLOTS_OFFSET + slot * SLOT_BYTES
    magic, seq, length, _crc, _hcrc = struct.unpack_from("<5I", mem, base)
    assert magic == 0x4C53564E and length > 4       # "NVSL": an activated slot
    mem[base + DATA_OFF + length - 1] ^= 0x01
    image = bytes(mem[base + DATA_OFF:base + DATA_OFF + length])
    head = struct.pack("<4I", magic, seq, length, zlib.crc32(image))
    mem[base:base + 20] = head + struct.pack("<I", zlib.crc32(head))
    storage.write_bytes(bytes(mem))


def test_a_refused_activate_writes_nothing_and_the_boot_slot_stays(fw, gaits, tmp_path, capsys):
    # Bug: the link server made the slot the boot slot before the app verified its gait, and a
    # refusal then undid it by rewriting the other slot's header (sequences 3, then 4). Now
    # ACTIVATE is verify first, then take: a refused slot leaves every header as it was.
    a, b = gaits
    f = fw()
    assert main(["upload", str(a), "--port", f.path, "--json", *FAST]) == 0
    assert main(["upload", str(b), "--port", f.path, "--json", *FAST]) == 0
    capsys.readouterr()
    f.close()
    storage = tmp_path / "storage.bin"
    _seal_bad_gait_into_slot(storage, 0)
    before = storage.read_bytes()
    g = fw()
    robot = robot_port.connect(g.path, timeout_s=0.5)
    info = robot.client.info()
    assert info.active_slot == 1 and [s.seq for s in info.slots] == [2, 4]
    assert info.slots[0].valid                       # valid to the slot store
    with pytest.raises(link.RemoteError) as exc:
        robot.client.activate(0)
    assert exc.value.code == link.Err.IMAGE and "CRC" in exc.value.text
    info = robot.client.info()
    assert info.active_slot == 1 and [s.seq for s in info.slots] == [2, 4]
    robot.close()
    assert storage.read_bytes()[SLOTS_OFFSET:] == before[SLOTS_OFFSET:]
    g.close()
    h = fw()                                         # and after a power cycle
    robot = robot_port.connect(h.path, timeout_s=0.5)
    assert robot.client.info().active_slot == 1
    robot.close()


def test_a_gait_for_another_body_is_refused_by_name(fw, gaits, tmp_path, capsys):
    a, _ = gaits
    f = fw()
    assert main(["upload", str(a), "--port", f.path, *FAST]) == 0
    other = GaitImage.load(a)
    other.body_name = "another-robot"
    other.save(tmp_path / "other.nvg")
    capsys.readouterr()
    assert main(["upload", str(tmp_path / "other.nvg"), "--port", f.path, *FAST]) == 1
    err = capsys.readouterr().err
    assert "'another-robot'" in err and "body signature mismatch" in err
    assert "the running gait (slot 0, CRC-32 0x" in err and "slot 0 stays the boot gait" in err


def test_estop_and_telemetry_against_the_firmware(fw, gaits, capsys):
    f = fw()
    assert main(["robot", "estop", "--port", f.path, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["run_state"] == "e-stopped"
    assert main(["robot", "telemetry", "--port", f.path, "--json", "--seconds", "0.3",
                 "--period-ms", "20"]) == 0
    recs = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
    assert recs and all(r["kind"] in ("sample", "stop") for r in recs)
    assert any(r["kind"] == "sample" and r["state"] == "e-stopped" for r in recs)


def test_a_robot_that_moves_start_telemetry_plot_stop(firmware_bin, tmp_path, capsys):
    """The whole path with servos: the posix firmware drives simulated X-series servos on its
    bus (tests/firmware/fw_robot.py's FakeServos), in real time."""
    import socket
    import sys
    import threading

    sys.path.insert(0, str(ROOT / "tests" / "firmware"))
    import fw_robot

    servos = fw_robot.FakeServos({1: 2048 + 300, 2: 2048 - 200})
    bus_fw, bus_sim = socket.socketpair()
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    path = os.ttyname(slave)
    os.close(slave)
    proc = subprocess.Popen([str(firmware_bin), "--link-fd", str(master), "--bus-fd",
                             str(bus_fw.fileno()), "--storage", str(tmp_path / "st.bin")],
                            pass_fds=[master, bus_fw.fileno()], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    stop = threading.Event()

    def serve_bus():
        bus_sim.settimeout(0.05)
        while not stop.is_set():
            try:
                data = bus_sim.recv(4096)
            except socket.timeout:
                continue
            if not data:
                return
            out = servos.feed(data)
            if out:
                bus_sim.sendall(out)

    bus = threading.Thread(target=serve_bus, daemon=True)
    bus.start()
    try:
        gait = tmp_path / "biped2.nvg"
        gait.write_bytes(fw_robot.gait_image())
        assert main(["upload", str(gait), "--port", path, "--json", *FAST]) == 0
        capsys.readouterr()
        robot = robot_port.connect(path, timeout_s=0.5)
        robot.client.servo_map_set(fw_robot.servo_map())   # no nervo command for it yet
        robot.close()
        assert main(["robot", "start", "--port", path, "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["run_state"] in ("soft start", "running")
        png = tmp_path / "walk.png"
        assert main(["robot", "telemetry", "--port", path, "--json", "--seconds", "1.5",
                     "--period-ms", "20", "--plot", str(png)]) == 0
        recs = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
        running = [r for r in recs if r["kind"] == "sample" and r["state"] == "running"]
        assert len(running) >= 5 and all(len(r["goal_rad"]) == 2 for r in running)
        assert len({tuple(r["goal_rad"]) for r in running}) > 1      # the oscillators drive it
        assert png.read_bytes()[:4] == b"\x89PNG"
        assert main(["robot", "stop", "--port", path, "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["run_state"] == "stopped"
    finally:
        stop.set()
        proc.terminate()
        proc.wait(5)
        bus.join(2)
        os.close(master)
        bus_fw.close()
        bus_sim.close()
