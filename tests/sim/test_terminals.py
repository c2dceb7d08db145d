"""sim/world/terminals.py: the thesis terminal vector against planar kinematics worked out by
hand."""
import math

import mujoco
import numpy as np
import pytest
from mujoco.batch import Batch

from nervo.host.fixed import to_q16
from nervo.sim.world.body import load_body
from nervo.sim.world.terminals import ThesisTerminals

# docs/thesis.md section 4, humanoid: masses (kg) and lengths (m)
M_THIGH, M_SHANK, M_FOOT = 8.40, 4.16, 1.20
L_THIGH, L_SHANK = 0.45, 0.40
FOOT_COM = (0.075, -0.04)   # bodies/humanoid/body.xml: foot capsule -0.05..0.20 at z = -0.04


def rot(a, v):
    """Rotate (x, z) by a about +y: +z tips toward +x."""
    x, z = v
    return np.array([x * math.cos(a) + z * math.sin(a), -x * math.sin(a) + z * math.cos(a)])


def humanoid_by_hand(q):
    """q: root_x, root_z, pitch, then the manifest joints. Returns dict of (x, z) and angles."""
    x, z, pitch, waist, knee_l, knee_r, ankle_l, ankle_r = q
    hip = np.array([x, z])
    out = {}
    for side, thigh_a, knee, ankle in (("l", pitch, knee_l, ankle_l),
                                       ("r", pitch + waist, knee_r, ankle_r)):
        shank_a = thigh_a + knee
        foot_a = shank_a + ankle
        knee_p = hip + rot(thigh_a, (0, -L_THIGH))
        ankle_p = knee_p + rot(shank_a, (0, -L_SHANK))
        out[f"thigh_{side}"] = (hip + rot(thigh_a, (0, -L_THIGH / 2)), thigh_a)
        out[f"shank_{side}"] = (knee_p + rot(shank_a, (0, -L_SHANK / 2)), shank_a)
        out[f"foot_{side}"] = (ankle_p + rot(foot_a, FOOT_COM), foot_a)
    mass = {"thigh": M_THIGH, "shank": M_SHANK, "foot": M_FOOT}
    total = sum(mass[k.split("_")[0]] for k in out)
    out["cog"] = (sum(mass[k.split("_")[0]] * p for k, (p, _) in out.items()) / total, None)
    return out


def hand_terminals(q, qd):
    """The 32 humanoid terminals, positions from humanoid_by_hand, velocities by central
    differences along qd (no MuJoCo), contacts given separately (set to 0 here)."""
    eps = 1e-6
    k0, kp, km = humanoid_by_hand(q), humanoid_by_hand(q + eps * qd), humanoid_by_hand(q - eps * qd)

    def vel(name):
        return (kp[name][0] - km[name][0]) / (2 * eps)

    feet = ["foot_l", "foot_r"]
    bodies = ["thigh_l", "thigh_r", "shank_l", "shank_r", "foot_l", "foot_r"]
    t = []
    for f in feet:
        t += [k0[f][0][0], 0.0, k0[f][0][1]]
    for f in feet:
        v = vel(f)
        t += [v[0], 0.0, v[1]]
    t += [0.0, 0.0]
    t += [k0[b][1] for b in bodies]
    t += [(kp[b][1] - km[b][1]) / (2 * eps) for b in bodies]
    t += [k0["cog"][0][0], 0.0, k0["cog"][0][1]]
    v = vel("cog")
    t += [v[0], 0.0, v[1]]
    return np.array(t)


POSE = np.array([0.3, 1.2, 0.2, 0.5, 1.0, 0.3, -0.4, 0.2])
RATE = np.array([0.7, -0.2, 1.5, -2.0, 0.8, 3.0, -1.0, 0.5])


def test_humanoid_terminals_equal_hand_computed_values():
    b = load_body("humanoid")
    assert b.root_qpos_adr.tolist() == [0, 1, 2]
    d = mujoco.MjData(b.model)
    d.qpos[:3] = POSE[:3]
    d.qpos[b.joint_qpos_adr] = POSE[3:]
    d.qvel[:3] = RATE[:3]
    d.qvel[b.joint_dof_adr] = RATE[3:]
    mujoco.mj_forward(b.model, d)
    terms = ThesisTerminals(b)
    assert terms.names == b.manifest.terminal_names and terms.n == 32
    got = terms.values(d.sensordata)
    want = hand_terminals(POSE, RATE)
    for name, g, w in zip(terms.names, got, want):
        assert g == pytest.approx(w, abs=1e-6), name
    # to the core's Q16.16: the same integers, give or take a rounding step
    assert np.abs(terms.q16(d.sensordata).astype(np.int64) - to_q16(want)).max() <= 1


