"""`nervo evaluate`: held-out perturbed trials for thesis and servo bodies alike."""
import json

import numpy as np
import pytest

from nervo.cli import main

LUXO2 = "docs/results/luxo2/best.gait"
QUAD = "docs/results/quadruped_xl330/best.gait"


def _run(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_a_thesis_body_is_evaluated_in_perturbed_trials_repeatably(capsys):
    a = _run(capsys, "evaluate", LUXO2, "--trials", "3", "--steps", "600", "--json")
    b = _run(capsys, "evaluate", LUXO2, "--trials", "3", "--steps", "600", "--json")
    assert a["distance_m"] == b["distance_m"]                 # same seed, same trials
    assert a["body"] == "luxo2" and a["trials"] == 3 and len(set(a["distance_m"])) == 3
    d = np.array(a["distance_m"])
    assert a["worst_m"] == pytest.approx(d.min(), abs=1e-6)
    assert a["median_m"] == pytest.approx(np.median(d), abs=1e-6)
    assert a["falls"] == sum(a["fell"])
    other = _run(capsys, "evaluate", LUXO2, "--trials", "3", "--steps", "600", "--json",
                 "--seed", "5")
    assert other["distance_m"] != a["distance_m"]             # the seed draws the trials


def test_no_randomize_is_the_replay(capsys):
    ev = _run(capsys, "evaluate", LUXO2, "--no-randomize", "--steps", "600", "--json")
    rp = _run(capsys, "replay", LUXO2, "--seconds", "0.6", "--json")
    assert ev["trials"] == 1 and ev["distance_m"][0] == pytest.approx(rp["distance_m"], abs=1e-6)


def test_a_servo_body_under_both_names(capsys):
    args = [QUAD, "--trials", "2", "--duration", "1", "--json"]
    new = _run(capsys, "evaluate", *args)
    old = _run(capsys, "evaluate-servo", *args, "--body", "quadruped_xl330")
    assert new["body"] == "quadruped_xl330" and new["distance_m"] == old["distance_m"]
    assert new["randomization"]["latency_ticks"] == [1, 2]


def test_a_gait_on_the_wrong_body_is_an_error_not_a_nan(capsys):
    assert main(["evaluate", LUXO2, "--body", "frog", "--trials", "2", "--steps", "50"]) != 0
    err = capsys.readouterr().err
    assert "cannot evaluate" in err and "nan" not in err.lower().split("cannot")[0]


def test_a_servo_option_on_a_thesis_body_is_refused_not_ignored(capsys):
    assert main(["evaluate", LUXO2, "--trials", "2", "--steps", "50", "--kp-scale", "1",
                 "2"]) == 2
    assert "--kp-scale: servo bodies only" in capsys.readouterr().err


def test_a_thesis_option_on_a_servo_body_is_refused_not_ignored(capsys):
    assert main(["evaluate", QUAD, "--trials", "2", "--duration", "1", "--start-joint-noise",
                 "0.05", "--friction-scale", "0.9", "1.1"]) == 2
    assert "--start-joint-noise, --friction-scale: thesis bodies only" in capsys.readouterr().err
