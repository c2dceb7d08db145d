"""`nervo sim-bus BODY`: the servos of a body on a pseudo-terminal, at real time.

Any program that opens a serial port (dynamixel_sdk, Dynamixel Wizard through a pty bridge, the
posix firmware) can open the pty's slave path, which is written to --port-file. The bus runs the
simulated clock from the wall clock (sim/bus/dxl_bus.py models the line in simulated time; here
that time is "monotonic time since start"), so a client's wall-clock timeouts see replies as a real
bus would give them, to within this process's scheduling (docs/sim_bus.md).

The host's baud is read from the pty itself: Linux keeps one termios for both ends of a pty, so
when the client sets 57600 the bus sees 57600, and a servo set to another baud does not answer.

Side channel (--control-socket F, a Unix stream socket; docs/sim_bus.md "Control socket"): one
JSON object a line, each with "v": 1, answered by one JSON line:
  {"v":1,"cmd":"fault","kind":"drop_reply"|"flip_bit"|"late_reply","id":3,"count":1,"delay_s":0.05}
  {"v":1,"cmd":"unplug","id":3}   {"v":1,"cmd":"replug","id":3}
  {"v":1,"cmd":"brownout","duration_s":0.05}
  {"v":1,"cmd":"servo","id":1,"temperature_c":90,"blocked":true,"external_load":0.5,
   "position_rad":0.1}   (sets the plant: a hot motor, a stalled horn, a hand moving the joint)
  {"v":1,"cmd":"state"}  -> {"ok":true,"t_s":...,"servos":[{"id":..,"hw_error":..,...}]}
"""
from __future__ import annotations

import json
import os
import select
import signal
import sys
import time
import tty
from pathlib import Path
from nervo.sim.bus.sim_bus import ControlChannel, line_baud, servos_for_body
from nervo.host.errors import DeviceError, InputError
from nervo.host.atomic import write_atomic
from nervo.host.cli_args import float_range, output_file, positive_int
from nervo.sim.bus.dxl_bus import DxlBus, SimClock


def run(args) -> int:
    man, servos = servos_for_body(args.body, protocol=args.protocol, model=args.model,
                                  baud=args.baud, overload_after_s=args.overload_after_s)
    protocol = servos[0].protocol if servos else (args.protocol or 2)
    for opt, path in (("--port-file", args.port_file), ("--bus-log", args.bus_log),
                      ("--control-socket", args.control_socket)):
        if path and not Path(path).resolve().parent.is_dir():
            raise InputError(f"{opt} {path}: folder {Path(path).resolve().parent} does not exist; "
                           "create it or give another path")
    try:
        log = open(args.bus_log, "w", buffering=1) if args.bus_log else None
    except OSError as exc:
        raise InputError(f"--bus-log {args.bus_log}: {exc.strerror}") from exc
    # Real time: a pty delivers a client's write as one chunk, but this process may be
    # descheduled for milliseconds, so the 1.5 ms inter-byte timeout of a real servo would drop
    # packets for no reason here; it stays in force in lockstep runs (docs/sim_bus.md).
    bus = DxlBus(servos, protocol=protocol, baud=args.baud, clock=SimClock(0), log=log,
                 inter_byte_timeout_s=0.05)
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    path = os.ttyname(slave)
    ctrl = ControlChannel(args.control_socket, bus) if args.control_socket else None
    if args.port_file:
        write_atomic(args.port_file, path + "\n")
    if args.json:
        print(json.dumps({"event": "ready", "body": man.name, "port": path,
                          "protocol": protocol, "baud": args.baud,
                          "model": servos[0].model.name if servos else None,
                          "ids": [s.id for s in servos]}), flush=True)
    else:
        print(f"sim-bus: {man.name}: {len(servos)} x {servos[0].model.name if servos else '-'} "
          f"(ids {', '.join(str(s.id) for s in servos)}), Protocol {protocol}.0 at {args.baud} "
              f"bit/s on {path}", flush=True)

    stop = []
    def on_signal(signum, frame):   # noqa: ARG001
        stop.append(signum)
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic_ns()
    try:
        while not stop:
            now = time.monotonic_ns() - t0
            bus.advance_to_ns(now)
            out = bus.host_read()
            if out:
                os.write(master, out)
            nxt = bus.next_event_ns()
            timeout = 0.01 if nxt is None else min(0.01, max(0.0, (nxt - now) * 1e-9))
            fds = [master] + (ctrl.fds() if ctrl else [])
            try:
                ready, _, _ = select.select(fds, [], [], timeout)
            except InterruptedError:
                continue
            if master in ready:
                try:
                    data = os.read(master, 4096)
                except OSError:
                    data = b""
                if data:
                    bus.advance_to_ns(max(bus.clock.now_ns, time.monotonic_ns() - t0))
                    bus.host_write(data, line_baud=line_baud(master))
            if ctrl is not None:
                ctrl.handle(ready)
    except OSError as exc:
        raise DeviceError(f"sim-bus: the pty failed: {exc}") from exc
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if ctrl is not None:
            ctrl.close()
        os.close(master)
        os.close(slave)
        if log is not None:
            bus.flush_log()
            log.close()
        if args.port_file:
            try:
                os.unlink(args.port_file)
            except OSError:
                pass
    if args.json:
        print(json.dumps({"event": "stopped", "seconds": round(bus.clock.now_s, 3),
                          "packets": bus.counters.packets, "replies": bus.counters.replies,
                          "bad_crc": bus.counters.bad_crc}), flush=True)
    else:
        print(f"sim-bus: stopped after {bus.clock.now_s:.1f} s: {bus.counters.packets} packets, "
              f"{bus.counters.replies} replies, {bus.counters.bad_crc} bad CRC", file=sys.stderr)
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sim-bus", help="run a body's simulated DYNAMIXEL servos on a pty (no hardware)",
        description="Run the servos of a body's manifest as simulated DYNAMIXEL servos on a "
                    "pseudo-terminal, at real time, until SIGINT/SIGTERM. Open the pty path "
                    "(printed, and written to --port-file) as a serial port.")
    p.add_argument("body", help="body name (bodies/NAME) or manifest path")
    p.add_argument("--baud", type=positive_int, default=1_000_000,
                   help="the servos' baud (default 1000000)")
    p.add_argument("--protocol", type=int, choices=(1, 2), default=None,
                   help="1 (AX-12A servos) or 2 (XL330-M288-T); default from the servo model")
    p.add_argument("--model", default=None,
                   help="servo model for every joint: XL330-M288-T, XL430-W250-T or AX-12A")
    p.add_argument("--port-file", default=None, type=output_file,
                   help="write the pty path to this file")
    p.add_argument("--bus-log", default=None, type=output_file,
                   help="JSON lines: every packet with its time")
    p.add_argument("--control-socket", default=None, type=output_file,
                   help="Unix socket for fault injection and state (docs/sim_bus.md)")
    p.add_argument("--overload-after-s", type=float_range(0.0, 3600.0), default=1.0,
                   help="saturated torque held this long is an overload error (default 1.0)")
    p.add_argument("--json", action="store_true",
                   help="one JSON line when the bus is ready (its pty) and one when it stops")
    p.set_defaults(func=run)
