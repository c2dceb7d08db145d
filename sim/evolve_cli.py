"""`nervo evolve BODY`: evolve a gait for a body in MuJoCo (docs/evolve.md).

    nervo evolve luxo2 --preset thesis --generations 40 --out runs/luxo2
    nervo evolve humanoid --resume runs/humanoid --generations 200
    nervo evolve luxo2 --quick --out runs/demo       # small budget, a visible gait in minutes

Writes, in DIR:
  checkpoint.npz, log.jsonl   the engine's (nervo.host.evolution)
  best.gait                   the gait image of the best individual (see "best" below)
  best.json                   its parameters and formulas, readable
  fitness.png                 best, mean and worst fitness per generation (rewritten every
                              FITNESS_PNG_EVERY generations while the run goes on)
  gaits.jsonl                 per generation: the best upright individual's distance, and
                              whether it is a gait (>= one body length without falling)
  first_gait.json             the first generation that held a gait, with the wall time to it

"best": the best individual ever by fitness, unless it fell; then the best individual that did
not fall (a gait should not end on the floor). With --executor local or ray the evaluation runs
in other processes, fall flags are not seen here, and best is the engine's best ever.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from nervo.host.atomic import atomic_path, write_atomic
from nervo.host.errors import InputError, UsageError

QUICK = {"population": 40, "generations": 6, "steps": 4000, "height": 5}
MAX_STEPS = 10_000_000       # 10^4 s of simulated time per evaluation


def add_parser(subparsers) -> None:
    from nervo.host.cli_args import int_range, nonneg_float
    from nervo.host.evolve_options import add_evolution_arguments

    p = subparsers.add_parser(
        "evolve", help="evolve a gait for a body in MuJoCo",
        description="Evolve a gait (GA + GP, docs/thesis.md section 3) for a body, evaluated in "
                    "MuJoCo through the C core. Writes DIR/best.gait, best.json, log.jsonl, "
                    "fitness.png. See docs/evolve.md.")
    p.add_argument("body", help="body name (bodies/NAME) or manifest path")
    p.add_argument("--terrain", default="flat", choices=("flat", "ramp", "rough"))
    p.add_argument("--steps", type=int_range(1, MAX_STEPS), default=None,
                   help="steps of 1 ms per evaluation (default 10000, the thesis's 10 s)")
    p.add_argument("--height", type=int_range(2, 12), default=None,
                   help="program tree height (default: the preset's; thesis 10). "
                        "Not allowed with --preset thesis")
    p.add_argument("--energy-weight", type=nonneg_float, default=0.0,
                   help="fitness -= weight x sum |ctrl change| (rad): against jumpy gaits")
    p.add_argument("--fall-penalty", type=nonneg_float, default=None, metavar="LENGTHS",
                   help="charge a fall this many body lengths (default 0 for the thesis bodies: "
                        "the thesis's fitness, where a fall only ends the evaluation; 1 for the "
                        "servo bodies)")
    p.add_argument("--quick", action="store_true",
                   help=f"small budget for a demo: population {QUICK['population']}, "
                        f"{QUICK['generations']} generations, {QUICK['steps']} steps, tree "
                        f"height {QUICK['height']} (not with --preset thesis; each unless "
                        f"given)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_selection_arguments(p)
    p.add_argument("--json", action="store_true",
                   help="print the run's summary as one JSON object (the default; kept for "
                        "the convention that every reporting command takes --json)")
    add_evolution_arguments(p)
    # one process, the Batch's threads do the parallel work (docs/field_notes.md: 2 threads here);
    # --workers K sets those threads (serial) or the worker processes (--executor local)
    p.set_defaults(executor="serial", func=cmd_evolve)
    for action in p._actions:
        if action.dest == "generations":
            action.default = None
            action.help = "generations in all (default 100; --quick: 6)"
        if action.dest == "executor":
            action.help = ("serial (default): this process, --workers threads; local: worker "
                           "processes, one thread each; ray")


def _resolve(args):
    """Fill --quick's defaults and check the options; returns (preset, steps)."""
    from nervo.host.errors import UsageError
    from nervo.host.evolve_options import preset_from_args

    quick = args.quick
    if args.generations is None:
        args.generations = QUICK["generations"] if quick else 100
    steps = args.steps if args.steps is not None else (QUICK["steps"] if quick else 10_000)
    if steps < 1:
        raise UsageError("--steps must be >= 1")
    if quick and args.population is None:
        args.population = QUICK["population"]
    preset = preset_from_args(args)
    # --quick lowers the tree height for the default preset only: thesis keeps table 5.1's 10
    quick_h = QUICK["height"] if quick and args.preset != "thesis" else None
    height = args.height if args.height is not None else quick_h
    if height is not None:
        if args.preset == "thesis" and args.height is not None and height != preset.height:
            raise UsageError("--preset thesis keeps the thesis's tree height 10: drop --height, "
                           "or use --preset default")
        if not 2 <= height <= 12:
            raise UsageError(f"--height must be in 2..12, got {height}")
        preset = preset.with_(height=height)
    if args.generations < 1:
        raise UsageError("--generations must be >= 1")
    return preset, steps


