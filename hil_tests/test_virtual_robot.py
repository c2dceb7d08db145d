"""The posix firmware on the virtual robot (sim/robot/virtual_robot.py): simulated DYNAMIXEL servos
whose joints live in MuJoCo, the firmware's clock in lockstep with the simulation, its host link on
a pty that the host tools open as a board's port.

Every assertion is about simulated time or about what the firmware reports; wall-clock bounds
only guard against a hang (a failure says what it was waiting for).
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from nervo.host.robot import link
from nervo.cli import main
from nervo.host.servo.servo_map import from_manifest
from nervo.host.servo.servo_map import load_body as load_map_body

pytest.importorskip("mujoco")
from nervo.sim.bus.dxl_bus import sync_writes_in_log  # noqa: E402
from nervo.sim.robot.demo_gait import demo_gait  # noqa: E402

RUNNING, STOPPED = 2, 3
STOP_NONE, STOP_SERVO_ALERT, STOP_BUS_SILENT = 0, 3, 4
ADDR_GOAL_POSITION = 116
WALL_GUARD_S = 120.0        # per wait: only a hang gets anywhere near it


class Host:
    """A virtual robot on a thread (as fast as it goes) and a LinkClient on its pty."""

    def __init__(self, body: str, tmp: Path, firmware: Path) -> None:
        from nervo.sim.robot.virtual_robot import VirtualRobot

        self.body = body
        self.tmp = tmp
        self.log_path = tmp / "bus.jsonl"
        self._log = open(self.log_path, "w")
        self._fw_err = open(tmp / "firmware.stderr", "w")
        self.vr = VirtualRobot(body, firmware=str(firmware), bus_log=self._log, speed=0.0,
                               firmware_stderr=self._fw_err)
        self.path = self.vr.start()
        self.vr.run_in_background()
        self.ser = link.open_serial(self.path)
        self.client = link.LinkClient(self.ser, timeout_s=2.0, retries=3)
        self.exit_code = None

    def _check(self) -> None:
        if self.vr.loop_error is not None:
            raise AssertionError(f"the virtual robot stopped: {self.vr.loop_error}; firmware stderr: "
                                 f"{(self.tmp / 'firmware.stderr').read_text()}")

    def wait_sim(self, t_ns: int, what: str) -> None:
        end = time.monotonic() + WALL_GUARD_S
        while self.vr.now_ns < t_ns:
            self._check()
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {what}")
            time.sleep(0.01)

    def wait_status(self, pred, what: str) -> link.Status:
        end = time.monotonic() + WALL_GUARD_S
        while True:
            self._check()
            st = self.client.status()
            if pred(st):
                return st
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {what}; last STATUS {st}")
            time.sleep(0.02)

    def after(self, seconds: float) -> int:
        return self.vr.now_ns + int(seconds * 1e9)

    def close(self) -> int | None:
        try:
            self.ser.close()
        except OSError:
            pass
        self.vr.stop_background()
        self.exit_code = self.vr.close()
        self._log.close()
        self._fw_err.close()
        return self.exit_code


def setup_robot(h: Host) -> bytes:
    """The servo map (nervo servo-map set --from-manifest), a gait (nervo upload), START
    (nervo robot start): the commands a user runs, on the virtual robot's link."""
    h.ser.close()   # the CLI opens the port itself
    assert main(["servo-map", "set", "--port", h.path, "--from-manifest", h.body, "--json"]) == 0
    gait = h.tmp / "gait.bin"
    image = demo_gait(h.body)
    gait.write_bytes(image)
    assert main(["upload", str(gait), "--port", h.path, "--json"]) == 0
    assert main(["robot", "start", "--port", h.path, "--json"]) == 0
    h.ser = link.open_serial(h.path)
    h.client = link.LinkClient(h.ser, timeout_s=2.0, retries=3)
    return image


