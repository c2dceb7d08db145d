"""The library's exceptions: what `nervo` reports as one line (docs/cli.md).

Library code raises a NervoError subclass for anything the user can mend (a bad file, a value out
of range, a board that does not answer); the `nervo` command turns it into
`nervo: error: MESSAGE` on stderr and exit code 1 (UsageError: exit code 2, like argparse's own
usage errors). Any other exception is a bug: one line naming it, and its traceback under
NERVO_DEBUG=1.

A message says what is wrong and how to fix it, on one line.
"""
from __future__ import annotations


class NervoError(Exception):
    """Base of every error the CLI reports without a traceback (exit code 1)."""

    exit_code = 1


class UsageError(NervoError):
    """Options that do not go together, found after parsing (exit code 2, like argparse)."""

    exit_code = 2


class InputError(NervoError, ValueError):
    """A file or value the user gave is unreadable, damaged or out of range."""


class DeviceError(NervoError):
    """A board, servo or port that is missing, busy or does not answer."""


class ResultError(NervoError):
    """A run produced a result that is no result (a NaN or infinite fitness or distance)."""


class DependencyError(NervoError):
    """A package, tool or display the command needs is not installed or not there."""


def require_finite(value: float, what: str, fix: str) -> float:
    """`value` as a float; ResultError naming `what` and `fix` when it is NaN or infinite."""
    import math

    v = float(value)
    if not math.isfinite(v):
        raise ResultError(f"{what} is {v!r}, not a number: {fix}")
    return v


__all__ = ["DependencyError", "DeviceError", "InputError", "NervoError", "ResultError", "UsageError",
           "require_finite"]
