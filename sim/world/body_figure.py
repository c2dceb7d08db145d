"""Draw the five thesis bodies in their start poses, side by side (docs/img/bodies.png).

    MUJOCO_GL=osmesa python -m nervo.sim.world.body_figure docs/img/bodies.png

Each panel is a side view (x to the right, z up) of one body on flat ground, scaled to fit, with
a 1 m grid behind it; it is how docs/bodies.md shows the shapes the thesis's missing figure drew.
"""
from __future__ import annotations

import sys

import mujoco
import numpy as np

from nervo.sim.world.body import load_body
from nervo.host.atomic import atomic_path

BODIES = ("humanoid", "cheetah", "frog", "luxo", "luxo2")


def render_start_pose(name: str, width: int = 320, height: int = 320) -> np.ndarray:
    """(height, width, 3) uint8 side view of body `name` in its start keyframe."""
    b = load_body(name)
    m = b.model
    d = b.make_data()
    for g in range(m.ngeom):
        if m.geom_bodyid[g]:
            m.geom_rgba[g] = (0.85, 0.45, 0.2, 1.0) if mujoco.mj_id2name(
                m, mujoco.mjtObj.mjOBJ_GEOM, g) in b.manifest.feet else (0.3, 0.45, 0.75, 1.0)
    m.vis.headlight.ambient[:] = (0.5, 0.5, 0.5)
    m.vis.headlight.diffuse[:] = (0.6, 0.6, 0.6)
    xs = d.geom_xpos[m.geom_bodyid > 0, 0]
    # looking along +y (azimuth 90): x to the right, z up
    return render_view(m, d, (0.5 * (xs.min() + xs.max()), 0.0, 0.5 * b.extent_z_m),
                       1.6 * b.size_m + 0.5, 90.0, -5.0, width, height)


def render_view(m, d, lookat, distance: float, azimuth_deg: float, elevation_deg: float,
                width: int, height: int) -> np.ndarray:
    """(height, width, 3) uint8 still of (m, d) from a free camera (both figure scripts)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = lookat
    cam.distance = distance
    cam.azimuth = azimuth_deg
    cam.elevation = elevation_deg
    r = mujoco.Renderer(m, height, width)
    try:
        r.update_scene(d, cam)
        return r.render().copy()
    finally:
        r.close()


def main(argv: list[str]) -> int:
    import imageio.v2 as imageio

    out = argv[0] if argv else "docs/img/bodies.png"
    panels = [render_start_pose(n) for n in BODIES]
    gap = np.full((panels[0].shape[0], 6, 3), 255, dtype=np.uint8)
    row = [p for panel in panels for p in (panel, gap)][:-1]

    with atomic_path(out) as tmp:
        imageio.imwrite(tmp, np.concatenate(row, axis=1))
    print(f"wrote {out}: {', '.join(BODIES)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
