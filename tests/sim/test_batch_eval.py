"""sim/evaluator/batch_eval.py: the population evaluator.

The central property: an individual's fitness does not depend on who else is in the batch
(bit-exact), and equals a plain one-MjData loop with mj_step.
"""
import pickle

import mujoco
import numpy as np
import pytest

from nervo import _nvcore
from nervo.host.cognitive import evolution, genome
from nervo.host.fixed import ONE
from nervo.host.bodies.manifest import load_manifest
from nervo.sim.evaluator.batch_eval import PopulationEvaluator


def _batch(body, n, height=4, seed=3, trials=1):
    man = load_manifest(body)
    spec = genome.spec_for_body(man, height)
    rng = np.random.Generator(np.random.PCG64(seed))
    consts = genome.random_constants(rng)
    pop = genome.random_population(spec, n, rng)
    return evolution.Batch(pop, np.arange(n), spec, consts, trials, 0, 12345)


def _reference_distance(ev, image: bytes, steps: int):
    """One MjData, mj_step then mj_forward (sensors of the new state): the loop Batch mirrors."""
    body = ev.body
    m = body.model
    d = body.make_data()
    terms, fall = ev._setup()["terminals"], ev._setup()["fall"]
    ctrl = _nvcore.CtrlBatch([image], expect_body=body.manifest)
    adr = body.sensor_adr["cog.pos"][0]
    x0 = d.sensordata[adr]
    for k in range(steps):
        if fall.fell(d.sensordata):
            return d.sensordata[adr] - x0, True, k
        d.ctrl[:] = ctrl.tick(terms.q16(d.sensordata[None, :]))[0] / ONE
        mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)
    return d.sensordata[adr] - x0, bool(fall.fell(d.sensordata)), steps


@pytest.mark.parametrize("body", ["luxo", "frog"])
def test_batch_equals_alone_bit_exact(body):
    batch = _batch(body, 6)
    ev = PopulationEvaluator(body, steps=400, nthread=2)
    together = ev.evaluate(batch)
    ep = ev.run_images(ev.images_for(batch))
    # a batch where individuals stop at different steps exercises the active mask
    assert len(set(ep.steps.tolist())) > 1
    alone = np.array([ev.evaluate(evolution.Batch(batch.genes[k:k + 1], batch.indices[k:k + 1],
                                                  batch.spec, batch.consts, 1, 0, 12345))[0]
                      for k in range(len(batch))])
    assert np.array_equal(together, alone)          # bit for bit, not approximately
    # reversed order and one thread: the same again
    rev = evolution.Batch(batch.genes[::-1].copy(), batch.indices[::-1].copy(), batch.spec,
                          batch.consts, 1, 0, 12345)
    one = PopulationEvaluator(body, steps=400, nthread=1)
    assert np.array_equal(one.evaluate(rev)[::-1], together)


def test_matches_plain_mjdata_loop():
    batch = _batch("luxo", 3, seed=5)
    ev = PopulationEvaluator("luxo", steps=300, nthread=2)
    images = ev.images_for(batch)
    ep = ev.run_images(images)
    for k, img in enumerate(images):
        dist, fell, steps = _reference_distance(ev, img, 300)
        assert ep.distance_m[k] == dist
        assert bool(ep.fell[k]) == fell
        assert ep.steps[k] == steps


def test_fall_stops_and_distance_is_at_the_fall():
    # random frogs fold up within a fraction of a second (the neutral signal bends every joint
    # to mid-range): their evaluation must stop early, with the distance frozen at the fall
    batch = _batch("frog", 8, seed=1)
    ev = PopulationEvaluator("frog", steps=1500, nthread=2)
    ep = ev.run_images(ev.images_for(batch))
    assert ep.fell.any()
    assert (ep.steps[ep.fell] < 1500).all()
    assert (ep.steps[~ep.fell] == 1500).all()
    assert np.allclose(ep.distance_m, ep.x_end_m - ep.x_start_m)


def test_trials_average_and_pickle():
    batch = _batch("luxo2", 3, trials=2)
    ev = PopulationEvaluator("luxo2", steps=200, nthread=2)
    f = ev.evaluate(batch)
    # trials are perturbed the same way for every individual: rebuild them one by one
    drawn = ev.draw_trials(batch.trial_seed, 2)
    images = ev.images_for(batch)
    per_trial = [ev.run_images(images, drawn, [t] * 3).distance_m for t in range(2)]
    assert np.array_equal(f, np.mean(per_trial, axis=0))
    assert not np.array_equal(per_trial[0], per_trial[1])
    clone = pickle.loads(pickle.dumps(ev))          # the Batch is rebuilt lazily
    assert clone._lazy is None
    assert np.array_equal(clone.evaluate(batch), f)
    # the worst trial instead of the mean: the per-trial minimum, fitness and distance alike
    worst = PopulationEvaluator("luxo2", steps=200, nthread=2, aggregate="worst")
    fw, _, dw = worst.evaluate_info(batch)
    assert np.array_equal(fw, np.min(per_trial, axis=0)) and np.array_equal(dw, fw)
    assert (fw <= f).all() and (fw < f).any()


