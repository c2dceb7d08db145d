"""The thesis's chromosome: CPG parameter blocks followed by one linear GP program per neuron.

docs/thesis.md section 3 (thesis 3.3.4, figures 3.8-3.10). For n neurons, t GP terminals (t counts
the run's 4 random constants) and tree height h, one chromosome holds, in order:

    block   genes         meaning
    w       n*n - n + 1   integer multiplier in [0, 3] per ordered pair i != j (row-major), then a
                          real scale gene: w_ij = m_ij * s_w
    T       n + 1         integer multiplier in [1, 3] per neuron, then a real scale: T_i = m_i *
    s_T tau     n + 1         likewise, tau_i = m_i * s_tau, then clamped into [0.1 T_i, 0.5 T_i]
    u0      1             real
    b       1             real
    feed_i  p = 2^h - 1   one program per neuron: 2^(h-1) terminal indices (the leaves, left to
                          right), then 2^(h-1) - 1 function indices, lowest level first, root last

A chromosome is a float64 vector; integer genes hold integral values, so one numpy row holds a
whole individual and a population is a 2-D array. Genes are drawn (at creation and at mutation)
from per-position domains: P(w_ij = 0) = 1/2 except inside an oscillator unit (neurons 2j and
2j+1), whose two weights are always > 0; every other multiplier is > 0; real genes are uniform in
[REAL_GENE_MIN, REAL_GENE_MAX].
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from nervo.host import fixed

# Table 5.1: "valor maximo de um gene: 15,0".
REAL_GENE_MAX = 15.0
# Not in the thesis: a positive floor keeps every T and tau > 0 (nv_ctrl_init refuses h/tau >= 2;
# with h = 1 ms the smallest tau, 0.1 * 1 * 0.01 s, gives h/tau = 1) and far above Q16 resolution.
REAL_GENE_MIN = 0.01
MULT_MAX = 3  # integer multipliers lie in [0, 3] (thesis 3.3.4)
N_CONSTS = 4  # "4 constantes aleatorias" (table 3.2), drawn once per run
# The run's constants: not fixed by the thesis. Uniform in [-1, 1] keeps them on the scale of the
# normalised sensor terminals; programs scale them by multiplication when they need to.
CONST_RANGE = (-1.0, 1.0)

DEFAULT_FUNCTIONS: tuple[str, ...] = ("+", "-", "*", "H", "Max")

# Gene kinds: what values a position may take.
KIND_W_MULT = 0        # weight multiplier between different units: 0 w.p. 1/2, else 1..3
KIND_W_MULT_UNIT = 1   # weight multiplier inside an oscillator unit: 1..3
KIND_MULT = 2          # T and tau multipliers: 1..3
KIND_REAL = 3          # scale genes, u0, b: uniform [REAL_GENE_MIN, REAL_GENE_MAX]
KIND_TERMINAL = 4      # program leaf: terminal index 0..t-1
KIND_FUNCTION = 5      # program inner node: function index 0..len(functions)-1

# (neurons, GP terminals t) of the thesis's five bodies, docs/thesis.md section 4 (t = 7q + 2b +
# 10).
THESIS_BODIES: dict[str, tuple[int, int]] = {
    "humanoid": (10, 36),
    "cheetah": (12, 40),
    "frog": (8, 34),
    "luxo": (4, 25),
    "luxo-2": (4, 25),
}
THESIS_HEIGHT = 10


def genome_figures(n_neurons: int, n_terminals: int, height: int) -> dict[str, int]:
    """The chromosome's size for n neurons, t GP terminals (constants included) and height h.

    Returns neurons, param_genes (n*n + n + 5), program_genes (p = 2^h - 1), total_genes
    (n*n + n + 5 + n*p), terminals and tree_height: the fields of `nervo genome-info`.
    """
    _check_sizes(n_neurons, n_terminals, height)
    param = n_neurons * n_neurons + n_neurons + 5
    p = (1 << height) - 1
    return {
        "neurons": n_neurons,
        "param_genes": param,
        "program_genes": p,
        "total_genes": param + n_neurons * p,
        "terminals": n_terminals,
        "tree_height": height,
    }


def _check_sizes(n_neurons: int, n_terminals: int, height: int) -> None:
    if n_neurons < 2 or n_neurons % 2:
        raise ValueError(f"n_neurons must be even and >= 2 (two per joint), got {n_neurons}")
    if n_terminals < N_CONSTS + 1 or n_terminals > 255 + N_CONSTS:
        raise ValueError(f"n_terminals must count the {N_CONSTS} constants plus at least one sensor "
                         f"terminal, and fit the VM's u8 index: got {n_terminals}")
    if not 1 <= height <= 12:
        raise ValueError(f"tree height must be in [1, 12] (the VM's 4096-byte limit), got {height}")


@dataclass(frozen=True)
class Block:
    """One functional block of the chromosome (a credit-assignment unit, fig. 3.10)."""

    name: str
    start: int
    stop: int

    @property
    def size(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class GenomeSpec:
    """The shape of one body's chromosome.

    Attributes:
        n_neurons: n, two per joint (neurons 2j, 2j+1 are joint j's extensor and flexor).
        n_terminals: t, the GP terminal count including the run's 4 constants, which are the
            last 4 indices.
        height: h, the program tree height (thesis: 10).
        functions: function names in gene order (default "+,-,*,H,Max").
    """

    n_neurons: int
    n_terminals: int
    height: int = THESIS_HEIGHT
    functions: tuple[str, ...] = DEFAULT_FUNCTIONS
    blocks: tuple[Block, ...] = field(init=False, repr=False, compare=False)
    kinds: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_sizes(self.n_neurons, self.n_terminals, self.height)
        object.__setattr__(self, "functions", tuple(self.functions))
        n = self.n_neurons
        sizes = [("w", n * n - n + 1), ("T", n + 1), ("tau", n + 1), ("u0", 1), ("b", 1)]
        sizes += [(f"feed{i}", self.program_genes) for i in range(n)]
        blocks, pos = [], 0
        for name, size in sizes:
            blocks.append(Block(name, pos, pos + size))
            pos += size
        object.__setattr__(self, "blocks", tuple(blocks))
        kinds = np.empty(pos, dtype=np.int8)
        w = blocks[0]
        pairs = self.weight_pairs()
        unit = np.array([i // 2 == j // 2 for i, j in pairs], dtype=bool)
        kinds[w.start:w.stop - 1] = np.where(unit, KIND_W_MULT_UNIT, KIND_W_MULT)
        kinds[w.stop - 1] = KIND_REAL
        for blk in blocks[1:3]:
            kinds[blk.start:blk.stop - 1] = KIND_MULT
            kinds[blk.stop - 1] = KIND_REAL
        kinds[blocks[3].start] = KIND_REAL
        kinds[blocks[4].start] = KIND_REAL
        n_leaves = self.n_leaves
        for blk in blocks[5:]:
            kinds[blk.start:blk.start + n_leaves] = KIND_TERMINAL
            kinds[blk.start + n_leaves:blk.stop] = KIND_FUNCTION
        kinds.setflags(write=False)
        object.__setattr__(self, "kinds", kinds)

    @classmethod
    def for_thesis_body(cls, name: str, height: int = THESIS_HEIGHT) -> "GenomeSpec":
        n, t = THESIS_BODIES[name]
        return cls(n, t, height)

    @property
    def n_leaves(self) -> int:
        return 1 << (self.height - 1)

    @property
    def program_genes(self) -> int:
        return (1 << self.height) - 1

    @property
    def param_genes(self) -> int:
        return self.n_neurons * self.n_neurons + self.n_neurons + 5

    @property
    def total_genes(self) -> int:
        return self.param_genes + self.n_neurons * self.program_genes

    @property
    def n_sensor_terminals(self) -> int:
        return self.n_terminals - N_CONSTS

    def figures(self) -> dict[str, int]:
        return genome_figures(self.n_neurons, self.n_terminals, self.height)

    def weight_pairs(self) -> list[tuple[int, int]]:
        """The (i, j) of each weight multiplier gene, in chromosome order (row-major, i != j)."""
        n = self.n_neurons
        return [(i, j) for i in range(n) for j in range(n) if i != j]

    def block(self, name: str) -> Block:
        for blk in self.blocks:
            if blk.name == name:
                return blk
        raise KeyError(name)

    def program_slice(self, neuron: int) -> slice:
        blk = self.blocks[5 + neuron]
        return slice(blk.start, blk.stop)

    def block_boundaries(self) -> np.ndarray:
        """Start index of every block but the first: the crossover's allowed cuts outside w."""
        return np.array([blk.start for blk in self.blocks[1:]], dtype=np.int64)

    def crossover_points(self) -> np.ndarray:
        """Every allowed cut position c (the child switches parent before gene c): the block
        boundaries plus every position inside the weights block (thesis 3.3.4)."""
        w = self.blocks[0]
        return np.concatenate([np.arange(w.start + 1, w.stop), self.block_boundaries()])

    def to_dict(self) -> dict:
        return {"n_neurons": self.n_neurons, "n_terminals": self.n_terminals,
                "height": self.height, "functions": list(self.functions)}

    @classmethod
    def from_dict(cls, d: dict) -> "GenomeSpec":
        return cls(int(d["n_neurons"]), int(d["n_terminals"]), int(d["height"]),
                   tuple(d.get("functions", DEFAULT_FUNCTIONS)))


def draw_genes(spec: GenomeSpec, positions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Fresh values for the gene positions given (1-D int array), from each position's domain.

    Used both to create the initial population and by mutation, so both follow the same law:
    P(w_ij = 0) = 1/2 outside a unit, never 0 inside one (thesis 3.3.4).
    """
    positions = np.asarray(positions, dtype=np.int64)
    kinds = spec.kinds[positions]
    out = np.empty(positions.shape, dtype=np.float64)
    # One uniform draw per position for the discrete kinds keeps the stream layout simple.
    u = rng.random(positions.shape)
    m = kinds == KIND_W_MULT
    # [0, 0.5) -> 0; [0.5, 1) -> 1, 2, 3 equally.
    out[m] = np.where(u[m] < 0.5, 0.0, 1.0 + np.minimum(np.floor((u[m] - 0.5) * 6.0), 2.0))
    m = (kinds == KIND_W_MULT_UNIT) | (kinds == KIND_MULT)
    out[m] = 1.0 + np.minimum(np.floor(u[m] * MULT_MAX), MULT_MAX - 1)
    m = kinds == KIND_REAL
    out[m] = REAL_GENE_MIN + u[m] * (REAL_GENE_MAX - REAL_GENE_MIN)
    m = kinds == KIND_TERMINAL
    out[m] = np.minimum(np.floor(u[m] * spec.n_terminals), spec.n_terminals - 1)
    m = kinds == KIND_FUNCTION
    nf = len(spec.functions)
    out[m] = np.minimum(np.floor(u[m] * nf), nf - 1)
    return out


def random_population(spec: GenomeSpec, size: int, rng: np.random.Generator) -> np.ndarray:
    """`size` random chromosomes, shape (size, spec.total_genes), float64."""
    flat = np.tile(np.arange(spec.total_genes), size)
    return draw_genes(spec, flat, rng).reshape(size, spec.total_genes)


def random_constants(rng: np.random.Generator) -> np.ndarray:
    """The run's 4 random constants (table 3.2), rounded to Q16.16 so that the value evolution
    sees is the value the VM computes with. Returns float64 values exactly representable in Q16."""
    vals = rng.uniform(CONST_RANGE[0], CONST_RANGE[1], N_CONSTS)
    return fixed.from_q16(fixed.to_q16(vals))


def check_genes(spec: GenomeSpec, genes: np.ndarray) -> None:
    """Raise ValueError unless genes is one valid chromosome of spec (shape and domains)."""
    g = np.asarray(genes)
    if g.shape != (spec.total_genes,):
        raise ValueError(f"chromosome has {g.shape} genes, spec needs ({spec.total_genes},): "
                         f"n={spec.n_neurons}, t={spec.n_terminals}, h={spec.height}")
    k = spec.kinds
    ints = k != KIND_REAL
    if np.any(g[ints] != np.floor(g[ints])):
        raise ValueError("an integer gene holds a fractional value")
    lo = np.select([k == KIND_W_MULT, k == KIND_REAL], [0.0, REAL_GENE_MIN],
                   np.where((k == KIND_TERMINAL) | (k == KIND_FUNCTION), 0.0, 1.0))
    hi = np.select([k == KIND_TERMINAL, k == KIND_FUNCTION, k == KIND_REAL],
                   [spec.n_terminals - 1, len(spec.functions) - 1, REAL_GENE_MAX], MULT_MAX)
    bad = np.flatnonzero((g < lo) | (g > hi) | ~np.isfinite(g))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"gene {i} = {g[i]} is outside its domain [{lo[i]}, {hi[i]}]")


@dataclass
class Decoded:
    """A chromosome decoded to CPG parameters (engineering units) plus program genes.

    Attributes:
        w: (n, n) inhibitory weights, w[i, j] >= 0 inhibits neuron i by y_j, zero diagonal.
        T_s: (n,) adaptation time constants, seconds.
        tau_s: (n,) membrane time constants, seconds, inside [0.1 T_i, 0.5 T_i].
        u0: tonic input; b: adaptation gain.
        programs: n int arrays of p genes each (decode with
        nervo.host.cognitive.gp_tree.decode_tree).
    """

    w: np.ndarray
    T_s: np.ndarray
    tau_s: np.ndarray
    u0: float
    b: float
    programs: list[np.ndarray]
    spec: GenomeSpec

    def replace(self, **kw) -> "Decoded":
        return dataclasses.replace(self, **kw)


def clamp_tau(tau_raw_s, T_s):
    """tau in [0.1 T, 0.5 T] (arrays broadcast): "tau_i chosen so that 0.1 T_i <= tau_i <=
    0.5 T_i for stable oscillations" [thesis ref 32]."""
    T = np.asarray(T_s, dtype=np.float64)
    return np.clip(tau_raw_s, 0.1 * T, 0.5 * T)


def decode(spec: GenomeSpec, genes: np.ndarray) -> Decoded:
    """Decode one chromosome (docs/thesis.md section 3)."""
    g = np.asarray(genes, dtype=np.float64)
    if g.shape != (spec.total_genes,):
        raise ValueError(f"chromosome has {g.shape} genes, spec needs ({spec.total_genes},)")
    n = spec.n_neurons
    wb, Tb, taub = spec.blocks[0], spec.blocks[1], spec.blocks[2]
    w = np.zeros((n, n))
    mult = g[wb.start:wb.stop - 1]
    ii, jj = np.array(spec.weight_pairs()).T
    w[ii, jj] = mult * g[wb.stop - 1]
    T = g[Tb.start:Tb.stop - 1] * g[Tb.stop - 1]
    tau_raw = g[taub.start:taub.stop - 1] * g[taub.stop - 1]
    tau = clamp_tau(tau_raw, T)
    programs = [g[spec.program_slice(i)].astype(np.int64) for i in range(n)]
    return Decoded(w=w, T_s=T, tau_s=tau, u0=float(g[spec.blocks[3].start]),
                   b=float(g[spec.blocks[4].start]), programs=programs, spec=spec)


def spec_for_body(manifest, height: int = THESIS_HEIGHT,
                  functions: tuple[str, ...] = DEFAULT_FUNCTIONS) -> GenomeSpec:
    """The genome layout of a body: anything with n_neurons and n_terminals_gp (a Manifest)."""
    return GenomeSpec(int(manifest.n_neurons), int(manifest.n_terminals_gp), height, functions)
