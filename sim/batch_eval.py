"""Evaluate a whole population in MuJoCo through the C core (issue 4, item 4).

One compiled model, one mujoco.batch.Batch of (individuals x trials) simulations, one
nervo._nvcore.CtrlBatch of the individuals' gait images. Every control step of h = 1 ms
(THESIS_NOTES section 1: controller and physics share the step):

    sensordata (all sims) -> ThesisTerminals.q16 (numpy, no loop over individuals)
    -> FallRule: newly fallen sims stop (their controller and physics are no longer stepped)
    -> CtrlBatch.tick(terminals, active, nthread) -> joint targets, Q16 rad
    -> ctrl = targets (the bodies' position actuators, the thesis's PD muscle)
    -> Batch.step(ids=active, stage=VEL), so the next sensordata describe the new state.

An individual stops after `steps` steps (thesis: 10,000 of 1 ms = 10 s) or at the step where it
is first seen fallen (sim/fall.py; thesis 5.1).

Fitness (thesis table 5.1, S = D): the forward distance of the centre of mass, x of the COG at
the end of the evaluation (the last step, or the step the fall was seen) minus x at the start,
in metres. Falling is not penalised beyond stopping the distance: the thesis's rule (an option,
fall_penalty, charges a fall some body lengths; not the thesis, off by default). An optional
energy term (THESIS_NOTES section 5, "future work"): fitness -= energy_weight * sum over steps
and joints of |ctrl change| (rad), which charges jumpy gaits; 0 by default.

Trials (the default preset asks for 3): trial k starts from the start pose with every joint
moved by a small offset drawn from (batch.trial_seed, k) -- the same offsets for every
individual of the batch -- and the fitness is the trials' mean. Trial 0 of a 1-trial batch
starts exactly at the start pose (the thesis: one deterministic evaluation).

Bit-exactness: each simulation's result depends only on its own gait and trial. Batch computes
every simulation as a loop over one MjData would (mujoco/batch.py), CtrlBatch.tick is the same
whatever nthread, and inactive simulations are neither stepped nor ticked, so evaluating an
individual alone gives exactly the fitness it gets in any batch (tests/sim/test_batch_eval.py).

The evaluator is picklable (body name and options only): the MuJoCo model and the Batch are
built lazily, in whichever process evaluates (nervo.host.executors).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nervo.host import gait_build
from nervo.host.fixed import ONE
from nervo.sim.episode import EpisodeStops, LoopTimes, row_sum

THESIS_STEPS = 10_000          # thesis table 5.1: 10,000 steps of h = 1 ms
TRIAL_JOINT_NOISE_RAD = 0.02   # start-pose jitter of trials k >= 1 (default preset: 3 trials)


@dataclass
class Episode:
    """Per-simulation results of one evaluation (arrays of length n_sims)."""

    distance_m: np.ndarray      # COG x at the end (or at the fall) minus COG x at the start
    fell: np.ndarray            # bool: stopped by the fall rule
    steps: np.ndarray           # steps simulated
    energy_rad: np.ndarray      # sum of |ctrl change| over steps and joints
    x_start_m: np.ndarray
    x_end_m: np.ndarray


class PopulationEvaluator:
    """`evaluate(batch) -> fitness` for nervo.host.evolution, on one body and terrain.

    Args:
      body: a body name (bodies/<name>) or manifest path.
      terrain: "flat", "ramp" or "rough" (sim/terrain.py defaults).
      steps: steps of 1 ms per evaluation (thesis 10,000).
      nthread: threads of the Batch and of CtrlBatch.tick (set explicitly: FIELD_NOTES).
      energy_weight: weight of the optional energy term (0: fitness = distance).
      trials: None uses batch.trials (the preset's); an int overrides it.
      fall_penalty: body lengths charged to an individual that falls (0: the thesis's S = D,
        a fall only ends the evaluation). Not the thesis: an option for the default preset.
      kernel: run the episodes in the C kernel (sim/episode_kernel.py) when it is built;
        False, or a record callback, runs the Python loop below (the reference).
    """

    def __init__(self, body: str, terrain: str = "flat", *, steps: int = THESIS_STEPS,
                 nthread: int = 2, energy_weight: float = 0.0, trials: int | None = None,
                 fall_penalty: float = 0.0, stop_on_fall: bool = True, kernel: bool = True):
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        if nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        self.body_name = str(body)
        self.terrain = terrain
        self.steps = int(steps)
        self.nthread = int(nthread)
        self.energy_weight = float(energy_weight)
        self.trials = trials
        self.fall_penalty = float(fall_penalty)
        self.stop_on_fall = bool(stop_on_fall)
        self.kernel = bool(kernel)
        self._lazy = None

    # picklable: drop the MuJoCo objects, rebuild them where evaluate() runs
    def __getstate__(self):
        state = dict(self.__dict__)
        state["_lazy"] = None
        return state

    def _setup(self):
        if self._lazy is None:
            from nervo.sim.body import load_body
            from nervo.sim.fall import FallRule
            from nervo.sim.terminals import ThesisTerminals

            body = load_body(self.body_name, self.terrain)
            self._lazy = {"body": body, "terminals": ThesisTerminals(body),
                          "fall": FallRule(body), "batches": {}}
        return self._lazy

    @property
    def body(self):
        return self._setup()["body"]

    @property
    def manifest(self):
        return self.body.manifest

    def _batch(self, nsim: int):
        """A Batch of nsim simulations, cached by size (a generation's sizes repeat)."""
        import mujoco.batch

        lazy = self._setup()
        cache = lazy["batches"]
        if nsim not in cache:
            if len(cache) >= 4:
                cache.clear()
            cache[nsim] = mujoco.batch.Batch(lazy["body"].model, nsim, nthread=self.nthread,
                                             persistent=True)
        return cache[nsim]

    # --- the core loop -------------------------------------------------------------------
    def run_images(self, images: list[bytes], joint_offsets_rad: np.ndarray | None = None,
                   steps: int | None = None, record=None,
                   profile: dict | None = None) -> Episode:
        """Simulate one gait image per simulation, all together.

        Args:
          images: gait image bytes, one per simulation.
          joint_offsets_rad: (n_sims, n_joints) start-pose joint offsets, or None.
          steps: overrides self.steps.
          record: optional callable(step, qpos (n_sims, nq) view, active) called after
            each step (replay uses it for frames; None in evolution).
          profile: optional dict; seconds spent in "sense" (terminals, fall rule, ctrl write),
            "tick" (CtrlBatch.tick) and "physics" (Batch.step) are added to it.

        Without record, and with self.kernel, the C kernel runs the same loop
        (sim/episode_kernel.py): the same Episode, bit for bit.
        """
        import mujoco
        import mujoco.batch

        from nervo import _nvcore
        from nervo.sim import episode_kernel

        lazy = self._setup()
        body, terms, fall = lazy["body"], lazy["terminals"], lazy["fall"]
        n = len(images)
        if n == 0:
            z = np.zeros(0)
            return Episode(z, z.astype(bool), z.astype(np.int64), z, z, z)
        steps = self.steps if steps is None else int(steps)
        man = body.manifest
        ctrl_batch = _nvcore.CtrlBatch(list(images), expect_body=man)   # checks every image
        if record is None and self.kernel and episode_kernel.available():
            return episode_kernel.run_thesis(self, images, joint_offsets_rad, steps, profile)
        b = self._batch(n)
        b.reset(keyframe=np.zeros(n, dtype=np.int32), stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos, ctrl = b.bind("qpos"), b.bind("ctrl")
        if joint_offsets_rad is not None:
            off = np.asarray(joint_offsets_rad, dtype=np.float64).reshape(n, man.n_joints)
            lo = np.asarray(man.joint_lo_rad)
            hi = np.asarray(man.joint_hi_rad)
            q = np.clip(qpos[:, body.joint_qpos_adr] + off, lo, hi)
            qpos[:, body.joint_qpos_adr] = q
            ctrl[:, :] = q
        b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
        sd = b.bind("sensordata")
        cog_x = body.sensor_adr["cog.pos"][0]

        # falls and divergence (a simulation MuJoCo reset silently counts too): sim/episode.py
        stops = EpisodeStops(b, sd[:, cog_x])
        active = stops.active
        done_steps = np.zeros(n, dtype=np.int64)
        energy = np.zeros(n)
        prev = ctrl.copy()
        scale = 1.0 / ONE
        clock = time.perf_counter
        times = LoopTimes()
        for k in range(steps):
            t0 = clock()
            stops.fall(fall.fell(sd, qpos), sd[:, cog_x], stop=self.stop_on_fall)
            active = stops.active
            if not active.any():
                break
            tq = terms.q16(sd)
            t1 = clock()
            targets = ctrl_batch.tick(tq, active=active, nthread=self.nthread)
            t2 = clock()
            # every row, stopped ones too (they are not stepped): no fancy-indexed copy
            np.multiply(targets, scale, out=ctrl)
            if self.energy_weight:
                energy[active] += row_sum(np.abs(ctrl[active] - prev[active]))
                prev[active] = ctrl[active]
            t3 = clock()
            stops.step(sd[:, cog_x], stage=mujoco.mjtStage.mjSTAGE_VEL)
            active = stops.active
            t4 = clock()
            times.add(t0, t1, t2, t3, t4)
            done_steps[active] += 1
            if record is not None:
                record(k, qpos, active)
        times.into(profile)
        # the survivors: their state after the last step; a last fall check at that state
        stops.finish(fall.fell(sd, qpos), sd[:, cog_x])
        return Episode(stops.distance_m, stops.fell, done_steps, energy, stops.x_start,
                       stops.x_end)

    # --- the evaluator protocol ------------------------------------------------------------
    def images_for(self, batch) -> list[bytes]:
        man = self.manifest
        return [gait_build.build_gait_image(batch.spec, batch.genes[k], batch.consts, man)[0]
                .to_bytes() for k in range(len(batch))]

    def trial_offsets(self, trial_seed: int, trials: int) -> np.ndarray:
        """(trials, n_joints) start-pose joint offsets: zero for trial 0 of a single trial."""
        nj = self.manifest.n_joints
        if trials == 1:
            return np.zeros((1, nj))
        rng = np.random.default_rng([int(trial_seed), 0x7E1A])
        return rng.uniform(-TRIAL_JOINT_NOISE_RAD, TRIAL_JOINT_NOISE_RAD, size=(trials, nj))

    def fitness_of(self, ep: Episode) -> np.ndarray:
        f = ep.distance_m - self.energy_weight * ep.energy_rad
        if self.fall_penalty:
            f = f - self.fall_penalty * self.body.size_m * ep.fell
        return np.where(np.isfinite(f), f, np.nan)

    def evaluate_info(self, batch):
        """(fitness, fell, distance_m), each (len(batch),): fitness as evaluate(); fell if any
        trial fell; distance the trials' mean distance."""
        trials = int(self.trials or batch.trials or 1)
        images = self.images_for(batch)
        k = len(images)
        offsets = self.trial_offsets(batch.trial_seed, trials)
        # simulation s = trial * k + individual
        sims = [img for _ in range(trials) for img in images]
        off = np.repeat(offsets, k, axis=0)
        ep = self.run_images(sims, off)
        fitness = self.fitness_of(ep).reshape(trials, k).mean(axis=0)
        return (fitness, ep.fell.reshape(trials, k).any(axis=0),
                ep.distance_m.reshape(trials, k).mean(axis=0))

    def evaluate(self, batch) -> np.ndarray:
        return self.evaluate_info(batch)[0]

    __call__ = evaluate


__all__ = ["Episode", "PopulationEvaluator", "THESIS_STEPS"]
