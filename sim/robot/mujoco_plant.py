"""MuJoCo joints behind simulated DYNAMIXEL servos: the ServoPlant of the virtual robot.

A simulated servo (sim/bus/dxl_servo.py) asks its plant to follow a goal angle and reports back the
horn's position, velocity and load. Here the horn is a joint of a body in MuJoCo:

- The goal becomes the joint's actuator control. A servo body's actuators are the servo model
  (sim/world/servo_model.py: PD on the goal, torque clamped to the stall torque, back-EMF damping,
  friction loss and reflected inertia on the joint, built by sim/world/servo_body.py); a thesis
  body's are its PD <position> actuators (thesis eq. 1.1). Either way ctrl is the joint's goal
  angle in radians, so this module never computes a torque itself.
- Torque Enable = 0 zeroes the actuator's gain and bias: the joint goes limp (only its passive
  damping and friction remain), as a real servo whose motor driver is off.
- Angles: the servo counts its own horn angle (0 at the centre count); the joint angle is what
  the body's MJCF and the gait use. The servo map's direction and zero ticks relate the two the
  way the firmware does (docs/firmware.md "Units"):
      joint_rad = direction * (horn_rad - zero_offset_rad),
      zero_offset_rad = (zero_ticks - center_ticks) * rad_per_tick.
- Load: the actuator force over its force limit (the stall torque of a servo body), in the
  horn's sense, so |load| = 1 is a saturated motor (sim/bus/dxl_servo.py counts that toward an
  overload).

Every servo of a body shares one ServoWorld (one MjModel, one MjData). The plants never step
MuJoCo: the virtual robot (sim/robot/virtual_robot.py) steps the world once per physics step and
the bus in between, so the servos of one body see one consistent simulation.

Held start (hold_until_armed=True, the virtual robot's default): the body stays at its start
pose, physics not stepped, until every servo's torque is on, as a person holds a robot above
the floor at power-on and lets go once the firmware has armed it. Without it the limp body
sags for however long the host takes to upload a gait, which is wall-clock time on a
simulation that runs as fast as it can, so no two runs would start from the same pose.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from nervo.sim.bus.dxl_servo import PlantState


class ServoWorld:
    """One body's model and data, stepped in integer nanoseconds of simulated time.

    Args:
      model, data: the compiled body (sim/world/body.py or sim/world/servo_body.py) and its state.
      root_x_adr: qpos index of the root's x coordinate (the distance walked).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, *, root_x_adr: int,
                 hold_until_armed: bool = False) -> None:
        self.model = model
        self.data = data
        self.root_x_adr = int(root_x_adr)
        self.held = bool(hold_until_armed)
        self.release_ns: int | None = None if self.held else 0
        cog = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "cog.pos")
        self._cog_adr = int(model.sensor_adr[cog]) if cog >= 0 else None
        self.dt_ns = int(round(model.opt.timestep * 1e9))
        if self.dt_ns <= 0:
            raise ValueError(f"the model's timestep {model.opt.timestep} s must be > 0")
        self.time_ns = 0
        self.steps = 0
        self.plants: list[MujocoPlant] = []

    @property
    def root_x_m(self) -> float:
        return float(self.data.qpos[self.root_x_adr])

    @property
    def com_x_m(self) -> float:
        """x of the body's centre of mass (the "cog.pos" sensor both loaders add, as the
        evaluators measure the distance); the root's x on a model without it."""
        if self._cog_adr is None:
            return self.root_x_m
        return float(self.data.sensordata[self._cog_adr])

    def plant(self, actuator: int | str, *, direction: int = 1,
              zero_offset_rad: float = 0.0) -> "MujocoPlant":
        """The plant of the servo driving `actuator` (index or name)."""
        p = MujocoPlant(self, actuator, direction=direction, zero_offset_rad=zero_offset_rad)
        self.plants.append(p)
        return p

    def step(self) -> None:
        """One physics step (model.opt.timestep); while held (see the module doc), only the
        clock moves."""
        if self.held:
            if not self.plants or not all(p.torque_on for p in self.plants):
                self.time_ns += self.dt_ns
                return
            self.held = False
            self.release_ns = self.time_ns
        for p in self.plants:
            p._before_step()
        mujoco.mj_step(self.model, self.data)
        for p in self.plants:
            p._after_step()
        self.time_ns += self.dt_ns
        self.steps += 1

    def finite(self) -> bool:
        return bool(np.isfinite(self.data.qpos).all() and np.isfinite(self.data.qvel).all())


