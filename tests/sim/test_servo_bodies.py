"""The servo bodies (bodies/biped_xl330, bodies/quadruped_xl330) and their variants: they load,
stand, weigh what docs/servo_robots.md says, and take their servo parameters from the manifest."""
import json
import math
import shutil
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from nervo.host.bodies.manifest import ManifestError
from nervo.host.bodies.servo_manifest import load_servo_manifest
from nervo.sim.world.body import BodyError
from nervo.sim.world.servo_body import ServoFallRule, load_servo_body
from nervo.sim.world.servo_model import servo_type

BODIES = ["quadruped_xl330", "biped_xl330", "biped10_xl330"]
VARIANTS = ["", "xl430", "ax12a"]
# docs/servo_robots.md bill of materials, kg
BOM_KG = {
    # servos, frame, board, battery, UBEC, cables, then per leg thigh, shank, foot tip
    "quadruped_xl330": 8 * 0.018 + 0.030 + 0.015 + 0.029 + 0.008 + 0.012
    + 4 * (0.005 + 0.005 + 0.003),
    # servos, frame, board, battery, UBEC, IMU, cables, 4 brackets, 2 soles
    "biped_xl330": 6 * 0.018 + 0.018 + 0.015 + 0.029 + 0.008 + 0.003 + 0.010 + 4 * 0.005
    + 2 * 0.010,
    # servos, frame, board, battery, UBEC, IMU, cables, 2 pelvis + 4 leg brackets, 2 soles
    "biped10_xl330": 10 * 0.018 + 0.018 + 0.015 + 0.029 + 0.008 + 0.003 + 0.014
    + 2 * 0.004 + 4 * 0.005 + 2 * 0.010,
}
SERVO_KG = {"": 0.018, "xl430": 0.0572, "ax12a": 0.0546}
MODEL = {"": "XL330-M288", "xl430": "XL430-W250", "ax12a": "AX-12A"}


def _name(body, variant):
    return f"{body}:{variant}" if variant else body


@pytest.mark.parametrize("name", BODIES)
def test_body_has_a_free_root_documented_mass_and_floor_only_collisions(name):
    b = load_servo_body(name)
    m = b.model
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert b.total_mass_kg == pytest.approx(BOM_KG[name], abs=1e-9)
    assert m.nu == b.manifest.n_joints
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    body_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    for g in body_geoms:
        # own parts never collide (contype 0 against conaffinity 1), the floor always does
        assert not (m.geom_contype[g] & m.geom_conaffinity[g])
        assert m.geom_contype[floor] & m.geom_conaffinity[g]
    # one XL330 per joint: an 18 g, 20 x 34 x 26 mm housing
    for jn in b.manifest.joint_names:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"servo_{jn}")
        assert sorted(m.geom_size[g] * 2) == pytest.approx([0.020, 0.026, 0.034])
        assert m.body_mass[m.geom_bodyid[g]] >= 0.018
    # control at the board's rate, physics faster
    assert b.manifest.board.control_period_us == 10_000
    assert b.physics_steps_per_tick == 10


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("name", BODIES)
def test_body_stands_for_2_s_with_servos_holding_the_start_pose(name, variant):
    b = load_servo_body(_name(name, variant))
    m, d = b.model, b.make_data()
    fall = ServoFallRule(b)
    z0 = d.qpos[2]
    start = np.array(b.manifest.start_joints_rad)
    for tick in range(200):                       # 2 s of 10 ms control ticks
        d.ctrl[:] = start                         # the board writes the start pose as goal
        for _ in range(b.physics_steps_per_tick):
            mujoco.mj_step(m, d)
        assert not fall.fell(d.sensordata, d.qpos), (name, variant, tick)
    err = np.abs(d.qpos[b.joint_qpos_adr] - start)
    # the servos hold: the sag is load / kp, a few hundredths of a radian
    assert err.max() < 0.05, err
    assert abs(d.qpos[2] - z0) < 0.01
    assert np.hypot(d.qpos[0], d.qpos[1]) < 0.01
    assert np.all(np.abs(d.actuator_force) < b.actuators.stall_torque_nm)


@pytest.mark.parametrize("variant", ["xl430", "ax12a"])
@pytest.mark.parametrize("name", BODIES)
def test_variant_takes_servo_parameters_and_masses_from_the_manifest(name, variant):
    base = load_servo_body(name)
    b = load_servo_body(_name(name, variant))
    man = b.manifest
    st = servo_type(MODEL[variant])
    assert man.servo_models == (MODEL[variant],) * man.n_joints
    assert b.model.actuator_forcerange[:, 1] == pytest.approx(st.stall_torque_nm)
    assert b.model.actuator_gainprm[:, 0] == pytest.approx(st.kp_nm_per_rad())
    k = b.joint_dof_adr
    assert b.model.dof_armature[k] == pytest.approx(st.armature_kg_m2)
    assert b.model.dof_damping[k] == pytest.approx(st.back_emf_damping_nm_s)
    # the same MJCF file, heavier servos and the variant's battery and brackets
    assert man.mjcf_path == base.manifest.mjcf_path
    for jn in man.joint_names:
        g = mujoco.mj_name2id(b.model, mujoco.mjtObj.mjOBJ_GEOM, f"servo_{jn}")
        assert sorted(b.model.geom_size[g] * 2) == pytest.approx(sorted(st.size_m))
    over = man.geom_mass_kg
    expected = BOM_KG[name] + man.n_joints * (SERVO_KG[variant] - 0.018)
    for g, kg in over.items():
        gid = mujoco.mj_name2id(base.model, mujoco.mjtObj.mjOBJ_GEOM, g)
        expected += kg - _geom_mass(base, gid)
    assert b.total_mass_kg == pytest.approx(expected, abs=1e-6)
    # the servo map follows the model: AX-12A on protocol 1, 1024 ticks, zero at 512
    s0 = man.servos[0]
    if variant == "ax12a":
        assert (s0.protocol, s0.zero_ticks) == (1, 512)
        assert all(0 <= s.min_ticks < s.max_ticks <= 1023 for s in man.servos)
    else:
        assert (s0.protocol, s0.zero_ticks) == (2, 2048)


