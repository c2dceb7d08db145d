"""feed_i() programs as trees: decoding, reference evaluation, simplification, printing.

A program of p = 2^h - 1 genes is a complete binary tree of height h (docs/thesis.md section 3):
the first 2^(h-1) genes are the leaves' terminal indices, left to right; the rest are function
indices, the level just above the leaves first (node k of that level combines leaves 2k and
2k+1), then the next level up, the root last. H and Max are unary and take the LEFT argument
(thesis table 3.2): their right subtree is dead code.

Arithmetic is Q16.16 as in the VM (nervo.host.fixed mirrors firmware/core/nv_fixed.h), so the
reference evaluation here is what the C VM must reproduce bit for bit.

Terminal indices k count the GP terminal set of t values, whose last 4 are the run's random
constants (docs/thesis.md section 2); simplification may fold those when their values are given.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nervo.host import fixed

UNARY = {"H", "Max"}
BINARY = {"+", "-", "*"}
KNOWN_FUNCTIONS = BINARY | UNARY


def parse_functions(text: str) -> tuple[str, ...]:
    """'+,-,*,H,Max' -> ('+', '-', '*', 'H', 'Max'); raises ValueError on an unknown name."""
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    aliases = {"max": "Max", "h": "H", "relu": "Max", "step": "H"}
    names = tuple(aliases.get(s.lower(), s) if s not in KNOWN_FUNCTIONS else s for s in names)
    bad = [s for s in names if s not in KNOWN_FUNCTIONS]
    if bad or not names:
        raise ValueError(f"unknown function(s) {bad or text!r}: use names from + - * H Max")
    return names


def height_for_genes(n_genes: int) -> int:
    """The tree height h whose program has n_genes = 2^h - 1 genes; ValueError otherwise."""
    h = (n_genes + 1).bit_length() - 1
    if h < 1 or (1 << h) - 1 != n_genes:
        raise ValueError(f"a program has 2^h - 1 genes (1, 3, 7, 15, ...); got {n_genes}")
    return h


def _level_offsets(height: int) -> list[int]:
    """Index in the program of the first gene of each level, level 0 = leaves."""
    offs, pos, width = [], 0, 1 << (height - 1)
    for _ in range(height):
        offs.append(pos)
        pos += width
        width //= 2
    return offs


def _check_program(genes: np.ndarray, n_terminals: int, n_functions: int) -> int:
    g = np.asarray(genes)
    h = height_for_genes(g.size)
    leaves = 1 << (h - 1)
    if g.size and (g[:leaves].min() < 0 or g[:leaves].max() >= n_terminals):
        raise ValueError(f"a leaf gene is outside [0, {n_terminals - 1}] (terminal indices)")
    if g.size > leaves and (g[leaves:].min() < 0 or g[leaves:].max() >= n_functions):
        raise ValueError(f"a function gene is outside [0, {n_functions - 1}]")
    return h


# --- reference evaluation of the full tree -------------------------------------------------
def _apply(name: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """One function on int64 arrays of Q16 values, saturating exactly as nv_fixed.h."""
    if name == "+":
        r = a + b
    elif name == "-":
        r = a - b
    elif name == "*":
        r = (a * b + fixed.HALF) >> 16  # |a*b| < 2^62: exact in int64
    elif name == "H":
        return np.where(a >= 0, fixed.ONE, 0).astype(np.int64)
    elif name == "Max":
        return np.where(a >= 0, a, 0)
    else:
        raise ValueError(f"unknown function {name!r}")
    return np.clip(r, fixed.Q16_MIN, fixed.Q16_MAX)


def eval_full_tree_q16(genes, functions, terminals_q16) -> np.ndarray:
    """Evaluate the complete tree, dead subtrees included, level by level.

    Args:
        genes: (p,) program genes.
        functions: function names in gene order.
        terminals_q16: (t,) or (S, t) int Q16 values of the whole GP terminal set (constants in
            the last 4 columns when the set has them).
    Returns:
        int64 Q16 value(s): a scalar for (t,) input, else shape (S,).
    """
    terms = np.asarray(terminals_q16, dtype=np.int64)
    single = terms.ndim == 1
    terms = np.atleast_2d(terms)
    g = np.asarray(genes, dtype=np.int64)
    h = _check_program(g, terms.shape[1], len(functions))
    offs = _level_offsets(h)
    vals = terms[:, g[:1 << (h - 1)]].T  # (leaves, S)
    for level in range(1, h):
        fn = g[offs[level]:offs[level] + vals.shape[0] // 2]
        left, right = vals[0::2], vals[1::2]
        out = np.empty_like(left)
        for f in np.unique(fn):
            rows = fn == f
            out[rows] = _apply(functions[f], left[rows], right[rows])
        vals = out
    res = vals[0]
    return int(res[0]) if single else res


def live_node_counts(programs: np.ndarray, functions) -> np.ndarray:
    """Nodes that dead-code removal keeps (the right subtrees of H and Max go), per program.

    Args:
        programs: (P, p) program genes. Returns (P,) int counts, vectorised over programs (the
        engine uses it for parsimony pressure every generation).
    """
    progs = np.atleast_2d(np.asarray(programs, dtype=np.int64))
    h = height_for_genes(progs.shape[1])
    offs = _level_offsets(h)
    unary = np.array([f in UNARY for f in functions], dtype=bool)
    live = np.ones((progs.shape[0], 1), dtype=bool)  # the root
    total = live.sum(axis=1).astype(np.int64)
    for level in range(h - 1, 0, -1):
        fn = progs[:, offs[level]:offs[level] + live.shape[1]]
        child = np.empty((progs.shape[0], live.shape[1] * 2), dtype=bool)
        child[:, 0::2] = live
        child[:, 1::2] = live & ~unary[fn]
        live = child
        total += live.sum(axis=1)
    return total


# --- the live tree as a hash-consed DAG ------------------------------------------------------
# Node tuples: ("term", k) a GP terminal index; ("imm", q16) a folded literal;
# (f, a) unary and (f, a, b) binary, a and b being node ids in the same Dag.


@dataclass
class Dag:
    """Hash-consed expression nodes: equal subtrees get one id (what the compiler shares)."""

    nodes: list[tuple] = field(default_factory=list)
    index: dict[tuple, int] = field(default_factory=dict)

    def add(self, node: tuple) -> int:
        nid = self.index.get(node)
        if nid is None:
            nid = len(self.nodes)
            self.nodes.append(node)
            self.index[node] = nid
        return nid

    def children(self, nid: int) -> tuple[int, ...]:
        node = self.nodes[nid]
        return () if node[0] in ("term", "imm") else node[1:]


@dataclass
class Expr:
    """A decoded program: a root id in a Dag."""

    dag: Dag
    root: int

    def uses(self) -> dict[int, int]:
        """How many times each node is referenced in the expanded tree (root: 1)."""
        order = self.topo_order()
        count = {self.root: 1}
        for nid in reversed(order):  # parents before children
            for c in self.dag.children(nid):
                count[c] = count.get(c, 0) + count[nid]
        return count

    def topo_order(self) -> list[int]:
        """Reachable ids, children before parents."""
        seen, order, stack = set(), [], [(self.root, False)]
        while stack:
            nid, done = stack.pop()
            if done:
                order.append(nid)
                continue
            if nid in seen:
                continue
            seen.add(nid)
            stack.append((nid, True))
            for c in reversed(self.dag.children(nid)):
                if c not in seen:
                    stack.append((c, False))
        return order

    def tree_size(self) -> int:
        """Nodes of the expanded tree (what a program without sharing executes)."""
        return sum(self.uses().values())


def decode_tree(genes, functions, n_terminals: int) -> Expr:
    """The live tree of a program: dead right subtrees of H and Max removed, nothing else."""
    g = np.asarray(genes, dtype=np.int64)
    h = _check_program(g, n_terminals, len(functions))
    offs = _level_offsets(h)
    dag = Dag()

    def build(level: int, k: int) -> int:
        if level == 0:
            return dag.add(("term", int(g[k])))
        f = functions[int(g[offs[level] + k])]
        left = build(level - 1, 2 * k)
        if f in UNARY:
            return dag.add((f, left))
        return dag.add((f, left, build(level - 1, 2 * k + 1)))

    return Expr(dag, build(h - 1, 0))


def simplify(expr: Expr, known_q16: dict[int, int] | None = None) -> Expr:
    """Rewrite with rules that hold bit for bit in saturating Q16.16 (nv_fixed.h).

    known_q16 maps terminal indices to known values (the run's constants); such leaves become
    literals. Rules: fold any node whose operands are literals; x+0 = 0+x = x - 0 = x; x - x = 0;
    x*0 = 0*x = 0; x*1 = 1*x = x ((x*2^16 + 2^15) >> 16 = x); H(x) = 1 and Max(x) = x when x is
    known to be >= 0 (literals >= 0, H, Max, x*x, sums and products of such); operands of + and *
    in a canonical order so that a+b and b+a share (both saturating ops commute). Reassociation is
    NOT done: under saturation (a + b) + c differs from a + (b + c).
    """
    known = known_q16 or {}
    src, dag = expr.dag, Dag()
    memo: dict[int, int] = {}
    nonneg: dict[int, bool] = {}

    def imm(v: int) -> int:
        nid = dag.add(("imm", int(v)))
        nonneg[nid] = v >= 0
        return nid

    def value(nid: int):
        node = dag.nodes[nid]
        return node[1] if node[0] == "imm" else None

    for sid in expr.topo_order():
        node = src.nodes[sid]
        op = node[0]
        if op == "imm":
            memo[sid] = imm(node[1])
            continue
        if op == "term":
            if node[1] in known:
                memo[sid] = imm(known[node[1]])
            else:
                memo[sid] = dag.add(node)
                nonneg.setdefault(memo[sid], False)
            continue
        a = memo[node[1]]
        va = value(a)
        if op in UNARY:
            if va is not None:
                nid = imm(fixed.step(va) if op == "H" else fixed.relu(va))
            elif nonneg[a]:
                nid = imm(fixed.ONE) if op == "H" else a
            else:
                nid = dag.add((op, a))
                nonneg[nid] = True
            memo[sid] = nid
            continue
        b = memo[node[2]]
        vb = value(b)
        if va is not None and vb is not None:
            fn = {"+": fixed.add, "-": fixed.sub, "*": fixed.mul}[op]
            memo[sid] = imm(fn(va, vb))
            continue
        nid = None
        if op == "+":
            if va == 0:
                nid = b
            elif vb == 0:
                nid = a
        elif op == "-":
            if vb == 0:
                nid = a
            elif a == b:
                nid = imm(0)
        else:  # "*"
            if va == 0 or vb == 0:
                nid = imm(0)
            elif va == fixed.ONE:
                nid = b
            elif vb == fixed.ONE:
                nid = a
        if nid is None:
            if op in ("+", "*") and b < a:
                a, b = b, a
            nid = dag.add((op, a, b))
            # sums and products of values >= 0 stay >= 0 under saturation and rounding, and so
            # does x * x: ((x * x) + 2^15) >> 16 >= 0
            both = nonneg[a] and nonneg[b]
            nonneg.setdefault(nid, (op in ("+", "*") and both) or (op == "*" and a == b))
        memo[sid] = nid
    return Expr(dag, memo[expr.root])


def eval_expr_q16(expr: Expr, terminals_q16) -> int:
    """Evaluate a (simplified or not) expression on one terminal vector, in Q16."""
    terms = [int(v) for v in terminals_q16]
    val: dict[int, int] = {}
    for nid in expr.topo_order():
        node = expr.dag.nodes[nid]
        op = node[0]
        if op == "term":
            val[nid] = terms[node[1]]
        elif op == "imm":
            val[nid] = node[1]
        elif op == "H":
            val[nid] = fixed.step(val[node[1]])
        elif op == "Max":
            val[nid] = fixed.relu(val[node[1]])
        else:
            fn = {"+": fixed.add, "-": fixed.sub, "*": fixed.mul}[op]
            val[nid] = fn(val[node[1]], val[node[2]])
    return val[expr.root]


_PREC = {"+": 1, "-": 1, "*": 2}


def format_expr(expr: Expr, names: list[str] | None = None) -> str:
    """Infix text: terminals by name (default t0, t1, ...), literals as decimals, H(.), Max(.)."""
    dag = expr.dag
    text: dict[int, tuple[str, int]] = {}  # id -> (text, precedence)
    for nid in expr.topo_order():
        node = dag.nodes[nid]
        op = node[0]
        if op == "term":
            k = node[1]
            text[nid] = (names[k] if names and k < len(names) else f"t{k}", 9)
        elif op == "imm":
            v = fixed.from_q16(node[1])
            s = f"{v:.6g}"
            text[nid] = (f"({s})" if v < 0 else s, 9)
        elif op in UNARY:
            text[nid] = (f"{op}({text[node[1]][0]})", 9)
        else:
            p = _PREC[op]
            (ta, pa), (tb, pb) = text[node[1]], text[node[2]]
            if pa < p:
                ta = f"({ta})"
            # Read left to right, so a right operand of equal precedence keeps its parentheses:
            # under saturation and rounding a + (b - c) is not (a + b) - c.
            if pb <= p:
                tb = f"({tb})"
            text[nid] = (f"{ta} {op} {tb}", p)
    return text[expr.root][0]
