"""Draw the servo bodies and their variants in their start poses (docs/img/servo_bodies.png).

    MUJOCO_GL=osmesa python -m nervo.sim.world.servo_body_figure docs/img/servo_bodies.png

One row per body (quadruped_xl330, biped_xl330), one column per servo model (XL330-M288,
XL430-W250, AX-12A): a three-quarter view from the front left, same scale in every panel, so the
variants' larger housings show on the same frame.
"""
from __future__ import annotations

import sys

import numpy as np

from nervo.sim.world.body_figure import render_view
from nervo.sim.world.servo_body import load_servo_body
from nervo.host.atomic import atomic_path

ROWS = ("quadruped_xl330", "biped_xl330")
COLS = ("", "xl430", "ax12a")


def render(name: str, width: int = 320, height: int = 280) -> np.ndarray:
    """(height, width, 3) uint8 view of a servo body in its start keyframe."""
    b = load_servo_body(name)
    m = b.model
    d = b.make_data()
    m.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
    m.vis.headlight.diffuse[:] = (0.6, 0.6, 0.6)
    # a three-quarter view from the front left, the same distance for every panel
    return render_view(m, d, (d.subtree_com[1][0], d.subtree_com[1][1], 0.07), 0.55, 135.0,
                       -35.0, width, height)


def main(argv=None) -> int:
    import imageio.v2 as imageio

    argv = sys.argv[1:] if argv is None else argv
    out = argv[0] if argv else "docs/img/servo_bodies.png"
    rows = [np.concatenate([render(f"{b}:{v}" if v else b) for v in COLS], axis=1)
            for b in ROWS]

    with atomic_path(out) as tmp:
        imageio.imwrite(tmp, np.concatenate(rows, axis=0))
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