def test_foot_contact_is_one_on_the_ground_and_zero_above_it():
    b = load_body("humanoid")
    d = b.make_data()
    terms = ThesisTerminals(b)
    contact = [terms.names.index("foot_l.contact"), terms.names.index("foot_r.contact")]
    assert terms.values(d.sensordata)[contact].tolist() == [0.0, 0.0]   # 1 mm above
    d.qpos[b.root_qpos_adr[1]] -= 0.003                                   # 2 mm into the floor
    mujoco.mj_forward(b.model, d)
    assert terms.values(d.sensordata)[contact].tolist() == [1.0, 1.0]


def test_cheetah_angles_follow_its_minus_y_hinges():
    b = load_body("cheetah")
    d = b.make_data()
    rng = np.random.default_rng(1)
    lo, hi = np.array(b.manifest.joint_lo_rad), np.array(b.manifest.joint_hi_rad)
    q = rng.uniform(lo, hi)
    d.qpos[b.joint_qpos_adr] = q
    d.qpos[2] = 0.3
    mujoco.mj_forward(b.model, d)
    terms = ThesisTerminals(b)
    v = dict(zip(terms.names, terms.values(d.sensordata)))
    # chain angles: a_1 = pitch, a_{k+1} = a_k - theta_k (hinge axis -y)
    a = [0.3]
    for th in q:
        a.append(a[-1] - th)
    for k in range(7):
        assert v[f"b{k + 1}.angle"] == pytest.approx(math.remainder(a[k], 2 * math.pi), abs=1e-9)
    assert v["head.angle"] == pytest.approx(math.remainder(a[4] - 0.9, 2 * math.pi), abs=1e-9)
    # fore foot b7's centre: 6 segments of 0.6 m then half of b7, each along its rotated +x
    p = np.array([d.qpos[0], d.qpos[1]])
    for k in range(6):
        p = p + rot(a[k], (0.6, 0.0))
    p = p + rot(a[6], (0.3, 0.0))
    assert (v["b7.pos_x"], v["b7.pos_z"]) == pytest.approx(tuple(p), abs=1e-9)


@pytest.mark.parametrize("name", ["frog", "luxo2"])
def test_a_batch_of_states_gives_the_rows_of_single_states(name):
    b = load_body(name)
    terms = ThesisTerminals(b)
    rng = np.random.default_rng(7)
    n = 4
    batch = Batch(b.model, n, nthread=1)
    batch.reset(keyframe=0)
    qpos = np.tile(b.qpos_start, (n, 1))
    qpos[:, b.joint_qpos_adr] = rng.uniform(b.manifest.joint_lo_rad, b.manifest.joint_hi_rad,
                                            (n, b.manifest.n_joints))
    batch.qpos[:] = qpos
    batch.qvel[:] = rng.normal(size=(n, b.model.nv))
    sensordata = batch.bind("sensordata")   # bound before the call that fills it
    batch.forward()
    rows = terms.values(sensordata)
    assert rows.shape == (n, terms.n)
    d = mujoco.MjData(b.model)
    for i in range(n):
        d.qpos[:] = batch.qpos[i]
        d.qvel[:] = batch.qvel[i]
        mujoco.mj_forward(b.model, d)
        np.testing.assert_array_equal(rows[i], terms.values(d.sensordata))
    assert terms.q16(sensordata).dtype == np.int32


def test_non_finite_values_become_zero_in_q16():
    b = load_body("luxo")
    terms = ThesisTerminals(b)
    sd = b.make_data().sensordata.copy()
    sd[:] = np.nan
    assert (terms.q16(sd) == 0).all()


def test_batch_step_at_velocity_stage_gives_the_new_states_terminals():
    """Batch.step(stage=mjSTAGE_VEL) leaves sensordata describing the state after the step, so
    the controller reads the terminals of the state it acts on (bit for bit as one MjData)."""
    b = load_body("cheetah")
    terms = ThesisTerminals(b)
    n = 3
    batch = Batch(b.model, n, nthread=1, persistent=True)
    batch.reset(keyframe=0)
    sensordata, ctrl = batch.bind("sensordata"), batch.bind("ctrl")
    rng = np.random.default_rng(3)
    u = rng.uniform(b.manifest.joint_lo_rad, b.manifest.joint_hi_rad, (n, b.manifest.n_joints))
    ctrl[:] = u
    for _ in range(20):
        batch.step(stage=mujoco.mjtStage.mjSTAGE_VEL)
    d = b.make_data()
    for i in range(n):
        mujoco.mj_resetDataKeyframe(b.model, d, 0)
        d.ctrl[:] = u[i]
        mujoco.mj_step(b.model, d, nstep=20)
        mujoco.mj_forward(b.model, d)
        np.testing.assert_array_equal(terms.values(sensordata[i]), terms.values(d.sensordata))
