"""sim/world/terrain.py: flat, ramp and rough ground, measured with rays in the compiled model."""
import math

import mujoco
import numpy as np
import pytest

from nervo.sim.world.body import load_body
from nervo.sim.world.terrain import Terrain, height_at, rough_profile


def _ground_z(body, xs):
    """Terrain height under each x, by casting rays down onto the world geoms only."""
    m = body.model
    d = body.make_data()
    out = []
    for x in xs:
        geomid = np.zeros(1, dtype=np.int32)
        dist = mujoco.mj_ray(m, d, np.array([x, 0.5, 50.0]), np.array([0.0, 0.0, -1.0]),
                             None, 1, -1, geomid)   # y = 0.5: beside the planar body
        assert m.geom_bodyid[geomid[0]] == 0
        out.append(50.0 - dist)
    return np.array(out)


def test_flat_is_a_plane_at_zero():
    b = load_body("luxo", "flat")
    np.testing.assert_allclose(_ground_z(b, [-5.0, 0.0, 7.0]), 0.0, atol=1e-12)


def test_ramp_starts_ahead_of_the_body_and_rises_at_its_slope():
    b = load_body("humanoid", "ramp")
    t = b.terrain
    assert t.slope_deg == 5.0
    d = b.make_data()
    front = max(d.geom_xpos[g, 0] for g in range(b.model.ngeom) if b.model.geom_bodyid[g])
    assert t.start_m > front
    xs = np.array([t.start_m - 0.5, t.start_m + 1.0, t.start_m + 3.0])
    z = _ground_z(b, xs)
    np.testing.assert_allclose(z, [0.0, math.tan(math.radians(5)) * 1.0,
                                   math.tan(math.radians(5)) * 3.0], atol=1e-9)
    np.testing.assert_allclose(height_at(t, xs), z, atol=1e-9)


def test_ramp_slope_is_a_parameter():
    b = load_body("frog", "ramp", slope_deg=10.0, start_m=2.0)
    np.testing.assert_allclose(_ground_z(b, [3.0]), [math.tan(math.radians(10.0))], atol=1e-9)


def test_rough_is_seeded_and_matches_its_profile():
    a = rough_profile(Terrain("rough", seed=3))
    assert np.array_equal(a, rough_profile(Terrain("rough", seed=3)))
    assert not np.array_equal(a, rough_profile(Terrain("rough", seed=4)))
    b = load_body("cheetah", "rough", seed=3, amplitude_m=0.05)
    t = b.terrain
    xs = t.start_m + np.array([0.013, 1.27, 4.51, 10.0])
    z = _ground_z(b, xs)
    assert z.max() > 0.005 and z.max() <= 0.05 + 1e-9
    np.testing.assert_allclose(z, height_at(t, xs), atol=1e-6)
    assert _ground_z(b, [t.start_m - 0.3])[0] == pytest.approx(0.0, abs=1e-12)


def test_bad_terrain_options_are_refused():
    with pytest.raises(ValueError, match="unknown terrain 'ice'"):
        Terrain("ice")
    with pytest.raises(ValueError, match="slope_deg"):
        load_body("luxo", "ramp", slope_deg=80.0)
    with pytest.raises(ValueError, match="bad terrain option"):
        load_body("luxo", "ramp", slope=5.0)
