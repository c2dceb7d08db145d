"""Each operator's contract (docs/thesis.md section 3): selection frequencies, credit assignment,
block-boundary crossover, mutation rate and domains."""
import numpy as np
import pytest

from nervo.host.cognitive import genome as gn
from nervo.host.cognitive import operators as ops

SPEC = gn.GenomeSpec(4, 9, 3)


def test_aptitude_is_evaluation_over_mean():
    assert np.allclose(ops.aptitude([1.0, 2.0, 3.0]), [0.5, 1.0, 1.5])
    assert np.allclose(ops.aptitude([-1.0, 1.0]), [0.0, 2.0])  # shifted: the worst gets 0
    assert np.allclose(ops.aptitude([2.0, 2.0]), [1.0, 1.0])
    assert np.allclose(ops.aptitude([0.0, 0.0]), [1.0, 1.0])
    assert np.allclose(ops.aptitude([np.nan, 1.0, 3.0]), [0.6, 0.6, 1.8])  # NaN is the worst


def test_remainder_stochastic_sampling_copies_and_frequencies():
    rng = np.random.default_rng(0)
    apt = ops.aptitude(rng.uniform(0.0, 3.0, 20))
    n, draws = 20, 4000
    counts = np.zeros((draws, apt.size))
    for d in range(draws):
        idx = ops.sel_remainder_stochastic(apt, n, rng)
        assert idx.size == n
        counts[d] = np.bincount(idx, minlength=apt.size)
    whole = np.floor(apt)
    # the integer part is always copied, the fraction adds at most one
    assert np.all(counts >= whole) and np.all(counts <= whole + 1)
    frac = apt - whole
    extra = (counts - whole).mean(axis=0)
    bound = 5 * np.sqrt(frac * (1 - frac) / draws) + 1e-9
    assert np.all(np.abs(extra - frac) <= bound), (extra, frac)


def test_remainder_sampling_output_order_is_shuffled():
    rng = np.random.default_rng(1)
    idx = ops.sel_remainder_stochastic(np.array([2.0, 0.0, 1.0, 1.0]), 4, rng)
    assert sorted(idx) == [0, 0, 2, 3]
    orders = {tuple(ops.sel_remainder_stochastic(np.ones(6), 6, rng)) for _ in range(20)}
    assert len(orders) > 10


def test_tournament_prefers_the_better():
    rng = np.random.default_rng(2)
    f = np.arange(10.0)
    idx = ops.sel_tournament(f, 10000, rng, size=3)
    counts = np.bincount(idx, minlength=10) / 10000
    # P(best of 3 draws with replacement is i) = ((i+1)^3 - i^3) / 1000
    expect = ((np.arange(10) + 1) ** 3 - np.arange(10) ** 3) / 1000
    assert np.all(np.abs(counts - expect) < 5 * np.sqrt(expect * (1 - expect) / 10000) + 1e-3)


def test_block_selection_takes_whole_blocks_from_their_selected_parents():
    rng = np.random.default_rng(3)
    pop = gn.random_population(SPEC, 30, rng)
    apt = ops.aptitude(rng.uniform(0, 1, 30))
    children, parents = ops.sel_blocks(
        SPEC, pop, lambda r: ops.sel_remainder_stochastic(apt, 30, r), rng)
    assert parents.shape == (30, len(SPEC.blocks))
    for k in range(30):
        for b, blk in enumerate(SPEC.blocks):
            assert np.array_equal(children[k, blk.start:blk.stop], pop[parents[k, b], blk.start:blk.stop])
    # blocks are selected independently: children mix parents
    assert np.mean([len(set(row)) > 1 for row in parents]) > 0.9
    # each block's parent counts respect remainder sampling
    whole = np.floor(apt)
    for b in range(parents.shape[1]):
        c = np.bincount(parents[:, b], minlength=30)
        assert np.all(c >= whole) and np.all(c <= whole + 1)


def _switch_points(child, a, b):
    """Positions where the child's source parent changes (genes equal in both are ambiguous)."""
    src = np.where(child == a, 0, np.where(child == b, 1, -1))
    assert np.all(src >= 0)
    informative = np.flatnonzero(a != b)
    s = src[informative]
    return informative[1:][s[1:] != s[:-1]], informative


