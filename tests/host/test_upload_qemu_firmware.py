"""`nervo robot info` and `nervo upload` against the bare-metal firmware on qemu-system-arm's
mps2-an386, its link UART (UART1) on a QEMU pty. Built here with the Makefile's flags."""
import json
import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from nervo.host.gait.bench_gait import bench_gait
from nervo.cli import main

ROOT = Path(__file__).resolve().parents[2]
BM = ROOT / "firmware" / "hal" / "baremetal"

pytestmark = pytest.mark.skipif(
    shutil.which("qemu-system-arm") is None or shutil.which("arm-none-eabi-gcc") is None
    or not (BM / "main_mps2.c").is_file(),
    reason="needs qemu-system-arm, arm-none-eabi-gcc and the mps2 firmware port")


@pytest.fixture(scope="module")
def elf(tmp_path_factory):
    out = tmp_path_factory.mktemp("mps2") / "nervo-fw.elf"
    srcs = [BM / f for f in ("startup_mps2.c", "uart_cmsdk.c", "syscalls.c", "hal_mps2.c", "mps2_io.c",
                             "main_mps2.c")]
    srcs += sorted((ROOT / "firmware" / "core").glob("*.c"))
    srcs += sorted((ROOT / "firmware" / "app").glob("*.c"))
    inc = [f"-I{ROOT / d}" for d in ("firmware/core", "firmware/hal", "firmware/app")]
    subprocess.run(["arm-none-eabi-gcc", "-std=c11", "-O2", "-mcpu=cortex-m4", "-mthumb",
                    "-mfloat-abi=soft", *inc, f"-I{BM}", "--specs=nano.specs", "-nostartfiles",
                    "-T", str(BM / "mps2_an386.ld"), "-Wl,--gc-sections", "-o", str(out),
                    *map(str, srcs)], check=True)
    return out


@pytest.fixture
def qemu_port(elf, tmp_path):
    log = tmp_path / "qemu.out"
    with open(log, "wb") as f:
        proc = subprocess.Popen(["qemu-system-arm", "-M", "mps2-an386", "-nographic", "-monitor",
                                 "none", "-semihosting-config", "enable=on,target=native",
                                 "-serial", "stdio", "-serial", "pty", "-serial", "null",
                                 "-kernel", str(elf)], stdout=f, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 20
        port = None
        while port is None and time.monotonic() < end and proc.poll() is None:
            m = re.search(r"(/dev/pts/\d+) \(label serial1\)", log.read_text(errors="replace"))
            if m:
                port = m.group(1)
            else:
                time.sleep(0.05)
        assert port, f"QEMU gave no pty for UART1: {log.read_text(errors='replace')}"
        yield port
    finally:
        proc.terminate()
        proc.wait(5)


def test_info_and_upload_over_the_qemu_link_uart(qemu_port, tmp_path, capsys):
    image, _ = bench_gait(height=4, seed=5)
    gait = tmp_path / "g.nvg"
    image.save(gait)
    assert main(["robot", "info", "--port", qemu_port, "--json", "--timeout", "2"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["board"] == "mps2-an386" and d["active_slot"] is None
    assert main(["upload", str(gait), "--port", qemu_port, "--json", "--timeout", "2"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["board"] == "mps2-an386" and rep["active_slot"] == rep["slot"] == 0
    assert rep["firmware_body_hash"] == f"0x{image.body_hash:08X}"
    assert main(["robot", "info", "--port", qemu_port, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["joints"] == 8 and d["slots"][0]["bytes"] == gait.stat().st_size
