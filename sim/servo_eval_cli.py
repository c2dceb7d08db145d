"""`nervo evolve-servo`, and the servo bodies' options that `nervo evaluate` and `nervo replay`
share: domain randomization and the servo model (docs/servo_evolution.md).

    nervo evolve-servo quadruped_xl330 --out runs/quad --generations 60
    nervo evaluate runs/quad/best.gait --trials 20 --json        # sim/evaluate_cli.py

evolve-servo is `nervo evolve` (sim/evolve_cli.py: the same options, run directory and files)
with the servo evaluator (sim/servo_eval.py): the controller at the board's rate, the firmware's
terminals, latency, goal clamps, and K randomized trials per individual.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from nervo.host.atomic import write_atomic
from nervo.host.errors import InputError, UsageError

HELD_OUT_SEED = 20_261_212     # evaluate-servo's default: not a trial seed of any generation



# Defaults for servo bodies, from the quadruped runs of docs/servo_evolution.md: with the
# thesis's time constants (median tau 4.8 s) a 10 s trial never sees a step, and without a
# fall penalty the population lunges and falls.
SERVO_TIME_SCALE = 0.1
SERVO_FALL_PENALTY = 1.0
# the physics step and the firmware's goal rate limit (sim/servo_eval.py's TIMESTEP_S and
# MAX_SPEED_RAD_S, SOFT_START_RAD_S; literals here so the CLI's parser does not import the
# evaluator; tests/sim/test_servo_eval.py checks they agree)
SERVO_TIMESTEP_MS = 2.0
SERVO_MAX_SPEED_RAD_S = 4.0
SERVO_SOFT_START_RAD_S = 0.5


def add_servo_model_arguments(g) -> None:
    """The options that shape how a servo body runs a gait, not the randomization: the physics
    step, the firmware's goal rate limit and the terminal set. Shared with `nervo replay`
    (sim/replay.py), so a replay runs the gait as evolve-servo evaluated it."""
    from nervo.host.cli_args import float_range, positive_float

    g.add_argument("--timestep-ms", type=float_range(0.0, 100.0, lo_open=True),
                   default=SERVO_TIMESTEP_MS,
                   help=f"physics step (default {SERVO_TIMESTEP_MS:g})")
    g.add_argument("--max-speed", type=positive_float, default=SERVO_MAX_SPEED_RAD_S,
                   metavar="RAD_S",
                   help=f"the servo map's max joint speed (default {SERVO_MAX_SPEED_RAD_S}, "
                        "docs/servo_map.md)")
    g.add_argument("--soft-start-speed", type=positive_float, default=SERVO_SOFT_START_RAD_S,
                   metavar="RAD_S",
                   help=f"the servo map's soft start speed: the firmware walks the goals to the "
                        f"gait's initial pose at it before the oscillators start (default "
                        f"{SERVO_SOFT_START_RAD_S}, docs/firmware.md)")
    g.add_argument("--loads", action="store_true",
                   help="the gait reads the servos' loads too (the firmware builds them; "
                        "replay finds this out from the image)")
    g.add_argument("--imu", action="store_true",
                   help="the gait reads the IMU too (needs an imu in the manifest and a "
                        "firmware that reads it)")


def add_randomization_arguments(p) -> None:
    from nervo.host.cli_args import (finite_float, float_range, int_range, nonneg_float,
                                     nonneg_int, positive_float)

    g = p.add_argument_group("servo evaluation and domain randomization (docs/servo_evolution.md)")
    g.add_argument("--no-randomize", action="store_true",
                   help="nominal model, the manifest's latency, no noise or play")
    g.add_argument("--mass-scale", nargs=2, type=positive_float, metavar=("LO", "HI"))
    g.add_argument("--friction", nargs=2, type=positive_float, metavar=("LO", "HI"))
    g.add_argument("--kp-scale", nargs=2, type=positive_float, metavar=("LO", "HI"))
    g.add_argument("--latency", nargs=2, type=nonneg_int, metavar=("LO", "HI"),
                   help="bus latency in control ticks (default 1 2)")
    g.add_argument("--angle-noise-ticks", type=nonneg_float)
    g.add_argument("--velocity-noise", type=nonneg_float, metavar="RAD_S")
    g.add_argument("--backlash-deg", nargs=2, type=nonneg_float, metavar=("LO", "HI"))
    g.add_argument("--aggregate", choices=("mean", "worst"), default="mean",
                   help="fitness over the trials (default mean)")
    g.add_argument("--trials", type=int_range(1, 10_000),
                   help="randomized trials per individual (default: the preset's; "
                        "evaluate-servo: 20)")
    g.add_argument("--duration", type=float_range(0.0, 3600.0, lo_open=True), default=10.0,
                   metavar="S",
                   help="simulated seconds per trial (default 10)")
    g.add_argument("--time-scale", type=positive_float, default=SERVO_TIME_SCALE,
                   help="multiply the genome's CPG time constants T, tau in the gait image "
                        f"(default {SERVO_TIME_SCALE}: it brings the thesis's gene range, "
                        "0.01-15 s, near walking frequencies; docs/servo_evolution.md)")
    add_servo_model_arguments(g)
    g.add_argument("--energy-weight", type=nonneg_float, default=0.0,
                   help="fitness -= weight x sum |torque x velocity| dt (J)")
    g.add_argument("--fall-penalty", type=nonneg_float, default=SERVO_FALL_PENALTY,
                   metavar="LENGTHS",
                   help=f"charge a fall this many body lengths (default {SERVO_FALL_PENALTY}: "
                        "without it the population learns to lunge and fall)")
    g.add_argument("--terrain", default="flat", choices=("flat", "ramp", "rough"))
    g.add_argument("--threads", type=int_range(1, 256), default=2,
                   help="Batch threads (default 2)")


def randomization_from_args(args, body: str):
    """The manifest's "randomization" section (if any), then the command line's overrides."""
    from nervo.sim.servo_eval import Randomization

    if args.no_randomize:
        return None
    try:
        r = Randomization.from_manifest(body)
        over = {}
        for opt, key in (("mass_scale", "mass_scale"), ("friction", "friction"),
                         ("kp_scale", "kp_scale"), ("latency", "latency_ticks"),
                         ("backlash_deg", "backlash_deg")):
            v = getattr(args, opt)
            if v is not None:
                over[key] = tuple(v)
        if args.angle_noise_ticks is not None:
            over["angle_noise_ticks"] = args.angle_noise_ticks
        if args.velocity_noise is not None:
            over["velocity_noise_rad_s"] = args.velocity_noise
        return r.with_(**over)
    except ValueError as exc:
        raise InputError(str(exc)) from None


def make_evaluator(args, body: str, trials=None):
    from nervo.host.manifest import ManifestError
    from nervo.sim.servo_eval import ServoPopulationEvaluator

    try:
        ev = ServoPopulationEvaluator(
            body, args.terrain, duration_s=args.duration, timestep_s=args.timestep_ms * 1e-3,
            nthread=args.threads, trials=trials, aggregate=args.aggregate,
            energy_weight=args.energy_weight, fall_penalty=args.fall_penalty,
            randomization=randomization_from_args(args, body), loads=args.loads, imu=args.imu,
            max_speed_rad_s=args.max_speed, soft_start_speed_rad_s=args.soft_start_speed,
            time_scale=args.time_scale)
        ev.body  # load now: errors here, not in the middle of a run
    except (ManifestError, ValueError) as exc:
        raise InputError(str(exc)) from None
    return ev


def add_parser(subparsers) -> None:
    from nervo.host.cli_args import int_range
    from nervo.host.evolve_options import add_evolution_arguments

    q = subparsers.add_parser(
        "evolve-servo", help="evolve a gait for a servo body, randomized (as nervo evolve)",
        description="nervo evolve for a servo body: the board's control rate, the firmware's "
                    "terminals and goal clamps, K randomized trials per individual. Writes "
                    "DIR/best.gait etc. as nervo evolve (docs/servo_evolution.md).")
    q.add_argument("body", help="servo body name (bodies/NAME) or manifest path")
    q.add_argument("--height", type=int_range(2, 12), default=None,
                   help="program tree height (default: the manifest's board.program_height)")
    q.add_argument("--no-progress", action="store_true")
    from nervo.sim.evolve_cli import add_selection_arguments

    add_selection_arguments(q)
    q.add_argument("--json", action="store_true",
                   help="print the run's summary as one JSON object (the default)")
    add_randomization_arguments(q)
    add_evolution_arguments(q)
    q.set_defaults(executor="serial", func=cmd_evolve_servo)


def terminal_set_from(args) -> None:
    """Neither --loads nor --imu: take the terminal set the gait was evolved on, from a run
    directory's run.json or from how many terminals the image reads (terminal_set_of)."""
    from nervo.host import gait_build
    from nervo.sim.servo_eval import terminal_set_of

    p = Path(args.gait)
    try:
        if p.is_dir():
            run = json.loads((p / gait_build.RUN_FILE).read_text())
            args.loads, args.imu = bool(run["loads"]), bool(run["imu"])
        else:
            n = gait_build.load_gait(p).n_terminals
            args.loads, args.imu = terminal_set_of(int(n), args.body)
    except (OSError, ValueError, KeyError):
        pass    # as asked: the check below says what does not fit


