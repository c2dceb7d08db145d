"""`nervo evaluate GAIT`: a gait's held-out robustness, in K perturbed trials, for every body
(docs/evaluate.md).

    nervo evaluate docs/results/frog/best.gait --trials 20 --json
    nervo evaluate docs/results/quadruped_xl330/best.gait --terrain ramp --trials 20
    nervo evaluate runs/quad --trials 20              # a run directory: its best gait

The body is the run's (run.json in the run directory or beside the gait file), else the one the
image names (or --body). One evaluator, PopulationEvaluator (sim/evaluator/batch_eval.py), runs
every body with its sensor model's trials: a thesis body's Perturbation (start pose, start
velocities, masses, friction), a servo body's domain randomization. Either way the trials come from --seed alone, a seed no evolution
trains on, so the figures are held out, and the same seed gives the same figures bit for bit.

`evaluate-servo GAIT --body B` is the same command under its older name (the same parser; a
one-line note on stderr says so).

One result line (--json) carries: trials, falls, worst_m, median_m, mean_m, body_length_m,
worst_body_lengths, and each trial's distance_m and fell.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from nervo.sim.evaluator import servo_options as sec
from nervo.sim.evaluator.held_out import HELD_OUT_SEED, TRIALS, summary
from nervo.host.errors import InputError, UsageError
from nervo.host.bodies.manifest import ManifestError
from nervo.host.cli_args import float_range, int_range, seed_int
from nervo.host.gait import gait_build
from nervo.host.gait.run_settings import read_run_settings
from nervo.host.versions import mujoco_mismatch
from nervo.sim.evaluator.replay import body_of_image
from nervo.host.bodies.manifest import is_servo_body
from nervo.sim.evaluator.evolve_run import note_older_name


def add_parser(subparsers) -> None:
    for name, helptext in (("evaluate", "held-out perturbed trials of a gait, on any body"),
                           ("evaluate-servo", "the older name of `nervo evaluate`")):
        p = subparsers.add_parser(
            name, help=helptext,
            description="Run a gait image in K fresh perturbed trials (a thesis body: start "
                        "pose and velocities, masses, friction; a servo body: the domain "
                        "randomization) and print each trial's distance, the worst, median "
                        "and mean, and the falls (docs/evaluate.md).")
        p.add_argument("gait", help="gait image file, or a run directory (its best.gait, or "
                                    "while a servo run goes on its best upright individual)")
        p.add_argument("--body", help="body name or manifest path (default: the one the image "
                                      "names)")
        p.add_argument("--seed", type=seed_int, default=HELD_OUT_SEED,
                       help=f"trial seed (default {HELD_OUT_SEED}, never a training seed)")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        t = p.add_argument_group("thesis bodies")
        t.add_argument("--steps", type=int_range(1, 10_000_000), default=10_000,
                       help="steps of 1 ms per trial (default 10000, the thesis's 10 s)")
        add_thesis_trial_arguments(t)
        sec.add_randomization_arguments(p)
        p.set_defaults(func=cmd_evaluate, older_name=None if name == "evaluate" else name)


# a thesis body's trial ranges on the command line (with --mass-scale, which servo bodies share):
# (args attribute, option)
THESIS_TRIAL_OPTIONS = (("start_joint_noise", "--start-joint-noise"),
                        ("start_velocity_noise", "--start-velocity-noise"),
                        ("friction_scale", "--friction-scale"))


def add_thesis_trial_arguments(g) -> None:
    """The ranges of a thesis body's perturbed trials (Perturbation), for `nervo evaluate` and
    `nervo evolve`; --mass-scale is the servo options' (the same meaning for both kinds)."""
    from nervo.sim.evaluator.thesis_model import Perturbation

    d = Perturbation()
    g.add_argument("--start-joint-noise", type=float_range(0.0, 1.0), metavar="RAD",
                   help=f"start pose offsets U(-a, a) per joint (default {d.joint_rad:g})")
    g.add_argument("--start-velocity-noise", type=float_range(0.0, 100.0), metavar="RAD_S",
                   help=f"start joint velocities U(-a, a) (default "
                        f"{d.joint_velocity_rad_s:g})")
    g.add_argument("--friction-scale", nargs=2, type=float_range(0.0, 100.0, lo_open=True),
                   metavar=("LO", "HI"),
                   help="friction x U(lo, hi) (default {:g} {:g})".format(*d.friction_scale))


def refuse_thesis_trial_options(args, body: str) -> None:
    """UsageError naming the thesis bodies' range options given for servo body `body`."""
    given = [opt for dest, opt in THESIS_TRIAL_OPTIONS if getattr(args, dest) is not None]
    if given:
        raise UsageError(f"{', '.join(given)}: thesis bodies only; {body} is a servo body, "
                         f"whose trials take the randomization options (--mass-scale, "
                         f"--friction, --latency, ...: docs/servo_evolution.md)")


def thesis_perturbation(args):
    """The thesis bodies' Perturbation with the command line's overrides; None with
    --no-randomize."""
    from nervo.sim.evaluator.thesis_model import Perturbation

    if getattr(args, "no_randomize", False):
        return None
    over = {}
    if args.start_joint_noise is not None:
        over["joint_rad"] = args.start_joint_noise
    if args.start_velocity_noise is not None:
        over["joint_velocity_rad_s"] = args.start_velocity_noise
    if args.mass_scale is not None:
        over["mass_scale"] = tuple(args.mass_scale)
    if args.friction_scale is not None:
        over["friction_scale"] = tuple(args.friction_scale)
    return Perturbation(**over)


