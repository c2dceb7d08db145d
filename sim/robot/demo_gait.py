"""A gait to try without evolving one: an oscillating (not evolved) gait image for a body."""
from __future__ import annotations

from nervo.host.gait.gait_image import GaitImage
from nervo.host.servo.servo_map import load_body as load_map_body


def demo_gait(body: str, *, tau_s: float = 0.1, T_s: float = 0.5, w: float = 2.0,
              gain: float = 1.5, step_us: int = 10_000) -> bytes:
    """A gait image that moves every joint of a body: one Matsuoka unit per joint with
    1 + tau/T < w < 1 + b, so it oscillates (docs/thesis.md section 1), feed = 0, reading the
    onboard terminal count (2 J: angles then velocities, docs/firmware.md), stepped at the
    control period. Not evolved: a first thing to upload."""
    man, _ = load_map_body(body)
    nj = man.n_joints
    n = 2 * nj
    weights = [[w if (i // 2 == j // 2 and i != j) else 0.0 for j in range(n)] for i in range(n)]
    return GaitImage(body_name=man.name, servo_ids=list(man.servo_ids), n_terminals=2 * nj,
                     step_us=step_us, tau_s=[tau_s] * n, T_s=[T_s] * n, w=weights, b=2.5,
                     u0=1.0, joint_lo_rad=list(man.joint_lo_rad),
                     joint_hi_rad=list(man.joint_hi_rad), joint_gain=[gain] * nj,
                     consts=[0.5, -1.0, 2.0, 0.125]).to_bytes()
