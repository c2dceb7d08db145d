"""The evolution engine: fitness rises on a toy problem, the same seed gives the same run, and a
run killed with SIGKILL at any instant resumes to the uninterrupted run's result."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nervo.host.cognitive import evolution, executors, genome, presets
from nervo.host import versions

from toy_evaluator import ToyEvaluator

SPEC = genome.GenomeSpec(2, 6, 4)
TESTS_DIR = str(Path(__file__).resolve().parents[1])


def small(preset, population=20):
    return preset.with_(population=population, height=SPEC.height)


@pytest.mark.parametrize("preset", [presets.THESIS, presets.DEFAULT], ids=["thesis", "default"])
def test_fitness_rises_on_the_toy_problem(preset):
    res = evolution.run_evolution(ToyEvaluator(SPEC), SPEC, small(preset, 30),
                                  generations=20, seed=3)
    means = [h["mean"] for h in res.history]
    assert len(means) == 20
    assert np.mean(means[-3:]) > np.mean(means[:3]) * 1.2
    assert res.best_fitness >= max(h["best"] for h in res.history) - 1e-12


def test_same_seed_same_run_and_another_seed_another():
    run = lambda seed: evolution.run_evolution(ToyEvaluator(SPEC), SPEC, small(presets.DEFAULT),
                                               generations=5, seed=seed)
    a, b, c = run(1), run(1), run(2)
    assert np.array_equal(a.population, b.population) and np.array_equal(a.fitness, b.fitness)
    assert np.array_equal(a.consts, b.consts)
    assert not np.array_equal(a.population, c.population)


def test_checkpoint_resume_and_log(tmp_path):
    ev, preset = ToyEvaluator(SPEC), small(presets.THESIS)
    ref = evolution.run_evolution(ev, SPEC, preset, generations=8, seed=7)
    seen = []
    evolution.run_evolution(ev, SPEC, preset, generations=5, seed=7, out_dir=tmp_path,
                            on_generation=seen.append)
    assert [e["generation"] for e in seen] == list(range(5))
    with pytest.raises(ValueError, match="--resume"):
        evolution.run_evolution(ev, SPEC, preset, generations=8, seed=7, out_dir=tmp_path)
    with pytest.raises(ValueError, match="seed"):
        evolution.run_evolution(ev, SPEC, preset, generations=8, seed=8, out_dir=tmp_path,
                                resume=True)
    res = evolution.run_evolution(ev, SPEC, preset, generations=8, seed=7, out_dir=tmp_path,
                                  resume=True)
    assert res.generation == 8
    assert np.array_equal(res.population, ref.population)
    assert np.array_equal(res.best_genes, ref.best_genes) and res.best_fitness == ref.best_fitness
    header, lines = evolution.read_log(tmp_path / "log.jsonl")
    assert header["versions"] == versions.versions()   # the run's versions, kept by the resume
    assert "resumed_with" not in header                 # the resume ran with the same ones
    assert [e["generation"] for e in lines] == list(range(8))
    for e in lines:
        assert set(e) >= {"generation", "best", "mean", "evaluations", "wall_s"}
    assert lines[-1]["evaluations"] == 8 * preset.population
    assert [e["best"] for e in lines] == [h["best"] for h in ref.history]


KILLED_RUN = """
import sys
sys.path.insert(0, {tests!r})   # tests/toy_evaluator.py
import toy_evaluator
from nervo.host import atomic
from nervo.host.cognitive import evolution, genome, presets
atomic.WRITE_PAUSE_S = 0.05   # widen the window inside a checkpoint write
spec = genome.GenomeSpec(2, 6, 4)
preset = presets.{preset}.with_(population=10, height=4)
ev = toy_evaluator.ToyEvaluator(spec, sleep_s=0.005)
evolution.run_evolution(ev, spec, preset, generations={gens}, seed=5, out_dir=sys.argv[1],
                        resume=True)
