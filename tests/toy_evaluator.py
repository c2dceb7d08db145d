"""A physics-free evaluator for testing and timing the evolution engine.

Fitness rewards (1) programs whose Q16 output tracks a target function of the terminals on a
fixed set of terminal samples and (2) CPG parameters near a target (the thesis's fig. 3.5 unit:
b = 2.5, u0 = 1, T = 12 tau). It is a deterministic function of the genes, as the engine
requires, and costs nothing like a simulation, so the engine's own overhead can be measured.
"""
from __future__ import annotations

import time

import numpy as np

from nervo.host import fixed
from nervo.host.cognitive import gp_tree
from nervo.host.cognitive.genome import GenomeSpec


def target_feed(terms: np.ndarray) -> np.ndarray:
    """What every feed_i() should compute: t0 - t1 (floats, (S, t) -> (S,))."""
    return terms[:, 0] - terms[:, 1]


class ToyEvaluator:
    """Attributes:
        samples: terminal vectors each program is scored on.
        sleep_s: seconds to sleep per individual (to make kill tests land mid-run).
        programs: score the programs (False: only the CPG parameters, nearly free).
    """

    def __init__(self, spec: GenomeSpec, *, samples: int = 32, sleep_s: float = 0.0,
                 programs: bool = True, seed: int = 12345):
        rng = np.random.default_rng(seed)
        self.spec = spec
        self.sleep_s = sleep_s
        self.programs = programs
        self.terms = rng.uniform(-2.0, 2.0, (samples, spec.n_sensor_terminals))
        self.target = target_feed(self.terms)

    def evaluate(self, batch) -> np.ndarray:
        spec = self.spec
        terms = np.concatenate([self.terms, np.tile(batch.consts, (self.terms.shape[0], 1))],
                               axis=1)
        terms_q16 = fixed.to_q16(terms)
        out = np.empty(len(batch))
        for k in range(len(batch)):
            if self.sleep_s:
                time.sleep(self.sleep_s)
            d = batch.decoded(k)
            cpg_err = (abs(d.b - 2.5) + abs(d.u0 - 1.0)) / 15.0 \
                + float(np.mean(np.abs(d.T_s / d.tau_s - 2.0 * 2.0)) / 10.0)
            prog_err = 0.0
            if self.programs:
                errs = []
                for genes in d.programs:
                    y = fixed.from_q16(gp_tree.eval_full_tree_q16(genes, spec.functions, terms_q16))
                    errs.append(np.mean(np.minimum(np.abs(y - self.target), 10.0)))
                prog_err = float(np.mean(errs))
            out[k] = 1.0 / (1.0 + cpg_err + prog_err)
        return out
