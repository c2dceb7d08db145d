"""The versions a run ran with, recorded beside its results, and the check that a gait is being
replayed on the physics that made it (docs/install.md "Why a lock").

A gait is a trajectory of the physics engine: a new MuJoCo release changes contact and solver
rounding, and the same gait can walk a different distance. Every run therefore writes
`versions()` into run.json, best.json and the first line of log.jsonl, and `nervo replay` /
`nervo evaluate` call `mujoco_mismatch()` on the gait's record and warn when it differs.

Versions are read from the installed packages' metadata: nothing here imports MuJoCo, so the
host side stays free of the simulator.
"""
from __future__ import annotations

import json
import platform
import subprocess
from importlib import metadata
from pathlib import Path

from nervo import __version__

# best.json and run.json are looked for beside a gait file, in this order
RECORD_FILES = ("best.json", "run.json")


def _package_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def git_revision(source_dir: Path | None = None) -> str | None:
    """The checkout's commit (with "-dirty" when it has uncommitted changes), or None outside a
    git checkout or without git."""
    where = source_dir or Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                             text=True, timeout=5)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=where, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")


def versions() -> dict:
    """{"nervo", "git", "python", "mujoco", "numpy"}: what this process runs with."""
    return {"nervo": __version__, "git": git_revision(), "python": platform.python_version(),
            "mujoco": _package_version("mujoco"), "numpy": _package_version("numpy")}


def gait_record(gait_path) -> dict | None:
    """The versions recorded for a gait file: those of the best.json or run.json beside it (a run
    directory's), or None when there is none or it records no versions."""
    p = Path(gait_path)
    folder = p if p.is_dir() else p.parent
    for name in RECORD_FILES:
        f = folder / name
        try:
            doc = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and isinstance(doc.get("versions"), dict):
            return doc["versions"]
    return None


def mujoco_mismatch(gait_path) -> str | None:
    """A warning when the MuJoCo that made the gait (its record) is not the installed one;
    None when they agree or the gait records none."""
    rec = gait_record(gait_path)
    if not rec or not rec.get("mujoco"):
        return None
    here = _package_version("mujoco")
    if here == rec["mujoco"]:
        return None
    return (f"warning: {gait_path} was made with MuJoCo {rec['mujoco']}, this is MuJoCo {here}: "
            f"distances can differ (the lock installs the recorded one: docs/install.md)")


__all__ = ["gait_record", "git_revision", "mujoco_mismatch", "versions"]
