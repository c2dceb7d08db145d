"""`nervo evolve BODY`: evolve a gait for any body in MuJoCo (docs/evolve.md,
docs/servo_evolution.md).

    nervo evolve luxo2 --preset thesis --generations 40 --out runs/luxo2
    nervo evolve humanoid --resume runs/humanoid --generations 200
    nervo evolve luxo2 --quick --out runs/demo       # small budget, a visible gait in minutes
    nervo evolve quadruped_xl330 --out runs/quad --generations 60     # a servo body

One command, one evaluator (sim/evaluator/batch_eval.py) for every body: the body's manifest
says which sensor model evaluates it (nervo.host.bodies.manifest.sensor_model). A servo body
takes the servo options too (--duration, --time-scale, the domain randomization,
sim/evaluator/servo_options.py); a thesis body refuses them. `nervo evolve-servo` is the same
command under its older name (the same parser; a note on stderr says so).

Writes, in DIR:
  checkpoint.npz, log.jsonl   the engine's (nervo.host.cognitive.evolution)
  best.gait                   the gait image of the best individual (see "best" below)
  best.json                   its parameters and formulas, readable
  fitness.png                 best, mean and worst fitness per generation (rewritten every
                              FITNESS_PNG_EVERY generations while the run goes on)
  gaits.jsonl                 per generation: the best upright individual's distance, and
                              whether it is a gait (>= one body length without falling)
  first_gait.json             the first generation that held a gait, with the wall time to it
  run.json                    the run's settings (host/gait/run_settings.py RunSettings),
                              written when it starts: compile, replay, evaluate, --resume and
                              virtual-robot read them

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
                                   choose_best, held_out_brief, note_older_name, plot_fitness,
                                   start_from_gait, write_best_of)
from nervo.host.errors import InputError, UsageError
from nervo.sim.evaluator.episode import AGGREGATES
from nervo.sim.evaluator import servo_options as sec
from nervo.sim.evaluator.evaluate_cli import (THESIS_TRIAL_OPTIONS, add_thesis_trial_arguments,
                                              refuse_thesis_trial_options, thesis_perturbation)
from nervo.host.bodies.manifest import ManifestError, is_servo_body
from nervo.host.cli_args import int_range, nonneg_float
from nervo.host.cognitive import evolution, genome
from nervo.host.gait.run_settings import read_run_settings
from nervo.host.cognitive.evolve_options import (add_evolution_arguments, executor_from_args,
                                                 preset_from_args)

MAX_STEPS = 10_000_000       # 10^4 s of simulated time per evaluation


def add_parser(subparsers) -> None:
    for name in ("evolve", "evolve-servo"):
        _add_parser(subparsers, name)


def _terrain_arg(text: str) -> str:
    import argparse

    from nervo.sim.evaluator.batch_eval import parse_terrains

    try:
        return ",".join(parse_terrains(text))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_parser(subparsers, name: str) -> None:
    older = name != "evolve"
    p = subparsers.add_parser(
        name, help="the older name of `nervo evolve`" if older else
        "evolve a gait for a body in MuJoCo",
        description="Evolve a gait (GA + GP, docs/thesis.md section 3) for a body, evaluated in "
                    "MuJoCo through the C core: a thesis body with MuJoCo's sensors every 1 ms, "
                    "a servo body at the board's rate with the firmware's terminals and K "
                    "randomized trials. Writes DIR/best.gait, best.json, log.jsonl, "
                    "fitness.png, run.json. See docs/evolve.md."
                    + (f" `nervo {name}` is the older name of `nervo evolve`." if older else ""))
    p.add_argument("body", help="body name (bodies/NAME, NAME:VARIANT) or manifest path")
    p.add_argument("--terrain", default="flat", type=_terrain_arg, metavar="TERRAIN",
                   help="flat (default), ramp or rough, or several joined by commas "
                        "(flat,ramp): each individual runs its trials on every one, and "
                        "--aggregate is over them all")
    p.add_argument("--steps", type=int_range(1, MAX_STEPS), default=None,
                   help="control ticks per evaluation (default 10000 of 1 ms for the thesis "
                        "bodies, the thesis's 10 s; a servo body takes steps of 1 ms as its "
                        "--duration)")
    p.add_argument("--height", type=int_range(2, 12), default=None,
                   help="program tree height (default: the preset's, thesis 10; a servo body: "
                        "the manifest's board.program_height). Not allowed with --preset "
                        "thesis on a thesis body")
    p.add_argument("--energy-weight", type=nonneg_float, default=0.0,
                   help="fitness -= weight x the energy term (thesis bodies: sum |ctrl change| "
                        "in rad, against jumpy gaits; servo bodies: sum |torque x velocity| dt "
                        "in J)")
    p.add_argument("--fall-penalty", type=nonneg_float, default=None, metavar="LENGTHS",
                   help="charge a fall this many body lengths (default 0 for the thesis bodies: "
                        "the thesis's fitness, where a fall only ends the evaluation; "
                        f"{sec.SERVO_FALL_PENALTY:g} for the servo bodies)")
    p.add_argument("--trials", type=int_range(1, 1000), default=None, metavar="K",
                   help="perturbed trials per individual (default: the preset's, thesis 1 "
                        "exact trial, default 3; docs/evaluate.md); servo bodies: randomized "
                        "trials")
    p.add_argument("--aggregate", choices=AGGREGATES, default="mean",
                   help="fitness over the trials: their mean (default) or the worst one")
    p.add_argument("--quick", action="store_true",
                   help=f"small budget for a demo: population {QUICK['population']}, "
                        f"{QUICK['generations']} generations, {QUICK['steps']} steps, tree "
                        f"height {QUICK['height']} (thesis bodies; not with --preset thesis; "
                        f"each unless given)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_selection_arguments(p)
    p.add_argument("--json", action="store_true",
                   help="print the run's summary as one JSON object (the default; kept for "
                        "the convention that every reporting command takes --json)")
    sec.add_randomization_arguments(p, shared=False)
    t = p.add_argument_group(
        "thesis bodies: the ranges of a perturbed trial (with --trials 2 or more; --mass-scale "
        "too; default: nervo evaluate's, docs/evaluate.md)")
    add_thesis_trial_arguments(t)
    add_evolution_arguments(p)
    p.add_argument("--from", dest="from_gait", metavar="GAIT",
                   help="start from a gait image (e.g. a shipped best.gait): its chromosome, "
                        "found again from the image, and mutants of it are the first "
                        "generation, with its constants (docs/evolve.md)")
    # one process, the Batch's threads do the parallel work (docs/field_notes.md: 2 threads here);
    # --workers K sets those threads (serial) or the worker processes (--executor local).
    # The servo options' defaults are the servo bodies' (filled in by _servo_defaults): None
    # here tells a thesis body's run that they were not given.
    p.set_defaults(executor="serial", func=cmd_evolve, older_name=name if older else None,
                   **{dest: None for dest in SERVO_DEFAULTS})
    for action in p._actions:
        if action.dest == "generations":
            action.default = None
            action.help = "generations in all (default 100; --quick: 6)"
        if action.dest == "executor":
            action.help = ("serial (default): this process, --workers threads; local: worker "
                           "processes, one thread each; ray (thesis bodies)")


# the servo options whose defaults only a servo body takes (servo_options.py), and the servo-
# only options a thesis body refuses
SERVO_DEFAULTS = {"duration": 10.0, "time_scale": sec.SERVO_TIME_SCALE,
                  "timestep_ms": sec.SERVO_TIMESTEP_MS, "max_speed": sec.SERVO_MAX_SPEED_RAD_S,
                  "soft_start_speed": sec.SERVO_SOFT_START_RAD_S, "threads": None}
SERVO_ONLY = (("no_randomize", "--no-randomize"), ("friction", "--friction"),
              ("kp_scale", "--kp-scale"), ("latency", "--latency"),
              ("angle_noise_ticks", "--angle-noise-ticks"),
              ("velocity_noise", "--velocity-noise"), ("backlash_deg", "--backlash-deg"),
              ("timestep_ms", "--timestep-ms"), ("max_speed", "--max-speed"),
              ("soft_start_speed", "--soft-start-speed"), ("loads", "--loads"), ("imu", "--imu"))


def _resolve(args, servo: bool = False):
    """Fill --quick's defaults and check the options; returns (preset, steps). A servo body's
    steps are its duration's control ticks, decided with its evaluator (_servo_defaults)."""
    quick = args.quick
    if args.generations is None:
        args.generations = QUICK["generations"] if quick else 100
    if args.duration is not None and not servo:
        steps = max(1, int(round(args.duration * 1000)))       # 1 ms steps
    else:
        steps = args.steps if args.steps is not None else (QUICK["steps"] if quick else 10_000)
    if steps < 1:
        raise UsageError("--steps must be >= 1")
    if quick and args.population is None:
        args.population = QUICK["population"]
    preset = preset_from_args(args)
    if servo:
        if args.trials:
            preset = preset.with_(trials=args.trials)
        return preset, steps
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


