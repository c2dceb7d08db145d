"""The `nervo` command line.

Each sub-command lives in its own module, which defines `add_parser(subparsers)`; that function
registers the sub-command and sets `func` (taking the parsed args, returning an exit code).
Modules must import heavy dependencies (mujoco, matplotlib) inside `func`, so that `nervo --help`
stays fast and `nervo.host` never imports mujoco at module level.

The convention every command keeps is in docs/cli.md: exit 0 on success, 1 on a runtime error
(a nervo.host.errors.NervoError, an OSError), 2 on a usage error; results on stdout,
diagnostics on stderr; an error is one line, never a traceback (NERVO_DEBUG=1 shows it).
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from nervo.host.cli_args import NervoArgumentParser
from nervo.host.errors import NervoError

DEBUG_ENV = "NERVO_DEBUG"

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
    "nervo.host.flash",
    "nervo.host.robot_cli",
    "nervo.host.servo_map_cli",
    "nervo.sim.sim_bus_cli",
    "nervo.host.servo_tools",
    "nervo.sim.evolve_cli",
    "nervo.sim.replay_cli",
    "nervo.sim.virtual_robot_cli",
    "nervo.sim.servo_eval_cli",
    "nervo.sim.evaluate_cli",
    "nervo.sim.results_cli",
    "nervo.host.dashboard",
]


def build_parser() -> argparse.ArgumentParser:
    parser = NervoArgumentParser(
        prog="nervo",
        description="Evolve, inspect and upload gaits for servo robots.",
    )
    from nervo import __version__

    parser.add_argument("--version", action="version", version=f"nervo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).add_parser(sub)
    return parser


def _one_line(text: str) -> str:
    """The message on its line; any further lines (a compiler's output) indented below it."""
    first, *rest = str(text).strip().splitlines() or [""]
    return "\n".join([first] + ["    " + r for r in rest])


def _os_error_text(exc: OSError) -> str:
    if exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc) or type(exc).__name__


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit code (0 success, 1 runtime error, 2 usage error)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2), already printed by argparse
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    debug = os.environ.get(DEBUG_ENV, "") not in ("", "0")
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("nervo: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (| head): nothing more to say
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 1
    except NervoError as exc:
        if debug:
            raise
        print(f"nervo: error: {_one_line(exc)}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:  # a port that went away, a full disk, a read-only directory
        if debug:
            raise
        print(f"nervo: error: {_one_line(_os_error_text(exc))}", file=sys.stderr)
        return 1
    except MemoryError:
        if debug:
            raise
        print("nervo: error: out of memory: choose smaller sizes (population, steps, frames)",
              file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: say so on one line; the traceback under NERVO_DEBUG=1
        if debug:
            raise
        print(f"nervo: internal error: {type(exc).__name__}: {_one_line(exc).splitlines()[0]} "
              f"(a bug in nervo: rerun with {DEBUG_ENV}=1 for the traceback, and report it)",
              file=sys.stderr)
        return 1


__all__ = ["NervoError", "build_parser", "main"]


if __name__ == "__main__":
    sys.exit(main())
