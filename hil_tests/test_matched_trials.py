"""The firmware under the evaluator's randomized trials, trial for trial
(sim/robot/matched_trial.py): trial k's masses, friction, servo gains, bus latency, sensor noise
and gear play on both sides, compared as distributions, never as one chaotic trajectory."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
from nervo.sim.bus.dxl_servo import PlantState  # noqa: E402
from nervo.sim.robot.matched_trial import MatchedTrial, compare_matched_trials  # noqa: E402
from nervo.sim.evaluator.servo_eval import Randomization, ServoPopulationEvaluator  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
QUAD_GAIT = ROOT / "docs" / "results" / "quadruped_xl330" / "best.gait"


def _trial(k=1, seconds=1.0):
    ev = ServoPopulationEvaluator("quadruped_xl330", duration_s=seconds,
                                  randomization=Randomization.from_manifest("quadruped_xl330"))
    params = ev.draw_trials(20261212, 3)
    return ev, params, MatchedTrial(ev, params, k)


def test_the_trials_masses_friction_and_gains_reach_the_world():
    from nervo.sim.robot.robot_world import load_world_body

    ev, params, trial = _trial(k=2)
    body, _ = load_world_body("quadruped_xl330", timestep_s=trial.timestep_s)
    nominal = body.model.body_mass.copy()
    kp0 = body.model.actuator_gainprm[:, 0].copy()
    trial.apply_model(body)
    m = body.model
    assert np.allclose(m.body_mass, nominal * params.mass_scale[2])
    assert np.all(m.geom_friction[:, 0] == params.friction[2])
    assert np.allclose(m.actuator_gainprm[:, 0], kp0 * params.kp_scale[2])
    assert np.allclose(m.actuator_biasprm[:, 1], -kp0 * params.kp_scale[2])
    assert m.opt.timestep == ev.timestep_s


class _Ramp:
    """A plant whose horn moves 1 rad per simulated second, so a delay shows as an offset."""

    direction = 1

    def __init__(self, world):
        self.world = world
        self.goals = []

    def step(self, dt_s, goal_rad, torque_on, max_speed_rad_s):
        self.goals.append(goal_rad)
        t = self.world.time_ns * 1e-9
        return PlantState(t, 1.0, 0.0)


class _World:
    def __init__(self):
        self.time_ns = 0
        self.release_ns = None


def test_a_servo_reports_its_state_latency_ticks_late_with_the_trials_noise():
    from nervo.sim.robot.matched_trial import TrialPlant

    _, params, trial = _trial(k=1)          # latency 2 ticks for this seed
    world = _World()
    trial.world = world
    ramp = _Ramp(world)
    tpr = 4096 / (2 * np.pi)
    plant = TrialPlant(ramp, trial, 3, tpr)
    held = plant.step(0.002, 0.5, True, 4.0)          # held: passed through untouched
    assert held.position_rad == 0.0 and ramp.goals == [0.5]
    world.release_ns = 0
    lat_s = trial.latency * trial.period_ns * 1e-9
    assert trial.latency == int(params.latency_ticks[1]) >= 1
    for step in range(1, 200):
        world.time_ns = step * 2_000_000
        st = plant.step(0.002, 0.5, True, 4.0)
        t = world.time_ns * 1e-9
        if t >= lat_s + 0.002:              # once the delay line holds that state
            k = int((t - lat_s) / (trial.period_ns * 1e-9) + 1e-9)
            noise_rad = params.angle_noise_ticks[1][k, 3] / tpr
            assert st.position_rad == pytest.approx(t - lat_s + noise_rad, abs=1e-9)
            assert st.velocity_rad_s == pytest.approx(1.0 + params.velocity_noise_rad_s[1][k, 3])


def test_the_motor_goal_trails_the_written_goal_through_the_play():
    from nervo.sim.robot.matched_trial import TrialPlant

    _, params, trial = _trial(k=0)
    world = _World()
    trial.world = world
    ramp = _Ramp(world)
    plant = TrialPlant(ramp, trial, 0, 650.0)
    plant.step(0.002, 0.0, True, 4.0)
    world.release_ns = 0
    hp = 0.5 * params.backlash_rad[0][0]
    assert hp > 0
    for goal in (0.1, 0.1, 0.1 - hp, 0.1 - 2 * hp):
        world.time_ns += 2_000_000
        plant.step(0.002, goal, True, 4.0)
    # up to 0.1: the motor follows to 0.1 - hp; back by hp: it stays; back by 2 hp: it follows
    assert ramp.goals[1:] == pytest.approx([0.1 - hp, 0.1 - hp, 0.1 - hp, 0.1 - hp])


def test_the_firmware_walks_the_evaluators_randomized_trials():
    """The shipped quadruped gait through the posix firmware under 6 of the evaluator's
    randomized trials, each matched: as distributions, the firmware's median within 5 % of the
    evaluator's; trial by trial, each firmware trial within 5 % of its evaluator trial, and so
    inside the evaluator's spread widened by that 5 %. (The spread itself is too tight a
    bound: the firmware tracks each trial, so the trial that sets the evaluator's minimum or
    maximum lands a little outside it about half the time; 10 trials of 10 s measured a
    -0.9 .. +2.8 % gap per trial and +1.2 % on the median, the same from run to run.)"""
    r = compare_matched_trials("quadruped_xl330", QUAD_GAIT.read_bytes(), trials=6,
                               seconds=4.0)
    assert not any(r["evaluator_fell"])
    assert abs(r["median_gap_pct"]) <= 5.0, r
    margin = 0.05 * r["evaluator_median_m"]
    for e, f in zip(r["evaluator_m"], r["firmware_m"]):
        assert abs(f - e) <= 0.05 * abs(e), r
        assert r["evaluator_min_m"] - margin <= f <= r["evaluator_max_m"] + margin, r


BIPED_GAIT = ROOT / "docs" / "results" / "biped_xl330" / "best.gait"


def test_the_firmware_walks_the_biped_gaits_randomized_trials():
    """The shipped biped gait (IMU terminals) through the posix firmware under 16 of the
    evaluator's randomized trials of 10 s, each matched, compared as distributions: no
    evaluator trial falls, the firmware's median within 5 % of the evaluator's and at least
    two body lengths. Measured on 2026-12-22 (these trials are the same from run to run: the
    firmware's ticks fall on its period's grid, test_a_matched_trial_runs_the_same_twice):
    the held-out seed's 16 trials -1.0 % on the median (0.596 against 0.602 m), seeds 1 and
    2 +2.3 % and +2.8 %. Single trials are not bounded: they lie 17 % and 20 % apart at
    most, because the firmware reads its servos and the IMU about a millisecond into each tick
    and its goals land later (sim/robot/matched_trial.py), and a biped that balances on its
    IMU carries such a difference on. docs/results.md has the figures."""
    r = compare_matched_trials("biped_xl330", BIPED_GAIT.read_bytes(), trials=16, seconds=10.0)
    assert not any(r["evaluator_fell"]), r
    assert abs(r["median_gap_pct"]) <= 5.0, r
    assert r["firmware_median_m"] >= 2 * 0.1885, r


def test_a_matched_trial_runs_the_same_twice():
    """Two runs of the same matched trials through the firmware walk the same distances to
    the last digit: the host's upload and START arrive at wall-clock moments, but the
    firmware's ticks keep one phase against the physics steps (firmware/app/nv_app_loop.c
    first_tick_us), so nothing of the wall clock reaches the walk. (With the first tick where
    START landed, three runs of these 4 trials of 3 s all differed, by up to 0.04 m.)"""
    gait = BIPED_GAIT.read_bytes()
    runs = [compare_matched_trials("biped_xl330", gait, trials=4, seconds=3.0)["firmware_m"]
            for _ in range(2)]
    assert runs[0] == runs[1]
    assert len(set(runs[0])) == 4             # four trials, four conditions
