"""Evaluate a whole population in MuJoCo through the C core (item 4).

One compiled model, one mujoco.batch.Batch of (individuals x trials) simulations, one
nervo._nvcore.CtrlBatch of the individuals' gait images. Every control step of h = 1 ms
(docs/thesis.md section 1: controller and physics share the step):
    sensordata (all sims) -> ThesisTerminals.q16 (numpy, no loop over individuals)
    -> FallRule: newly fallen sims stop (their controller and physics are no longer stepped)
    -> CtrlBatch.tick(terminals, active, nthread) -> joint targets, Q16 rad
    -> ctrl = targets (the bodies' position actuators, the thesis's PD muscle)
    -> Batch.step(ids=active, stage=VEL), so the next sensordata describe the new state.

An individual stops after `steps` steps (thesis: 10,000 of 1 ms = 10 s) or at the step where it
is first seen fallen (sim/world/fall.py; thesis 5.1).

Fitness (thesis table 5.1, S = D): the forward distance of the centre of mass, x of the COG at
the end of the evaluation (the last step, or the step the fall was seen) minus x at the start,
in metres. Falling is not penalised beyond stopping the distance: the thesis's rule (an option,
fall_penalty, charges a fall some body lengths; not the thesis, off by default). An optional
energy term (docs/thesis.md section 5, "future work"): fitness -= energy_weight * sum over steps
and joints of |ctrl change| (rad), which charges jumpy gaits; 0 by default.

Trials (the default preset asks for 3): trial k is perturbed by a Perturbation drawn from
(batch.trial_seed, k) alone -- the same trials for every individual of the batch --, and the
fitness is the trials' mean. A perturbed trial moves every joint of the start pose and gives it
a small start velocity, and scales every body's mass (and inertia) and every geom's sliding
friction by a few per cent (docs/evaluate.md says why these ranges). Trial 0 of a 1-trial batch
is not perturbed: the start pose exactly, the nominal model (the thesis: one deterministic
evaluation). Masses and frictions go through mujoco.batch's per-simulation fields
(Batch.expand, then set_const), never through copies of the model.

Bit-exactness: each simulation's result depends only on its own gait and trial. Batch computes
every simulation as a loop over one MjData would (mujoco/batch.py), CtrlBatch.tick is the same
whatever nthread, and inactive simulations are neither stepped nor ticked, so evaluating an
individual alone gives exactly the fitness it gets in any batch (tests/sim/test_batch_eval.py).

The evaluator is picklable (body name and options only): the MuJoCo model and the Batch are
built lazily, in whichever process evaluates (nervo.host.cognitive.executors).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from nervo.host.gait import gait_build
from nervo.host.fixed import ONE
from nervo.sim.evaluator.episode import (Episode, EpisodeStops, LoopTimes, aggregate_trials,
                                check_aggregate, row_sum)
from nervo import _nvcore
from nervo.sim.evaluator import episode_kernel
from nervo.sim.world.body import load_body
from nervo.sim.world.fall import FallRule
from nervo.sim.world.terminals import ThesisTerminals

THESIS_STEPS = 10_000          # thesis table 5.1: 10,000 steps of h = 1 ms
_TRIAL_TAG = 0x7E1A            # mixed into the trial seed: thesis-body trials


@dataclass(frozen=True)
class Perturbation:
    """The ranges a perturbed trial of a thesis body is drawn from (docs/evaluate.md).

    joint_rad: each joint of the start pose moved by U(-a, a) rad (inside its limits).
    joint_velocity_rad_s: each joint starts with a velocity U(-a, a) rad/s.
    mass_scale: every body's mass, and its inertia, x U(lo, hi), per body.
    friction_scale: every geom's sliding friction x U(lo, hi), one factor per trial (MuJoCo
        takes the larger of two geoms' frictions, so a factor per geom would be masked).
    """

    joint_rad: float = 0.02
    joint_velocity_rad_s: float = 0.05
    mass_scale: tuple[float, float] = (0.97, 1.03)
    friction_scale: tuple[float, float] = (0.95, 1.05)

    def __post_init__(self):
        import math

        if not (math.isfinite(self.joint_rad) and self.joint_rad >= 0 and
                math.isfinite(self.joint_velocity_rad_s) and self.joint_velocity_rad_s >= 0):
            raise ValueError("joint_rad and joint_velocity_rad_s must be finite and >= 0")
        for name in ("mass_scale", "friction_scale"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ValueError(f"perturbation {name} must be a range 0 < lo <= hi, got "
                                 f"({lo}, {hi})")

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


@dataclass
class Trials:
    """K perturbed trials' parameters, as drawn (arrays with K rows)."""

    joint_rad: np.ndarray             # (K, J) start-pose offsets
    joint_velocity_rad_s: np.ndarray  # (K, J) start velocities
    mass_scale: np.ndarray            # (K, nbody), the world body's 1
    friction_scale: np.ndarray        # (K,)


