"""The evolution engine (thesis algorithm 1): evaluate, select, cross, mutate, checkpoint, repeat.

It never knows the simulator: each generation it hands an evaluator one Batch of chromosomes
through an executor (nervo.host.cognitive.executors) and gets one fitness per chromosome back.

Reproducibility: one numpy Generator (PCG64, seeded by `seed`) draws the run's 4 constants, the
initial population and every operator's randomness, in a fixed order. Evaluators must be
deterministic functions of (batch, genes) -- Batch.trial_seed is provided for noisy ones -- so
the same seed always gives the same run.

Crash safety: after every generation's evaluation the whole state (population, its fitness, the
Generator's bit_generator state, best so far, history) goes to DIR/checkpoint.npz atomically:
written to a temporary file, fsynced, renamed over the old one, then the directory fsynced. A run
killed at any instant (SIGKILL during a write included) resumes from the last complete
checkpoint and redoes at most one generation, reaching exactly the uninterrupted run's result.
The JSON-lines log DIR/log.jsonl is rewritten from the checkpoint's history on resume, so it
never holds a generation twice. Its first line is a header, {"header": true, "versions": ...}:
the versions the run started with (nervo.host.versions), and those of any resume that ran with
others; `read_log` splits the two. Each other line: generation, best, mean, worst (NaN counted as
the worst finite value), best_ever, evaluations, wall_s; the checkpoint's meta also keeps the
generations the run was asked for (target_generations), which `nervo dashboard` reads for its
ETA.

API for `nervo evolve` (sim side):
    result = run_evolution(evaluator, spec, preset, generations=..., seed=...,
                           out_dir="runs/x", resume=False, executor=None,
                           on_generation=lambda stats: ...)
"""
from __future__ import annotations

import io
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from nervo.host.cognitive import genome as gn
from nervo.host.cognitive import gp_tree
from nervo.host.cognitive import operators as ops
from nervo.host.cognitive.executors import SerialExecutor
from nervo.host.cognitive.genome import GenomeSpec
from nervo.host.cognitive.presets import Preset
from nervo.host.versions import versions as run_versions
from nervo.host.errors import InputError, ResultError
from nervo.host.atomic import write_atomic

CHECKPOINT = "checkpoint.npz"
LOG = "log.jsonl"
# genes redrawn, on average, in each individual of a first generation grown from a gait
START_MUTATIONS = 2.0
CHECKPOINT_VERSION = 1
# Test hook: seconds to pause in the middle of writing a checkpoint's temporary file, so a test
# can SIGKILL the process inside a write. 0 in normal use.


class RunDirError(InputError):
    """A run directory that cannot be used as asked (missing, foreign or different checkpoint)."""


@dataclass
class Batch:
    """What an evaluator gets: chromosomes plus what it needs to decode them.

    Attributes:
        genes: (k, total_genes) float64 chromosomes.
        indices: (k,) their positions in the population.
        spec: the genome layout; consts: the run's 4 constants (float, exact in Q16).
        trials: evaluations to average per individual (the preset's).
        generation: 0-based; trial_seed: a seed for noisy evaluators, fixed by (run seed,
        generation) so reruns agree.
    """

    genes: np.ndarray
    indices: np.ndarray
    spec: GenomeSpec
    consts: np.ndarray
    trials: int = 1
    generation: int = 0
    trial_seed: int = 0

    def __len__(self) -> int:
        return self.genes.shape[0]

    def decoded(self, k: int) -> gn.Decoded:
        return gn.decode(self.spec, self.genes[k])

    def split(self, parts: int) -> list["Batch"]:
        parts = max(1, min(parts, len(self)))
        out = []
        for idx in np.array_split(np.arange(len(self)), parts):
            if idx.size:
                out.append(Batch(self.genes[idx], self.indices[idx], self.spec, self.consts,
                                 self.trials, self.generation, self.trial_seed))
        return out


