"""sim/world/body.py: every thesis body loads, stands and simulates; malformed bodies are
refused."""
import json
import shutil

import mujoco
import numpy as np
import pytest

from nervo.host.bodies.manifest import load_manifest
from nervo.sim.world.body import TIMESTEP_S, BodyError, load_body
from nervo.sim.world.fall import FallRule

BODIES = ["humanoid", "cheetah", "frog", "luxo", "luxo2"]
# docs/thesis.md section 4 tables: total mass (kg) of each body
MASS_KG = {"humanoid": 2 * (8.40 + 4.16 + 1.20), "cheetah": 0.06 + 0.07 + 4 * 0.15 + 0.10 + 0.10,
           "frog": 0.10 + 0.15 + 1.00 + 0.15 + 0.10, "luxo": 0.087 + 0.170 + 0.500 + 0.020,
           "luxo2": 0.087 + 0.170 + 0.500 + 0.020}


@pytest.mark.parametrize("name", BODIES)
def test_body_matches_the_thesis_table_and_the_planar_rules(name):
    b = load_body(name)
    m = b.model
    assert m.opt.timestep == TIMESTEP_S
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.body_subtreemass[1] == pytest.approx(MASS_KG[name])
    assert m.nu == b.manifest.n_joints
    # self-collision off, ground on: no body geom pair can collide, every body geom meets floor
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    body_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    for g in body_geoms:
        assert m.geom_contype[g] & m.geom_conaffinity[floor] or \
            m.geom_conaffinity[g] & m.geom_contype[floor]
        for h in body_geoms:
            assert not (m.geom_contype[g] & m.geom_conaffinity[h])
    # actuator k drives manifest joint k, inside the joint's limits
    for k, jn in enumerate(b.manifest.joint_names):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
        assert m.actuator_trnid[k, 0] == j
        assert tuple(m.actuator_ctrlrange[k]) == tuple(m.jnt_range[j])


@pytest.mark.parametrize("name", BODIES)
def test_one_second_of_zero_ctrl_stays_finite(name):
    b = load_body(name)
    d = b.make_data()
    d.ctrl[:] = 0.0
    mujoco.mj_step(b.model, d, nstep=1000)
    assert d.time == pytest.approx(1.0)
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()


@pytest.mark.parametrize("name", BODIES)
def test_holding_the_start_pose_stands_for_a_second(name):
    b = load_body(name)
    d = b.make_data()
    fall = FallRule(b)
    z0 = d.subtree_com[1, 2]
    for _ in range(1000):
        d.ctrl[:] = b.manifest.start_joints_rad
        mujoco.mj_step(b.model, d)
        assert not fall.fell(d.sensordata, d.qpos)
    # the PD gains hold the body up: the COG sags less than 10 %
    assert d.subtree_com[1, 2] > 0.9 * z0
    assert np.abs(d.qpos[b.joint_qpos_adr] - b.manifest.start_joints_rad).max() < 0.1


def test_start_pose_rests_on_the_floor():
    b = load_body("humanoid")
    d = b.make_data()
    assert d.qpos[b.root_qpos_adr[2]] == b.manifest.start_root_pitch_rad
    np.testing.assert_allclose(d.qpos[b.joint_qpos_adr], b.manifest.start_joints_rad)
    assert d.ncon == 0                         # 1 mm above the floor
    mujoco.mj_step(b.model, d, nstep=100)
    assert d.ncon > 0                          # then it lands


@pytest.fixture
def frog_copy(tmp_path):
    dst = tmp_path / "frog"
    shutil.copytree(load_manifest("frog").path.parent, dst)
    return dst


def _rewrite(folder, old, new, count=1):
    p = folder / "body.xml"
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new, count))
    return p


@pytest.mark.parametrize("old, new, element, words", [
    ('<geom name="b3" fromto="0 0 0 0.50 0 0"', '<geom name="b3" fromto="0 0 0 0.50 0 0>', None,
     "not well-formed XML"),
    ('range="-0.5 1.3"/>', 'range="-0.4 1.3"/>', "<joint name='b2_b3'>", "manifest says"),
    ('<joint name="b3_b4" range="-0.5 1.3"/>',
     '<joint name="b3_b4" axis="1 0 0" range="-0.5 1.3"/>', "<joint name='b3_b4'>",
     "hinge about the y axis"),
    ('<body name="b5" pos="0.25 0 0">', '<body name="paw" pos="0.25 0 0">', "<body>",
     "no body named b5"),
    ('<position name="b1_b2" joint="b1_b2"', '<position name="b1_b2" joint="b2_b3"',
     "<position name='b1_b2'>", "oscillator order"),
    ('<worldbody>', '<worldbody><geom name="floor2" type="plane" size="1 1 1"/>',
     "<geom name='floor2'>", "terrain"),
    ('<geom name="b4" fromto', '<geom name="b4" sizee="2" fromto', None,
     "MuJoCo rejects the file"),
    ('<worldbody>', '<include file="more.xml"/><worldbody>', "<include>", "self-contained"),
    ('<joint name="root_z" type="slide" axis="0 0 1"', '<joint name="root_z" type="slide" axis="1 0 0"',
     "<joint name='root_z'>", "planar root"),
])
def test_malformed_body_names_file_element_and_problem(frog_copy, old, new, element, words):
    path = _rewrite(frog_copy, old, new)
    with pytest.raises(BodyError) as err:
        load_body(frog_copy / "manifest.json")
    text = str(err.value)
    assert str(path) in text and words in text
    if element:
        assert element in text


def test_xml_syntax_error_gives_the_line(frog_copy):
    _rewrite(frog_copy, '<geom name="b3" fromto="0 0 0 0.50 0 0"',
             '<geom name="b3" fromto="0 0 0 0.50 0 0>')
    with pytest.raises(BodyError, match=r"body\.xml:\d+:\d+: not well-formed"):
        load_body(frog_copy / "manifest.json")


def test_mujoco_error_gives_the_element_and_line(frog_copy):
    _rewrite(frog_copy, '<geom name="b4" fromto', '<geom name="b4" sizee="2" fromto')
    with pytest.raises(BodyError, match=r"(?s)sizee.*line \d+"):
        load_body(frog_copy / "manifest.json")


def test_manifest_limits_disagreeing_with_actuator_are_refused(frog_copy):
    _rewrite(frog_copy, 'joint="b4_b5" kp="30" kv="0.6" forcerange="-8 8" ctrlrange="0.1 2.5"',
             'joint="b4_b5" kp="30" kv="0.6" forcerange="-8 8" ctrlrange="0.1 2.0"')
    with pytest.raises(BodyError, match=r"<position name='b4_b5'>.*ctrlrange"):
        load_body(frog_copy / "manifest.json")


def test_manifest_body_missing_from_the_mjcf_is_refused(frog_copy):
    m = frog_copy / "manifest.json"
    raw = json.loads(m.read_text())
    raw["bodies"].append("tail")
    m.write_text(json.dumps(raw))
    with pytest.raises(BodyError, match="no body named tail"):
        load_body(m)