class _GaitWatch:
    """An in-process executor that also records each generation's best upright individual.

    It evaluates with PopulationEvaluator.evaluate_info (same fitness as evaluate) and keeps
    the fall flags the engine never sees.
    """

    def __init__(self, size_m: float, t0: float, out: Path):
        self.size_m = size_m
        self.t0 = t0
        self.out = out
        self.records: list[dict] = []
        self.best_upright: tuple[float, np.ndarray] | None = None
        self.first: dict | None = None
        # kept across --resume: the engine's checkpoint does not know about falls
        up = out / "best_upright.npz"
        fg = out / "first_gait.json"
        try:
            if up.exists():
                with np.load(up) as z:
                    self.best_upright = (float(z["fitness"]), z["genes"].copy())
            if fg.exists():
                self.first = json.loads(fg.read_text())
                if not isinstance(self.first, dict):
                    raise ValueError("not a JSON object")
        except Exception as exc:  # a damaged file of the run: input, not a bug
            from nervo.host.evolution import RunDirError

            bad = fg if up.exists() and self.best_upright is not None else up
            raise RunDirError(f"{bad} is damaged ({exc}); delete it to resume without it (the "
                              f"run then forgets which individual was the best upright one)"
                              ) from None
        self.evals = 0
        self.eval_wall_s = 0.0

    def start(self, evaluator) -> None:
        self._ev = evaluator

    def close(self) -> None:
        pass

    def evaluate(self, batch):
        t = time.perf_counter()
        fitness, fell, dist = self._ev.evaluate_info(batch)
        self.eval_wall_s += time.perf_counter() - t
        self.evals += len(batch) * int(self._ev.trials or batch.trials or 1)
        upright = ~fell
        rec = {"generation": int(batch.generation), "upright": int(upright.sum())}
        if upright.any():
            k = int(np.flatnonzero(upright)[np.argmax(fitness[upright])])
            rec["best_upright_m"] = float(fitness[k])
            rec["best_upright_distance_m"] = float(dist[k])
            if self.best_upright is None or fitness[k] > self.best_upright[0]:
                self.best_upright = (float(fitness[k]), batch.genes[k].copy())
                with atomic_path(self.out / "best_upright.npz") as tmp:
                    np.savez(tmp, fitness=np.array(fitness[k]), genes=batch.genes[k],
                             generation=np.array(batch.generation))
            gait = bool(dist[k] >= self.size_m)
            gaits = upright & (dist >= self.size_m)
            rec["gaits"] = int(gaits.sum())
            if gaits.any() and self.first is None:
                self.first = {"generation": int(batch.generation),
                              "wall_s": round(time.perf_counter() - self.t0, 3),
                              "eval_wall_s": round(self.eval_wall_s, 3),
                              "distance_m": float(dist[gaits].max()),
                              "body_length_m": self.size_m}
                write_atomic(self.out / "first_gait.json", json.dumps(self.first, indent=1))
            rec["gait"] = gait or bool(gaits.any())
        self.records.append(rec)
        return fitness


