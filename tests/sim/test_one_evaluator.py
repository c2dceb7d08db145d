"""One evaluator, one evolve, one evaluate for every body: a thesis body and a servo body through
the same PopulationEvaluator; the older command names as aliases with a note; the run's settings
written as run.json by a thesis run and read back by compile, replay and --resume."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from nervo import cli
from nervo.host.cognitive import genome as gn
from nervo.host.gait.run_settings import RunSettings, read_run_settings
from nervo.sim.evaluator.batch_eval import PopulationEvaluator
from nervo.sim.evaluator.onboard_model import OnboardModel
from nervo.sim.evaluator.servo_eval import ServoPopulationEvaluator
from nervo.sim.evaluator.thesis_model import ThesisModel

RESULTS = Path(__file__).resolve().parents[2] / "docs" / "results"
QUAD = "quadruped_xl330"


def _images(ev, n, seed=3, height=4):
    spec = gn.spec_for_body(ev.manifest, height)
    rng = np.random.default_rng(seed)
    consts = gn.random_constants(rng)
    return [ev.image_for(spec, g, consts) for g in gn.random_population(spec, n, rng)]


def test_a_thesis_and_a_servo_body_through_the_same_class():
    thesis = PopulationEvaluator("luxo2", steps=200)
    servo = PopulationEvaluator(QUAD, duration_s=0.3, nthread=1)
    assert type(thesis) is type(servo) is PopulationEvaluator
    assert isinstance(thesis.model, ThesisModel) and thesis.sensor_model == "thesis"
    assert isinstance(servo.model, OnboardModel) and servo.sensor_model == "onboard"
    assert (thesis.control_period_us, thesis.ticks) == (1000, 200)
    assert (servo.control_period_us, servo.ticks) == (10_000, 30)
    # the older servo name is the same class and gives the same results, bit for bit
    old = ServoPopulationEvaluator(QUAD, duration_s=0.3, nthread=1)
    images = _images(servo, 3)
    a = servo.evaluate_images(images, 5, 2)
    b = old.evaluate_images(images, 5, 2)
    for x, y in zip(a, b):
        assert np.array_equal(x, y, equal_nan=True)
    # the same loop for both models: the Python reference equals the kernel's on each
    for ev, imgs in ((thesis, _images(thesis, 2)), (servo, images)):
        ref = PopulationEvaluator(ev.body_name, kernel=False, nthread=1,
                                  **({"steps": 200} if ev is thesis else {"duration_s": 0.3}))
        trial_of = [k % 2 for k in range(len(imgs))]
        p = ev.run_images(imgs, ev.draw_trials(7, 2), trial_of)
        q = ref.run_images(imgs, ref.draw_trials(7, 2), trial_of)
        for f in ("distance_m", "fell", "steps", "energy"):
            assert np.array_equal(getattr(p, f), getattr(q, f), equal_nan=True), f


def test_a_model_option_of_the_other_model_is_refused():
    with pytest.raises(ValueError, match="'thesis' sensor model"):
        PopulationEvaluator("luxo2", randomization=None)
    with pytest.raises(ValueError, match="'onboard' sensor model"):
        PopulationEvaluator(QUAD, steps=100)
    with pytest.raises(ValueError, match="not a servo body"):
        ServoPopulationEvaluator("luxo2")


def test_the_older_names_are_aliases_with_a_note(capsys):
    parser = cli.build_parser()
    rest = ["--out", "r", "--population", "6", "--generations", "1", "--duration", "0.2"]
    new = vars(parser.parse_args(["evolve", QUAD, *rest]))
    old = vars(parser.parse_args(["evolve-servo", QUAD, *rest]))
    assert old.pop("older_name") == "evolve-servo" and new.pop("older_name") is None
    assert (old.pop("command"), new.pop("command")) == ("evolve-servo", "evolve")
    assert old == new
    gait = str(RESULTS / QUAD / "best.gait")
    args = [gait, "--trials", "1", "--duration", "0.2", "--json"]
    assert cli.main(["evaluate", *args]) == 0
    out_new, err_new = capsys.readouterr()
    assert cli.main(["evaluate-servo", *args]) == 0
    out_old, err_old = capsys.readouterr()
    assert json.loads(out_new)["distance_m"] == json.loads(out_old)["distance_m"]
    assert "older name" not in err_new
    notes = [ln for ln in err_old.splitlines() if "older name" in ln]
    assert len(notes) == 1 and "nervo evaluate-servo" in notes[0]


def test_a_thesis_run_writes_run_json_and_compile_replay_resume_read_it(tmp_path, capsys):
    run = tmp_path / "run"
    assert cli.main(["evolve", "luxo2", "--height", "3", "--population", "6",
                     "--generations", "1", "--steps", "250", "--trials", "2", "--out",
                     str(run), "--no-progress", "--select-trials", "0"]) == 0
    rs = read_run_settings(run)
    assert rs is not None and rs.sensor_model == "thesis" and rs.body == "luxo2"
    assert (rs.control_period_us, rs.steps, rs.trials, rs.time_scale) == (1000, 250, 2, 1.0)
    assert rs.perturbation is not None and rs.versions
    assert RunSettings.from_dict(json.loads((run / "run.json").read_text())) == rs
    # compile RUN_DIR needs no --body now: the run's settings say how its gait is built
    capsys.readouterr()
    assert cli.main(["compile", str(run), "--out", str(tmp_path / "c.gait")]) == 0
    assert (tmp_path / "c.gait").read_bytes() == (run / "best.gait").read_bytes()
    # replay finds the body from run.json beside the gait
    capsys.readouterr()
    assert cli.main(["replay", str(run / "best.gait"), "--seconds", "0.25", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["body"] == "luxo2"
    # --resume without --steps and --trials continues with the run's 250 steps and 2 trials
    assert cli.main(["evolve", "luxo2", "--height", "3", "--population", "6",
                     "--generations", "2", "--resume", str(run), "--no-progress",
                     "--select-trials", "0"]) == 0
    again = read_run_settings(run)
    assert (again.steps, again.trials) == (250, 2) and again.versions == rs.versions
    assert json.loads((run / "best.json").read_text())["options"]["steps"] == 250


def test_an_earlier_releases_run_json_is_read(tmp_path):
    rs = read_run_settings(RESULTS / "biped_xl330")
    assert rs.sensor_model == "onboard" and rs.body == "biped_xl330" and rs.imu
    assert (rs.control_period_us, rs.time_scale) == (10_000, 0.1)
    assert read_run_settings(RESULTS / "biped_xl330" / "best.gait") == rs   # beside a gait
    before = tmp_path / "run_of_before_run_json"                  # a gait and no run.json
    before.mkdir()
    (before / "best.gait").write_bytes((RESULTS / "frog" / "best.gait").read_bytes())
    assert read_run_settings(before) is None
    assert read_run_settings(before / "best.gait") is None
    # and the shipped luxo2 run's, of this release: a thesis run's settings
    luxo2 = read_run_settings(RESULTS / "luxo2")
    assert (luxo2.sensor_model, luxo2.control_period_us, luxo2.aggregate) == ("thesis", 1000, "worst")


def test_several_terrains_run_every_trial_on_each():
    """terrain "flat,ramp": evaluate_images is the flat evaluator's trials, then the ramp's
    (the same trials), and the aggregate of a batch is over all of them; run.json keeps the
    list and the run reads back onto both terrains."""
    from nervo.host.cognitive.evolution import Batch
    from nervo.sim.evaluator.episode import aggregate_trials

    both = PopulationEvaluator(QUAD, "flat,ramp", duration_s=1.5, nthread=1, aggregate="worst")
    assert both.terrains == ("flat", "ramp")
    flat = PopulationEvaluator(QUAD, "flat", duration_s=1.5, nthread=1)
    ramp = PopulationEvaluator(QUAD, "ramp", duration_s=1.5, nthread=1)
    images = _images(flat, 4, seed=8)
    got = both.evaluate_images(images, 9, 2)
    for x, a, b in zip(got, flat.evaluate_images(images, 9, 2), ramp.evaluate_images(images, 9, 2)):
        assert x.shape == (4, 4)
        assert np.array_equal(x, np.concatenate([a, b]), equal_nan=True)
    assert not np.array_equal(got[1][:2], got[1][2:])          # the ramp changes the walk
    spec = gn.spec_for_body(flat.manifest, 4)
    rng = np.random.default_rng(8)
    consts = gn.random_constants(rng)
    pop = gn.random_population(spec, 4, rng)
    batch = Batch(pop, np.arange(4), spec, consts, 2, 0, 9)
    f, d, fell = both.evaluate_images(both.images_for(batch), 9, 2)
    assert np.array_equal(both.evaluate(batch), aggregate_trials(f, d, fell, "worst")[0],
                          equal_nan=True)
    rs = both.run_settings(generations=1)
    again = PopulationEvaluator.from_run_settings(rs, nthread=1)
    assert again.terrains == ("flat", "ramp")
    with pytest.raises(ValueError, match="choose from"):
        PopulationEvaluator(QUAD, "flat,mud")
    with pytest.raises(ValueError, match="twice"):
        PopulationEvaluator(QUAD, "ramp,ramp")
