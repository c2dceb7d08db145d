"""The onboard terminal set, as the firmware computes it from servo replies (item 3).

Two stages, both vectorised over N simulations (numpy, no loop over simulations):

1. registers(sensordata) -> ServoRegisterValues: what the servos (and the IMU) would put in
   their reply, as integers: Present Position in ticks (4096 a turn; AX-12A 1024 over 300
   degrees), Present Velocity in 0.229 rpm units (AX: 0.111 rpm, bits 0-9 magnitude, bit 10 the
   clockwise sign), Present Current in mA (XL330) or Present Load in 0.1 % (XL430, AX-12A),
   and the IMU's Euler pitch and roll and gyro rates in 1/16 degree (/s) (BNO055 units).
   Quantization happens here: the servo's encoder and velocity estimate are integers.
2. q16(registers) -> (N, n) int32: the terminals in Q16.16, with the firmware's integer
   arithmetic (firmware/app/nv_servo_map.c nv_servo_decode_present, nv_servo_ticks_to_rad,
   nv_servo_velocity_to_rad_s; docs/firmware.md "Units"), so equal bit for bit
   (tests/sim/test_onboard_terminals.py checks against the C code):

       angle    = sat((direction (ticks - zero) rad_per_tick_q32 + 2^15) >> 16)
       velocity = sat((direction raw rad_s_per_unit_q32 + 2^15) >> 16)
       load     = sat((direction raw load_unit_q32 + 2^15) >> 16)           N m (ours)
       imu      = sat((raw deg16_q32 + 2^15) >> 16), deg16 = pi / 180 / 16   (ours)

Order: angles 0..J-1, velocities J..2J-1 (the firmware's), then loads 2J..3J-1 and IMU pitch,
roll, pitch rate, roll rate when declared (the firmware's too: nv_app_loop.c reads them with
hal_imu_read and converts them with nv_imu_deg16_to_q16; sim/robot/virtual_robot.py serves
registers() to the posix firmware over the clock channel); the 4 random constants are the GP's last
terminals (the VM pushes them).

Latency (BusDelay): the board acts on readings 1-2 control ticks old. BusDelay keeps a ring of
the last few register sets per simulation and returns, each tick, the set `latency[n]` ticks
old; latency is per simulation (an (N,) array), for domain randomization.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nervo.host.bodies.servo_manifest import SERVO_REGISTERS
from nervo.sim.world.servo_model import servo_type

Q16_MAX = 2 ** 31 - 1
Q16_MIN = -(2 ** 31)
# BNO055 Euler and gyro output: 1/16 degree and 1/16 degree per second (datasheet, table 3-29)
DEG16_RAD = math.pi / 180.0 / 16.0
DEG16_Q32 = int(round(DEG16_RAD * 2.0 ** 32))


def mul_q32_to_q16(a, b_q32) -> np.ndarray:
    """(a * b_q32 + 2^15) >> 16, saturated to int32, as nv_servo_map.c mul_q32_to_q16."""
    v = np.asarray(a, dtype=np.int64) * np.asarray(b_q32, dtype=np.int64) + (1 << 15)
    return np.clip(v >> 16, Q16_MIN, Q16_MAX).astype(np.int32)


def _sign_bit10(raw: np.ndarray) -> np.ndarray:
    """A signed value to the AX's 10-bit magnitude + bit 10 (clockwise = negative)."""
    mag = np.minimum(np.abs(raw), 0x3FF)
    return np.where(raw < 0, mag | 0x400, mag)


def _from_sign_bit10(v: np.ndarray) -> np.ndarray:
    """As nv_servo_decode_present: bit 10 set means negative."""
    v = np.asarray(v, dtype=np.int64)
    return np.where(v & 0x400, -(v & 0x3FF), v & 0x3FF)


@dataclass
class ServoRegisterValues:
    """Register values of one control tick, (N, J) int64 each; imu (N, 4) or None."""

    position: np.ndarray     # Present Position, ticks
    velocity: np.ndarray     # Present Velocity as on the wire (AX: sign in bit 10)
    load: np.ndarray         # Present Current / Load as on the wire (AX: sign in bit 10)
    imu: np.ndarray | None   # pitch, roll, pitch rate, roll rate in 1/16 degree (/s)

    def stacked(self) -> np.ndarray:
        parts = [self.position, self.velocity, self.load]
        if self.imu is not None:
            parts.append(self.imu)
        return np.concatenate(parts, axis=1)

    @classmethod
    def unstack(cls, a: np.ndarray, n_joints: int, imu: bool) -> "ServoRegisterValues":
        j = n_joints
        return cls(a[:, :j], a[:, j:2 * j], a[:, 2 * j:3 * j], a[:, 3 * j:3 * j + 4] if imu
                   else None)


