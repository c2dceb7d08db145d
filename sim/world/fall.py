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

A servo body's manifest may add a tilt rule (tilt_body, tilt_max_rad): the tilt body's up axis
leaning more than tilt_max_rad from vertical is a fall too, read from the IMU's framequat when
the IMU sits on that body, else from the loader's "<tilt_body>.tilt_quat" (sim/world/servo_body.py).
One rule for every body: the thesis manifests have no tilt body.
"""
from __future__ import annotations

import math

import numpy as np


class FallRule:
    """Sensordata rows -> fallen flags, for one body's compiled model: the manifest's contact
    rule, its tilt rule (servo bodies that declare one) and the non-finite check."""

    def __init__(self, body):
        man = body.manifest
        self.rule = man.fall_rule
        self.fall_bodies = man.fall_bodies
        self._touch = np.array([body.sensor_adr[f"{b}.touch"][0] for b in man.fall_bodies],
                               dtype=np.int64)
        self._cos_max = None
        tilt_body = getattr(man, "tilt_body", None)
        if tilt_body is not None:
            imu = getattr(man, "imu", None)
            name = ("imu.quat" if imu is not None and imu.body == tilt_body
                    else f"{tilt_body}.tilt_quat")
            a = body.sensor_adr[name][0]
            self._q = np.arange(a, a + 4)
            self._cos_max = math.cos(man.tilt_max_rad)

    def tilt_cos(self, sensordata) -> np.ndarray:
        """(N,) cosine of the tilt body's lean: its z axis's world z component."""
        sd = np.atleast_2d(np.asarray(sensordata, dtype=np.float64))
        _w, x, y, _z = (sd[:, self._q[i]] for i in range(4))
        return 1.0 - 2.0 * (x * x + y * y)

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
        """(N, nsensordata) -> (N,) bool: a fall the pose shows without a contact (the tilt
        body leaning too far; False for a body without a tilt rule)."""
        if self._cos_max is None:
            return False
        return self.tilt_cos(sd) < self._cos_max


ServoFallRule = FallRule     # the older name of the servo bodies' rule (the same rule)
