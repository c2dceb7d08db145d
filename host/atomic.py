"""Atomic file writes: a reader (or a resumed run) sees the old file or the new one, never half.

    write_atomic(path, data)              # bytes or str
    with atomic_path("fitness.png") as tmp:
        fig.savefig(tmp)                  # any writer that takes a path

Both create the directory if needed, write a temporary file in it (NAME.tmp-PID.SUFFIX, so
writers that pick a format by suffix still do), fsync it, rename it over `path` and fsync the
directory. On an error the temporary file is removed and `path` keeps its old content. A run
directory's stray `*.tmp-*` files are what a kill left behind, and may be deleted.

An OSError (read-only directory, full disk) is raised as InputError naming the path.
"""
from __future__ import annotations

import contextlib
import os
from pathlib import Path

from nervo.host.errors import InputError

# tests widen the window between the two halves of a write (to kill a process inside it)
WRITE_PAUSE_S = 0.0


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # some file systems do not open directories; the rename still holds
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def tmp_name(path: Path) -> Path:
    """The temporary sibling of `path` a write goes through."""
    suffix = "".join(path.suffixes[-1:])
    stem = path.name[: len(path.name) - len(suffix)] if suffix else path.name
    return path.with_name(f"{stem}.tmp-{os.getpid()}{suffix}")


def _remove(tmp: Path) -> None:
    try:
        tmp.unlink(missing_ok=True)
    except OSError:  # its folder is not there, or not a folder: nothing was written
        pass


def _error(path: Path, exc: OSError):
    why = exc.strerror or str(exc)
    return InputError(f"cannot write {path}: {why}; choose a writable path with free space")


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path to write; on success it replaces `path` atomically."""
    path = Path(path)
    tmp = tmp_name(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        if tmp.exists():
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise _error(path, exc) from exc
    except BaseException:
        _remove(tmp)
        raise
    _fsync_dir(path.parent if str(path.parent) else Path("."))


def write_atomic(path, data: bytes | str) -> None:
    """Write `data` (str as UTF-8) to `path` atomically."""
    import time

    if isinstance(data, str):
        data = data.encode("utf-8")
    with atomic_path(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            view = memoryview(data)
            half = len(data) // 2
            if WRITE_PAUSE_S:
                _write_all(fd, view[:half])
                time.sleep(WRITE_PAUSE_S)
                view = view[half:]
            _write_all(fd, view)
        finally:
            os.close(fd)


def _write_all(fd: int, view: memoryview) -> None:
    while view:
        n = os.write(fd, view)
        view = view[n:]


__all__ = ["atomic_path", "tmp_name", "write_atomic"]
