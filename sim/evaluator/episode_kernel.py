"""The evaluators' episode loop in C: nervo._nvepisode (sim/kernel/nv_episode.c).

PopulationEvaluator.run_images (sim/evaluator/batch_eval.py) hands its simulations here, through
its sensor model (run_thesis for the thesis model, sim/evaluator/thesis_model.py; run_servo for the
onboard model, sim/evaluator/onboard_model.py), unless it is asked for a per-step callback (record,
trace), which only its Python loop serves.
Python sets a run up once: the controllers from the gait images, the sensor indices, the firmware's
constants, the trials' parameters; then the kernel runs the episodes in chunks of CHUNK_TICKS
control ticks (one mjb_apply each: every thread of the batch runs whole stretches of its
simulations' episodes, sensors -> terminals -> feeds (in register form, FEED_LOOP) ->
nv_ctrl_tick_feed -> actuators -> mj_step -> stops and fitness terms, without coming back to
Python) and writes the results into numpy arrays.

The Python loop stays as the reference: the kernel does its operations in its order, and
tests/sim/test_episode_kernel.py checks every distance, fall, step count and energy bit for bit
against it, alone and in batches, on 1 and 2 threads.

Threads: the kernel's own mjBatch (mjb_makeBatch, not persistent: one mjData per thread, so
memory does not grow with the population) and mjb_apply, rather than a C mjcb_control inside
mujoco.batch's steps (a global callback, told nothing of which simulation it serves) or a
second thread pool of ours over mjData (the batch already has one, with per-simulation model
fields for the randomized trials and MuJoCo's errors caught per simulation).
"""
from __future__ import annotations

import math
import time

import numpy as np

from nervo.sim.evaluator.episode import Episode
from nervo.host.bodies.servo_manifest import SERVO_REGISTERS
from nervo.sim.world.onboard_terminals import DEG16_RAD
from nervo.sim.world.terminals import ThesisTerminals

CHUNK_TICKS = 1000   # ticks per kernel call: a progress point, a chance to stop
# How the kernel runs the feed programs: "register", their register form (sim/kernel/nv_regform.c,
# docs/vm.md), or "stack", the firmware's nv_vm_run. The same bits; `nervo bench eval --feed`.
FEED_LOOPS = ("register", "stack")
FEED_LOOP = "register"
last_register_sims = 0   # of the last run: how many simulations ran their feeds in register form

try:
    from nervo import _nvepisode
except ImportError:        # built without mujoco or numpy at hand (setup.py)
    _nvepisode = None


def available() -> bool:
    """True if nervo._nvepisode was built (setup.py builds it with the mujoco wheel)."""
    return _nvepisode is not None


class KernelBatch:
    """nsim simulations of a copy of model in the kernel, with mujoco.batch.Batch's expand()
    and set_const() (so that the models' apply_trials serve both)."""

    def __init__(self, model, nsim: int, nthread: int):
        self.model = model
        self.nsim = int(nsim)
        self.kernel = _nvepisode.Kernel(model._address, self.nsim, int(nthread))
        self._expanded: dict = {}

    def expand(self, name: str) -> np.ndarray:
        if name not in self._expanded:
            view, _size, _elem = self.kernel.expand(name)
            template = np.asarray(getattr(self.model, name))
            self._expanded[name] = np.frombuffer(view, dtype=template.dtype).reshape(
                self.nsim, *template.shape)
        return self._expanded[name]

    def expanded(self, name: str):
        """The per-simulation values of a field expand() made, or None (as Batch.expanded)."""
        return self._expanded.get(name)

    def set_const(self) -> None:
        self.kernel.set_const()


def _outputs(n: int) -> dict:
    return {"x_start": np.zeros(n), "x_end": np.zeros(n), "energy": np.zeros(n),
            "steps": np.zeros(n, dtype=np.int64), "fell": np.zeros(n, dtype=np.uint8),
            "diverged": np.zeros(n, dtype=np.uint8), "active": np.zeros(n, dtype=np.uint8),
            "profile_ns": np.zeros(3, dtype=np.int64)}


