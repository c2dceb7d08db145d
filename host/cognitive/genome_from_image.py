"""A gait image back to a chromosome that builds it (`nervo evolve --from GAIT`).

A gait image keeps what the board runs: the CPG parameters in Q16.16 and each feed_i() as
compiled bytecode (docs/gait_format.md). A run's genes are not in it, but they can be found
again, because every step from genes to image is known (nervo.host.gait.gait_build):

- **programs**: the bytecode decompiles to the simplified expression (gp_compiler.decompile),
  which is written back into the full tree of the spec's height. Every node sits as low as its
  subtree allows (a sensor terminal is always a leaf gene); a function node is lifted to its
  slot by ``+ (Z)`` pads, Z a tree that folds to 0 made of one run constant (c - c, then
  Z - Z), which the compiler removes. A literal the compiler folded from the run's constants
  is found again as a tree of those constants with the same value (searched up to 4 levels).
  The unused right subtree of H and Max gets terminal 0 and function 0.
- **CPG blocks**: w_ij = m_ij * s_w with integer multipliers m in [0, 3] and one real scale per
  block (docs/thesis.md section 3); T and tau likewise, then clamped and multiplied by the
  run's time scale. Each block's scale is searched among the values that give its entries,
  then every entry's multiplier is the one that reproduces it; a clamped tau depends on T
  before it is rounded, so T's scale is the one tau fits with.

The result is checked by building the image from it: byte for byte, or (the order of + and *
operands, or the subtrees shared, differing) the same CPG bytes and programs with the same
canonical form, which compute the same values on every input. When none is found (a program
deeper than the height, an image not made by nervo evolve) NotAGenome says which part. The
genes are one valid chromosome of the spec (genome.check_genes).
"""
from __future__ import annotations

import numpy as np

from nervo.host import fixed
from nervo.host.cognitive import genome as gn
from nervo.host.cognitive import gp_tree
from nervo.host.cognitive.gp_compiler import compile_program, decompile
from nervo.host.errors import InputError

# levels of constant trees tabulated for a folded literal (4, 80, ~19000 values); one more
# level is searched from the top table (_literal_one_level_up)
LITERAL_SEARCH_LEVELS = 3


class NotAGenome(InputError):
    """The image is not one a chromosome of this spec builds."""


