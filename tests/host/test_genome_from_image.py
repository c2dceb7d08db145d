"""A gait image back to a chromosome (host/cognitive/genome_from_image.py, nervo evolve --from):
the chromosome found builds the image again, byte for byte or with programs that compute the
same values on every input through the C VM."""
from pathlib import Path

import numpy as np
import pytest

from nervo import _nvcore
from nervo.host import fixed
from nervo.host.bodies.manifest import load_manifest
from nervo.host.bodies.servo_manifest import evolved_manifest, load_servo_manifest
from nervo.host.cognitive import evolution, genome as gn
from nervo.host.cognitive.genome_from_image import NotAGenome, genome_of_image
from nervo.host.gait import gait_build
from nervo.host.gait.gait_image import GaitImage

ROOT = Path(__file__).resolve().parents[2]

# (body, tree height, time scale, control period): two servo bodies, a thesis body
BODIES = [("biped_xl330", 6, 0.1, 10000), ("quadruped_xl330", 6, 0.1, 10000),
          ("luxo", 10, 1.0, 1000)]


def manifest_of(body):
    if body.endswith("xl330"):
        return evolved_manifest(load_servo_manifest(body), loads=False,
                                imu=body.startswith("biped"))
    return load_manifest(body)


def image_of(spec, genes, consts, man, ts, step_us):
    img = gait_build.build_gait_image(spec, genes, consts, man, step_us=step_us)[0]
    return gait_build.scale_time_constants(img, ts)


def assert_same_gait(spec, image, genes, consts, man, ts, step_us, exact):
    gn.check_genes(spec, genes)
    built = image_of(spec, genes, consts, man, ts, step_us)
    if exact:
        assert built.to_bytes() == image.to_bytes()
        return
    rng = np.random.default_rng(0)
    n = spec.n_sensor_terminals
    terms = rng.integers(-3 << 16, 3 << 16, (256, n)).astype(np.int32)
    terms[:8] = 0
    cq = [int(v) for v in fixed.to_q16(np.asarray(consts))]
    for a, b in zip(image.programs, built.programs):
        assert np.array_equal(_nvcore.vm_run_many(bytes(a), terms, cq),
                              _nvcore.vm_run_many(bytes(b), terms, cq))
    built.programs = list(image.programs)
    assert built.to_bytes() == image.to_bytes()     # every CPG parameter, the joints, consts


@pytest.mark.parametrize("body,height,ts,step_us", BODIES)
def test_random_chromosomes_are_found_again_from_their_images(body, height, ts, step_us):
    man = manifest_of(body)
    spec = gn.spec_for_body(man, height)
    rng = np.random.default_rng(11)
    exact_count = 0
    for _ in range(6):
        genes = gn.random_population(spec, 1, rng)[0]
        consts = gn.random_constants(rng)
        image = image_of(spec, genes, consts, man, ts, step_us)
        found, found_consts, exact = genome_of_image(spec, image, man, time_scale=ts,
                                                     step_us=step_us)
        assert np.array_equal(found_consts, consts)
        assert_same_gait(spec, image, found, found_consts, man, ts, step_us, exact)
        exact_count += exact
    if height == 6:
        assert exact_count >= 1      # most small programs come back byte for byte


@pytest.mark.parametrize("body", ["biped_xl330", "quadruped_xl330", "cheetah", "frog",
                                  "humanoid", "luxo", "luxo2"])
def test_the_shipped_gaits_are_found_again(body):
    """Every shipped gait, with its run's tree height (run.json; without one the board's
    program height for a servo body, the thesis preset's 10 for a thesis body): the servo gaits
    byte for byte, the thesis bodies' at least with the same values."""
    import json

    folder = ROOT / "docs" / "results" / body
    run = folder / "run.json"
    servo = body.endswith("xl330")
    ts, step_us = (0.1, 10000) if servo else (1.0, 1000)
    man = manifest_of(body)
    # the run's height; an older servo run's run.json has none: the board's program height
    height = man.board.program_height if servo else 10
    if run.is_file():
        height = json.loads(run.read_text()).get("options", {}).get("height", height)
    spec = gn.spec_for_body(man, height)
    image = GaitImage.load(folder / "best.gait")
    genes, consts, exact = genome_of_image(spec, image, man, time_scale=ts, step_us=step_us)
    assert exact or not servo
    assert_same_gait(spec, image, genes, consts, man, ts, step_us, exact)


def test_an_image_no_chromosome_builds_is_refused_saying_which_part():
    body, height, ts, step_us = BODIES[0]
    man = manifest_of(body)
    spec = gn.spec_for_body(man, height)
    rng = np.random.default_rng(3)
    image = image_of(spec, gn.random_population(spec, 1, rng)[0], gn.random_constants(rng), man,
                     ts, step_us)
    w = [list(row) for row in image.w]
    w[0][1] = 0.123                        # inside a unit; no longer a multiple of the scale
    w[0][2], w[0][3] = 7.0, 7.0 + 2 ** -16
    image.w = w
    with pytest.raises(NotAGenome, match="scale and multipliers"):
        genome_of_image(spec, image, man, time_scale=ts, step_us=step_us)
    with pytest.raises(NotAGenome, match="neurons"):
        genome_of_image(gn.spec_for_body(manifest_of("luxo"), 6), image, man, time_scale=ts,
                        step_us=step_us)


def test_a_first_generation_grown_from_a_chromosome():
    spec = gn.GenomeSpec(4, 9, 4)
    rng = np.random.default_rng(1)
    start = gn.random_population(spec, 1, rng)
    pop = evolution.start_population(spec, 50, start, np.random.default_rng(2))
    assert pop.shape == (50, spec.total_genes)
    assert np.array_equal(pop[0], start[0])
    changed = (pop[1:] != start[0]).sum(axis=1)
    assert changed.mean() <= 2 * evolution.START_MUTATIONS   # a redraw may keep the value
    assert (changed > 0).mean() > 0.5
    for g in pop:
        gn.check_genes(spec, g)
    again = evolution.start_population(spec, 50, start, np.random.default_rng(2))
    assert np.array_equal(pop, again)
