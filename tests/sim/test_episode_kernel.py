"""The C episode kernel (sim/evaluator/episode_kernel.py, sim/kernel/) against the evaluators'
Python loops, the reference: every distance, fall, step count, energy and divergence bit for bit,
for both sensor models, on shipped and random gaits and on several terrains; a trial alone equals
the same trial inside a batch, on 1 and on 2 threads; the noise is the same in C and numpy."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nervo.host.cognitive import genome as gn
from nervo.sim.evaluator import episode_kernel
from nervo.sim.evaluator.batch_eval import PopulationEvaluator
from nervo.sim.evaluator.bench_eval import random_images
from nervo.sim.world.counter_rng import VELOCITY_LANE, trial_noise, unit_noise
from nervo.sim.evaluator.servo_eval import Randomization, ServoPopulationEvaluator

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"

pytestmark = pytest.mark.skipif(not episode_kernel.available(),
                                reason="nervo._nvepisode not built (setup.py needs mujoco)")


def _same(a, b, fields):
    for f in fields:
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        assert x.shape == y.shape, f
        if x.dtype.kind == "f":
            assert np.array_equal(x, y, equal_nan=True), f"{f}: {x} != {y}"
        else:
            assert np.array_equal(x, y), f"{f}: {x} != {y}"


THESIS_FIELDS = ("distance_m", "fell", "steps", "energy_rad", "x_start_m", "x_end_m")
SERVO_FIELDS = ("distance_m", "fell", "ticks", "energy_j", "diverged")


@pytest.mark.parametrize("body,terrain", [("luxo2", "flat"), ("humanoid", "rough"),
                                          ("cheetah", "ramp")])
def test_thesis_kernel_equals_python_loop(body, terrain):
    images, _ = random_images(body, 5, 10, seed=4)
    images.append((RESULTS / body / "best.gait").read_bytes())
    kw = dict(steps=400, energy_weight=1.0, nthread=2)
    ref = PopulationEvaluator(body, terrain, kernel=False, **kw)
    ker = PopulationEvaluator(body, terrain, **kw)
    # nominal, then 3 perturbed trials (start pose and velocities, masses, friction), each
    # image in a different trial
    drawn = ref.draw_trials(17, 3)
    trial_of = np.arange(len(images)) % 3
    for args in ((), (drawn, trial_of)):
        a, b = ref.run_images(images, *args), ker.run_images(images, *args)
        _same(a, b, THESIS_FIELDS)
    assert a.steps.sum() > 0
    # the kernel's Batch, reused for a nominal run after perturbed ones, is nominal again
    _same(ker.run_images(images), ref.run_images(images), THESIS_FIELDS)


def test_thesis_kernel_without_stop_on_fall():
    images, _ = random_images("humanoid", 4, 10, seed=9)
    kw = dict(steps=300, stop_on_fall=False)
    a = PopulationEvaluator("humanoid", kernel=False, **kw).run_images(images)
    b = PopulationEvaluator("humanoid", **kw).run_images(images)
    _same(a, b, THESIS_FIELDS)


def test_thesis_alone_equals_in_batch_on_1_and_2_threads():
    images, _ = random_images("luxo2", 6, 10, seed=5)
    one = PopulationEvaluator("luxo2", steps=300, nthread=1)
    two = PopulationEvaluator("luxo2", steps=300, nthread=2)
    batch1, batch2 = one.run_images(images), two.run_images(images)
    _same(batch1, batch2, THESIS_FIELDS)
    alone = two.run_images(images[3:4])
    assert alone.distance_m[0] == batch1.distance_m[3]
    assert alone.steps[0] == batch1.steps[3]


def _servo_images(ev, n, seed, height=6):
    spec = gn.spec_for_body(ev.manifest, height)
    rng = np.random.default_rng(seed)
    consts = gn.random_constants(rng)
    return [ev.image_for(spec, g, consts) for g in gn.random_population(spec, n, rng)]


@pytest.mark.parametrize("body,terrain,kw", [
    ("quadruped_xl330", "flat", {}),
    ("quadruped_xl330", "ramp", {"loads": True}),
    ("biped_xl330", "flat", {"imu": True}),
])
def test_servo_kernel_equals_python_loop(body, terrain, kw):
    opts = dict(duration_s=1.0, energy_weight=0.5, time_scale=0.1, nthread=2, **kw)
    ref = ServoPopulationEvaluator(body, terrain, kernel=False, **opts)
    ker = ServoPopulationEvaluator(body, terrain, **opts)
    images = _servo_images(ref, 4, 6)
    if not kw:      # the shipped gait reads the default terminal set
        images.append((RESULTS / body / "best.gait").read_bytes())
    trials = 3
    params = ref.draw_trials(77, trials)
    sims = [img for _ in range(trials) for img in images]
    trial_of = np.repeat(np.arange(trials), len(images))
    a, b = ref.run_images(sims, params, trial_of), ker.run_images(sims, params, trial_of)
    _same(a, b, SERVO_FIELDS)
    assert a.ticks.sum() > 0
    # nominal, as replays run
    nom = dict(opts, randomization=None)
    p0 = ServoPopulationEvaluator(body, terrain, kernel=False, **nom).draw_trials(0, 1)
    a = ServoPopulationEvaluator(body, terrain, kernel=False, **nom).run_images(
        images, p0, np.zeros(len(images), dtype=int))
    b = ServoPopulationEvaluator(body, terrain, **nom).run_images(
        images, p0, np.zeros(len(images), dtype=int))
    _same(a, b, SERVO_FIELDS)


def test_servo_kernel_refused_image_is_not_run():
    ev = ServoPopulationEvaluator("quadruped_xl330", duration_s=0.3, nthread=1)
    images = _servo_images(ev, 2, 3)
    bad = bytearray(images[0])
    bad[10] ^= 0xFF                       # breaks the CRC: the firmware refuses it
    params = ev.draw_trials(1, 1)
    ep = ev.run_images([bytes(bad), images[1]], params, [0, 0])
    ref = ServoPopulationEvaluator("quadruped_xl330", duration_s=0.3, nthread=1,
                                   kernel=False).run_images([bytes(bad), images[1]], params, [0, 0])
    _same(ep, ref, SERVO_FIELDS)
    assert np.isnan(ep.distance_m[0]) and ep.fell[0] and ep.ticks[0] == 0


def test_servo_trial_alone_equals_in_batch_on_1_and_2_threads():
    one = ServoPopulationEvaluator("quadruped_xl330", duration_s=1.0, nthread=1, time_scale=0.1)
    two = ServoPopulationEvaluator("quadruped_xl330", duration_s=1.0, nthread=2, time_scale=0.1)
    images = _servo_images(one, 3, 8)
    f1, d1, fell1 = one.evaluate_images(images, 123, 4)
    f2, d2, fell2 = two.evaluate_images(images, 123, 4)
    assert np.array_equal(d1, d2, equal_nan=True) and np.array_equal(fell1, fell2)
    # trial 2 of individual 1, alone: the same parameters, noise and result
    params = one.draw_trials(123, 4)
    alone = two.run_images([images[1]], params, [2])
    assert alone.distance_m[0] == d1[2, 1]


def test_chunked_run_equals_one_call(monkeypatch):
    images, _ = random_images("luxo2", 3, 10, seed=2)
    whole = PopulationEvaluator("luxo2", steps=250).run_images(images)
    monkeypatch.setattr(episode_kernel, "CHUNK_TICKS", 7)
    chunked = PopulationEvaluator("luxo2", steps=250).run_images(images)
    _same(whole, chunked, THESIS_FIELDS)


def test_noise_c_equals_numpy_and_is_unit():
    from nervo import _nvepisode

    a = trial_noise(20261212, 2, 40, 5, VELOCITY_LANE)
    for t in range(2):
        for k in range(0, 40, 7):
            for j in range(5):
                assert _nvepisode.noise(20261212, t, k, VELOCITY_LANE + j) == a[t, k, j]
    big = unit_noise(1, 0, np.arange(200_000), 3)
    assert abs(big.mean()) < 0.01 and abs(big.std() - 1.0) < 0.01
    assert np.abs(big).max() <= 2 * np.sqrt(3)


def test_randomized_trials_draw_counter_noise():
    ev = ServoPopulationEvaluator("quadruped_xl330", duration_s=0.2,
                                  randomization=Randomization())
    p = ev.draw_trials(5, 2)
    nj = ev.manifest.n_joints
    expect = trial_noise(5, 2, ev.ticks, nj, 0) * Randomization().angle_noise_ticks
    assert np.array_equal(p.angle_noise_ticks, expect)
    assert p.trial_seed == 5 and p.angle_noise_std == Randomization().angle_noise_ticks


@pytest.mark.parametrize("body", ["cheetah", "quadruped_xl330"])
def test_register_form_equals_the_stack_machine(monkeypatch, body):
    """The kernel's feeds in register form (sim/kernel/nv_regform.c) and on the firmware's stack
    machine give the same episodes, bit for bit, for random height-10 gaits."""
    if body == "cheetah":
        images, _ = random_images(body, 6, 10, seed=21)
        ev = PopulationEvaluator(body, steps=400, energy_weight=1.0)
        run, fields = (lambda: ev.run_images(images)), THESIS_FIELDS
    else:
        ev = ServoPopulationEvaluator(body, duration_s=1.0, randomization=Randomization())
        images = _servo_images(ev, 4, 21, height=10)
        params = ev.draw_trials(21, 2)
        sims = images + images
        trial_of = np.repeat(np.arange(2), len(images))
        run, fields = (lambda: ev.run_images(sims, params, trial_of)), SERVO_FIELDS
    monkeypatch.setattr(episode_kernel, "FEED_LOOP", "stack")
    stack = run()
    assert episode_kernel.last_register_sims == 0
    monkeypatch.setattr(episode_kernel, "FEED_LOOP", "register")
    register = run()
    assert episode_kernel.last_register_sims == len(images) * (1 if body == "cheetah" else 2)
    _same(stack, register, fields)
    assert np.asarray(getattr(register, fields[2])).sum() > 0


def test_feed_loop_must_be_known(monkeypatch):
    images, _ = random_images("luxo2", 1, 3, seed=1)
    monkeypatch.setattr(episode_kernel, "FEED_LOOP", "jit")
    with pytest.raises(ValueError, match="FEED_LOOP"):
        PopulationEvaluator("luxo2", steps=10).run_images(images)
