"""The servo bodies' options that `nervo evolve`, `nervo evaluate` and `nervo replay` share: domain
randomization and the servo model (docs/servo_evolution.md), and the evaluator and gait they make
of them.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from nervo.host.cognitive import evolution
from nervo.host.gait import gait_build
from nervo.host.gait.run_settings import read_run_settings
from nervo.host.cognitive import genome as gn
from nervo.host.cli_args import float_range, int_range, nonneg_float, nonneg_int, positive_float
from nervo.host.errors import InputError
from nervo.host.bodies.manifest import ManifestError
from nervo.host.servo.servo_map import DEFAULT_MAX_SPEED_RAD_S, DEFAULT_SOFT_START_RAD_S
from nervo.sim.evaluator.episode import AGGREGATES
from nervo.sim.evaluator.servo_eval import Randomization, ServoPopulationEvaluator, terminal_set_of

# Defaults for servo bodies, from the quadruped runs of docs/servo_evolution.md: with the
# thesis's time constants (median tau 4.8 s) a 10 s trial never sees a step, and without a
# fall penalty the population lunges and falls.
SERVO_TIME_SCALE = 0.1     # = onboard_model.OnboardModel.DEFAULT_TIME_SCALE (tests/sim/test_servo_eval.py)
SERVO_FALL_PENALTY = 1.0
# the physics step (sim/evaluator/servo_eval.py's TIMESTEP_S, a literal here so the parser does not
# import the evaluator, which imports mujoco) and the firmware's goal rate limit (the servo map's);
# tests/sim/test_servo_eval.py checks they are the evaluator's
SERVO_TIMESTEP_MS = 2.0
SERVO_MAX_SPEED_RAD_S = DEFAULT_MAX_SPEED_RAD_S
SERVO_SOFT_START_RAD_S = DEFAULT_SOFT_START_RAD_S


def add_servo_model_arguments(g) -> None:
    """The options that shape how a servo body runs a gait, not the randomization: the physics
    step, the firmware's goal rate limit and the terminal set. Shared with `nervo replay`
    (sim/evaluator/replay.py), so a replay runs the gait as evolve-servo evaluated it."""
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


def add_randomization_arguments(p, *, shared: bool = True) -> None:
    """The servo bodies' evaluation options; shared=False leaves out those a parser already
    has for every body (--aggregate, --trials, --energy-weight, --fall-penalty, --terrain:
    `nervo evolve`)."""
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
    if shared:
        g.add_argument("--aggregate", choices=AGGREGATES, default="mean",
                       help="fitness over the trials (default mean)")
        g.add_argument("--trials", type=int_range(1, 10_000),
                       help="randomized trials per individual (default: the preset's; "
                            "evaluate: 20)")
    g.add_argument("--duration", type=float_range(0.0, 3600.0, lo_open=True), default=10.0,
                   metavar="S",
                   help="simulated seconds per trial (default 10)")
    g.add_argument("--time-scale", type=positive_float, default=SERVO_TIME_SCALE,
                   help="multiply the genome's CPG time constants T, tau in the gait image "
                        f"(default {SERVO_TIME_SCALE}: it brings the thesis's gene range, "
                        "0.01-15 s, near walking frequencies; docs/servo_evolution.md)")
    add_servo_model_arguments(g)
    if shared:
        g.add_argument("--energy-weight", type=nonneg_float, default=0.0,
                       help="fitness -= weight x sum |torque x velocity| dt (J)")
        g.add_argument("--fall-penalty", type=nonneg_float, default=SERVO_FALL_PENALTY,
                       metavar="LENGTHS",
                       help=f"charge a fall this many body lengths (default "
                            f"{SERVO_FALL_PENALTY}: without it the population learns to "
                            f"lunge and fall)")
        g.add_argument("--terrain", default="flat", choices=("flat", "ramp", "rough"))
    g.add_argument("--threads", type=int_range(1, 256), default=2,
                   help="Batch threads (default 2)")


def randomization_from_args(args, body: str):
    """The manifest's "randomization" section (if any), then the command line's overrides."""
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


def terminal_set_from(args) -> None:
    """Neither --loads nor --imu: take the terminal set the gait was evolved on, from the run's
    run.json (a run directory, or a gait file beside one) or from how many terminals the image
    reads (terminal_set_of)."""
    p = Path(args.gait)
    try:
        rs = read_run_settings(p)
        if rs is not None and rs.servo:
            args.loads, args.imu = rs.loads, rs.imu
        elif not p.is_dir():
            n = gait_build.load_gait(p).n_terminals
            args.loads, args.imu = terminal_set_of(int(n), args.body)
    except (OSError, ValueError, KeyError):
        pass    # as asked: the check below says what does not fit


def gait_of(path, ev):
    """A gait image file, or a run directory's best.gait or (running) best upright so far."""
    p = Path(path)
    if not p.is_dir():
        return gait_build.load_gait(p)
    if (p / "best.gait").is_file():
        return gait_build.load_gait(p / "best.gait")
    if (p / gait_build.RUN_FILE).is_file() and (p / evolution.CHECKPOINT).is_file():
        try:
            return gait_build.run_gait(p)     # built with the run's own settings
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