def gait_of(path, ev):
    """A gait image file, or a run directory's best.gait or (running) best upright so far."""
    from nervo.host import evolution, gait_build
    from nervo.host import genome as gn

    p = Path(path)
    if not p.is_dir():
        return gait_build.load_gait(p)
    if (p / "best.gait").is_file():
        return gait_build.load_gait(p / "best.gait")
    if (p / gait_build.RUN_FILE).is_file() and (p / evolution.CHECKPOINT).is_file():
        try:
            return gait_build.servo_gait_from_run(p)     # built with the run's own settings
        except ValueError as exc:
            raise InputError(str(exc)) from None
    if not (p / evolution.CHECKPOINT).is_file():
        raise InputError(f"{p}: no best.gait and no {evolution.CHECKPOINT}: not a run directory")
    meta, arrays = evolution.load_checkpoint(p)
    genes = arrays["best_genes"]
    if (p / "best_upright.npz").is_file():
        with np.load(p / "best_upright.npz") as z:
            genes = z["genes"].copy()
    spec = gn.GenomeSpec.from_dict(meta["spec"])
    try:
        return ev.gait_image(spec, genes, arrays["consts"])
    except ValueError as exc:
        raise InputError(f"{p}: {exc} (add or drop --loads / --imu as in the run)") from None


