"""Figures for docs/cognitive_module.md: the GP compiler's size reduction on random programs and
the evolution engine's own cost per generation (no physics).

    nervo bench cognitive [--programs 200] [--generations 10]
"""
from __future__ import annotations

import tempfile
import time

import numpy as np

from nervo.host.cognitive import evolution, genome, gp_compiler, presets
from nervo.host.fixed import to_q16


def compiler_reduction(n_programs: int, n_terminals: int = 36, height: int = 10,
                       seed: int = 0) -> dict:
    """Mean sizes of random programs (uniform genes, as in generation 0) at three stages."""
    rng = np.random.default_rng(seed)
    spec = genome.GenomeSpec(2, n_terminals, height)
    sl = spec.program_slice(0)
    rows = []
    t0 = time.perf_counter()
    for _ in range(n_programs):
        consts = [int(v) for v in to_q16(genome.random_constants(rng))]
        genes = genome.draw_genes(spec, np.arange(sl.start, sl.stop), rng).astype(np.int64)
        s = gp_compiler.compile_program(genes, spec.functions, n_terminals, consts).size
        rows.append((s.full_bytes, s.full_ops, s.naive_bytes, s.naive_ops, s.bytes, s.ops, s.slots))
    per_program_ms = (time.perf_counter() - t0) / n_programs * 1e3
    a = np.array(rows, dtype=float)
    m = a.mean(axis=0)
    return {
        "programs": n_programs, "terminals": n_terminals, "height": height,
        "full_bytes": m[0], "full_ops": m[1], "naive_bytes": m[2], "naive_ops": m[3],
        "compiled_bytes": m[4], "compiled_ops": m[5], "mean_slots": m[6],
        "bytes_reduction_vs_full": 1 - m[4] / m[0], "ops_reduction_vs_full": 1 - m[5] / m[1],
        "bytes_reduction_vs_dead_code_removed": float(np.mean(1 - a[:, 4] / a[:, 2])),
        "ops_reduction_vs_dead_code_removed": float(np.mean(1 - a[:, 5] / a[:, 3])),
        "compile_ms_per_program": per_program_ms,
    }


class NullEvaluator:
    """Costs nothing: fitness is a fixed function of the genes (so selection has work to do)."""

    def evaluate(self, batch):
        return np.abs(np.sin(batch.genes[:, :50].sum(axis=1)))


def engine_overhead(preset: presets.Preset, generations: int, checkpoint: bool) -> float:
    """Seconds per generation of the engine alone, humanoid genome (n=10, t=36, h=10)."""
    spec = genome.GenomeSpec(10, 36, preset.height)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        evolution.run_evolution(NullEvaluator(), spec, preset, generations=generations, seed=0,
                                out_dir=tmp if checkpoint else None)
        return (time.perf_counter() - t0) / generations


def measure(programs: int, generations: int) -> dict:
    out = {"compiler": compiler_reduction(programs), "engine_s_per_generation": {}}
    for p in (presets.THESIS, presets.DEFAULT):
        for ck in (False, True):
            key = f"{p.name}{'+checkpoint' if ck else ''}"
            out["engine_s_per_generation"][key] = engine_overhead(p, generations, ck)
    return out