def test_gait_runs_goals_stay_in_limits_and_a_corrupt_upload_is_refused(firmware, tmp_path,
                                                                          capsys):
    body = "quadruped_xl330"
    h = Host(body, tmp_path, firmware)
    try:
        image = setup_robot(h)
        capsys.readouterr()
        h.wait_status(lambda s: s.run_state == RUNNING, "the soft start to end (RUNNING)")
        info = h.client.info()
        slot = info.active_slot
        # the joints' motion in MuJoCo, sampled on the loop every 20 ms of simulated time
        adr = h.vr.body.joint_qpos_adr
        samples = []
        t0 = h.vr.now_ns
        for k in range(1, 101):
            h.vr.at(t0 + k * 20_000_000, lambda vr: samples.append(vr.world.data.qpos[adr].copy()))
        h.wait_sim(t0 + 2_010_000_000, "2 s of running")
        assert len(samples) == 100
        import numpy as np

        swing = np.ptp(np.array(samples), axis=0)
        assert (swing > 0.3).all(), f"joint swings {swing} rad in 2 s: some joint did not move"
        assert all(s.torque_on for s in h.vr.servos)

        # a corrupt image is refused by the firmware; the running gait goes on
        bad = bytearray(image)
        bad[100] ^= 0x04
        with pytest.raises(link.RemoteError) as e:
            h.client.upload(bytes(bad))
        assert e.value.code == link.Err.IMAGE and "CRC" in e.value.text
        st = h.client.status()
        assert st.run_state == RUNNING and st.stop_reason == STOP_NONE
        assert h.client.info().active_slot == slot
        ticks = st.ticks
        h.wait_sim(h.after(0.5), "0.5 s after the refused upload")
        st = h.client.status()
        assert st.run_state == RUNNING and st.ticks >= ticks + 45   # 10 ms ticks
    finally:
        assert h.close() == 0

    # every goal on the wire lies inside the servo map's tick limits
    man, fields = load_map_body(body)
    limits = {j.servo_id: (j.min_ticks, j.max_ticks) for j in from_manifest(man, fields).joints}
    goals = sync_writes_in_log(h.log_path, ADDR_GOAL_POSITION)
    assert len(goals) > 8 * 200
    outside = [(t, i, g) for t, i, g in goals if not limits[i][0] <= g <= limits[i][1]]
    assert not outside, f"goals outside the tick limits: {outside[:5]}"
    per_servo = {i: {g for _, j, g in goals if j == i} for i in limits}
    assert all(len(v) > 20 for v in per_servo.values())


@pytest.fixture(scope="module")
def lamp(firmware, tmp_path_factory):
    """luxo2 (2 servos: the fastest body) with a map and a gait, running; shared by the fault
    tests below, each of which starts it again if a previous one left it stopped."""
    h = Host("luxo2", tmp_path_factory.mktemp("lamp"), firmware)
    try:
        setup_robot(h)
        h.wait_status(lambda s: s.run_state == RUNNING, "RUNNING")
        yield h
    finally:
        h.close()


def ensure_running(h: Host) -> None:
    """RUNNING with every servo's torque on (a previous test may have left it stopped, or
    running on limp servos: test_a_short_brownout_ends_in_a_recovery_or_a_stop)."""
    st = h.client.status()
    if st.run_state == RUNNING and not all(s.torque_on for s in h.vr.servos):
        h.client.stop()
        st = h.client.status()
    if st.run_state != RUNNING:
        if st.run_state != 1:
            h.client.start()
        h.wait_status(lambda s: s.run_state == RUNNING, "RUNNING again after START")


def fresh_telemetry(h: Host, period_ms: int = 20) -> list[dict]:
    """Records from a stream turned on now: the firmware sends a pending stop record first,
    then samples of the present state (none queued from earlier: the stream was off)."""
    from nervo.host.robot.telemetry import parse_telemetry

    h.client.telemetry.clear()
    h.client.set_telemetry(period_ms)
    t = h.after(0.1)
    h.wait_sim(t, "0.1 s of telemetry")
    recs = h.client.read_telemetry(0.05)
    h.client.set_telemetry(0)
    h.client.read_telemetry(0.05)
    return [parse_telemetry(p) for p in recs]


def test_dropped_flipped_and_late_replies_are_recovered(lamp):
    """A lost or damaged Fast Sync Read reply is read again by Sync Read in the same tick
    (nv_dxl_fast_sync_read); a servo whose Sync Read reply is lost too misses one tick, which
    the counters show, and the loop runs on (bus_fail_limit is 5 in a row)."""
    h = lamp
    ensure_running(h)
    bus = h.vr.bus
    before = bus.counters.faults_applied
    c0 = [r for r in fresh_telemetry(h) if r["kind"] == "sample"][-1]["bus"]
    t = h.after(0.05)
    # 2 replies of servo 1: its part of the fast reply, then its Sync Read reply
    h.vr.at(t, lambda vr: vr.bus.inject("drop_reply", 1, count=2))
    h.vr.at(t + 200_000_000, lambda vr: vr.bus.inject("flip_bit", 1, count=2))
    h.vr.at(t + 400_000_000, lambda vr: vr.bus.inject("late_reply", 1, delay_s=0.005))
    h.wait_sim(t + 1_000_000_000, "1 s after the faults")
    st = h.client.status()
    assert bus.counters.faults_applied == before + 5
    assert st.run_state == RUNNING and st.stop_reason == STOP_NONE, st
    samples = [r for r in fresh_telemetry(h) if r["kind"] == "sample"]
    assert samples and samples[-1]["state"] == "running"
    c1 = samples[-1]["bus"]
    assert c1["timeouts"] >= c0["timeouts"] + 1 and c1["corrupt"] >= c0["corrupt"] + 1, (c0, c1)
    assert all(s.torque_on for s in h.vr.servos)


