"""The firmware's telemetry stream: records parsed, streamed from a robot, plotted.

Telemetry records (TELEMETRY_DATA payloads, firmware/app/nv_app_loop.c), little-endian:
    sample (byte 0 = 1): state u8, stop reason u8, joints u8, ticks u32, tick start us u32,
        tick us u16, overruns u16, bus timeouts u32, corrupt replies u32, alerts u16,
        status errors u16 (28 bytes), then per joint: goal rad Q16 i32, present rad Q16 i32,
        oscillator output Q16 i32, load raw i16 (14 bytes).
    stop (byte 0 = 2): state u8, reason u8, servo ID u8 (0xFF: none), ticks u32, text.
`nervo robot telemetry` (host/robot/robot_cli.py) and the dashboard (host/dashboard.py) read it.
"""
from __future__ import annotations

import struct
import time
from pathlib import Path

from nervo.host.robot import link, robot_port
from nervo.host.fixed import from_q16
from nervo.host.atomic import atomic_path

TELEM_SAMPLE = 1
TELEM_STOP = 2
TELEM_IMU = 3
SAMPLE_HEADER = struct.Struct("<BBBBIIHHIIHH")   # 28 bytes
SAMPLE_JOINT = struct.Struct("<iiih")             # 14 bytes
STOP_HEADER = struct.Struct("<BBBBI")             # 8 bytes
IMU_RECORD = struct.Struct("<BBxxIhhhhIH")        # 22 bytes (docs/firmware.md "Telemetry")
DEG16 = 16.0                                      # BNO055 units: 1/16 degree (per second)


def state_name(s: int) -> str:
    states = link.Info.RUN_STATES
    return states[s] if s < len(states) else f"state {s}"


def parse_telemetry(p: bytes) -> dict:
    """One TELEMETRY_DATA payload as a dict; ValueError if it is not a record this nervo reads."""
    if not p:
        raise ValueError("empty telemetry record")
    if p[0] == TELEM_SAMPLE:
        if len(p) < SAMPLE_HEADER.size:
            raise ValueError(f"telemetry sample of {len(p)} bytes, shorter than its header")
        (_, state, reason, nj, ticks, t_us, tick_us, overruns, timeouts, corrupt, alerts,
         status_errors) = SAMPLE_HEADER.unpack_from(p)
        if len(p) != SAMPLE_HEADER.size + nj * SAMPLE_JOINT.size:
            raise ValueError(f"telemetry sample of {len(p)} bytes for {nj} joints, expected "
                             f"{SAMPLE_HEADER.size + nj * SAMPLE_JOINT.size}")
        joints = [SAMPLE_JOINT.unpack_from(p, SAMPLE_HEADER.size + j * SAMPLE_JOINT.size)
                  for j in range(nj)]
        return {
            "kind": "sample", "tick": ticks, "time_us": t_us, "state": state_name(state),
            "stop_reason": robot_port.STOP_REASONS.get(reason, f"reason {reason}"),
            "tick_us": tick_us, "overruns": overruns,
            "bus": {"timeouts": timeouts, "corrupt": corrupt, "alerts": alerts,
                    "status_errors": status_errors},
            "goal_rad": [round(from_q16(g), 5) for g, _, _, _ in joints],
            "present_rad": [round(from_q16(x), 5) for _, x, _, _ in joints],
            "osc": [round(from_q16(o), 5) for _, _, o, _ in joints],
            "load_raw": [ld for _, _, _, ld in joints],
        }
    if p[0] == TELEM_STOP:
        if len(p) < STOP_HEADER.size:
            raise ValueError(f"telemetry stop record of {len(p)} bytes, shorter than 8")
        _, state, reason, servo, ticks = STOP_HEADER.unpack_from(p)
        return {"kind": "stop", "tick": ticks, "state": state_name(state),
                "stop_reason": robot_port.STOP_REASONS.get(reason, f"reason {reason}"),
                "servo_id": None if servo == 0xFF else servo,
                "text": p[STOP_HEADER.size:].decode("ascii", "replace")}
    if p[0] == TELEM_IMU:
        if len(p) != IMU_RECORD.size:
            raise ValueError(f"telemetry IMU record of {len(p)} bytes, expected {IMU_RECORD.size}")
        _, state, ticks, pitch, roll, pitch_rate, roll_rate, fails, fail_run = \
            IMU_RECORD.unpack(p)
        return {"kind": "imu", "tick": ticks, "state": state_name(state),
                "pitch_deg": pitch / DEG16, "roll_deg": roll / DEG16,
                "pitch_rate_dps": pitch_rate / DEG16, "roll_rate_dps": roll_rate / DEG16,
                "raw_deg16": [pitch, roll, pitch_rate, roll_rate],
                "imu_fails": fails, "imu_fails_in_a_row": fail_run}
    raise ValueError(f"unknown telemetry record kind {p[0]}")