@dataclass
class RunResult:
    generation: int                 # generations completed
    population: np.ndarray          # last evaluated population
    fitness: np.ndarray             # its fitness
    best_genes: np.ndarray
    best_fitness: float
    best_generation: int
    consts: np.ndarray
    history: list[dict] = field(default_factory=list)
    versions: dict = field(default_factory=dict)    # the versions the run started with


@dataclass
class _State:
    generation: int
    population: np.ndarray
    fitness: np.ndarray
    rng: np.random.Generator
    consts: np.ndarray
    best_genes: np.ndarray
    best_fitness: float
    best_generation: int
    evaluations: int
    history: list[dict]
    versions: dict = field(default_factory=dict)     # those the run started with
    resumed_with: list = field(default_factory=list)  # a resume's, when they differ


def program_sizes(spec: GenomeSpec, population: np.ndarray) -> np.ndarray:
    """Live nodes of all programs of each individual (dead subtrees under H, Max excluded)."""
    progs = population[:, spec.param_genes:].astype(np.int64)
    progs = progs.reshape(population.shape[0] * spec.n_neurons, spec.program_genes)
    counts = gp_tree.live_node_counts(progs, spec.functions)
    return counts.reshape(population.shape[0], spec.n_neurons).sum(axis=1)


def next_generation(spec: GenomeSpec, preset: Preset, population: np.ndarray,
                    fitness: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One step of algorithm 1 after evaluation: selection (per block when credit_assignment),
    crossover, mutation; with elitism the best `preset.elitism` enter unchanged."""
    n = population.shape[0]
    f = ops.clean_fitness(fitness)
    if preset.parsimony > 0:
        f = ops.parsimony_adjust(f, program_sizes(spec, population), preset.parsimony)
    n_children = n - preset.elitism
    if preset.selection == "remainder":
        apt = ops.aptitude(f)
        select = lambda r: ops.sel_remainder_stochastic(apt, n_children, r)  # noqa: E731
    else:
        size = preset.tournament_size
        select = lambda r: ops.sel_tournament(f, n_children, r, size)  # noqa: E731
    if preset.credit_assignment:
        children, _ = ops.sel_blocks(spec, population, select, rng)
    else:
        children = ops.sel_whole(population, select, rng)
    children = ops.cx_population(spec, children, preset.crossover_rate, rng)
    children, _ = ops.mut_redraw(spec, children, preset.mutation_rate, rng)
    if preset.elitism:
        # elites by raw fitness, ties to the lower index (stable sort)
        elite = np.argsort(-ops.clean_fitness(fitness), kind="stable")[:preset.elitism]
        children = np.concatenate([population[elite], children])
    return children


# --- checkpoint ---------------------------------------------------------------------------
def _atomic_write(path: Path, data: bytes) -> None:
    write_atomic(path, data)


def _save(out_dir: Path, state: _State, spec: GenomeSpec, preset: Preset, seed: int,
          target_generations: int | None = None) -> None:
    meta = {
        "version": CHECKPOINT_VERSION,
        "generation": state.generation,
        "target_generations": target_generations,   # what the run was asked for (dashboards)
        "seed": seed,
        "spec": spec.to_dict(),
        "preset": preset.to_dict(),
        "rng": state.rng.bit_generator.state,
        "best_fitness": state.best_fitness,
        "best_generation": state.best_generation,
        "evaluations": state.evaluations,
        "history": state.history,
        "versions": state.versions,
        "resumed_with": state.resumed_with,
    }
    buf = io.BytesIO()
    np.savez(buf, meta=np.array(json.dumps(meta)), population=state.population,
             fitness=state.fitness, consts=state.consts, best_genes=state.best_genes)
    _atomic_write(out_dir / CHECKPOINT, buf.getvalue())


def load_checkpoint(out_dir) -> tuple[dict, dict[str, np.ndarray]]:
    """(meta, arrays) of DIR/checkpoint.npz; ValueError with a fix if missing or unreadable."""
    path = Path(out_dir) / CHECKPOINT
    if not path.exists():
        raise RunDirError(f"no checkpoint in {out_dir}: start a new run without --resume")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(str(arrays.pop("meta")))
    except Exception as exc:  # a truncated or foreign file: input, not a bug
        raise RunDirError(f"{path} is not a readable Nervo checkpoint ({exc})") from exc
    if not isinstance(meta, dict):
        raise RunDirError(f"{path} is not a Nervo checkpoint (its meta is not an object)")
    if meta.get("version") != CHECKPOINT_VERSION:
        raise RunDirError(f"{path} has checkpoint version {meta.get('version')}, this Nervo "
                         f"reads {CHECKPOINT_VERSION}")
    return meta, arrays


_META_KEYS = ("generation", "seed", "spec", "preset", "rng", "best_fitness", "best_generation",
              "evaluations", "history")
_ARRAYS = ("population", "fitness", "consts", "best_genes")


def _restore(out_dir: Path, spec: GenomeSpec, preset: Preset, seed: int) -> _State:
    meta, arr = load_checkpoint(out_dir)
    path = Path(out_dir) / CHECKPOINT
    damaged = f"{path} is damaged"
    fix = "delete the directory's checkpoint.npz to start again, or resume another directory"
    missing = [k for k in _META_KEYS if k not in meta] + [k for k in _ARRAYS if k not in arr]
    if missing:
        raise RunDirError(f"{damaged}: it lacks {', '.join(missing)}; {fix}")
    mism = [k for k, mine, theirs in (("spec", spec.to_dict(), meta["spec"]),
                                      ("preset", preset.to_dict(), meta["preset"]),
                                      ("seed", seed, meta["seed"])) if mine != theirs]
    if mism:
        raise RunDirError(f"--resume {out_dir}: the run there has a different {', '.join(mism)}; "
                         f"resume with the same options or start a new directory")
    n, g = preset.population, spec.total_genes
    shapes = {"population": (n, g), "fitness": (n,), "consts": (gn.N_CONSTS,),
              "best_genes": (g,)}
    bad = [f"{k} has shape {arr[k].shape}, not {want}" for k, want in shapes.items()
           if arr[k].shape != want]
    if bad:
        raise RunDirError(f"{damaged}: {'; '.join(bad)}; {fix}")
    try:
        generation = int(meta["generation"])
        history = list(meta["history"])
        if not 1 <= generation or len(history) != generation or \
                not all(isinstance(h, dict) for h in history):
            raise ValueError(f"generation {generation} with {len(history)} log entries")
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = meta["rng"]
        return _State(generation, np.asarray(arr["population"], dtype=np.float64),
                      np.asarray(arr["fitness"], dtype=np.float64), rng, arr["consts"],
                      arr["best_genes"], float(meta["best_fitness"]),
                      int(meta["best_generation"]), int(meta["evaluations"]), history,
                      dict(meta.get("versions") or {}), list(meta.get("resumed_with") or []))
    except (KeyError, ValueError, TypeError, IndexError, AttributeError) as exc:
        raise RunDirError(f"{damaged} ({type(exc).__name__}: {exc}); {fix}") from None


def check_resume(out_dir, spec: GenomeSpec, preset: Preset, seed: int) -> None:
    """RunDirError now, before a long run starts, if the checkpoint in out_dir cannot be
    resumed with these options (as run_evolution(resume=True) would find out)."""
    if (Path(out_dir) / CHECKPOINT).exists():
        _restore(Path(out_dir), spec, preset, seed)


def resume_history(out_dir) -> list[dict]:
    """The log entries of the checkpoint in out_dir (a run about to be resumed); RunDirError
    when the checkpoint is unreadable or its history damaged."""
    meta, _ = load_checkpoint(out_dir)
    history = meta.get("history")
    if not isinstance(history, list) or not all(
            isinstance(h, dict) and isinstance(h.get("evaluations"), int) for h in history):
        raise RunDirError(f"{Path(out_dir) / CHECKPOINT} is damaged: its history is not a list "
                          f"of generations; delete it to start again, or resume another "
                          f"directory")
    return history


def _log_header(state_versions: dict, resumed_with: list) -> dict:
    head = {"header": True, "versions": state_versions}
    if resumed_with:
        head["resumed_with"] = resumed_with
    return head


def _write_log(out_dir: Path, header: dict, history: list[dict]) -> None:
    text = "".join(json.dumps(h) + "\n" for h in [header] + list(history))
    _atomic_write(out_dir / LOG, text.encode())


def read_log(path) -> tuple[dict | None, list[dict]]:
    """(header, entries) of a log.jsonl: the header line (None in a log written before headers
    existed) and the per-generation entries. A torn last line (a kill during an append) is
    skipped."""
    header, entries = None, []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            doc = json.loads(line)
        except ValueError:
            continue
        if isinstance(doc, dict) and doc.get("header") is True:
            header = doc
        elif isinstance(doc, dict):
            entries.append(doc)
    return header, entries


def _append_log(out_dir: Path, entry: dict) -> None:
    with open(out_dir / LOG, "a", encoding="utf-8") as fh:
        fh.write(json.dumps(entry) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


# --- the run --------------------------------------------------------------------------------
def start_population(spec: GenomeSpec, size: int, start_genes: np.ndarray,
                     rng: np.random.Generator) -> np.ndarray:
    """A first generation grown from given chromosomes (nervo evolve --from GAIT): they come
    first, unchanged; every other individual is one of them (in turn) with on average
    START_MUTATIONS genes redrawn (ops.mut_redraw)."""
    start = np.atleast_2d(np.asarray(start_genes, dtype=np.float64))
    if start.shape[1] != spec.total_genes:
        raise ValueError(f"start chromosomes have {start.shape[1]} genes, the spec "
                         f"{spec.total_genes}")
    for g in start:
        gn.check_genes(spec, g)
    k = min(len(start), size)
    rest = start[np.arange(size - k) % len(start)]
    mutants, _ = ops.mut_redraw(spec, rest, min(1.0, START_MUTATIONS / spec.total_genes), rng)
    return np.concatenate([start[:k], mutants])


def run_evolution(evaluator: Any, spec: GenomeSpec, preset: Preset, *, generations: int,
                  seed: int, out_dir=None, resume: bool = False, executor=None,
                  on_generation: Callable[[dict], Any] | None = None,
                  start: tuple[np.ndarray, np.ndarray] | None = None) -> RunResult:
    """Evolve for `generations` generations (in all, counting any resumed ones).

    Args:
        evaluator: picklable; `evaluate(batch: Batch) -> (len(batch),) fitness` (or a callable).
            Higher is better. A NaN counts as the worst; a generation with no finite fitness
            at all raises ResultError.
        spec: the body's genome layout. Its height should equal preset.height.
        preset: nervo.host.cognitive.presets.THESIS or DEFAULT (or a variant).
        generations: total generations to reach.
        seed: the run's seed.
        out_dir: where checkpoint.npz and log.jsonl go (None: no files, no resume).
        resume: continue the run in out_dir (which must have the same spec, preset and seed).
        executor: nervo.host.cognitive.executors.*; default runs in this process.
        on_generation: called with each generation's log entry (progress bars, plots).
        start: (chromosomes (k, genes), the run's 4 constants): a new run's first generation
            grows from them (start_population) instead of being random. Ignored on resume.
    Returns:
        RunResult: last population and fitness, best individual ever, history.
    """
    if spec.height != preset.height:
        raise ValueError(f"spec height {spec.height} differs from preset {preset.name!r} height "
                         f"{preset.height}: build the spec with height=preset.height")
    if generations < 1:
        raise ValueError("generations must be >= 1")
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        for stale in out.glob("*.tmp-*"):  # a write a kill interrupted
            stale.unlink(missing_ok=True)
    executor = executor or SerialExecutor()
    state: _State | None = None
    if resume:
        if out is None:
            raise ValueError("resume needs out_dir")
        if (out / CHECKPOINT).exists():
            state = _restore(out, spec, preset, seed)
            now = run_versions()
            if now != state.versions and now not in state.resumed_with:
                state.resumed_with.append(now)
            _write_log(out, _log_header(state.versions, state.resumed_with), state.history)
    elif out is not None and (out / CHECKPOINT).exists():
        raise RunDirError(f"{out} already holds a run: pass --resume to continue it, or choose "
                         f"another directory")

    started_with = state.versions if state is not None else run_versions()
    resumed_with = state.resumed_with if state is not None else []
    if out is not None and state is None:
        _write_log(out, _log_header(started_with, resumed_with), [])
    executor.start(evaluator)
    try:
        while state is None or state.generation < generations:
            t0 = time.perf_counter()
            if state is None:
                rng = np.random.Generator(np.random.PCG64(seed))
                consts = gn.random_constants(rng)
                if start is None:
                    population = gn.random_population(spec, preset.population, rng)
                else:
                    consts = np.asarray(start[1], dtype=np.float64).copy()
                    population = start_population(spec, preset.population, start[0], rng)
                gen, best_genes, best_f, best_gen, evals, history = 0, None, -np.inf, -1, 0, []
            else:
                rng, consts = state.rng, state.consts
                population = next_generation(spec, preset, state.population, state.fitness, rng)
                gen, best_genes, best_f = state.generation, state.best_genes, state.best_fitness
                best_gen, evals, history = state.best_generation, state.evaluations, state.history
            trial_seed = int(np.random.SeedSequence([seed, gen]).generate_state(1)[0])
            batch = Batch(population, np.arange(population.shape[0]), spec, consts,
                          preset.trials, gen, trial_seed)
            fitness = executor.evaluate(batch)
            if not np.isfinite(np.asarray(fitness, dtype=np.float64)).any():
                raise ResultError(f"generation {gen}: every individual's fitness is NaN or "
                                  f"infinite, so there is nothing to select; the evaluation is "
                                  f"broken (check the fitness options, e.g. --energy-weight, "
                                  f"--fall-penalty, and the body)")
            clean = ops.clean_fitness(fitness)
            k = int(np.argmax(clean))
            if best_genes is None or clean[k] > best_f:
                best_genes, best_f, best_gen = population[k].copy(), float(clean[k]), gen
            evals += population.shape[0] * preset.trials
            entry = {"generation": gen, "best": float(clean[k]), "mean": float(clean.mean()),
                     "worst": float(clean.min()), "best_ever": best_f, "evaluations": evals,
                     "wall_s": round(time.perf_counter() - t0, 6)}
            history = history + [entry]
            state = _State(gen + 1, population, np.asarray(fitness, dtype=np.float64), rng,
                           consts, best_genes, best_f, best_gen, evals, history, started_with,
                           resumed_with)
            if out is not None:
                _save(out, state, spec, preset, seed, generations)
                _append_log(out, entry)
            if on_generation is not None:
                on_generation(entry)
    finally:
        executor.close()
    return RunResult(state.generation, state.population, state.fitness, state.best_genes,
                     state.best_fitness, state.best_generation, state.consts, state.history,
                     state.versions)


def seconds_per_generation(history: list[dict], window: int = 10) -> float | None:
    """Mean wall seconds of the last `window` generations' log entries (their wall_s), None
    before the first one."""
    walls = [float(h["wall_s"]) for h in history[-window:] if "wall_s" in h]
    return sum(walls) / len(walls) if walls else None


def eta_s(history: list[dict], target_generations: int | None, window: int = 10) -> float | None:
    """Seconds until target_generations are done at the recent rate (seconds_per_generation);
    None when the target or the rate is unknown."""
    per = seconds_per_generation(history, window)
    if per is None or not target_generations:
        return None
    return max(0, int(target_generations) - len(history)) * per


def format_duration(seconds: float | None) -> str:
    """'1 h 05 min', '3 min 20 s', '12 s', or '?' for None."""
    if seconds is None:
        return "?"
    s = int(round(seconds))
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s} s"