def test_a_servo_unplugged_mid_run_stops_the_robot(lamp):
    h = lamp
    ensure_running(h)
    h.vr.at(h.after(0.05), lambda vr: vr.bus.unplug(2))
    st = h.wait_status(lambda s: s.run_state == STOPPED, "a stop after the unplug")
    assert st.stop_reason == STOP_BUS_SILENT and st.stop_servo_id == 2, st
    stops = [r for r in fresh_telemetry(h) if r["kind"] == "stop"]
    assert stops and stops[-1]["servo_id"] == 2 and "ID 2" in stops[-1]["text"], stops
    # hold: the servo still on the bus keeps its torque and holds its last pose
    assert h.vr.servos[0].torque_on
    # plugged back (it powers up limp), START brings the robot back through the soft start
    h.vr.at(h.after(0.01), lambda vr: vr.bus.replug(2))
    h.wait_sim(h.after(0.05), "the replug")
    ensure_running(h)
    assert all(s.torque_on for s in h.vr.servos)


def test_a_long_brownout_stops_the_robot(lamp):
    h = lamp
    ensure_running(h)
    # 0.2 s: longer than bus_fail_limit (5) ticks of 10 ms, so the bus is silent
    t = h.after(0.05)
    h.vr.at(t, lambda vr: vr.bus.brownout(0.2))
    st = h.wait_status(lambda s: s.run_state == STOPPED, "a stop after the brown-out")
    assert st.stop_reason == STOP_BUS_SILENT, st
    assert not any(s.torque_on for s in h.vr.servos)   # the servos reset: torque off
    h.wait_sim(t + 300_000_000, "the end of the brown-out")
    ensure_running(h)
    assert all(s.torque_on for s in h.vr.servos)


def test_a_short_brownout_rearms_the_servos_it_reset(lamp):
    """Regression: a brown-out shorter than bus_fail_limit ticks reset the servos (torque off)
    and the loop ran on, limp, with no stop reason; the firmware now arms them again."""
    h = lamp
    ensure_running(h)
    t = h.after(0.05)
    # 20 ms: two 10 ms ticks without replies, fewer than bus_fail_limit (5)
    h.vr.at(t, lambda vr: vr.bus.brownout(0.02))
    h.wait_sim(t + 500_000_000, "0.5 s after the brown-out")
    st = h.client.status()
    assert st.run_state == RUNNING, st
    assert all(s.torque_on for s in h.vr.servos), [s.torque_on for s in h.vr.servos]


def test_a_stalled_horn_overloads_and_the_alert_stops_the_robot(lamp):
    h = lamp
    ensure_running(h)

    def stall(vr):
        # the e-manual gives no overload time; 0.2 s of saturation keeps the test short
        vr.servos[1].overload_after_s = 0.2
        vr.servos[1].plant.blocked = True

    h.vr.at(h.after(0.05), stall)
    st = h.wait_status(lambda s: s.run_state == STOPPED, "a stop after the overload")
    h.vr.servos[1].plant.blocked = False
    assert st.stop_reason == STOP_SERVO_ALERT and st.stop_servo_id == 2, st
    assert st.stop_error_byte & 0x80   # Protocol 2.0 Alert bit
    # the servo latched the error: torque off until a reboot (e-manual "Shutdown")
    assert h.vr.servos[1].hw_error and not h.vr.servos[1].torque_on

    def reboot(vr):
        vr.servos[1].overload_after_s = 1.0
        vr.servos[1].reboot()

    h.vr.at(h.after(0.01), reboot)
    h.wait_sim(h.after(0.05), "the reboot")
    ensure_running(h)


