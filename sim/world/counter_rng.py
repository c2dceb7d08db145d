"""Counter-based noise: a value from (seed, trial, tick, lane) alone, no generator state.

The servo evaluator's sensor noise (sim/evaluator/servo_eval.py) is drawn here, so any trial of any
simulation can be replayed alone, at any tick, and the C episode kernel
(sim/kernel/nv_episode.c nv_ep_noise) computes the same numbers bit for bit: the hash is
integer arithmetic (splitmix64's finaliser, wrapping uint64), and the shape is the sum of four
uniforms on [0, 1), centred and scaled to unit variance (Irwin-Hall), which needs only + and *
(numpy's SIMD transcendentals, for a Box-Muller normal, can differ from C's libm in the last
bit). Its tails stop at +-2 sqrt(3) = +-3.46 sigma, plenty for encoder noise.

Lanes: joint j's angle noise is lane j, its velocity noise lane 64 + j. The individual is not
part of the key on purpose: every individual of a batch meets the same trials (common random
numbers, so that the fitter gait, not the luckier draw, wins), and an individual's result does
not depend on where it sits in the batch.
"""
from __future__ import annotations

import numpy as np

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
SEED_TAG = 0x5E7A0
VELOCITY_LANE = 64
SQRT3 = 1.7320508075688772


def _mix64(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def noise_key(trial_seed: int) -> np.uint64:
    return _mix64(np.uint64((int(trial_seed) & 0xFFFFFFFFFFFFFFFF) ^ SEED_TAG))


def unit_noise(trial_seed: int, trial, tick, lane) -> np.ndarray:
    """Unit-variance noise for broadcastable integer arrays trial, tick, lane (float64)."""
    with np.errstate(over="ignore"):
        key = noise_key(trial_seed)
        t = np.asarray(trial, dtype=np.uint64)
        k = np.asarray(tick, dtype=np.uint64)
        ln = np.asarray(lane, dtype=np.uint64)
        h = _mix64(_mix64(_mix64(key + t * GOLDEN) + k * GOLDEN) + ln * GOLDEN)
        s = np.zeros(h.shape)
        for i in range(1, 5):
            u = (_mix64(h + np.uint64(i) * GOLDEN) >> np.uint64(11)).astype(np.float64)
            s = s + u * 2.0 ** -53
    return (s - 2.0) * SQRT3


def trial_noise(trial_seed: int, trials: int, ticks: int, joints: int, lane0: int) -> np.ndarray:
    """(trials, ticks, joints) unit noise of lanes lane0 .. lane0 + joints - 1."""
    return unit_noise(trial_seed, np.arange(trials)[:, None, None], np.arange(ticks)[None, :, None],
                      lane0 + np.arange(joints)[None, None, :])


__all__ = ["VELOCITY_LANE", "trial_noise", "unit_noise"]
