"""The GP compiler: compiled program == full tree, bit for bit, through the C VM."""
import numpy as np
import pytest

from nervo import _nvcore
from nervo.host import fixed
from nervo.host.cognitive import gp_compiler, gp_tree
from nervo.host.cognitive.genome import GenomeSpec, draw_genes

F = ("+", "-", "*", "H", "Max")


def random_program(rng, t, h=10):
    spec = GenomeSpec(2, t, h)
    sl = spec.program_slice(0)
    return draw_genes(spec, np.arange(sl.start, sl.stop), rng).astype(np.int64)


def terminal_rows(rng, n_sensor, rows=128):
    terms = rng.integers(-3 << 16, 3 << 16, (rows, n_sensor)).astype(np.int64)
    special = np.array([0, fixed.ONE, -fixed.ONE, fixed.Q16_MAX, fixed.Q16_MIN, 1, -1])
    k = min(32, rows // 4)
    terms[:k] = rng.choice(special, (k, n_sensor))
    return terms.astype(np.int32)


@pytest.mark.parametrize("t", [36, 8, 5])
def test_compiled_and_naive_equal_the_full_tree_bit_for_bit(t):
    rng = np.random.default_rng(t)
    for _ in range(12):
        genes = random_program(rng, t)
        consts = [int(v) for v in fixed.to_q16(rng.uniform(-1, 1, 4))]
        terms = terminal_rows(rng, t - 4)
        full_terms = np.concatenate([terms, np.tile(consts, (terms.shape[0], 1))], axis=1)
        ref = gp_tree.eval_full_tree_q16(genes, F, full_terms)
        cp = gp_compiler.compile_program(genes, F, t, consts)
        naive = gp_compiler.naive_program(genes, F, t)
        err, text, n_ops, depth, _ = _nvcore.vm_verify(cp.code, t - 4)
        assert err == 0, text
        assert n_ops == cp.size.ops and depth == cp.size.max_depth
        assert np.array_equal(_nvcore.vm_run_many(cp.code, terms, consts), ref)
        assert np.array_equal(_nvcore.vm_run_many(naive, terms, consts), ref)
        s = cp.size
        assert s.bytes <= s.naive_bytes <= s.full_bytes == 1535
        assert s.ops <= s.naive_ops <= s.full_ops == 1023


def test_compiled_without_known_constants_uses_push_const():
    # h = 2: leaves t0 and the first constant (index t - 4 = 1), root '+'
    cp = gp_compiler.compile_program([0, 1, 0], F, 5, None)
    assert cp.code == bytes([0x01, 0, 0x02, 0, 0x10])
    assert _nvcore.vm_run(cp.code, [fixed.ONE], [fixed.ONE, 0, 0, 0]) == 2 * fixed.ONE


def test_constants_fold_and_a_lone_constant_stays_push_const():
    consts = [fixed.to_q16(0.5), fixed.to_q16(-2.0), 0, fixed.ONE]
    # t = 6: indices 0, 1 are sensors, 2..5 the constants c0..c3.
    genes = [2, 3, 0, 0, 2, 1, 0]  # leaves c0, c1, t0, t0; level 1: *, -; root +
    cp = gp_compiler.compile_program(genes, F, 6, consts)
    assert gp_compiler.disassemble(cp.code) == ["   0  PUSH_IMM -65536  ; -1"]  # -1 + 0
    genes = [2, 0, 5, 0, 0, 3, 0]  # leaves c0, t0, c3, t0; level 1: +, H; root +
    cp = gp_compiler.compile_program(genes, F, 6, consts)
    text = " ".join(gp_compiler.disassemble(cp.code))
    # H(c3) = H(1) = 1 folds to a literal equal to c3, emitted as PUSH_CONST 3, not PUSH_IMM
    assert "PUSH_CONST 0" in text and "PUSH_CONST 3" in text and "PUSH_IMM" not in text
    assert _nvcore.vm_run(cp.code, [fixed.ONE, 0], consts) == fixed.to_q16(2.5)


def test_repeated_subtrees_are_computed_once():
    # h = 4, t = 6: ((t0*t1 + t0*t1) - (t0*t1 * (t1 + t0)))... all over the same pair
    leaves = [0, 1, 0, 1, 0, 1, 1, 0]
    funcs = [2, 2, 2, 0,  0, 2,  1]
    genes = leaves + funcs
    cp = gp_compiler.compile_program(genes, F, 6, [0, 0, 0, 0])
    naive = gp_compiler.naive_program(genes, F, 6)
    assert cp.size.slots >= 1 and cp.size.bytes < len(naive)
    assert b"\x20" in cp.code and b"\x21" in cp.code
    rng = np.random.default_rng(0)
    terms = terminal_rows(rng, 2)
    ref = gp_tree.eval_full_tree_q16(genes, F, np.concatenate([terms, np.zeros((128, 4), int)], 1))
    assert np.array_equal(_nvcore.vm_run_many(cp.code, terms, [0, 0, 0, 0]), ref)


def test_decompile_gives_back_the_same_function():
    rng = np.random.default_rng(11)
    consts = [int(v) for v in fixed.to_q16(rng.uniform(-1, 1, 4))]
    for _ in range(5):
        genes = random_program(rng, 9, 7)
        cp = gp_compiler.compile_program(genes, F, 9, consts)
        expr = gp_compiler.decompile(cp.code, 5)
        for row in terminal_rows(rng, 5, 8):
            full = list(row) + consts
            assert gp_tree.eval_expr_q16(expr, full) == gp_tree.eval_full_tree_q16(genes, F, full)


def test_decompile_refuses_bad_bytes():
    for code in (b"\x10", b"\x01", b"\x99", b"\x21\x00", b"\x01\x00\x01\x00"):
        with pytest.raises(ValueError):
            gp_compiler.decompile(code, 4)


def test_a_program_too_big_for_the_vm_is_refused():
    rng = np.random.default_rng(5)
    leaves = rng.integers(0, 200, 2048)
    genes = np.concatenate([leaves, np.zeros(2047, np.int64)])  # all '+': nothing folds
    with pytest.raises(gp_compiler.CompileError, match="4096"):
        gp_compiler.compile_program(genes, F, 204, None)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

q16 = st.one_of(st.integers(-(2**31 - 1), 2**31 - 1), st.sampled_from(
    [0, 1, -1, fixed.ONE, -fixed.ONE, fixed.HALF, fixed.Q16_MAX, fixed.Q16_MIN]))


@st.composite
def programs(draw):
    h = draw(st.integers(1, 7))
    t = draw(st.integers(5, 8))
    leaves = 1 << (h - 1)
    genes = draw(st.lists(st.integers(0, t - 1), min_size=leaves, max_size=leaves))
    genes += draw(st.lists(st.integers(0, 4), min_size=leaves - 1, max_size=leaves - 1))
    consts = draw(st.lists(q16, min_size=4, max_size=4))
    terms = draw(st.lists(q16, min_size=t - 4, max_size=t - 4))
    return genes, t, consts, terms


@settings(max_examples=300, deadline=None)
@given(programs())
def test_compiled_equals_full_tree_on_any_terminals(case):
    genes, t, consts, terms = case
    ref = gp_tree.eval_full_tree_q16(genes, F, np.array(terms + consts, dtype=np.int64))
    cp = gp_compiler.compile_program(genes, F, t, consts)
    assert _nvcore.vm_run(cp.code, terms, consts) == ref
    assert _nvcore.vm_run(gp_compiler.naive_program(genes, F, t), terms, consts) == ref
