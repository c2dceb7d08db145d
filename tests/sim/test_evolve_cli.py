"""`nervo evolve`: a tiny evolution improves fitness and writes its files; the written gait
replays to its fitness."""
import json

import numpy as np
import pytest

from nervo.host.cognitive import evolution, genome
from nervo.host.gait import gait_image
from nervo.host import versions
from nervo.cli import main
from nervo.host.bodies.manifest import load_manifest
from nervo.sim.evaluator.replay import replay


def test_short_evolution_improves_and_writes_files(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["evolve", "luxo2", "--preset", "default", "--height", "3", "--population", "10",
               "--generations", "4", "--steps", "250", "--seed", "2", "--out", str(out),
               "--no-progress"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    header, log = evolution.read_log(out / "log.jsonl")
    assert header["versions"]["mujoco"] == versions.versions()["mujoco"]
    assert [e["generation"] for e in log] == [0, 1, 2, 3]
    # elitism keeps the best: best ever rises above generation 0's best on this budget
    assert log[-1]["best_ever"] > log[0]["best"]
    assert summary["best_fitness"] == log[-1]["best_ever"]
    for name in ("best.gait", "best.json", "fitness.png", "checkpoint.npz", "gaits.jsonl"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "best.json").read_text())
    assert doc["body"] == "luxo2" and len(doc["feed"]) == 4 and len(doc["cpg"]["T_s"]) == 4
    assert all(isinstance(f, str) and f for f in doc["feed"])
    assert (out / "fitness.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = gait_image.GaitImage.load(out / "best.gait")
    assert img.body_name == "luxo2"
    # best.gait is the candidate that did best in held-out perturbed trials, and its recorded
    # figures are what those trials give it
    held = doc["held_out"]
    table = held["candidates"]
    assert held["trials"] == 10 and len(table) >= 3
    rank = lambda f: (-f["falls"], f.get("worst_m", float("-inf")), f.get("median_m", 0))
    assert rank(held) == max(rank(f) for f in table)
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator
    from nervo.sim.evaluator.evolve_run import SELECT_SEED

    ev = PopulationEvaluator("luxo2", steps=250)
    _, dist, _ = ev.evaluate_images([img.to_bytes()], SELECT_SEED, 10)
    assert [round(float(v), 6) for v in dist[:, 0]] == held["distance_m"]
    assert summary["held_out"]["worst_m"] == held["worst_m"]


def test_thesis_gait_replays_to_its_fitness(tmp_path, capsys):
    out = tmp_path / "t"
    assert main(["evolve", "luxo2", "--preset", "thesis", "--population", "4", "--generations",
                 "1", "--steps", "300", "--out", str(out), "--no-progress",
                 "--select-trials", "0"]) == 0      # the best by training fitness
    meta, arrays = evolution.load_checkpoint(out)
    best = float(np.max(arrays["fitness"]))
    res, _, _ = replay((out / "best.gait").read_bytes(), "luxo2", seconds=0.3)
    assert res["distance_m"] == best and res["steps"] == 300 and not res["fell"]
    # --resume to the same count evaluates nothing and rewrites the same best
    before = (out / "best.gait").read_bytes()
    assert main(["evolve", "luxo2", "--preset", "thesis", "--population", "4", "--generations",
                 "1", "--steps", "300", "--resume", str(out), "--no-progress"]) == 0
    assert (out / "best.gait").read_bytes() == before


def test_bad_options(tmp_path, capsys):
    assert main(["evolve", "luxo2", "--preset", "thesis", "--height", "4",
                 "--out", str(tmp_path / "x")]) == 2
    assert "thesis" in capsys.readouterr().err
    assert main(["evolve", "luxo2", "--generations", "1"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["evolve", "no_such_body", "--out", str(tmp_path / "y")]) == 1
    # the thesis preset's single exact trial cannot be widened; an unknown aggregate is refused
    assert main(["evolve", "luxo2", "--preset", "thesis", "--trials", "3",
                 "--out", str(tmp_path / "z")]) == 2
    assert "one exact trial" in capsys.readouterr().err
    assert main(["evolve", "luxo2", "--aggregate", "median", "--out", str(tmp_path / "z")]) == 2
    assert "--aggregate" in capsys.readouterr().err


def test_trials_and_aggregate_are_the_runs_options(tmp_path, capsys):
    """--trials K --aggregate worst: every individual's fitness is its worst of K perturbed
    trials, and the run records both (the same trials as the evaluator gives alone)."""
    out = tmp_path / "run"
    assert main(["evolve", "luxo2", "--height", "3", "--population", "6", "--generations", "1",
                 "--steps", "150", "--trials", "2", "--aggregate", "worst", "--select-trials",
                 "0", "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    doc = json.loads((out / "best.json").read_text())
    assert doc["options"]["trials"] == 2 and doc["options"]["aggregate"] == "worst"
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator

    _, log = evolution.read_log(out / "log.jsonl")
    state = np.load(out / "checkpoint.npz", allow_pickle=False)
    spec = genome.spec_for_body(load_manifest("luxo2"), 3)
    ev = PopulationEvaluator("luxo2", steps=150)
    trial_seed = int(np.random.SeedSequence([1, 0]).generate_state(1)[0])
    per_trial, _, _ = ev.evaluate_images(
        [ev.image_for(spec, g, state["consts"]) for g in state["population"]], trial_seed, 2)
    assert log[0]["best"] == float(per_trial.min(axis=0).max())


def test_a_run_grown_from_a_gait(tmp_path, capsys):
    """--from GAIT: the first generation is the gait's chromosome (it builds the gait's bytes)
    and mutants of it, with the gait's constants; its fitness is the gait's own under the
    run's trials; run.json records the gait and its hash. Wrong pairings are refused."""
    import hashlib

    from nervo.sim.evaluator.batch_eval import PopulationEvaluator

    gait = tmp_path / "seed.gait"
    first = tmp_path / "first"
    assert main(["evolve", "luxo2", "--height", "3", "--population", "6", "--generations", "1",
                 "--steps", "200", "--select-trials", "0", "--out", str(first),
                 "--no-progress"]) == 0
    gait.write_bytes((first / "best.gait").read_bytes())
    out = tmp_path / "grown"
    assert main(["evolve", "luxo2", "--height", "3", "--population", "8", "--generations", "1",
                 "--steps", "200", "--select-trials", "0", "--from", str(gait), "--seed", "5",
                 "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    state = np.load(out / "checkpoint.npz", allow_pickle=False)
    spec = genome.spec_for_body(load_manifest("luxo2"), 3)
    ev = PopulationEvaluator("luxo2", steps=200)
    pop = state["population"]
    assert ev.image_for(spec, pop[0], state["consts"]) == gait.read_bytes()
    assert (pop[1:] != pop[0]).any(axis=1).mean() > 0.5            # mutants, mostly changed
    trial_seed = int(np.random.SeedSequence([5, 0]).generate_state(1)[0])
    f, _, _ = ev.evaluate_images([gait.read_bytes()], trial_seed, 3)
    assert float(state["fitness"][0]) == pytest.approx(float(f.mean()), abs=1e-12)
    rec = json.loads((out / "run.json").read_text())["options"]["from"]
    assert rec["sha256"] == hashlib.sha256(gait.read_bytes()).hexdigest()
    # a gait of another body, --from with --resume, a gait of another tree height
    other = tmp_path / "other"
    assert main(["evolve", "luxo", "--height", "3", "--from", str(gait), "--out", str(other),
                 "--no-progress"]) == 1
    assert "for body 'luxo2'" in capsys.readouterr().err
    # the same command with --resume continues the run; another gait's is refused
    assert main(["evolve", "luxo2", "--height", "3", "--population", "8", "--generations", "2",
                 "--steps", "200", "--select-trials", "0", "--from", str(gait), "--seed", "5",
                 "--resume", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert [e["generation"] for e in evolution.read_log(out / "log.jsonl")[1]] == [0, 1]
    assert main(["evolve", "luxo2", "--height", "3", "--population", "8", "--generations", "3",
                 "--steps", "200", "--from", str(first / "best.gait"), "--seed", "5",
                 "--resume", str(first), "--no-progress"]) == 2
    assert "did not start from this gait" in capsys.readouterr().err
    # a resume without --from keeps the record of the gait the run grew from
    assert main(["evolve", "luxo2", "--height", "3", "--population", "8", "--generations", "2",
                 "--steps", "200", "--select-trials", "0", "--seed", "5", "--resume", str(out),
                 "--no-progress"]) == 0
    capsys.readouterr()
    assert json.loads((out / "run.json").read_text())["options"]["from"] == rec
    assert main(["evolve", "luxo2", "--height", "2", "--from", str(gait), "--out",
                 str(tmp_path / "h2"), "--no-progress"]) == 1
    assert "tree height 2" in capsys.readouterr().err


def test_a_thesis_runs_trial_ranges(tmp_path, capsys):
    """--start-joint-noise, --start-velocity-noise, --mass-scale, --friction-scale (nervo
    evaluate's) set the ranges a thesis run's perturbed trials are drawn from: the fitness is
    the one those trials give, run.json records them and a resume keeps them. With one exact
    trial, or for a servo body, they are refused."""
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator
    from nervo.sim.evaluator.thesis_model import Perturbation

    out = tmp_path / "wide"
    ranges = ["--start-joint-noise", "0.06", "--start-velocity-noise", "0.2",
              "--mass-scale", "0.9", "1.1", "--friction-scale", "0.8", "1.2"]
    common = ["evolve", "luxo2", "--height", "3", "--population", "6", "--steps", "300",
              "--select-trials", "0", "--no-progress"]
    assert main(common + ["--generations", "1", "--trials", "2", "--aggregate", "worst",
                          *ranges, "--out", str(out)]) == 0
    capsys.readouterr()
    wide = Perturbation(joint_rad=0.06, joint_velocity_rad_s=0.2, mass_scale=(0.9, 1.1),
                        friction_scale=(0.8, 1.2))
    assert json.loads((out / "run.json").read_text())["perturbation"] == \
        json.loads(json.dumps(wide.to_dict()))
    _, log = evolution.read_log(out / "log.jsonl")
    state = np.load(out / "checkpoint.npz", allow_pickle=False)
    spec = genome.spec_for_body(load_manifest("luxo2"), 3)
    images = [PopulationEvaluator("luxo2", steps=300).image_for(spec, g, state["consts"])
              for g in state["population"]]
    trial_seed = int(np.random.SeedSequence([1, 0]).generate_state(1)[0])
    best = {}
    for name, p in (("wide", wide), ("default", Perturbation())):
        f, _, _ = PopulationEvaluator("luxo2", steps=300, perturbation=p).evaluate_images(
            images, trial_seed, 2)
        best[name] = float(f.min(axis=0).max())
    assert log[0]["best"] == best["wide"] != best["default"]
    # a resume that gives none of them keeps the run's
    assert main(common + ["--generations", "2", "--resume", str(out)]) == 0
    capsys.readouterr()
    assert json.loads((out / "run.json").read_text())["perturbation"]["mass_scale"] == [0.9, 1.1]
    assert len(evolution.read_log(out / "log.jsonl")[1]) == 2
    # one exact trial takes no ranges; a servo body has its own randomization options
    assert main(["evolve", "luxo2", "--preset", "thesis", "--start-joint-noise", "0.05",
                 "--out", str(tmp_path / "t")]) == 2
    assert "one exact trial" in capsys.readouterr().err
    assert main(["evolve", "quadruped_xl330", "--friction-scale", "0.9", "1.1",
                 "--out", str(tmp_path / "q")]) == 2
    assert "thesis bodies only" in capsys.readouterr().err