def _formulas(spec, genes, consts, manifest) -> list[str]:
    from nervo.host import fixed, gp_tree

    names = list(manifest.terminal_names) + [f"c{k}" for k in range(4)]
    known = {spec.n_sensor_terminals + k: int(fixed.to_q16(float(c)))
             for k, c in enumerate(consts)}
    d_programs = [np.asarray(genes[spec.program_slice(i)], dtype=np.int64)
                  for i in range(spec.n_neurons)]
    out = []
    for prog in d_programs:
        expr = gp_tree.simplify(gp_tree.decode_tree(prog, spec.functions, spec.n_terminals),
                                known)
        out.append(gp_tree.format_expr(expr, names))
    return out


def write_best(out: Path, spec, genes, consts, manifest, info: dict) -> None:
    """best.gait and best.json of one chromosome."""
    from nervo.host import gait_build, genome
    from nervo.host.versions import versions

    image, sizes = gait_build.build_gait_image(spec, genes, consts, manifest)
    image.save(out / "best.gait")
    d = genome.decode(spec, genes)
    doc = dict(info)
    doc["versions"] = info.get("versions") or versions()   # the run's (nervo.host.versions)
    doc.update({
        "body": manifest.name,
        "neurons": [f"joint {j} {manifest.joint_names[j]} {'extensor' if i % 2 == 0 else 'flexor'}"
                    for i in range(spec.n_neurons) for j in [i // 2]],
        "cpg": {"tau_s": [float(v) for v in d.tau_s], "T_s": [float(v) for v in d.T_s],
                "w": [[float(v) for v in row] for row in d.w], "u0": d.u0, "b": d.b},
        "constants": {f"c{k}": float(v) for k, v in enumerate(consts)},
        "feed": _formulas(spec, genes, consts, manifest),
        "program_ops": [int(s.ops) for s in sizes],
        "program_bytes": [int(s.bytes) for s in sizes],
    })
    write_atomic(out / "best.json", json.dumps(doc, indent=1) + "\n")


def held_out_brief(held_out: dict | None) -> dict | None:
    """The summary line's share of the held-out figures (not every candidate's)."""
    if held_out is None:
        return None
    return {k: held_out[k] for k in ("trials", "falls", "worst_m", "median_m")
            if k in held_out}


FITNESS_PNG_EVERY = 5     # generations between two rewrites of fitness.png while a run goes on


def plot_fitness(history: list[dict], path: Path, title: str) -> None:
    """Best, mean, worst (logs that have it) and best-ever fitness per generation, written
    atomically (nervo.host.atomic): a viewer never sees half a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    g = [h["generation"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    ax.plot(g, [h["best"] for h in history], label="best")
    ax.plot(g, [h["mean"] for h in history], label="mean")
    if history and all("worst" in h for h in history):
        ax.plot(g, [h["worst"] for h in history], alpha=0.6, label="worst")
    ax.plot(g, [h["best_ever"] for h in history], ":", label="best ever")
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (m forward)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)


SELECT_SEED = 20_261_213       # held-out trials that choose best.gait (not evaluate's seed)


def add_selection_arguments(p) -> None:
    from nervo.host.cli_args import int_range

    g = p.add_argument_group("choosing best.gait by held-out perturbed trials")
    g.add_argument("--select-trials", type=int_range(0, 1000), default=None, metavar="K",
                   help="perturbed trials each candidate runs before one is shipped as "
                        "best.gait (default 10, --quick 4; 0: ship the best by training "
                        "fitness)")
    g.add_argument("--select-top", type=int_range(1, 1000), default=None, metavar="N",
                   help="candidates: the best ever, the best upright and the final "
                        "generation's N best (default 8, --quick 4)")


def select_by_held_out(ev, spec, consts, candidates: list[tuple[str, np.ndarray]],
                       trials: int, seed: int = SELECT_SEED):
    """The candidate to ship: each of them (label, genes) runs the same `trials` perturbed
    trials, drawn from a seed that neither training nor `nervo evaluate` uses; the one with the
    fewest falls wins, then the best worst trial, then the best median. Returns (label, genes,
    the winner's figures, every candidate's figures)."""
    from nervo.sim.evaluate_cli import summary

    images = [ev.image_for(spec, g, consts) for _, g in candidates]
    _, dist, fell = ev.evaluate_images(images, seed, trials)
    table = []
    for k, (label, _) in enumerate(candidates):
        ok = np.isfinite(dist[:, k]).all()
        fig = summary(dist[:, k], fell[:, k], ev.body.size_m) if ok else None
        table.append({"candidate": label, **(fig or {"trials": trials, "falls": trials})})
    def key(k):
        f = table[k]
        return (-f["falls"], f.get("worst_m", -np.inf), f.get("median_m", -np.inf))
    win = max(range(len(candidates)), key=key)
    return candidates[win][0], candidates[win][1], table[win], table


def candidates_of(result, watch, top: int) -> list[tuple[str, np.ndarray]]:
    """(label, genes): the best ever, the best upright so far, and the last generation's `top`
    best by fitness, each once."""
    from nervo.host import operators as ops

    out = [("best ever", result.best_genes)]
    if watch is not None and watch.best_upright is not None:
        out.append(("best upright", watch.best_upright[1]))
    order = np.argsort(-ops.clean_fitness(result.fitness), kind="stable")[:top]
    out += [(f"last generation #{r + 1}", result.population[i]) for r, i in enumerate(order)]
    seen, unique = set(), []
    for label, g in out:
        key = np.asarray(g).tobytes()
        if key not in seen:
            seen.add(key)
            unique.append((label, np.asarray(g)))
    return unique


def choose_best(args, ev, spec, result, watch):
    """(genes, which, held_out figures or None): best.gait's chromosome. With --select-trials
    0, the best by training fitness (the best upright one when the best ever fell)."""
    quick = bool(getattr(args, "quick", False))
    trials = args.select_trials if args.select_trials is not None else (4 if quick else 10)
    top = args.select_top if args.select_top is not None else (4 if quick else 8)
    if trials > 0:
        label, genes, fig, table = select_by_held_out(ev, spec, result.consts,
                                                      candidates_of(result, watch, top),
                                                      trials)
        return genes, f"{label}, chosen by {trials} held-out perturbed trials", \
            {"seed": SELECT_SEED, **fig, "candidates": table}
    genes, which = result.best_genes, "best ever"
    if watch is not None and watch.best_upright is not None and \
            watch.best_upright[0] < result.best_fitness:
        # the best ever fell (else it would be the best upright): ship the best upright one
        genes, which = watch.best_upright[1], "best upright (the best ever fell)"
    return genes, which, None


def progress_line(entry: dict, done_here: int, target: int, elapsed_s: float) -> str:
    """The per-generation line: fitness, the rate and the ETA, from the wall time of the
    done_here generations this process has run (checkpointing and plotting included)."""
    from nervo.host.evolution import format_duration

    per = elapsed_s / done_here if done_here else None
    rate = f"{60.0 / per:.2f} gen/min" if per else "? gen/min"
    left = max(0, target - (entry["generation"] + 1))
    return (f"gen {entry['generation'] + 1}/{target} best {entry['best']:.3f} "
            f"mean {entry['mean']:.3f} best ever {entry['best_ever']:.3f} "
            f"({elapsed_s:.0f} s, {rate}, ETA {format_duration(left * per if per else None)})")


def cmd_evolve(args) -> int:
    from nervo.host import evolution, genome
    from nervo.host.evolve_options import executor_from_args
    from nervo.host.errors import UsageError
    from nervo.host.manifest import ManifestError
    from nervo.sim.batch_eval import PopulationEvaluator
    from nervo.sim.servo_eval import is_servo_body

    if is_servo_body(args.body):
        # servo robots: onboard terminals at the board's rate, servo model, randomization
        from nervo.sim.servo_eval_cli import evolve_from_evolve_args

        return evolve_from_evolve_args(args)
    if args.fall_penalty is None:
        args.fall_penalty = 0.0

    preset, steps = _resolve(args)
    out_dir = args.resume or args.out
    if args.resume and args.out and args.resume != args.out:
        raise UsageError("--resume DIR continues DIR: drop --out, or give the same directory")
    if out_dir is None:
        raise UsageError("give --out DIR (where best.gait, log.jsonl, ... go) or --resume DIR")
    out = Path(out_dir)
    threads = args.workers or 2
    serial = args.executor == "serial"
    evaluator = PopulationEvaluator(args.body, args.terrain, steps=steps,
                                    nthread=threads if serial else 1,
                                    energy_weight=args.energy_weight,
                                    fall_penalty=args.fall_penalty)
    try:
        body = evaluator.body
    except (ManifestError, ValueError) as exc:
        raise InputError(str(exc)) from None
    manifest = body.manifest
    spec = genome.spec_for_body(manifest, preset.height)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    if serial:
        executor = watch = _GaitWatch(body.size_m, t0, out)
    else:
        watch = None
        executor = executor_from_args(args, "ray" if args.executor == "ray" else "local")
    prior = []
    if args.resume and (out / evolution.CHECKPOINT).exists():
        prior = evolution.resume_history(out)
        evolution.check_resume(out, spec, preset, args.seed)
    options = {"command": "nervo " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("nervo")
               else None, "body": manifest.name, "terrain": args.terrain, "preset": preset.name,
               "population": preset.population, "height": preset.height, "trials": preset.trials,
               "steps": steps, "seed": args.seed, "energy_weight": args.energy_weight,
               "fall_penalty": args.fall_penalty}

    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.generations, initial=len(prior), unit="gen", file=sys.stderr,
                   desc=manifest.name, dynamic_ncols=True)
    last = {"t": time.perf_counter(), "evals": prior[-1]["evaluations"] if prior else 0}
    history = list(prior)
    title = f"{manifest.name}, preset {preset.name}, seed {args.seed}"

    def on_generation(entry):
        history.append(entry)
        if len(history) % FITNESS_PNG_EVERY == 0:
            plot_fitness(history, out / "fitness.png", title)
        now = time.perf_counter()
        rate = (entry["evaluations"] - last["evals"]) / max(now - last["t"], 1e-9)
        last.update(t=now, evals=entry["evaluations"])
        if watch is not None and watch.records:
            with open(out / "gaits.jsonl", "a", encoding="utf-8") as fh:
                fh.write(json.dumps(watch.records[-1]) + "\n")
        if bar is not None:
            bar.set_postfix_str(f"gen {entry['generation']} best {entry['best']:.3f} "
                                f"mean {entry['mean']:.3f} {rate:.1f} eval/s", refresh=False)
            bar.update(1)

    try:
        result = evolution.run_evolution(evaluator, spec, preset, generations=args.generations,
                                         seed=args.seed, out_dir=out, resume=bool(args.resume),
                                         executor=executor, on_generation=on_generation)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0

    genes, which, held_out = choose_best(args, evaluator, spec, result, watch)
    info = {"selected": which, "best_fitness": result.best_fitness,
            "best_generation": result.best_generation, "generations": result.generation,
            "options": options, "versions": result.versions, "held_out": held_out}
    write_best(out, spec, genes, result.consts, manifest, info)
    plot_fitness(result.history, out / "fitness.png", title)
    gens_here = result.generation - len(prior)
    summary = {"out": str(out), "generations": result.generation,
               "best_fitness": result.best_fitness, "best_generation": result.best_generation,
               "selected": which, "held_out": held_out_brief(held_out), "wall_s": round(wall, 2),
               "s_per_generation": round(wall / max(gens_here, 1), 3),
               "first_gait": watch.first if watch is not None else None}
    print(json.dumps(summary))
    return 0
