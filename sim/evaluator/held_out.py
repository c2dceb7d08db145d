"""Held-out trials: the seed and count `nervo evaluate` uses, and the figures it reports."""
from __future__ import annotations

import numpy as np

TRIALS = 20


def summary(distance_m: np.ndarray, fell: np.ndarray, body_length_m: float) -> dict:
    """The figures of K trials; ValueError when a distance is not finite (a gait that cannot
    run on the body, or a simulation that broke), never a NaN result."""
    d = np.asarray(distance_m, dtype=np.float64)
    if not np.isfinite(d).all():
        raise ValueError(f"{int((~np.isfinite(d)).sum())} of {d.size} trials gave no distance "
                         f"(the gait does not run on this body, or its simulation broke)")
    return {"trials": int(d.size), "falls": int(np.count_nonzero(fell)),
            "worst_m": float(d.min()), "median_m": float(np.median(d)),
            "mean_m": float(d.mean()), "body_length_m": float(body_length_m),
            "worst_body_lengths": float(d.min() / body_length_m),
            "distance_m": [round(float(v), 6) for v in d],
            "fell": [bool(v) for v in fell]}

HELD_OUT_SEED = 20_261_212     # evaluate-servo's default: not a trial seed of any generation
