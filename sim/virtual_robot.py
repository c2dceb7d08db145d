"""`nervo virtual-robot BODY`: the real firmware drives simulated servos whose joints are in MuJoCo.

The posix build of the firmware (build/posix/nervo-fw, firmware/hal/posix) runs as a child
process with three file descriptors:

- its servo bus on a socketpair to a DxlBus (sim/dxl_bus.py) of the body's servos, each a
  DxlServo whose plant is a MuJoCo joint (sim/mujoco_plant.py);
- its clock on the lockstep side channel (docs/hil_clock.md, a second socketpair): the
  firmware's time is the simulation's, ArduPilot-SITL style;
- its host link on a pty; the slave's path goes to --link-file, so `nervo upload`,
  `nervo servo-map` and `nervo robot` open it as they would a board's USB port.

The loop, on each `wait <seq> <deadline_us>` from the firmware: the bytes it wrote to the bus go
onto the simulated line at the present time; MuJoCo steps (the body's 1 ms physics step) and the
bus advances to the deadline, packets acting at their own end times; the replies that have fully
arrived go back to the firmware; then `time <seq> <deadline_us>`. On each `imu <seq>` (clock
protocol 2, a gait that reads the IMU: once per tick) the IMU's registers at the present time,
computed as the evaluator computes them (sim/onboard_terminals.py OnboardTerminals.registers on
this world's sensordata), or `none` for a body without an IMU. Nothing depends on the wall
clock except the optional pacing (--speed), which only sleeps.

The servos are the servo map's (nervo servo-map set --from-manifest BODY derives the same one):
IDs, models, baud, return delay, and each joint's direction and zero ticks, which relate the
servo's horn angle to the MuJoCo joint angle as the firmware converts ticks to radians.
"""
from __future__ import annotations

import heapq
import json
import math
import os
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Callable

from nervo.host.atomic import atomic_path, write_atomic
from nervo.host.errors import DeviceError, UsageError

ROOT = Path(__file__).resolve().parent.parent
FIRMWARE_REL = Path("build") / "posix" / "nervo-fw"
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


# ---- the firmware binary ------------------------------------------------------------------

def newest_source_mtime(root: Path, port: str = "firmware/hal/posix",
                        pattern: str = "*.[ch]") -> float:
    """The newest mtime of the firmware's sources for a port (core, app and the port's HAL):
    a built binary older than that is stale."""
    newest = 0.0
    for sub in ("firmware/core", "firmware/app", port):
        for p in (root / sub).glob(pattern):
            newest = max(newest, p.stat().st_mtime)
    return newest


def find_firmware(path: str | os.PathLike | None = None, *, build: bool = True,
                  root: Path = ROOT) -> Path:
    """The posix firmware binary: `path`, else $NERVO_FW_POSIX, else build/posix/nervo-fw in
    the source tree, built (or rebuilt when a source is newer) with `make firmware-posix`.
    CliError with the fix when it cannot be had."""
    from nervo.host.cli import CliError

    given = path or os.environ.get("NERVO_FW_POSIX")
    if given:
        p = Path(given)
        if not (p.is_file() and os.access(p, os.X_OK)):
            raise CliError(f"firmware {p}: not an executable file; build it with "
                           "`make firmware-posix` (build/posix/nervo-fw) or give another path")
        return p
    fw = root / FIRMWARE_REL
    makefile = root / "Makefile"
    stale = not fw.is_file() or (makefile.is_file() and
                                 newest_source_mtime(root) > fw.stat().st_mtime)
    if stale and build:
        if not makefile.is_file():
            raise CliError(f"no posix firmware at {fw} and no Makefile in {root} to build it: "
                           "run from a clone of the nervo repository, or give --firmware-binary")
        missing = [t for t in ("make", "cc") if shutil.which(t) is None]
        if missing:
            raise CliError(f"building the posix firmware needs {' and '.join(missing)}, which "
                           "this machine lacks: install a C toolchain (Debian: sudo apt-get "
                           "install build-essential), then run `make firmware-posix`")
        print(f"virtual-robot: building the posix firmware (make firmware-posix in {root})",
              file=sys.stderr)
        r = subprocess.run(["make", "-s", "firmware-posix"], cwd=root, capture_output=True,
                           text=True)
        if r.returncode != 0:
            if fw.is_file():
                print(f"virtual-robot: warning: make firmware-posix failed; using the existing "
                      f"{fw}:\n{r.stderr.strip()[-2000:]}", file=sys.stderr)
            else:
                raise CliError(f"make firmware-posix failed (exit {r.returncode}):\n"
                               f"{r.stderr.strip()[-2000:]}")
    if not fw.is_file():
        raise CliError(f"no posix firmware at {fw}: run `make firmware-posix`")
    return fw


