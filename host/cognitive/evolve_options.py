"""The options every evolution command shares, so `nervo evolve` (sim side) and any other front
end spell them the same way:
    --preset thesis|default  --generations N  --seed S  --out DIR  --resume DIR
    --executor local|serial|ray  --workers K  --address ADDR  --population P

    add_evolution_arguments(parser)
    result = run_from_args(args, evaluator, manifest)
"""
from __future__ import annotations

import argparse

from nervo.host.cli_args import int_range, output_dir, seed_int
from nervo.host.cognitive import evolution, executors, genome
from nervo.host.cognitive.presets import get_preset
from nervo.host.errors import DeviceError, UsageError

# bounds of the options: a population or worker count beyond them is a typo, not a plan
MAX_POPULATION = 100_000
MAX_WORKERS = 1024
MAX_GENERATIONS = 1_000_000


def add_evolution_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("evolution")
    g.add_argument("--preset", default="default", choices=("thesis", "default"),
                   help="thesis: exactly table 5.1; default: adds elitism, tournaments, "
                        "parsimony, 3 trials (docs/cognitive_module.md)")
    g.add_argument("--generations", type=int_range(1, MAX_GENERATIONS), default=100,
                   help="generations in all")
    g.add_argument("--seed", type=seed_int, default=1)
    g.add_argument("--population", type=int_range(2, MAX_POPULATION),
                   help=f"override the preset's population (2..{MAX_POPULATION})")
    g.add_argument("--out", metavar="DIR", type=output_dir,
                   help="run directory (checkpoint.npz, log.jsonl)")
    g.add_argument("--resume", metavar="DIR", type=output_dir,
                   help="continue the run in DIR (same options)")
    g.add_argument("--executor", default="local", choices=("local", "serial", "ray"))
    g.add_argument("--workers", type=int_range(1, MAX_WORKERS),
                   help=f"local worker processes, 1..{MAX_WORKERS} (default: all CPUs)")
    g.add_argument("--address", help="Ray cluster address (--executor ray), e.g. auto")


def preset_from_args(args):
    """The preset --preset names, with --population; UsageError when they do not go together."""
    preset = get_preset(args.preset)
    population = getattr(args, "population", None)
    if population is not None:
        try:
            preset = preset.with_(population=population)
        except ValueError as exc:
            raise UsageError(f"--population {population} with --preset {args.preset}: {exc} "
                             f"(elitism {preset.elitism}): give a larger population") from None
    return preset


def executor_from_args(args, executor: str | None = None):
    """The executor --executor names (or `executor`): Ray at --address, else serial or local
    processes with --workers; DeviceError when Ray cannot start."""
    kind = executor or args.executor
    if kind == "ray":
        try:
            return executors.RayExecutor(args.address)
        except RuntimeError as exc:
            raise DeviceError(str(exc)) from None
    return executors.make_executor(kind, workers=args.workers)


def run_from_args(args, evaluator, manifest, on_generation=None):
    """run_evolution with the options above; UsageError for inconsistent options."""
    if args.resume and args.out and args.resume != args.out:
        raise UsageError("--resume DIR continues DIR: drop --out, or give the same directory")
    preset = preset_from_args(args)
    spec = genome.spec_for_body(manifest, preset.height)
    executor = executor_from_args(args)
    return evolution.run_evolution(evaluator, spec, preset, generations=args.generations,
                                   seed=args.seed, out_dir=args.resume or args.out,
                                   resume=bool(args.resume), executor=executor,
                                   on_generation=on_generation)
