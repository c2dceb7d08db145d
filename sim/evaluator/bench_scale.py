"""`nervo bench eval BODY --scaling`: how evaluation throughput grows with the population and
with worker processes (docs/episode_kernel.md "How the cost grows").

Each row evaluates one generation's worth of work the way evolution does, chromosomes in, fitness
out (the gait images built from the genes, the episodes in the C kernel, the trials' aggregate):

- in this process, the evaluator's batch on `threads` threads, at population 100, 1,000 and
  10,000 (random generation-0 chromosomes of the preset's tree height);
- through the Ray executor (nervo.host.cognitive.executors.RayExecutor) on a local Ray instance
  of 1 and 2 worker processes (actors), the population split into 2 chunks a worker, each
  worker's evaluator on threads / workers threads; the first generation (the actors' start and
  model builds) is timed apart from the second.

Rows give wall seconds, individuals and simulated steps per second. A benchmark, not a test.
"""
from __future__ import annotations

import time

import numpy as np

from nervo.host.cognitive import genome
from nervo.host.cognitive.evolution import Batch
from nervo.host.cognitive.executors import RayExecutor, SerialExecutor


def _evaluator(body: str, steps: int, nthread: int, trials: int):
    from nervo.host.bodies.manifest import is_servo_body
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator
    from nervo.sim.evaluator.bench_eval import servo_evaluator

    if is_servo_body(body):
        ev, nstep, ticks = servo_evaluator(body, steps, nthread)
        return ev, ticks * nstep, trials
    return PopulationEvaluator(body, steps=steps, nthread=nthread), steps, 1


def _batch(ev, population: int, height: int, seed: int, trials: int) -> Batch:
    spec = genome.spec_for_body(ev.manifest, height)
    rng = np.random.Generator(np.random.PCG64(seed))
    consts = genome.random_constants(rng)
    genes = genome.random_population(spec, population, rng)
    return Batch(genes, np.arange(population), spec, consts, trials=trials, generation=0,
                 trial_seed=seed)


def _time(executor, batch) -> tuple[float, np.ndarray]:
    t = time.perf_counter()
    f = executor.evaluate(batch)
    return time.perf_counter() - t, f


def scaling(body: str, populations=(100, 1000, 10_000), steps: int = 500, threads: int = 2,
            height: int = 10, seed: int = 1, trials: int = 3, ray_workers=(1, 2),
            ray_population: int = 1000) -> dict:
    rows = []
    ev, nsteps, k = _evaluator(body, steps, threads, trials)
    serial = SerialExecutor()
    serial.start(ev)
    _time(serial, _batch(ev, 2, height, seed, k))      # build the model, warm up
    for p in populations:
        wall, _ = _time(serial, _batch(ev, p, height, seed, k))
        rows.append({"executor": "in-process", "workers": 1, "threads": threads,
                     "population": p, "wall_s": round(wall, 6),
                     "individuals_per_s": round(p / wall, 1),
                     "max_steps_per_s": round(p * k * nsteps / wall, 1)})
    serial.close()
    for w in ray_workers:
        ev_w, _, _ = _evaluator(body, steps, max(1, threads // w), trials)
        ex = RayExecutor(chunks=2 * w, actors=w, num_cpus=w, include_dashboard=False,
                         log_to_driver=False)
        batch = _batch(ev_w, ray_population, height, seed, k)
        try:
            ex.start(ev_w)
            first, _ = _time(ex, batch)
            wall, _ = _time(ex, batch)
        finally:
            ex.close()
        rows.append({"executor": "ray", "workers": w, "threads": max(1, threads // w),
                     "population": ray_population, "first_generation_s": round(first, 3),
                     "wall_s": round(wall, 6),
                     "individuals_per_s": round(ray_population / wall, 1),
                     "max_steps_per_s": round(ray_population * k * nsteps / wall, 1)})
    return {"body": body, "steps": nsteps, "trials": k, "height": height, "rows": rows,
            "note": "max_steps_per_s counts every simulation's full episode; fallen ones stop "
                    "early, so the steps really simulated are fewer"}
