"""The Cortex-M4 image under QEMU on the virtual robot (sim/robot/virtual_robot_qemu.py): its clock
in lockstep with the simulation over UART3, its servo bus on UART2 to the simulated servos, its
host link on QEMU's pty. INFO, a servo map and a gait over the link, START, then 1.5 s of
simulated time; every assertion is about simulated time or what the firmware and the bus log
report. Wall-clock bounds only guard against a hang."""
from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest

from nervo.host.robot import link
from nervo.host.servo.servo_map import from_manifest
from nervo.host.servo.servo_map import load_body as load_map_body

pytest.importorskip("mujoco")
from nervo.sim.bus.dxl_bus import sync_writes_in_log  # noqa: E402
from nervo.sim.robot.demo_gait import demo_gait  # noqa: E402

RUNNING = 2
STOP_NONE = 0
INST_FAST_SYNC_READ = 0x8A
ADDR_GOAL_POSITION = 116
WALL_GUARD_S = 900.0      # per wait: only a hang gets near it (a loaded 2-core machine took 300)
BODY = "quadruped_xl330"


@pytest.fixture(scope="module")
def elf():
    from nervo.host.errors import NervoError
    from nervo.sim.robot.virtual_robot_qemu import find_qemu_firmware

    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("needs arm-none-eabi-gcc (apt-get install gcc-arm-none-eabi "
                    "libnewlib-arm-none-eabi)")
    try:
        return find_qemu_firmware()
    except NervoError as exc:
        pytest.skip(f"no QEMU lockstep firmware: {exc}")


def test_qemu_firmware_runs_a_gait_in_lockstep(elf, tmp_path):
    from nervo.sim.robot.virtual_robot_qemu import QemuVirtualRobot

    log_path = tmp_path / "bus.jsonl"
    log = open(log_path, "w")
    vr = QemuVirtualRobot(BODY, elf=elf, bus_log=log, speed=0.0)
    def wait_sim(t_ns: int, what: str) -> None:
        end = time.monotonic() + WALL_GUARD_S
        while vr.now_ns < t_ns:
            assert vr.loop_error is None, \
                f"the virtual robot stopped: {vr.loop_error}; UART0: {vr.uart0_text()}"
            assert time.monotonic() < end, f"timed out waiting for {what}"
            time.sleep(0.01)

    ser = None
    banner = ""
    try:
        path = vr.start()
        vr.run_in_background()
        ser = link.open_serial(path)
        client = link.LinkClient(ser, timeout_s=5.0, retries=3)
        info = client.info()
        assert info.board == "mps2-an386" and info.run_state == 0

        # a quick soft start (3 rad/s, as tests/firmware/test_qemu_firmware.py): the gait
        # itself runs within the simulated time this test can afford under QEMU
        vr.servo_map.soft_start_speed_rad_s = 3.0
        client.servo_map_set(vr.servo_map.pack())
        image = demo_gait(BODY)
        slot, _ = client.upload(image)
        client.activate(slot)
        assert client.info().n_joints == 8
        client.start()
        t0 = vr.now_ns
        # Fast Sync Reads (one a tick) counted on the loop at two simulated times: lockstep,
        # so the count follows the simulation however slowly QEMU runs
        marks: list[int] = []
        for k in (5, 15):
            vr.at(t0 + k * 100_000_000,
                  lambda v: marks.append(v.bus.counters.by_inst.get(INST_FAST_SYNC_READ, 0)))
        wait_sim(t0 + 1_500_000_000, "1.5 s of simulated time after START")
        st = client.status()
        assert st.stop_reason == STOP_NONE and st.run_state == RUNNING, st
        assert len(marks) == 2
        # 1 s between the marks at the demo gait's 10 ms step: 100 ticks (+-1 at the edges)
        assert 99 <= marks[1] - marks[0] <= 101, marks
        assert st.ticks >= marks[1] - marks[0]
        assert all(s.torque_on for s in vr.servos)
        assert vr.bus.counters.bad_crc == 0
    finally:
        if ser is not None:
            ser.close()
        vr.stop_background(60)
        banner = vr.uart0_text()
        vr.close()
        log.close()
    assert "(mps2-an386)" in banner, f"no firmware banner on UART0: {banner!r}"

    man, fields = load_map_body(BODY)
    limits = {j.servo_id: (j.min_ticks, j.max_ticks) for j in from_manifest(man, fields).joints}
    goals = sync_writes_in_log(log_path, ADDR_GOAL_POSITION)
    assert len(goals) > 8 * 100
    outside = [(t, i, g) for t, i, g in goals if not limits[i][0] <= g <= limits[i][1]]
    assert not outside, f"goals outside the tick limits: {outside[:5]}"
    # the gait moves every servo, not only the soft start's one pose
    assert all(len({g for _, j, g in goals if j == i}) > 10 for i in limits)


