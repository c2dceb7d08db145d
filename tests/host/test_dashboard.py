"""`nervo dashboard`'s server without a browser (hil_tests/test_dashboard_browser.py has the
page in chromium): what /api/run reports of a run the engine wrote, and what it refuses."""
from __future__ import annotations

import json
import urllib.error
import urllib.request

import pytest

from nervo.host import dashboard
from nervo.host.cognitive import evolution, genome, presets
from nervo.cli import main

from toy_evaluator import ToyEvaluator

SPEC = genome.GenomeSpec(2, 6, 4)


@pytest.fixture
def runs(tmp_path):
    preset = presets.DEFAULT.with_(population=10, height=SPEC.height)
    evolution.run_evolution(ToyEvaluator(SPEC, samples=4), SPEC, preset, generations=4,
                            seed=2, out_dir=tmp_path / "a")
    # a run one folder deeper
    evolution.run_evolution(ToyEvaluator(SPEC, samples=4), SPEC, preset, generations=4,
                            seed=2, out_dir=tmp_path / "b" / "c")
    (tmp_path / "notarun").mkdir()
    return tmp_path


def test_runs_are_found_and_reported_with_their_log_target_and_eta(runs):
    assert dashboard.find_runs(runs) == ["a", "b/c"]
    st = dashboard.run_state(runs, "a")
    log = evolution.read_log(runs / "a" / "log.jsonl")[1]
    assert st["log"] == log and st["generations_done"] == 4
    assert all(h["worst"] <= h["mean"] <= h["best"] for h in log)
    assert st["target_generations"] == 4 and st["eta_s"] == 0
    per = sum(h["wall_s"] for h in log) / 4
    assert st["s_per_generation"] == pytest.approx(per)
    assert st["best"] is None and st["gif"] is None


def test_eta_is_the_generations_left_at_the_recent_rate():
    hist = [{"wall_s": 2.0}] * 3 + [{"wall_s": 4.0}] * 10
    assert evolution.seconds_per_generation(hist) == 4.0
    assert evolution.eta_s(hist, 20) == 7 * 4.0
    assert evolution.eta_s(hist, None) is None and evolution.eta_s([], 5) is None
    assert evolution.format_duration(3725) == "1 h 02 min"
    assert evolution.format_duration(200) == "3 min 20 s"
    assert evolution.format_duration(None) == "?"


def test_a_path_outside_the_runs_dir_or_without_a_log_is_refused(runs):
    for bad in ("..", "../..", "notarun", "/etc"):
        with pytest.raises(ValueError):
            dashboard.resolve_run(runs, bad)


def test_the_server_answers_on_localhost_only_and_refuses_unknown_files(runs):
    dash = dashboard.Dashboard(str(runs), 0).start()
    try:
        assert dash.httpd.server_address[0] == "127.0.0.1"
        with urllib.request.urlopen(dash.url + "api/overview") as r:
            assert json.load(r)["runs"] == ["a", "b/c"]
        with urllib.request.urlopen(dash.url + "api/run?name=b/c") as r:
            assert json.load(r)["generations_done"] == 4
        with urllib.request.urlopen(dash.url) as r:
            assert b"uPlot.iife.min.js" in r.read()
        for bad in ("file/a/../../etc/passwd", "file/a/nothing.gif", "static/../dashboard.py",
                    "api/run?name=..", "api/robot"):
            with pytest.raises(urllib.error.HTTPError) as exc:
                urllib.request.urlopen(dash.url + bad)
            assert exc.value.code in (400, 404)
    finally:
        dash.shutdown()


def test_the_command_needs_something_to_show(tmp_path, capsys):
    assert main(["dashboard"]) == 2
    assert "give a RUNS_DIR" in capsys.readouterr().err
    assert main(["dashboard", str(tmp_path / "missing")]) == 1        # a runtime error: the folder is not there
    assert "no such directory" in capsys.readouterr().err
