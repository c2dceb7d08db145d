"""The posix firmware binary the virtual robot runs (build/posix/nervo-fw): found, or built with
`make firmware-posix` when its sources are newer (docs/try_without_hardware.md).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from nervo.host.errors import DependencyError, InputError

ROOT = Path(__file__).resolve().parents[2]

FIRMWARE_REL = Path("build") / "posix" / "nervo-fw"


def newest_source_mtime(root: Path, port: str = "firmware/hal/posix",
                        pattern: str = "*.[ch]") -> float:
    """The newest mtime of the firmware's sources for a port (core, app and the port's HAL):
    a built binary older than that is stale."""
    newest = 0.0
    for sub in ("firmware/core", "firmware/app", port):
        for p in (root / sub).glob(pattern):
            newest = max(newest, p.stat().st_mtime)
    return newest


def find_firmware(path: str | os.PathLike | None = None, *, build: bool = True,
                  root: Path = ROOT) -> Path:
    """The posix firmware binary: `path`, else $NERVO_FW_POSIX, else build/posix/nervo-fw in
    the source tree, built (or rebuilt when a source is newer) with `make firmware-posix`.
    DependencyError or InputError with the fix when it cannot be had."""

    given = path or os.environ.get("NERVO_FW_POSIX")
    if given:
        p = Path(given)
        if not (p.is_file() and os.access(p, os.X_OK)):
            raise InputError(f"firmware {p}: not an executable file; build it with "
                           "`make firmware-posix` (build/posix/nervo-fw) or give another path")
        return p
    fw = root / FIRMWARE_REL
    makefile = root / "Makefile"
    stale = not fw.is_file() or (makefile.is_file() and
                                 newest_source_mtime(root) > fw.stat().st_mtime)
    if stale and build:
        if not makefile.is_file():
            raise InputError(f"no posix firmware at {fw} and no Makefile in {root} to build it: "
                           "run from a clone of the nervo repository, or give --firmware-binary")
        missing = [t for t in ("make", "cc") if shutil.which(t) is None]
        if missing:
            raise DependencyError(f"building the posix firmware needs {' and '.join(missing)}, which "
                           "this machine lacks: install a C toolchain (Debian: sudo apt-get "
                           "install build-essential), then run `make firmware-posix`")
        print(f"virtual-robot: building the posix firmware (make firmware-posix in {root})",
              file=sys.stderr)
        r = subprocess.run(["make", "-s", "firmware-posix"], cwd=root, capture_output=True,
                           text=True)
        if r.returncode != 0:
            if fw.is_file():
                print(f"virtual-robot: warning: make firmware-posix failed; using the existing "
                      f"{fw}:\n{r.stderr.strip()[-2000:]}", file=sys.stderr)
            else:
                raise DependencyError(f"make firmware-posix failed (exit {r.returncode}):\n"
                               f"{r.stderr.strip()[-2000:]}")
    if not fw.is_file():
        raise InputError(f"no posix firmware at {fw}: run `make firmware-posix`")
    return fw
