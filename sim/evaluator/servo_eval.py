"""The servo bodies' names of the population evaluator (docs/servo_evolution.md).

There is one evaluator for every body, sim/evaluator/batch_eval.py's PopulationEvaluator; a servo
body's manifest (sensor model "onboard") gives it the onboard model of
sim/evaluator/onboard_model.py: the board's control period, the firmware's terminals, latency,
goal clamps and soft start, the servo model, K randomized trials. This module keeps the names
callers use: ServoPopulationEvaluator (a PopulationEvaluator that insists on a servo body),
Randomization, TrialParams, ServoEpisode (the one Episode), terminal_set_of and is_servo_body
(nervo.host.bodies.manifest, the one place that decides).
"""
from __future__ import annotations

from nervo.host.bodies.manifest import is_servo_body
from nervo.sim.evaluator.batch_eval import PopulationEvaluator
from nervo.sim.evaluator.episode import Episode as ServoEpisode
from nervo.sim.evaluator.onboard_model import (DURATION_S, MAX_SPEED_RAD_S, SOFT_START_RAD_S,
                                               TIMESTEP_S, Randomization, TrialParams,
                                               initial_pose_q16, step_per_tick_q16,
                                               terminal_set_of)


class ServoPopulationEvaluator(PopulationEvaluator):
    """PopulationEvaluator of a servo body (its older name); ValueError for a thesis body."""

    def __init__(self, body: str, terrain: str = "flat", **options):
        super().__init__(body, terrain, **options)
        if self.sensor_model != "onboard":
            raise ValueError(f"{body} is not a servo body (sensor model {self.sensor_model!r}): "
                             f"use PopulationEvaluator")


__all__ = ["DURATION_S", "MAX_SPEED_RAD_S", "Randomization", "SOFT_START_RAD_S", "ServoEpisode",
           "ServoPopulationEvaluator", "TIMESTEP_S", "TrialParams", "initial_pose_q16",
           "is_servo_body", "step_per_tick_q16", "terminal_set_of"]
