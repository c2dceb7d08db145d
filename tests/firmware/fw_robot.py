"""Shared by test_posix_firmware.py and test_qemu_firmware.py: a simulated DYNAMIXEL bus of
X-series servos (Protocol 2.0, with Fast Sync Read), a gait image and a servo map for them,
and LinkClient ports over a file descriptor or a socket.

Packets are built with the core's builders through nervo._nvcore (dxl_status, dxl_fast_reply)
and split with its parser (dxl_parse); this file only decides what a servo answers.
"""
from __future__ import annotations

import os
import select
import socket
import struct
import threading

from nervo import _nvcore
from nervo.host.gait.gait_image import GaitImage

ADDR_TORQUE = 64
ADDR_GOAL = 116
ADDR_PRESENT_BLOCK = 126      # current (2), velocity (4), position (4)
ADDR_POSITION = 132
INST_PING, INST_READ, INST_WRITE = 0x01, 0x02, 0x03
INST_SYNC_READ, INST_SYNC_WRITE, INST_FAST_SYNC_READ = 0x82, 0x83, 0x8A

RUNNING, STOPPED = 2, 3
STOP_HOST = 1
TELEM_SAMPLE = 1
TELEM_HEADER, TELEM_JOINT = 28, 14


class FakeServos:
    """X-series servos on one bus: each holds a control table; its position follows the goal
    at once while torque is on."""

    def __init__(self, positions: dict[int, int]):
        self.table = {}
        for sid, pos in positions.items():
            t = bytearray(160)
            struct.pack_into("<i", t, ADDR_POSITION, pos)
            self.table[sid] = t
        self.buf = bytearray()
        self.goal_writes = 0
        self.lock = threading.Lock()

    def _refresh(self, t: bytearray) -> None:
        if t[ADDR_TORQUE]:
            goal = struct.unpack_from("<i", t, ADDR_GOAL)[0]
            pos = struct.unpack_from("<i", t, ADDR_POSITION)[0]
            struct.pack_into("<i", t, 128, goal - pos)
            struct.pack_into("<i", t, ADDR_POSITION, goal)

    def _write(self, sid: int, addr: int, data: bytes) -> None:
        t = self.table.get(sid)
        if t is not None and addr + len(data) <= len(t):
            t[addr:addr + len(data)] = data
            if addr == ADDR_GOAL:
                self.goal_writes += 1

    def _handle(self, f: dict) -> bytes:
        p, inst, sid = f["params"], f["inst"], f["id"]
        if inst == INST_SYNC_WRITE and sid == 0xFE:
            addr, n = struct.unpack_from("<HH", p)
            for off in range(4, len(p) - n, n + 1):
                self._write(p[off], addr, p[off + 1:off + 1 + n])
            return b""
        if inst in (INST_SYNC_READ, INST_FAST_SYNC_READ) and sid == 0xFE:
            addr, n = struct.unpack_from("<HH", p)
            ids = [i for i in p[4:]]
            if any(i not in self.table for i in ids):
                return b""
            for i in ids:
                self._refresh(self.table[i])
            blocks = [bytes(self.table[i][addr:addr + n]) for i in ids]
            if inst == INST_SYNC_READ:
                return b"".join(_nvcore.dxl_status(2, i, 0, b) for i, b in zip(ids, blocks))
            return _nvcore.dxl_fast_reply(bytes(ids), bytes(len(ids)), b"".join(blocks), n)
        if sid == 0xFE and inst == INST_WRITE:
            for i in self.table:
                self._write(i, p[0] | p[1] << 8, p[2:])
            return b""
        t = self.table.get(sid)
        if t is None:
            return b""
        if inst == INST_PING:
            return _nvcore.dxl_status(2, sid, 0, bytes([0xB0, 0x04, 0x26]))
        if inst == INST_READ:
            addr, n = struct.unpack_from("<HH", p)
            self._refresh(t)
            return _nvcore.dxl_status(2, sid, 0, bytes(t[addr:addr + n]))
        if inst == INST_WRITE:
            self._write(sid, p[0] | p[1] << 8, p[2:])
            return _nvcore.dxl_status(2, sid, 0, b"")
        return b""

    def feed(self, data: bytes) -> bytes:
        """Bytes from the master in, the servos' replies out."""
        with self.lock:
            self.buf += data
            out = b""
            while True:
                i = self.buf.find(b"\xff\xff\xfd\x00")
                if i < 0:
                    del self.buf[:max(0, len(self.buf) - 3)]
                    return out
                if len(self.buf) < i + 7:
                    return out
                total = 7 + (self.buf[i + 5] | self.buf[i + 6] << 8)
                if len(self.buf) < i + total:
                    return out
                pkt = bytes(self.buf[i:i + total])
                del self.buf[:i + total]
                frames, _ = _nvcore.dxl_parse(pkt)
                for f in frames:
                    out += self._handle(f)

    def position(self, sid: int) -> int:
        return struct.unpack_from("<i", self.table[sid], ADDR_POSITION)[0]

    def torque(self, sid: int) -> int:
        return self.table[sid][ADDR_TORQUE]