def _settings_of_resumed_run(args) -> None:
    """--resume DIR: the settings the command line leaves unset are the run's, from its
    run.json (host/gait/run_settings.py): the steps or duration, trials, fall penalty, time
    scale, the servo model and the terminal set; a thesis body's trial ranges."""
    if not args.resume or not Path(args.resume).is_dir():
        return
    rs = read_run_settings(args.resume)
    if rs is None:
        return
    if rs.servo:
        if args.steps is None and args.duration is None and rs.duration_s is not None:
            args.duration = rs.duration_s
        for dest, value in (("time_scale", rs.time_scale), ("max_speed", rs.max_speed_rad_s),
                            ("soft_start_speed", rs.soft_start_speed_rad_s),
                            ("timestep_ms", None if rs.timestep_s is None
                             else rs.timestep_s * 1e3)):
            if getattr(args, dest, None) is None and value is not None:
                setattr(args, dest, value)
        if not (args.loads or args.imu):
            args.loads, args.imu = rs.loads, rs.imu
    else:
        if args.steps is None and args.duration is None and rs.steps is not None:
            args.steps = rs.steps
        p = rs.perturbation
        trial_dests = [d for d, _ in THESIS_TRIAL_OPTIONS] + ["mass_scale"]
        if p is not None and (rs.trials or 1) > 1 and \
                all(getattr(args, d, None) is None for d in trial_dests):
            # the run's trial ranges, when the command line gives none of them
            args.start_joint_noise = p["joint_rad"]
            args.start_velocity_noise = p["joint_velocity_rad_s"]
            args.mass_scale = list(p["mass_scale"])
            args.friction_scale = list(p["friction_scale"])
    if args.trials is None and rs.trials is not None:
        args.trials = rs.trials
    if args.fall_penalty is None and rs.fall_penalty is not None:
        args.fall_penalty = rs.fall_penalty


