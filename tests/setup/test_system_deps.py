"""tools/system-deps: installs the Debian packages of tools/debian-packages.txt as root, or
stops at once with the one apt-get line to run (checked with fake dpkg-query, id and apt-get
on PATH)."""
import os
import stat
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tools" / "system-deps"
PACKAGES = [line.split("#")[0].strip() for line in
            (ROOT / "tools" / "debian-packages.txt").read_text().splitlines()
            if line.split("#")[0].strip()]


def _fake(bin_dir: Path, name: str, body: str) -> None:
    p = bin_dir / name
    p.write_text("#!/bin/sh\n" + body + "\n")
    p.chmod(p.stat().st_mode | stat.S_IXUSR)


def _run(tmp_path, *, missing: set, uid: int):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    log = tmp_path / "apt.log"
    cases = "".join(f'  {p}) exit 1;;\n' for p in sorted(missing))
    _fake(bin_dir, "dpkg-query",
          f'for a in "$@"; do pkg="$a"; done\ncase "$pkg" in\n{cases}  *) printf "install ok installed";;\nesac')
    _fake(bin_dir, "id", f'echo {uid}')
    _fake(bin_dir, "apt-get", f'echo "$@" >> {log}')
    _fake(bin_dir, "sudo", "exit 1")          # no password-less sudo
    env = dict(os.environ, PATH=f"{bin_dir}:/usr/bin:/bin")
    r = subprocess.run(["bash", str(SCRIPT)], env=env, capture_output=True, text=True,
                       timeout=30)
    return r, (log.read_text() if log.exists() else "")


def test_nothing_missing_does_nothing(tmp_path):
    r, apt = _run(tmp_path, missing=set(), uid=0)
    assert r.returncode == 0 and apt == ""


def test_as_root_the_missing_packages_are_installed(tmp_path):
    r, apt = _run(tmp_path, missing={"qemu-system-arm", "clang"}, uid=0)
    assert r.returncode == 0, r.stderr
    update, install = apt.splitlines()
    assert update == "update"
    assert install.startswith("install -y") and set(install.split()[-2:]) == \
        {"qemu-system-arm", "clang"}


def test_as_a_user_it_stops_with_the_line_to_run(tmp_path):
    r, apt = _run(tmp_path, missing={"socat"}, uid=1000)
    assert r.returncode == 1 and apt == ""
    assert "missing Debian packages: socat" in r.stderr
    assert "apt-get install -y --no-install-recommends socat" in r.stderr


def test_ci_and_make_use_the_one_list():
    assert "tools/system-deps" in (ROOT / ".ci" / "run").read_text()
    make = (ROOT / "Makefile").read_text()
    assert "tools/system-deps" in make and "test: system-deps" in make
    assert "demo: system-deps" in make
    assert {"gcc-arm-none-eabi", "qemu-system-arm", "libosmesa6", "clang"} <= set(PACKAGES)
