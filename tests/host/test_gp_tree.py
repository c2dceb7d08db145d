"""Program decoding, reference evaluation, simplification and printing (docs/thesis.md section
3)."""
import json

import numpy as np
import pytest

from nervo.host import fixed
from nervo.host.cognitive import gp_tree
from nervo.cli import main

F = ("+", "-", "*", "H", "Max")


def q(values):
    return fixed.to_q16(np.asarray(values, dtype=float))


def test_thesis_example_decodes_to_5():
    genes = [3, 0, 1, 3, 0, 2, 1]
    fs = ("+", "-", "*")
    terms = q([5, 1, 0, 4, 7])
    assert gp_tree.eval_full_tree_q16(genes, fs, terms) == fixed.to_q16(5.0)
    expr = gp_tree.decode_tree(genes, fs, 5)
    # leaves 4, 5, 1, 4; level 1: 4 + 5 and 1 * 4; root: minus
    assert gp_tree.format_expr(expr, ["5", "1", "0", "4", "7"]) == "4 + 5 - 1 * 4"
    assert gp_tree.eval_expr_q16(expr, terms) == fixed.to_q16(5.0)


def test_gp_eval_cli_prints_value_and_expression(capsys):
    argv = ["gp", "eval", "--genes", "3,0,1,3,0,2,1", "--terminals", "5,1,0,4,7",
            "--functions", "+,-,*", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["value"] == 5.0
    assert out["expression"] == "t3 + t0 - t1 * t3"


def test_gp_eval_cli_rejects_a_gene_count_that_is_not_a_tree(capsys):
    assert main(["gp", "eval", "--genes", "0,0,1,1", "--terminals", "1,2"]) == 1
    assert "2^h - 1" in capsys.readouterr().err


def test_h_and_max_take_the_left_argument_and_ignore_the_right_subtree():
    terms = q([-2.0, 3.0, 0.0])
    # h = 2: leaves t0, t1; root gene 3 = H, 4 = Max
    assert gp_tree.eval_full_tree_q16([0, 1, 3], F, terms) == 0           # H(-2)
    assert gp_tree.eval_full_tree_q16([1, 0, 3], F, terms) == fixed.ONE   # H(3)
    assert gp_tree.eval_full_tree_q16([2, 0, 3], F, terms) == fixed.ONE   # H(0) = 1
    assert gp_tree.eval_full_tree_q16([0, 1, 4], F, terms) == 0           # Max(-2)
    assert gp_tree.eval_full_tree_q16([1, 0, 4], F, terms) == q(3.0)      # Max(3)
    # h = 3: root H over (t1 * t1), right subtree (t0 - t2) is dead: change it, same value
    base = [1, 1, 0, 2, 2, 1, 3]
    other = [1, 1, 2, 0, 2, 0, 3]
    assert gp_tree.eval_full_tree_q16(base, F, terms) == gp_tree.eval_full_tree_q16(other, F, terms)
    expr = gp_tree.decode_tree(base, F, 3)
    assert gp_tree.format_expr(expr) == "H(t1 * t1)"
    assert list(gp_tree.live_node_counts(np.array([base, [0, 1, 2, 0, 0, 0, 0]]), F)) == [4, 7]


def test_hand_built_tree_of_height_4():
    # leaves: t0 t1 t2 t3 t0 t0 t1 t2; level 1: +, -, Max, *; level 2: *, -; root +
    genes = [0, 1, 2, 3, 0, 0, 1, 2,  0, 1, 4, 2,  2, 1,  0]
    vals = [1.5, -2.0, 0.25, 4.0]
    t0, t1, t2, t3 = vals
    want = (t0 + t1) * (t2 - t3) + (max(t0, 0) - t1 * t2)
    got = fixed.from_q16(gp_tree.eval_full_tree_q16(genes, F, q(vals)))
    assert got == pytest.approx(want, abs=1e-4)
    expr = gp_tree.decode_tree(genes, F, 4)
    assert gp_tree.format_expr(expr) == "(t0 + t1) * (t2 - t3) + (Max(t0) - t1 * t2)"


def test_saturation_matches_fixed():
    big = fixed.Q16_MAX
    terms = np.array([big, big, -big], dtype=np.int64)
    assert gp_tree.eval_full_tree_q16([0, 1, 0], F, terms) == fixed.Q16_MAX
    assert gp_tree.eval_full_tree_q16([2, 0, 2], F, terms) == fixed.Q16_MIN
    assert gp_tree.eval_full_tree_q16([2, 2, 2], F, terms) == fixed.Q16_MAX


def test_simplify_is_exact_on_random_programs():
    rng = np.random.default_rng(7)
    for trial in range(30):
        h = int(rng.integers(2, 9))
        t = int(rng.integers(2, 6))
        leaves = 1 << (h - 1)
        genes = np.concatenate([rng.integers(0, t, leaves), rng.integers(0, 5, leaves - 1)])
        known = {k: int(fixed.to_q16(rng.choice([0.0, 1.0, -0.5, 2.0]))) for k in range(t)
                 if rng.random() < 0.5}
        expr = gp_tree.simplify(gp_tree.decode_tree(genes, F, t), known)
        for _ in range(10):
            terms = rng.integers(-4 << 16, 4 << 16, t)
            terms[rng.random(t) < 0.2] = fixed.Q16_MAX
            for k, v in known.items():
                terms[k] = v
            assert gp_tree.eval_expr_q16(expr, terms) == gp_tree.eval_full_tree_q16(genes, F, terms)


def test_simplify_rules():
    t = 3
    one = fixed.ONE
    # x - x = 0: genes leaves t0 t0, root '-'
    e = gp_tree.simplify(gp_tree.decode_tree([0, 0, 1], F, t))
    assert gp_tree.format_expr(e) == "0"
    # x * 1 = x with t2 known to be 1
    e = gp_tree.simplify(gp_tree.decode_tree([0, 2, 2], F, t), {2: one})
    assert gp_tree.format_expr(e) == "t0"
    # H(Max(x)) = 1: leaves t0 t1 t0 t1, level 1: Max, +; root H
    e = gp_tree.simplify(gp_tree.decode_tree([0, 1, 0, 1, 4, 0, 3], F, t))
    assert gp_tree.format_expr(e) == "1"
    # t1 + t0 and t0 + t1 are one node: (t0 + t1) - (t1 + t0) = 0
    e = gp_tree.simplify(gp_tree.decode_tree([0, 1, 1, 0, 0, 0, 1], F, t))
    assert gp_tree.format_expr(e) == "0"


def test_format_keeps_parentheses_where_needed():
    # t0 - (t1 - t2): leaves t0 t0 t1 t2; level 1: Max(t0)... use '+' then '-'
    expr = gp_tree.decode_tree([0, 0, 1, 2, 4, 1, 1], F, 3)
    assert gp_tree.format_expr(expr, ["a", "b", "c"]) == "Max(a) - (b - c)"
