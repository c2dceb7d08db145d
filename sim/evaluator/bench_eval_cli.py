"""`nervo bench eval BODY`: the command around sim/evaluator/bench_eval.py (closed-loop
population evaluation vs open-loop mujoco.rollout; docs/results.md)."""
from __future__ import annotations

import json

from nervo.host.bodies.manifest import ManifestError
from nervo.host.cli_args import int_range, seed_int
from nervo.host.cognitive.evolve_options import MAX_POPULATION
from nervo.host.errors import InputError
from nervo.sim.evaluator import episode_kernel
from nervo.sim.evaluator.bench_eval import bench


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "eval", help="closed-loop population evaluation vs open-loop mujoco.rollout",
        description="Steps per second of the closed-loop evaluation of random individuals "
                    "against open-loop mujoco.rollout of the same model and steps, in one "
                    "process on the same threads.")
    p.add_argument("body", help="body name (bodies/NAME): a thesis or a servo body")
    p.add_argument("--population", type=int_range(1, MAX_POPULATION), default=100)
    p.add_argument("--steps", type=int_range(1, 10_000_000), default=None,
                   help="physics steps per simulation (1 ms; servo bodies 2 ms); default 2000, "
                        "with --scaling 500")
    p.add_argument("--threads", type=int_range(1, 256), default=2,
                   help="threads for both (default 2)")
    p.add_argument("--height", type=int_range(2, 12), default=10,
                   help="program tree height (thesis 10)")
    p.add_argument("--seed", type=seed_int, default=1)
    p.add_argument("--no-fall", action="store_true",
                   help="run every simulation the full steps even after a fall (isolates the "
                        "per-step cost from the shrinking batch)")
    p.add_argument("--repeat", type=int_range(1, 1000), default=1,
                   help="run both R times, alternating, and keep the fastest of each "
                        "(steadier figures on shared cores; default 1)")
    p.add_argument("--trials", type=int_range(1, 100), default=3,
                   help="servo bodies: randomized trials per individual (default 3)")
    p.add_argument("--python", action="store_true",
                   help="run the evaluator's Python loop (the reference) instead of the C kernel")
    p.add_argument("--feed", choices=episode_kernel.FEED_LOOPS, default=episode_kernel.FEED_LOOP,
                   help="how the C kernel runs the feed programs: its register form (default) "
                        "or the firmware's stack machine (docs/vm.md); the same fitness bits")
    p.add_argument("--scaling", action="store_true",
                   help="instead: throughput at population 100, 1,000 and 10,000 in this "
                        "process, and through the Ray executor on 1 and 2 workers "
                        "(a benchmark of several minutes)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_eval)


def cmd_bench_eval(args) -> int:
    if args.steps is None:
        args.steps = 500 if args.scaling else 2000
    if args.population < 1 or args.steps < 1 or args.threads < 1 or args.repeat < 1 or \
            args.trials < 1:
        raise InputError("--population, --steps, --threads, --repeat and --trials must be >= 1")
    if not 2 <= args.height <= 12:
        raise InputError(f"--height must be in 2..12, got {args.height}")
    episode_kernel.FEED_LOOP = args.feed
    if args.scaling:
        return _scaling(args)
    try:
        res = bench(args.body, args.population, args.steps, args.threads, args.height, args.seed,
                    args.no_fall, args.repeat, args.trials, not args.python)
    except (ManifestError, ValueError) as exc:
        raise InputError(str(exc)) from None
    if args.json:
        print(json.dumps(res))
    else:
        u = res["us_per_step"]
        print(f"{res['body']}: closed loop {res['eval_steps_per_s']:,.0f} steps/s, open-loop "
              f"rollout {res['rollout_steps_per_s']:,.0f} steps/s, ratio {res['ratio']:.3f}")
        print(f"  per simulated step: total {u['total']} us, rollout {u['rollout']} us; a run "
              f"that times the parts ({u['total_timed']} us): tick {u['tick']} us "
              f"({res['tick_ns_per_op']} ns of thread time per feed instruction), physics "
              f"{u['physics']} us, terminals+fall {u['sense']} us")
        print(f"  CPU time per step (all threads): closed loop "
              f"{res['cpu_us_per_step']['eval']} us, rollout {res['cpu_us_per_step']['rollout']}"
              f" us, ratio {res['cpu_ratio']:.3f}")
        print(f"  {res['eval_steps']} closed-loop steps ({res['fell']} of {res['simulations']} "
              f"simulations fell), {res['mean_ops_per_controller']} VM ops per controller, "
              f"{res['threads']} threads, {res['loop']} loop, feed {res['feed_loop']}")
    return 0


def _scaling(args) -> int:
    from nervo.sim.evaluator.bench_scale import scaling

    try:
        res = scaling(args.body, steps=args.steps, threads=args.threads, height=args.height,
                      seed=args.seed, trials=args.trials)
    except (ManifestError, ValueError) as exc:
        raise InputError(str(exc)) from None
    except RuntimeError as exc:     # no ray: pip install 'nervo[ray]'
        raise InputError(str(exc)) from None
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"{res['body']}: {res['steps']} steps x {res['trials']} trial(s) an individual, "
          f"height {res['height']}")
    for r in res["rows"]:
        first = f", first generation {r['first_generation_s']} s" if "first_generation_s" in r \
            else ""
        print(f"  {r['executor']:>10} {r['workers']} worker(s) x {r['threads']} thread(s), "
              f"population {r['population']:>6}: {r['wall_s']:8.2f} s, "
              f"{r['individuals_per_s']:9.1f} individuals/s, {r['max_steps_per_s']:,.0f} "
              f"steps/s at most{first}")
    return 0
