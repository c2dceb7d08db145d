"""Evaluate a whole population in MuJoCo through the C core, for every body.

One compiled model, one mujoco.batch.Batch of (trials x individuals) simulations, one
nervo._nvcore.CtrlBatch of the individuals' gait images. Every control tick:
    the model's sensors -> terminals (Q16)
    -> the fall rule: newly fallen sims stop (their controller and physics are no longer stepped)
    -> CtrlBatch.tick(terminals, active, nthread) -> joint targets, Q16 rad
    -> the model's actuators -> ctrl
    -> Batch.step(ids=active), so the next sensordata describe the new state.

What sits between sensordata and terminals, and between targets and ctrl, is the body's sensor
model, chosen once from its manifest (nervo.host.bodies.manifest.sensor_model):

- "thesis" (sim/evaluator/thesis_model.py, the five thesis bodies): MuJoCo sensors, a tick every
  1 ms physics step, the joint map straight to the position actuators, Perturbation trials;
- "onboard" (sim/evaluator/onboard_model.py, the servo bodies): the servos' registers
  (quantisation, bus latency, noise), the firmware's clamps and soft start, the servo model, the
  board's control period, Randomization trials.

The loop, the stops (sim/evaluator/episode.py), the fitness, the trials' layout and aggregate,
the trace and the evaluator protocol are this module's, once for both.

An individual stops at the end of the evaluation (thesis bodies: `steps` of 1 ms, the thesis's
10,000; servo bodies: `duration_s`), at the tick where it is first seen fallen (the manifest's
fall rule, sim/world/fall.py; thesis 5.1), or when its physics diverged.

Fitness (thesis table 5.1, S = D): the forward distance of the centre of mass, x of the COG at
the end of the evaluation (the last tick, or the tick the fall was seen) minus x at the start,
in metres. Falling is not penalised beyond stopping the distance: the thesis's rule (an option,
fall_penalty, charges a fall some body lengths; off by default here, the CLIs' default for the
servo bodies is 1). An optional energy term: fitness -= energy_weight x the model's energy
(thesis: sum over steps and joints of |ctrl change| in rad; onboard: sum |torque x velocity| x dt
in J); 0 by default. With K trials (trial k drawn from (batch.trial_seed, k) alone, the same for
every individual of a batch) the fitness is the trials' mean, or their worst.

Bit-exactness: each simulation's result depends only on its own gait and trial. Batch computes
every simulation as a loop over one MjData would (mujoco/batch.py), CtrlBatch.tick is the same
whatever nthread, and inactive simulations are neither stepped nor ticked, so evaluating an
individual alone gives exactly the fitness it gets in any batch (tests/sim/test_batch_eval.py).

The evaluator is picklable (body name and options only): the MuJoCo model and the Batch are
built lazily, in whichever process evaluates (nervo.host.cognitive.executors).
"""
from __future__ import annotations

import copy
import time

import numpy as np

from nervo import _nvcore
from nervo.host.bodies.manifest import sensor_model
from nervo.host.gait import gait_build
from nervo.sim.evaluator import episode_kernel
from nervo.sim.evaluator.episode import (Episode, EpisodeStops, LoopTimes, aggregate_trials,
                                         check_aggregate)
from nervo.sim.evaluator.onboard_model import OnboardModel
from nervo.sim.evaluator.thesis_model import THESIS_STEPS, Perturbation, ThesisModel, Trials

MODELS = {"thesis": ThesisModel, "onboard": OnboardModel}


def parse_terrains(terrain: str) -> tuple[str, ...]:
    """"flat" -> ("flat",); "flat,ramp" -> ("flat", "ramp"); ValueError naming the choices."""
    from nervo.sim.world.terrain import TERRAINS

    names = tuple(t.strip() for t in str(terrain).split(","))
    bad = [t for t in names if t not in TERRAINS]
    if bad or not names:
        raise ValueError(f"unknown terrain {','.join(bad) or terrain!r}: choose from "
                         f"{', '.join(TERRAINS)}, or several joined by commas (flat,ramp)")
    if len(set(names)) != len(names):
        raise ValueError(f"terrain {terrain!r} names one terrain twice")
    return names


