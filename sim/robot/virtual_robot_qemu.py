"""The virtual robot with the Cortex-M4 image under QEMU: `nervo virtual-robot BODY --firmware
qemu`.

The same loop as sim/robot/virtual_robot.py (VirtualRobot: MuJoCo, the simulated bus, the lockstep
clock of docs/hil_clock.md), with the firmware being build/mps2/nervo-fw-lockstep.elf
(firmware/hal/baremetal/hal_mps2_lockstep.c, `make firmware-qemu-lockstep`) on
qemu-system-arm's mps2-an386. QEMU maps its -serial options to the UARTs in order:

    UART0  -serial file:<tmp>/uart0.log    the firmware's printf (banner, errors)
    UART1  -serial pty                     the host link: its path is QEMU's pty
    UART2  -serial unix:<tmp>/bus.sock     the servo bus: a socket this side listens on
    UART3  -serial unix:<tmp>/clock.sock   the lockstep clock, the same lines as the posix port

One thing differs from the posix port. A CMSDK UART holds one received byte, and QEMU reads
the next byte from its socket only when the guest has taken the last one, so the replies this
side puts on the bus may still sit in the socket when the firmware reads its `time` line. Before
each `time`, this side therefore waits until the bus socket's send queue is empty (ioctl
TIOCOUTQ): every reply byte due by then has reached the board, and a run does not depend on how
fast QEMU happens to run. The firmware keeps draining its UARTs while it waits for `time`.

Closing the clock does not end a QEMU guest, so close() terminates QEMU.
"""
from __future__ import annotations

import fcntl
import os
import re
import select
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import termios
import time
from pathlib import Path

from nervo.sim.robot.firmware_build import ROOT, newest_source_mtime
from nervo.sim.robot.virtual_robot import FirmwareExited, VirtualRobot
from nervo.host.errors import DependencyError, InputError

QEMU = "qemu-system-arm"
ELF_REL = Path("build") / "mps2" / "nervo-fw-lockstep.elf"
START_GUARD_S = 60.0        # QEMU start and the clock hello; only a hang comes near it
DRAIN_GUARD_S = 60.0        # the board taking the bus bytes


def find_qemu_firmware(path: str | os.PathLike | None = None, *, root: Path = ROOT) -> Path:
    """The lockstep Cortex-M image: `path`, else $NERVO_FW_QEMU, else build/mps2/
    nervo-fw-lockstep.elf, built (or rebuilt when a source is newer) with `make
    firmware-qemu-lockstep`. Also checks that qemu-system-arm is installed. DependencyError or
    InputError with the fix when either cannot be had."""

    if shutil.which(QEMU) is None:
        raise DependencyError(f"--firmware qemu needs {QEMU}, which this machine lacks: install it "
                       "(Debian: sudo apt-get install qemu-system-arm), or use --firmware native")
    given = path or os.environ.get("NERVO_FW_QEMU")
    if given:
        p = Path(given)
        if not p.is_file():
            raise InputError(f"QEMU firmware {p}: no such file; build it with `make "
                           "firmware-qemu-lockstep` (build/mps2/nervo-fw-lockstep.elf)")
        return p
    elf = root / ELF_REL
    stale = not elf.is_file() or newest_source_mtime(root, "firmware/hal/baremetal", "*.[chs]") > elf.stat().st_mtime
    if stale and (root / "Makefile").is_file():
        if shutil.which("arm-none-eabi-gcc") is None and not elf.is_file():
            raise DependencyError("building the QEMU firmware needs arm-none-eabi-gcc: install it "
                           "(Debian: sudo apt-get install gcc-arm-none-eabi "
                           "libnewlib-arm-none-eabi), then run `make firmware-qemu-lockstep`")
        print(f"virtual-robot: building the QEMU firmware (make firmware-qemu-lockstep in "
              f"{root})", file=sys.stderr)
        r = subprocess.run(["make", "-s", "firmware-qemu-lockstep"], cwd=root,
                           capture_output=True, text=True)
        if r.returncode != 0 and not elf.is_file():
            raise DependencyError(f"make firmware-qemu-lockstep failed (exit {r.returncode}):\n"
                           f"{r.stderr.strip()[-2000:]}")
    if not elf.is_file():
        raise DependencyError(f"no QEMU firmware at {elf}: run `make firmware-qemu-lockstep`")
    return elf


