"""`nervo bench bus BODY`: the command around sim/bus/bench_bus.py (the control-loop rate the
firmware reaches on the simulated bus, beside the wire limit; docs/bench_bus.md)."""
from __future__ import annotations

import json

from nervo.host.cli_args import ArgumentTypeError, float_range, int_list
from nervo.host.errors import InputError
from nervo.sim.bus.bench_bus import MAX_SERVOS, X_BAUDS, run_case


def cmd_bench_bus(args) -> int:
    counts = args.servos
    cases = []
    for n in counts:
        try:
            cases.append(run_case(args.body, n, baud=args.baud, seconds=args.seconds,
                                  firmware=args.firmware_binary))
        except ValueError as exc:
            raise InputError(f"bench bus: {exc}") from None
    out = {"body": args.body, "baud": args.baud, "cases": cases}
    if args.json:
        print(json.dumps(out))
    else:
        for c in cases:
            print(f"{c['servos']:3d} servos at {args.baud} bit/s: loop {c['loop_hz']:.1f} Hz, "
                  f"wire limit {c['wire_limit_hz']:.1f} Hz ({c['wire_bytes_per_cycle']} B, "
                  f"{c['read']}, return delay {c['return_delay_us']} us), ratio "
                  f"{c['ratio']:.3f}; "
                  f"{c['bytes_per_cycle']:.1f} B a cycle measured")
    return 0


def servo_counts(text: str) -> list[int]:
    """argparse type of --servos: comma-separated counts, each 1..MAX_SERVOS."""
    counts = int_list(text)
    if any(not 1 <= n <= MAX_SERVOS for n in counts):
        raise ArgumentTypeError(f"{text}: each count must be 1..{MAX_SERVOS} (the firmware's "
                                "NV_MAX_JOINTS)")
    return counts


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "bus", help="firmware control-loop rate on the simulated bus vs the wire limit",
        description="Runs the posix firmware on the virtual robot in lockstep with N servos "
                    "on the bus and reports its control-loop rate in simulated time beside "
                    "the wire limit of Sync Write + Fast Sync Read. docs/bench_bus.md.")
    p.add_argument("body", help="body name (bodies/NAME), e.g. quadruped_xl330")
    p.add_argument("--baud", type=int, default=1_000_000, choices=X_BAUDS,
                   help="a DYNAMIXEL X series rate (default 1000000)")
    p.add_argument("--servos", default="8,12", type=servo_counts,
                   help="servo counts, comma separated (default 8,12); counts above the "
                        "body's add servos to the bus map (docs/bench_bus.md)")
    p.add_argument("--seconds", type=float_range(0.0, 600.0, lo_open=True), default=1.0,
                   help="simulated seconds measured per case (default 1.0)")
    p.add_argument("--firmware-binary", default=None,
                   help="posix firmware (default build/posix/nervo-fw, built when stale)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench_bus)
