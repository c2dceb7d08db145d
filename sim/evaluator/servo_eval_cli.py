"""`nervo evolve-servo`: `nervo evolve` for a servo body (docs/servo_evolution.md); its options,
shared with `nervo evaluate` and `nervo replay`, are in sim/evaluator/servo_options.py.

    nervo evolve-servo quadruped_xl330 --out runs/quad --generations 60
    nervo evaluate runs/quad/best.gait --trials 20 --json        # sim/evaluator/evaluate_cli.py

evolve-servo is `nervo evolve` (sim/evaluator/evolve_run.py: the same options, run directory and
files) with the servo evaluator (sim/evaluator/servo_eval.py): the controller at the board's rate,
the firmware's terminals, latency, goal clamps, and K randomized trials per individual.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from nervo.host.atomic import write_atomic
from nervo.sim.evaluator.evolve_run import add_selection_arguments
from nervo.sim.evaluator.servo_options import (add_randomization_arguments, make_evaluator,
                                               write_best_servo)
from nervo.host.errors import InputError, UsageError
from nervo.host.cli_args import int_range
from nervo.host.cognitive import evolution, genome
from nervo.host.cognitive.evolve_options import add_evolution_arguments, preset_from_args
from nervo.host.gait.gait_build import RUN_FILE
from nervo.host.versions import versions
from nervo.sim.evaluator import evolve_run


def add_parser(subparsers) -> None:
    q = subparsers.add_parser(
        "evolve-servo", help="evolve a gait for a servo body, randomized (as nervo evolve)",
        description="nervo evolve for a servo body: the board's control rate, the firmware's "
                    "terminals and goal clamps, K randomized trials per individual. Writes "
                    "DIR/best.gait etc. as nervo evolve (docs/servo_evolution.md).")
    q.add_argument("body", help="servo body name (bodies/NAME) or manifest path")
    q.add_argument("--height", type=int_range(2, 12), default=None,
                   help="program tree height (default: the manifest's board.program_height)")
    q.add_argument("--no-progress", action="store_true")
    add_selection_arguments(q)
    q.add_argument("--json", action="store_true",
                   help="print the run's summary as one JSON object (the default)")
    add_randomization_arguments(q)
    add_evolution_arguments(q)
    q.set_defaults(executor="serial", func=cmd_evolve_servo)


def cmd_evolve_servo(args) -> int:
    out_dir = args.resume or args.out
    if args.resume and args.out and args.resume != args.out:
        raise UsageError("--resume DIR continues DIR: drop --out, or give the same directory")
    if out_dir is None:
        raise UsageError("give --out DIR or --resume DIR")
    if args.executor != "serial":
        raise UsageError("evolve-servo runs in this process (--executor serial): the Batch's "
                       "--threads do the parallel work")
    out = Path(out_dir)
    preset = preset_from_args(args)
    ev = make_evaluator(args, args.body, args.trials)
    man = ev.manifest
    height = args.height or man.board.program_height
    if not 2 <= height <= 12:
        raise InputError(f"--height must be in 2..12, got {height}")
    preset = preset.with_(height=height)
    if args.trials:
        preset = preset.with_(trials=args.trials)
    spec = genome.spec_for_body(man, preset.height)
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    watch = evolve_run.GaitWatch(ev.body.size_m, t0, out)
    prior = []
    if args.resume and (out / evolution.CHECKPOINT).exists():
        prior = evolution.resume_history(out)
        evolution.check_resume(out, spec, preset, args.seed)
    options = {"command": "nervo " + " ".join(sys.argv[1:]), "body": man.name,
               "terrain": args.terrain, "preset": preset.name, "population": preset.population,
               "height": preset.height, "trials": preset.trials, "seed": args.seed,
               "duration_s": args.duration, "aggregate": args.aggregate,
               "randomization": ev.randomization.to_dict() if ev.randomization else None,
               "terminals": list(man.terminal_names), "step_us": ev.control_period_us,
               "time_scale": ev.time_scale, "fall_penalty": args.fall_penalty}
    # the settings a gait of this run is built with, for nervo compile RUN_DIR while it runs

    run = {"kind": "evolve-servo", "manifest": args.body, "loads": ev.loads, "imu": ev.imu,
           "step_us": ev.control_period_us, "time_scale": ev.time_scale,
           "generations": args.generations, "options": options, "versions": versions()}
    if args.resume and (out / RUN_FILE).is_file():     # a resume keeps the start's versions
        try:
            run["versions"] = json.loads((out / RUN_FILE).read_text())["versions"]
        except (OSError, ValueError, KeyError):
            pass
    write_atomic(out / RUN_FILE, json.dumps(run, indent=1) + "\n")

    history = list(prior)
    title = f"{man.name}, preset {preset.name}, seed {args.seed}, randomized"

    def on_generation(entry):
        history.append(entry)
        if watch.records:
            with open(out / "gaits.jsonl", "a", encoding="utf-8") as fh:
                fh.write(json.dumps(watch.records[-1]) + "\n")
        if len(history) % evolve_run.FITNESS_PNG_EVERY == 0:
            evolve_run.plot_fitness(history, out / "fitness.png", title)
        if not args.no_progress:
            print(evolve_run.progress_line(entry, len(history) - len(prior), args.generations,
                                           time.perf_counter() - t0),
                  file=sys.stderr, flush=True)

    result = evolution.run_evolution(ev, spec, preset, generations=args.generations,
                                     seed=args.seed, out_dir=out, resume=bool(args.resume),
                                     executor=watch, on_generation=on_generation)
    genes, which, held_out = evolve_run.choose_best(args, ev, spec, result, watch)
    info = {"selected": which, "best_fitness": result.best_fitness,
            "best_generation": result.best_generation, "generations": result.generation,
            "options": options, "versions": result.versions, "held_out": held_out}
    write_best_servo(out, ev, spec, genes, result.consts, info)
    evolve_run.plot_fitness(result.history, out / "fitness.png", title)
    print(json.dumps({"out": str(out), "generations": result.generation,
                      "best_fitness": result.best_fitness, "selected": which,
                      "held_out": evolve_run.held_out_brief(held_out),
                      "wall_s": round(time.perf_counter() - t0, 1),
                      "first_gait": watch.first}))
    return 0


def evolve_from_evolve_args(args) -> int:
    """`nervo evolve SERVO_BODY`: map nervo evolve's options (sim/evaluator/evolve_run.py) onto
    evolve-servo's, randomization at its defaults (the manifest's), and run it.

    evolve's --steps (ms of 1 ms) becomes the duration, --workers the Batch threads; --quick
    keeps evolve's small budget."""
    import argparse

    p = argparse.ArgumentParser(add_help=False)
    add_randomization_arguments(p)
    ns = p.parse_args([])
    for k, v in vars(args).items():
        if v is not None or not hasattr(ns, k):   # an option evolve left unset keeps our default
            setattr(ns, k, v)
    quick = bool(getattr(args, "quick", False))
    if ns.generations is None:
        ns.generations = evolve_run.QUICK["generations"] if quick else 100
    steps = getattr(args, "steps", None)
    if steps is None and quick:
        steps = evolve_run.QUICK["steps"]
    if steps is not None:
        if steps < 1:
            raise InputError("--steps must be >= 1")
        ns.duration = steps / 1000.0
    if quick and ns.population is None:
        ns.population = evolve_run.QUICK["population"]
    ns.threads = getattr(args, "workers", None) or 2
    ns.executor = "serial"
    ns.no_progress = getattr(args, "no_progress", False)
    return cmd_evolve_servo(ns)