def test_crossover_cuts_only_at_block_boundaries_or_inside_the_weights():
    rng = np.random.default_rng(4)
    allowed = set(SPEC.crossover_points().tolist())
    w = SPEC.blocks[0]
    assert allowed == set(range(w.start + 1, w.stop)) | {blk.start for blk in SPEC.blocks[1:]}
    inner_seen = boundary_seen = 0
    for _ in range(300):
        cuts = ops.cx_block_cuts(SPEC, rng)
        assert cuts.size >= 1 and set(cuts.tolist()) <= allowed
        inner_seen += np.any(cuts < w.stop)
        boundary_seen += np.any(cuts >= w.stop)
        a = np.arange(SPEC.total_genes, dtype=float)
        b = -1.0 - a
        c1, c2 = ops.cx_multipoint(a, b, cuts)
        assert np.all((c1 == a) | (c1 == b)) and np.array_equal(c1 + c2, a + b)
        switches, _ = _switch_points(c1, a, b)
        assert set(switches.tolist()) == set(cuts.tolist())
        for blk in SPEC.blocks[1:]:  # never cut inside T, tau, u0, b or a program
            seg = c1[blk.start:blk.stop]
            assert np.all(seg == a[blk.start:blk.stop]) or np.all(seg == b[blk.start:blk.stop])
    assert inner_seen > 50 and boundary_seen > 200


def test_crossover_rate_is_the_fraction_of_pairs_crossed():
    rng = np.random.default_rng(5)
    pop = np.repeat(np.arange(200.0)[:, None], SPEC.total_genes, axis=1)
    out = ops.cx_population(SPEC, pop, 0.6, rng)
    crossed = [not np.array_equal(out[k], pop[k]) for k in range(0, 200, 2)]
    assert abs(np.mean(crossed) - 0.6) < 5 * np.sqrt(0.24 / 100)
    assert np.array_equal(np.sort(out, axis=0), np.sort(pop, axis=0))  # genes only move


def test_mutation_rate_measured_and_domains_kept():
    rng = np.random.default_rng(6)
    pop = gn.random_population(SPEC, 2000, rng)
    out, mask = ops.mut_redraw(SPEC, pop, 0.001, rng)
    n = mask.size
    assert abs(mask.mean() - 0.001) < 5 * np.sqrt(0.001 * 0.999 / n)
    assert np.array_equal(out[~mask], pop[~mask])  # only the drawn genes change
    changed = (out != pop).mean()
    assert 0.0003 < changed <= mask.mean()  # a redraw may land on the old value
    for row in out[:200]:
        gn.check_genes(SPEC, row)
    # at rate 1, mutation is a fresh draw: P(w = 0) = 1/2 outside units, never inside
    out, _ = ops.mut_redraw(SPEC, pop, 1.0, rng)
    w = out[:, :SPEC.blocks[0].stop - 1]
    inside = SPEC.kinds[:w.shape[1]] == gn.KIND_W_MULT_UNIT
    assert np.all(w[:, inside] > 0)
    assert abs((w[:, ~inside] == 0).mean() - 0.5) < 5 * np.sqrt(0.25 / w[:, ~inside].size)
    real = out[:, SPEC.kinds == gn.KIND_REAL]
    assert real.max() <= gn.REAL_GENE_MAX


def test_parsimony_charges_size_within_the_fitness_range():
    f = np.array([1.0, 2.0, 3.0])
    adj = ops.parsimony_adjust(f, [100, 50, 0], 0.1)
    assert np.allclose(adj, [1.0 - 0.2, 2.0 - 0.1, 3.0])
    assert np.array_equal(ops.parsimony_adjust(f, [1, 2, 3], 0.0), f)


@pytest.mark.parametrize("fn", [
    lambda r: ops.sel_remainder_stochastic(np.array([0.5, 1.5, 1.0]), 3, r),
    lambda r: ops.sel_tournament([1.0, 3.0, 2.0], 5, r),
    lambda r: ops.cx_block_cuts(SPEC, r),
])
def test_operators_are_reproducible_from_the_generator(fn):
    a = fn(np.random.default_rng(9))
    b = fn(np.random.default_rng(9))
    assert np.array_equal(a, b)
