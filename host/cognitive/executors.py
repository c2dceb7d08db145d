"""Where evaluations run: in this process, in local worker processes, or on a Ray cluster.

The evolution engine hands an executor one Batch per generation; the executor splits it into
chunks, calls the evaluator on each chunk somewhere, and returns the fitnesses in batch order.
The evaluator is sent to each worker once (at start), not with every chunk.

An evaluator is any picklable object with `evaluate(batch) -> array of len(batch)` (or a
picklable callable `evaluator(batch)`), see nervo.host.cognitive.evolution.Batch.
"""
from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np


def call_evaluator(evaluator: Any, batch) -> np.ndarray:
    fn = getattr(evaluator, "evaluate", evaluator)
    out = np.asarray(fn(batch), dtype=np.float64).reshape(-1)
    if out.size != len(batch):
        raise ValueError(f"evaluator returned {out.size} fitnesses for a batch of {len(batch)}")
    return out


def available_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class SerialExecutor:
    """Evaluate in the calling process (workers = 1, tests, debugging)."""

    def start(self, evaluator: Any) -> None:
        self._evaluator = evaluator

    def evaluate(self, batch) -> np.ndarray:
        return call_evaluator(self._evaluator, batch)

    def close(self) -> None:
        self._evaluator = None


_worker_evaluator: Any = None


def _worker_init(evaluator: Any) -> None:
    global _worker_evaluator
    _worker_evaluator = evaluator


def _worker_eval(batch) -> np.ndarray:
    return call_evaluator(_worker_evaluator, batch)


class ProcessExecutor:
    """A pool of local worker processes (spawned, so no state leaks from the parent)."""

    def __init__(self, workers: int | None = None, chunks_per_worker: int = 2):
        self.workers = workers or available_cpus()
        self.chunks_per_worker = chunks_per_worker
        self._pool: ProcessPoolExecutor | None = None

    def start(self, evaluator: Any) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx,
                                         initializer=_worker_init, initargs=(evaluator,))

    def evaluate(self, batch) -> np.ndarray:
        if self._pool is None:
            raise RuntimeError("ProcessExecutor.start(evaluator) was not called")
        parts = batch.split(self.workers * self.chunks_per_worker)
        results = list(self._pool.map(_worker_eval, parts))
        return np.concatenate(results) if results else np.empty(0)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class RayExecutor:
    """Chunks on Ray actors, one actor per CPU of the cluster. `address` is a cluster's ("auto",
    "ray://host:10001") or None for a local instance started here. Needs the optional extra:
    pip install 'nervo[ray]'.

    Each actor holds the evaluator for the whole run, so what the evaluator builds lazily (the
    MuJoCo model, its batches, the kernel) is built once per actor. Plain Ray tasks would get a
    fresh copy of the evaluator from the object store for every chunk and rebuild all of it:
    that measured 7 times slower than one process (docs/episode_kernel.md)."""

    def __init__(self, address: str | None = None, chunks: int | None = None,
                 actors: int | None = None, **init_kwargs):
        try:
            import ray  # noqa: F401
        except ImportError as exc:
            raise RuntimeError("the Ray executor needs ray: pip install 'nervo[ray]'") from exc
        self.address = address
        self.chunks = chunks
        self.actors = actors
        self.init_kwargs = init_kwargs
        self._started_ray = False
        self._actors: list = []

    def start(self, evaluator: Any) -> None:
        import ray

        if not ray.is_initialized():
            ray.init(address=self.address, **self.init_kwargs)
            self._started_ray = True
        n = self.actors or max(1, int(ray.cluster_resources().get("CPU", 1)))
        actor = ray.remote(num_cpus=1)(_RayWorker)
        evaluator_ref = ray.put(evaluator)
        self._actors = [actor.remote(evaluator_ref) for _ in range(n)]
        if self.chunks is None:
            self.chunks = 2 * n

    def evaluate(self, batch) -> np.ndarray:
        import ray

        if not self._actors:
            raise RuntimeError("RayExecutor.start(evaluator) was not called")
        parts = batch.split(self.chunks)
        refs = [self._actors[i % len(self._actors)].evaluate.remote(part)
                for i, part in enumerate(parts)]
        results = ray.get(refs)
        return np.concatenate(results) if results else np.empty(0)

    def close(self) -> None:
        import ray

        for a in self._actors:
            ray.kill(a)
        self._actors = []
        if self._started_ray and ray.is_initialized():
            ray.shutdown()
        self._started_ray = False


class _RayWorker:
    """A Ray actor's state: the evaluator, kept between chunks and generations."""

    def __init__(self, evaluator: Any):
        self.evaluator = evaluator

    def evaluate(self, batch) -> np.ndarray:
        return call_evaluator(self.evaluator, batch)


def make_executor(kind: str = "local", *, workers: int | None = None,
                  address: str | None = None):
    """"local" (processes; workers=1 runs in this process), "serial", or "ray"."""
    if kind == "serial" or (kind == "local" and workers == 1):
        return SerialExecutor()
    if kind == "local":
        return ProcessExecutor(workers)
    if kind == "ray":
        return RayExecutor(address)
    raise ValueError(f"unknown executor {kind!r}: use local, serial or ray")
