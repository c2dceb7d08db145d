"""`nervo bench bus BODY`: the control-loop rate the firmware reaches on the simulated bus, beside
the wire limit ("Done means"; docs/bench_bus.md).

    nervo bench bus quadruped_xl330 --json
    {"baud": 1000000, "cases": [{"servos": 8, "loop_hz": ..., "wire_limit_hz": ..., "ratio": ...},
                                {"servos": 12, ...}]}

Each case runs the posix firmware on the virtual robot (sim/robot/virtual_robot.py), in lockstep,
so the rate is ticks per *simulated* second and does not depend on this machine. The gait's control
period (step_us, the integration step h) is set to the wire cycle, floor-rounded to a
microsecond, so a tick is due as soon as the previous one ends: the loop runs as fast as the bus
lets it (every tick then counts as an overrun in the firmware's STATUS, which is expected here).

One control cycle on the wire (Protocol 2.0, DYNAMIXEL e-manual; 10 bits a byte):
- Sync Write of the goals: 14 + n (1 + goal_bytes) bytes (header 4, ID, LEN 2, INST, address 2,
  length 2, then ID + data per servo, CRC 2);
- Fast Sync Read request: 14 + n bytes (the same header, then one ID per servo, CRC 2);
- its reply: 8 + n (4 + present_bytes) bytes (header 4, ID, LEN 2, INST, then error, ID, data
  and CRC 2 per servo: the last CRC is the packet's), after one Return Delay Time: the servos
  answer as one chained packet.

With 12 servos, 4-byte goals and 4-byte present position, that is 74 + 26 + 104 B = 204 B, about
2.0 ms, about 490 Hz at 1 Mbps with return delay 0 (docs/field_notes.md). The firmware reads the
10-byte present block (load, velocity, position: address 126) for its onboard terminals, so its
cycle is longer, and that is what its wire limit is computed from. Byte stuffing (FF FF FD in the
data) would add a byte now and then; the measured bytes per cycle show it when it happens.

Servo counts: a body with that many joints runs as it is. A count above the body's adds servos
to the bus map (IDs after the body's highest), each a copy of joint k mod J (limits, zero,
direction) whose plant is a first-order horn model (sim/dxl_servo.FirstOrderPlant), not a MuJoCo
joint: servos on the same cable that the gait drives but that carry no link of the body (e.g.
a head and a tail). The bus and the firmware see 12 real servos either way.
"""
from __future__ import annotations

import math
import subprocess
import time
from dataclasses import replace
from nervo.host.errors import DeviceError
from nervo.host.gait.gait_image import GaitImage
from nervo.host.robot import link
from nervo.host.servo.servo_map import load_body as load_map_body
from nervo.sim.bus.dxl_bus import DxlBus
from nervo.sim.bus.dxl_servo import DxlServo, FirstOrderPlant
from nervo.sim.robot.virtual_robot import VirtualRobot

BITS_PER_BYTE = 10
INST_SYNC_WRITE = 0x83
INST_FAST_SYNC_READ = 0x8A
INST_SYNC_READ = 0x82
READS = {INST_FAST_SYNC_READ: "fast_sync_read", INST_SYNC_READ: "sync_read"}
# X series (firmware/app/nv_servo_map.c X_SERIES): Goal Position 4 B at 116; the present block
# read each tick is 10 B at 126 (Present Load 2, Present Velocity 4, Present Position 4)
GOAL_BYTES = 4
PRESENT_BYTES = 10
WALL_GUARD_S = 600.0


# ---- the wire arithmetic ---------------------------------------------------------------------

def sync_write_bytes(n_servos: int, data_bytes: int = GOAL_BYTES) -> int:
    """Protocol 2.0 Sync Write of `data_bytes` to each of n servos, unstuffed."""
    return 14 + n_servos * (1 + data_bytes)


def fast_sync_read_request_bytes(n_servos: int) -> int:
    """Protocol 2.0 Fast Sync Read instruction for n servos."""
    return 14 + n_servos


