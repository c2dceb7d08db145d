"""A fake robot on a pty for the host-tool tests: `nervo upload` and `nervo robot` open its
/dev/pts/N with pyserial exactly as they open a board.

Two boards behind the pty:
  - CBoard: the firmware's own link server (nv_link_server + nv_slots over RAM, through
    nervo._nvcore), so uploads meet the real C code; robot commands answer E_COMMAND there.
  - PyBoard: a small Python robot speaking nervo.host.robot.link's codec, with a body signature,
    START/STOP/ESTOP, TELEMETRY samples in the firmware's record layout (firmware/app), and
    faults to inject (lost replies, a wrong protocol version, silence).
"""
from __future__ import annotations

import os
import select
import struct
import threading
import time
import tty
import zlib

from nervo import _nvcore
from nervo.host.robot import link
from nervo.host.fixed import to_q16
from nervo.host.gait.gait_image import GaitImage, GaitImageError


class CBoard:
    def __init__(self, storage_bytes: int = 16384):
        self.board = _nvcore.link_server_new(storage_bytes)

    def feed(self, data: bytes) -> bytes:
        return _nvcore.link_server_feed(self.board, data)

    def poll(self, now: float) -> bytes:
        return b""

    def boot_slot(self):
        return _nvcore.link_server_boot_slot(self.board)


