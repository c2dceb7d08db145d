"""`nervo bodies`: lists the shipped bodies from their manifests."""
import json

from nervo.cli import main


def test_bodies_json_lists_the_thesis_counts(capsys):
    assert main(["bodies", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert {n: (r["n_joints"], r["n_neurons"], r["n_terminals_gp"]) for n, r in rows.items()
            if n in ("humanoid", "cheetah", "frog", "luxo", "luxo2")} == {
        "humanoid": (5, 10, 36), "cheetah": (6, 12, 40), "frog": (4, 8, 34),
        "luxo": (2, 4, 25), "luxo2": (2, 4, 25)}
    assert rows["cheetah"]["fall"]["fall_bodies"] == ["head"]
    assert len(rows["frog"]["terminal_names"]) == 30


def test_bodies_table_names_every_body(capsys):
    assert main(["bodies", "--terminals"]) == 0
    out = capsys.readouterr().out
    for name in ("humanoid", "cheetah", "frog", "luxo", "luxo2"):
        assert name in out
    assert "cog.vel_z" in out and "never falls" in out