def _run(kb: KernelBatch, images, cfg: dict, nticks: int, profile: dict | None,
         progress=None) -> None:
    cfg["profile"] = int(profile is not None)
    if FEED_LOOP not in FEED_LOOPS:
        raise ValueError(f"episode_kernel.FEED_LOOP is {FEED_LOOP!r}; one of {FEED_LOOPS}")
    cfg["regform"] = int(FEED_LOOP == "register")
    t0 = time.perf_counter()
    global last_register_sims
    last_register_sims = kb.kernel.start(list(images), cfg)
    done = 0
    while done < nticks:
        done = min(nticks, done + CHUNK_TICKS)
        left = kb.kernel.run(done)
        if progress is not None:
            progress(done, nticks, left)
        if left == 0:
            break
    if profile is not None:
        # the threads' time in each part, summed over the simulations, shares out the wall
        # time of the run (as the Python loop's LoopTimes measure wall time)
        ns = cfg["profile_ns"].astype(np.float64)
        wall = time.perf_counter() - t0
        busy = float(ns.sum())
        for key, v in zip(("sense", "tick", "physics"), ns):
            profile[key] = profile.get(key, 0.0) + (wall * float(v) / busy if busy else 0.0)


# --- thesis bodies (sim/evaluator/thesis_model.py) -------------------------------------------------
def thesis_cfg(lazy, n: int, steps: int, offsets, stop_on_fall: bool, energy: bool,
               start_qvel=None) -> dict:
    """The kernel's description of a thesis-model run (the evaluator's lazy setup)."""
    body, terms, fall = lazy["body"], lazy["terminals"], lazy["fall"]
    assert isinstance(terms, ThesisTerminals)
    man = body.manifest
    q, b = terms.n_feet, terms.n_bodies
    kind = [0] * (6 * q) + [1] * q + [2] * b + [0] * (b + 6)
    a = list(terms._pos) + list(terms._vel) + list(terms._contact) + list(terms._qw) + \
        list(terms._angvel) + list(terms._cog)
    bb = [0] * (7 * q) + list(terms._qy) + [0] * (b + 6)
    cfg = _outputs(n)
    cfg.update(
        mode=0, nj=man.n_joints, nt=terms.n, nstep=1, nticks=int(steps),
        stop_on_fall=int(stop_on_fall), use_energy=int(energy),
        cog_x=int(body.sensor_adr["cog.pos"][0]), touch=[int(t) for t in fall._touch],
        tilt=-1, tilt_cos_max=0.0, term_kind=kind, term_a=[int(v) for v in a],
        term_b=[int(v) for v in bb], jq_adr=[int(v) for v in body.joint_qpos_adr],
        jlo=[float(v) for v in man.joint_lo_rad], jhi=[float(v) for v in man.joint_hi_rad],
        offsets=None if offsets is None else np.ascontiguousarray(
            np.asarray(offsets, dtype=np.float64).reshape(n, man.n_joints)),
        start_qvel=None if start_qvel is None else np.ascontiguousarray(
            np.asarray(start_qvel, dtype=np.float64).reshape(n, man.n_joints)),
        jd_adr=[int(v) for v in body.joint_dof_adr])
    return cfg


def run_thesis(ev, images, trials, trial_of, steps: int, profile: dict | None = None,
               progress=None):
    """PopulationEvaluator.run_images of a thesis body without record: the same Episode, from
    the kernel.
    trials, trial_of: its perturbed trials (masses and friction into the kernel's per-
    simulation fields, start-pose offsets and velocities into the start), or None."""
    lazy = ev._setup()
    n = len(images)
    nj = lazy["body"].manifest.n_joints
    kb = _kernel_batch(lazy, ev.nthread, n)
    ev.apply_trials(kb, trials, trial_of)
    if trials is None:
        offsets, qvel = np.zeros((n, nj)), None     # the start pose, clipped and held
    else:
        offsets, qvel = trials.joint_rad[trial_of], trials.joint_velocity_rad_s[trial_of]
    cfg = thesis_cfg(lazy, n, steps, offsets, ev.stop_on_fall, bool(ev.energy_weight), qvel)
    _run(kb, images, cfg, int(steps), profile, progress)
    x0, x1 = cfg["x_start"], cfg["x_end"]
    return Episode(x1 - x0, cfg["fell"].astype(bool), cfg["steps"], cfg["energy"], x0, x1,
                   cfg["diverged"].astype(bool))