class QemuVirtualRobot(VirtualRobot):
    """VirtualRobot whose firmware is the mps2-an386 image under qemu-system-arm.

    Use as VirtualRobot: `vr = QemuVirtualRobot("quadruped_xl330"); vr.start(); ...;
    vr.close()`. `elf` is the image (default: find_qemu_firmware()); the other keywords are
    VirtualRobot's, except `firmware` (the posix binary), which does not apply."""

    def __init__(self, body: str, *, elf: str | os.PathLike | None = None, **kw) -> None:
        kw.pop("firmware", None)
        qemu = shutil.which(QEMU)
        self.elf = find_qemu_firmware(elf)
        # VirtualRobot wants an executable for its posix firmware; QEMU is the one run here
        super().__init__(body, firmware=qemu, **kw)
        self.firmware = self.elf
        self.qemu = qemu
        self._qdir = tempfile.mkdtemp(prefix="nervo-vrq-")
        self.uart0_path = Path(self._qdir) / "uart0.log"
        self._qemu_log = Path(self._qdir) / "qemu.log"

    def uart0_text(self) -> str:
        try:
            return self.uart0_path.read_text(errors="replace")
        except OSError:
            return ""

    def start(self) -> str:
        """Start QEMU, take its bus and clock connections and the clock hello; returns the
        link's pty path."""
        d = Path(self._qdir)
        listeners = {}
        for name in ("bus", "clock"):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.bind(str(d / f"{name}.sock"))
            s.listen(1)
            listeners[name] = s
        args = [self.qemu, "-M", "mps2-an386", "-nographic", "-monitor", "none",
                "-semihosting-config", "enable=on,target=native",
                "-serial", f"file:{self.uart0_path}", "-serial", "pty",
                "-serial", f"unix:{d / 'bus.sock'}", "-serial", f"unix:{d / 'clock.sock'}",
                "-kernel", str(self.elf)]
        log = open(self._qemu_log, "wb")
        try:
            self.proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=log,
                                         stderr=subprocess.STDOUT)
        finally:
            log.close()
        try:
            conns = {}
            end = time.monotonic() + START_GUARD_S
            while len(conns) < 2:
                left = end - time.monotonic()
                waiting = [s for n, s in listeners.items() if n not in conns]
                ready, _, _ = select.select(waiting, [], [], max(0.0, min(left, 0.2)))
                for s in ready:
                    name = next(n for n, x in listeners.items() if x is s)
                    conns[name] = s.accept()[0]
                if self.proc.poll() is not None or left <= 0:
                    raise FirmwareExited(f"QEMU did not connect its bus and clock UARTs "
                                         f"(exit {self.proc.poll()}): {self._qemu_text()}")
        finally:
            for s in listeners.values():
                s.close()
        self._bus, self._clock = conns["bus"], conns["clock"]
        self._clock_file = self._clock.makefile("rb", buffering=65536)
        self.link_path = self._pty_path()
        self._hello(self._read_clock_line(), "is it the lockstep image (make "
                    "firmware-qemu-lockstep)?")
        self._send_time(0, self.now_ns // 1000)
        return self.link_path

    def _qemu_text(self) -> str:
        try:
            return self._qemu_log.read_text(errors="replace").strip()[-2000:]
        except OSError:
            return ""

    def _pty_path(self) -> str:
        end = time.monotonic() + START_GUARD_S
        while time.monotonic() < end:
            m = re.search(r"(/dev/pts/\d+) \(label serial1\)", self._qemu_text())
            if m:
                return m.group(1)
            if self.proc.poll() is not None:
                break
            time.sleep(0.02)
        raise FirmwareExited(f"QEMU gave no pty for UART1 (the host link): {self._qemu_text()}")

    def _read_clock_line(self) -> bytes:
        raw = self._clock_file.readline()
        if not raw:
            code = self.proc.wait(timeout=10) if self.proc else None
            raise FirmwareExited(f"the QEMU firmware closed its clock channel (exit code "
                                 f"{code}); its UART0 said: {self.uart0_text().strip()[-1000:]}")
        return raw.rstrip(b"\n")

    def _wait_bus_taken(self) -> None:
        """Until QEMU has read every byte put on the bus socket (module docstring)."""
        fd = self._bus.fileno()
        buf = struct.pack("i", 0)
        end = None
        spins = 0
        while struct.unpack("i", fcntl.ioctl(fd, termios.TIOCOUTQ, buf))[0] > 0:
            spins += 1
            if spins > 50:
                time.sleep(0.0001)
                if end is None:
                    end = time.monotonic() + DRAIN_GUARD_S
                elif time.monotonic() > end:
                    raise FirmwareExited("the QEMU firmware stopped reading its bus UART "
                                         f"for {DRAIN_GUARD_S:.0f} s")

    def _send_time(self, seq: int, now_us: int) -> None:
        if self._bus is not None:
            self._wait_bus_taken()
        super()._send_time(seq, now_us)

    def close(self, timeout_s: float = 10.0) -> int | None:
        """Terminate QEMU (a guest does not end when its clock closes), then VirtualRobot's
        clean-up; QEMU's exit code."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
        code = super().close(timeout_s)
        shutil.rmtree(self._qdir, ignore_errors=True)
        return code


__all__ = ["QemuVirtualRobot", "find_qemu_firmware"]
