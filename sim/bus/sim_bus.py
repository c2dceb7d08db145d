"""The simulated DYNAMIXEL bus's pieces that `nervo sim-bus` and the virtual robot share: the
servos of a body, the line's baud, and the JSON control channel (docs/sim_bus.md).
"""
from __future__ import annotations

import json
import os
import socket
import termios
from pathlib import Path

from nervo.host.errors import InputError
from nervo.host.bodies.manifest import ManifestError, load_manifest
from nervo.sim.bus.dxl_control_table import find_model
from nervo.sim.bus.dxl_servo import DxlServo

CONTROL_VERSION = 1

DEFAULT_MODEL = {2: "XL330-M288-T", 1: "AX-12A"}

# Linux termios speed constants -> bit/s (a pty carries the client's setting)
_SPEEDS = {getattr(termios, f"B{b}"): b for b in (
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000,
    1152000, 1500000, 2000000, 2500000, 3000000, 3500000, 4000000) if hasattr(termios, f"B{b}")}


def line_baud(fd: int) -> int | None:
    """The baud the client set on the pty, or None if it is not a standard rate (the bus then
    assumes its own --baud)."""
    try:
        return _SPEEDS.get(termios.tcgetattr(fd)[5])
    except termios.error:
        return None


def servos_for_body(body: str, *, protocol: int | None = None, model: str | None = None,
                    baud: int = 1_000_000, overload_after_s: float = 1.0):
    """The servos of a body manifest: one per joint, with the manifest's servo ids.

    The model comes from --model, else the manifest's optional "servo_model" (top level, or
    per joint), else XL330-M288-T (AX-12A with --protocol 1).
    """
    try:
        man = load_manifest(body)
        raw = json.loads(Path(man.path).read_text())
    except (ManifestError, OSError, ValueError) as exc:
        raise InputError(str(exc)) from exc
    joints = raw.get("joints", [])
    servos = []
    for k, sid in enumerate(man.servo_ids):
        name = model or (joints[k].get("servo_model") if k < len(joints) else None) \
            or raw.get("servo_model") or DEFAULT_MODEL[protocol or 2]
        try:
            m = find_model(name)
        except KeyError as exc:
            raise InputError(f"{man.path}: {exc.args[0]}") from exc
        if protocol is not None and m.protocol != protocol:
            raise InputError(f"{m.name} speaks Protocol {m.protocol}.0, not {protocol}.0; pass "
                           f"--model AX-12A for 1.0 or --model XL330-M288-T for 2.0")
        try:
            servos.append(DxlServo(m, sid, baud_bps=baud, overload_after_s=overload_after_s))
        except ValueError as exc:
            raise InputError(f"--baud {baud}: {exc}") from exc
    protos = {s.protocol for s in servos}
    if len(protos) > 1:
        raise InputError(f"{man.path}: the servos mix Protocol 1.0 and 2.0; one bus runs one "
                       "protocol")
    return man, servos


class ControlChannel:
    """The fault/inspection side channel: a Unix stream socket, JSON lines."""

    def __init__(self, path: str, bus) -> None:
        self.path = path
        self.bus = bus
        if os.path.exists(path):
            os.unlink(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(path)
        self.sock.listen(4)
        self.sock.setblocking(False)
        self.clients: dict[socket.socket, bytearray] = {}

    def fds(self) -> list:
        return [self.sock, *self.clients]

    def handle(self, ready) -> None:
        if self.sock in ready:
            conn, _ = self.sock.accept()
            conn.setblocking(False)
            self.clients[conn] = bytearray()
        for conn in list(self.clients):
            if conn not in ready:
                continue
            try:
                chunk = conn.recv(4096)
            except BlockingIOError:
                continue
            if not chunk:
                conn.close()
                del self.clients[conn]
                continue
            buf = self.clients[conn]
            buf += chunk
            while b"\n" in buf:
                line, _, rest = bytes(buf).partition(b"\n")
                buf[:] = rest
                reply = self.command(line)
                try:
                    conn.sendall((json.dumps(reply) + "\n").encode())
                except OSError:
                    pass

    def command(self, line: bytes) -> dict:
        try:
            req = json.loads(line)
        except ValueError as exc:
            return {"ok": False, "error": f"not JSON: {exc}"}
        if not isinstance(req, dict) or req.get("v") != CONTROL_VERSION:
            got = req.get("v") if isinstance(req, dict) else None
            return {"ok": False, "error": f"control version {got!r} is not {CONTROL_VERSION}; "
                                          "update the client (docs/sim_bus.md)"}
        bus = self.bus
        cmd = req.get("cmd")
        try:
            if cmd == "fault":
                bus.inject(req["kind"], req.get("id"), count=int(req.get("count", 1)),
                           delay_s=float(req.get("delay_s", 0.05)),
                           byte_index=req.get("byte_index"), bit=int(req.get("bit", 0)))
            elif cmd == "unplug":
                bus.unplug(int(req["id"]))
            elif cmd == "replug":
                bus.replug(int(req["id"]))
            elif cmd == "brownout":
                bus.brownout(float(req.get("duration_s", 0.05)))
            elif cmd == "servo":
                s = next((x for x in bus.servos if x.id == int(req["id"])), None)
                if s is None:
                    return {"ok": False, "error": f"no servo with id {req['id']}"}
                if "temperature_c" in req:
                    s.temperature_c = float(req["temperature_c"])
                for key in ("blocked", "external_load", "position_rad"):
                    if key in req:
                        setattr(s.plant, key, req[key])
            elif cmd == "state":
                return {"ok": True, "t_s": bus.clock.now_s, "servos": [
                    {"id": s.id, "model": s.model.name, "hw_error": s.hw_error,
                     "torque_on": s.torque_on, "temperature_c": round(s.temperature_c, 2),
                     "present_position": s.get("present_position"), "baud": s.baud_bps}
                    for s in bus.servos]}
            else:
                return {"ok": False, "error": f"unknown cmd {cmd!r}"}
        except (KeyError, ValueError, TypeError) as exc:
            return {"ok": False, "error": f"{cmd}: {exc}"}
        return {"ok": True}

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.sock.close()
        try:
            os.unlink(self.path)
        except OSError:
            pass
