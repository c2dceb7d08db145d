"""docs/results.md's held-out table says what the records say, and the records say what the
code does: the first trials of every shipped gait's record are re-run bit for bit."""
import argparse
import json
import re
from pathlib import Path

import pytest

from nervo.host.versions import versions
from nervo.sim.evaluator import evaluate_cli, results_cli

LOCK = Path(__file__).resolve().parents[2] / "requirements.lock"

BODIES = results_cli.shipped_bodies()


def test_every_thesis_and_servo_body_ships_a_gait():
    assert {"luxo2", "humanoid", "frog", "luxo", "cheetah", "quadruped_xl330",
            "biped_xl330"} <= set(BODIES)


def test_the_page_says_what_the_records_say():
    assert results_cli.write_page() == results_cli.RESULTS_MD.read_text(), \
        "docs/results.md's held-out table is stale: run make results"


def _parse(argv):
    parser = argparse.ArgumentParser()
    evaluate_cli.add_parser(parser.add_subparsers())
    return parser.parse_args(argv)


@pytest.mark.parametrize("terrain", results_cli.TERRAINS)
@pytest.mark.parametrize("body", BODIES)
def test_a_record_is_what_evaluate_gives(body, terrain):
    rec = json.loads(results_cli.record_path(body, terrain).read_text())
    # a record replays bit for bit on the MuJoCo that made it: the record's own (records of
    # earlier releases say none: `make results` ran them on the locked one)
    made_with = (rec.get("versions") or {}).get("mujoco") or \
        re.search(r"^mujoco==(\S+)", LOCK.read_text(), re.M).group(1)
    if versions()["mujoco"] != made_with:
        pytest.skip(f"the record was made with MuJoCo {made_with}, this is MuJoCo "
                    f"{versions()['mujoco']}: a new release moves every trajectory; the robustness "
                    f"bar on it is checked with nervo results --evaluate (docs/results.md)")
    assert rec["trials"] == len(rec["distance_m"]) >= 20 and rec["terrain"] == terrain
    # trial k is drawn from (seed, k) alone: the first two of 20 are a 2-trial evaluation
    args = _parse(["evaluate", f"docs/results/{body}/best.gait", "--trials", "2", "--seed",
                   str(rec["seed"]), "--terrain", terrain])
    again = evaluate_cli.evaluate_gait(args)
    assert again["distance_m"] == rec["distance_m"][:2]
    assert again["fell"] == rec["fell"][:2]


def test_the_bar_a_gait_must_clear(tmp_path):
    def rec(falls, worst, median, length=1.0):
        return {"falls": falls, "worst_m": worst, "median_m": median, "body_length_m": length}
    assert results_cli.passes(False, rec(0, 1.0, 3.0), rec(0, 1.5, 2.0))
    assert not results_cli.passes(False, rec(1, 1.0, 3.0), rec(0, 1.5, 2.0))   # a fall
    assert not results_cli.passes(False, rec(0, 0.9, 3.0), rec(0, 1.5, 2.0))   # short on flat
    assert not results_cli.passes(False, rec(0, 1.0, 3.0), rec(0, 1.4, 2.0))   # short on ramp
    assert results_cli.passes(True, rec(0, 2.0, 3.0), rec(0, 2.0, 2.5))
    assert not results_cli.passes(True, rec(0, 2.0, 3.0), rec(0, 1.9, 2.5))