def gait_image(step_us: int = 10000, lo_rad=(-0.5, -0.3), hi_rad=(0.5, 0.6)) -> bytes:
    """Two joints on servos 1 and 2: a Matsuoka pair each (tau 0.25 s, T 3 s, w 2.5, b 2.5,
    u0 1), ranges [-0.5, 0.5] and [-0.3, 0.6] rad (or lo_rad, hi_rad), gain 4; neuron 0 fed
    terminal 0 * c0."""
    n = 4
    w = [[2.5 if (i // 2 == j // 2 and i != j) else 0.0 for j in range(n)] for i in range(n)]
    return GaitImage(body_name="biped2", servo_ids=[1, 2], n_terminals=4, step_us=step_us,
                     tau_s=[0.25] * n, T_s=[3.0] * n, w=w, b=2.5, u0=1.0,
                     joint_lo_rad=list(lo_rad), joint_hi_rad=list(hi_rad), joint_gain=[4.0, 4.0],
                     consts=[0.5, -1.0, 2.0, 0.125],
                     programs=[bytes([0x01, 0x00, 0x02, 0x00, 0x12]), b"", b"", b""]).to_bytes()


def servo_map(*, stop_mode: int = 0, max_speed: float = 3.0, soft_speed: float = 2.0,
              fail_limit: int = 5, watchdog_ms: int = 1000) -> bytes:
    """The SERVO_MAP_SET payload (docs/firmware.md "Servo map"): XL330-M288 on IDs 1 and 2 at
    1 Mbps, zero 2048, ticks [1722, 2374] and [1852, 2440]: gait_image's joint limits at 4096
    ticks a turn, rounded outward (the firmware refuses a map wider than the gait)."""
    head = struct.pack("<BBBBiiHHHH", 1, 2, stop_mode, 0, round(max_speed * 65536),
                       round(soft_speed * 65536), fail_limit, watchdog_ms, 0, 0)
    joints = b"".join(struct.pack("<BbBBHhhh", sid, 1, 2, 3, 1200, 2048, lo, hi)
                      for sid, lo, hi in ((1, 1722, 2374), (2, 1852, 2440)))
    return head + joints


def telemetry_samples(payloads: list[bytes]) -> list[dict]:
    out = []
    for p in payloads:
        if not p or p[0] != TELEM_SAMPLE:
            continue
        nj = p[3]
        joints = [struct.unpack_from("<iiih", p, TELEM_HEADER + TELEM_JOINT * j) for j in range(nj)]
        out.append({"state": p[1], "reason": p[2], "ticks": struct.unpack_from("<I", p, 4)[0],
                    "goal_rad": [g / 65536 for g, _, _, _ in joints],
                    "present_rad": [q / 65536 for _, q, _, _ in joints]})
    return out


class FdPort:
    """LinkClient's port over a file descriptor (a pty master)."""

    def __init__(self, fd: int, timeout_s: float = 0.05):
        self.fd, self.timeout_s = fd, timeout_s

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:
            select.select([], [self.fd], [], 1.0)
            n = os.write(self.fd, view)
            view = view[n:]
        return len(data)

    def read(self, size: int = 1) -> bytes:
        r, _, _ = select.select([self.fd], [], [], self.timeout_s)
        if not r:
            return b""
        try:
            return os.read(self.fd, size)
        except OSError:
            return b""


class SocketPort:
    """LinkClient's port over a connected socket."""

    def __init__(self, sock: socket.socket, timeout_s: float = 0.05):
        self.sock = sock
        sock.settimeout(timeout_s)

    def write(self, data: bytes) -> int:
        self.sock.sendall(data)
        return len(data)

    def read(self, size: int = 1) -> bytes:
        try:
            return self.sock.recv(size)
        except (socket.timeout, BlockingIOError):
            return b""
