"""tools/board_ram.py on the OpenRB-150 image `make boards` linked: the check passes with the
board's numbers, fails with a clear line when the stack gap or the worst case does not fit, and
the worst case covers the deepest frames of the tick and the loader."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
OB = ROOT / "build" / "boards" / "openrb150"
ELF = OB / "nervo.elf"
pytestmark = pytest.mark.skipif(not ELF.is_file(), reason="make boards has not built the image")


def run(*extra, out=None):
    cmd = [sys.executable, str(ROOT / "tools" / "board_ram.py"), "--elf", str(ELF), "--name",
           "openrb150", "--ram-start", "0x20000000", "--stack-top", "__StackTop", "--ram-end",
           "end", "--su", str(OB / "nervo"), *extra]
    if out is not None:
        cmd += ["--out", str(out)]
    return subprocess.run(cmd, capture_output=True, text=True)


def test_the_board_fits_and_the_bound_covers_the_deep_paths(tmp_path):
    r = run("--min-stack", "4096", "--heap-reserve", "512", out=tmp_path / "ram.json")
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads((tmp_path / "ram.json").read_text())
    assert rep["stack_room_bytes"] >= 4096
    assert rep["stack_worst_case_bytes"] + 512 <= rep["stack_room_bytes"]
    st = rep["stack_analysis"]
    assert st["problems"] == []
    assert st["main_path"][:3] == ["Reset_Handler", "main", "loop"]
    su = {ln.rsplit("\t", 2)[0].rsplit(":", 1)[1]: int(ln.split("\t")[1])
          for f in (OB / "nervo").rglob("*.su") for ln in f.read_text().splitlines()}
    # the bound is at least the RK4 step's and the loader's own frames
    assert st["main_bytes"] > su["nv_cpg_step"] and st["main_bytes"] > su["build_on_stack"]


def test_a_gap_or_a_bound_that_does_not_fit_fails_with_a_reason():
    r = run("--min-stack", "65536")
    assert r.returncode == 1 and "below 65536" in r.stdout
    r = run("--min-stack", "0", "--heap-reserve", "100000")
    assert r.returncode == 1 and "bytes of stack and heap" in r.stdout
