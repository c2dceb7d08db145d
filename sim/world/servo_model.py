"""One model per Dynamixel servo type, shared by every servo body (item 2).

docs/servo_model.md derives every number; in short, a servo in position mode is a DC motor
behind a gearbox, driven by a PD law whose output is a PWM duty:

    duty   = clip(Kp_duty (goal - angle) - Kd_duty angular_velocity, -1, 1)
    torque = stall_torque duty - (stall_torque / no_load_speed) angular_velocity
             - friction loss sign(angular_velocity),   on a joint with reflected rotor inertia

- The X series' position loop (e-manual "Position P Gain"): KPP = register / 128 multiplies the
  position error in pulses and gives a PWM value on the Goal PWM scale, 885 = 100 % duty. So
  Kp_duty = (P / 128) (ticks per rad) / 885 per rad, and kp = stall_torque Kp_duty N m/rad
  (XL330-M288 default P = 400: 1.197 N m/rad). KPD = D / 16 acts on the error's change; we take
  it per millisecond (the 1 kHz loop), an assumption: the XL330's default D is 0.
- AX-12A (Protocol 1.0) has no P register: its torque ramps over the Compliance Slope (default
  32 ticks) outside the Compliance Margin, so Kp_duty = 1 / (slope ticks * rad per tick).
- The torque-speed line is the DC motor's: at full duty, torque falls linearly from the stall
  torque at rest to zero at the no-load speed (datasheet figures at the rated voltage).

MuJoCo implementation (why: speed). Each servo is a general actuator with gain kp and bias
(0, -kp, -kd) on the goal angle (ctrl, radians), force range +-stall torque: that is
stall_torque * clip(duty) exactly, in C, every physics step, with no Python in the loop. The
back-EMF term -(stall / no_load_speed) omega sits outside the clip, so it is the joint's damping
(integrated implicitly by implicitfast: stable at 1-2 ms steps); the friction loss is the joint's
frictionloss, the reflected rotor inertia its armature. Per-simulation kp (domain
randomization) is one column of actuator_gainprm / actuator_biasprm (actuator_arrays()).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nervo.host.servo import dxl_data
from nervo.host.bodies.servo_manifest import SERVO_REGISTERS, ServoRegisters

RPM = 2.0 * math.pi / 60.0
GOAL_PWM_FULL = 885          # X series: Goal PWM / PWM Limit 885 = 100 % duty (e-manual)


@dataclass(frozen=True)
class ServoType:
    """Datasheet figures of one servo model (ROBOTIS e-manual) and our estimates.

    Estimates (marked so in docs/servo_model.md): rotor inertia and friction loss, which the
    datasheets do not give.
    """

    name: str
    mass_kg: float
    size_m: tuple[float, float, float]    # W x H x D
    gear_ratio: float
    voltage_v: float                       # the figures below are at this voltage
    stall_torque_nm: float
    stall_current_a: float
    no_load_speed_rad_s: float
    p_gain_register: int                   # factory Position P Gain (X); AX: Compliance Slope
    d_gain_register: int                   # factory Position D Gain (X); AX: 0
    rotor_inertia_kg_m2: float             # estimate: motor rotor, before the gearbox
    frictionloss_nm: float                 # estimate: gearbox dry friction at the horn

    @property
    def registers(self) -> ServoRegisters:
        return SERVO_REGISTERS[self.name]

    @property
    def is_ax(self) -> bool:
        return self.registers.protocol == 1

    def kp_duty_per_rad(self, p_register: float | None = None) -> float:
        """Duty per radian of position error, from the P register (or AX compliance slope)."""
        p = self.p_gain_register if p_register is None else p_register
        if self.is_ax:
            return 1.0 / (p * self.registers.rad_per_tick)
        return (p / 128.0) * self.registers.ticks_per_rad / GOAL_PWM_FULL

    def kp_nm_per_rad(self, p_register: float | None = None) -> float:
        return self.stall_torque_nm * self.kp_duty_per_rad(p_register)

    def kd_nm_s_per_rad(self, d_register: float | None = None) -> float:
        """The D term's damping: KPD = D / 16 per (tick per ms) of error change, on the PWM
        scale. An assumption (docs/servo_model.md); 0 for the XL330's and AX's defaults."""
        d = self.d_gain_register if d_register is None else d_register
        if self.is_ax or d == 0:
            return 0.0
        return self.stall_torque_nm * (d / 16.0) * self.registers.ticks_per_rad / 1000.0 \
            / GOAL_PWM_FULL

    @property
    def back_emf_damping_nm_s(self) -> float:
        """Slope of the torque-speed line: stall torque / no-load speed."""
        return self.stall_torque_nm / self.no_load_speed_rad_s

    @property
    def armature_kg_m2(self) -> float:
        """Reflected rotor inertia: rotor inertia times the gear ratio squared."""
        return self.rotor_inertia_kg_m2 * self.gear_ratio ** 2

    def torque(self, goal_rad, angle_rad, velocity_rad_s, *, kp_scale=1.0,
               p_register=None, d_register=None):
        """The servo's output torque (N m) before friction, vectorised over any shape.

        The reference for the MuJoCo actuator (tests check one against the other).
        """
        kp = self.kp_duty_per_rad(p_register) * np.asarray(kp_scale)
        kd = self.kd_nm_s_per_rad(d_register) / self.stall_torque_nm
        e = np.asarray(goal_rad) - np.asarray(angle_rad)
        w = np.asarray(velocity_rad_s)
        duty = np.clip(kp * e - kd * w, -1.0, 1.0)
        return self.stall_torque_nm * duty - self.back_emf_damping_nm_s * w

    def load_register(self, motor_torque_nm, direction=1):
        """The Present Current (XL330, mA) or Present Load (XL430 0.1 %, AX 0.1 % with bit 10
        as the sign) register for a motor torque on the joint, as int64 arrays."""
        r = self.registers
        t = np.asarray(motor_torque_nm, dtype=np.float64) * np.asarray(direction)
        unit_nm = r.load_unit_q32 / 2.0 ** 32
        raw = np.rint(t / unit_nm).astype(np.int64)
        if r.load_register == "current_ma":
            limit = int(round(self.stall_current_a * 1000.0 * 1.2))
        else:
            limit = 1000 if not r.load_sign_bit10 else 1023
        raw = np.clip(raw, -limit, limit)
        if r.load_sign_bit10:
            # AX: magnitude in bits 0-9, bit 10 set for clockwise (negative)
            raw = np.where(raw < 0, (-raw) | 0x400, raw)
        return raw


def _servo_type(m: dxl_data.ModelSpec) -> ServoType:
    """Datasheets (ROBOTIS e-manual, host/servo/data/dxl_models.json): mass, W x H x D, gear ratio,
    stall torque and current, no-load speed at the nominal voltage; the factory gains are the
    control table's defaults (Position P / D Gain; AX: CW Compliance Slope). Rotor inertia and
    friction: ours, see docs/servo_model.md (small cored DC motors of this size: 0.5-1 g cm^2
    ... measured by the free-swing test there)."""
    ph = m.physics
    if m.protocol == 1:
        p_gain, d_gain = m.item("cw_compliance_slope")["default"], 0
    else:
        p_gain = m.item("position_p_gain")["default"]
        d_gain = m.item("position_d_gain")["default"]
    return ServoType(m.name, ph["mass_kg"], tuple(ph["size_m"]), ph["gear_ratio"],
                     m.nominal_voltage_dv / 10, ph["stall_torque_nm"], ph["stall_current_a"],
                     m.no_load_speed_rpm * RPM, p_gain, d_gain, ph["rotor_inertia_kg_m2"],
                     ph["frictionloss_nm"])


SERVO_TYPES = {m.name: _servo_type(m) for m in dxl_data.simulated_models()}


def servo_type(name: str) -> ServoType:
    try:
        return SERVO_TYPES[name]
    except KeyError:
        raise ValueError(f"servo model {name!r} has no physical model; known: "
                         f"{', '.join(SERVO_TYPES)} (host/servo/data/dxl_models.json)") from None


@dataclass(frozen=True)
class ServoActuators:
    """The MuJoCo parameters of a body's servos, one entry per joint (oscillator order)."""

    types: tuple[ServoType, ...]
    kp_nm_per_rad: np.ndarray        # (J,)
    kd_nm_s_per_rad: np.ndarray      # (J,)
    stall_torque_nm: np.ndarray      # (J,)
    damping_nm_s: np.ndarray         # (J,) back-EMF damping of the joint
    armature_kg_m2: np.ndarray       # (J,)
    frictionloss_nm: np.ndarray      # (J,)

    @classmethod
    def of(cls, models, p_registers=None, d_registers=None) -> "ServoActuators":
        """The servos of models (one name per joint), with factory gains unless the P / D
        registers (AX: compliance slope) are given, one per joint (None keeps the factory's)."""
        ts = tuple(servo_type(m) for m in models)
        ps = [None] * len(ts) if p_registers is None else list(p_registers)
        ds = [None] * len(ts) if d_registers is None else list(d_registers)
        return cls(ts,
                   np.array([t.kp_nm_per_rad(p) for t, p in zip(ts, ps)]),
                   np.array([t.kd_nm_s_per_rad(dd) for t, dd in zip(ts, ds)]),
                   np.array([t.stall_torque_nm for t in ts]),
                   np.array([t.back_emf_damping_nm_s for t in ts]),
                   np.array([t.armature_kg_m2 for t in ts]),
                   np.array([t.frictionloss_nm for t in ts]))

    def actuator_arrays(self, kp_scale=None):
        """gainprm[:, 0], biasprm[:, 1], biasprm[:, 2] for N simulations: kp_scale (N, J) or
        (N, 1) or None (1.0). Returns three (N, J) arrays (one row for None)."""
        s = np.ones((1, len(self.types))) if kp_scale is None else np.asarray(kp_scale, float)
        if s.ndim == 1:
            s = s[:, None]
        kp = self.kp_nm_per_rad[None, :] * s
        kd = np.broadcast_to(self.kd_nm_s_per_rad[None, :], kp.shape)
        return kp, -kp, -kd


__all__ = ["GOAL_PWM_FULL", "SERVO_TYPES", "ServoActuators", "ServoType", "servo_type"]
