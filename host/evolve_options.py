"""The options every evolution command shares, so `nervo evolve` (sim side) and any other front
end spell them the same way:

    --preset thesis|default  --generations N  --seed S  --out DIR  --resume DIR
    --executor local|serial|ray  --workers K  --address ADDR  --population P

    add_evolution_arguments(parser)
    result = run_from_args(args, evaluator, manifest)
"""
from __future__ import annotations

import argparse


def add_evolution_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("evolution")
    g.add_argument("--preset", default="default", choices=("thesis", "default"),
                   help="thesis: exactly table 5.1; default: adds elitism, tournaments, "
                        "parsimony, 3 trials (docs/cognitive_module.md)")
    g.add_argument("--generations", type=int, default=100, help="generations in all")
    g.add_argument("--seed", type=int, default=1)
    g.add_argument("--population", type=int, help="override the preset's population")
    g.add_argument("--out", metavar="DIR", help="run directory (checkpoint.npz, log.jsonl)")
    g.add_argument("--resume", metavar="DIR", help="continue the run in DIR (same options)")
    g.add_argument("--executor", default="local", choices=("local", "serial", "ray"))
    g.add_argument("--workers", type=int, help="local worker processes (default: all CPUs)")
    g.add_argument("--address", help="Ray cluster address (--executor ray), e.g. auto")


def preset_from_args(args):
    from nervo.host.presets import get_preset

    preset = get_preset(args.preset)
    if getattr(args, "population", None):
        preset = preset.with_(population=args.population)
    return preset


def executor_from_args(args, executor: str | None = None):
    """The executor --executor names (or `executor`): Ray at --address, else serial or local
    processes with --workers; CliError when Ray cannot start."""
    from nervo.host import executors
    from nervo.host.cli import CliError

    kind = executor or args.executor
    if kind == "ray":
        try:
            return executors.RayExecutor(args.address)
        except RuntimeError as exc:
            raise CliError(str(exc)) from None
    return executors.make_executor(kind, workers=args.workers)


def run_from_args(args, evaluator, manifest, on_generation=None):
    """run_evolution with the options above; CliError for inconsistent options."""
    from nervo.host import evolution, genome
    from nervo.host.cli import CliError

    if args.resume and args.out and args.resume != args.out:
        raise CliError("--resume DIR continues DIR: drop --out, or give the same directory")
    preset = preset_from_args(args)
    spec = genome.spec_for_body(manifest, preset.height)
    executor = executor_from_args(args)
    try:
        return evolution.run_evolution(evaluator, spec, preset, generations=args.generations,
                                       seed=args.seed, out_dir=args.resume or args.out,
                                       resume=bool(args.resume), executor=executor,
                                       on_generation=on_generation)
    except evolution.RunDirError as exc:
        raise CliError(str(exc)) from None
