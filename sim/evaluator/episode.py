"""Which simulations of a mujoco.batch.Batch are still running, and where each one ended.

The population evaluator (sim/evaluator/batch_eval.py, for the thesis and the servo bodies alike)
runs many simulations in one Batch and stops each at its own moment: at the end of the evaluation, at the first step it is seen fallen, or when its
physics diverged. EpisodeStops keeps that bookkeeping in one place, so both stop a simulation by
the same rules:

- a fall (the body's fall rule, or a non-finite state) ends a simulation at the state where it
  was seen, and its distance is measured there;
- a diverged simulation ends at its last good state, before the step that broke it. MuJoCo
  either raises for it (mujoco.batch.SimulationError: it kept its state) or, worse, resets it
  silently to the model's default pose and only counts a warning (bad qpos, qvel or qacc:
  docs/field_notes.md). A rise of those warnings is therefore a divergence too: without it a
  diverged luxo2, which never falls, would score the reset pose.

Stopped simulations are neither stepped nor ticked again (`ids`), which is what keeps an
individual's fitness the same alone and in any batch.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _bad_warnings() -> list[int]:
    import mujoco

    w = mujoco.mjtWarning
    return [int(w.mjWARN_BADQPOS), int(w.mjWARN_BADQVEL), int(w.mjWARN_BADQACC)]


class EpisodeStops:
    """The running set of a Batch's simulations and each one's end.

    Args:
      batch: the mujoco.batch.Batch being stepped.
      x_now: (n,) the distance coordinate now (a view of sensordata is fine: it is copied).
      running: (n,) bool, the simulations that start; the others count as fallen from the
        start (servo bodies: images the firmware would refuse). None: all.
    """

    def __init__(self, batch, x_now, running=None):
        n = len(x_now)
        self._b = batch
        self._bad = _bad_warnings()
        self.active = np.ones(n, dtype=bool) if running is None else \
            np.asarray(running, dtype=bool).copy()
        self.fell = ~self.active
        self.diverged = np.zeros(n, dtype=bool)
        self.x_start = np.array(x_now, dtype=np.float64)
        self.x_end = self.x_start.copy()
        self._warn_seen = self._warnings()

    def _warnings(self) -> np.ndarray:
        return self._b.warning[:, self._bad, 1].sum(axis=1)

    @property
    def distance_m(self) -> np.ndarray:
        return self.x_end - self.x_start

    def ids(self):
        """The running simulations for Batch.step / CtrlBatch: None when all of them are."""
        return None if self.active.all() else np.flatnonzero(self.active).astype(np.int32)

    def fall(self, seen, x_now, *, stop: bool = True, diverged=None) -> np.ndarray:
        """Simulations newly seen fallen (seen & running): marked fallen; with stop, ended at
        x_now. diverged: (n,) bool, those of them whose state was not finite. Returns the
        newly fallen mask."""
        new = np.asarray(seen, dtype=bool) & self.active
        if new.any():
            self.fell |= new
            if diverged is not None:
                self.diverged |= new & np.asarray(diverged, dtype=bool)
            if stop:
                self.x_end[new] = np.asarray(x_now)[new]
                self.active &= ~new
        return new

    def step(self, x_now, **step_kw) -> None:
        """Batch.step over the running simulations (step_kw: nstep, stage); one that MuJoCo
        raised in, or that it reset (a rise of its bad-state warnings), ends as diverged at its
        state before the step. x_now: the distance coordinate before the step (a view of
        sensordata: it is read before stepping)."""
        import mujoco.batch

        x_before = np.array(x_now, dtype=np.float64)
        n = len(x_before)
        try:
            self._b.step(ids=self.ids(), **step_kw)
        except mujoco.batch.SimulationError as exc:
            bad = np.zeros(n, dtype=bool)
            bad[np.asarray(exc.ids, dtype=np.int64)] = True
            self._end_diverged(bad, x_before)
        now = self._warnings()
        self._end_diverged(now > self._warn_seen, x_before)
        self._warn_seen = now

    def _end_diverged(self, bad, x_before) -> None:
        bad = bad & self.active
        if bad.any():
            self.fell |= bad
            self.diverged |= bad
            self.x_end[bad] = x_before[bad]
            self.active &= ~bad

    def finish(self, seen, x_now) -> None:
        """The end of the evaluation: the survivors end at x_now; those seen fallen there
        (seen) count as fallen."""
        last = self.active.copy()
        if last.any():
            self.fell |= np.asarray(seen, dtype=bool) & last
            self.x_end[last] = np.asarray(x_now)[last]


def row_sum(a: np.ndarray) -> np.ndarray:
    """(n, k) -> (n,): each row's sum, added left to right (column 0 + column 1 + ...).

    The evaluators' energy terms use it instead of a.sum(axis=1), whose order of additions
    numpy chooses (SIMD lanes, and on the array's alignment in memory, so the last bit can
    change from call to call); the C episode kernel adds in this order too."""
    a = np.asarray(a, dtype=np.float64)
    out = a[:, 0].copy()
    for j in range(1, a.shape[1]):
        out += a[:, j]
    return out


class LoopTimes:
    """Wall seconds spent in an evaluation loop's parts: "sense" (terminals, fall rule, ctrl
    write), "tick" (CtrlBatch.tick) and "physics" (Batch.step); `nervo bench eval` reads
    them through the evaluators' profile= dict."""

    def __init__(self) -> None:
        self.sense = self.tick = self.physics = 0.0

    def add(self, t0: float, t1: float, t2: float, t3: float, t4: float) -> None:
        """One step: sense from t0 to t1 and t2 to t3, the tick t1..t2, physics t3..t4."""
        self.sense += (t1 - t0) + (t3 - t2)
        self.tick += t2 - t1
        self.physics += t4 - t3

    def into(self, profile: dict | None) -> None:
        """Add the seconds to profile's "sense", "tick" and "physics" (None: nothing)."""
        if profile is not None:
            for key in ("sense", "tick", "physics"):
                profile[key] = profile.get(key, 0.0) + getattr(self, key)


