"""The `nervo` command line.

Each sub-command lives in its own module, which defines `add_parser(subparsers)`; that function
registers the sub-command and sets `func` (taking the parsed args, returning an exit code).
Modules must import heavy dependencies (mujoco, matplotlib) inside `func`, so that `nervo --help`
stays fast and `nervo.host` never imports mujoco at module level.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# Add a sub-command by appending its module here.
COMMAND_MODULES: list[str] = [
    "nervo.host.gp_cli",
    "nervo.host.genome_cli",
    "nervo.host.compile_cli",
    "nervo.host.cpg_tool",
    "nervo.host.bodies_cli",
    "nervo.host.export_cli",
    "nervo.host.bench_cli",
    "nervo.host.upload",
    "nervo.host.robot_cli",
    "nervo.host.servo_map_cli",
    "nervo.sim.sim_bus_cli",
    "nervo.host.servo_tools",
    "nervo.sim.evolve_cli",
    "nervo.sim.replay",
    "nervo.sim.virtual_robot",
    "nervo.sim.servo_eval_cli",
    "nervo.host.dashboard",
]


class CliError(Exception):
    """A user-facing error: printed as 'nervo: error: ...' with exit code 2, no traceback."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nervo",
        description="Evolve, inspect and upload gaits for servo robots.",
    )
    from nervo import __version__

    parser.add_argument("--version", action="version", version=f"nervo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CliError as exc:
        print(f"nervo: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("nervo: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
