"""README.md's folder table names every folder of the repository (and firmware/'s, host/'s and
sim/'s), and docs/README.md links every page in docs/."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def tracked_dirs(under: str = "") -> set[str]:
    files = subprocess.run(["git", "ls-files", under or "."], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    depth = len(Path(under).parts) if under else 0
    return {Path(f).parts[depth] for f in files
            if len(Path(f).parts) > depth + 1}


def folder_table() -> dict[str, str]:
    text = (ROOT / "README.md").read_text()
    return {m.group(1): m.group(2) for m in re.finditer(r"^\| `([^`]+)/` \| (.*) \|$", text,
                                                       flags=re.M)}


def test_readme_lists_every_folder():
    table = folder_table()
    assert set(table) >= {"firmware", "host", "sim"}
    assert sorted(tracked_dirs() - set(table)) == []
    for folder in ("firmware", "host", "sim"):   # and their sub-folders (sub-packages)
        row = table[folder]
        assert sorted(d for d in tracked_dirs(folder) if f"`{d}/`" not in row) == [], folder


def test_docs_readme_links_every_page():
    index = (ROOT / "docs" / "README.md").read_text()
    pages = sorted(p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")
                   if p.name != "README.md")
    assert len(pages) > 30
    assert [p for p in pages if f"]({p})" not in index] == []