def fast_sync_read_reply_bytes(n_servos: int, data_bytes: int) -> int:
    """The chained Fast Sync Read status packet: never stuffed (e-manual)."""
    return 8 + n_servos * (4 + data_bytes)


def sync_read_reply_bytes(n_servos: int, data_bytes: int) -> int:
    """A plain Sync Read's replies: one status packet per servo (11 + data bytes each)."""
    return n_servos * (11 + data_bytes)


def cycle_bytes(n_servos: int, *, present_bytes: int = PRESENT_BYTES,
                goal_bytes: int = GOAL_BYTES, read: str = "fast_sync_read") -> dict:
    """The bytes of one control cycle: Sync Write, then the read's request and reply.
    read: "fast_sync_read" (what the firmware uses on Protocol 2.0) or "sync_read" (its
    fallback when a servo does not answer the Fast Sync Read probe at START)."""
    if read not in ("fast_sync_read", "sync_read"):
        raise ValueError(f"read {read!r}: give fast_sync_read or sync_read")
    sw = sync_write_bytes(n_servos, goal_bytes)
    rq = fast_sync_read_request_bytes(n_servos)   # a Sync Read request has the same layout
    rp = (fast_sync_read_reply_bytes(n_servos, present_bytes) if read == "fast_sync_read"
          else sync_read_reply_bytes(n_servos, present_bytes))
    return {"sync_write": sw, f"{read}_request": rq, f"{read}_reply": rp,
            "total": sw + rq + rp}


def wire_cycle_us(n_servos: int, baud: int, *, return_delay_us: int = 0,
                  present_bytes: int = PRESENT_BYTES, goal_bytes: int = GOAL_BYTES,
                  read: str = "fast_sync_read") -> float:
    """Time of one control cycle on the wire: the bytes at 10 bits each, plus the Return
    Delay Time once for a Fast Sync Read (one chained reply) or once per servo for a Sync Read
    (docs/field_notes.md)."""
    if baud <= 0 or n_servos < 1:
        raise ValueError(f"need baud > 0 and at least one servo, got {baud}, {n_servos}")
    b = cycle_bytes(n_servos, present_bytes=present_bytes, goal_bytes=goal_bytes,
                    read=read)["total"]
    delays = 1 if read == "fast_sync_read" else n_servos
    return b * BITS_PER_BYTE * 1e6 / baud + delays * return_delay_us


def wire_limit_hz(n_servos: int, baud: int, **kw) -> float:
    return 1e6 / wire_cycle_us(n_servos, baud, **kw)


# ---- the servo map with n servos -------------------------------------------------------------

def widen(vr, n_servos: int) -> None:
    """Give a VirtualRobot (not started) a bus of n_servos: the body's first n joints, or all of
    them plus copies on new IDs with first-order plants (module docstring). Must run before
    vr.start()."""
    smap = vr.servo_map
    nj = len(smap.joints)
    if n_servos == nj:
        return
    if n_servos < nj:
        raise ValueError(f"{vr.body_name} has {nj} servos; a case of {n_servos} would leave "
                         f"joints of the body without a servo: give at least {nj}")
    top = max(j.servo_id for j in smap.joints)
    extra = []
    for k in range(n_servos - nj):
        src = smap.joints[k % nj]
        extra.append(replace(src, servo_id=top + 1 + k, name=f"{src.name}_copy{k}"))
    smap.joints = list(smap.joints) + extra
    smap.check()
    model = vr.servos[0].model
    rd = vr.servos[0].get("return_delay_time")
    new = []
    for j in extra:
        s = DxlServo(model, j.servo_id, baud_bps=j.baud_bps, plant=FirstOrderPlant())
        s.set("return_delay_time", rd)
        new.append(s)
    vr.servos = list(vr.servos) + new
    # a new bus over all of them, on the same clock and log (nothing has run yet)
    vr.bus = DxlBus(vr.servos, protocol=vr.bus.protocol, baud=vr.bus.baud, clock=vr.bus.clock,
                    log=vr.bus.log)