# --- programs ------------------------------------------------------------------------------
class _Encoder:
    """Writes one simplified expression into the full tree of a given height (genes)."""

    def __init__(self, spec: gn.GenomeSpec, consts_q16: list[int]):
        self.spec = spec
        self.fn_index = {f: k for k, f in enumerate(spec.functions)}
        self.n_sensor = spec.n_sensor_terminals
        self.consts_q16 = [int(v) for v in consts_q16]
        self.pad_const = 0   # which constant the pads fold (the order of + and * operands
        #                      follows when a literal first appears: program_genes tries each)
        self._literals = self._literal_tables()

    # a tree is ("leaf", k) or (function, left, right)
    def _literal_tables(self) -> list[dict[int, tuple]]:
        """value -> a tree of the run's constants that folds to it, one table per level."""
        tables = [{}]
        for k, v in enumerate(self.consts_q16):
            tables[0].setdefault(v, ("leaf", self.n_sensor + k))
        for _ in range(1, LITERAL_SEARCH_LEVELS):
            prev, cur = tables[-1], {}
            items = list(prev.items())
            for fname in self.spec.functions:
                if fname in gp_tree.UNARY:
                    for va, ta in items:
                        v = fixed.step(va) if fname == "H" else fixed.relu(va)
                        cur.setdefault(v, (fname, ta, ta))
                    continue
                fn = {"+": fixed.add, "-": fixed.sub, "*": fixed.mul}[fname]
                for va, ta in items:
                    for vb, tb in items:
                        cur.setdefault(fn(va, vb), (fname, ta, tb))
            if 0 in prev and "+" in self.fn_index:          # v + 0 = v: the lower level's too
                for v, t in prev.items():
                    cur.setdefault(v, ("+", t, prev[0]))
            tables.append(cur)
        return tables

    def filler(self, level: int) -> tuple:
        """Any tree of the level (dead code): terminal 0, function 0."""
        if level == 0:
            return ("leaf", 0)
        sub = self.filler(level - 1)
        return (self.spec.functions[0], sub, sub)

    def literal(self, value: int, level: int) -> tuple:
        value = int(value)
        for lv in range(min(level, LITERAL_SEARCH_LEVELS - 1), -1, -1):
            t = self._literals[lv].get(value)
            if t is not None:
                return self._raise(t, lv, level)
        if level >= LITERAL_SEARCH_LEVELS:
            t = self._literal_one_level_up(value)
            if t is not None:
                return self._raise(t, LITERAL_SEARCH_LEVELS, level)
        raise NotAGenome(f"the literal {value / 65536:.6g} is not a tree of the run's constants "
                         f"of at most {LITERAL_SEARCH_LEVELS + 1} levels")

    def literal_level(self, value: int) -> int:
        """The lowest level of a tree of constants with this value (0 for a constant)."""
        for lv, table in enumerate(self._literals):
            if int(value) in table:
                return lv
        if self._literal_one_level_up(int(value)) is not None:
            return LITERAL_SEARCH_LEVELS
        raise NotAGenome(f"the literal {value / 65536:.6g} is not a tree of the run's constants "
                         f"of at most {LITERAL_SEARCH_LEVELS + 1} levels")

    def _literal_one_level_up(self, value: int) -> tuple | None:
        """f(a, b) == value with a, b in the top table: b solved from a (+, -, *)."""
        top = self._literals[-1]
        for va, ta in top.items():
            if "+" in self.fn_index:
                tb = top.get(value - va)
                if tb is not None and fixed.add(va, value - va) == value:
                    return ("+", ta, tb)
            if "-" in self.fn_index:
                tb = top.get(va - value)
                if tb is not None and fixed.sub(va, va - value) == value:
                    return ("-", ta, tb)
            if "*" in self.fn_index and va:
                guess = int(round(value * 65536 / va))
                for vb in (guess, guess - 1, guess + 1, guess - 2, guess + 2):
                    tb = top.get(vb)
                    if tb is not None and fixed.mul(va, vb) == value:
                        return ("*", ta, tb)
        return None

    def zero(self, level: int) -> tuple:
        """A tree of the level (>= 1) that folds to 0 and makes no literal but c_pad and 0:
        c_pad - c_pad, then Z - Z above it."""
        if level == 1:
            leaf = ("leaf", self.n_sensor + self.pad_const)
            return ("-", leaf, leaf)
        z = self.zero(level - 1)
        return ("-", z, z)

    def _raise(self, tree: tuple, at: int, level: int) -> tuple:
        """A tree of level `at` (>= 1 to move: no leaf folds to 0) lifted to `level` by `+ 0`
        pads."""
        while at < level:
            if at == 0:
                raise NotAGenome("a leaf would sit above the leaf level, where no pad of this "
                                 "encoder fits")
            if "+" not in self.fn_index or "-" not in self.fn_index:
                raise NotAGenome("padding needs the functions + and -")
            tree = ("+", tree, self.zero(at))
            at += 1
        return tree

    def encode(self, expr: gp_tree.Expr, level: int) -> tuple:
        """The expression as a tree of `level`: each node as low as its subtree allows (a leaf
        under its parent, which is how the compiler's simplification leaves it), lifted to its
        slot by `+ (K - K)` pads above it."""
        nodes = expr.dag.nodes
        natural: dict[int, int] = {}

        def lowest(nid: int) -> int:
            if nid not in natural:
                node = nodes[nid]
                if node[0] == "imm" or (node[0] == "term" and node[1] >= self.n_sensor):
                    natural[nid] = self.literal_level(
                        node[1] if node[0] == "imm" else
                        self.consts_q16[node[1] - self.n_sensor])
                elif node[0] == "term":
                    natural[nid] = 0
                else:
                    natural[nid] = 1 + max(lowest(c) for c in node[1:])
            return natural[nid]

        def enc(nid: int, lv: int) -> tuple:
            node = nodes[nid]
            if node[0] == "term":
                k = int(node[1])
                if k >= self.n_sensor:
                    return self.literal(self.consts_q16[k - self.n_sensor], lv)
                if lv:
                    raise NotAGenome(f"the sensor terminal t{k} would sit {lv} levels above "
                                     f"the leaves, where no pad of this encoder fits")
                return ("leaf", k)
            if node[0] == "imm":
                return self.literal(int(node[1]), lv)
            if lv < lowest(nid):
                raise NotAGenome("the expression is deeper than the tree height")
            if node[0] not in self.fn_index:
                raise NotAGenome(f"function {node[0]} is not in the run's set")
            if lv > lowest(nid):
                return self._raise(enc(nid, lv - 1), lv - 1, lv)
            left = enc(node[1], lv - 1)
            right = self.filler(lv - 1) if node[0] in gp_tree.UNARY else enc(node[2], lv - 1)
            return (node[0], left, right)

        return enc(expr.root, level)

    def genes(self, tree: tuple) -> np.ndarray:
        h = self.spec.height
        offs = gp_tree._level_offsets(h)
        g = np.zeros(self.spec.program_genes, dtype=np.float64)

        def put(t: tuple, lv: int, k: int) -> None:
            if lv == 0:
                g[k] = t[1]
                return
            g[offs[lv] + k] = self.fn_index[t[0]]
            put(t[1], lv - 1, 2 * k)
            put(t[2], lv - 1, 2 * k + 1)

        put(tree, h - 1, 0)
        return g


