"""One randomized trial of the servo evaluator, given to the virtual robot: the firmware runs
under the very conditions the evaluator's trial k drew (docs/try_without_hardware.md "How close
to expect").

ServoPopulationEvaluator.draw_trials(seed, K) draws each trial's masses, floor friction, servo
gains, bus latency, encoder and velocity noise and gear play (sim/evaluator/servo_eval.py).
MatchedTrial applies trial k to a virtual robot:
- the world steps physics at the evaluator's timestep;
- masses (and inertias), friction and the servos' P gains go into the world's MjModel before
  the servos are built (mj_setConst after), as the evaluator's Batch fields carry them;
- every servo's plant is wrapped (TrialPlant), so that what the servo reports is what the
  evaluator's board reads: the state `latency` control ticks earlier, with that tick's
  encoder noise (in ticks, before the servo quantizes) and velocity noise added; and the goal
  the motor tracks trails the written goal through the trial's play operator;
- the IMU answers the firmware gets are delayed the same way.

Ticks count from the moment the held body is let go (the firmware's first tick after it armed
every servo: sim/robot/mujoco_plant.py "Held start"), as the evaluator counts from its first tick.
What stays different: the firmware reads the bus about a millisecond into a tick and its goals
reach the servos a little later, where the evaluator reads and writes at the tick's start; that
is the gap the comparison measures.
"""
from __future__ import annotations

import mujoco
import numpy as np

from nervo.sim.bus.dxl_servo import PlantState
from nervo import _nvcore
from nervo.sim.evaluator.held_out import HELD_OUT_SEED
from nervo.sim.evaluator.servo_eval import Randomization, ServoPopulationEvaluator, terminal_set_of
from nervo.sim.robot.robot_drive import drive
from nervo.sim.robot.robot_world import load_world_body
from nervo.sim.robot.virtual_robot import VirtualRobot


class MatchedTrial:
    """Trial k of `params` (a TrialParams of `ev`, a ServoPopulationEvaluator)."""

    def __init__(self, ev, params, k: int):
        self.k = int(k)
        self.period_ns = int(ev.control_period_us) * 1000
        self.timestep_s = float(ev.timestep_s)        # the world steps as the evaluator's
        self.latency = int(params.latency_ticks[k])
        self.half_play_rad = 0.5 * np.asarray(params.backlash_rad[k], dtype=np.float64)
        self.angle_noise_ticks = np.asarray(params.angle_noise_ticks[k], dtype=np.float64)
        self.velocity_noise_rad_s = np.asarray(params.velocity_noise_rad_s[k], dtype=np.float64)
        self.mass_scale = np.asarray(params.mass_scale[k], dtype=np.float64)
        self.friction = float(params.friction[k])
        self.kp_scale = np.asarray(params.kp_scale[k], dtype=np.float64)
        self.world = None

    def tick(self) -> int:
        """The control tick now, counted from the release of the held body; -1 before it."""
        w = self.world
        if w is None or w.release_ns is None:
            return -1
        return (w.time_ns - w.release_ns) // self.period_ns

    def apply_model(self, body) -> None:
        """Masses, inertias, friction and servo gains of the trial into body.model (before
        build_servos, whose plants keep the gains they find)."""
        m = body.model
        m.body_mass[:] = m.body_mass * self.mass_scale
        m.body_inertia[:] = m.body_inertia * self.mass_scale[:, None]
        m.geom_friction[:, 0] = self.friction
        kp, bkp, bkd = body.actuators.actuator_arrays(self.kp_scale[None, :])
        m.actuator_gainprm[:, 0] = kp[0]
        m.actuator_biasprm[:, 1] = bkp[0]
        m.actuator_biasprm[:, 2] = bkd[0]
        data = mujoco.MjData(m)
        mujoco.mj_setConst(m, data)

    def wrap(self, world, servos, ticks_per_rad) -> None:
        """Each servo's plant behind a TrialPlant (servo j is manifest joint j)."""
        self.world = world
        for j, s in enumerate(servos):
            s.plant = TrialPlant(s.plant, self, j, float(ticks_per_rad[j]))

    def delayed_imu(self, imu):
        """The IMU the firmware reads, `latency` ticks late (None stays None)."""
        return None if imu is None else DelayedImu(imu, self)


class _Delayed:
    """Values by simulated time: `at(t_ns)` is the newest one noted at or before t_ns (the
    first one noted, before any)."""

    def __init__(self, keep_ns: int):
        from collections import deque

        self._q = deque()
        self._keep_ns = int(keep_ns)

    def note(self, t_ns: int, value) -> None:
        self._q.append((t_ns, value))
        while len(self._q) > 2 and self._q[1][0] <= t_ns - self._keep_ns:
            self._q.popleft()

    def at(self, t_ns: int):
        best = self._q[0][1]
        for t, v in self._q:
            if t > t_ns:
                break
            best = v
        return best