"""


@pytest.mark.parametrize("preset", ["THESIS", "DEFAULT"])
def test_sigkill_at_random_instants_then_resume_equals_uninterrupted(tmp_path, preset):
    gens = 10
    ref = evolution.run_evolution(ToyEvaluator(SPEC), SPEC,
                                  getattr(presets, preset).with_(population=10, height=4),
                                  generations=gens, seed=5)
    script = KILLED_RUN.format(preset=preset, gens=gens, tests=TESTS_DIR)
    rng = np.random.default_rng(0)
    kills, mid_write, finished = 0, 0, False
    for attempt in range(12):
        proc = subprocess.Popen([sys.executable, "-c", script, str(tmp_path)])
        t0 = time.monotonic()
        if attempt == 0 or attempt == 2:
            # kill inside a checkpoint write: wait for this process's temporary file
            while proc.poll() is None and not list(tmp_path.glob(f"*.tmp-{proc.pid}*")):
                time.sleep(0.002)
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
                mid_write += 1
        elif attempt < 5:
            deadline = t0 + rng.uniform(0.3, 1.0)
            while proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.005)
            if proc.poll() is None:
                proc.send_signal(signal.SIGKILL)
        rc = proc.wait(timeout=60)
        if rc == -signal.SIGKILL:
            kills += 1
            continue
        assert rc == 0
        finished = True
        break
    assert finished and kills >= 3 and mid_write >= 1
    meta, arrays = evolution.load_checkpoint(tmp_path)
    assert meta["generation"] == gens
    assert np.array_equal(arrays["population"], ref.population)
    assert np.array_equal(arrays["fitness"], ref.fitness)
    assert np.array_equal(arrays["best_genes"], ref.best_genes)
    assert meta["best_fitness"] == ref.best_fitness
    header, lines = evolution.read_log(tmp_path / "log.jsonl")
    assert header is not None and [e["generation"] for e in lines] == list(range(gens))
    assert not list(tmp_path.glob("*.tmp-*"))


def test_a_truncated_checkpoint_is_refused_with_a_message(tmp_path):
    (tmp_path / evolution.CHECKPOINT).write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(ValueError, match="not a readable Nervo checkpoint"):
        evolution.load_checkpoint(tmp_path)


def test_local_processes_give_the_serial_result():
    ev, preset = ToyEvaluator(SPEC, programs=False), small(presets.DEFAULT, 12)
    a = evolution.run_evolution(ev, SPEC, preset, generations=3, seed=4)
    b = evolution.run_evolution(ev, SPEC, preset, generations=3, seed=4,
                                executor=executors.ProcessExecutor(workers=2))
    assert np.array_equal(a.population, b.population) and np.array_equal(a.fitness, b.fitness)


def test_ray_executor_gives_the_serial_result(monkeypatch):
    pytest.importorskip("ray", reason="ray is optional: pip install 'nervo[ray]'")
    # the local Ray instance's workers unpickle a ToyEvaluator: tests/toy_evaluator.py
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(
        [TESTS_DIR] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    ev, preset = ToyEvaluator(SPEC, programs=False), small(presets.DEFAULT, 12)
    a = evolution.run_evolution(ev, SPEC, preset, generations=2, seed=4)
    ray_exec = executors.RayExecutor(None, num_cpus=1, include_dashboard=False)
    b = evolution.run_evolution(ev, SPEC, preset, generations=2, seed=4, executor=ray_exec)
    assert np.array_equal(a.population, b.population) and np.array_equal(a.fitness, b.fitness)


def test_the_evaluator_sees_trials_and_a_per_generation_seed():
    seen = []

    class Spy:
        def evaluate(self, batch):
            seen.append((batch.trials, batch.generation, batch.trial_seed, len(batch)))
            return np.zeros(len(batch))

    evolution.run_evolution(Spy(), SPEC, small(presets.DEFAULT, 6), generations=2, seed=1)
    assert [s[:2] for s in seen] == [(3, 0), (3, 1)] and seen[0][2] != seen[1][2]
    assert seen[0][3] == 6


def test_shared_evolution_options_run_and_resume(tmp_path):
    import argparse
    from types import SimpleNamespace

    from nervo.host.errors import NervoError
    from nervo.host.cognitive.evolve_options import add_evolution_arguments, run_from_args

    parser = argparse.ArgumentParser()
    add_evolution_arguments(parser)
    body = SimpleNamespace(n_neurons=2, n_terminals_gp=6)
    ev = ToyEvaluator(genome.GenomeSpec(2, 6, 10), samples=4)
    args = parser.parse_args(["--preset", "thesis", "--population", "6", "--generations", "2",
                              "--executor", "serial", "--out", str(tmp_path)])
    res = run_from_args(args, ev, body)
    assert res.generation == 2 and res.population.shape == (6, 2 * 1023 + 11)
    with pytest.raises(NervoError, match="--resume"):
        run_from_args(args, ev, body)
    args = parser.parse_args(["--preset", "thesis", "--population", "6", "--generations", "3",
                              "--executor", "serial", "--resume", str(tmp_path)])
    assert run_from_args(args, ev, body).generation == 3


def test_a_resume_with_other_versions_is_recorded_in_the_log_header(tmp_path, monkeypatch):
    ev = ToyEvaluator(SPEC)
    preset = presets.DEFAULT.with_(population=10, height=SPEC.height, trials=1)
    evolution.run_evolution(ev, SPEC, preset, generations=2, seed=3, out_dir=tmp_path)
    started = evolution.read_log(tmp_path / "log.jsonl")[0]["versions"]
    other = dict(started, mujoco="0.0-other")
    monkeypatch.setattr(evolution, "run_versions", lambda: other)
    evolution.run_evolution(ev, SPEC, preset, generations=3, seed=3, out_dir=tmp_path,
                            resume=True)
    header, lines = evolution.read_log(tmp_path / "log.jsonl")
    assert header["versions"] == started and header["resumed_with"] == [other]
    assert [e["generation"] for e in lines] == [0, 1, 2]
    meta, _ = evolution.load_checkpoint(tmp_path)
    assert meta["versions"] == started and meta["resumed_with"] == [other]
