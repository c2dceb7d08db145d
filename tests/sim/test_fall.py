"""sim/world/fall.py: the thesis 5.1 fall rule of each body, on posed bodies."""
import math

import mujoco
import numpy as np
import pytest

from nervo.sim.world.body import geom_bounds, load_body
from nervo.sim.world.fall import FallRule

BODIES = ["humanoid", "cheetah", "frog", "luxo", "luxo2"]


def _pose(b, pitch, sink_m=0.002, body_name=None):
    """The start joints at root pitch `pitch`, lowered until the lowest geom (of body_name, if
    given) is sink_m deep."""
    d = b.make_data()
    d.qpos[b.root_qpos_adr[2]] = pitch
    d.qpos[b.root_qpos_adr[1]] = 0.0
    mujoco.mj_kinematics(b.model, d)
    bid = None if body_name is None else \
        mujoco.mj_name2id(b.model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    body_geoms = [g for g in range(b.model.ngeom) if b.model.geom_bodyid[g] != 0
                  and (bid is None or b.model.geom_bodyid[g] == bid)]
    low = geom_bounds(b.model, d, body_geoms)[:, 0].min()
    d.qpos[b.root_qpos_adr[1]] = -low - sink_m
    mujoco.mj_forward(b.model, d)
    return d


def _lowest_pitch(b, body_name):
    """The root pitch at which body_name comes nearest to being the lowest part, by a sweep."""
    bid = mujoco.mj_name2id(b.model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    best = None
    for pitch in np.linspace(-math.pi, math.pi, 73):
        d = _pose(b, pitch)
        low = geom_bounds(b.model, d)
        mine = min(low[g, 0] for g in range(b.model.ngeom) if b.model.geom_bodyid[g] == bid)
        others = min([low[g, 0] for g in range(b.model.ngeom)
                      if b.model.geom_bodyid[g] not in (0, bid)])
        if best is None or others - mine > best[0]:
            best = (others - mine, pitch)
    return best[1]


@pytest.mark.parametrize("name", BODIES)
def test_standing_on_its_feet_is_not_a_fall(name):
    b = load_body(name)
    d = _pose(b, b.manifest.start_root_pitch_rad)
    feet_touching = [d.sensordata[b.sensor_adr[f"{f}.touch"][0]] > 0 for f in b.manifest.feet]
    assert any(feet_touching)
    assert FallRule(b).fell(d.sensordata, d.qpos) is False


@pytest.mark.parametrize("name", BODIES)
def test_each_fall_body_on_the_ground_is_a_fall(name):
    b = load_body(name)
    rule = FallRule(b)
    for body_name in b.manifest.fall_bodies:
        d = _pose(b, _lowest_pitch(b, body_name), body_name=body_name)
        assert d.sensordata[b.sensor_adr[f"{body_name}.touch"][0]] > 0
        assert rule.fell(d.sensordata) is True, body_name


def test_lying_on_its_back_the_humanoid_falls_but_luxo2_never_does():
    h = load_body("humanoid")
    d = _pose(h, -math.pi / 2, body_name="thigh_l")   # on its back, heels and thighs down
    assert FallRule(h).fell(d.sensordata) is True
    lamp = load_body("luxo2")
    d = _pose(lamp, _lowest_pitch(lamp, "b3"), body_name="b3")   # the lamp lying down
    touching = [n for n in lamp.manifest.bodies
                if d.sensordata[lamp.sensor_adr[f"{n}.touch"][0]] > 0]
    assert set(touching) - {"b1"}       # something but the base touches ...
    assert FallRule(lamp).fell(d.sensordata) is False   # ... and it has not fallen


def test_cheetah_falls_only_by_its_head():
    b = load_body("cheetah")
    d = _pose(b, _lowest_pitch(b, "b4"))   # on its back, head in the air
    assert d.sensordata[b.sensor_adr["b4.touch"][0]] > 0
    assert d.sensordata[b.sensor_adr["head.touch"][0]] == 0
    assert FallRule(b).fell(d.sensordata) is False


def test_a_batch_gives_one_flag_per_row_and_nan_is_a_fall():
    b = load_body("frog")
    stand = _pose(b, b.manifest.start_root_pitch_rad).sensordata.copy()
    down = _pose(b, _lowest_pitch(b, "b3")).sensordata.copy()
    bad = stand.copy()
    bad[0] = np.nan
    assert FallRule(b).fell(np.stack([stand, down, bad, stand])).tolist() == \
        [False, True, True, False]
    qpos = np.zeros((1, b.model.nq))
    qpos[0, 0] = np.inf
    assert FallRule(b).fell(stand[None], qpos).tolist() == [True]