class PopulationEvaluator:
    """`evaluate(batch) -> fitness` for nervo.host.cognitive.evolution, on one body and terrain.

    Args:
      body: a body name (bodies/<name>, "name:variant") or manifest path; its manifest's sensor
        model chooses the model (self.model: a ThesisModel or an OnboardModel).
      terrain: "flat", "ramp" or "rough" (sim/world/terrain.py defaults), or several joined by
        commas ("flat,ramp"): evaluate_images then runs every trial on each of them, so the
        aggregate (the worst, the mean) is over all; the first is the model's (self.terrains).
      nthread: threads of the Batch and of CtrlBatch.tick (set explicitly: docs/field_notes.md).
      energy_weight: weight of the optional energy term (0: fitness = distance).
      trials: None uses batch.trials (the preset's); an int overrides it.
      aggregate: how the trials' fitnesses make one: "mean" or "worst" (their minimum).
      fall_penalty: body lengths charged to an individual that falls (0: the thesis's S = D,
        a fall only ends the evaluation).
      stop_on_fall: end a simulation at its fall (the thesis); False runs it on.
      time_scale: multiplies the genome's CPG time constants in the image (1: as decoded;
        gait_build.scale_time_constants). The genome's T, tau come from real genes in
        [0.01, 15] s (thesis table 5.1): median tau about 5 s, an oscillator far too slow for a
        10 s trial of a servo body; 0.1 puts it near 0.5 s. None: the sensor model's default
        (DEFAULT_TIME_SCALE: thesis 1.0, onboard 0.1), the same as the command line's.
      kernel: run the episodes in the C kernel (sim/evaluator/episode_kernel.py) when it is built;
        False, or a record / trace callback, runs the Python loop below (the reference).
      terrain_options: Terrain fields for the loader (sim/world/body.py load_body).
      **model_options: the model's (ThesisModel: steps, perturbation; OnboardModel: duration_s,
        timestep_s, randomization, loads, imu, max_speed_rad_s, soft_start_speed_rad_s). An
        option of the other model is a ValueError naming the body's model. They read back as
        the evaluator's attributes (ev.steps, ev.randomization, ...).
    """

    def __init__(self, body: str, terrain: str = "flat", *, nthread: int = 2,
                 energy_weight: float = 0.0, trials: int | None = None,
                 aggregate: str = "mean", fall_penalty: float = 0.0, stop_on_fall: bool = True,
                 time_scale: float | None = None, kernel: bool = True,
                 terrain_options: dict | None = None, **model_options):
        if nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        check_aggregate(aggregate)
        self.sensor_model = sensor_model(body)
        cls = MODELS[self.sensor_model]
        if time_scale is None:
            time_scale = cls.DEFAULT_TIME_SCALE
        if not 0 < time_scale <= 1e3:
            raise ValueError(f"time_scale must be in (0, 1000], got {time_scale}")
        self.body_name = str(body)
        self.terrain = terrain
        # a Terrain (sim/world/terrain.py, e.g. replay's --slope-deg) is one terrain as given
        self.terrains = parse_terrains(terrain) if isinstance(terrain, str) else (terrain,)
        self._others = None       # the evaluators of the other terrains (on_terrain)
        self.nthread = int(nthread)
        self.energy_weight = float(energy_weight)
        self.trials = trials
        self.aggregate = aggregate
        self.fall_penalty = float(fall_penalty)
        self.stop_on_fall = bool(stop_on_fall)
        self.time_scale = float(time_scale)
        self.kernel = bool(kernel)
        self.terrain_options = dict(terrain_options or {})
        try:
            self.model = cls(**model_options)
        except TypeError as exc:
            raise ValueError(f"{self.body_name} has the {self.sensor_model!r} sensor model: "
                             f"{exc}") from None
        self._lazy = None

    # the model's options read as the evaluator's (ev.steps, ev.randomization, ev.loads ...)
    def __getattr__(self, item):
        if item.startswith("_") or item == "model":
            raise AttributeError(item)
        try:
            return getattr(self.__dict__["model"], item)
        except (KeyError, AttributeError):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {item!r}") \
                from None

    # picklable: drop the MuJoCo objects, rebuild them where evaluate() runs
    def __getstate__(self):
        state = dict(self.__dict__)
        state["_lazy"] = None
        state["_others"] = None
        return state

    def on_terrain(self, terrain: str) -> "PopulationEvaluator":
        """This evaluator on one of its other terrains: a copy with the same options and model
        (a model keeps no loaded state: that is in _lazy), its own body and batches."""
        if terrain == self.terrains[0]:
            return self
        if self._others is None:
            self._others = {}
        if terrain not in self._others:
            other = copy.copy(self)
            other.__dict__.update(terrain=terrain, terrains=(terrain,), _lazy=None,
                                  _others=None)
            self._others[terrain] = other
        return self._others[terrain]

    def _setup(self):
        if self._lazy is None:
            lazy = self.model.load(self)
            m = lazy["body"].model
            lazy.update(batches={}, nominal={"body_mass": m.body_mass.copy(),
                                             "body_inertia": m.body_inertia.copy(),
                                             "geom_friction": m.geom_friction.copy()})
            self._lazy = lazy
        return self._lazy

    @property
    def body(self):
        """The body (a servo body's manifest declaring only the evolved terminals)."""
        return self._setup()["body"]

    @property
    def manifest(self):
        return self.body.manifest

    @property
    def control_period_us(self) -> int:
        """The controller's period: the physics step of a thesis body (1000), the board's
        control period of a servo body; the gait image's CPG step."""
        return int(self._setup()["control_period_us"])

    @property
    def ticks(self) -> int:
        """Control ticks per evaluation."""
        return self.model.ticks(self._setup())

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

    def run_settings(self, **extra):
        """The run's settings as a RunSettings record (host/gait/run_settings.py: run.json);
        extra: generations, options, versions, kind, or a field to record otherwise (trials:
        the preset's, when the evaluator takes the batch's)."""
        from nervo.host.gait.run_settings import RunSettings

        lazy = self._setup()
        m = self.model
        onboard = m.name == "onboard"
        trial_ranges = m.randomization if onboard else m.perturbation
        return RunSettings(**{**dict(
            body=self.body_name, sensor_model=m.name, control_period_us=self.control_period_us,
            time_scale=self.time_scale,
            soft_start_speed_rad_s=m.soft_start_speed_rad_s if onboard else None,
            max_speed_rad_s=m.max_speed_rad_s if onboard else None,
            timestep_s=float(lazy["body"].model.opt.timestep),
            loads=bool(onboard and m.loads), imu=bool(onboard and m.imu),
            terminals=tuple(self.manifest.terminal_names), trials=self.trials,
            aggregate=self.aggregate,
            perturbation=None if onboard or trial_ranges is None else trial_ranges.to_dict(),
            randomization=trial_ranges.to_dict() if onboard and trial_ranges else None,
            terrain=self.terrain, steps=self.ticks,
            duration_s=self.ticks * self.control_period_us * 1e-6,
            energy_weight=self.energy_weight, fall_penalty=self.fall_penalty), **extra})

    @classmethod
    def from_run_settings(cls, rs, **overrides) -> "PopulationEvaluator":
        """The evaluator a run's RunSettings describe; overrides (nthread, trials, terrain,
        steps / duration_s, ...) replace its options."""
        from nervo.sim.evaluator.onboard_model import Randomization

        kw = dict(terrain=rs.terrain, trials=rs.trials, aggregate=rs.aggregate,
                  energy_weight=rs.energy_weight, fall_penalty=rs.fall_penalty,
                  time_scale=rs.time_scale)
        if rs.sensor_model == "onboard":
            r = rs.randomization
            kw.update(loads=rs.loads, imu=rs.imu,
                      randomization=None if r is None else Randomization(
                          **{k: tuple(v) if isinstance(v, list) else v for k, v in r.items()}))
            if rs.duration_s is not None:
                kw["duration_s"] = rs.duration_s
            if rs.timestep_s is not None:
                kw["timestep_s"] = rs.timestep_s
            if rs.max_speed_rad_s is not None:
                kw["max_speed_rad_s"] = rs.max_speed_rad_s
            if rs.soft_start_speed_rad_s is not None:
                kw["soft_start_speed_rad_s"] = rs.soft_start_speed_rad_s
        else:
            p = rs.perturbation
            kw["perturbation"] = None if p is None else Perturbation(
                **{k: tuple(v) if isinstance(v, list) else v for k, v in p.items()})
            if rs.steps is not None:
                kw["steps"] = rs.steps
        kw.update(overrides)
        terrain = kw.pop("terrain")
        return cls(rs.body, terrain, **kw)

    # --- trials ----------------------------------------------------------------------------
    def draw_trials(self, trial_seed: int, trials: int):
        """K trials' parameters from (trial_seed, k) alone (the model's: Trials or None for a
        thesis body, TrialParams for a servo body)."""
        return self.model.draw_trials(self._setup(), trial_seed, trials)

    def apply_trials(self, b, trials, trial_of) -> None:
        """Each simulation's model fields (masses, frictions, servo gains) from its trial."""
        self.model.apply_trials(self._setup(), b, trials, trial_of)

    apply_params = apply_trials

    # --- the core loop -------------------------------------------------------------------
    def run_images(self, images: list[bytes], trials=None, trial_of=None,
                   steps: int | None = None, record=None, profile: dict | None = None,
                   trace: dict | None = None) -> Episode:
        """Simulate one gait image per simulation, all together.

        Args:
          images: gait image bytes, one per simulation.
          trials: drawn trials (draw_trials); a thesis body takes None for the nominal start and
            model, a servo body's None is one trial with the randomization off.
          trial_of: (n_sims,) the trial of each simulation (with trials).
          steps: control ticks, overriding self.ticks.
          record: optional callable(tick, qpos (n_sims, nq) view, active) called after
            each tick (replay uses it for frames; None in evolution).
          profile: optional dict; seconds spent in "sense" (terminals, fall rule, ctrl write),
            "tick" (CtrlBatch.tick) and "physics" (Batch.step) are added to it.
          trace: optional dict (servo bodies); per tick, lists "fresh_q16" (the terminals of
            this tick's readings), "terminals_q16" (what the controller got: delayed),
            "running" (the controller ticked: the soft start is over), "goal_q16" (after the
            firmware's clamps) and "ctrl" (the actuators' goal, after the play) are appended.

        Without record and trace, and with self.kernel, the C kernel runs the same loop
        (sim/evaluator/episode_kernel.py): the same Episode, bit for bit.
        """
        lazy = self._setup()
        model = self.model
        n = len(images)
        if n == 0:
            return Episode.empty(0)
        ticks = self.ticks if steps is None else int(steps)
        if trials is None:
            trials, trial_of = model.nominal_trials(lazy, n)
        if trials is not None:
            trial_of = np.asarray(trial_of, dtype=np.int64).reshape(n)
        images, refused = model.admit(lazy, images)
        if images is None:                          # every image refused
            return Episode.empty(n, distance=np.nan, fell=True)
        man = lazy["body"].manifest
        ctrl_batch = _nvcore.CtrlBatch(list(images), expect_body=man)   # checks every image
        prep = model.prepare(lazy, ctrl_batch, images)
        if record is None and trace is None and self.kernel and episode_kernel.available():
            return model.run_kernel(self, images, trials, trial_of, ticks, prep, refused,
                                    profile)
        b = self._batch(n)
        model.apply_trials(lazy, b, trials, trial_of)
        run = model.start(self, lazy, b, trials, trial_of, prep, refused, trace)
        sd, qpos = run.sd, run.qpos
        cog_x = lazy["body"].sensor_adr["cog.pos"][0]

        # falls and divergence (a simulation MuJoCo reset silently counts too):
        # sim/evaluator/episode.py; a refused image counts as fallen from the start
        stops = EpisodeStops(b, sd[:, cog_x], running=None if refused is None else ~refused)
        active = stops.active
        done = np.zeros(n, dtype=np.int64)
        energy = np.zeros(n)
        clock = time.perf_counter
        times = LoopTimes()
        for k in range(ticks):
            t0 = clock()
            seen, diverged = run.seen_fallen()
            stops.fall(seen, sd[:, cog_x], stop=self.stop_on_fall, diverged=diverged)
            active = stops.active
            if not active.any():
                break
            tq, go = run.sense(k, active, trace)
            t1 = clock()
            targets = ctrl_batch.tick(tq, active=go, nthread=self.nthread) if go.any() \
                else None
            t2 = clock()
            run.actuate(targets, active, trace)
            if self.energy_weight:
                energy[active] += run.energy(active)
            t3 = clock()
            stops.step(sd[:, cog_x], **run.step_kw)
            active = stops.active
            t4 = clock()
            times.add(t0, t1, t2, t3, t4)
            done[active] += 1
            if record is not None:
                record(k, qpos, active)
        times.into(profile)
        # the survivors: their state after the last tick; a last fall check at that state
        stops.finish(run.seen_fallen()[0], sd[:, cog_x])
        dist = stops.distance_m if refused is None else \
            np.where(refused, np.nan, stops.distance_m)
        return Episode(dist, stops.fell, done, energy, stops.x_start, stops.x_end,
                       stops.diverged)

    # --- the evaluator protocol ------------------------------------------------------------
    def gait_image(self, spec, genes, consts):
        """The GaitImage of a chromosome: the CPG step = the control period; with time_scale
        != 1 the decoded T and tau are multiplied by it, T kept >= 4 h and tau in
        [max(0.1 T, 2 h), 0.5 T] (h/tau <= 0.5: the RK4 step stays accurate). The image is
        what the board runs, so its numbers, not the genome's, are the gait."""
        image = gait_build.build_gait_image(spec, genes, consts, self.manifest,
                                            step_us=self.control_period_us)[0]
        return gait_build.scale_time_constants(image, self.time_scale)

    def image_for(self, spec, genes, consts) -> bytes:
        return self.gait_image(spec, genes, consts).to_bytes()

    def images_for(self, batch) -> list[bytes]:
        return [self.image_for(batch.spec, batch.genes[k], batch.consts)
                for k in range(len(batch))]

    def fitness_of(self, ep: Episode) -> np.ndarray:
        f = ep.distance_m - self.energy_weight * ep.energy
        if self.fall_penalty:
            f = f - self.fall_penalty * self.body.size_m * ep.fell
        return np.where(np.isfinite(f), f, np.nan)

    def evaluate_images(self, images: list[bytes], trial_seed: int, trials: int):
        """Per-trial results of images: (fitness, distance_m, fell), each (trials, len); with
        several terrains (trials x terrains, len), the same trials on each terrain in turn."""
        if len(self.terrains) > 1:
            parts = [self.on_terrain(t)._evaluate_one_terrain(images, trial_seed, trials)
                     for t in self.terrains]
            return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))
        return self._evaluate_one_terrain(images, trial_seed, trials)

    def _evaluate_one_terrain(self, images: list[bytes], trial_seed: int, trials: int):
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


__all__ = ["Episode", "MODELS", "Perturbation", "PopulationEvaluator", "THESIS_STEPS", "Trials"]
