"""Fall detection, per body (thesis 5.1; docs/thesis.md section 4).

The manifest's fall rule resolves to the bodies whose ground contact ends an evaluation:

- humanoid: any part but the feet (rule touch_except, bodies foot_l foot_r);
- cheetah: the head (touch_any, head);
- frog: any part but its lower limbs b1 and b5 (touch_except);
- luxo: anything but the base b1 (touch_except);
- luxo2: never (only the step limit ends it).

A contact is read from the loader's per-body contact sensors ("<body>.touch", data="found"), so
it works on a batch of sensordata rows. A simulation whose state is not finite has diverged and
counts as fallen too: its distance means nothing.
"""
from __future__ import annotations

import numpy as np


class FallRule:
    """Sensordata rows -> fallen flags, for one body's compiled model."""

    def __init__(self, body):
        man = body.manifest
        self.rule = man.fall_rule
        self.fall_bodies = man.fall_bodies
        self._touch = np.array([body.sensor_adr[f"{b}.touch"][0] for b in man.fall_bodies],
                               dtype=np.int64)

    def fell(self, sensordata: np.ndarray, qpos: np.ndarray | None = None) -> np.ndarray:
        """(N, nsensordata) -> (N,) bool; a single row gives a bool. qpos (N, nq) adds NaN
        checks."""
        sd = np.asarray(sensordata, dtype=np.float64)
        single = sd.ndim == 1
        sd = np.atleast_2d(sd)
        if self._touch.size:
            out = (sd[:, self._touch] > 0).any(axis=1)
        else:
            out = np.zeros(sd.shape[0], dtype=bool)
        out |= self._fallen_pose(sd)
        out |= ~np.isfinite(sd).all(axis=1)
        if qpos is not None:
            out |= ~np.isfinite(np.atleast_2d(qpos)).all(axis=1)
        return bool(out[0]) if single else out

    def _fallen_pose(self, sd: np.ndarray):
        """(N, nsensordata) -> (N,) bool: a fall the pose shows without a contact (none
        here; sim/world/servo_body.py's ServoFallRule adds the torso's tilt)."""
        return False
