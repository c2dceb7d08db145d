"""Argument types and parser pieces every `nervo` command shares (docs/cli.md).

Values are checked when the command line is parsed, before any long work starts: a bad value is
a usage error (exit code 2, one line). Each type function takes the option's text and returns
the value, or raises argparse.ArgumentTypeError with what is wrong and what is allowed.

    p.add_argument("--population", type=int_range(2, MAX_POPULATION))
    p.add_argument("--seconds", type=positive_float)
    p.add_argument("--size", type=size_wxh, default="320x240")
    p.add_argument("--out", type=output_file)
    add_port_argument(p)                  # --port, default $NERVO_PORT or the one board found
    add_hidden_alias(p, "--baud-rate", dest="baud", type=positive_int)
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
from pathlib import Path

from nervo.host.robot.robot_port import DEFAULT_BAUD

ArgumentTypeError = argparse.ArgumentTypeError

# text that is a number or a comma-separated list of numbers, so "-1.4,0.5" is a value, not an
# option (argparse only knows "-1" and "-1.5")
_NEGATIVE_NUMBERS = re.compile(r"^-\.?\d[\d.eE+\-]*(,[+\-]?\.?\d[\d.eE+\-]*)*$")


class NervoArgumentParser(argparse.ArgumentParser):
    """argparse with one-line usage errors and negative numbers (lists too) as values.

    Sub-parsers inherit the class, so every `nervo` command has both.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBERS

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see: {self.prog} --help)\n")


# --- numbers ---------------------------------------------------------------------------------
def _number(text: str, kind) -> float | int:
    try:
        return kind(text)
    except (TypeError, ValueError):
        what = "an integer" if kind is int else "a number"
        raise ArgumentTypeError(f"{text!r} is not {what}") from None


def int_range(lo: int | None = None, hi: int | None = None):
    """An integer in lo..hi (either end may be None: unbounded)."""

    def parse(text: str) -> int:
        v = _number(text, int)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise ArgumentTypeError(f"{v} is out of range: give {_span(lo, hi)}")
        return v

    parse.__name__ = "integer"
    parse.bounds = (lo, hi)
    return parse


def float_range(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False):
    """A finite number in [lo, hi] ((lo, hi] with lo_open); never NaN or infinite."""

    def parse(text: str) -> float:
        v = _number(text, float)
        if not math.isfinite(v):
            raise ArgumentTypeError(f"{text!r} is not a finite number")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise ArgumentTypeError(f"{v:g} is out of range: give a number "
                                    f"{'>' if lo_open else '>='} {lo:g}"
                                    + (f" and <= {hi:g}" if hi is not None else ""))
        if hi is not None and v > hi:
            raise ArgumentTypeError(f"{v:g} is out of range: give a number <= {hi:g}"
                                    + (f" and {'>' if lo_open else '>='} {lo:g}"
                                       if lo is not None else ""))
        return v

    parse.__name__ = "number"
    parse.bounds = (lo, hi)
    return parse


def _span(lo, hi) -> str:
    if lo is not None and hi is not None:
        return f"an integer in {lo}..{hi}"
    if lo is not None:
        return f"an integer >= {lo}"
    return f"an integer <= {hi}"


positive_int = int_range(1)
positive_int.__name__ = "positive integer"
nonneg_int = int_range(0)
nonneg_int.__name__ = "integer >= 0"
finite_float = float_range()
finite_float.__name__ = "finite number"
positive_float = float_range(0.0, lo_open=True)
positive_float.__name__ = "positive number"
nonneg_float = float_range(0.0)
nonneg_float.__name__ = "number >= 0"

SEED_MAX = 2**32 - 1
seed_int = int_range(0, SEED_MAX)
seed_int.__name__ = "seed"


def float_list(text: str) -> list[float]:
    """Comma-separated finite numbers, negatives allowed: -1.4,0.5."""
    parts = [s.strip() for s in text.split(",")]
    if not text.strip() or any(not s for s in parts):
        raise ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers, e.g. -1.4,0.5")
    return [finite_float(s) for s in parts]


def int_list(text: str) -> list[int]:
    """Comma-separated integers, negatives allowed: 3,-1,0."""
    parts = [s.strip() for s in text.split(",")]
    if not text.strip() or any(not s for s in parts):
        raise ArgumentTypeError(f"{text!r} is not a comma-separated list of integers, e.g. 3,0,1")
    return [_number(s, int) for s in parts]


