"""sim/robot/mujoco_plant.py: a DYNAMIXEL servo's horn as a MuJoCo joint, on a tiny inline
model."""
from __future__ import annotations

import math

import mujoco
import pytest

from nervo.sim.bus.dxl_control_table import XL330_M288
from nervo.sim.bus.dxl_servo import DxlServo
from nervo.sim.robot.mujoco_plant import MujocoPlant, ServoWorld

# one arm on a hinge, no gravity, a PD position actuator with a force limit
MJCF = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.001" gravity="0 0 0" integrator="implicitfast"/>
  <worldbody>
    <body name="arm">
      <joint name="j" type="hinge" axis="0 1 0" range="-2 2" damping="0.01"/>
      <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.01" mass="0.05"/>
    </body>
  </worldbody>
  <actuator>
    <position name="j" joint="j" kp="2" kv="0.02" forcelimited="true" forcerange="-0.5 0.5"
              ctrllimited="true" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
"""
TICKS_PER_RAD = 4096 / (2 * math.pi)


def world() -> ServoWorld:
    m = mujoco.MjModel.from_xml_string(MJCF)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return ServoWorld(m, d, root_x_adr=0)


def run(w: ServoWorld, servo: DxlServo, seconds: float) -> None:
    for _ in range(int(round(seconds / (w.dt_ns * 1e-9)))):
        servo.step(w.dt_ns * 1e-9)
        w.step()


def test_mirrored_servo_with_an_offset_reports_the_joint_angle_as_the_firmware_reads_it():
    w = world()
    zero_ticks = 2148
    plant = w.plant(0, direction=-1, zero_offset_rad=(zero_ticks - 2048) / TICKS_PER_RAD)
    w.data.qpos[0] = 0.3
    servo = DxlServo(XL330_M288, 1, plant=plant)
    servo.step(0.0)
    ticks = servo.get("present_position")
    # the firmware: angle = direction * (ticks - zero) * rad_per_tick (docs/firmware.md)
    assert -1 * (ticks - zero_ticks) / TICKS_PER_RAD == pytest.approx(0.3, abs=1 / TICKS_PER_RAD)
    assert plant.position_rad == pytest.approx(-0.3 + 100 / TICKS_PER_RAD)


def test_goal_drives_the_joint_only_while_torque_is_on():
    w = world()
    plant = w.plant("j", direction=-1)
    servo = DxlServo(XL330_M288, 1, plant=plant)
    goal_joint_rad = 0.5
    goal_ticks = 2048 + round(-1 * goal_joint_rad * TICKS_PER_RAD)
    assert servo.write(116, goal_ticks.to_bytes(4, "little")) == 0
    run(w, servo, 0.5)
    assert abs(w.data.qpos[0]) < 1e-6                 # powered up limp: no force
    assert w.data.actuator_force[0] == 0.0
    assert servo.write(64, b"\x01") == 0             # Torque Enable
    run(w, servo, 1.0)
    assert w.data.ctrl[0] == pytest.approx(goal_joint_rad, abs=1 / TICKS_PER_RAD)
    assert w.data.qpos[0] == pytest.approx(goal_joint_rad, abs=0.02)
    assert abs(servo.get("present_position") - goal_ticks) <= 15
    assert servo.write(64, b"\x00") == 0
    servo.step(0.001)
    w.step()
    assert w.data.actuator_force[0] == 0.0 and not plant.torque_on


def test_a_held_world_waits_for_every_servos_torque_then_lets_go():
    """hold_until_armed (the virtual robot's held start): no physics until every servo is
    armed, however long that takes; then the body moves from exactly where it was held."""
    m = mujoco.MjModel.from_xml_string(MJCF.replace('gravity="0 0 0"', 'gravity="0 0 -9.81"'))
    m.opt.gravity[:] = (0.0, 0.0, -9.81)
    d = mujoco.MjData(m)
    d.qpos[0] = 0.4
    mujoco.mj_forward(m, d)
    w = ServoWorld(m, d, root_x_adr=0, hold_until_armed=True)
    a = DxlServo(XL330_M288, 1, plant=w.plant(0))
    assert w.held and w.release_ns is None
    run(w, a, 0.3)                                   # limp, but held: the arm does not fall
    assert d.qpos[0] == 0.4 and w.steps == 0 and w.time_ns == 300_000_000
    assert a.write(116, (2048 + round(0.4 * TICKS_PER_RAD)).to_bytes(4, "little")) == 0
    assert a.write(64, b"\x01") == 0
    run(w, a, 0.2)
    assert not w.held and w.release_ns == 300_000_000 and w.steps == 200
    assert d.qpos[0] == pytest.approx(0.4, abs=0.05)   # armed where it was held: it holds
    # without the hold the same limp arm falls under gravity at once
    d2 = mujoco.MjData(m)
    d2.qpos[0] = 0.4
    mujoco.mj_forward(m, d2)
    w2 = ServoWorld(m, d2, root_x_adr=0)
    b = DxlServo(XL330_M288, 1, plant=w2.plant(0))
    run(w2, b, 0.3)
    assert w2.release_ns == 0 and abs(d2.qpos[0] - 0.4) > 0.1


def test_a_blocked_horn_saturates_and_the_servo_overloads():
    w = world()
    plant = w.plant(0)
    servo = DxlServo(XL330_M288, 1, plant=plant, overload_after_s=0.1)
    plant.blocked = True
    servo.write(64, b"\x01")
    servo.write(116, (2048 + 1000).to_bytes(4, "little"))   # 1.5 rad ahead: kp * e > limit
    run(w, servo, 0.05)
    state = plant.step(0.0, servo.goal_rad(), True, 10.0)
    assert state.load == pytest.approx(1.0) and w.data.qpos[0] == 0.0
    run(w, servo, 0.1)
    assert servo.hw_error and not servo.torque_on            # overload shutdown (e-manual)


def test_external_load_is_held_against_in_the_horns_sense():
    w = world()
    plant = w.plant(0, direction=-1)
    servo = DxlServo(XL330_M288, 1, plant=plant)
    servo.write(64, b"\x01")
    plant.external_load = 0.5
    run(w, servo, 2.0)
    state = plant.step(0.0, servo.goal_rad(), True, 10.0)
    # at rest the actuator pushes back with half its force limit, in the horn's sense
    assert state.load == pytest.approx(0.5, abs=0.02)


def test_bad_arguments_are_refused():
    w = world()
    with pytest.raises(ValueError, match="no actuator named"):
        MujocoPlant(w, "nope")
    with pytest.raises(ValueError, match="direction"):
        MujocoPlant(w, 0, direction=2)