def test_qemu_lockstep_clock_refuses_a_wrong_sequence(elf, tmp_path):
    """The bare-metal clock speaks docs/hil_clock.md: hello, a wait for the idle poll, and a
    `time` answering another seq ends the run with exit code 4, the reason on UART0."""
    import socket
    import subprocess

    socks = {}
    for name in ("bus", "clock"):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.bind(str(tmp_path / f"{name}.sock"))
        s.listen(1)
        socks[name] = s
    uart0 = tmp_path / "uart0.log"
    proc = subprocess.Popen(
        ["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor", "none",
         "-semihosting-config", "enable=on,target=native", "-serial", f"file:{uart0}",
         "-serial", "null", "-serial", f"unix:{tmp_path / 'bus.sock'}",
         "-serial", f"unix:{tmp_path / 'clock.sock'}", "-kernel", str(elf)],
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for s in socks.values():
            s.settimeout(60)
        bus = socks["bus"].accept()[0]
        clock = socks["clock"].accept()[0]
        clock.settimeout(60)
        f = clock.makefile("rb")
        assert f.readline() == b"nvclock 2\n"
        clock.sendall(b"time 0 5000000\n")
        parts = f.readline().split()
        assert parts[:2] == [b"wait", b"1"] and int(parts[2]) > 5_000_000, parts
        clock.sendall(b"time 7 %d\n" % int(parts[2]))
        assert proc.wait(timeout=60) == 4
        assert "sequence mismatch" in uart0.read_text(errors="replace")
        bus.close()
        clock.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for s in socks.values():
            s.close()


QEMU_SECONDS = "3"     # about 30 s of wall time under QEMU: what CI affords


def test_the_evolved_gait_on_qemu_walks_as_native_and_replay_do(elf, tmp_path, capsys):
    """The shipped evolved quadruped gait on the Cortex-M4 image, uploaded over the link, for
    QEMU_SECONDS of simulated time: the same walk as the posix build's (one C source, one
    lockstep clock: only the bus timing of the two builds could differ). How far the posix
    build walks against the evaluator is a statistic over matched randomized trials
    (hil_tests/test_matched_trials.py), not one trajectory."""
    from nervo.cli import main

    gait = Path(__file__).resolve().parent.parent / "docs/results/quadruped_xl330/best.gait"
    runs = {}
    for fw in ("qemu", "native"):
        capsys.readouterr()
        assert main(["virtual-robot", BODY, "--firmware", fw, "--gait", str(gait),
                     "--seconds", QEMU_SECONDS, "--speed", "0", "--json"]) == 0
        rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert rep["error"] is None and rep["gait"]["stop_reason"] == STOP_NONE, rep
        runs[fw] = rep["gait"]
    qemu_m = runs["qemu"]["com_distance_m"]
    assert runs["qemu"]["ticks"] == runs["native"]["ticks"], runs
    assert qemu_m == pytest.approx(runs["native"]["com_distance_m"], abs=1e-3), runs


def test_the_qemu_image_reads_the_imu_as_the_posix_build_does(elf, capsys):
    """Clock protocol 2 on the Cortex-M4 image too: the shipped IMU biped gait
    (docs/results/biped_xl330) runs 1 s of simulated time, asking for the IMU every tick over
    UART3, and walks as the posix build does (one C source, one lockstep clock)."""
    from nervo.cli import main

    gait = Path(__file__).resolve().parent.parent / "docs/results/biped_xl330/best.gait"
    runs = {}
    for fw in ("qemu", "native"):
        capsys.readouterr()
        assert main(["virtual-robot", "biped_xl330", "--firmware", fw, "--gait", str(gait),
                     "--seconds", "1", "--speed", "0", "--json"]) == 0
        rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert rep["error"] is None and rep["gait"]["stop_reason"] == STOP_NONE, rep
        assert rep["gait"]["run_state"] == RUNNING, rep
        runs[fw] = rep["gait"]
    assert runs["qemu"]["com_distance_m"] == pytest.approx(runs["native"]["com_distance_m"],
                                                           abs=1e-3), runs
    assert abs(runs["qemu"]["com_distance_m"]) > 0.005
