"""`nervo bench eval BODY`: closed-loop population evaluation vs open-loop mujoco.rollout
(docs/results.md).

    nervo bench eval humanoid --json
    {"eval_steps_per_s": ..., "rollout_steps_per_s": ..., "ratio": ...}

In one process, on the same threads (--threads, default 2):
1. closed loop: P random individuals (generation-0 genes of the preset's tree height) through
   sim/evaluator/batch_eval.py, N steps each or until they fall, the C core ticking every step;
2. open loop: mujoco.rollout of the same model from the same start state, P simulations x N
   steps, the controls held at the start pose (rollout computes no controller at all).

A step here is one simulation advanced by one physics step (1 ms; servo bodies 2 ms); steps per
second count all simulations. The closed loop counts the steps its simulations really took (fallen
ones stop), so both rates are per simulated step. ratio = eval / rollout: 1.0 would mean the
controller, the terminals and the Python step loop cost nothing beside the physics. The breakdown
(seconds in the controller tick, in physics, in terminals and fall checks) says what limits it. On
shared cores wall time depends on the other jobs, so the CPU time of this process per step is
reported too (cpu_ratio), and --no-fall keeps every simulation running, which separates the
per-step cost from the smaller batches left after falls. --repeat R runs both R times, alternating,
and keeps the fastest of each: a burst of another job then spoils one round, not the figure. The
timed runs do not time their parts (as in evolution); the breakdown comes from one more closed
loop that does (`us_per_step`; its clocks add their own cost, its total is `total_timed`), and
`tick_ns_per_op` is its tick's thread time per feed-program instruction (a servo body ticks
once every board period of several physics steps). `--feed stack` runs the
feed programs on the firmware's stack machine instead of the kernel's register form (docs/vm.md).

Servo bodies (sim/evaluator/servo_eval.py) are served too, with their randomized trials: P
individuals x
--trials K randomized trials, a control tick every board period (10 ms) over 2 ms physics
steps; --steps counts physics steps, and the rollout runs the same model, P x K simulations,
the same steps. By default the evaluators' C episode kernel runs the closed loop
(sim/evaluator/episode_kernel.py); --python runs their Python loops, the reference, for comparison.
"""
from __future__ import annotations

import time

import numpy as np
from nervo.host.bodies.manifest import load_manifest
from nervo.host.cognitive import genome
from nervo.host.gait import gait_build
from nervo.sim.evaluator import episode_kernel
from nervo.sim.evaluator.servo_eval import ServoPopulationEvaluator, is_servo_body


def random_images(body_name: str, population: int, height: int, seed: int):
    man = load_manifest(body_name)
    spec = genome.spec_for_body(man, height)
    rng = np.random.Generator(np.random.PCG64(seed))
    consts = genome.random_constants(rng)
    pop = genome.random_population(spec, population, rng)
    images, ops = [], []
    for g in pop:
        img, sizes = gait_build.build_gait_image(spec, g, consts, man)
        images.append(img.to_bytes())
        ops.append(sum(s.ops for s in sizes))
    return images, float(np.mean(ops))


def _cpu_s() -> float:
    """CPU seconds of this process, all threads (robust to other jobs on shared cores)."""
    return time.process_time()


def _closed_loop_thesis(body_name, population, steps, threads, height, seed, no_fall, kernel):
    """(run() -> (steps taken, profile), model, simulations, physics steps each)."""
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator

    images, ops = random_images(body_name, population, height, seed)
    ev = PopulationEvaluator(body_name, steps=steps, nthread=threads, stop_on_fall=not no_fall,
                             kernel=kernel)
    ev.run_images(images[:1], steps=1)  # build the model and warm up

    def run(profiled: bool):
        prof: dict | None = {} if profiled else None
        ep = ev.run_images(images, profile=prof)
        return int(ep.steps.sum()), int(ep.fell.sum()), prof or {}
    return run, ev.body, population, steps, ops, 1