# ---- the body and its servos --------------------------------------------------------------

def load_world_body(body: str, terrain: str = "flat", timestep_s: float | None = None):
    """(compiled body, its servo map) for a thesis body (sim/body.py) or a servo body
    (sim/servo_body.py). The map is what `nervo servo-map set --from-manifest BODY` sends."""
    from nervo.host.cli import CliError
    from nervo.host.manifest import ManifestError, parse_body_spec, resolve_manifest_path
    from nervo.host.servo_map_cli import ServoMapError, from_manifest
    from nervo.host.servo_map_cli import load_body as load_map_body
    from nervo.sim.body import BodyError

    try:
        name, variant = parse_body_spec(body)
        raw = json.loads(resolve_manifest_path(name).read_text())
        manifest, servo_fields = load_map_body(body)
        smap = from_manifest(manifest, servo_fields)
    except (ManifestError, OSError, ValueError, ServoMapError) as exc:
        raise CliError(f"body {body}: {exc}") from None
    try:
        from nervo.host.servo_manifest import is_servo_manifest

        servo = is_servo_manifest(raw)
    except ImportError:
        servo = False
    try:
        if servo:
            from nervo.sim.servo_body import load_servo_body

            kw = {} if timestep_s is None else {"timestep_s": timestep_s}
            b = load_servo_body(name, terrain, variant=variant, **kw)
        else:
            from nervo.sim.body import load_body

            b = load_body(body, terrain)
    except (BodyError, ManifestError, ValueError) as exc:
        raise CliError(f"body {body}: {exc}") from None
    return b, smap


