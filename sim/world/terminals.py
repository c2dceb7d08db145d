"""The thesis terminal set, computed from MuJoCo sensors (docs/thesis.md section 2).

The loader (sim/world/body.py) declares the sensors; this module turns rows of mjData.sensordata
into terminal vectors in the order of nervo.host.bodies.manifest.thesis_terminal_names
(docs/bodies.md):

    foot positions x y z (3q), foot velocities x y z (3q), foot contacts 0/1 (q),
    body sagittal angles (b), body angular velocities (b), COG position x y z, COG velocity x y z

Units: metres, m/s, radians, rad/s, world frame. A foot's position and velocity are those of its
centre of mass. A body's sagittal angle is the rotation of its body frame about +y (positive
tips the frame's +z toward +x), in (-pi, pi]; its angular velocity is the world y component. The
COG is the centre of mass of the whole body (subtree of the root). A foot's contact is 1 when
any of its geoms touches a terrain geom.

Everything works on a batch: sensordata (N, nsensordata) gives (N, n_terminals), with no Python
loop over simulations, so one call serves a whole mujoco.batch.Batch (bind('sensordata')).
"""
from __future__ import annotations

import numpy as np

from nervo.host.fixed import to_q16
from nervo.host.bodies.manifest import thesis_terminal_names


class ThesisTerminals:
    """Sensordata rows -> thesis terminal vectors, for one body's compiled model."""

    def __init__(self, body):
        man = body.manifest
        adr = body.sensor_adr

        def block(name: str, comps) -> list[int]:
            a, _dim = adr[name]
            return [a + c for c in comps]

        # the thesis set of this body's feet and bodies, whatever set its controller reads
        self.names = thesis_terminal_names(man.feet, man.bodies)
        self.n_feet = len(man.feet)
        self.n_bodies = len(man.bodies)
        self._pos = np.array([i for f in man.feet for i in block(f"{f}.pos", range(3))])
        self._vel = np.array([i for f in man.feet for i in block(f"{f}.vel", range(3))])
        self._contact = np.array([adr[f"{f}.touch"][0] for f in man.feet])
        quat = np.array([block(f"{b}.quat", range(4)) for b in man.bodies])  # w x y z
        self._qw, self._qy = quat[:, 0], quat[:, 2]
        self._angvel = np.array([adr[f"{b}.angvel"][0] + 1 for b in man.bodies])  # y component
        self._cog = np.array(block("cog.pos", range(3)) + block("cog.vel", range(3)))
        q, b = self.n_feet, self.n_bodies
        self._sl_contact = slice(6 * q, 7 * q)
        self._sl_angle = slice(7 * q, 7 * q + b)
        self._sl_angvel = slice(7 * q + b, 7 * q + 2 * b)
        self._sl_cog = slice(7 * q + 2 * b, 7 * q + 2 * b + 6)
        assert self._sl_cog.stop == len(self.names)

    @property
    def n(self) -> int:
        return len(self.names)

    def values(self, sensordata: np.ndarray) -> np.ndarray:
        """Terminals in SI units: (N, nsensordata) -> (N, n) float64; (nsensordata,) -> (n,)."""
        sd = np.asarray(sensordata, dtype=np.float64)
        single = sd.ndim == 1
        sd = np.atleast_2d(sd)
        q = self.n_feet
        out = np.empty((sd.shape[0], self.n), dtype=np.float64)
        out[:, 0:3 * q] = sd[:, self._pos]
        out[:, 3 * q:6 * q] = sd[:, self._vel]
        out[:, self._sl_contact] = sd[:, self._contact] > 0
        qw, qy = sd[:, self._qw], sd[:, self._qy]
        # a rotation by theta about y is the quaternion (cos theta/2, 0, sin theta/2, 0), so
        # sin theta = 2 qw qy and cos theta = qw^2 - qy^2 (either sign of the quaternion)
        out[:, self._sl_angle] = np.arctan2(2.0 * qw * qy, qw * qw - qy * qy)
        out[:, self._sl_angvel] = sd[:, self._angvel]
        out[:, self._sl_cog] = sd[:, self._cog]
        return out[0] if single else out

    def q16(self, sensordata: np.ndarray) -> np.ndarray:
        """Terminals in the core's Q16.16 (int32), via nervo.host.fixed.to_q16.

        A non-finite value (a diverged simulation) becomes 0 rather than an error, so one bad
        simulation cannot stop a batch; sim/world/fall.py counts such a simulation as fallen.
        """
        v = self.values(sensordata)
        return to_q16(np.where(np.isfinite(v), v, 0.0))
