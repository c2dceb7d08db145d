"""The `nervo` command line: the host's command groups, and the simulator's when it is installed.

Each sub-command lives in its own module, which defines `add_parser(subparsers)`; that function
registers the sub-command and sets `func` (taking the parsed args, returning an exit code).
nervo.host's commands (HOST_COMMANDS) run on a host-only install (`pip install nervo`: upload,
robot, servo tools, compile, ...); nervo.sim's (SIM_COMMANDS) need MuJoCo (`pip install
'nervo[sim]'`). Without it they are still listed, and running one says what to install.
Command modules import mujoco, matplotlib and ray inside `func`, so that `nervo --help` stays
fast (docs/architecture.md).

The convention every command keeps is in docs/cli.md: exit 0 on success, 1 on a runtime error
(a nervo.host.errors.NervoError, an OSError), 2 on a usage error; results on stdout,
diagnostics on stderr; an error is one line, never a traceback (NERVO_DEBUG=1 shows it).
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys

from nervo import __version__
from nervo.host.cli_args import NervoArgumentParser
from nervo.host.errors import DependencyError, NervoError

DEBUG_ENV = "NERVO_DEBUG"
SIM_EXTRA = "pip install 'nervo[sim]'"
BENCH = "bench"

# (module, the simulator's?, its command names and their one-line help when the simulator is
# missing), in the order `nervo --help` lists them. Add a sub-command by adding its module here.
COMMANDS: list[tuple[str, bool, dict[str, str]]] = [
    ("nervo.host.cognitive.gp_cli", False, {}),
    ("nervo.host.cognitive.genome_cli", False, {}),
    ("nervo.host.gait.compile_cli", False, {}),
    ("nervo.host.gait.cpg_cli", False, {}),
    ("nervo.host.bodies.bodies_cli", False, {}),
    ("nervo.host.gait.export_cli", False, {}),
    (BENCH, False, {}),                            # `nervo bench`: BENCHMARKS below
    ("nervo.host.robot.upload_cli", False, {}),
    ("nervo.host.robot.flash_cli", False, {}),
    ("nervo.host.robot.robot_cli", False, {}),
    ("nervo.host.servo.servo_map_cli", False, {}),
    ("nervo.sim.bus.sim_bus_cli", True, {"sim-bus": "run a body's simulated DYNAMIXEL servos on a pty"}),
    ("nervo.host.servo.servo_cli", False, {}),
    ("nervo.sim.evaluator.evolve_cli", True, {"evolve": "evolve a gait for a body in MuJoCo",
                                              "evolve-servo": "the older name of `nervo evolve`"}),
    ("nervo.sim.evaluator.replay_cli", True, {"replay": "re-run a gait image in MuJoCo"}),
    ("nervo.sim.robot.virtual_robot_cli", True,
     {"virtual-robot": "run the firmware on simulated servos in MuJoCo"}),
    ("nervo.sim.evaluator.evaluate_cli", True, {"evaluate": "held-out perturbed trials of a gait",
                                      "evaluate-servo": "the older name of `nervo evaluate`"}),
    ("nervo.sim.evaluator.results_cli", True, {"results": "write docs/results.md's held-out table"}),
    ("nervo.host.dashboard_cli", False, {}),
]

# `nervo bench NAME`: each benchmark is a module with add_parser(bench_subparsers).
# Benchmarks print figures; tests never assert on their speed.
BENCHMARKS: list[tuple[str, bool, dict[str, str]]] = [
    ("nervo.host.gait.bench_firmware_cli", False, {}),
    ("nervo.host.gait.bench_tick_cli", False, {}),
    ("nervo.host.cognitive.bench_cognitive_cli", False, {}),
    ("nervo.sim.evaluator.bench_eval_cli", True, {"eval": "population evaluation in MuJoCo"}),
    ("nervo.sim.bus.bench_bus_cli", True, {"bus": "the simulated bus with the posix firmware"}),
]


def simulator_installed() -> bool:
    """MuJoCo can be imported (found, not imported: importing it takes a second or two)."""
    try:
        return importlib.util.find_spec("mujoco") is not None
    except (ImportError, ValueError):
        return False


def needs_simulator(words: str) -> DependencyError:
    return DependencyError(f"nervo {words} needs the simulator: {SIM_EXTRA}")


def _register(sub, table, prefix: str, sim: bool) -> None:
    for module, is_sim, missing in table:
        if not is_sim or sim:
            if module == BENCH:
                add_bench_parser(sub)
            else:
                importlib.import_module(module).add_parser(sub)
            continue
        for name, text in missing.items():
            q = sub.add_parser(name, help=f"{text} (needs the simulator: {SIM_EXTRA})",
                               description=f"nervo {prefix}{name} needs the simulator: "
                                           f"{SIM_EXTRA}")
            q.add_argument("--json", action="store_true", help=argparse.SUPPRESS)

            def refuse(args, words=f"{prefix}{name}"):
                raise needs_simulator(words)

            q.set_defaults(func=refuse)


def add_bench_parser(subparsers) -> None:
    p = subparsers.add_parser("bench", help="benchmarks (firmware tick, ...)",
                              description="Benchmarks: each prints figures, optionally as JSON.")
    sub = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    _register(sub, BENCHMARKS, "bench ", simulator_installed())

    def _no_bench(args) -> int:
        p.print_help()
        return 2

    p.set_defaults(func=_no_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = NervoArgumentParser(
        prog="nervo",
        description="Evolve, inspect and upload gaits for servo robots.",
    )
    parser.add_argument("--version", action="version", version=f"nervo {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _register(sub, COMMANDS, "", simulator_installed())
    return parser


def _sim_words(argv: list[str]) -> str | None:
    """`evolve` or `bench eval` when argv runs a simulator command, else None."""
    words = [a for a in argv if not a.startswith("-")][:2]
    if not words:
        return None
    names = {n for _, is_sim, m in COMMANDS if is_sim for n in m}
    if words[0] in names:
        return words[0]
    bench = {n for _, is_sim, m in BENCHMARKS if is_sim for n in m}
    if words[0] == "bench" and len(words) > 1 and words[1] in bench:
        return f"bench {words[1]}"
    return None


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
    argv = sys.argv[1:] if argv is None else list(argv)
    words = _sim_words(argv)
    if words and "-h" not in argv and "--help" not in argv and not simulator_installed():
        print(f"nervo: error: {needs_simulator(words)}", file=sys.stderr)
        return 1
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


__all__ = ["COMMANDS", "BENCHMARKS", "build_parser", "main", "simulator_installed"]


if __name__ == "__main__":
    sys.exit(main())
