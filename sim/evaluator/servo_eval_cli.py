"""`nervo evolve` of a servo body, under the names earlier releases used.

`nervo evolve-servo BODY ...` is `nervo evolve BODY ...` (sim/evaluator/evolve_cli.py: one parser,
one run directory, the one evaluator of sim/evaluator/batch_eval.py with the body's onboard
sensor model); evolve_cli registers both names and prints a one-line note for the older one.
"""
from __future__ import annotations


def evolve_from_evolve_args(args) -> int:
    """`nervo evolve SERVO_BODY` with its parsed options (as earlier releases' hook)."""
    from nervo.sim.evaluator.evolve_cli import cmd_evolve

    return cmd_evolve(args)


__all__ = ["evolve_from_evolve_args"]
