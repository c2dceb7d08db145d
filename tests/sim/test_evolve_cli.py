"""`nervo evolve`: a tiny evolution improves fitness and writes its files; the written gait
replays to its fitness."""
import json

import numpy as np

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
