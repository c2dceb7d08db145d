"""`nervo bench tick` prints its figures as JSON (speed itself is never asserted)."""
import json

from nervo.cli import main


def test_bench_tick_json_has_one_row_per_program_size(capsys):
    assert main(["bench", "tick", "--ticks", "2000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["neurons"] == 10 and out["terminals"] == 36
    assert [r["case"] for r in out["cases"]][0] == "feed programs NULL"
    assert len(out["cases"]) == 3
    assert all(r["c_loop_us_per_tick"] > 0 and r["python_tick_us_per_call"] > 0 for r in out["cases"])