def write_best_servo(out: Path, ev, spec, genes, consts, info: dict) -> None:
    """best.gait (CPG step = the control period) and best.json, as evolve_cli.write_best."""
    from nervo.sim import evolve_cli

    man = ev.manifest
    image = ev.gait_image(spec, genes, consts)
    evolve_cli.write_best(out, spec, genes, consts, man, info)   # best.json (+ a 1 ms image)
    image.save(out / "best.gait")                                # replaced: the board's step
    doc = json.loads((out / "best.json").read_text())
    doc["step_us"] = ev.control_period_us
    doc["time_scale"] = ev.time_scale
    doc["cpg"]["tau_s"] = [float(v) for v in image.tau_s]       # what the image runs
    doc["cpg"]["T_s"] = [float(v) for v in image.T_s]
    doc["terminals"] = list(man.terminal_names)
    write_atomic(out / "best.json", json.dumps(doc, indent=1) + "\n")


def cmd_evolve_servo(args) -> int:
    from nervo.host import evolution, genome
    from nervo.host.errors import UsageError
    from nervo.host.evolve_options import preset_from_args
    from nervo.sim import evolve_cli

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
    watch = evolve_cli._GaitWatch(ev.body.size_m, t0, out)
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
    from nervo.host.gait_build import RUN_FILE
    from nervo.host.versions import versions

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
        if len(history) % evolve_cli.FITNESS_PNG_EVERY == 0:
            evolve_cli.plot_fitness(history, out / "fitness.png", title)
        if not args.no_progress:
            print(evolve_cli.progress_line(entry, len(history) - len(prior), args.generations,
                                           time.perf_counter() - t0),
                  file=sys.stderr, flush=True)

    result = evolution.run_evolution(ev, spec, preset, generations=args.generations,
                                     seed=args.seed, out_dir=out, resume=bool(args.resume),
                                     executor=watch, on_generation=on_generation)
    genes, which, held_out = evolve_cli.choose_best(args, ev, spec, result, watch)
    info = {"selected": which, "best_fitness": result.best_fitness,
            "best_generation": result.best_generation, "generations": result.generation,
            "options": options, "versions": result.versions, "held_out": held_out}
    write_best_servo(out, ev, spec, genes, result.consts, info)
    evolve_cli.plot_fitness(result.history, out / "fitness.png", title)
    print(json.dumps({"out": str(out), "generations": result.generation,
                      "best_fitness": result.best_fitness, "selected": which,
                      "held_out": evolve_cli.held_out_brief(held_out),
                      "wall_s": round(time.perf_counter() - t0, 1),
                      "first_gait": watch.first}))
    return 0


def evolve_from_evolve_args(args) -> int:
    """`nervo evolve SERVO_BODY`: map nervo evolve's options (sim/evolve_cli.py) onto
    evolve-servo's, randomization at its defaults (the manifest's), and run it.

    evolve's --steps (ms of 1 ms) becomes the duration, --workers the Batch threads; --quick
    keeps evolve's small budget."""
    import argparse

    from nervo.sim import evolve_cli

    p = argparse.ArgumentParser(add_help=False)
    add_randomization_arguments(p)
    ns = p.parse_args([])
    for k, v in vars(args).items():
        if v is not None or not hasattr(ns, k):   # an option evolve left unset keeps our default
            setattr(ns, k, v)
    quick = bool(getattr(args, "quick", False))
    if ns.generations is None:
        ns.generations = evolve_cli.QUICK["generations"] if quick else 100
    steps = getattr(args, "steps", None)
    if steps is None and quick:
        steps = evolve_cli.QUICK["steps"]
    if steps is not None:
        if steps < 1:
            raise InputError("--steps must be >= 1")
        ns.duration = steps / 1000.0
    if quick and ns.population is None:
        ns.population = evolve_cli.QUICK["population"]
    ns.threads = getattr(args, "workers", None) or 2
    ns.executor = "serial"
    ns.no_progress = getattr(args, "no_progress", False)
    return cmd_evolve_servo(ns)