def build_servos(b, smap, *, overload_after_s: float = 1.0, hold_until_armed: bool = False):
    """(ServoWorld, [DxlServo]) for a compiled body and its servo map: one servo per joint, on
    the map's ID, model and baud, with the map's return delay, and a MuJoCo plant on actuator
    k (sim/body.py and sim/servo_body.py: actuator k drives manifest joint k).
    hold_until_armed: the body stays at its start pose until every servo's torque is on
    (sim/mujoco_plant.py, "Held start")."""
    import numpy as np

    from nervo.host.cli import CliError
    from nervo.host.servo_map_cli import MODELS as MAP_MODELS
    from nervo.sim.dxl_control_table import BY_MODEL_NUMBER
    from nervo.sim.dxl_servo import DxlServo
    from nervo.sim.mujoco_plant import ServoWorld

    data = b.make_data()
    world = ServoWorld(b.model, data, root_x_adr=int(np.atleast_1d(b.root_qpos_adr)[0]),
                       hold_until_armed=hold_until_armed)
    servos = []
    for k, j in enumerate(smap.joints):
        model = BY_MODEL_NUMBER.get(j.model)
        if model is None:
            simulated = ", ".join(f"{n} ({m.name})" for n, m in sorted(BY_MODEL_NUMBER.items()))
            raise CliError(f"joint {k} ({j.name}): servo model {j.model} is not simulated; the "
                           f"simulated models are {simulated}")
        mm = MAP_MODELS[j.model]
        zero_rad = (j.zero_ticks - mm.center_ticks) / mm.ticks_per_rad
        plant = world.plant(k, direction=j.direction, zero_offset_rad=zero_rad)
        s = DxlServo(model, j.servo_id, baud_bps=j.baud_bps, plant=plant,
                     overload_after_s=overload_after_s)
        # a robot set up for its map: Return Delay Time in 2 us units (e-manual)
        s.set("return_delay_time", min(254, smap.return_delay_us // 2))
        servos.append(s)
    return world, servos


def _body_imu(b):
    """OnboardTerminals of a servo body whose manifest declares an IMU, else None (a thesis
    body, or a servo body without one: the firmware is told `none`)."""
    man = getattr(b, "manifest", None)
    if getattr(man, "imu", None) is None or not hasattr(man, "servos"):
        return None
    from nervo.sim.onboard_terminals import OnboardTerminals

    return OnboardTerminals(b)


# ---- the virtual robot --------------------------------------------------------------------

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
        from nervo.sim.dxl_bus import DxlBus, SimClock

        if not speed >= 0.0 or not math.isfinite(speed):
            raise ValueError(f"speed must be >= 0 (0: as fast as possible), got {speed}")
        self.body_name = body
        self.terrain = terrain
        self.body, self.servo_map = load_world_body(
            body, terrain, None if trial is None else trial.timestep_s)
        # trial: a MatchedTrial (sim/matched_trial.py), the evaluator's randomized trial k
        self.trial = trial
        if trial is not None:
            trial.apply_model(self.body)
        self.world, self.servos = build_servos(self.body, self.servo_map,
                                               overload_after_s=overload_after_s,
                                               hold_until_armed=not limp_start)
        if trial is not None:
            from nervo.host.servo_map_cli import MODELS as MAP_MODELS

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
        self.control = None            # a sim_bus_cli.ControlChannel, polled by run()
        self.error: str | None = None
        self.loop_error: BaseException | None = None   # what ended run_in_background's loop
        self._thread: threading.Thread | None = None
        self._link_ports: list = []      # link_client()'s serial ports, closed by close()
        self.clock_version: int | None = None
        # the IMU the firmware reads over the clock channel (protocol 2), computed with the
        # evaluator's code (sim/onboard_terminals.py) from this world's sensordata
        self.imu = _body_imu(self.body)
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
        """A nervo.host.link.LinkClient on the robot's host link (the pty); its serial port is
        closed by close()."""
        from nervo.host import link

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


# ---- a gait to try, and the robot driven from here --------------------------------------

def demo_gait(body: str, *, tau_s: float = 0.1, T_s: float = 0.5, w: float = 2.0,
              gain: float = 1.5, step_us: int = 10_000) -> bytes:
    """A gait image that moves every joint of a body: one Matsuoka unit per joint with
    1 + tau/T < w < 1 + b, so it oscillates (docs/thesis.md section 1), feed = 0, reading the
    onboard terminal count (2 J: angles then velocities, docs/firmware.md), stepped at the
    control period. Not evolved: a first thing to upload."""
    from nervo.host.gait_image import GaitImage
    from nervo.host.servo_map_cli import load_body as load_map_body

    man, _ = load_map_body(body)
    nj = man.n_joints
    n = 2 * nj
    weights = [[w if (i // 2 == j // 2 and i != j) else 0.0 for j in range(n)] for i in range(n)]
    return GaitImage(body_name=man.name, servo_ids=list(man.servo_ids), n_terminals=2 * nj,
                     step_us=step_us, tau_s=[tau_s] * n, T_s=[T_s] * n, w=weights, b=2.5,
                     u0=1.0, joint_lo_rad=list(man.joint_lo_rad),
                     joint_hi_rad=list(man.joint_hi_rad), joint_gain=[gain] * nj,
                     consts=[0.5, -1.0, 2.0, 0.125]).to_bytes()


def drive(vr: VirtualRobot, gait: bytes, *, seconds: float | None, stop: list,
          sample_every_s: float | None = None) -> dict:
    """Be the host on the robot's link, as `nervo servo-map set`, `nervo upload` and
    `nervo robot start` would: store the servo map, upload and activate the gait, START,
    then let it run `seconds` of simulated time (None: until a signal). vr.run() must be
    running on another thread. Returns what happened, from the firmware's STATUS.

    The walk is timed in simulated time, on the loop (VirtualRobot.at), never by this thread's
    clock: from the moment the held body is let go (the firmware's first tick after START has
    armed every servo), or from START's answer with limp_start. `distance_since_start_m` is
    the root's x, `com_distance_m` the centre of mass's, as `nervo replay` measures it.
    sample_every_s: also record, on the loop at that simulated period from the start, the
    time, the root's x and the joint angles (the result's "samples", for --plot)."""
    from nervo.host import link
    from nervo.host.cli import CliError

    marks: dict = {}
    ended = threading.Event()

    def mark_end(v):
        marks.update(t1_ns=v.now_ns, x1=v.world.root_x_m, c1=v.world.com_x_m)
        ended.set()

    samples: list = []
    jadr = vr.body.joint_qpos_adr

    def sample(v):
        if "t1_ns" in marks:
            return
        d = v.world.data
        samples.append([(v.now_ns - marks["t0_ns"]) * 1e-9, v.world.root_x_m - marks["x0"],
                        *(float(q) for q in d.qpos[jadr])])
        v.at(v.now_ns + int(round(sample_every_s * 1e9)), sample)

    def give_up(v):
        if "t1_ns" in marks:
            return
        if "t0_ns" not in marks:
            marks.update(t0_ns=v.now_ns, x0=v.world.root_x_m, c0=v.world.com_x_m,
                         never_started=True)
        mark_end(v)

    def mark_start(v):
        if "t0_ns" in marks:
            return
        marks.update(t0_ns=v.now_ns, x0=v.world.root_x_m, c0=v.world.com_x_m)
        if seconds is not None:
            v.at(v.now_ns + int(round(seconds * 1e9)), mark_end)
        if sample_every_s:
            sample(v)

    ser = link.open_serial(vr.link_path)
    try:
        client = link.LinkClient(ser, timeout_s=2.0, retries=3)
        try:
            client.servo_map_set(vr.servo_map.pack())
            slot, _ = client.upload(gait)
            client.activate(slot)
            if not vr.limp_start:
                vr.on_release(mark_start)
            client.start()
            if vr.limp_start:
                vr.at(vr.now_ns, mark_start)
            if seconds is not None:
                # a bound in simulated time whatever happens: a firmware that stops before it
                # arms the servos (a fault, an overload at once) never lets the body go
                vr.at(vr.now_ns + int(round((seconds + ARM_GRACE_S) * 1e9)), give_up)
        except link.RemoteError as exc:
            raise CliError(f"the firmware refused: {exc}") from None
        except link.LinkTimeout as exc:
            raise CliError(f"the firmware did not answer on its link: {exc}") from None
        polled = time.monotonic()
        while not stop and vr.error is None and vr.loop_error is None \
                and not ended.wait(0.01):
            if "t0_ns" not in marks and seconds is not None and \
                    time.monotonic() - polled > STATUS_POLL_S:
                # not armed yet: a firmware that stopped instead (a servo fault) never will
                polled = time.monotonic()
                try:
                    if client.status().run_state in STOPPED_STATES:
                        vr.at(vr.now_ns, give_up)
                except (link.LinkTimeout, link.RemoteError, ValueError):
                    pass
        if "t1_ns" not in marks:
            # a signal, an error, or no --seconds: what the world shows now (the loop may
            # still be stepping, so this end is not to the tick)
            for k, v in (("t0_ns", vr.now_ns), ("x0", vr.world.root_x_m),
                         ("c0", vr.world.com_x_m)):
                marks.setdefault(k, v)
            marks.update(t1_ns=vr.now_ns, x1=vr.world.root_x_m, c1=vr.world.com_x_m)
        t0_ns, t1_ns = marks["t0_ns"], marks["t1_ns"]
        x0, x1 = marks["x0"], marks["x1"]
        try:
            st = client.status() if vr.error is None else None
        except (link.LinkTimeout, link.RemoteError, ValueError):
            st = None   # the firmware is gone or mute: the summary says what is known
        return {"started_at_s": round((t0_ns - vr._t0_ns) * 1e-9, 6),
                "ran_s": round((t1_ns - t0_ns) * 1e-9, 6),
                "distance_since_start_m": round(x1 - x0, 6),
                "com_distance_m": round(marks["c1"] - marks["c0"], 6),
                "run_state": None if st is None else st.run_state,
                "stop_reason": None if st is None else st.stop_reason,
                "stop_text": "no STATUS from the firmware" if st is None else st.text,
                "ticks": None if st is None else st.ticks,
                "started": not marks.get("never_started", False),
                **({"samples": samples} if sample_every_s else {})}
    finally:
        ser.close()


# ---- the command --------------------------------------------------------------------------

COMPARE_TRIALS = 10
# simulated seconds after START the firmware has to arm the servos (its soft start walks the
# goals to the gait's first pose) before a run with --seconds gives up on it
ARM_GRACE_S = 10.0
STATUS_POLL_S = 0.25           # wall seconds between STATUS polls until the servos are armed
STOPPED_STATES = (3, 4)        # link.Info.RUN_STATES: stopped, e-stopped


def compare_with_replay(vr: VirtualRobot, gait: bytes, driven: dict, seconds: float,
                        trials: int = COMPARE_TRIALS) -> dict:
    """`nervo replay` of the same image on the same body and terrain for as long, with the
    servo map's speeds: what the simulation says beside what the firmware did; and the spread
    of `trials` randomized trials (the manifest's domain randomization, evaluate-servo's
    held-out seed), which says how much the simulation itself expects a run to vary: a gait
    whose walk hangs on its feedback diverges from replay after a few steps on any small
    difference (here the firmware reads the servos about 1 ms into the tick), and the gap is
    then best read against that spread ("gap_of_spread_pct"). Returns
    {"replay_m", "firmware_m", "difference_pct", "replay_fell", "replay_s" (where replay ended:
    a fall ends it early, as it ends a trial in evolution; the firmware has no fall rule and
    walks on), "replay": (t_s, root x, joints) per tick}."""
    import numpy as np

    from nervo import _nvcore
    from nervo.host.cli import CliError
    from nervo.sim.replay import GaitRefused, replay_servo, servo_evaluator
    from nervo.sim.servo_eval import terminal_set_of

    try:
        loads, imu = terminal_set_of(_nvcore.gait_decode(bytes(gait))["n_terminals"],
                                     vr.body_name)
        ev = servo_evaluator(vr.body_name, vr.terrain, seconds,
                             max_speed_rad_s=vr.servo_map.max_speed_rad_s,
                             soft_start_speed_rad_s=vr.servo_map.soft_start_speed_rad_s,
                             loads=loads, imu=imu)
        res, _, poses = replay_servo(gait, ev, keep_all=True)
    except (ValueError, GaitRefused) as exc:
        raise CliError(f"--compare: cannot replay this gait on {vr.body_name}: {exc}") from None
    period_s = ev.control_period_us * 1e-6
    x_adr = int(np.atleast_1d(ev.body.root_qpos_adr)[0])
    jadr = ev.body.joint_qpos_adr
    trace = [[k * period_s, float(q[x_adr] - poses[0][x_adr]), *(float(v) for v in q[jadr])]
             for k, q in enumerate(poses)]
    fw = driven["com_distance_m"]
    sim = res["distance_m"]
    pct = 100.0 * (fw - sim) / abs(sim) if sim else float("nan")
    out = {"replay_m": round(sim, 6), "firmware_m": fw, "difference_pct": round(pct, 2),
           "replay_fell": res["fell"], "replay_s": res["sim_time_s"], "replay": trace}
    if trials:
        from nervo.sim.servo_eval import Randomization, ServoPopulationEvaluator
        from nervo.sim.servo_eval_cli import HELD_OUT_SEED

        rev = ServoPopulationEvaluator(
            vr.body_name, vr.terrain, duration_s=seconds, nthread=2, loads=loads, imu=imu,
            randomization=Randomization.from_manifest(vr.body_name),
            max_speed_rad_s=vr.servo_map.max_speed_rad_s,
            soft_start_speed_rad_s=vr.servo_map.soft_start_speed_rad_s)
        _, dist, fell = rev.evaluate_images([gait], HELD_OUT_SEED, trials)
        d = dist[:, 0]
        out["randomized"] = {"trials": trials, "seed": HELD_OUT_SEED,
                             "min_m": round(float(d.min()), 6),
                             "median_m": round(float(np.median(d)), 6),
                             "max_m": round(float(d.max()), 6), "fell": int(fell[:, 0].sum())}
        width = float(d.max() - d.min())
        out["randomized"]["gap_of_spread_pct"] = round(100.0 * abs(fw - sim) / width, 1) \
            if width > 0 else None
    return out


def plot_comparison(path: str, body, cmp: dict, samples: list, title: str) -> None:
    """Root x and every joint's angle over time: nervo replay (lines) and the firmware on the
    virtual robot (dots), one figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    sim = np.asarray(cmp["replay"], dtype=float)
    fw = np.asarray(samples, dtype=float)
    names = list(body.manifest.joint_names)
    fig, (ax_x, ax_q) = plt.subplots(2, 1, figsize=(9, 7), sharex=True,
                                     gridspec_kw={"height_ratios": [1, 1.6]})
    ax_x.plot(sim[:, 0], sim[:, 1], color="tab:blue", label="nervo replay (simulation)")
    ax_x.plot(fw[:, 0], fw[:, 1], color="tab:orange", ls="--",
              label="firmware on the virtual robot")
    ax_x.set_ylabel("root x from start (m)")
    fell = f", replay fell at {cmp['replay_s']:.2f} s" if cmp["replay_fell"] else ""
    r = cmp.get("randomized")
    if r:
        ax_x.axhspan(r["min_m"], r["max_m"], xmin=0.97, xmax=1.0, color="0.6", alpha=0.5,
                     label=f"{r['trials']} randomized trials: range at the end (centre of mass)")
    ax_x.set_title(f"{title}\nreplay {cmp['replay_m']:+.3f} m, firmware {cmp['firmware_m']:+.3f} "
                   f"m (centre of mass, {cmp['difference_pct']:+.1f} %{fell})")
    ax_x.legend(loc="upper left", fontsize=8)
    colors = plt.cm.tab10(np.linspace(0, 1, 10))
    for j, name in enumerate(names):
        c = colors[j % 10]
        ax_q.plot(sim[:, 0], sim[:, 2 + j], color=c, lw=1.0, label=name)
        ax_q.plot(fw[:, 0], fw[:, 2 + j], color=c, lw=0, marker=".", ms=1.5)
    ax_q.set_ylabel("joint angle (rad)")
    ax_q.set_xlabel("simulated time from the first tick (s)")
    ax_q.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=7,
                ncol=min(len(names), 8), title="lines: replay, dots: firmware", title_fontsize=7)
    ax_x.grid(alpha=0.3)
    ax_q.grid(alpha=0.3)
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=Path(path).suffix[1:].lower())
    finally:
        plt.close(fig)


def _gait_step_s(gait: bytes) -> float:
    """The image's CPG step, which the firmware runs as its control period (s)."""
    from nervo import _nvcore

    return _nvcore.gait_decode(bytes(gait))["step_us"] * 1e-6


def cmd_virtual_robot(args) -> int:
    from nervo.host.cli import CliError

    if args.write_demo_gait:
        write_atomic(args.write_demo_gait, demo_gait(args.body))
        print(f"wrote {args.write_demo_gait}: an oscillating gait for {args.body} (not evolved)")
        return 0
    for opt, path in (("--link-file", args.link_file), ("--bus-log", args.bus_log),
                      ("--control-socket", args.control_socket), ("--storage", args.storage)):
        if path and not Path(path).resolve().parent.is_dir():
            raise CliError(f"{opt} {path}: folder {Path(path).resolve().parent} does not exist; "
                           "create it or give another path")
    try:
        log = open(args.bus_log, "w", buffering=1 << 16) if args.bus_log else None
    except OSError as exc:
        raise CliError(f"--bus-log {args.bus_log}: {exc.strerror}") from exc
    gait = None
    if args.gait:
        from nervo.host.export_cli import read_checked_image

        gait, _ = read_checked_image(args.gait)
    if args.matched_trials and (gait is None or args.seconds is None or
                                args.matched_trials < 2 or args.firmware == "qemu"):
        raise CliError("--matched-trials K needs --gait G, --seconds S, K >= 2 and the posix "
                       "firmware")
    if (args.compare or args.plot) and (gait is None or args.seconds is None):
        raise UsageError("--compare and --plot need --gait G and --seconds S: they replay G for "
                         "S seconds beside the firmware's run")
    if args.compare or args.plot:
        from nervo.sim.servo_eval import is_servo_body

        if not is_servo_body(args.body):
            raise UsageError(f"--compare: {args.body} is a thesis body, which nervo replay runs "
                             "at 1 ms without the firmware's loop; compare on a servo body "
                             "(bodies/quadruped_xl330, bodies/biped_xl330)")
    driven = None
    if args.firmware == "qemu":
        # the Cortex-M4 image under qemu-system-arm, its clock on the lockstep UART3
        from nervo.sim.virtual_robot_qemu import QemuVirtualRobot

        cls, fw_kw = QemuVirtualRobot, {"elf": args.firmware_binary}
    else:
        cls, fw_kw = VirtualRobot, {"firmware": args.firmware_binary}
    vr = cls(args.body, terrain=args.terrain, storage=args.storage, bus_log=log,
             speed=args.speed, overload_after_s=args.overload_after_s,
             limp_start=args.limp_start, **fw_kw)
    stop = []

    def on_signal(signum, frame):   # noqa: ARG001
        stop.append(signum)
        vr.request_stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    wall0 = time.monotonic()
    code = None
    try:
        try:
            path = vr.start()
        except FirmwareExited as exc:
            raise CliError(f"the firmware did not start: {exc}") from None
        if args.control_socket:
            from nervo.sim.sim_bus_cli import ControlChannel

            vr.control = ControlChannel(args.control_socket, vr.bus)
        if args.link_file:
            write_atomic(args.link_file, path + "\n")
        m = vr.servo_map
        models = sorted({s.model.name for s in vr.servos})
        print(f"virtual-robot: {vr.body.name} on {args.terrain}: {len(vr.servos)} x "
              f"{', '.join(models)} (ids {', '.join(str(j.servo_id) for j in m.joints)}) at "
              f"{m.joints[0].baud_bps} bit/s; firmware {vr.firmware}; host link on {path}",
              file=sys.stderr, flush=True)
        if gait is None:
            try:
                vr.run(seconds=args.seconds)
            except FirmwareExited as exc:
                vr.error = str(exc)
        else:
            vr.run_in_background()
            try:
                driven = drive(vr, gait, seconds=args.seconds, stop=stop,
                               sample_every_s=_gait_step_s(gait) if args.plot else None)
            finally:
                vr.stop_background()
            if vr.loop_error is not None and vr.error is None:
                raise vr.loop_error
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if vr.control is not None:
            vr.control.close()
        code = vr.close()
        if log is not None:
            log.close()
        if args.link_file:
            try:
                os.unlink(args.link_file)
            except OSError:
                pass
    cmp = None
    if driven is not None and (args.compare or args.plot) and vr.error is None:
        cmp = compare_with_replay(vr, gait, driven, args.seconds)
        if args.plot:
            plot_comparison(args.plot, vr.body, cmp, driven["samples"],
                            f"{vr.body.name}, {Path(args.gait).name}, {args.seconds:g} s on "
                            f"{args.terrain}")
    matched = None
    if driven is not None and args.matched_trials and vr.error is None:
        from nervo.sim.matched_trial import compare_matched_trials

        matched = compare_matched_trials(args.body, gait, trials=args.matched_trials,
                                         seconds=args.seconds, terrain=args.terrain,
                                         firmware=args.firmware_binary)
    if driven is not None:
        driven.pop("samples", None)
    c = vr.bus.counters
    summary = RunSummary(body=vr.body.name, terrain=args.terrain,
                         sim_seconds=round(vr.sim_seconds, 6),
                         distance_m=round(vr.distance_m, 6), firmware_exit=code, waits=vr.waits,
                         physics_steps=vr.world.steps, packets=c.packets, replies=c.replies,
                         bad_crc=c.bad_crc, wall_seconds=round(time.monotonic() - wall0, 3))
    if args.json:
        extra = {}
        if cmp is not None:
            extra["compare"] = {k: v for k, v in cmp.items() if k != "replay"}
        if matched is not None:
            extra["matched_trials"] = matched
        print(json.dumps({**summary.to_dict(), "error": vr.error, "gait": driven, **extra}))
    else:
        print(f"virtual-robot: {summary.body} walked {summary.distance_m:+.4f} m (root x) in "
              f"{summary.sim_seconds:.3f} s of simulated time ({summary.wall_seconds:.1f} s "
              f"wall); {summary.packets} packets, {summary.replies} replies; firmware exit "
              f"{code}")
        if driven is not None:
            print(f"virtual-robot: through the firmware: {driven['distance_since_start_m']:+.4f} "
                  f"m (centre of mass {driven['com_distance_m']:+.4f} m) in "
                  f"{driven['ran_s']:.3f} s after START (state {driven['run_state']}, "
                  f"{driven['stop_text']})")
        if cmp is not None:
            print(f"virtual-robot: centre of mass in {args.seconds:g} s: "
                  f"simulation (nervo replay) {cmp['replay_m']:+.4f} m | through the firmware "
                  f"{cmp['firmware_m']:+.4f} m | {cmp['difference_pct']:+.1f} %")
            r = cmp.get("randomized")
            if r:
                gap = r["gap_of_spread_pct"]
                print(f"virtual-robot: {r['trials']} randomized trials in simulation (the "
                      f"variation evolution trained against): {r['min_m']:+.4f} .. "
                      f"{r['max_m']:+.4f} m, median {r['median_m']:+.4f}, {r['fell']} fell; "
                      f"the firmware-replay gap is "
                      f"{'-' if gap is None else f'{gap:.0f} %'} of that spread")
            if cmp["replay_fell"]:
                print(f"virtual-robot: replay saw a fall at {cmp['replay_s']:.2f} s and ended "
                      "there, as evolution ends a trial; the firmware has no fall rule and "
                      "walked on, so the two distances do not compare")
        if matched is not None:
            m = matched
            print(f"virtual-robot: {m['trials']} matched randomized trials, median: evaluator "
                  f"{m['evaluator_median_m']:+.4f} m | firmware {m['firmware_median_m']:+.4f} m "
                  f"| {m['median_gap_pct']:+.1f} %; evaluator spread "
                  f"{m['evaluator_min_m']:+.4f} .. {m['evaluator_max_m']:+.4f} m, every firmware "
                  f"trial inside it: {'yes' if m['firmware_inside_spread'] else 'no'}")
            for k, (e, f) in enumerate(zip(m["evaluator_m"], m["firmware_m"])):
                print(f"  trial {k:2d}: evaluator {e:+.4f} m, firmware {f:+.4f} m")
    if args.plot and cmp is not None:
        print(f"virtual-robot: wrote {args.plot}", file=sys.stderr)
    if vr.error:
        raise CliError(vr.error)
    if driven is not None and not driven["started"]:
        raise DeviceError(f"the firmware did not arm the servos after START, so the gait never "
                          f"ran (state {driven['run_state']}: {driven['stop_text']}); check the "
                          f"fault options (--overload-after-s) and nervo robot info")
    return 0


def add_parser(subparsers) -> None:
    from nervo.host.cli_args import float_range, int_range, nonneg_float, output_file, plot_file

    p = subparsers.add_parser(
        "virtual-robot", help="run the firmware on simulated servos in MuJoCo (no hardware)",
        description="Start the posix firmware with its servo bus connected to simulated "
                    "DYNAMIXEL servos whose joints live in MuJoCo, its clock in lockstep with "
                    "the simulation, and its host link on a pty (path in --link-file) for "
                    "nervo upload / servo-map / robot. Ends on SIGINT/SIGTERM or after "
                    "--seconds of simulated time, and prints the distance walked. "
                    "docs/try_without_hardware.md.")
    p.add_argument("body", help="body name (bodies/NAME, NAME:VARIANT) or manifest path")
    p.add_argument("--firmware", choices=("native", "qemu"), default="native",
                   help="native: the posix build (default); qemu: the Cortex-M4 image under "
                        "qemu-system-arm -M mps2-an386, in lockstep through its UART3 "
                        "(make firmware-qemu-lockstep)")
    p.add_argument("--firmware-binary", default=None,
                   help="the firmware to run (native default: build/posix/nervo-fw, built with "
                        "make firmware-posix when missing or stale, or $NERVO_FW_POSIX; qemu "
                        "default: build/mps2/nervo-fw-lockstep.elf)")
    p.add_argument("--link-file", default=None, type=output_file,
                   help="write the host link's pty path to this file (removed at exit)")
    p.add_argument("--bus-log", default=None, type=output_file,
                   help="JSON lines: every bus packet with its simulated time (docs/sim_bus.md)")
    p.add_argument("--terrain", default="flat", choices=("flat", "ramp", "rough"))
    p.add_argument("--seconds", type=float_range(0.0, 1e6, lo_open=True), default=None,
                   help="stop after this much simulated time, counted from START with --gait "
                        "(default: until SIGINT/SIGTERM)")
    p.add_argument("--speed", type=nonneg_float, default=1.0,
                   help="at most this many simulated seconds per wall-clock second (default 1: "
                        "real time; 0: as fast as the machine goes)")
    p.add_argument("--storage", default=None, type=output_file,
                   help="the board's flash as a file, kept across runs (default: a fresh one)")
    p.add_argument("--control-socket", default=None, type=output_file,
                   help="Unix socket for fault injection and servo state, as nervo sim-bus's "
                        "(docs/sim_bus.md)")
    p.add_argument("--overload-after-s", type=float_range(0.0, 3600.0), default=1.0,
                   help="saturated torque held this long is an overload error (default 1.0)")
    p.add_argument("--gait", default=None,
                   help="be the host too: set the servo map, upload and activate this gait "
                        "image, START, and count --seconds from START")
    p.add_argument("--compare", action="store_true",
                   help="with --gait and --seconds: also run nervo replay of the gait for as "
                        "long and print both distances side by side (servo bodies)")
    p.add_argument("--plot", metavar="PNG", default=None, type=plot_file,
                   help="with --gait and --seconds: draw root x and joint angles over time, "
                        "replay against the firmware (implies --compare)")
    p.add_argument("--matched-trials", type=int_range(0, 1000), default=0, metavar="K",
                   help="with --gait and --seconds: also run the evaluator's K randomized "
                        "trials and the firmware under each one's masses, friction, gains, "
                        "latency, noise and play (sim/matched_trial.py), trial for trial")
    p.add_argument("--limp-start", action="store_true",
                   help="power the servos up limp on the floor: the body sags until the "
                        "firmware arms it (default: held at its start pose until then, so "
                        "every run starts from the same pose)")
    p.add_argument("--write-demo-gait", metavar="OUT", default=None, type=output_file,
                   help="write an oscillating (not evolved) gait image for BODY and exit")
    p.add_argument("--json", action="store_true", help="print the run's summary as one JSON line")
    p.set_defaults(func=cmd_virtual_robot)


__all__ = ["FirmwareExited", "RunSummary", "VirtualRobot", "build_servos", "demo_gait", "drive",
           "find_firmware", "load_world_body"]
