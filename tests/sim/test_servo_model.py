"""sim/world/servo_model.py against the datasheet figures (ROBOTIS e-manual): stall torque, no-load
speed (so the step response's rise time), and the P gain's stiffness.

Each test builds one servo on a bench in MuJoCo, the way sim/world/servo_body.py builds it on a
robot (ServoActuators: a general actuator, the joint's armature, damping and friction loss).
"""
import math

import mujoco
import numpy as np
import pytest

from nervo.sim.world.servo_model import SERVO_TYPES, RPM, ServoActuators, servo_type

# datasheet: (stall torque N m, no-load speed rpm) at the rated voltage
DATASHEET = {"XL330-M288": (0.52, 103), "XL430-W250": (1.4, 57), "AX-12A": (1.5, 59)}


def bench(model: str, *, lever_m=0.0, load_kg=0.0, gravity=True, dt=0.001, d_register=None):
    """One servo turning a horn about y; optionally a massless lever with a point mass."""
    a = ServoActuators.of([model], d_registers=[d_register])
    kp, kd, tau = a.kp_nm_per_rad[0], a.kd_nm_s_per_rad[0], a.stall_torque_nm[0]
    g = "0 0 -9.81" if gravity else "0 0 0"
    load = ""
    if lever_m:
        load = (f'<geom type="capsule" fromto="0 0 0 {lever_m} 0 0" size="0.002" mass="1e-6"/>'
                f'<geom type="sphere" pos="{lever_m} 0 0" size="0.005" mass="{load_kg}"/>')
    xml = f"""
    <mujoco>
      <option timestep="{dt}" gravity="{g}" integrator="implicitfast"/>
      <worldbody>
        <body>
          <joint name="j" type="hinge" axis="0 -1 0" armature="{a.armature_kg_m2[0]}"
                 damping="{a.damping_nm_s[0]}" frictionloss="{a.frictionloss_nm[0]}"/>
          <geom type="cylinder" size="0.008 0.002" mass="0.001" contype="0" conaffinity="0"/>
          {load}
        </body>
      </worldbody>
      <actuator>
        <general joint="j" gaintype="fixed" biastype="affine" gainprm="{kp}"
                 biasprm="0 {-kp} {-kd}" forcelimited="true" forcerange="{-tau} {tau}"/>
      </actuator>
    </mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    return m, mujoco.MjData(m), a


@pytest.mark.parametrize("model", list(DATASHEET))
def test_step_response_rise_time_follows_the_no_load_speed(model):
    stall, rpm = DATASHEET[model]
    w_nl = rpm * RPM
    # P only: the datasheet's speed is the motor's; a D gain (the XL430's factory 4000) slows
    # the approach on purpose, which test_d_gain_slows_the_step checks
    m, d, a = bench(model, gravity=False, d_register=0)
    step = 1.5
    d.ctrl[0] = step
    t, q, w = [], [], []
    for _ in range(1500):
        mujoco.mj_step(m, d)
        t.append(d.time)
        q.append(d.qpos[0])
        w.append(d.qvel[0])
    t, q, w = map(np.array, (t, q, w))
    t10 = t[np.argmax(q >= 0.1 * step)]
    t90 = t[np.argmax(q >= 0.9 * step)]
    rise = t90 - t10
    # the horn can't beat the no-load speed; once moving it runs close to it (the friction
    # loss and the time to accelerate the reflected rotor inertia cost a little)
    assert w.max() <= w_nl
    assert w.max() >= 0.9 * w_nl
    floor = 0.8 * step / w_nl
    assert floor <= rise <= 1.25 * floor, (model, rise, floor)
    # and it settles on the goal within a tenth of a degree of the dead band friction allows
    assert abs(q[-1] - step) < a.frictionloss_nm[0] / a.kp_nm_per_rad[0] + math.radians(0.1)


def test_d_gain_slows_the_step():
    rise = {}
    for dreg in (0, 4000):
        m, d, _ = bench("XL430-W250", gravity=False, d_register=dreg)
        d.ctrl[0] = 1.5
        k = 0
        while d.qpos[0] < 0.9 * 1.5 and k < 3000:
            mujoco.mj_step(m, d)
            k += 1
        rise[dreg] = k
    assert rise[4000] > 1.1 * rise[0]


@pytest.mark.parametrize("model", list(DATASHEET))
def test_stall_torque_lifts_just_below_and_not_just_above_the_datasheet_figure(model):
    stall, _ = DATASHEET[model]
    lever = 0.1
    results = {}
    for frac in (0.9, 1.1):
        # a lever held horizontal, a point mass at its tip giving frac x the stall torque
        load = frac * stall / (9.81 * lever)
        m, d, a = bench(model, lever_m=lever, load_kg=load)
        d.ctrl[0] = 1.0                        # goal: lift the lever by 1 rad (saturated)
        for _ in range(1000):
            mujoco.mj_step(m, d)
        results[frac] = d.qpos[0]
        # while the error is large the duty is saturated: the actuator gives the stall torque
        if frac > 1:
            assert d.actuator_force[0] == pytest.approx(stall)
    assert results[0.9] > 0.3          # lifted
    # dropped despite full duty, until the lever's tilt lowers the load to the stall torque
    # (cos 0.43 = 1 / 1.1)
    assert results[1.1] < -0.3


def test_p_gain_maps_to_kp_through_the_pwm_scale():
    """XL330-M288, P = 400: KPP = 400 / 128 per tick on the 885 = 100 % PWM scale."""
    st = servo_type("XL330-M288")
    expect = (400 / 128) * (4096 / (2 * math.pi)) / 885 * 0.52
    assert st.kp_nm_per_rad() == pytest.approx(expect)
    assert st.kp_nm_per_rad() == pytest.approx(1.197, abs=1e-3)
    assert st.kp_nm_per_rad(800) == pytest.approx(2 * expect)
    # in simulation: a steady external torque deflects the horn by torque / kp, to within the
    # friction loss's dead band
    m, d, a = bench("XL330-M288", gravity=False)
    d.qfrc_applied[0] = 0.2
    for _ in range(2000):
        mujoco.mj_step(m, d)
    deflection = d.qpos[0]
    f = a.frictionloss_nm[0]
    assert (0.2 - f) / expect - 1e-3 <= deflection <= 0.2 / expect + 1e-3


@pytest.mark.parametrize("model", list(SERVO_TYPES))
def test_mujoco_actuator_matches_the_reference_torque_law(model):
    st = servo_type(model)
    m, d, a = bench(model, gravity=False)
    rng = np.random.default_rng(0)
    for _ in range(50):
        d.qpos[0] = rng.uniform(-1, 1)
        d.qvel[0] = rng.uniform(-12, 12)
        d.ctrl[0] = rng.uniform(-1, 1)
        mujoco.mj_forward(m, d)
        motor = d.actuator_force[0] - a.damping_nm_s[0] * d.qvel[0]
        assert motor == pytest.approx(float(st.torque(d.ctrl[0], d.qpos[0], d.qvel[0])),
                                      abs=1e-9)


def test_per_simulation_kp_scale_gives_one_row_per_simulation():
    a = ServoActuators.of(["XL330-M288"] * 3)
    gain, bias1, bias2 = a.actuator_arrays(np.array([0.8, 1.0, 1.2]))
    assert gain.shape == (3, 3)
    np.testing.assert_allclose(gain[:, 0], a.kp_nm_per_rad[0] * np.array([0.8, 1.0, 1.2]))
    np.testing.assert_allclose(bias1, -gain)
    assert np.all(bias2 == 0)          # XL330: D = 0 by default


def test_unknown_model_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match="XL330-M288"):
        servo_type("MX-28")