def servo_evaluator(body_name, steps: int, threads: int, kernel: bool = True):
    """(evaluator, physics steps per tick, ticks) of a servo body whose trials last `steps`
    physics steps, rounded down to whole control ticks (at least one)."""
    probe = ServoPopulationEvaluator(body_name)
    nstep = int(probe._setup()["nstep"])
    ticks = max(1, steps // nstep)
    ev = ServoPopulationEvaluator(body_name, duration_s=ticks * probe.control_period_us * 1e-6,
                                  nthread=threads, kernel=kernel)
    return ev, nstep, ticks


def _closed_loop_servo(body_name, population, steps, threads, height, seed, trials, kernel):
    ev, nstep, ticks = servo_evaluator(body_name, steps, threads, kernel)
    spec = genome.spec_for_body(ev.manifest, height)
    rng = np.random.Generator(np.random.PCG64(seed))
    consts = genome.random_constants(rng)
    images, ops = [], []
    for g in genome.random_population(spec, population, rng):
        img, sizes = gait_build.build_gait_image(spec, g, consts, ev.manifest,
                                                 step_us=ev.control_period_us)
        images.append(gait_build.scale_time_constants(img, ev.time_scale).to_bytes())
        ops.append(sum(s.ops for s in sizes))
    ops = float(np.mean(ops))
    params = ev.draw_trials(seed, trials)
    sims = [img for _ in range(trials) for img in images]
    trial_of = np.repeat(np.arange(trials), population)
    ev.run_images(sims[:1], params, trial_of[:1])   # build the model and warm up

    def run(profiled: bool):
        prof: dict | None = {} if profiled else None
        ep = ev.run_images(sims, params, trial_of, profile=prof)
        return int(ep.ticks.sum()) * nstep, int(ep.fell.sum()), prof or {}
    return run, ev.body, len(sims), ticks * nstep, ops, nstep


def bench(body_name: str, population: int = 100, steps: int = 2000, threads: int = 2,
          height: int = 10, seed: int = 1, no_fall: bool = False, repeat: int = 1,
          trials: int = 3, kernel: bool = True) -> dict:
    import mujoco
    import mujoco.rollout

    servo = is_servo_body(body_name)
    if servo:
        loop = _closed_loop_servo(body_name, population, steps, threads, height, seed, trials,
                                  kernel)
    else:
        loop = _closed_loop_thesis(body_name, population, steps, threads, height, seed, no_fall,
                                   kernel)
    run, body, nsim, nsteps, ops, steps_per_tick = loop

    def closed_loop(profiled: bool = False):
        t, c = time.perf_counter(), _cpu_s()
        taken, fell, prof = run(profiled)
        return time.perf_counter() - t, _cpu_s() - c, taken, fell, prof

    m = body.model
    d0 = body.make_data()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d0, state0, spec)
    datas = [mujoco.MjData(m) for _ in range(threads)]
    ctrl = np.tile(m.key_ctrl[0], (nsim, 1, 1))
    chunk = max(1, min(nsteps, 4_000_000 // max(nsim * state0.size, 1)))

    def open_loop():
        init = np.tile(state0, (nsim, 1))
        done = 0
        t, c = time.perf_counter(), _cpu_s()
        with mujoco.rollout.Rollout(nthread=threads) as ro:
            while done < nsteps:
                n = min(chunk, nsteps - done)
                st, _ = ro.rollout(m, datas, init, ctrl, nstep=n)
                init = st[:, -1, :].copy()
                done += n
        return time.perf_counter() - t, _cpu_s() - c

    best_eval = best_roll = None
    for _ in range(max(1, int(repeat))):
        res = closed_loop()
        if best_eval is None or res[0] < best_eval[0]:
            best_eval = res
        res = open_loop()
        if best_roll is None or res[0] < best_roll[0]:
            best_roll = res
    eval_s, eval_cpu, eval_steps, fell, _ = best_eval
    # the parts of a step from one more run that times them: its clocks cost time of their own
    # (5 readings a step), so the ratio above comes from runs without them, as evolution runs
    prof_s, _, prof_steps, _, prof = closed_loop(profiled=True)
    roll_s, roll_cpu = best_roll
    roll_steps = nsim * nsteps

    eval_rate = eval_steps / eval_s
    roll_rate = roll_steps / roll_s
    per = 1e6 / eval_steps
    per_prof = 1e6 / max(prof_steps, 1)
    return {
        "eval_steps_per_s": round(eval_rate, 1),
        "rollout_steps_per_s": round(roll_rate, 1),
        "ratio": round(eval_rate / roll_rate, 4),
        "body": body.name, "population": population, "steps": nsteps, "threads": threads,
        "height": height, "eval_steps": eval_steps, "fell": fell,
        "simulations": nsim, "trials": trials if servo else 1,
        "loop": "python" if not kernel else "kernel",
        "timestep_s": float(m.opt.timestep),
        "mean_ops_per_controller": round(ops, 1), "no_fall": no_fall, "repeat": int(repeat),
        "cpu_us_per_step": {"eval": round(eval_cpu * per, 3),
                            "rollout": round(roll_cpu * 1e6 / roll_steps, 3)},
        "cpu_ratio": round((roll_cpu / roll_steps) / max(eval_cpu / eval_steps, 1e-12), 4),
        "us_per_step": {"tick": round(prof.get("tick", 0.0) * per_prof, 3),
                        "physics": round(prof.get("physics", 0.0) * per_prof, 3),
                        "sense": round(prof.get("sense", 0.0) * per_prof, 3),
                        "total_timed": round(prof_s * per_prof, 3),
                        "total": round(eval_s * per, 3),
                        "rollout": round(1e6 / roll_rate, 3)},
        "feed_loop": episode_kernel.FEED_LOOP if kernel else "stack",
        "tick_ns_per_op": round(prof.get("tick", 0.0) * per_prof * 1e3 * threads * steps_per_tick
                                / max(ops, 1e-9), 3),
    }
