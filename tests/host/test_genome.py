"""The genome codec (docs/thesis.md section 3): layout, gene domains, decoding, figures of section
4."""
import json

import numpy as np
import pytest

from nervo.host.cognitive import genome as gn
from nervo.cli import main

# docs/thesis.md section 4: (neurons, parameter genes, total genes, terminals) at height 10.
THESIS_FIGURES = {
    "humanoid": (10, 115, 10345, 36),
    "cheetah": (12, 161, 12437, 40),
    "frog": (8, 77, 8261, 34),
    "luxo": (4, 25, 4117, 25),
    "luxo-2": (4, 25, 4117, 25),
}


@pytest.mark.parametrize("body", sorted(THESIS_FIGURES))
def test_genome_figures_match_the_thesis_bodies(body):
    n, param, total, t = THESIS_FIGURES[body]
    fig = gn.genome_figures(*gn.THESIS_BODIES[body], 10)
    assert fig == {"neurons": n, "param_genes": param, "program_genes": 1023,
                   "total_genes": total, "terminals": t, "tree_height": 10}
    spec = gn.GenomeSpec.for_thesis_body(body)
    assert spec.total_genes == total and spec.param_genes == param


def test_genome_info_cli_prints_the_thesis_humanoid(capsys):
    assert main(["genome-info", "humanoid", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["neurons"], out["param_genes"], out["program_genes"], out["total_genes"],
            out["terminals"], out["tree_height"]) == (10, 115, 1023, 10345, 36, 10)


def test_genome_info_cli_refuses_an_unknown_body(capsys):
    assert main(["genome-info", "no-such-body"]) == 1
    assert "thesis bodies" in capsys.readouterr().err


def test_layout_blocks_and_kinds():
    spec = gn.GenomeSpec(4, 9, 3)
    names = [b.name for b in spec.blocks]
    assert names == ["w", "T", "tau", "u0", "b", "feed0", "feed1", "feed2", "feed3"]
    assert [b.size for b in spec.blocks] == [13, 5, 5, 1, 1, 7, 7, 7, 7]
    assert spec.blocks[-1].stop == spec.total_genes == 16 + 4 + 5 + 4 * 7
    k = spec.kinds
    pairs = spec.weight_pairs()
    for g, (i, j) in enumerate(pairs):
        assert k[g] == (gn.KIND_W_MULT_UNIT if i // 2 == j // 2 else gn.KIND_W_MULT)
    assert k[12] == gn.KIND_REAL  # the weights' scale gene
    f0 = spec.program_slice(0)
    assert list(k[f0]) == [gn.KIND_TERMINAL] * 4 + [gn.KIND_FUNCTION] * 3


def test_w_is_zero_half_the_time_outside_units_and_never_inside():
    spec = gn.GenomeSpec(6, 10, 2)
    pop = gn.random_population(spec, 4000, np.random.default_rng(0))
    w = pop[:, :spec.blocks[0].stop - 1]
    inside = spec.kinds[:w.shape[1]] == gn.KIND_W_MULT_UNIT
    assert inside.sum() == 6  # 3 units, both directions
    assert np.all(w[:, inside] > 0)
    zero = (w[:, ~inside] == 0).mean()
    n = w[:, ~inside].size
    assert abs(zero - 0.5) < 5 * np.sqrt(0.25 / n)
    nonzero = w[:, ~inside][w[:, ~inside] > 0]
    assert set(np.unique(nonzero)) == {1.0, 2.0, 3.0}
    assert set(np.unique(w[:, inside])) == {1.0, 2.0, 3.0}


def test_real_genes_stay_at_most_15_and_other_multipliers_positive():
    spec = gn.GenomeSpec(4, 9, 3)
    pop = gn.random_population(spec, 2000, np.random.default_rng(1))
    real = pop[:, spec.kinds == gn.KIND_REAL]
    assert real.max() <= gn.REAL_GENE_MAX and real.min() >= gn.REAL_GENE_MIN
    assert real.max() > 14.5  # the whole range is used
    mult = pop[:, spec.kinds == gn.KIND_MULT]
    assert set(np.unique(mult)) == {1.0, 2.0, 3.0}
    for row in pop[:50]:
        gn.check_genes(spec, row)


def test_tau_is_kept_within_a_tenth_and_a_half_of_T():
    spec = gn.GenomeSpec(4, 9, 3)
    pop = gn.random_population(spec, 500, np.random.default_rng(2))
    clamped_low = clamped_high = 0
    for row in pop:
        d = gn.decode(spec, row)
        assert np.all(d.tau_s >= 0.1 * d.T_s - 1e-12) and np.all(d.tau_s <= 0.5 * d.T_s + 1e-12)
        clamped_low += np.isclose(d.tau_s, 0.1 * d.T_s).sum()
        clamped_high += np.isclose(d.tau_s, 0.5 * d.T_s).sum()
    assert clamped_low > 0 and clamped_high > 0  # both bounds are exercised


def test_decode_by_hand():
    spec = gn.GenomeSpec(2, 5, 2)  # w: 2 multipliers + scale; T, tau: 2 + scale; u0; b
    genes = np.array([1, 3, 0.5,    2, 1, 0.3,    3, 1, 0.2,   1.25, 2.5,
                      0, 4, 2,      1, 3, 0], dtype=float)
    d = gn.decode(spec, genes)
    assert np.allclose(d.w, [[0, 0.5], [1.5, 0]])
    assert np.allclose(d.T_s, [0.6, 0.3])  # the thesis's example: multiplier 2, scale 0.3
    # tau_raw = 0.6 and 0.2: 0.6 is above 0.5 * 0.6 = 0.3, 0.2 above 0.5 * 0.3 = 0.15
    assert np.allclose(d.tau_s, [0.3, 0.15])
    assert (d.u0, d.b) == (1.25, 2.5)
    assert [list(p) for p in d.programs] == [[0, 4, 2], [1, 3, 0]]


def test_check_genes_names_the_bad_gene():
    spec = gn.GenomeSpec(2, 5, 2)
    genes = gn.random_population(spec, 1, np.random.default_rng(3))[0]
    genes[spec.program_slice(0).start] = 5  # terminal index t = 5 is out of range
    with pytest.raises(ValueError, match="gene 11"):
        gn.check_genes(spec, genes)


def test_random_constants_are_exact_in_q16():
    c = gn.random_constants(np.random.default_rng(4))
    assert c.shape == (4,)
    assert np.all(c * 65536 == np.round(c * 65536)) and np.all(np.abs(c) <= 1)
