"""The genetic operators, as free functions named by kind (sel_*, cx_*, mut_*).

Each takes an explicit numpy Generator and never touches global random state. The thesis's
operators (docs/thesis.md section 3, thesis 3.3.4 and algorithm 1) are:

- aptitude = evaluation / mean evaluation, selection by remainder stochastic sampling;
- credit assignment (fig. 3.10): selection runs once per functional block (all weights together
  are one block, each feed_i() program is one), so a child may take blocks from different parents;
- 60 % multipoint crossover, cutting only at block boundaries, or anywhere inside the weights;
- mutation: a gene gets a fresh random value from its domain with probability 0.1 %.

The default preset adds tournament selection, elitism and parsimony pressure
(nervo.host.cognitive.presets).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from nervo.host.cognitive.genome import GenomeSpec, draw_genes

Selector = Callable[[np.random.Generator], np.ndarray]


def clean_fitness(fitness) -> np.ndarray:
    """Fitness as float64 with NaN and -inf replaced by the worst finite value (or 0)."""
    f = np.asarray(fitness, dtype=np.float64).copy()
    bad = ~np.isfinite(f)
    if bad.any():
        good = f[~bad]
        worst = good.min() if good.size else 0.0
        f[bad & (f > 0)] = good.max() if good.size else 0.0  # +inf: the best finite value
        f[bad & ~(f > 0)] = worst
    return f


def aptitude(fitness) -> np.ndarray:
    """Evaluation / mean evaluation (thesis algorithm 1); the aptitudes sum to len(fitness).

    The thesis's fitness, a distance, may be negative (a model that walks backwards) and the
    ratio is then meaningless: fitness is shifted so the worst is 0 when any is negative. When
    every value is the same (mean 0 after the shift), every aptitude is 1.
    """
    f = clean_fitness(fitness)
    if f.size == 0:
        raise ValueError("aptitude of an empty population")
    if f.min() < 0:
        f = f - f.min()
    mean = f.mean()
    if not mean > 0:
        return np.ones_like(f)
    return f / mean


def sel_remainder_stochastic(apt, n: int, rng: np.random.Generator) -> np.ndarray:
    """Remainder stochastic sampling: individual i gets floor(a_i) copies, plus one more with
    probability frac(a_i) (thesis 3.3.4), filling exactly n slots.

    The extra copies are drawn by stochastic universal sampling over the fractional parts (one
    random offset, evenly spaced pointers), the method the thesis names for its 100-slot
    roulette: each individual gets at most one extra copy and exactly probability frac(a_i) of
    one, so the expected count is a_i * n / sum(a). Returns n parent indices in random order.
    """
    a = np.asarray(apt, dtype=np.float64)
    if a.ndim != 1 or a.size == 0 or np.any(a < 0) or not np.all(np.isfinite(a)):
        raise ValueError("aptitudes must be a non-empty 1-D array of finite values >= 0")
    total = a.sum()
    a = a * (n / total) if total > 0 else np.full(a.size, n / a.size)
    whole = np.floor(a).astype(np.int64)
    # floating error can push sum(floor) one above n when sum(a) is n exactly
    while whole.sum() > n:
        whole[np.argmax(whole)] -= 1
    frac = np.clip(a - whole, 0.0, 1.0)
    rest = n - int(whole.sum())
    picks = [np.repeat(np.arange(a.size), whole)]
    if rest > 0:
        edges = np.cumsum(frac)
        edges *= rest / edges[-1]  # exact sum = rest despite rounding
        pointers = rng.random() + np.arange(rest)
        extra = np.searchsorted(edges, pointers, side="right")
        picks.append(np.minimum(extra, a.size - 1))
    out = np.concatenate(picks)
    return out[rng.permutation(out.size)]


def sel_tournament(fitness, n: int, rng: np.random.Generator, size: int = 3) -> np.ndarray:
    """n winners of tournaments among `size` individuals drawn with replacement (ties: lowest
    index among the best)."""
    f = clean_fitness(fitness)
    if size < 1:
        raise ValueError("tournament size must be >= 1")
    entrants = rng.integers(0, f.size, size=(n, size))
    return entrants[np.arange(n), np.argmax(f[entrants], axis=1)]


def sel_blocks(spec: GenomeSpec, population: np.ndarray, select: Selector,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Credit-assignment selection (fig. 3.10): every functional block is selected as its own
    chromosome carrying its individual's evaluation.

    Args:
        select: draws the parent indices for one block, e.g.
            lambda r: sel_remainder_stochastic(apt, n, r).
    Returns:
        (children (n, G), parents (n, n_blocks)): parents[k, b] is the individual whose block b
        child k carries.
    """
    blocks = spec.blocks
    first = np.asarray(select(rng))
    n = first.size
    parents = np.empty((n, len(blocks)), dtype=np.int64)
    parents[:, 0] = first
    for b in range(1, len(blocks)):
        parents[:, b] = select(rng)
    children = np.empty((n, spec.total_genes), dtype=population.dtype)
    for b, blk in enumerate(blocks):
        children[:, blk.start:blk.stop] = population[parents[:, b], blk.start:blk.stop]
    return children, parents