def plot_telemetry(records: list[dict], path: str) -> None:
    """Goal (solid) and present (dashed) positions per joint, and the oscillator outputs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = [r for r in records if r["kind"] == "sample" and r["goal_rad"]]
    if not samples:
        raise ValueError("no telemetry samples with joints to plot")
    t0 = samples[0]["time_us"]
    t = [((r["time_us"] - t0) & 0xFFFFFFFF) / 1e6 for r in samples]
    nj = len(samples[0]["goal_rad"])
    # an IMU record follows its sample: put it at that sample's time
    time_of_tick = {r["tick"]: tt for r, tt in zip(samples, t)}
    imu = [(time_of_tick[r["tick"]], r) for r in records
           if r["kind"] == "imu" and r["tick"] in time_of_tick]
    if imu:
        fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        ti = [x for x, _ in imu]
        ax3.plot(ti, [r["pitch_deg"] for _, r in imu], label="pitch")
        ax3.plot(ti, [r["roll_deg"] for _, r in imu], label="roll")
        ax3.set_ylabel("IMU (deg)")
        ax3.legend(loc="upper right", fontsize="small")
    else:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for j in range(nj):
        color = f"C{j % 10}"
        ax1.plot(t, [r["goal_rad"][j] for r in samples], color=color, label=f"joint {j}")
        ax1.plot(t, [r["present_rad"][j] for r in samples], color=color, linestyle="--")
        ax2.plot(t, [r["osc"][j] for r in samples], color=color)
    ax1.set_ylabel("position (rad)\ngoal solid, present dashed")
    ax1.legend(loc="upper right", fontsize="small", ncol=min(nj, 4))
    ax2.set_ylabel("oscillator output\ny_ext - y_flex")
    (ax3 if imu else ax2).set_xlabel("time (s)")
    for r in records:
        if r["kind"] == "stop":
            ax1.set_title(f"stopped at tick {r['tick']}: {r['text'] or r['stop_reason']}")
    fig.tight_layout()

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format=Path(path).suffix[1:].lower() or "png")
    finally:
        plt.close(fig)


def stream_telemetry(robot: robot_port.Robot, *, seconds: float, period_ms: int,
                     emit, clock=time.monotonic) -> list[dict]:
    """Start the stream, hand each record to emit(rec) for `seconds`, stop the stream."""
    client = robot.client
    client.set_telemetry(period_ms)
    records: list[dict] = []
    bad = 0

    def take(payload: bytes) -> None:
        nonlocal bad
        try:
            rec = parse_telemetry(payload)
        except ValueError as exc:
            bad += 1
            if bad == 1:
                robot_port.warn(f"telemetry record skipped: {exc}")
            return
        records.append(rec)
        emit(rec)

    for p in client.telemetry:      # records that came with the reply
        take(p)
    client.telemetry.clear()
    end = clock() + seconds
    try:
        while clock() < end:
            for ev in client.read_frames():
                if isinstance(ev, link.Frame) and ev.cmd == link.Cmd.TELEMETRY_DATA:
                    take(ev.payload)
    except KeyboardInterrupt:
        pass
    finally:
        try:
            client.set_telemetry(0)
        except (link.LinkTimeout, link.RemoteError, link.PortError):
            robot_port.warn("could not stop the telemetry stream; it stops when the board resets")
    for p in client.telemetry:      # records that arrived while the stream was stopped
        take(p)
    client.telemetry.clear()
    return records