def canonical_form(expr: gp_tree.Expr):
    """The expression as a nested tuple with the operands of + and * in a fixed order: two
    programs with the same canonical form compute the same value on every input, bit for bit
    (saturating + and * commute exactly; sharing with TEE and LOAD changes no value)."""
    nodes, memo = expr.dag.nodes, {}

    def canon(nid: int):
        if nid not in memo:
            node = nodes[nid]
            if node[0] in ("term", "imm"):
                memo[nid] = node
            else:
                args = [canon(c) for c in node[1:]]
                if node[0] in ("+", "*"):
                    args.sort(key=repr)
                memo[nid] = (node[0], *args)
        return memo[nid]

    return canon(expr.root)


def program_genes(spec: gn.GenomeSpec, code: bytes, consts_q16: list[int]) -> tuple[np.ndarray, bool]:
    """One program's genes whose compiled form is `code`, and whether it is byte for byte
    (else it computes the same value with + and * operands in another order, or shares other
    subtrees); NotAGenome when none is found."""
    enc = _Encoder(spec, consts_q16)
    n_sensor = spec.n_sensor_terminals
    try:
        expr = decompile(bytes(code), n_sensor)
    except ValueError as exc:
        raise NotAGenome(f"the program does not decompile: {exc}") from None
    first = None
    for pad in range(gn.N_CONSTS):
        enc.pad_const = pad
        genes = enc.genes(enc.encode(expr, spec.height - 1))
        got = compile_program(genes, spec.functions, spec.n_terminals, consts_q16).code
        if got == bytes(code):
            return genes, True
        first = (genes, got) if first is None else first
    genes, got = first
    if canonical_form(decompile(got, n_sensor)) == canonical_form(expr):
        return genes, False
    raise NotAGenome("the program, encoded again, computes something else")


# --- CPG blocks -----------------------------------------------------------------------------
def _q16(values) -> np.ndarray:
    return fixed.to_q16(np.asarray(values, dtype=np.float64)).astype(np.int64)


def _scales(targets_q16: np.ndarray, forward, mult_lo: np.ndarray, time_scale: float = 1.0):
    """Every (scale, multipliers) found with forward(m * scale) == targets (Q16, elementwise),
    best candidates first. forward maps the raw products to the image's Q16 values; mult_lo:
    each entry's lowest multiplier (0 where a zero weight is allowed); time_scale: what forward
    multiplies by. Candidates: every entry's value over the time scale and each multiplier,
    moved by up to a few Q16 steps over the time scale either way (the raw value is rounded
    to Q16 before it is scaled), then a sweep of the whole gene range (blocks whose every entry
    is clamped)."""
    targets_q16 = np.asarray(targets_q16, dtype=np.int64)
    mults = np.arange(1, gn.MULT_MAX + 1, dtype=np.float64)
    zero_ok = (mult_lo == 0) & (targets_q16 == 0)

    def fit(s):
        got = forward(np.outer(np.ones(len(targets_q16)), mults) * s)  # (n, 3)
        best = np.full(len(targets_q16), -1)
        for j in range(len(mults) - 1, -1, -1):
            best = np.where(got[:, j] == targets_q16, j + 1, best)
        best = np.where(zero_ok, 0, best)
        return best.astype(np.float64) if (best >= 0).all() else None

    tried = set()
    reach = int(np.ceil(1.0 / time_scale)) + 1
    cands = []
    # the largest values pin the scale best; steps of 1/8 of a Q16 step over the multiplier
    for t in sorted(set(int(v) for v in targets_q16 if v != 0), key=abs, reverse=True)[:3]:
        for m in mults:
            base = abs(t) / 65536.0 / time_scale / m
            cands += [base + nudge * 2.0 ** -19 / m
                      for nudge in sorted(range(-8 * reach, 8 * reach + 1), key=abs)]
    cands += list(np.geomspace(gn.REAL_GENE_MIN, gn.REAL_GENE_MAX, 4000))
    for s in cands:
        if not gn.REAL_GENE_MIN <= s <= gn.REAL_GENE_MAX or s in tried:
            continue
        tried.add(s)
        m = fit(s)
        if m is not None:
            yield float(s), m


