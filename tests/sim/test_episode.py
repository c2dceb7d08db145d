"""sim/evaluator/episode.py: the stop rules both evaluators share, on a fake Batch whose steps we
script."""
from __future__ import annotations

import mujoco
import mujoco.batch
import numpy as np

from nervo.sim.evaluator.episode import EpisodeStops

BADQVEL = int(mujoco.mjtWarning.mjWARN_BADQVEL)


class FakeBatch:
    """n simulations on a line: each step moves x by 1; a scripted step raises for some ids or
    resets some silently (their warning count rises, as mujoco.batch does)."""

    def __init__(self, n: int) -> None:
        self.x = np.zeros(n)
        self.warning = np.zeros((n, int(mujoco.mjtWarning.mjNWARNING), 2), dtype=np.int64)
        self.script: dict[int, tuple[str, list[int]]] = {}
        self.calls: list = []
        self.k = 0

    def step(self, ids=None, **kw):
        self.calls.append((None if ids is None else list(ids), kw))
        run = np.arange(len(self.x)) if ids is None else np.asarray(ids)
        what, which = self.script.get(self.k, ("", []))
        self.k += 1
        if what == "raise":
            ok = np.setdiff1d(run, which)
            self.x[ok] += 1
            raise mujoco.batch.SimulationError(np.asarray(which), "bad")
        self.x[run] += 1
        if what == "reset":
            self.x[which] = -100.0                    # the default pose, far away
            self.warning[which, BADQVEL, 1] += 1


def test_falls_divergence_and_the_end():
    b = FakeBatch(5)
    stops = EpisodeStops(b, b.x, running=np.array([True, True, True, True, False]))
    assert stops.fell.tolist() == [False] * 4 + [True]   # not started: counted fallen
    b.script = {1: ("raise", [1]), 2: ("reset", [2])}
    for k in range(4):
        if k == 3:
            stops.fall(np.array([1, 0, 0, 0, 0], dtype=bool), b.x)
        stops.step(b.x, nstep=5)
    stops.finish(np.zeros(5, dtype=bool), b.x)
    # 0 fell at x = 3 (seen before step 3); 1 raised in step 1 (kept x = 1); 2 was reset in
    # step 2, ended at its last good x = 2, not at the reset pose; 3 ran all 4 steps
    assert stops.distance_m.tolist() == [3.0, 1.0, 2.0, 4.0, 0.0]
    assert stops.fell.tolist() == [True, True, True, False, True]
    assert stops.diverged.tolist() == [False, True, True, False, False]
    # the stopped are not stepped again; step options pass through
    assert b.calls[0] == ([0, 1, 2, 3], {"nstep": 5})
    assert b.calls[-1][0] == [3] and not stops.active[:3].any()


def test_without_stop_a_fall_is_counted_and_the_simulation_runs_on():
    b = FakeBatch(2)
    stops = EpisodeStops(b, b.x)
    assert stops.ids() is None
    stops.fall(np.array([True, False]), b.x, stop=False)
    stops.step(b.x)
    stops.finish(np.array([False, True]), b.x)
    assert stops.fell.tolist() == [True, True] and stops.distance_m.tolist() == [1.0, 1.0]
