"""`nervo bench firmware --target cortex-m4|cortex-m0plus [--gait G] --json`: the command around
host/gait/bench_firmware.py (instructions per control tick under qemu-system-arm, beside a board's
budget; docs/bench_firmware.md)."""
from __future__ import annotations

import json

from nervo.host.gait.bench_firmware import (BOARDS, DEFAULT_BOARD, DEFAULT_RATE_HZ, TARGETS,
                                            BenchError, run_bench)
from nervo.host.cli_args import float_range, int_range, output_dir, seed_int
from nervo.host.errors import InputError


def cmd_bench_firmware(args) -> int:
    if args.ticks < 1 or args.ticks > 100_000:
        raise InputError(f"--ticks {args.ticks}: give 1 to 100000")
    if args.rate_hz <= 0:
        raise InputError("--rate-hz must be above 0")
    try:
        rep = run_bench(target=args.target, gait=args.gait, height=args.height, seed=args.seed,
                        ticks=args.ticks, rate_hz=args.rate_hz, board=args.board,
                        clock_hz=args.clock_hz, opt=args.opt, build_dir=args.build_dir)
    except BenchError as exc:
        raise InputError(str(exc)) from None
    if args.json:
        print(json.dumps(rep))
        return 0
    g = rep["gait"]
    print(f"gait: {g['body']}, {g['joints']} joints, {g['terminals']} terminals, "
          f"{g['program_bytes']} program bytes ({g['source']})")
    s = rep["image_size"]
    print(f"{rep['target']} bench image (-{rep['opt']}): text {s['text']}  data {s['data']}  "
          f"bss {s['bss']} bytes")
    if not rep["measured"]:
        print(f"instructions per tick: not measured ({rep['method']['how']})")
        return 0
    kl = rep["method"]["known_loop"]
    print(f"method check: known loop of {kl['expected_instructions']} instructions counted as "
          f"{kl['measured_instructions']}")
    print(f"instructions per tick: {rep['instructions_per_tick']:.0f} "
          f"(+-{rep['method']['resolution_instructions_per_tick']}, over {rep['ticks']} ticks)")
    print(f"budget at {rep['rate_hz']:g} Hz (instructions per tick, taking 1 instruction per "
          "cycle):")
    for name, b in rep["budgets"].items():
        mark = "*" if name == rep["board"] else " "
        print(f" {mark} {name:11s} {b['board_clock_hz'] / 1e6:5.0f} MHz  "
              f"{b['budget_instructions_per_tick']:>9d}  {100 * b['fraction_of_budget']:6.2f} %")
    return 0


def add_parser(bench_sub) -> None:
    """Register `nervo bench firmware` under the bench group (nervo/cli.py BENCHMARKS)."""
    p = bench_sub.add_parser(
        "firmware", help="instructions of one control tick under qemu-system-arm, beside a "
                         "board's budget",
        description="Build a bare-metal image with a gait baked in, run N control ticks under "
                    "qemu-system-arm -icount and report instructions per tick against the "
                    "budget of a board's clock at the control rate (docs/bench_firmware.md).")
    p.add_argument("--target", default="cortex-m4", choices=TARGETS,
                   help="cortex-m4 (mps2-an386) and cortex-m0plus (microbit, ARMv6-M) are "
                        "measured; cortex-m7 is built and sized only")
    p.add_argument("--gait", metavar="G", default=None,
                   help="gait image file (default: a generated 8-joint, 16-neuron gait)")
    p.add_argument("--height", type=int_range(1, 12), default=10,
                   help="tree height of the generated gait's programs (default 10, the thesis's)")
    p.add_argument("--seed", type=seed_int, default=0, help="seed of the generated gait")
    p.add_argument("--ticks", type=int_range(1, 10_000_000), default=200,
                   help="control ticks timed (default 200)")
    p.add_argument("--rate-hz", type=float_range(0.0, 1e6, lo_open=True),
                   default=DEFAULT_RATE_HZ,
                   help="control rate for the budget (default 200)")
    p.add_argument("--board", default=DEFAULT_BOARD, choices=tuple(BOARDS),
                   help=f"board whose clock gives the budget (default {DEFAULT_BOARD})")
    p.add_argument("--clock-hz", type=float_range(0.0, 1e12, lo_open=True), default=None,
                   help="override the board's clock")
    p.add_argument("--opt", default="O2", choices=("O1", "O2", "O3", "Os"),
                   help="gcc optimisation level of the image, without the dash (default O2)")
    p.add_argument("--build-dir", default=None, type=output_dir,
                   help="keep the header and image here")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_bench_firmware)