def _servo_defaults(args) -> None:
    """A servo body's defaults for what was not given: the servo options', a fall penalty of
    SERVO_FALL_PENALTY; --steps (ms) as the duration."""
    for dest, default in SERVO_DEFAULTS.items():
        if getattr(args, dest, None) is None:
            setattr(args, dest, default)
    if args.fall_penalty is None:
        args.fall_penalty = sec.SERVO_FALL_PENALTY
    steps = args.steps if args.steps is not None else (QUICK["steps"] if args.quick else None)
    if steps is not None:
        args.duration = steps / 1000.0
    args.threads = args.workers or args.threads or 2


def _evaluator(args, servo: bool, steps: int, nthread: int, trials: int):
    """The run's PopulationEvaluator, its body loaded (errors here, not mid-run)."""
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator

    if servo:
        refuse_thesis_trial_options(args, args.body)
        args.threads = nthread
        return sec.make_evaluator(args, args.body, args.trials)
    given = [opt for dest, opt in SERVO_ONLY if getattr(args, dest, None) not in (None, False)]
    if given:
        raise UsageError(f"{', '.join(given)}: servo bodies only; {args.body} is a thesis body "
                         f"(docs/evolve.md)")
    given = [opt for dest, opt in THESIS_TRIAL_OPTIONS + (("mass_scale", "--mass-scale"),)
             if getattr(args, dest) is not None]
    if given and trials < 2:
        raise UsageError(f"{', '.join(given)}: the ranges of perturbed trials, and this run "
                         f"evaluates one exact trial: add --trials K (2 or more; not with "
                         f"--preset thesis)")
    if args.fall_penalty is None:
        args.fall_penalty = 0.0
    try:
        ev = PopulationEvaluator(args.body, args.terrain, steps=steps, nthread=nthread,
                                 energy_weight=args.energy_weight, aggregate=args.aggregate,
                                 fall_penalty=args.fall_penalty,
                                 time_scale=args.time_scale,   # None: the model's default
                                 perturbation=thesis_perturbation(args))
        ev.body  # load now: errors here, not in the middle of a run
    except (ManifestError, ValueError) as exc:
        raise InputError(str(exc)) from None
    return ev


