"""`nervo bench cognitive [--programs 200] [--generations 10]`: the command around
host/cognitive/bench_cognitive.py (the GP compiler's size reduction, the engine's own cost)."""
from __future__ import annotations

import argparse
import json

from nervo.host.cli_args import int_range
from nervo.host.cognitive import bench_cognitive
from nervo.host.cognitive.bench_cognitive import measure


def _run(args) -> int:
    print(json.dumps(measure(args.programs, args.generations), indent=1))
    return 0


def _add_arguments(ap) -> None:
    ap.add_argument("--programs", type=int_range(1, 1_000_000), default=200,
                    help="random programs to compile")
    ap.add_argument("--generations", type=int_range(1, 100_000), default=10,
                    help="generations per engine timing")
    ap.add_argument("--json", action="store_true",
                    help="print one JSON object (the default, indented)")


def add_parser(bench_sub) -> None:
    """Register `nervo bench cognitive` under the bench group (nervo/cli.py BENCHMARKS)."""
    p = bench_sub.add_parser("cognitive", help="GP compiler size reduction and the evolution "
                                               "engine's own cost per generation (no physics)",
                             description=bench_cognitive.__doc__.splitlines()[0])
    _add_arguments(p)
    p.set_defaults(func=_run)


def main() -> None:
    ap = argparse.ArgumentParser(description=bench_cognitive.__doc__.splitlines()[0])
    _add_arguments(ap)
    raise SystemExit(_run(ap.parse_args()))


if __name__ == "__main__":
    main()
