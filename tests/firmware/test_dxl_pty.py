"""dynamixel_sdk over a real pty, answered by a servo whose replies the C core builds.

The SDK opens the pty's slave end as its port (docs/field_notes.md); a thread on the master end
parses what arrives with the C parser and answers with C-built status packets. This is the
path a PC takes to a real servo, minus the adapter.
"""
from __future__ import annotations

import os
import select
import threading

import dynamixel_sdk as sdk
import pytest

from nervo import _nvcore as c

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a pty")


class PtyServo(threading.Thread):
    """ID 1, model 1200 (XL330-M288), firmware 0x26; Present Position (132) = 0x00FDFFFF."""

    def __init__(self, fd: int):
        super().__init__(daemon=True)
        self.fd = fd
        self.table = bytearray(256)
        self.table[0:3] = bytes([0xB0, 0x04, 0x26])
        self.table[132:136] = (0x00FDFFFF).to_bytes(4, "little")   # FF FF FD 00: a stuffed reply
        self.seen: list[bytes] = []
        self.stop = threading.Event()

    def run(self) -> None:
        buf = b""
        while not self.stop.is_set():
            r, _, _ = select.select([self.fd], [], [], 0.02)
            if not r:
                continue
            buf += os.read(self.fd, 256)
            frames, _ = c.dxl_parse(buf)
            if not frames:
                continue
            buf = b""
            for f in frames:
                self.seen.append(bytes([f["inst"]]) + f["params"])
                p = f["params"]
                if f["inst"] == 0x01:
                    os.write(self.fd, c.dxl_status(2, 1, 0, bytes(self.table[0:3])))
                elif f["inst"] == 0x02:
                    a, n = int.from_bytes(p[0:2], "little"), int.from_bytes(p[2:4], "little")
                    os.write(self.fd, c.dxl_status(2, 1, 0, bytes(self.table[a:a + n])))
                elif f["inst"] == 0x03:
                    a = int.from_bytes(p[0:2], "little")
                    self.table[a:a + len(p) - 2] = p[2:]
                    os.write(self.fd, c.dxl_status(2, 1, 0, b""))


def test_sdk_over_a_pty_talks_to_a_c_built_servo():
    master, slave = os.openpty()
    servo = PtyServo(master)
    servo.start()
    port = sdk.PortHandler(os.ttyname(slave))
    try:
        assert port.openPort() and port.setBaudRate(1_000_000)
        ph = sdk.PacketHandler(2.0)
        model, result, error = ph.ping(port, 1)
        assert (model, result, error) == (1200, sdk.COMM_SUCCESS, 0)
        value, result, error = ph.read4ByteTxRx(port, 1, 132)
        assert (value, result, error) == (0x00FDFFFF, sdk.COMM_SUCCESS, 0)
        result, error = ph.write2ByteTxRx(port, 1, 116, 0x0123)
        assert (result, error) == (sdk.COMM_SUCCESS, 0)
        assert servo.table[116:118] == bytes([0x23, 0x01])
        # the C parser saw exactly the SDK's instructions
        assert servo.seen[0] == bytes([0x01])
        assert servo.seen[1] == bytes([0x02, 132, 0, 4, 0])
    finally:
        servo.stop.set()
        servo.join(timeout=1)
        port.closePort()
        os.close(master)
        os.close(slave)
