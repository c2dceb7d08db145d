"""`nervo bench eval`: the JSON fields (never the speed)."""
import json

from nervo.cli import main


def test_bench_eval_json_fields(capsys):
    assert main(["bench", "eval", "luxo2", "--population", "4", "--steps", "60", "--height",
                 "3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert {"eval_steps_per_s", "rollout_steps_per_s", "ratio"} <= set(res)
    assert res["eval_steps_per_s"] > 0 and res["rollout_steps_per_s"] > 0
    assert abs(res["ratio"] - res["eval_steps_per_s"] / res["rollout_steps_per_s"]) < 1e-3
    assert res["eval_steps"] == 4 * 60             # luxo2 never falls
    assert set(res["us_per_step"]) >= {"tick", "physics", "sense", "rollout"}


def test_bench_eval_rejects_bad_options(capsys):
    assert main(["bench", "eval", "luxo2", "--population", "0", "--json"]) == 2


def test_bench_eval_scaling_rows():
    from nervo.sim.evaluator.bench_scale import scaling

    res = scaling("luxo2", populations=(2, 5), steps=20, height=3, ray_workers=())
    rows = res["rows"]
    assert [r["population"] for r in rows] == [2, 5]
    for r in rows:
        assert r["executor"] == "in-process" and r["wall_s"] > 0
        assert abs(r["individuals_per_s"] - r["population"] / r["wall_s"]) <= \
            0.05 + 1e-3 * r["individuals_per_s"]
        assert r["max_steps_per_s"] > r["individuals_per_s"]
