"""`nervo virtual-robot BODY`: the real firmware drives simulated servos whose joints are in
MuJoCo.

The posix build of the firmware (build/posix/nervo-fw, firmware/hal/posix) runs as a child
process with three file descriptors:
- its servo bus on a socketpair to a DxlBus (sim/bus/dxl_bus.py) of the body's servos, each a
  DxlServo whose plant is a MuJoCo joint (sim/robot/mujoco_plant.py);
- its clock on the lockstep side channel (docs/hil_clock.md, a second socketpair): the
  firmware's time is the simulation's, ArduPilot-SITL style;
- its host link on a pty; the slave's path goes to --link-file, so `nervo upload`,
  `nervo servo-map` and `nervo robot` open it as they would a board's USB port.

The loop, on each `wait <seq> <deadline_us>` from the firmware: the bytes it wrote to the bus go
onto the simulated line at the present time; MuJoCo steps (the body's 1 ms physics step) and the
bus advances to the deadline, packets acting at their own end times; the replies that have fully
arrived go back to the firmware; then `time <seq> <deadline_us>`. On each `imu <seq>` (clock
protocol 2, a gait that reads the IMU: once per tick) the IMU's registers at the present time,
computed as the evaluator computes them (sim/world/onboard_terminals.py OnboardTerminals.registers
on this world's sensordata), or `none` for a body without an IMU. Nothing depends on the wall
clock except the optional pacing (--speed), which only sleeps.

The servos are the servo map's (nervo servo-map set --from-manifest BODY derives the same one):
IDs, models, baud, return delay, and each joint's direction and zero ticks, which relate the
servo's horn angle to the MuJoCo joint angle as the firmware converts ticks to radians.
"""
from __future__ import annotations

import heapq
import math
import os
import select
import shutil
import socket
import subprocess
import tempfile
import threading
import time
import tty
from dataclasses import dataclass
from typing import IO, Callable

from nervo.host.errors import DeviceError
from nervo.sim.robot.firmware_build import find_firmware
from nervo.sim.robot.robot_world import body_imu, build_servos, load_world_body
from nervo.host.robot import link
from nervo.host.servo.servo_map import MODELS as MAP_MODELS
from nervo.sim.bus.dxl_bus import DxlBus, SimClock

CLOCK_VERSION = 2            # docs/hil_clock.md: 2 adds the `imu` lines to version 1's
CLOCK_VERSIONS = (1, 2)      # hellos served: a version-1 firmware never asks for the IMU
START_TIME_US = 0


@dataclass
class RunSummary:
    """What a run did, printed at the end (and as JSON with --json)."""

    body: str
    terrain: str
    sim_seconds: float
    distance_m: float           # root x at the end minus at the start
    firmware_exit: int | None
    waits: int
    physics_steps: int
    packets: int
    replies: int
    bad_crc: int
    wall_seconds: float

    def to_dict(self) -> dict:
        return dict(self.__dict__)


class FirmwareExited(DeviceError, RuntimeError):
    pass