class PopulationEvaluator:
    """`evaluate(batch) -> fitness` for nervo.host.cognitive.evolution, on one body and terrain.

    Args:
      body: a body name (bodies/<name>) or manifest path.
      terrain: "flat", "ramp" or "rough" (sim/world/terrain.py defaults).
      steps: steps of 1 ms per evaluation (thesis 10,000).
      nthread: threads of the Batch and of CtrlBatch.tick (set explicitly: docs/field_notes.md).
      energy_weight: weight of the optional energy term (0: fitness = distance).
      trials: None uses batch.trials (the preset's); an int overrides it.
      aggregate: how the trials' fitnesses make one: "mean" or "worst" (their minimum).
      fall_penalty: body lengths charged to an individual that falls (0: the thesis's S = D,
        a fall only ends the evaluation). Not the thesis: an option for the default preset.
      perturbation: the ranges of a perturbed trial (batches of 2 or more trials); None keeps
        every trial nominal.
      kernel: run the episodes in the C kernel (sim/evaluator/episode_kernel.py) when it is built;
        False, or a record callback, runs the Python loop below (the reference).
    """

    def __init__(self, body: str, terrain: str = "flat", *, steps: int = THESIS_STEPS,
                 nthread: int = 2, energy_weight: float = 0.0, trials: int | None = None,
                 aggregate: str = "mean", fall_penalty: float = 0.0, stop_on_fall: bool = True,
                 perturbation: Perturbation | None = Perturbation(), kernel: bool = True):
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        if nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        check_aggregate(aggregate)
        self.body_name = str(body)
        self.terrain = terrain
        self.steps = int(steps)
        self.nthread = int(nthread)
        self.energy_weight = float(energy_weight)
        self.trials = trials
        self.aggregate = aggregate
        self.fall_penalty = float(fall_penalty)
        self.stop_on_fall = bool(stop_on_fall)
        self.perturbation = perturbation
        self.kernel = bool(kernel)
        self._lazy = None

    # picklable: drop the MuJoCo objects, rebuild them where evaluate() runs
    def __getstate__(self):
        state = dict(self.__dict__)
        state["_lazy"] = None
        return state

    def _setup(self):
        if self._lazy is None:
            body = load_body(self.body_name, self.terrain)
            m = body.model
            self._lazy = {"body": body, "terminals": ThesisTerminals(body),
                          "fall": FallRule(body), "batches": {},
                          "nominal": {"body_mass": m.body_mass.copy(),
                                      "body_inertia": m.body_inertia.copy(),
                                      "geom_friction": m.geom_friction.copy()}}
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
    def apply_trials(self, b, trials: "Trials | None", trial_of) -> None:
        """Each simulation's masses and frictions: its trial's (trial_of[s] of trials), or the
        nominal model's when trials is None (a cached Batch may hold an earlier call's)."""
        nom = self._setup()["nominal"]
        if trials is None:
            if b.expanded("body_mass") is None:
                return                      # never perturbed: the shared model's fields
            ms = np.ones((b.nsim, nom["body_mass"].shape[0]))
            fs = np.ones(b.nsim)
        else:
            ms = trials.mass_scale[trial_of]
            fs = trials.friction_scale[trial_of]
        b.expand("body_mass")[:] = nom["body_mass"][None] * ms
        b.expand("body_inertia")[:] = nom["body_inertia"][None] * ms[:, :, None]
        fr = b.expand("geom_friction")
        fr[:] = nom["geom_friction"][None]
        fr[:, :, 0] = nom["geom_friction"][None, :, 0] * fs[:, None]
        b.set_const()

    def run_images(self, images: list[bytes], trials: "Trials | None" = None,
                   trial_of=None, steps: int | None = None, record=None,
                   profile: dict | None = None) -> Episode:
        """Simulate one gait image per simulation, all together.

        Args:
          images: gait image bytes, one per simulation.
          trials: perturbed trials (draw_trials), or None for the nominal start and model.
          trial_of: (n_sims,) the trial of each simulation (with trials).
          steps: overrides self.steps.
          record: optional callable(step, qpos (n_sims, nq) view, active) called after
            each step (replay uses it for frames; None in evolution).
          profile: optional dict; seconds spent in "sense" (terminals, fall rule, ctrl write),
            "tick" (CtrlBatch.tick) and "physics" (Batch.step) are added to it.

        Without record, and with self.kernel, the C kernel runs the same loop
        (sim/evaluator/episode_kernel.py): the same Episode, bit for bit.
        """
        import mujoco
        import mujoco.batch

        lazy = self._setup()
        body, terms, fall = lazy["body"], lazy["terminals"], lazy["fall"]
        n = len(images)
        if n == 0:
            z = np.zeros(0)
            return Episode(z, z.astype(bool), z.astype(np.int64), z, z, z)
        steps = self.steps if steps is None else int(steps)
        man = body.manifest
        ctrl_batch = _nvcore.CtrlBatch(list(images), expect_body=man)   # checks every image
        if trials is not None:
            trial_of = np.asarray(trial_of, dtype=np.int64).reshape(n)
        if record is None and self.kernel and episode_kernel.available():
            return episode_kernel.run_thesis(self, images, trials, trial_of, steps, profile)
        b = self._batch(n)
        self.apply_trials(b, trials, trial_of)
        b.reset(keyframe=np.zeros(n, dtype=np.int32), stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos, ctrl = b.bind("qpos"), b.bind("ctrl")
        # the start pose inside the joint limits, the actuators holding it (a trial's offsets
        # and start velocities on top)
        q = qpos[:, body.joint_qpos_adr]
        if trials is not None:
            q = q + trials.joint_rad[trial_of]
            b.bind("qvel")[:, body.joint_dof_adr] = trials.joint_velocity_rad_s[trial_of]
        q = np.clip(q, np.asarray(man.joint_lo_rad), np.asarray(man.joint_hi_rad))
        qpos[:, body.joint_qpos_adr] = q
        ctrl[:, :] = q
        b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)
        sd = b.bind("sensordata")
        cog_x = body.sensor_adr["cog.pos"][0]

        # falls and divergence (a simulation MuJoCo reset silently counts too):
        # sim/evaluator/episode.py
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
    def image_for(self, spec, genes, consts) -> bytes:
        return gait_build.build_gait_image(spec, genes, consts, self.manifest)[0].to_bytes()

    def images_for(self, batch) -> list[bytes]:
        return [self.image_for(batch.spec, batch.genes[k], batch.consts)
                for k in range(len(batch))]

    def draw_trials(self, trial_seed: int, trials: int) -> Trials | None:
        """K perturbed trials from (trial_seed, k) alone; None for a single trial or no
        perturbation (the thesis: one deterministic evaluation)."""
        p = self.perturbation
        if trials == 1 or p is None:
            return None
        m = self.body.model
        nj = self.manifest.n_joints
        out = {k: [] for k in ("q", "v", "m", "f")}
        for k in range(trials):
            rng = np.random.default_rng([int(trial_seed) & 0xFFFFFFFFFFFFFFFF, _TRIAL_TAG, k])
            out["q"].append(rng.uniform(-p.joint_rad, p.joint_rad, size=nj))
            out["v"].append(rng.uniform(-p.joint_velocity_rad_s, p.joint_velocity_rad_s,
                                        size=nj))
            ms = rng.uniform(*p.mass_scale, size=m.nbody)
            ms[0] = 1.0
            out["m"].append(ms)
            out["f"].append(rng.uniform(*p.friction_scale))
        return Trials(np.array(out["q"]), np.array(out["v"]), np.array(out["m"]),
                      np.array(out["f"]))

    def fitness_of(self, ep: Episode) -> np.ndarray:
        f = ep.distance_m - self.energy_weight * ep.energy_rad
        if self.fall_penalty:
            f = f - self.fall_penalty * self.body.size_m * ep.fell
        return np.where(np.isfinite(f), f, np.nan)

    def evaluate_images(self, images: list[bytes], trial_seed: int, trials: int):
        """Per-trial results of images: (fitness, distance_m, fell), each (trials, len)."""
        k = len(images)
        drawn = self.draw_trials(trial_seed, trials)
        sims = [img for _ in range(trials) for img in images]   # sim = trial * k + individual
        ep = self.run_images(sims, drawn, np.repeat(np.arange(trials), k))
        return (self.fitness_of(ep).reshape(trials, k), ep.distance_m.reshape(trials, k),
                ep.fell.reshape(trials, k))

    def evaluate_info(self, batch):
        """(fitness, fell, distance_m), each (len(batch),): fitness as evaluate(); fell if any
        trial fell; distance the trials' mean (their worst with aggregate="worst")."""
        trials = int(self.trials or batch.trials or 1)
        f, dist, fell = self.evaluate_images(self.images_for(batch), batch.trial_seed, trials)
        return aggregate_trials(f, dist, fell, self.aggregate)

    def evaluate(self, batch) -> np.ndarray:
        return self.evaluate_info(batch)[0]

    __call__ = evaluate


__all__ = ["Episode", "Perturbation", "PopulationEvaluator", "THESIS_STEPS", "Trials"]
