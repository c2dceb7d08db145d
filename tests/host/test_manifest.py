"""host/bodies/manifest.py: the shipped manifests match docs/thesis.md section 4, bad ones are
refused."""
import json
import shutil

import pytest

from nervo.host.bodies.manifest import (ManifestError, available_bodies, load_manifest,
                                 thesis_terminal_names)

# docs/thesis.md section 4: joints, neurons, terminals t = 7q + 2b + 10
THESIS = {"humanoid": (5, 10, 36), "cheetah": (6, 12, 40), "frog": (4, 8, 34),
          "luxo": (2, 4, 25), "luxo2": (2, 4, 25)}


def test_all_five_thesis_bodies_are_shipped():
    assert set(THESIS) <= set(available_bodies())


@pytest.mark.parametrize("name", sorted(THESIS))
def test_counts_match_the_thesis(name):
    m = load_manifest(name)
    joints, neurons, terminals = THESIS[name]
    assert (m.n_joints, m.n_neurons, m.n_terminals_gp) == (joints, neurons, terminals)
    q, b = len(m.feet), len(m.bodies)
    assert m.n_terminals_gp == 7 * q + 2 * b + 10
    assert len(m.terminal_names) == m.n_terminals_gp - 4
    assert m.servo_ids == tuple(range(1, joints + 1))
    assert all(lo < hi for lo, hi in zip(m.joint_lo_rad, m.joint_hi_rad))
    assert m.mjcf_path.is_file()
    assert m.terminal_set == "thesis"


def test_limits_and_fall_rules_from_the_thesis():
    h = load_manifest("humanoid")
    assert dict(zip(h.joint_names, zip(h.joint_lo_rad, h.joint_hi_rad)))["knee_l"] == (0.1, 2.5)
    assert set(h.fall_bodies) == {"thigh_l", "thigh_r", "shank_l", "shank_r"}
    assert load_manifest("cheetah").fall_bodies == ("head",)
    assert set(load_manifest("frog").fall_bodies) == {"b2", "b3", "b4"}
    assert set(load_manifest("luxo").fall_bodies) == {"b2", "b3", "b4"}
    assert load_manifest("luxo2").fall_bodies == ()
    c = load_manifest("cheetah")
    assert c.joint_lo_rad[3] == -0.7 and c.joint_hi_rad[3] == -0.2   # b4-b5


def test_terminal_order_is_the_documented_one():
    names = thesis_terminal_names(["f1", "f2"], ["a", "f1", "f2"])
    assert names[:6] == ("f1.pos_x", "f1.pos_y", "f1.pos_z", "f2.pos_x", "f2.pos_y", "f2.pos_z")
    assert names[6:12] == ("f1.vel_x", "f1.vel_y", "f1.vel_z", "f2.vel_x", "f2.vel_y", "f2.vel_z")
    assert names[12:14] == ("f1.contact", "f2.contact")
    assert names[14:17] == ("a.angle", "f1.angle", "f2.angle")
    assert names[17:20] == ("a.angvel", "f1.angvel", "f2.angvel")
    assert names[20:] == ("cog.pos_x", "cog.pos_y", "cog.pos_z", "cog.vel_x", "cog.vel_y",
                          "cog.vel_z")


def test_load_by_path_and_folder_equals_by_name():
    m = load_manifest("frog")
    assert load_manifest(m.path) == m
    assert load_manifest(m.path.parent) == m


@pytest.fixture
def frog_copy(tmp_path):
    src = load_manifest("frog").path.parent
    dst = tmp_path / "frog"
    shutil.copytree(src, dst)
    return dst / "manifest.json"


def _edit(path, fn):
    raw = json.loads(path.read_text())
    fn(raw)
    path.write_text(json.dumps(raw))


@pytest.mark.parametrize("edit, field, words", [
    (lambda r: r["joints"][2].update(lo_rad=1.5), "joints[2].lo_rad", "below hi_rad"),
    (lambda r: r["joints"][0].pop("servo_id"), "joints[0].servo_id", "missing"),
    (lambda r: r["joints"][1].update(servo_id=300), "joints[1].servo_id", "0..252"),
    (lambda r: r["joints"][1].update(gain=0), "joints[1].gain", "> 0"),
    (lambda r: r["joints"][1].update(name="b1_b2"), "joints", "repeated"),
    (lambda r: r.update(feet=["b1", "paw"]), "feet[1]", "not one of bodies"),
    (lambda r: r["fall"].update(rule="tumble"), "fall.rule", "one of"),
    (lambda r: r["fall"].update(bodies=["tail"]), "fall.bodies[0]", "not one of bodies"),
    (lambda r: r.update(terminal_set="telepathic"), "terminal_set", "one of"),
    (lambda r: r.update(format=9), "format", "not known"),
    (lambda r: r.update(mjcf="nope.xml"), "mjcf", "does not exist"),
    (lambda r: r["start_pose"]["joints_rad"].update(b1_b2=0.5), "start_pose.joints_rad.b1_b2",
     "outside"),
    (lambda r: r["start_pose"]["joints_rad"].update(knee=0.5), "start_pose.joints_rad",
     "unknown joints knee"),
    (lambda r: r["joints"][0].update(hi_rad="big"), "joints[0].hi_rad", "finite number"),
])
def test_bad_manifest_names_file_field_and_problem(frog_copy, edit, field, words):
    _edit(frog_copy, edit)
    with pytest.raises(ManifestError) as err:
        load_manifest(frog_copy)
    text = str(err.value)
    assert str(frog_copy) in text and field in text and words in text


def test_invalid_json_names_the_line(frog_copy):
    frog_copy.write_text('{\n  "format": 1,\n  "name": "frog"\n  "mjcf": "body.xml"\n}')
    with pytest.raises(ManifestError, match=r"not valid JSON.*line 4"):
        load_manifest(frog_copy)


def test_unknown_body_lists_the_known_ones():
    with pytest.raises(ManifestError, match="unknown body 'dragon'.*humanoid"):
        load_manifest("dragon")


def test_a_servo_body_manifest_loads_with_its_onboard_terminals():
    if "biped_xl330" not in available_bodies():
        pytest.skip("no servo body shipped")
    m = load_manifest("biped_xl330")
    assert m.terminal_set == "onboard"
    assert m.n_terminals_gp == len(m.terminal_names) + 4
    assert m.terminal_names != thesis_terminal_names(m.feet, m.bodies)
