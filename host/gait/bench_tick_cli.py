"""`nervo bench tick [--ticks N] [--json]`: the command around host/gait/bench_tick.py (the time
of one control tick through nervo._nvcore). A benchmark, not a test: it prints."""
from __future__ import annotations

import argparse
import json

from nervo.host.cli_args import int_range
from nervo.host.gait import bench_tick
from nervo.host.gait.bench_tick import N_NEURONS, N_TERMINALS, measure


def _print(rows: list[dict]) -> None:
    print(f"one tick of a {N_NEURONS}-neuron controller ({N_NEURONS // 2} joints, "
          f"{N_TERMINALS} terminals), nervo._nvcore built with -O2; best of 5 C-side loops")
    for r in rows:
        print(f"  {r['case']:42s} C loop {r['c_loop_us_per_tick']:8.3f} us/tick   "
              f"Controller.tick() {r['python_tick_us_per_call']:8.3f} us/call")


def _run(args) -> int:
    rows = measure(args.ticks)
    if args.json:
        print(json.dumps({"neurons": N_NEURONS, "terminals": N_TERMINALS, "cases": rows}))
    else:
        _print(rows)
    return 0


def add_parser(bench_sub) -> None:
    """Register `nervo bench tick` under the bench group (nervo/cli.py BENCHMARKS)."""
    p = bench_sub.add_parser("tick", help="time of one control tick in the Python extension",
                             description=bench_tick.__doc__)
    p.add_argument("--ticks", type=int_range(1, 100_000_000), default=100_000,
                   help="ticks per C-side timing")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_run)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nervo.host.gait.bench_tick_cli", description=bench_tick.__doc__)
    ap.add_argument("--ticks", type=int, default=100_000, help="ticks per C-side timing")
    ap.add_argument("--json", action="store_true")
    return _run(ap.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