class PyBoard:
    """Enough of the firmware's behaviour for the host tools; see the module docstring."""

    def __init__(self, *, body_hash: int = 0, n_joints: int = 0, n_terminals: int = 0,
                 version: int = link.VERSION, fw=(0, 1, 0), board: str = "fake"):
        self.version = version
        self.info = link.Info(fw_major=fw[0], fw_minor=fw[1], fw_patch=fw[2],
                              body_name_hash=body_hash, n_joints=n_joints,
                              n_terminals=n_terminals, board=board)
        self.slots = [None, None]            # (seq, bytes, bootable)
        self.decoder = link.Decoder()
        self.session_last: int | None = None
        self.session_req = b""               # command and payload of the last request
        self.last_reply = b""
        self.upload_buf: bytearray | None = None
        self.upload_len = 0
        self.upload_crc = 0
        self.drop_replies: set[tuple[int, int]] = set()   # (cmd, nth) replies to lose once
        self.seen: dict[int, int] = {}
        self.silent = False
        self.writes: list[tuple[int, int]] = []           # (offset, length) chunks written
        self.commands: list[int] = []
        self.telemetry_period_ms = 0
        self.next_telemetry = 0.0
        self.ticks = 0
        self.telem_seq = 0
        self.stop_event: bytes | None = None
        self.silent_after_chunks: int | None = None       # the cable is pulled after k chunks
        self.fail_commit: str | None = None               # COMMIT refused with this text
        self.damage_chunks: set[int] = set()              # nth chunk frames hit by line noise

    # --- replies ---
    def _frame(self, cmd: int, seq: int, payload: bytes = b"") -> bytes:
        return link.encode_frame(cmd, seq, payload, version=self.version)

    def _error(self, seq: int, req: int, code: link.Err, text: str | None = None) -> bytes:
        return self._frame(link.Cmd.ERROR, seq, link.error_payload(req, code, text))

    def preload(self, image_bytes: bytes, slot: int = 0, seq: int = 1) -> None:
        """A gait stored and running before the test, as after an earlier upload."""
        self.slots[slot] = (seq, bytes(image_bytes), True)
        g = GaitImage.from_bytes(image_bytes)
        self.info.active_slot = slot
        self.info.active_crc = zlib.crc32(image_bytes[:-4])
        self.info.body_name_hash = g.body_hash
        self.info.n_joints, self.info.n_terminals = g.n_joints, g.n_terminals

    def feed(self, data: bytes) -> bytes:
        if self.silent:
            return b""
        out = b""
        for ev in self.decoder.feed(data):
            if isinstance(ev, link.Refused):
                if ev.code == link.Err.VERSION:
                    out += self._error(ev.seq, ev.cmd, ev.code, link.version_text(ev.version))
                else:
                    out += self._error(max(ev.seq, 0), max(ev.cmd, 0), ev.code)
                continue
            out += self._request(ev)
        return out

    def _request(self, f: link.Frame) -> bytes:
        if self.version != link.VERSION:   # a firmware of another protocol version
            text = (f"host speaks link protocol {f.version}, this firmware speaks "
                    f"{self.version}: update nervo on the host")
            return self._error(f.seq, f.cmd, link.Err.VERSION, text)
        if f.cmd == link.Cmd.UPLOAD_CHUNK:
            self.chunk_frames = getattr(self, "chunk_frames", 0) + 1
            if self.chunk_frames in self.damage_chunks:   # as nv_link_rx would refuse it
                return self._error(f.seq, f.cmd, link.Err.CRC)
        if (self.silent_after_chunks is not None and f.cmd == link.Cmd.UPLOAD_CHUNK
                and len(self.writes) >= self.silent_after_chunks):
            self.silent = True
            return b""
        # the retry rule of protocol 2 (docs/host_link.md "Sequence numbers")
        req = bytes([f.cmd]) + f.payload
        in_order = f.seq == 0 or (self.session_last is not None and f.seq == self.session_last + 1)
        if f.cmd in (link.Cmd.STOP, link.Cmd.ESTOP) and not in_order:
            return self._act(f)                       # acted on whatever the number
        if f.seq != 0 and self.session_last is not None and f.seq == self.session_last:
            if req == self.session_req:
                return self.last_reply                # a retry: answer again, do not act
            return self._error(f.seq, f.cmd, link.Err.SEQUENCE, "sequence number reused")
        if in_order:
            self.session_last, self.session_req = f.seq, req
        else:
            return self._error(f.seq, f.cmd, link.Err.SEQUENCE, "sequence out of order")
        n = self.seen.get(f.cmd, 0) + 1
        self.seen[f.cmd] = n
        reply = self._act(f)
        self.last_reply = reply
        if (f.cmd, n) in self.drop_replies:
            return b""                                # lost on the line
        return reply

    def _act(self, f: link.Frame) -> bytes:
        C, E = link.Cmd, link.Err
        seq, p = f.seq, f.payload
        self.commands.append(f.cmd)
        if f.cmd == C.INFO:
            for k, s in enumerate(self.slots):
                self.info.slots[k] = (link.SlotInfo() if s is None else
                                      link.SlotInfo(True, s[0], len(s[1]), zlib.crc32(s[1][:-4]),
                                                    link.SLOT_BOOTABLE if s[2] else link.SLOT_STORED))
            self.info.boot_slot = self._boot_slot()
            return self._frame(C.INFO | link.REPLY, seq, self.info.pack())
        if f.cmd == C.UPLOAD_BEGIN:
            if self.info.run_state in (1, 2):
                return self._error(seq, f.cmd, E.BUSY)
            self.upload_len, self.upload_crc = struct.unpack("<II", p)
            self.upload_buf = bytearray()
            return self._frame(f.cmd | link.REPLY, seq, struct.pack("<HB", 64, self._idle_slot()))
        if f.cmd == C.UPLOAD_CHUNK:
            (off,) = struct.unpack_from("<I", p)
            if self.upload_buf is None:
                return self._error(seq, f.cmd, E.STATE)
            if off != len(self.upload_buf):
                return self._error(seq, f.cmd, E.OFFSET)
            self.upload_buf += p[4:]
            self.writes.append((off, len(p) - 4))
            return self._frame(f.cmd | link.REPLY, seq, struct.pack("<I", len(self.upload_buf)))
        if f.cmd == C.UPLOAD_COMMIT:
            img = bytes(self.upload_buf or b"")
            self.upload_buf = None
            if self.fail_commit:
                return self._error(seq, f.cmd, E.STORAGE, self.fail_commit)
            if zlib.crc32(img) != self.upload_crc or len(img) != self.upload_len:
                return self._error(seq, f.cmd, E.IMAGE, "image CRC-32 differs from UPLOAD_BEGIN")
            try:
                GaitImage.from_bytes(img).verify()
            except GaitImageError as exc:
                return self._error(seq, f.cmd, E.IMAGE, exc.text[:200])
            k = self._idle_slot()
            newest = max((s[0] for s in self.slots if s), default=0)
            self.slots[k] = (newest + 1, img, False)     # stored: only ACTIVATE boots it
            return self._frame(f.cmd | link.REPLY, seq, struct.pack("<BI", k, newest + 1))
        if f.cmd == C.ACTIVATE:
            k = p[0]
            if k > 1 or self.slots[k] is None:
                return self._error(seq, f.cmd, E.STATE, "no valid gait in that slot")
            g = GaitImage.from_bytes(self.slots[k][1])
            if self._boot_slot() != k:
                newest = max((s[0] for s in self.slots if s), default=0)
                self.slots[k] = (newest + 1, self.slots[k][1], True)
            self.info.active_slot = k
            self.info.active_crc = zlib.crc32(self.slots[k][1][:-4])
            self.info.body_name_hash = g.body_hash
            self.info.n_joints, self.info.n_terminals = g.n_joints, g.n_terminals
            return self._frame(f.cmd | link.REPLY, seq, bytes([k]))
        if f.cmd == C.START:
            if self.info.active_slot == 0xFF:
                return self._error(seq, f.cmd, E.STATE, "no gait loaded: upload one first")
            self.info.run_state, self.info.stop_reason = 2, 0
            return self._frame(f.cmd | link.REPLY, seq)
        if f.cmd in (C.STOP, C.ESTOP):
            self.info.run_state = 3 if f.cmd == C.STOP else 4
            self.info.stop_reason = 1 if f.cmd == C.STOP else 2
            text = b"STOP from the host" if f.cmd == C.STOP else b"ESTOP from the host"
            self.stop_event = bytes([2, self.info.run_state, self.info.stop_reason, 0xFF]) + \
                struct.pack("<I", self.ticks) + text
            return self._frame(f.cmd | link.REPLY, seq)
        if f.cmd == C.TELEMETRY:
            (self.telemetry_period_ms,) = struct.unpack("<H", p)
            self.next_telemetry = 0.0
            return self._frame(f.cmd | link.REPLY, seq)
        return self._error(seq, f.cmd, E.COMMAND)

    def _boot_slot(self) -> int:
        boot = [k for k, s in enumerate(self.slots) if s and s[2]]
        return max(boot, key=lambda k: self.slots[k][0]) if boot else 0xFF

    def _idle_slot(self) -> int:
        """Neither the running gait's slot nor the boot slot (nv_slots_upload_target)."""
        free = [k for k in (0, 1) if k not in (self._boot_slot(), self.info.active_slot)]
        free.sort(key=lambda k: (self.slots[k] is not None, self.slots[k][0] if self.slots[k] else 0))
        return free[0]

    # --- the stream ---
    def sample(self) -> bytes:
        """A TELEMETRY sample in nv_app's layout: 28-byte header, 14 bytes per joint."""
        nj = self.info.n_joints
        t = self.ticks * 0.005
        head = struct.pack("<BBBBIIHHIIHH", 1, self.info.run_state, self.info.stop_reason, nj,
                           self.ticks, self.ticks * 5000, 310, 0, 2, 1, 0, 0)
        joints = b""
        for j in range(nj):
            goal = 0.5 * ((self.ticks % 40) / 20.0 - 1.0) + 0.01 * j
            joints += struct.pack("<iiih", int(to_q16(goal)), int(to_q16(goal * 0.9)),
                                  int(to_q16(0.3 * j - t)), 12 * j - 5)
        return head + joints

    def poll(self, now: float) -> bytes:
        out = b""
        if self.stop_event is not None and self.telemetry_period_ms:
            out += self._frame(link.Cmd.TELEMETRY_DATA, self.telem_seq, self.stop_event)
            self.telem_seq += 1
            self.stop_event = None
        if self.telemetry_period_ms and now >= self.next_telemetry:
            self.next_telemetry = now + self.telemetry_period_ms / 1000.0
            self.ticks += 1
            out += self._frame(link.Cmd.TELEMETRY_DATA, self.telem_seq, self.sample())
            self.telem_seq += 1
        return out


class PtyRobot:
    """Serve a board on a pty in a thread; `path` is the port to give --port."""

    def __init__(self, board):
        self.board = board
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.received = bytearray()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def __enter__(self) -> "PtyRobot":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)
        os.close(self.master)
        os.close(self.slave)

    def _serve(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.005)
            out = b""
            if r:
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    data = b""
                self.received += data
                out += self.board.feed(data)
            out += self.board.poll(time.monotonic())
            if out:
                os.write(self.master, out)