# --- servo bodies (sim/evaluator/onboard_model.py) --------------------------------------------------
def servo_cfg(ev, lazy, n: int, params, trial_of, init_q16, refused, ticks: int) -> dict:
    """The kernel's description of an onboard-model run."""
    body, t, fall = lazy["body"], lazy["terminals"], lazy["fall"]
    man = body.manifest
    nj = man.n_joints
    ints = lambda a: [int(v) for v in np.asarray(a).reshape(-1)]      # noqa: E731
    flts = lambda a: [float(v) for v in np.asarray(a, dtype=np.float64).reshape(-1)]  # noqa
    cfg = _outputs(n)
    cfg.update(
        mode=1, nj=nj, nt=t.n, nstep=int(lazy["nstep"]), nticks=int(ticks),
        stop_on_fall=int(ev.stop_on_fall),
        use_energy=int(bool(ev.energy_weight)), cog_x=int(body.sensor_adr["cog.pos"][0]),
        touch=ints(fall._touch),
        tilt=int(fall._q[0]) if fall._cos_max is not None else -1,
        tilt_cos_max=float(fall._cos_max) if fall._cos_max is not None else 0.0,
        q_adr=ints(t._q), qd_adr=ints(t._qd), f_adr=ints(t._f),
        direction=flts(t.direction), zero=flts(t.zero_ticks), ticks_per_rad=flts(t.ticks_per_rad),
        vel_unit=flts(t.vel_unit_rad_s), load_unit=flts(t.load_unit_nm), back_emf=flts(t.back_emf),
        tick_min=ints(t.tick_min), tick_max=ints(t.tick_max), vel_limit=ints(t.vel_limit),
        load_limit=ints(t.load_limit), goal_min=ints(t.min_ticks), goal_max=ints(t.max_ticks),
        lo_q16=ints(lazy["lo_q16"]), hi_q16=ints(lazy["hi_q16"]),
        step_soft_q16=[int(lazy["step_q16"]), int(lazy["soft_step_q16"])],
        servo_model=[SERVO_REGISTERS[s.model].number for s in man.servos],
        trial_seed=int(params.trial_seed) & 0xFFFFFFFFFFFFFFFF,
        loads=int(t.load), imu=int(t.has_imu),
        imu_quat=int(t._quat[0]) if t.has_imu else 0,
        imu_gyro=int(t._gyro[0]) if t.has_imu else 0,
        deg16_rad=float(DEG16_RAD), dt_tick=float(lazy["control_period_us"] * 1e-6),
        angle_std=float(params.angle_noise_std), vel_std=float(params.velocity_noise_std),
        trial=np.ascontiguousarray(trial_of, dtype=np.int64),
        latency=np.ascontiguousarray(params.latency_ticks[trial_of], dtype=np.int64),
        half_play=np.ascontiguousarray(0.5 * params.backlash_rad[trial_of], dtype=np.float64),
        init_q16=np.ascontiguousarray(init_q16, dtype=np.int64),
        refused=np.ascontiguousarray(refused, dtype=np.uint8))
    return cfg


def run_servo(ev, images, params, trial_of, init_q16, refused, ticks: int,
              profile: dict | None = None, progress=None):
    """PopulationEvaluator.run_images of a servo body without record or trace: the same
    Episode, from the kernel."""
    lazy = ev._setup()
    n = len(images)
    kb = _kernel_batch(lazy, ev.nthread, n)
    ev.apply_params(kb, params, trial_of)
    cfg = servo_cfg(ev, lazy, n, params, trial_of, init_q16, refused, ticks)
    _run(kb, images, cfg, int(ticks), profile, progress)
    x0, x1 = cfg["x_start"], cfg["x_end"]
    dist = np.where(refused, math.nan, x1 - x0)
    return Episode(dist, cfg["fell"].astype(bool), cfg["steps"], cfg["energy"], x0, x1,
                   cfg["diverged"].astype(bool))


def _kernel_batch(lazy, nthread: int, nsim: int) -> KernelBatch:
    """A KernelBatch of nsim simulations, cached by size beside the evaluator's Batches."""
    cache = lazy.setdefault("kernels", {})
    key = (nsim, int(nthread))
    if key not in cache:
        if len(cache) >= 4:
            cache.clear()
        cache[key] = KernelBatch(lazy["body"].model, nsim, nthread)
    return cache[key]


__all__ = ["CHUNK_TICKS", "KernelBatch", "available", "run_servo", "run_thesis"]