def sel_whole(population: np.ndarray, select: Selector, rng: np.random.Generator) -> np.ndarray:
    """Plain selection of whole chromosomes (no credit assignment)."""
    return population[np.asarray(select(rng))].copy()


def cx_block_cuts(spec: GenomeSpec, rng: np.random.Generator) -> np.ndarray:
    """Cut positions for one multipoint crossover: each block boundary independently with
    probability 1/2, plus, with probability 1/2, one point anywhere inside the weights block
    (thesis 3.3.4: "nos pesos ... as quebras podem ocorrer em pontos aleatorios"). At least one
    cut is always made. Returns sorted positions c: the child switches parent before gene c.
    """
    bounds = spec.block_boundaries()
    cuts = list(bounds[rng.random(bounds.size) < 0.5])
    w = spec.blocks[0]
    inner = rng.random() < 0.5
    point = int(rng.integers(w.start + 1, w.stop))
    if inner:
        cuts.append(point)
    if not cuts:
        cuts.append(int(rng.choice(spec.crossover_points())))
    return np.unique(np.asarray(cuts, dtype=np.int64))


def cx_multipoint(a: np.ndarray, b: np.ndarray, cuts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two children of a and b swapping segments between consecutive cuts."""
    flip = np.zeros(a.size, dtype=np.int64)
    flip[cuts] = 1
    from_b = (np.cumsum(flip) % 2).astype(bool)
    return np.where(from_b, b, a), np.where(from_b, a, b)


def cx_population(spec: GenomeSpec, population: np.ndarray, rate: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Pair individuals (0, 1), (2, 3), ... and cross each pair with probability `rate`."""
    out = population.copy()
    for k in range(0, population.shape[0] - 1, 2):
        if rng.random() < rate:
            cuts = cx_block_cuts(spec, rng)
            out[k], out[k + 1] = cx_multipoint(population[k], population[k + 1], cuts)
    return out


def mut_redraw(spec: GenomeSpec, population: np.ndarray, rate: float,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Each gene, with probability `rate`, gets a fresh value from its domain (the same law as
    at creation, so P(w = 0) = 1/2 outside units survives mutation). The new value may equal the
    old one. Returns (mutated copy, boolean mask of the genes redrawn)."""
    mask = rng.random(population.shape) < rate
    out = population.copy()
    rows, cols = np.nonzero(mask)
    if cols.size:
        out[rows, cols] = draw_genes(spec, cols, rng)
    return out, mask


def parsimony_adjust(fitness, sizes, coefficient: float) -> np.ndarray:
    """Parsimony pressure: f - c * (f_max - f_min) * size / size_max.

    Scale-free: the largest program costs at most a fraction c of the population's fitness
    range, whatever the fitness's unit (metres in the thesis).
    """
    f = clean_fitness(fitness)
    s = np.asarray(sizes, dtype=np.float64)
    if coefficient <= 0 or s.max() <= 0:
        return f
    return f - coefficient * (f.max() - f.min()) * s / s.max()
