"""`nervo bench ...`: the benchmark group. Each benchmark is a module with
`add_parser(bench_subparsers)`, listed in BENCH_MODULES (e.g. `nervo bench eval`, `nervo bench
bus` join by appending theirs). Benchmarks print figures; tests never assert on their speed.
"""
from __future__ import annotations

import importlib

# Add a benchmark by appending its module here.
BENCH_MODULES: list[str] = [
    "nervo.host.bench_firmware",
    "nervo.host.bench_tick",
    "nervo.host.bench_cognitive",
    "nervo.sim.bench_eval",
    "nervo.sim.bench_bus",
]


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("bench", help="benchmarks (firmware tick, ...)",
                              description="Benchmarks: each prints figures, optionally as JSON.")
    sub = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for name in BENCH_MODULES:
        importlib.import_module(name).add_parser(sub)

    def _no_bench(args) -> int:
        p.print_help()
        return 2

    p.set_defaults(func=_no_bench)