@dataclass
class Episode:
    """Per-simulation results of one evaluation (arrays of length n_sims), for every body."""

    distance_m: np.ndarray      # COG x at the end (or at the fall) minus COG x at the start;
                                # NaN for an image the firmware refuses (servo bodies)
    fell: np.ndarray            # bool: stopped by the fall rule (or diverged, or refused)
    steps: np.ndarray           # control ticks simulated
    energy: np.ndarray          # the sensor model's energy term: thesis sum |ctrl change|
                                # (rad), onboard sum |torque x velocity| x dt (J)
    x_start_m: np.ndarray
    x_end_m: np.ndarray
    diverged: np.ndarray = None  # bool: ended because the physics diverged

    def __post_init__(self):
        if self.diverged is None:
            self.diverged = np.zeros(len(self.distance_m), dtype=bool)

    @classmethod
    def empty(cls, n: int, *, distance: float = 0.0, fell: bool = False) -> "Episode":
        """n simulations that never ran (every image refused: distance NaN, fell)."""
        z = np.zeros(n)
        return cls(np.full(n, distance), np.full(n, fell, dtype=bool), np.zeros(n, dtype=np.int64),
                   z, z.copy(), z.copy(), np.zeros(n, dtype=bool))

    # the names the two evaluators' episodes had
    @property
    def ticks(self) -> np.ndarray:
        return self.steps

    @property
    def energy_rad(self) -> np.ndarray:
        return self.energy

    @property
    def energy_j(self) -> np.ndarray:
        return self.energy


AGGREGATES = ("mean", "worst")


def check_aggregate(aggregate: str) -> None:
    if aggregate not in AGGREGATES:
        raise ValueError(f"aggregate must be one of {', '.join(map(repr, AGGREGATES))}, got "
                         f"{aggregate!r}")


def aggregate_trials(f: np.ndarray, dist: np.ndarray, fell: np.ndarray, aggregate: str):
    """Per-trial results (trials, individuals) made one per individual, for every evaluator:
    (fitness, fell, distance_m) -- fitness and distance the trials' mean, or their minimum
    with aggregate "worst"; fell if any trial fell."""
    agg = np.min if aggregate == "worst" else np.mean
    return agg(f, axis=0), fell.any(axis=0), agg(dist, axis=0)


__all__ = ["AGGREGATES", "Episode", "EpisodeStops", "LoopTimes", "aggregate_trials",
           "check_aggregate", "row_sum"]