def _thesis_image(path: Path):
    """A gait file, or a run directory's best.gait (while the run goes on: its best so far,
    built with the run's settings from run.json)."""
    if path.is_dir() and not (path / "best.gait").is_file() and \
            (path / gait_build.RUN_FILE).is_file():
        return gait_build.run_gait(path)
    return gait_build.load_gait(path / "best.gait" if path.is_dir() else path)


SERVO_ONLY = (("friction", "--friction"), ("kp_scale", "--kp-scale"), ("latency", "--latency"),
              ("angle_noise_ticks", "--angle-noise-ticks"),
              ("velocity_noise", "--velocity-noise"), ("backlash_deg", "--backlash-deg"),
              ("loads", "--loads"), ("imu", "--imu"))


def evaluate_thesis(args, body: str, trials: int):
    """(summary dict, the evaluator) of a thesis-body gait in `trials` perturbed trials; a
    servo body's randomization option given for a thesis body is a usage error, not ignored."""
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator

    given = [opt for dest, opt in SERVO_ONLY if getattr(args, dest, None) not in (None, False)]
    if given:
        raise UsageError(f"{', '.join(given)}: servo bodies only; {body} is a thesis body, "
                         f"whose trials take --start-joint-noise, --start-velocity-noise, "
                         f"--mass-scale and --friction-scale (docs/evaluate.md)")

    ev = PopulationEvaluator(body, args.terrain, steps=args.steps, nthread=args.threads,
                             energy_weight=args.energy_weight, trials=trials,
                             fall_penalty=0.0, perturbation=thesis_perturbation(args))
    image = _thesis_image(Path(args.gait))
    _, dist, fell = ev.evaluate_images([image.to_bytes()], args.seed,
                                       trials if ev.perturbation is not None else 1)
    return summary(dist[:, 0], fell[:, 0], ev.body.size_m), ev


def evaluate_servo(args, body: str, trials: int):
    """(summary dict, the evaluator) of a servo-body gait in `trials` randomized trials; a
    thesis body's range option given for a servo body is a usage error, not ignored."""
    refuse_thesis_trial_options(args, body)
    args.body = body
    if not (args.loads or args.imu):
        sec.terminal_set_from(args)
    ev = sec.make_evaluator(args, body, trials)
    image = sec.gait_of(args.gait, ev)
    man = ev.manifest
    if image.n_terminals != len(man.terminal_names):
        raise InputError(f"{args.gait} reads {image.n_terminals} terminals; {man.name} evaluated "
                       f"with {len(man.terminal_names)} (add or drop --loads / --imu)")
    if int(image.step_us) != ev.control_period_us:
        print(f"warning: the gait's CPG step is {image.step_us} us, the board's control period "
              f"{ev.control_period_us} us", file=sys.stderr)
    _, dist, fell = ev.evaluate_images([image.to_bytes()], args.seed, trials)
    out = summary(dist[:, 0], fell[:, 0], ev.body.size_m)
    out["randomization"] = ev.randomization.to_dict() if ev.randomization else None
    return out, ev


def body_of_gait(path: Path) -> str:
    """The body a gait file (or a run directory's) was evolved for: the run's settings
    (run.json in the directory, or beside the file), else the one the image names."""
    rs = read_run_settings(path)
    if rs is not None:
        return rs.body
    if path.is_dir():
        path = path / "best.gait"
    return body_of_image(gait_build.load_gait(path).body_name)


def evaluate_gait(args) -> dict:
    """The result of `nervo evaluate` with these parsed arguments (the JSON line's object);
    InputError for what the user must fix."""
    trials = args.trials or TRIALS
    if trials < 1:
        raise InputError("--trials must be >= 1")
    if args.steps < 1:
        raise InputError("--steps must be >= 1")
    gait = Path(args.gait)
    try:
        body = args.body or body_of_gait(gait)
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"cannot read {gait}: {exc}") from None
    warning = mujoco_mismatch(gait)
    if warning:
        print(warning, file=sys.stderr)
    t = time.perf_counter()
    try:
        if is_servo_body(body):
            out, ev = evaluate_servo(args, body, trials)
        else:
            out, ev = evaluate_thesis(args, body, trials)
    except (ManifestError, ValueError, OSError) as exc:
        raise InputError(f"cannot evaluate {gait} on {body}: {exc}") from None
    return {"gait": str(gait), "body": ev.body.name, "terrain": args.terrain,
            "seed": args.seed, **out, "wall_s": round(time.perf_counter() - t, 2)}


def cmd_evaluate(args) -> int:
    out = evaluate_gait(args)
    if args.json:
        print(json.dumps(out))
    else:
        for k, (v, fl) in enumerate(zip(out["distance_m"], out["fell"])):
            print(f"trial {k:2d}: {v:+.3f} m{'  fell' if fl else ''}")
        print(f"worst {out['worst_m']:.3f} m, median {out['median_m']:.3f} m, "
              f"{out['falls']} of {out['trials']} fell ({out['worst_body_lengths']:.2f} body "
              f"lengths of {out['body_length_m']:.3f} m worst)")
    note_older_name(args, "evaluate")
    return 0