class VirtualRobot:
    """The firmware process, the simulated bus and the MuJoCo body, in lockstep.

    Use: `vr = VirtualRobot("luxo2"); vr.start(); vr.run(seconds=3.0); vr.close()`. run() can
    run on a thread while a host talks to `vr.link_path`; `at(t_ns, fn)` runs fn(vr) on the
    loop at that simulated time (fault injection), `on_release(fn)` runs fn(vr) when the held
    body is let go, `request_stop()` ends run().

    limp_start: False (default), the body is held at its start pose until the firmware has
    armed every servo (ServoWorld hold_until_armed), so a run starts from the same pose however
    long the upload took; True, the servos power up limp on the floor and the body sags until
    armed, as a robot set down before power-on.
    """

    def __init__(self, body: str, *, terrain: str = "flat", firmware: str | None = None,
                 storage: str | None = None, bus_log: IO[str] | None = None,
                 speed: float = 0.0, overload_after_s: float = 1.0,
                 firmware_stderr: IO | int | None = None, limp_start: bool = False,
                 trial=None) -> None:
        if not speed >= 0.0 or not math.isfinite(speed):
            raise ValueError(f"speed must be >= 0 (0: as fast as possible), got {speed}")
        self.body_name = body
        self.terrain = terrain
        self.body, self.servo_map = load_world_body(
            body, terrain, None if trial is None else trial.timestep_s)
        # trial: a MatchedTrial (sim/robot/matched_trial.py), the evaluator's randomized trial k
        self.trial = trial
        if trial is not None:
            trial.apply_model(self.body)
        self.world, self.servos = build_servos(self.body, self.servo_map,
                                               overload_after_s=overload_after_s,
                                               hold_until_armed=not limp_start)
        if trial is not None:
            trial.wrap(self.world, self.servos,
                       [MAP_MODELS[j.model].ticks_per_rad for j in self.servo_map.joints])
        self.limp_start = bool(limp_start)
        self._release_fns: list = []
        protocol = self.servos[0].protocol
        baud = self.servo_map.joints[0].baud_bps
        self.bus = DxlBus(self.servos, protocol=protocol, baud=baud,
                          clock=SimClock(START_TIME_US * 1000), log=bus_log)
        self.world.time_ns = START_TIME_US * 1000
        self.firmware = find_firmware(firmware)
        self._tmpdir = None
        if storage is None:
            self._tmpdir = tempfile.mkdtemp(prefix="nervo-vr-")
            storage = os.path.join(self._tmpdir, "storage.bin")
        self.storage = storage
        self.speed = speed
        self.firmware_stderr = firmware_stderr
        self.proc: subprocess.Popen | None = None
        self.link_path: str | None = None
        self._clock: socket.socket | None = None
        self._clock_file = None
        self._bus: socket.socket | None = None
        self._hooks: list = []
        self._hook_seq = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.waits = 0
        self.start_x_m = self.world.root_x_m
        self._t0_ns = self.bus.clock.now_ns
        self._wall0 = None
        self.control = None            # a sim_bus.ControlChannel, polled by run()
        self.error: str | None = None
        self.loop_error: BaseException | None = None   # what ended run_in_background's loop
        self._thread: threading.Thread | None = None
        self._link_ports: list = []      # link_client()'s serial ports, closed by close()
        self.clock_version: int | None = None
        # the IMU the firmware reads over the clock channel (protocol 2), computed with the
        # evaluator's code (sim/world/onboard_terminals.py) from this world's sensordata
        self.imu = body_imu(self.body)
        if trial is not None:
            self.imu = trial.delayed_imu(self.imu)
        self.imu_fail = False          # answer `imu <seq> fail` (fault injection)
        self.imu_reads = 0             # IMU requests answered
        self.imu_log: list | None = None   # a list to record (t_ns, [p, r, pr, rr]) answers

    # -- time and hooks
    @property
    def now_ns(self) -> int:
        return self.bus.clock.now_ns

    @property
    def sim_seconds(self) -> float:
        return (self.now_ns - self._t0_ns) * 1e-9

    @property
    def distance_m(self) -> float:
        return self.world.root_x_m - self.start_x_m

    def at(self, t_ns: int, fn: Callable[["VirtualRobot"], None]) -> None:
        """Run fn(self) on the loop when simulated time reaches t_ns (now, if it has)."""
        with self._lock:
            self._hook_seq += 1
            heapq.heappush(self._hooks, (int(t_ns), self._hook_seq, fn))

    def on_release(self, fn: Callable[["VirtualRobot"], None]) -> None:
        """Run fn(self) on the loop at the physics step where the held body is let go (the
        firmware armed every servo); at once on the loop if that has happened (or the body was
        never held: limp_start)."""
        with self._lock:
            self._release_fns.append(fn)

    def request_stop(self) -> None:
        self._stop.set()

    # -- process
    def start(self) -> str:
        """Start the firmware, answer its clock hello; returns the link's pty path."""
        bus_fw, bus_sim = socket.socketpair()
        clock_fw, clock_sim = socket.socketpair()
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        self.link_path = os.ttyname(slave)
        os.close(slave)
        args = [str(self.firmware), "--link-fd", str(master), "--bus-fd", str(bus_fw.fileno()),
                "--clock-fd", str(clock_fw.fileno()), "--storage", str(self.storage)]
        try:
            self.proc = subprocess.Popen(args, pass_fds=[master, bus_fw.fileno(),
                                                         clock_fw.fileno()],
                                         stdin=subprocess.DEVNULL, stderr=self.firmware_stderr)
        finally:
            os.close(master)
            bus_fw.close()
            clock_fw.close()
        self._bus = bus_sim
        self._clock = clock_sim
        self._clock_file = clock_sim.makefile("rb", buffering=65536)
        self._hello(self._read_clock_line(), "rebuild it with make firmware-posix")
        self._send_time(0, self.now_ns // 1000)
        return self.link_path

    def _hello(self, line: bytes, fix: str) -> None:
        """Check the firmware's `nvclock <version>` and keep the version."""
        parts = line.split()
        if len(parts) == 2 and parts[0] == b"nvclock" and parts[1].isdigit() and \
                int(parts[1]) in CLOCK_VERSIONS:
            self.clock_version = int(parts[1])
            return
        served = " or ".join(f"'nvclock {v}'" for v in CLOCK_VERSIONS)
        raise FirmwareExited(f"the firmware's clock hello was {line!r}, not {served}: it "
                             f"speaks another clock protocol (docs/hil_clock.md); {fix}")

    def _read_clock_line(self) -> bytes:
        raw = self._clock_file.readline()
        if not raw:
            code = self.proc.wait(timeout=10) if self.proc else None
            raise FirmwareExited(f"the firmware closed its clock channel (exit code {code})")
        return raw.rstrip(b"\n")

    def _send_time(self, seq: int, now_us: int) -> None:
        self._clock.sendall(b"time %d %d\n" % (seq, now_us))

    # -- the lockstep loop
    def _bus_from_firmware(self) -> None:
        while True:
            try:
                data = self._bus.recv(65536, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return
            if not data:
                return
            self.bus.host_write(data)

    def _advance_to(self, t_ns: int) -> None:
        """Physics steps and bus activity up to t_ns.

        Before each physics step the bus acts on every packet that ended before the step's
        end: a read sees the state at the step's start, and a goal acts from this step on,
        so nothing reads the future. Between physics steps the plants' state does not change,
        so the servos are not stepped there: the clock moves on, and a packet due later acts
        at its own end time (in host_read / host_write), when its servo steps."""
        w, bus = self.world, self.bus
        while w.time_ns + w.dt_ns <= t_ns:
            bus.advance_to_ns(w.time_ns + w.dt_ns - 1)
            w.step()
            if self._release_fns and w.release_ns is not None:
                with self._lock:
                    fns, self._release_fns = self._release_fns, []
                for fn in fns:
                    fn(self)
        if t_ns > bus.clock.now_ns:
            bus.clock.set_ns(t_ns)

    def _run_hooks(self, upto_ns: int) -> None:
        while True:
            with self._lock:
                if not self._hooks or self._hooks[0][0] > upto_ns:
                    return
                t, _, fn = heapq.heappop(self._hooks)
            if t > self.now_ns:
                self._advance_to(t)
            fn(self)

    def _pace(self, deadline_ns: int) -> None:
        if self.speed <= 0.0:
            return
        if self._wall0 is None:
            self._wall0 = time.monotonic() - (deadline_ns - self._t0_ns) * 1e-9 / self.speed
        ahead = self._wall0 + (deadline_ns - self._t0_ns) * 1e-9 / self.speed - time.monotonic()
        if ahead > 0.002:
            time.sleep(ahead)

    def serve_wait(self, seq: int, deadline_us: int) -> None:
        """One `wait` of the firmware: bus in, advance to the deadline, replies out, `time`."""
        if deadline_us * 1000 < self.now_ns:
            raise FirmwareExited(f"the firmware waits for {deadline_us} us, before the present "
                                 f"time {self.now_ns // 1000} us")
        deadline_ns = deadline_us * 1000
        self._bus_from_firmware()
        if self._hooks:
            self._run_hooks(deadline_ns)
        self._advance_to(deadline_ns)
        out = self.bus.host_read()
        if out:
            self._bus.sendall(out)
        self._pace(deadline_ns)
        self._send_time(seq, deadline_us)
        self.waits += 1

    def serve_imu(self, seq: int) -> None:
        """One `imu <seq>` of the firmware (protocol 2): the IMU's registers now, as the
        evaluator computes them (OnboardTerminals.registers on this world's sensordata), or
        `none` for a body without an IMU, or `fail` while imu_fail is set. Time does not pass."""
        if self.imu is None:
            self._clock.sendall(b"imu %d none\n" % seq)
        elif self.imu_fail:
            self._clock.sendall(b"imu %d fail\n" % seq)
        else:
            regs = self.imu.registers(self.world.data.sensordata[None, :]).imu[0]
            vals = [int(v) for v in regs]
            if self.imu_log is not None:
                self.imu_log.append((self.now_ns, vals))
            self._clock.sendall(b"imu %d %d %d %d %d\n" % (seq, *vals))
        self.imu_reads += 1

    def run(self, *, seconds: float | None = None) -> None:
        """Serve the firmware until `seconds` of simulated time have passed (from the start
        of this call), request_stop(), or the firmware exits (FirmwareExited). Either way the
        last `wait` stays unanswered, so close() ends the firmware cleanly."""
        end_ns = None if seconds is None else self.now_ns + int(round(seconds * 1e9))
        poll_every = 256
        while True:
            line = self._read_clock_line()
            parts = line.split()
            if len(parts) == 2 and parts[0] == b"imu" and (self.clock_version or 0) >= 2:
                try:
                    seq = int(parts[1])
                except ValueError:
                    raise FirmwareExited(f"bad clock line from the firmware: {line!r}") from None
                self.serve_imu(seq)
                continue
            if len(parts) != 3 or parts[0] != b"wait":
                raise FirmwareExited(f"unexpected clock line from the firmware: {line!r} "
                                     "(docs/hil_clock.md)")
            try:
                seq, deadline_us = int(parts[1]), int(parts[2])
            except ValueError:
                raise FirmwareExited(f"bad clock line from the firmware: {line!r}") from None
            if end_ns is not None and deadline_us * 1000 > end_ns:
                # the run ends here: time up to the end passes, the last wait stays unanswered
                self._advance_to(max(self.now_ns, end_ns))
                break
            if self._stop.is_set():
                # unanswered too: the firmware blocks reading its clock, so closing it then is
                # a clean end (exit 0); closed while it writes, it would exit 4
                break
            self.serve_wait(seq, deadline_us)
            if self.waits % poll_every == 0 and not self.world.finite():
                raise FirmwareExited(f"the simulation diverged at t = {self.sim_seconds:.3f} s "
                                     "(non-finite state)")
            if self.control is not None and self.waits % poll_every == 0:
                ready, _, _ = select.select(self.control.fds(), [], [], 0)
                if ready:
                    self.control.handle(ready)

    def run_in_background(self) -> threading.Thread:
        """run() on a daemon thread, while this thread is the host on the link. What ends the
        loop with an exception is kept in `loop_error` (and a FirmwareExited's text in
        `error`); stop_background() ends it."""
        self.loop_error = None

        def loop() -> None:
            try:
                self.run()
            except BaseException as exc:      # kept for the caller, which reports it
                self.loop_error = exc
                if isinstance(exc, FirmwareExited):
                    self.error = str(exc)

        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()
        return self._thread

    def stop_background(self, timeout_s: float = 30.0) -> None:
        """End the loop run_in_background() started (request_stop, then join)."""
        self.request_stop()
        if self._thread is not None:
            self._thread.join(timeout_s)

    # -- a script's robot (docs/api.md)
    def __enter__(self) -> "VirtualRobot":
        """`with VirtualRobot(body) as vr:` starts the firmware and runs the loop on a thread;
        talk to it with vr.link_client(), as to a board on USB."""
        self.start()
        self.run_in_background()
        return self

    def __exit__(self, *exc) -> None:
        self.stop_background()
        self.close()

    def link_client(self, *, timeout_s: float = 2.0, retries: int = 3):
        """A nervo.host.robot.link.LinkClient on the robot's host link (the pty); its serial port
        is closed by close()."""
        if self.link_path is None:
            raise RuntimeError("start the virtual robot first (start(), or `with`)")
        ser = link.open_serial(self.link_path)
        self._link_ports.append(ser)
        return link.LinkClient(ser, timeout_s=timeout_s, retries=retries)

    def close(self, timeout_s: float = 10.0) -> int | None:
        """Close the clock (the firmware then exits 0), wait for it, remove temporary files;
        the firmware's exit code."""
        code = None
        for ser in self._link_ports:
            try:
                ser.close()
            except OSError:
                pass
        self._link_ports.clear()
        if self._clock_file is not None:
            self._clock_file.close()
            self._clock_file = None
        for s in (self._clock, self._bus):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self._clock = self._bus = None
        if self.proc is not None:
            try:
                code = self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                code = self.proc.wait()
        if self.bus.log is not None:
            self.bus.flush_log()
        if self._tmpdir is not None:
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            self._tmpdir = None
        return code


__all__ = ["CLOCK_VERSION", "CLOCK_VERSIONS", "FirmwareExited", "RunSummary", "VirtualRobot"]