def test_fall_penalty_and_energy_change_only_what_they_say():
    batch = _batch("frog", 4, seed=1)
    plain = PopulationEvaluator("frog", steps=300)
    pen = PopulationEvaluator("frog", steps=300, fall_penalty=1.0)
    f0, fell, dist = plain.evaluate_info(batch)
    f1 = pen.evaluate(batch)
    assert np.array_equal(f0, dist)
    assert np.allclose(f1, f0 - plain.body.size_m * fell)
    en = PopulationEvaluator("frog", steps=300, energy_weight=0.1).evaluate(batch)
    assert (en <= f0).all() and (en < f0).any()


def test_bad_options():
    with pytest.raises(ValueError, match="steps"):
        PopulationEvaluator("luxo2", steps=0)
    with pytest.raises(ValueError, match="nthread"):
        PopulationEvaluator("luxo2", nthread=0)
    with pytest.raises(ValueError, match="aggregate must be one of 'mean', 'worst'"):
        PopulationEvaluator("luxo2", aggregate="median")


def test_a_diverged_simulation_counts_as_a_fall_at_its_last_good_state():
    """Regression: mujoco.batch silently resets a simulation whose state blows up to the
    default pose; luxo2 never falls, so the reset pose used to be scored as its distance."""
    batch = _batch("luxo2", 3)
    ev = PopulationEvaluator("luxo2", steps=300, nthread=1)
    images = ev.images_for(batch)
    clean = ev.run_images(images)
    assert not clean.fell.any()
    qvel = ev._batch(3).bind("qvel")   # the evaluator's cached Batch for 3 simulations

    def blow_up(k, qpos, active):
        if k == 100:
            # a velocity the fall rule does not look at: only MuJoCo's own check sees it, and
            # resets simulation 1 to the default pose at its next step
            qvel[1, 0] = np.nan
    ep = ev.run_images(images, record=blow_up)
    assert ep.fell.tolist() == [False, True, False]
    assert ep.steps[1] < 300 and np.isfinite(ep.distance_m[1])
    assert np.array_equal(ep.distance_m[[0, 2]], clean.distance_m[[0, 2]])


def test_a_perturbed_trial_is_the_same_alone_in_a_batch_and_after_one():
    """Each simulation gets its own trial's masses and friction through the Batch's
    per-simulation fields: one trial run alone equals it inside a batch of others, and a
    nominal run on a Batch that held perturbed trials is the nominal model again."""
    batch = _batch("frog", 2, seed=5)
    ev = PopulationEvaluator("frog", steps=400, nthread=2)
    images = ev.images_for(batch)
    nominal = ev.run_images(images).distance_m
    drawn = ev.draw_trials(batch.trial_seed, 3)
    assert (drawn.mass_scale[:, 1:] != 1).all() and (drawn.friction_scale != 1).all()
    together = ev.run_images(images * 3, drawn, np.repeat(np.arange(3), 2)).distance_m
    for t in range(3):
        alone = ev.run_images(images, drawn, [t, t]).distance_m
        assert np.array_equal(alone, together[2 * t:2 * t + 2])
    assert not np.array_equal(together[:2], nominal)        # a perturbation changes the walk
    assert np.array_equal(ev.run_images(images).distance_m, nominal)   # the same Batch, reset


def test_masses_and_friction_of_a_trial_reach_the_physics():
    """Only the model's masses (or only its friction) perturbed: the walk changes, so both
    reach the simulation and not just the start pose."""
    from nervo.sim.evaluator.batch_eval import Perturbation

    batch = _batch("frog", 1, seed=5)
    for p in (Perturbation(joint_rad=0, joint_velocity_rad_s=0, friction_scale=(1, 1)),
              Perturbation(joint_rad=0, joint_velocity_rad_s=0, mass_scale=(1, 1))):
        ev = PopulationEvaluator("frog", steps=400, nthread=2, perturbation=p)
        images = ev.images_for(batch)
        drawn = ev.draw_trials(7, 2)
        assert not np.array_equal(ev.run_images(images, drawn, [0]).distance_m,
                                  ev.run_images(images).distance_m)