def _run_dir(args) -> Path:
    out_dir = args.resume or args.out
    if args.resume and args.out and args.resume != args.out:
        raise UsageError("--resume DIR continues DIR: drop --out, or give the same directory")
    if out_dir is None:
        raise UsageError("give --out DIR (where best.gait, log.jsonl, ... go) or --resume DIR")
    return Path(out_dir)


def cmd_evolve(args) -> int:
    servo = is_servo_body(args.body)     # the manifest's sensor model (the one place)
    if args.steps is not None and args.duration is not None:
        raise UsageError("--steps and --duration say the same: give one")
    _settings_of_resumed_run(args)
    if servo:
        _servo_defaults(args)
    preset, steps = _resolve(args, servo)
    out = _run_dir(args)
    serial = args.executor == "serial"
    if servo and not serial:
        raise UsageError("a servo body evolves in this process (--executor serial): the Batch's "
                         "--threads do the parallel work")
    threads = args.workers or getattr(args, "threads", None) or 2
    evaluator = _evaluator(args, servo, steps, threads if serial else 1, preset.trials)
    body = evaluator.body
    manifest = body.manifest
    if servo:
        height = args.height or manifest.board.program_height
        if not 2 <= height <= 12:
            raise InputError(f"--height must be in 2..12, got {height}")
        preset = preset.with_(height=height)
    spec = genome.spec_for_body(manifest, preset.height)
    start = None
    if args.from_gait:
        start, from_record = start_from_gait(args.from_gait, evaluator, spec)
        if args.resume and (out / evolution.CHECKPOINT).exists():
            # the same command again with --resume: the run must have grown from this gait
            rs = read_run_settings(out)
            began = (rs.options or {}).get("from") if rs is not None else None
            if not began or began.get("sha256") != from_record["sha256"]:
                raise UsageError(f"--from {args.from_gait}: the run in {out} did not start "
                                 f"from this gait"
                                 + (f" (it started from {began['gait']})" if began else "")
                                 + ": drop --from to continue it")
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
               "aggregate": args.aggregate, "steps": evaluator.ticks, "seed": args.seed,
               "energy_weight": args.energy_weight, "fall_penalty": args.fall_penalty}
    if start is not None:
        options["from"] = from_record
    if servo:
        options.update({"duration_s": args.duration,
                        "randomization": evaluator.randomization.to_dict()
                        if evaluator.randomization else None,
                        "terminals": list(manifest.terminal_names),
                        "control_period_us": evaluator.control_period_us,
                        "time_scale": evaluator.time_scale})
    write_run_settings(out, evaluator, args, preset, options, resume=bool(args.resume))

    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.generations, initial=len(prior), unit="gen", file=sys.stderr,
                   desc=manifest.name, dynamic_ncols=True)
    last = {"t": time.perf_counter(), "evals": prior[-1]["evaluations"] if prior else 0}
    history = list(prior)
    title = f"{manifest.name}, preset {preset.name}, seed {args.seed}" + \
        (", randomized" if servo else "")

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
                                         executor=executor, on_generation=on_generation,
                                         start=start)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0

    genes, which, held_out = choose_best(args, evaluator, spec, result, watch)
    info = {"selected": which, "best_fitness": result.best_fitness,
            "best_generation": result.best_generation, "generations": result.generation,
            "options": options, "versions": result.versions, "held_out": held_out}
    write_best_of(out, evaluator, spec, genes, result.consts, info)
    plot_fitness(result.history, out / "fitness.png", title)
    gens_here = result.generation - len(prior)
    summary = {"out": str(out), "generations": result.generation,
               "best_fitness": result.best_fitness, "best_generation": result.best_generation,
               "selected": which, "held_out": held_out_brief(held_out), "wall_s": round(wall, 2),
               "s_per_generation": round(wall / max(gens_here, 1), 3),
               "first_gait": watch.first if watch is not None else None}
    print(json.dumps(summary))
    note_older_name(args, "evolve")
    return 0


def write_run_settings(out: Path, ev, args, preset, options: dict, *, resume: bool) -> None:
    """RUN_DIR/run.json: the evaluator's RunSettings (a resume keeps the start's versions)."""
    from nervo.host.versions import versions

    kept = None
    if resume:
        try:
            old = read_run_settings(out)
            kept = old.versions if old is not None else None
            began = (old.options or {}).get("from") if old is not None else None
            if began and "from" not in options:     # the gait it grew from stays on record
                options = {**options, "from": began}
        except ValueError:
            kept = None
    rs = ev.run_settings(generations=args.generations, options=options, trials=preset.trials,
                         versions=kept or versions())
    rs.write(out)