def _geom_mass(body, gid):
    """A geom's own mass: its body's mass minus the other geoms' (as compiled)."""
    name = mujoco.mj_id2name(body.model, mujoco.mjtObj.mjOBJ_GEOM, gid)
    el = next(g for g in ET.fromstring(body.xml).iter("geom") if g.get("name") == name)
    return float(el.get("mass"))


def test_manifest_servo_map_uses_servo_map_field_names():
    man = load_servo_manifest("quadruped_xl330")
    d = man.servo_map_dict()
    j = d["joints"][2]
    assert set(j) == {"name", "servo_id", "direction", "protocol", "model", "baud_bps",
                      "zero_ticks", "min_ticks", "max_ticks"}
    assert (j["name"], j["servo_id"], j["direction"], j["model"]) == ("hip_fr", 3, -1, 1200)
    # gait image order = oscillator order: the servo ids the gait carries
    assert man.servo_ids == tuple(range(1, 9))
    assert man.terminal_set == "onboard"
    assert man.n_terminals == 3 * 8 and man.n_terminals_gp == 3 * 8 + 4


def test_tilting_the_torso_past_the_limit_is_a_fall():
    b = load_servo_body("quadruped_xl330")
    d = b.make_data()
    fall = ServoFallRule(b)
    lim = b.manifest.tilt_max_rad
    for angle, fell in ((lim - 0.05, False), (lim + 0.05, True)):
        d.qpos[3:7] = [math.cos(angle / 2), math.sin(angle / 2), 0, 0]   # roll
        d.qpos[2] = 0.5                                                     # in the air
        mujoco.mj_forward(b.model, d)
        assert fall.fell(d.sensordata) == fell
    # the torso on the floor is a fall too (touch_any torso)
    d.qpos[3:7] = [1, 0, 0, 0]
    d.qpos[2] = 0.0
    mujoco.mj_forward(b.model, d)
    assert fall.fell(d.sensordata)


def _copy(tmp_path, name="quadruped_xl330"):
    src = load_servo_manifest(name).path.parent
    dst = tmp_path / name
    shutil.copytree(src, dst)
    return dst


def test_tick_limits_that_cut_the_joint_range_are_refused(tmp_path):
    dst = _copy(tmp_path)
    raw = json.loads((dst / "manifest.json").read_text())
    raw["joints"][0]["max_ticks"] = 2500
    (dst / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(ManifestError, match=r"joints\[0\].*cut the joint's range"):
        load_servo_manifest(dst / "manifest.json")


def test_mixed_protocols_on_one_bus_are_refused(tmp_path):
    dst = _copy(tmp_path)
    raw = json.loads((dst / "manifest.json").read_text())
    for k in ("zero_ticks", "min_ticks", "max_ticks"):
        raw["joints"][1].pop(k)
    raw["joints"][1]["model"] = "AX-12A"
    raw["joints"][1]["protocol"] = 1
    (dst / "manifest.json").write_text(json.dumps(raw))
    with pytest.raises(ManifestError, match="one protocol and baud rate"):
        load_servo_manifest(dst / "manifest.json")


def test_body_file_with_its_own_actuators_is_refused(tmp_path):
    dst = _copy(tmp_path)
    xml = (dst / "body.xml").read_text().replace(
        "</worldbody>", '</worldbody><actuator><motor joint="hip_fl"/></actuator>')
    (dst / "body.xml").write_text(xml)
    with pytest.raises(BodyError, match="loader adds the servo actuators"):
        load_servo_body(dst / "manifest.json")


def test_unknown_variant_names_the_known_ones():
    with pytest.raises(ManifestError, match="xl430, ax12a"):
        load_servo_manifest("biped_xl330", variant="mx28")


def test_servo_calibration_from_nervo_servo_calibrate_sets_zero_direction_and_limits(tmp_path):
    dst = _copy(tmp_path)
    raw = json.loads((dst / "manifest.json").read_text())
    # what host/servo/servo_tools.py calibrate writes
    raw["servo_calibration"] = {"protocol": 2, "joints": {
        "hip_fl": {"servo_id": 1, "zero_count": 2100, "zero_offset_counts": 52, "direction": -1}}}
    (dst / "manifest.json").write_text(json.dumps(raw))
    s = load_servo_manifest(dst / "manifest.json").servos[0]
    assert (s.zero_ticks, s.direction) == (2100, -1)
    # -0.5 .. 1.5 rad mirrored about 2100 at 4096 / 2 pi ticks a rad
    assert (s.min_ticks, s.max_ticks) == (math.floor(2100 - 1.5 * 4096 / (2 * math.pi)),
                                          math.ceil(2100 + 0.5 * 4096 / (2 * math.pi)))