class TrialPlant:
    """A servo's plant seen through trial k's latency, noise and play (MatchedTrial).

    Latency is a shift in simulated time: what the servo reports at t is its state at
    t - latency x period, so the firmware, reading about a millisecond into its tick, gets
    the reading of latency ticks before at the same point of that tick (the evaluator reads at
    the tick's start: that millisecond is what stays different)."""

    def __init__(self, inner, trial: MatchedTrial, joint: int, ticks_per_rad: float):
        self.inner = inner
        self.trial = trial
        self.joint = int(joint)
        self.ticks_per_rad = float(ticks_per_rad)
        self._history = _Delayed(4 * trial.period_ns)
        self._motor_goal: float | None = None

    def __getattr__(self, name):        # fault knobs, position_rad, torque_on: the inner's
        return getattr(self.inner, name)

    def step(self, dt_s: float, goal_rad: float, torque_on: bool,
             max_speed_rad_s: float) -> PlantState:
        t = self.trial
        if t.tick() < 0:                       # held: no trial yet, the servos arm here
            self._motor_goal = goal_rad
            return self.inner.step(dt_s, goal_rad, torque_on, max_speed_rad_s)
        # the play operator (idempotent while the written goal holds, so applying it on every
        # physics step is applying it once per goal the firmware writes)
        hp = float(t.half_play_rad[self.joint])
        self._motor_goal = min(max(self._motor_goal, goal_rad - hp), goal_rad + hp)
        state = self.inner.step(dt_s, self._motor_goal, torque_on, max_speed_rad_s)
        now = t.world.time_ns
        self._history.note(now, state)
        seen_ns = now - t.latency * t.period_ns
        seen = self._history.at(seen_ns)
        k = (seen_ns - t.world.release_ns) // t.period_ns
        k = min(max(k, 0), t.angle_noise_ticks.shape[0] - 1)
        # encoder noise is in the servo's own ticks (sim/world/onboard_terminals.py registers);
        # velocity noise in the joint's sense, and the horn's sense is direction x the joint's
        d = float(getattr(self.inner, "direction", 1))
        pos = seen.position_rad + t.angle_noise_ticks[k, self.joint] / self.ticks_per_rad
        vel = seen.velocity_rad_s + d * t.velocity_noise_rad_s[k, self.joint]
        return PlantState(pos, vel, seen.load)


class DelayedImu:
    """OnboardTerminals whose IMU registers come `latency` ticks late (MatchedTrial)."""

    def __init__(self, inner, trial: MatchedTrial):
        self.inner = inner
        self.trial = trial
        self._history = _Delayed(4 * trial.period_ns)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def registers(self, sensordata):
        regs = self.inner.registers(sensordata)
        t = self.trial
        if t.tick() < 0:
            return regs
        now = t.world.time_ns
        self._history.note(now, regs)
        return self._history.at(now - t.latency * t.period_ns)


def compare_matched_trials(body: str, gait: bytes, *, trials: int, seconds: float,
                           seed: int | None = None, terrain: str = "flat",
                           firmware: str | None = None,
                           terminal_set: tuple[bool, bool] | None = None) -> dict:
    """The evaluator's `trials` randomized trials of a gait beside the firmware's, trial for
    trial: the firmware on the virtual robot runs each under MatchedTrial k. Returns per-trial
    distances of both ("evaluator_m", "firmware_m"), their medians, the evaluator's spread, the
    gap of the medians in per cent and whether every firmware trial lies inside that spread.
    terminal_set: the gait's (loads, imu), e.g. from its run's RunSettings; None: found from the
    image's terminal count."""
    seed = HELD_OUT_SEED if seed is None else int(seed)
    if trials < 2:
        raise ValueError(f"trials must be >= 2 to compare spreads, got {trials}")
    _, smap = load_world_body(body, terrain)
    # (loads, imu): the run's (run.json, given by the caller), else the image's terminal count's
    loads, imu = terminal_set if terminal_set is not None else \
        terminal_set_of(_nvcore.gait_decode(bytes(gait))["n_terminals"], body)
    ev = ServoPopulationEvaluator(body, terrain, duration_s=seconds, nthread=2, loads=loads,
                                  imu=imu, randomization=Randomization.from_manifest(body),
                                  max_speed_rad_s=smap.max_speed_rad_s,
                                  soft_start_speed_rad_s=smap.soft_start_speed_rad_s)
    params = ev.draw_trials(seed, trials)
    _, dist, fell = ev.evaluate_images([bytes(gait)], seed, trials)
    sim = [float(v) for v in dist[:, 0]]
    fw = []
    for k in range(trials):
        vr = VirtualRobot(body, terrain=terrain, firmware=firmware,
                          trial=MatchedTrial(ev, params, k))
        vr.start()
        vr.run_in_background()
        try:
            out = drive(vr, bytes(gait), seconds=seconds, stop=[])
        finally:
            vr.stop_background()
            vr.close()
        if vr.loop_error is not None:
            raise RuntimeError(f"trial {k}: the virtual robot's loop failed: {vr.loop_error}")
        fw.append(float(out["com_distance_m"]))
    med_sim, med_fw = float(np.median(sim)), float(np.median(fw))
    lo, hi = min(sim), max(sim)
    return {"body": body, "terrain": terrain, "trials": trials, "seed": seed,
            "seconds": seconds, "evaluator_m": [round(v, 6) for v in sim],
            "evaluator_fell": [bool(v) for v in fell[:, 0]],
            "firmware_m": [round(v, 6) for v in fw],
            "evaluator_median_m": round(med_sim, 6), "firmware_median_m": round(med_fw, 6),
            "median_gap_pct": round(100.0 * (med_fw - med_sim) / abs(med_sim), 2)
            if med_sim else None,
            "evaluator_min_m": round(lo, 6), "evaluator_max_m": round(hi, 6),
            "firmware_inside_spread": bool(all(lo <= v <= hi for v in fw))}


__all__ = ["DelayedImu", "MatchedTrial", "TrialPlant", "compare_matched_trials"]