def _solve_scale(targets_q16, forward, mult_lo, time_scale: float = 1.0):
    for found in _scales(targets_q16, forward, mult_lo, time_scale):
        return found
    raise NotAGenome("no scale and multipliers in the genome's ranges give the block's values")


def genome_of_image(spec: gn.GenomeSpec, image, manifest, *, time_scale: float,
                    step_us: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """(genes, consts, exact): a chromosome of `spec` and the run's 4 constants that build
    `image` (a GaitImage) as the evaluator builds it (gait_build.build_gait_image, then
    scale_time_constants with time_scale). exact: byte for byte; else the same CPG bytes and
    programs that compute the same values (canonical_form). Raises NotAGenome saying which
    part does not fit."""
    from nervo.host.gait import gait_build

    if image.n_neurons != spec.n_neurons or image.n_terminals != spec.n_sensor_terminals:
        raise NotAGenome(f"the gait has {image.n_neurons} neurons and {image.n_terminals} "
                         f"terminals; the run's genome has {spec.n_neurons} and "
                         f"{spec.n_sensor_terminals}")
    consts = np.asarray(gait_build.consts_float(image), dtype=np.float64)
    consts_q16 = [int(v) for v in _q16(consts)]
    n = spec.n_neurons
    genes = np.zeros(spec.total_genes, dtype=np.float64)
    exact = True
    for i, code in enumerate(image.programs):
        try:
            genes[spec.program_slice(i)], same_bytes = program_genes(spec, code, consts_q16)
        except NotAGenome as exc:
            raise NotAGenome(f"program {i}: {exc}") from None
        exact = exact and same_bytes

    ts = float(time_scale)
    snap = lambda x: fixed.from_q16(fixed.to_q16(x))  # noqa: E731  (GaitImage's grid)
    wb, Tb, taub = spec.blocks[0], spec.blocks[1], spec.blocks[2]
    # w: no clamp, no time scale
    ii, jj = np.array(spec.weight_pairs()).T
    w_img = _q16(np.asarray(image.w, dtype=np.float64))[ii, jj]
    lo = np.where(spec.kinds[wb.start:wb.stop - 1] == gn.KIND_W_MULT, 0, 1)
    s_w, m_w = _solve_scale(w_img, lambda raw: _q16(snap(raw)), lo)
    genes[wb.start:wb.stop - 1], genes[wb.stop - 1] = m_w, s_w

    # what the image holds for raw products: decode's tau clamp, the image's Q16 grid, then
    # scale_time_constants
    def t_final(raw):
        return gait_build.scaled_T(snap(raw), ts, step_us)

    def tau_final(raw, T_raw, T_img_f):
        t_raw = T_raw[:, None] if raw.ndim == 2 else T_raw
        t_img = T_img_f[:, None] if raw.ndim == 2 else T_img_f
        return gait_build.scaled_tau(snap(gn.clamp_tau(raw, t_raw)), t_img, ts, step_us)

    # a clamped tau depends on T before it is rounded: T's scale is the one tau fits with
    T_img, tau_img = _q16(image.T_s), _q16(image.tau_s)
    for tries, (s_T, m_T) in enumerate(_scales(T_img, lambda raw: _q16(t_final(raw)), np.ones(n),
                                               ts)):
        T_raw = m_T * s_T
        T_img_f = t_final(T_raw)
        fwd = lambda raw: _q16(tau_final(raw, T_raw, T_img_f))  # noqa: E731
        found = next(_scales(tau_img, fwd, np.ones(n), ts), None)
        if found is not None or tries >= 200:
            break
    else:
        raise NotAGenome("no scale and multipliers in the genome's ranges give T")
    if found is None:
        raise NotAGenome("no scale and multipliers in the genome's ranges give tau with T")
    s_tau, m_tau = found
    genes[Tb.start:Tb.stop - 1], genes[Tb.stop - 1] = m_T, s_T
    genes[taub.start:taub.stop - 1], genes[taub.stop - 1] = m_tau, s_tau
    genes[spec.blocks[3].start] = image.u0
    genes[spec.blocks[4].start] = image.b

    try:
        gn.check_genes(spec, genes)
    except ValueError as exc:
        raise NotAGenome(f"the genes found are not a valid chromosome: {exc}") from None
    built = gait_build.build_gait_image(spec, genes, consts, manifest, step_us=step_us)[0]
    built = gait_build.scale_time_constants(built, ts)
    if not exact:
        built.programs = list(image.programs)   # the programs are checked above
    if built.to_bytes() != image.to_bytes():
        raise NotAGenome("the genes found build a different image (CPG parameters)")
    return genes, consts, exact