class OnboardTerminals:
    """Sensordata rows -> onboard terminals, for one servo body (sim/world/servo_body.py)."""

    def __init__(self, body):
        man = body.manifest
        adr = body.sensor_adr
        self.names = man.terminal_names
        self.n_joints = man.n_joints
        self.load = man.onboard_load
        self.has_imu = man.imu is not None
        self._q = np.array([adr[f"{j}.q"][0] for j in man.joint_names])
        self._qd = np.array([adr[f"{j}.qdot"][0] for j in man.joint_names])
        self._f = np.array([adr[f"{j}.force"][0] for j in man.joint_names])
        if self.has_imu:
            a = adr["imu.quat"][0]
            self._quat = np.arange(a, a + 4)
            g = adr["imu.gyro"][0]
            self._gyro = np.arange(g, g + 3)
        sv = man.servos
        regs = [SERVO_REGISTERS[s.model] for s in sv]
        types = [servo_type(s.model) for s in sv]
        self.direction = np.array([s.direction for s in sv], dtype=np.int64)
        self.zero_ticks = np.array([s.zero_ticks for s in sv], dtype=np.int64)
        self.ticks_per_rad = np.array([r.ticks_per_rad for r in regs])
        self.rad_per_tick_q32 = np.array([r.rad_per_tick_q32 for r in regs], dtype=np.int64)
        self.rad_s_per_unit_q32 = np.array([r.rad_s_per_unit_q32 for r in regs], dtype=np.int64)
        self.load_unit_q32 = np.array([r.load_unit_q32 for r in regs], dtype=np.int64)
        self.ticks_per_rad_q16 = np.array([r.ticks_per_rad_q16 for r in regs], dtype=np.int64)
        self.min_ticks = np.array([s.min_ticks for s in sv], dtype=np.int64)
        self.max_ticks = np.array([s.max_ticks for s in sv], dtype=np.int64)
        self.tick_min = np.array([r.tick_min for r in regs], dtype=np.int64)
        self.tick_max = np.array([r.tick_max for r in regs], dtype=np.int64)
        self.vel_bit10 = np.array([r.velocity_sign_bit10 for r in regs])
        self.load_bit10 = np.array([r.load_sign_bit10 for r in regs])
        self.back_emf = np.array([t.back_emf_damping_nm_s for t in types])
        self._types = types
        self.vel_unit_rad_s = self.rad_s_per_unit_q32 / 2.0 ** 32
        self.load_unit_nm = self.load_unit_q32 / 2.0 ** 32
        # the register ranges: X Present Velocity is 4 bytes; AX 10 bits of magnitude
        self.vel_limit = np.where(self.vel_bit10, 0x3FF, 2 ** 31 - 1)
        self.load_limit = np.array([0x3FF if r.load_sign_bit10 else
                                    (int(round(t.stall_current_a * 1200)) if
                                     r.load_register == "current_ma" else 1000)
                                    for r, t in zip(regs, types)], dtype=np.int64)

    @property
    def n(self) -> int:
        return len(self.names)

    # ---- stage 1: the servos' registers ----
    def registers(self, sensordata, *, angle_noise_ticks=None) -> ServoRegisterValues:
        """(N, nsensordata) -> register values (quantized integers), see the module doc.

        angle_noise_ticks: optional (N, J) float added before quantizing (sensor noise)."""
        sd = np.atleast_2d(np.asarray(sensordata, dtype=np.float64))
        sd = np.where(np.isfinite(sd), sd, 0.0)
        q, qd, f = sd[:, self._q], sd[:, self._qd], sd[:, self._f]
        d = self.direction
        ticks = self.zero_ticks + d * q * self.ticks_per_rad
        if angle_noise_ticks is not None:
            ticks = ticks + angle_noise_ticks
        pos = np.clip(np.rint(ticks).astype(np.int64), self.tick_min, self.tick_max)
        vel = np.rint(d * qd / self.vel_unit_rad_s).astype(np.int64)
        vel = np.clip(vel, -self.vel_limit, self.vel_limit)
        vel = np.where(self.vel_bit10, _sign_bit10(vel), vel)
        # the motor's torque: the actuator's clipped PD part minus the back-EMF slope (the
        # joint's damping), i.e. what the current measures (sim/world/servo_model.py)
        motor = f - self.back_emf * qd
        load = np.rint(d * motor / self.load_unit_nm).astype(np.int64)
        load = np.clip(load, -self.load_limit, self.load_limit)
        load = np.where(self.load_bit10, _sign_bit10(load), load)
        imu = None
        if self.has_imu:
            w, x, y, z = (sd[:, self._quat[i]] for i in range(4))
            roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
            pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
            gx, gy = sd[:, self._gyro[0]], sd[:, self._gyro[1]]
            raw = np.stack([pitch, roll, gy, gx], axis=1) / DEG16_RAD
            imu = np.clip(np.rint(raw), -32768, 32767).astype(np.int64)
        return ServoRegisterValues(pos, vel, load, imu)

    # ---- stage 2: the firmware's conversion ----
    def q16(self, regs: ServoRegisterValues) -> np.ndarray:
        """Register values -> (N, n) int32 Q16 terminals, the firmware's arithmetic."""
        d = self.direction
        angle = mul_q32_to_q16(d * (regs.position - self.zero_ticks), self.rad_per_tick_q32)
        vel_raw = np.where(self.vel_bit10, _from_sign_bit10(regs.velocity), regs.velocity)
        vel = mul_q32_to_q16(d * vel_raw, self.rad_s_per_unit_q32)
        parts = [angle, vel]
        if self.load:
            load_raw = np.where(self.load_bit10, _from_sign_bit10(regs.load), regs.load)
            parts.append(mul_q32_to_q16(d * load_raw, self.load_unit_q32))
        if self.has_imu:
            parts.append(mul_q32_to_q16(regs.imu, DEG16_Q32))
        return np.concatenate(parts, axis=1).astype(np.int32)

    def values(self, regs: ServoRegisterValues) -> np.ndarray:
        """The terminals in SI units (float64), i.e. q16 / 65536."""
        return self.q16(regs).astype(np.float64) / 65536.0

    def goal_ticks(self, target_q16) -> np.ndarray:
        """The controller's targets (N, J) Q16 rad -> Goal Position ticks, as the firmware
        writes them: nv_servo_rad_to_ticks (round half up of angle * ticks_per_rad_q16 / 2^32,
        times direction, plus zero), then clamped to the joint's tick limits (nv_app_loop.c)."""
        a = np.asarray(target_q16, dtype=np.int64)
        t = (a * self.ticks_per_rad_q16 + (1 << 31)) >> 32
        return np.clip(self.zero_ticks + self.direction * t, self.min_ticks, self.max_ticks)

    def goal_ctrl(self, goal_ticks) -> np.ndarray:
        """Goal Position ticks (N, J) -> the goal angle the servo tracks, radians (MuJoCo ctrl)."""
        return (np.asarray(goal_ticks, dtype=np.float64) - self.zero_ticks) \
            / (self.direction * self.ticks_per_rad)