class MujocoPlant:
    """A servo's horn as a MuJoCo joint (the ServoPlant protocol of sim/bus/dxl_servo.py).

    Test and fault knobs, as FirstOrderPlant's (sim-bus control socket "servo" command):
    `external_load` (a steady fraction of the stall torque pushing the horn backward, which the
    servo must hold), `blocked` (the horn cannot move) and `position_rad` (set: a hand moves
    the joint there).
    """

    def __init__(self, world: ServoWorld, actuator: int | str, *, direction: int = 1,
                 zero_offset_rad: float = 0.0) -> None:
        m = world.model
        if isinstance(actuator, str):
            a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, actuator)
            if a < 0:
                raise ValueError(f"the model has no actuator named {actuator!r}")
        else:
            a = int(actuator)
            if not 0 <= a < m.nu:
                raise ValueError(f"actuator {a} is not in 0..{m.nu - 1}")
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ValueError(f"actuator {a} does not drive a joint")
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        j = int(m.actuator_trnid[a, 0])
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(f"actuator {a} drives joint {j}, which is not a hinge")
        self.world = world
        self.actuator = a
        self.joint = j
        self.qadr = int(m.jnt_qposadr[j])
        self.dadr = int(m.jnt_dofadr[j])
        self.direction = int(direction)
        self.zero_offset_rad = float(zero_offset_rad)
        self._gain = m.actuator_gainprm[a, :3].copy()
        self._bias = m.actuator_biasprm[a, :3].copy()
        if m.actuator_forcelimited[a]:
            self.force_limit = float(max(abs(m.actuator_forcerange[a, 0]),
                                         abs(m.actuator_forcerange[a, 1])))
        else:
            # no limit: the force of a half-turn error, which a position servo never reaches
            self.force_limit = float(abs(self._gain[0]) * math.pi) or 1.0
        self.external_load = 0.0
        self.blocked = False
        self._held_q: float | None = None
        # a servo powers up with its torque off (e-manual: Torque Enable's initial value 0)
        self._torque_on = True
        self._set_torque(False)

    # ---- angles ---------------------------------------------------------------------------
    def joint_rad(self, horn_rad: float) -> float:
        return self.direction * (horn_rad - self.zero_offset_rad)

    def horn_rad(self, joint_rad: float) -> float:
        return self.direction * joint_rad + self.zero_offset_rad

    @property
    def position_rad(self) -> float:
        """The horn angle (0 = the servo's centre count)."""
        return self.horn_rad(float(self.world.data.qpos[self.qadr]))

    @position_rad.setter
    def position_rad(self, horn_rad: float) -> None:
        d = self.world.data
        d.qpos[self.qadr] = self.joint_rad(float(horn_rad))
        d.qvel[self.dadr] = 0.0
        if self._held_q is not None:
            self._held_q = float(d.qpos[self.qadr])
        mujoco.mj_forward(self.world.model, d)

    @property
    def torque_on(self) -> bool:
        return self._torque_on

    # ---- ServoPlant -------------------------------------------------------------------------
    def _set_torque(self, on: bool) -> None:
        if on == self._torque_on:
            return
        m = self.world.model
        a = self.actuator
        if on:
            m.actuator_gainprm[a, :3] = self._gain
            m.actuator_biasprm[a, :3] = self._bias
        else:
            m.actuator_gainprm[a, :3] = 0.0
            m.actuator_biasprm[a, :3] = 0.0
        self._torque_on = on

    def step(self, dt_s: float, goal_rad: float, torque_on: bool,
             max_speed_rad_s: float) -> PlantState:
        """Set the actuator from the servo's registers and report the joint's present state.

        Nothing integrates here: the world steps MuJoCo. max_speed_rad_s (Profile Velocity) is
        not applied: the servo model's torque-speed line bounds the speed, and the firmware
        leaves the profile at 0 (no profile)."""
        del dt_s, max_speed_rad_s
        self._set_torque(bool(torque_on))
        d = self.world.data
        d.ctrl[self.actuator] = self.joint_rad(goal_rad)
        q = float(d.qpos[self.qadr])
        qd = float(d.qvel[self.dadr])
        load = self.direction * float(d.actuator_force[self.actuator]) / self.force_limit
        return PlantState(self.horn_rad(q), self.direction * qd, max(-1.0, min(1.0, load)))

    def _before_step(self) -> None:
        d = self.world.data
        # the servo holds external_load of its stall torque against a torque that turns the
        # horn backward (horn sense), as FirstOrderPlant's external_load
        d.qfrc_applied[self.dadr] = -self.direction * self.external_load * self.force_limit
        if self.blocked and self._held_q is None:
            self._held_q = float(d.qpos[self.qadr])
        elif not self.blocked:
            self._held_q = None

    def _after_step(self) -> None:
        if self._held_q is not None:
            d = self.world.data
            d.qpos[self.qadr] = self._held_q
            d.qvel[self.dadr] = 0.0


__all__ = ["MujocoPlant", "ServoWorld"]