def set_baud(vr, baud: int) -> None:
    """Every servo and the map at `baud` (before start)."""
    smap = vr.servo_map
    if all(j.baud_bps == baud for j in smap.joints):
        return
    smap.joints = [replace(j, baud_bps=baud) for j in smap.joints]
    smap.check()
    for s in vr.servos:
        s.set("baud_rate", s.model.baud_value(baud))   # Baud Rate register (e-manual)
    vr.bus = DxlBus(vr.servos, protocol=vr.bus.protocol, baud=baud, clock=vr.bus.clock,
                    log=vr.bus.log)


def bench_gait(body: str, smap, step_us: int) -> bytes:
    """demo_gait's oscillator network (sim/robot/virtual_robot.py) for every joint of `smap`, at
    control period step_us; joints past the body's copy its joint k mod J's range."""
    man, _ = load_map_body(body)
    nb, nj = man.n_joints, len(smap.joints)
    n = 2 * nj
    w = 2.0                     # 1 + tau/T < w < 1 + b: oscillates (docs/thesis.md section 1)
    weights = [[w if (i // 2 == j // 2 and i != j) else 0.0 for j in range(n)] for i in range(n)]
    lo = [man.joint_lo_rad[k % nb] for k in range(nj)]
    hi = [man.joint_hi_rad[k % nb] for k in range(nj)]
    return GaitImage(body_name=man.name, servo_ids=[j.servo_id for j in smap.joints],
                     n_terminals=2 * nj, step_us=step_us, tau_s=[0.1] * n, T_s=[0.5] * n,
                     w=weights, b=2.5, u0=1.0, joint_lo_rad=lo, joint_hi_rad=hi,
                     joint_gain=[1.5] * nj, consts=[0.5, -1.0, 2.0, 0.125]).to_bytes()


# ---- one case --------------------------------------------------------------------------------

class _TickRecorder:
    """Wraps a DxlBus's host side: counts the bytes the firmware puts on the bus and the bytes
    it gets back, and notes when each Fast Sync Read (or Sync Read) request starts on the wire
    (one per tick, the first thing a tick does: nv_app_loop.c read_servos) with the byte counts
    at that instant. Measuring between tick starts, not between arbitrary instants, keeps a
    window's edges from cutting a cycle in two."""

    FSR_HEAD = bytes([0xFF, 0xFF, 0xFD, 0x00, 0xFE])

    def __init__(self, bus) -> None:
        self.out = 0
        self.back = 0
        self.ticks: list[tuple[int, int, int]] = []    # (start ns, bytes out, bytes back)
        self.reads: set[int] = set()                    # the read instructions seen
        self.recording = False
        w, r = bus.host_write, bus.host_read

        def host_write(data, **kw):
            if self.recording:
                start = max(bus.clock.now_ns, bus._host_free_ns)
                bns = bus.byte_ns(kw.get("line_baud"))
                i = data.find(self.FSR_HEAD)
                while i >= 0:
                    if i + 7 < len(data) and data[i + 7] in READS:
                        self.reads.add(data[i + 7])
                        self.ticks.append((start + i * bns, self.out + i, self.back))
                    i = data.find(self.FSR_HEAD, i + 1)
            self.out += len(data)
            return w(data, **kw)

        def host_read(*a, **kw):
            got = r(*a, **kw)
            self.back += len(got)
            return got

        bus.host_write = host_write
        bus.host_read = host_read


def run_case(body: str, n_servos: int, *, baud: int, seconds: float, settle_s: float = 0.1,
             firmware: str | None = None) -> dict:
    """Run the firmware with n_servos on the bus at `baud` and measure its loop in simulated
    time over `seconds` after `settle_s` from START."""
    vr = VirtualRobot(body, firmware=firmware, speed=0.0, firmware_stderr=subprocess.DEVNULL)
    n_body = len(vr.servo_map.joints)
    set_baud(vr, baud)
    widen(vr, n_servos)
    rd_us = vr.servo_map.return_delay_us
    cycle_us = wire_cycle_us(n_servos, baud, return_delay_us=rd_us)
    # the period at the Fast Sync Read cycle: shorter than a Sync Read fallback's, so either
    # way a tick is due when the previous one ends
    step_us = max(1, math.floor(cycle_us))
    gait = bench_gait(body, vr.servo_map, step_us)
    rec = _TickRecorder(vr.bus)
    marks: list[dict] = []

    def mark(v) -> None:
        rec.recording = not marks
        by = v.bus.counters.by_inst
        marks.append({"t_ns": v.now_ns, "sw": by.get(INST_SYNC_WRITE, 0)})

    vr.start()
    vr.run_in_background()
    st = None
    try:
        ser = link.open_serial(vr.link_path)
        try:
            client = link.LinkClient(ser, timeout_s=5.0, retries=3)
            client.servo_map_set(vr.servo_map.pack())
            slot, _ = client.upload(gait)
            client.activate(slot)
            client.start()
            t0 = vr.now_ns
            vr.at(t0 + int(settle_s * 1e9), mark)
            vr.at(t0 + int((settle_s + seconds) * 1e9), mark)
            guard = time.monotonic() + WALL_GUARD_S
            while len(marks) < 2 and vr.loop_error is None:
                if time.monotonic() > guard:
                    raise DeviceError(f"bench bus: {n_servos} servos: the virtual robot reached "
                                   f"only {vr.sim_seconds:.3f} s of simulated time in "
                                   f"{WALL_GUARD_S:.0f} s wall; is the machine overloaded?")
                time.sleep(0.01)
            if vr.loop_error is None:
                st = client.status()
        finally:
            ser.close()
    finally:
        vr.stop_background(60)
        vr.close()
    if vr.loop_error is not None:
        raise DeviceError(f"bench bus: {n_servos} servos: the virtual robot stopped: "
                       f"{vr.loop_error}")
    a, b = marks
    sw = b["sw"] - a["sw"]
    if len(rec.ticks) < 2 or abs(sw - len(rec.ticks)) > 1 or len(rec.reads) != 1:
        raise DeviceError(f"bench bus: {n_servos} servos: {len(rec.ticks)} Sync Reads and "
                       f"{sw} Sync Writes in {seconds:.3f} s: the loop did not run one of each "
                       f"per tick (firmware state {st.run_state if st else '?'}, "
                       f"{st.text if st else 'no STATUS'})")
    (t_a, out_a, back_a), (t_b, out_b, back_b) = rec.ticks[0], rec.ticks[-1]
    ticks = len(rec.ticks) - 1
    dt_s = (t_b - t_a) * 1e-9
    loop_hz = ticks / dt_s
    read = READS[next(iter(rec.reads))]
    cycle_us = wire_cycle_us(n_servos, baud, return_delay_us=rd_us, read=read)
    limit = 1e6 / cycle_us
    parts = cycle_bytes(n_servos, read=read)
    return {"servos": n_servos, "loop_hz": round(loop_hz, 2), "wire_limit_hz": round(limit, 2),
            "ratio": round(loop_hz / limit, 4),
            "bytes_per_cycle": round((out_b - out_a + back_b - back_a) / ticks, 2),
            "wire_bytes_per_cycle": parts["total"], "wire_bytes": parts,
            "wire_cycle_us": round(cycle_us, 3), "step_us": step_us,
            "return_delay_us": rd_us, "present_bytes": PRESENT_BYTES, "read": read,
            "ticks": ticks, "sim_seconds": round(dt_s, 6),
            "firmware_state": st.run_state if st else None,
            "added_servos": max(0, n_servos - n_body)}


X_BAUDS = (57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000)
MAX_SERVOS = 16                 # the firmware's NV_MAX_JOINTS


__all__ = ["cycle_bytes", "fast_sync_read_reply_bytes", "fast_sync_read_request_bytes",
           "run_case", "sync_read_reply_bytes", "sync_write_bytes", "widen", "wire_cycle_us", "wire_limit_hz"]
