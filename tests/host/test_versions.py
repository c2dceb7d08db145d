"""The versions a run records, and the warning when a gait meets another MuJoCo."""
import json
import shutil
from importlib import metadata

from nervo.host import versions
from nervo.cli import main


def test_versions_name_the_installed_packages():
    v = versions.versions()
    assert v["mujoco"] == metadata.version("mujoco")
    assert v["numpy"] == metadata.version("numpy")
    assert v["python"].count(".") == 2 and v["nervo"]


def _gait_with_record(tmp_path, mujoco_version):
    shutil.copy("docs/results/luxo2/best.gait", tmp_path / "best.gait")
    (tmp_path / "best.json").write_text(json.dumps({"versions": {"mujoco": mujoco_version}}))
    return tmp_path / "best.gait"


def test_a_gait_made_on_another_mujoco_is_named(tmp_path):
    gait = _gait_with_record(tmp_path, "3.9.9")
    text = versions.mujoco_mismatch(gait)
    assert "MuJoCo 3.9.9" in text and metadata.version("mujoco") in text


def test_a_gait_made_on_this_mujoco_or_without_a_record_says_nothing(tmp_path):
    assert versions.mujoco_mismatch(_gait_with_record(tmp_path, metadata.version("mujoco"))) \
        is None
    (tmp_path / "best.json").write_text("{}")
    assert versions.mujoco_mismatch(tmp_path / "best.gait") is None
    (tmp_path / "best.json").unlink()
    assert versions.mujoco_mismatch(tmp_path / "best.gait") is None


def test_replay_and_evaluate_warn_on_stderr(tmp_path, capsys):
    gait = _gait_with_record(tmp_path, "3.9.9")
    assert main(["replay", str(gait), "--seconds", "0.05", "--json"]) == 0
    out = capsys.readouterr()
    assert "MuJoCo 3.9.9" in out.err and json.loads(out.out)["body"] == "luxo2"
    assert main(["evaluate", str(gait), "--trials", "2", "--steps", "50", "--json"]) == 0
    out = capsys.readouterr()
    assert "MuJoCo 3.9.9" in out.err and json.loads(out.out)["trials"] == 2


def test_the_shipped_gaits_record_the_mujoco_they_reproduce_on():
    for body in ("luxo2", "humanoid", "frog", "luxo", "cheetah", "quadruped_xl330",
                 "biped_xl330"):
        doc = json.loads(open(f"docs/results/{body}/best.json").read())
        assert doc["versions"]["mujoco"], body
