"""docs/api.md runs: every ```python block, in order, in one namespace, in a scratch folder.
Then what the page claims it did is checked on what its code left behind."""
from __future__ import annotations

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
API_MD = ROOT / "docs/api.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)


def test_every_block_is_found():
    blocks = python_blocks(API_MD.read_text())
    assert len(blocks) == 5
    assert all(b.strip() for b in blocks)


def test_the_api_page_runs(tmp_path, monkeypatch, capsys):
    from nervo.sim.robot.firmware_build import find_firmware

    try:
        find_firmware()
    except Exception as exc:    # no C compiler: the virtual robot cannot run here
        pytest.skip(f"no posix firmware: {exc}")
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": "__api_md__"}
    for k, block in enumerate(python_blocks(API_MD.read_text())):
        code = compile(block, f"docs/api.md block {k + 1}", "exec")
        exec(code, ns)   # noqa: S102 - the documentation's own examples
    out = capsys.readouterr().out
    # evolution: two generations logged, every individual evaluated
    assert [e["generation"] for e in ns["result"].history] == [0, 1]
    assert ns["result"].history[-1]["evaluations"] == 12
    assert "generation 1: best" in out
    # evaluation: three trials of one image
    assert ns["distance_m"].shape == (3, 1)
    # the image on disk is the one evaluated
    assert Path("best.gait").is_file()
    # the virtual robot ran the gait: samples streamed while running, then STOP
    samples = [r for r in ns["records"] if r["kind"] == "sample"]
    assert len(samples) >= 5
    assert {r["state"] for r in samples} & {"running", "soft_start"}
    assert all(len(r["goal_rad"]) == 8 for r in samples)
    assert ns["status"].stop_reason == 1                    # STOP from the host
    assert Path("telemetry.png").read_bytes()[:4] == b"\x89PNG"
    assert "116 4 RW RAM" in out and "180.0 deg" in out
    assert ns["vr"].proc.returncode == 0
    assert os.listdir(tmp_path)