class BusDelay:
    """Per-simulation delay line of register sets: tick k sees the readings of tick k - L[n].

    Fully vectorised: a ring of (depth, N, K) int64 indexed by (head - L[n]) mod depth.
    """

    def __init__(self, terminals: OnboardTerminals, latency_ticks, max_latency: int = 3):
        lat = np.asarray(latency_ticks, dtype=np.int64).reshape(-1)
        if lat.size and (lat.min() < 0 or lat.max() > max_latency):
            raise ValueError(f"latency_ticks must be in 0..{max_latency}, got "
                             f"{lat.min()}..{lat.max()}")
        self.t = terminals
        self.latency = lat
        self.depth = max_latency + 1
        self._ring = None
        self._head = 0

    def reset(self, regs: ServoRegisterValues) -> None:
        """Fill the line with the first readings (what the board has read when it starts)."""
        a = regs.stacked()
        if a.shape[0] != self.latency.size:
            raise ValueError(f"{a.shape[0]} simulations, latency given for {self.latency.size}")
        self._ring = np.repeat(a[None], self.depth, axis=0)
        self._head = 0

    def push(self, regs: ServoRegisterValues) -> ServoRegisterValues:
        """Store this tick's readings; return the ones the board acts on this tick."""
        a = regs.stacked()
        if self._ring is None:
            self.reset(regs)
        self._head = (self._head + 1) % self.depth
        self._ring[self._head] = a
        idx = (self._head - self.latency) % self.depth
        out = self._ring[idx, np.arange(a.shape[0])]
        return ServoRegisterValues.unstack(out, self.t.n_joints, self.t.has_imu)

    def q16(self, sensordata) -> np.ndarray:
        """One control tick: read the servos from sensordata (N, nsensordata), delay, convert:
        the (N, n) int32 terminals the board acts on (as ThesisTerminals.q16 for the thesis
        bodies, with the bus's latency)."""
        return self.t.q16(self.push(self.t.registers(sensordata)))


__all__ = ["BusDelay", "DEG16_Q32", "OnboardTerminals", "ServoRegisterValues",
           "mul_q32_to_q16"]