def test_cli_runs_until_sigterm_and_prints_the_distance(firmware, tmp_path):
    """`nervo virtual-robot` as a user runs it: the link path in --link-file, a host command
    over it, SIGTERM, a clean exit with the summary; the link file is gone afterwards."""
    import os
    import signal
    import subprocess
    import sys

    link_file = tmp_path / "link"
    log = tmp_path / "bus.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "nervo", "virtual-robot", "luxo2",
                             "--link-file", str(link_file), "--bus-log", str(log), "--speed",
                             "0", "--firmware-binary", str(firmware), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + WALL_GUARD_S
        while not link_file.exists():
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < end, "no --link-file"
            time.sleep(0.02)
        path = link_file.read_text().strip()
        assert main(["robot", "info", "--port", path, "--json"]) == 0
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=WALL_GUARD_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["body"] == "luxo2" and summary["firmware_exit"] == 0
    assert summary["sim_seconds"] > 0 and summary["waits"] > 0 and summary["error"] is None
    assert isinstance(summary["distance_m"], float)
    assert not link_file.exists() and not os.path.exists(str(link_file) + ".tmp")


def test_cli_runs_the_qemu_firmware_with_a_gait(tmp_path, capsys):
    """`--firmware qemu`: the Cortex-M4 image in lockstep, driven through the same CLI."""
    import shutil

    if shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("needs qemu-system-arm and arm-none-eabi-gcc (apt-get install -y "
                    "qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    gait = tmp_path / "lamp.gait"
    assert main(["virtual-robot", "luxo2", "--write-demo-gait", str(gait)]) == 0
    capsys.readouterr()
    assert main(["virtual-robot", "luxo2", "--firmware", "qemu", "--gait", str(gait),
                 "--seconds", "0.3", "--speed", "0", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    g = rep["gait"]
    assert g["ran_s"] >= 0.3 and g["stop_reason"] == STOP_NONE and g["ticks"] >= 25
    assert rep["error"] is None


def test_cli_with_a_gait_is_the_host_too_and_reports_the_distance_since_start(firmware,
                                                                            tmp_path, capsys):
    """`--gait` (for make demo): map, upload, START, then --seconds of simulated time."""
    gait = tmp_path / "lamp.gait"
    assert main(["virtual-robot", "luxo2", "--write-demo-gait", str(gait)]) == 0
    capsys.readouterr()
    assert main(["virtual-robot", "luxo2", "--gait", str(gait), "--seconds", "1.5", "--speed",
                 "0", "--firmware-binary", str(firmware), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    g = rep["gait"]
    assert g["ran_s"] >= 1.5 and g["run_state"] in (1, 2) and g["stop_reason"] == STOP_NONE
    assert g["ticks"] >= 145 and rep["error"] is None and rep["firmware_exit"] == 0
    assert rep["sim_seconds"] >= g["ran_s"] and isinstance(g["distance_since_start_m"], float)


EVOLVED_GAIT = Path(__file__).resolve().parent.parent / "docs" / "results" / "quadruped_xl330" / \
    "best.gait"


def replay_json(capsys, *argv) -> dict:
    capsys.readouterr()
    assert main(["replay", str(EVOLVED_GAIT), "--json", *argv]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_an_evolved_gait_walks_through_the_firmware_as_far_as_replay_says(firmware, capsys,
                                                                           tmp_path):
    """The shipped evolved quadruped gait, uploaded over the link to the posix firmware on the
    virtual robot, runs 10 s of simulated time, and --compare puts `nervo replay` of the same
    image and the randomized spread beside it. Both count from the first tick (the firmware
    arms the servos where the held body stands, then soft-starts; replay models that:
    sim/evaluator/servo_eval.py) and measure the centre of mass. How close the two walk is a
    statistic over matched randomized trials (hil_tests/test_matched_trials.py), never this one
    trajectory; what this test holds is the run, the figures --compare reports, and that two
    runs walk the same to the micrometre."""
    rep = replay_json(capsys)
    assert rep["body"] == "quadruped_xl330" and not rep["fell"]
    plot = tmp_path / "cmp.png"
    assert main(["virtual-robot", "quadruped_xl330", "--gait", str(EVOLVED_GAIT), "--seconds",
                 "10", "--speed", "0", "--firmware-binary", str(firmware), "--json",
                 "--compare", "--plot", str(plot)]) == 0
    vr = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    g, cmp = vr["gait"], vr["compare"]
    assert vr["error"] is None and g["stop_reason"] == STOP_NONE and g["run_state"] == RUNNING
    assert g["ran_s"] == 10.0 and 995 <= g["ticks"] <= 1010
    sim_m, fw_m = rep["distance_m"], g["com_distance_m"]
    # --compare is nervo replay of the same image for as long, beside the firmware's figure
    assert cmp["replay_m"] == round(sim_m, 6) and cmp["firmware_m"] == fw_m
    assert cmp["difference_pct"] == round(100 * (fw_m - sim_m) / sim_m, 2)
    assert plot.stat().st_size > 20_000 and plot.read_bytes()[:4] == b"\x89PNG"
    # beside them, the spread of the randomized trials evolution trained against
    r = cmp["randomized"]
    assert r["trials"] == 10 and r["fell"] == 0 and r["min_m"] <= r["median_m"] <= r["max_m"]
    assert r["gap_of_spread_pct"] == round(100 * abs(fw_m - sim_m) / (r["max_m"] - r["min_m"]), 1)
    # the held start makes the run repeatable: the same walk to the micrometre
    runs = []
    for _ in range(2):
        assert main(["virtual-robot", "quadruped_xl330", "--gait", str(EVOLVED_GAIT),
                     "--seconds", "2", "--speed", "0", "--firmware-binary", str(firmware),
                     "--json"]) == 0
        runs.append(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["gait"])
    assert runs[0]["com_distance_m"] == runs[1]["com_distance_m"]


def test_compare_needs_a_gait_and_a_servo_body(firmware, capsys):
    for argv, text in (
            (["quadruped_xl330", "--compare", "--seconds", "1"], "--gait G and --seconds S"),
            (["luxo2", "--gait", str(EVOLVED_GAIT), "--seconds", "1", "--compare"],
             "thesis body"),
            (["quadruped_xl330", "--gait", str(EVOLVED_GAIT), "--seconds", "1", "--plot",
              "x.txt"], ".png")):
        capsys.readouterr()
        assert main(["virtual-robot", *argv]) == 2
        assert text in capsys.readouterr().err


def test_a_gait_that_reads_the_servo_loads_runs_and_one_that_reads_the_imu_is_refused(
        firmware, tmp_path, capsys):
    """Load terminals on the firmware: a quadruped_xl330 gait of 3 J terminals (angles,
    velocities, then each servo's Present Current as N m, as `nervo evolve-servo --loads`
    evolves them) whose extensors are fed by their joint's load runs through START on the
    posix firmware, where it used to be refused (the board built 2 J terminals only). A gait
    that also reads the IMU's 4 terminals is still refused at START, saying what is read."""
    from nervo.host.gait.gait_image import GaitImage

    man, _ = load_map_body("quadruped_xl330")
    nj = man.n_joints
    n = 2 * nj
    weights = [[2.0 if (i // 2 == j // 2 and i != j) else 0.0 for j in range(n)]
               for i in range(n)]

    def gait(n_terminals: int) -> Path:
        # neuron 2j (joint j's extensor): feed = load of joint j (terminal 2J + j) * c0;
        # PUSH_TERM, PUSH_CONST 0, MUL (docs/vm.md)
        programs = [bytes([0x01, 2 * nj + i // 2, 0x02, 0x00, 0x12]) if i % 2 == 0 else b""
                    for i in range(n)]
        img = GaitImage(body_name=man.name, servo_ids=list(man.servo_ids),
                        n_terminals=n_terminals, step_us=10_000, tau_s=[0.1] * n,
                        T_s=[0.5] * n, w=weights, b=2.5, u0=1.0,
                        joint_lo_rad=list(man.joint_lo_rad), joint_hi_rad=list(man.joint_hi_rad),
                        joint_gain=[1.5] * nj, consts=[0.5, -1.0, 2.0, 0.125], programs=programs)
        path = tmp_path / f"reads{n_terminals}.gait"
        path.write_bytes(img.to_bytes())
        return path

    capsys.readouterr()
    assert main(["virtual-robot", "quadruped_xl330", "--gait", str(gait(3 * nj)), "--seconds",
                 "1", "--speed", "0", "--firmware-binary", str(firmware), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    g = rep["gait"]
    assert rep["error"] is None and rep["firmware_exit"] == 0
    assert g["stop_reason"] == STOP_NONE and g["run_state"] == RUNNING, g
    assert g["ran_s"] >= 1.0 and g["ticks"] >= 95
    # 3 J + the IMU's pitch, roll and their rates: refused at START, by what the board reads
    assert main(["virtual-robot", "quadruped_xl330", "--gait", str(gait(3 * nj + 4)),
                 "--seconds", "1", "--speed", "0", "--firmware-binary", str(firmware),
                 "--json"]) == 1
    err = capsys.readouterr().err
    assert "the firmware refused" in err and f"reads {3 * nj + 4} terminals" in err
    assert "angle, velocity and load" in err and "IMU" in err


def _biped_imu_gait(path: Path) -> Path:
    """A biped_xl330 gait of 2 J + 4 terminals (`nervo evolve-servo --imu` without --loads):
    each extensor fed by one of the IMU's pitch, roll, pitch rate, roll rate (terminals
    2J..2J+3) * 0.5, small joint gains so the biped stands and sways instead of falling."""
    from nervo.host.gait.gait_image import GaitImage

    man, _ = load_map_body("biped_xl330")
    nj = man.n_joints
    n = 2 * nj
    weights = [[2.0 if (i // 2 == j // 2 and i != j) else 0.0 for j in range(n)]
               for i in range(n)]
    # PUSH_TERM 2J + k, PUSH_CONST 0, MUL (docs/vm.md)
    programs = [bytes([0x01, 2 * nj + (i // 2) % 4, 0x02, 0x00, 0x12]) if i % 2 == 0 else b""
                for i in range(n)]
    img = GaitImage(body_name=man.name, servo_ids=list(man.servo_ids), n_terminals=2 * nj + 4,
                    step_us=10_000, tau_s=[0.1] * n, T_s=[0.5] * n, w=weights, b=2.5, u0=1.0,
                    joint_lo_rad=list(man.joint_lo_rad), joint_hi_rad=list(man.joint_hi_rad),
                    joint_gain=[0.2] * nj, consts=[0.5, -1.0, 2.0, 0.125], programs=programs)
    path.write_bytes(img.to_bytes())
    return path


def test_a_biped_gait_that_reads_the_imu_runs_on_the_simulated_imu(firmware, tmp_path, capsys):
    """IMU terminals on the firmware: a biped_xl330 gait reading the IMU (2 J + 4 terminals)
    runs on the posix firmware, which asks the virtual robot for the IMU once per tick over
    the clock channel (docs/hil_clock.md, protocol 2); the virtual robot answers with the
    evaluator's registers (OnboardTerminals) of its own world. The walk through the firmware
    is within 5 % of `nervo replay` (whose terminals come from OnboardTerminals too) and not
    what the firmware does when its IMU reads zeros; an IMU that stops answering stops the
    loop with reason 6; the quadruped (no IMU) refuses the gait at START, saying why."""
    from nervo.sim.robot.virtual_robot import VirtualRobot
    from nervo.sim.robot.robot_drive import drive

    gait = _biped_imu_gait(tmp_path / "imu.gait")
    capsys.readouterr()
    assert main(["virtual-robot", "biped_xl330", "--gait", str(gait), "--seconds", "2",
                 "--speed", "0", "--firmware-binary", str(firmware), "--compare",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    g, cmp = rep["gait"], rep["compare"]
    assert rep["error"] is None and rep["firmware_exit"] == 0
    assert g["stop_reason"] == STOP_NONE and g["run_state"] == RUNNING, g
    assert not cmp["replay_fell"] and abs(cmp["difference_pct"]) <= 5.0, cmp

    def run(imu_zero: bool = False, fail_at_s: float | None = None):
        vr = VirtualRobot("biped_xl330", firmware=str(firmware), speed=0.0)
        vr.imu_log = []
        if imu_zero:
            class Zero:
                def registers(self, sd):
                    regs = real.registers(sd)
                    regs.imu[:] = 0
                    return regs
            real, vr.imu = vr.imu, Zero()
        if fail_at_s is not None:
            vr.on_release(lambda v: v.at(v.now_ns + int(fail_at_s * 1e9),
                                         lambda w: setattr(w, "imu_fail", True)))
        vr.start()
        vr.run_in_background()
        try:
            out = drive(vr, gait.read_bytes(), seconds=1.0, stop=[])
        finally:
            vr.stop_background()
            vr.close()
        assert vr.loop_error is None, vr.loop_error
        return vr, out

    vr, out = run()
    assert out["stop_reason"] == STOP_NONE and out["run_state"] == RUNNING, out
    # one IMU read per tick, soft start included (and one at START: is there an IMU?)
    assert out["ticks"] <= vr.imu_reads <= out["ticks"] + 3, (out["ticks"], vr.imu_reads)
    pitch = [v[0] for _, v in vr.imu_log]
    assert max(pitch) - min(pitch) > 16, "the torso did not tilt by a degree"
    # the same run with the IMU reading zeros walks elsewhere: the firmware used the IMU
    _, zero = run(imu_zero=True)
    assert abs(zero["com_distance_m"] - out["com_distance_m"]) > \
        0.05 * abs(out["com_distance_m"]), (zero, out)
    # an IMU that stops answering: bus_fail_limit failed reads in a row stop the loop
    vr, out = run(fail_at_s=0.5)
    assert out["run_state"] == STOPPED and out["stop_reason"] == 6, out
    assert "IMU" in out["stop_text"]

    # the quadruped has no IMU (the virtual robot answers `imu <seq> none`): refused
    man, _ = load_map_body("quadruped_xl330")
    nj = man.n_joints
    from nervo.host.gait.gait_image import GaitImage

    n = 2 * nj
    img = GaitImage(body_name=man.name, servo_ids=list(man.servo_ids), n_terminals=2 * nj + 4,
                    step_us=10_000, tau_s=[0.1] * n, T_s=[0.5] * n,
                    w=[[0.0] * n for _ in range(n)], b=2.5, u0=1.0,
                    joint_lo_rad=list(man.joint_lo_rad), joint_hi_rad=list(man.joint_hi_rad),
                    joint_gain=[1.0] * nj, consts=[0.5, -1.0, 2.0, 0.125])
    q = tmp_path / "quad_imu.gait"
    q.write_bytes(img.to_bytes())
    assert main(["virtual-robot", "quadruped_xl330", "--gait", str(q), "--seconds", "1",
                 "--speed", "0", "--firmware-binary", str(firmware), "--json"]) == 1
    err = capsys.readouterr().err
    assert "the firmware refused" in err and f"reads {2 * nj + 4} terminals" in err
    assert "has no IMU" in err, err


BIPED_IMU_GAIT = Path(__file__).resolve().parent.parent / "docs" / "results" / "biped_xl330" / \
    "best.gait"


def test_the_shipped_imu_biped_gait_walks_through_the_firmware(firmware, capsys):
    """The biped gait evolved with the IMU (docs/results/biped_xl330) on the posix firmware,
    its IMU served over the lockstep clock: it runs 10 s without a stop, reading the IMU every
    tick. How far it walks is not asserted here: one nominal run of a gait that balances on
    its IMU lands anywhere in its randomized spread. The distance statistics through the
    firmware are the matched trials' (hil_tests/test_matched_trials.py)."""
    assert main(["virtual-robot", "biped_xl330", "--gait", str(BIPED_IMU_GAIT), "--seconds",
                 "10", "--speed", "0", "--firmware-binary", str(firmware), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    g = rep["gait"]
    assert rep["error"] is None and g["stop_reason"] == STOP_NONE and g["run_state"] == RUNNING
    assert g["ran_s"] == 10.0 and 995 <= g["ticks"] <= 1010, g


def test_telemetry_shows_what_the_firmware_reads_of_the_imu(firmware, tmp_path, capsys):
    """`nervo robot telemetry` on an IMU gait: after each sample an IMU record with the raw
    BNO055 values the gait reads (the bench check of a real IMU's axes and signs reads these)
    and the failed-read counts; the plot gets an IMU panel. The values are the virtual robot's
    own answers (vr.imu_log)."""
    h = Host("biped_xl330", tmp_path, firmware)
    h.vr.imu_log = []
    try:
        h.ser.close()
        assert main(["servo-map", "set", "--port", h.path, "--from-manifest", h.body,
                     "--json"]) == 0
        assert main(["upload", str(BIPED_IMU_GAIT), "--port", h.path, "--json"]) == 0
        assert main(["robot", "start", "--port", h.path, "--json"]) == 0
        h.ser = link.open_serial(h.path)
        h.client = link.LinkClient(h.ser, timeout_s=2.0, retries=3)
        h.wait_status(lambda s: s.run_state == RUNNING and s.ticks > 100, "100 ticks running")
        h.ser.close()
        capsys.readouterr()
        png = tmp_path / "imu.png"
        assert main(["robot", "telemetry", "--port", h.path, "--json", "--seconds", "1",
                     "--period-ms", "20", "--plot", str(png)]) == 0
        recs = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()
                if ln.startswith("{")]
        h.ser = link.open_serial(h.path)
        h.client = link.LinkClient(h.ser, timeout_s=2.0, retries=3)
    finally:
        assert h.close() == 0
    imu = [r for r in recs if r["kind"] == "imu"]
    samples = {r["tick"] for r in recs if r["kind"] == "sample"}
    assert len(imu) >= 5 and all(r["tick"] in samples for r in imu)
    assert all(r["imu_fails"] == 0 and r["imu_fails_in_a_row"] == 0 for r in imu)
    answered = {tuple(v) for _, v in h.vr.imu_log}
    assert all(tuple(r["raw_deg16"]) in answered for r in imu)
    assert len({r["raw_deg16"][0] for r in imu}) > 1                # the pitch moves
    assert imu[0]["pitch_deg"] == imu[0]["raw_deg16"][0] / 16
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _wild_gait(body: str, *, limit_rad: float = 3.0, gain: float = 50.0) -> bytes:
    """demo_gait with joint limits of +-limit_rad and gain `gain`: every joint target slams
    into +-3 rad, far outside the manifest's limits. Only the servo map's tick limits, which
    the firmware checks against the servo model and the gait and the host against the
    manifest, keep the goals inside the body's range."""
    from nervo.host.gait.gait_image import GaitImage

    g = GaitImage.from_bytes(demo_gait(body))
    nj = g.n_joints
    return GaitImage(body_name=g.body_name, servo_ids=list(g.servo_ids),
                     n_terminals=g.n_terminals, step_us=g.step_us, tau_s=list(g.tau_s),
                     T_s=list(g.T_s), w=[list(r) for r in g.w], b=g.b, u0=g.u0,
                     joint_lo_rad=[-limit_rad] * nj, joint_hi_rad=[limit_rad] * nj,
                     joint_gain=[gain] * nj, consts=list(g.consts)).to_bytes()


def test_bug_a_hand_widened_servo_map_drove_a_joint_past_the_manifest(firmware, tmp_path, capsys):
    """Bug: a servo map's tick limits were only checked to fit 16 bits, on both sides. `nervo
    servo-map set --from-manifest quadruped_xl330 --file map_wide.json` with hip_fl
    -30000..30000 was accepted, and a gait at +-3 rad drove servo 1 to tick 4004 (+3.0 rad),
    where the manifest's limit is 3026 (+1.5 rad). Now the host refuses a map wider than the
    manifest, the firmware refuses one outside the servo model's range or the gait's joint
    limits (naming the joint), and no goal on the bus leaves the manifest's limits."""
    import struct

    from nervo.host.servo.servo_map import ServoMap

    body = "quadruped_xl330"
    h = Host(body, tmp_path, firmware)
    try:
        h.ser.close()
        # the host refuses both widened maps before sending anything, naming the joint
        for lo, hi, why in ((-30000, 30000, "range 0..4095"), (0, 4095, "wider than the manifest")):
            wide = tmp_path / f"map_wide_{lo}.json"
            wide.write_text(json.dumps({"joints": {"hip_fl": {"min_ticks": lo, "max_ticks": hi}}}))
            rc = main(["servo-map", "set", "--port", h.path, "--from-manifest", body,
                       "--file", str(wide)])
            err = capsys.readouterr().err
            assert rc != 0 and "hip_fl" in err and why in err, err
            assert "Traceback" not in err and len(err.strip().splitlines()) == 1
        assert main(["servo-map", "set", "--port", h.path, "--from-manifest", body, "--json"]) == 0
        capsys.readouterr()
        h.ser = link.open_serial(h.path)
        h.client = link.LinkClient(h.ser, timeout_s=2.0, retries=3)
        honest = h.client.servo_map_get()

        # the gait at +-3 rad with gain 50, uploaded and activated over the link
        slot, _ = h.client.upload(_wild_gait(body))
        h.client.activate(slot)

        # the same widened maps sent raw, bypassing the host: the firmware refuses them
        m = ServoMap.unpack(honest)
        for lo, hi, why in ((-30000, 30000, "range 0..4095"),
                            (0, 4095, "outside the gait's joint limits")):
            m.joints[0].min_ticks, m.joints[0].max_ticks = lo, hi
            raw = m.pack() if lo >= 0 else (honest[:20 + 8] + struct.pack("<hh", lo, hi)
                                            + honest[20 + 12:])
            with pytest.raises(link.RemoteError) as e:
                h.client.servo_map_set(raw)
            assert e.value.code == link.Err.PAYLOAD and why in e.value.text, e.value.text
            assert "joint 0" in e.value.text and "servo ID 1" in e.value.text, e.value.text
        assert h.client.servo_map_get() == honest

        h.client.start()
        h.wait_status(lambda s: s.run_state == RUNNING, "the soft start to end (RUNNING)")
        h.wait_sim(h.after(1.5), "1.5 s of the wild gait")
        h.client.stop()
    finally:
        assert h.close() == 0

    man, fields = load_map_body(body)
    limits = {j.servo_id: (j.min_ticks, j.max_ticks) for j in from_manifest(man, fields).joints}
    goals = sync_writes_in_log(h.log_path, ADDR_GOAL_POSITION)
    assert len(goals) > 8 * 100
    outside = [(t, i, g) for t, i, g in goals if not limits[i][0] <= g <= limits[i][1]]
    assert not outside, f"goals outside the manifest's limits: {outside[:5]}"
    # the gait does push every joint to its limits: the test would see a wider map
    for sid, (lo, hi) in limits.items():
        mine = [g for _, i, g in goals if i == sid]
        assert max(mine) >= hi - 2 or min(mine) <= lo + 2, (sid, min(mine), max(mine), lo, hi)
