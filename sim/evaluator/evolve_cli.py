"""`nervo evolve BODY`: evolve a gait for a body in MuJoCo (docs/evolve.md).

    nervo evolve luxo2 --preset thesis --generations 40 --out runs/luxo2
    nervo evolve humanoid --resume runs/humanoid --generations 200
    nervo evolve luxo2 --quick --out runs/demo       # small budget, a visible gait in minutes

Writes, in DIR:
  checkpoint.npz, log.jsonl   the engine's (nervo.host.cognitive.evolution)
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

from nervo.sim.evaluator.evolve_run import (FITNESS_PNG_EVERY, QUICK, GaitWatch, add_selection_arguments,
                                   choose_best, held_out_brief, plot_fitness, write_best)
from nervo.host.errors import InputError, UsageError
from nervo.sim.evaluator.episode import AGGREGATES
from nervo.host.bodies.manifest import ManifestError
from nervo.host.cli_args import int_range, nonneg_float
from nervo.host.cognitive import evolution, genome
from nervo.host.cognitive.evolve_options import (add_evolution_arguments, executor_from_args,
                                                 preset_from_args)
from nervo.sim.evaluator.servo_eval import is_servo_body
from nervo.sim.evaluator.servo_eval_cli import evolve_from_evolve_args

MAX_STEPS = 10_000_000       # 10^4 s of simulated time per evaluation


def add_parser(subparsers) -> None:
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
    p.add_argument("--trials", type=int_range(1, 1000), default=None, metavar="K",
                   help="perturbed trials per individual (default: the preset's, thesis 1 "
                        "exact trial, default 3; docs/evaluate.md); servo bodies: randomized "
                        "trials")
    p.add_argument("--aggregate", choices=AGGREGATES, default="mean",
                   help="fitness over the trials: their mean (default) or the worst one")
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
    if args.trials is not None:
        if args.preset == "thesis" and args.trials != preset.trials:
            raise UsageError("--preset thesis evaluates one exact trial (table 5.1): drop "
                             "--trials, or use --preset default")
        preset = preset.with_(trials=args.trials)
    if args.generations < 1:
        raise UsageError("--generations must be >= 1")
    return preset, steps


def cmd_evolve(args) -> int:
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator

    if is_servo_body(args.body):
        # servo robots: onboard terminals at the board's rate, servo model, randomization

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
                                    aggregate=args.aggregate, fall_penalty=args.fall_penalty)
    try:
        body = evaluator.body
    except (ManifestError, ValueError) as exc:
        raise InputError(str(exc)) from None
    manifest = body.manifest
    spec = genome.spec_for_body(manifest, preset.height)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    if serial:
        executor = watch = GaitWatch(body.size_m, t0, out)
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
               "aggregate": args.aggregate, "steps": steps, "seed": args.seed,
               "energy_weight": args.energy_weight, "fall_penalty": args.fall_penalty}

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