def size_wxh(text: str) -> tuple[int, int]:
    """A size WxH in pixels, each side in 16..4096: 320x240."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise ArgumentTypeError(f"{text!r} is not a size WxH, e.g. 320x240")
    w, h = int(m.group(1)), int(m.group(2))
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise ArgumentTypeError(f"size {w}x{h}: each side must be in 16..4096 pixels")
    return w, h


# --- paths -----------------------------------------------------------------------------------
def _creatable_dir(d: Path) -> Path | None:
    """The nearest existing ancestor of d, if d can be created under it (else None)."""
    p = d
    while not p.exists():
        if p.parent == p:
            return None
        p = p.parent
    return p


def output_file(text: str) -> str:
    """A file to write: not a directory, and its directory exists or can be created and is
    writable. ('-' is stdout.)"""
    if text == "-":
        return text
    if not text.strip():
        raise ArgumentTypeError("the output path is empty")
    path = Path(text)
    if path.is_dir():
        raise ArgumentTypeError(f"{text} is a directory: give a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise ArgumentTypeError(f"{text} is not writable")
    _check_dir_writable(path.parent if str(path.parent) else Path("."), text)
    return text


def output_file_ending(*suffixes: str):
    """output_file whose name ends in one of `suffixes` (".png", ".gif", ...)."""

    def parse(text: str) -> str:
        if not text.lower().endswith(tuple(suffixes)):
            raise ArgumentTypeError(f"{text}: the file name must end in {' or '.join(suffixes)}")
        return output_file(text)

    parse.__name__ = "output file"
    return parse


PLOT_SUFFIXES = (".png", ".svg", ".pdf")
plot_file = output_file_ending(*PLOT_SUFFIXES)


def output_dir(text: str) -> str:
    """A directory to write into: existing and writable, or creatable."""
    if not text.strip():
        raise ArgumentTypeError("the output directory is empty")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise ArgumentTypeError(f"{text} is a file, not a directory: give a directory")
    _check_dir_writable(path, text)
    return text


def _check_dir_writable(d: Path, text: str) -> None:
    base = _creatable_dir(d)
    if base is None or not base.is_dir():
        raise ArgumentTypeError(f"cannot create {text}: {base} is not a directory")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ArgumentTypeError(f"cannot write {text}: {base} is not writable")


def input_file(text: str) -> str:
    """A file that exists and is readable."""
    path = Path(text)
    if not path.exists():
        raise ArgumentTypeError(f"{text} does not exist")
    if path.is_dir():
        raise ArgumentTypeError(f"{text} is a directory, not a file")
    if not os.access(path, os.R_OK):
        raise ArgumentTypeError(f"{text} is not readable")
    return text


# --- ports -----------------------------------------------------------------------------------
# USB IDs of the boards the firmware runs on: (VID, PID) -> name
BOARD_USB_IDS = {(0x2F5D, 0x2202): "OpenRB-150", (0x16C0, 0x0483): "Teensy"}
PORT_ENV = "NERVO_PORT"
AUTO = "auto"


def find_boards(comports=None) -> list[tuple[str, str]]:
    """(device, board name) of every serial port whose USB VID:PID is a known board."""
    if comports is None:
        try:
            from serial.tools.list_ports import comports
        except ImportError:  # no pyserial: nothing to detect
            return []
    found = []
    for p in comports():
        name = BOARD_USB_IDS.get((getattr(p, "vid", None), getattr(p, "pid", None)))
        if name:
            found.append((p.device, name))
    return sorted(found)


def _known_ids() -> str:
    return ", ".join(f"{n} {v:04X}:{p:04X}" for (v, p), n in BOARD_USB_IDS.items())


def resolve_board_port(text: str | None) -> str:
    """The port to use: `text`, else $NERVO_PORT, else the one board found by USB VID:PID.
    ArgumentTypeError when there is none or more than one."""
    if text and text != AUTO:
        return text
    env = os.environ.get(PORT_ENV, "").strip()
    if env and env != AUTO:
        return env
    boards = find_boards()
    if len(boards) == 1:
        return boards[0][0]
    if not boards:
        raise ArgumentTypeError(f"no board found by USB ID ({_known_ids()}): give --port PATH "
                                f"or set {PORT_ENV}")
    listed = ", ".join(f"{d} ({n})" for d, n in boards)
    raise ArgumentTypeError(f"several boards found ({listed}): choose one with --port or "
                            f"{PORT_ENV}")


def board_port(text: str) -> str:
    """argparse type of --port: resolve_board_port."""
    return resolve_board_port(text)


board_port.__name__ = "port"


def add_port_argument(parser) -> None:
    """--port for a board: default $NERVO_PORT, else the one board found by USB VID:PID."""
    parser.add_argument(
        "--port", type=board_port, default=AUTO, metavar="PORT",
        help=f"the board's serial port, e.g. /dev/ttyACM0 (default: ${PORT_ENV}, else the one "
             f"board found by USB ID: {_known_ids()})")


def add_hidden_alias(parser, option: str, *, dest: str, **kwargs) -> None:
    """An old spelling of an option, kept working for a release but not shown in --help."""
    parser.add_argument(option, dest=dest, help=argparse.SUPPRESS, default=argparse.SUPPRESS,
                        **kwargs)


def stderr(*parts) -> None:
    """A diagnostic line on stderr (results go to stdout)."""
    print(*parts, file=sys.stderr)


__all__ = ["AUTO", "BOARD_USB_IDS", "NervoArgumentParser", "PORT_ENV", "add_hidden_alias",
           "add_port_argument", "board_port", "find_boards", "finite_float", "float_list",
           "float_range", "input_file", "int_list", "int_range", "nonneg_float", "nonneg_int",
           "output_dir", "output_file", "output_file_ending", "plot_file", "positive_float",
           "positive_int", "resolve_board_port",
           "seed_int", "size_wxh", "stderr"]


def add_link_arguments(q) -> None:
    """--port, --baud, --timeout and --json: every command that talks to a board."""
    add_port_argument(q)
    q.add_argument("--baud", type=positive_int, default=DEFAULT_BAUD,
                   help=f"baud rate (default {DEFAULT_BAUD}; USB CDC ignores it)")
    q.add_argument("--timeout", type=float_range(0.0, 60.0, lo_open=True), default=1.0,
                   help="seconds per reply, > 0 (default 1)")
