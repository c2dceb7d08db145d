"""`nervo bench firmware --target cortex-m4|cortex-m0plus [--gait G] --json`: instructions per
control tick.

Builds firmware/bench/bench_tick.c with a gait baked in (nervo export's header), runs it under
`qemu-system-arm -icount shift=0` and turns the timer counts it prints into instructions
(docs/bench_firmware.md has the method and its check). cortex-m4 runs on QEMU's mps2-an386;
cortex-m0plus runs on QEMU's microbit, a Cortex-M0 (ARMv6-M, the instruction set of the
OpenRB-150's M0+), built with the OpenRB-150's NV_MAX_JOINTS=12 so it fits the microbit's 16 KB
of RAM. The figure is printed beside the budget of a board: its clock over the control rate.

cortex-m7 is built (text/data/bss) but not run: mps2-an500 (M7) has another memory map than the
linker script here.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import NamedTuple

from nervo.host.atomic import write_atomic
from nervo.host.errors import NervoError
from nervo.host.gait.bench_gait import bench_gait
from nervo.host.gait.gait_header import header_text
from nervo.host.gait.gait_image import read_checked_image

ROOT = Path(__file__).resolve().parents[2]
BM_DIR = ROOT / "firmware" / "hal" / "baremetal"
BENCH_SRC = ROOT / "firmware" / "bench" / "bench_tick.c"

TARGETS = ("cortex-m4", "cortex-m0plus", "cortex-m7")


class Machine(NamedTuple):
    """A QEMU machine a target's bench image runs on."""
    qemu: str                      # -M
    what: str
    ld: str                        # linker script in firmware/hal/baremetal
    uart: str                      # UART driver beside startup_mps2.c and syscalls.c
    defines: tuple[str, ...]
    timer_hz: int                  # the timer the image reads, in QEMU's virtual time
    timer: str


# With -icount shift=0 one guest instruction is 1 ns of QEMU's virtual clock.
MACHINES = {
    "cortex-m4": Machine("mps2-an386", "Cortex-M4 (ARMv7E-M)", "mps2_an386.ld", "uart_cmsdk.c",
                         (), 25_000_000, "CMSDK APB timer 0 at the 25 MHz peripheral clock"),
    "cortex-m0plus": Machine("microbit", "nRF51822 Cortex-M0 (ARMv6-M, the M0+'s instruction set)",
                             "nrf51_microbit.ld", "uart_nrf51.c",
                             ("-DNV_BENCH_MICROBIT=1", "-DNV_MAX_JOINTS=12u"), 16_000_000,
                             "nRF51 TIMER0 at 16 MHz"),
}
MEASURED_TARGETS = tuple(MACHINES)

# Board clocks (the boards the project has a port for, plus the QEMU model itself).
BOARDS: dict[str, tuple[int, str]] = {
    "openrb150": (48_000_000, "ROBOTIS OpenRB-150, SAMD21 Cortex-M0+ at 48 MHz"),
    "teensy41": (600_000_000, "Teensy 4.1, i.MX RT1062 Cortex-M7 at 600 MHz"),
    "esp32": (240_000_000, "ESP32, Xtensa LX6 at 240 MHz"),
    "mps2-an386": (25_000_000, "ARM MPS2 AN386 FPGA image, Cortex-M4 at 25 MHz (what QEMU models)"),
}
DEFAULT_BOARD = "openrb150"   # the smallest board the project supports: the budget that binds
DEFAULT_RATE_HZ = 200.0

KNOWN_LOOP_INSNS_PER_ITER = 2                             # subs + bne

WARN = ["-Wall", "-Wextra", "-Werror", "-Wno-missing-field-initializers"]


class BenchError(NervoError, RuntimeError):
    """A tool is missing or a step failed; the text says which and what to do."""


def _tool(name: str, apt: str) -> str:
    path = shutil.which(name)
    if path is None:
        raise BenchError(f"{name} not found. Install it with: apt-get install -y {apt}")
    return path


def build_image(target: str, header: Path, out_elf: Path, *, ticks: int, opt: str = "O2") -> Path:
    """Compile the bench image for `target` with the gait header `header`."""
    cc = _tool("arm-none-eabi-gcc", "gcc-arm-none-eabi libnewlib-arm-none-eabi")
    m = MACHINES.get(target, MACHINES["cortex-m4"])   # cortex-m7: built on the M4's layout
    core = sorted(str(p) for p in (ROOT / "firmware" / "core").glob("*.c"))
    bm = [str(BM_DIR / f) for f in ("startup_mps2.c", m.uart, "syscalls.c")]
    cmd = [cc, "-std=c11", f"-{opt}", *WARN, f"-mcpu={target}", "-mthumb", "-mfloat-abi=soft",
           f"-I{ROOT / 'firmware' / 'core'}", f"-I{ROOT / 'firmware' / 'hal'}", f"-I{BM_DIR}",
           f"-I{header.parent}", f"-DNV_BENCH_TICKS={int(ticks)}u", *m.defines,
           "--specs=nano.specs", "-nostartfiles", "-T", str(BM_DIR / m.ld), "-Wl,--gc-sections",
           "-o", str(out_elf), str(BENCH_SRC), *core, *bm]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise BenchError(f"building the bench image for {target} failed:\n{r.stderr.strip()}")
    return out_elf


def image_size(elf: Path) -> dict:
    size = _tool("arm-none-eabi-size", "binutils-arm-none-eabi")
    r = subprocess.run([size, str(elf)], capture_output=True, text=True, check=True)
    text, data, bss = (int(v) for v in r.stdout.splitlines()[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


def run_qemu(elf: Path, *, machine: str = "mps2-an386", icount_shift: int | None = 0,
             timeout_s: float = 120.0) -> dict:
    """Run a bench image on a QEMU machine; the NVBENCH line's fields as ints."""
    qemu = _tool("qemu-system-arm", "qemu-system-arm")
    cmd = [qemu, "-M", machine, "-nographic", "-monitor", "none", "-serial", "stdio",
           "-semihosting-config", "enable=on,target=native"]
    if icount_shift is not None:
        cmd += ["-icount", f"shift={icount_shift}"]
    cmd += ["-kernel", str(elf)]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise BenchError(f"the bench image did not finish in {timeout_s:g} s under QEMU") from None
    line = next((ln for ln in r.stdout.splitlines() if ln.startswith("NVBENCH ")), None)
    if r.returncode != 0 or line is None:
        raise BenchError(f"the bench image failed under QEMU (exit {r.returncode}): "
                         f"{(line or r.stdout + r.stderr).strip()[:400]}")
    return {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", line)}


def instructions(fields: dict, timer_hz: int = 25_000_000) -> dict:
    """Timer counts -> instructions, with the known-loop check (docs/bench_firmware.md)."""
    per_count = 1e9 / timer_hz   # instructions a timer count: 40 at 25 MHz, 62.5 at 16 MHz
    iters = fields["loop_k2"] - fields["loop_k1"]
    expected = KNOWN_LOOP_INSNS_PER_ITER * iters
    measured = round((fields["loop_k2_counts"] - fields["loop_k1_counts"]) * per_count)
    ticks = fields["ticks"]
    per_tick = (fields["full_counts"] - fields["empty_counts"]) * per_count / ticks
    return {
        "instructions_per_tick": round(per_tick, 1),
        "instructions_per_count": per_count,
        # one timer count either side of each timed run
        "resolution_instructions_per_tick": round(2 * per_count / ticks, 2),
        "known_loop": {"iterations": iters, "expected_instructions": expected,
                       "measured_instructions": measured,
                       "ok": abs(measured - expected) <= per_count},
        "loop_overhead_instructions_per_tick":
            round(fields["empty_counts"] * per_count / ticks, 1),
    }


def budget(instructions_per_tick: float | None, clock_hz: float, rate_hz: float) -> dict:
    b = clock_hz / rate_hz
    frac = None if instructions_per_tick is None else round(instructions_per_tick / b, 4)
    return {"board_clock_hz": int(clock_hz), "rate_hz": rate_hz,
            "budget_instructions_per_tick": int(b), "fraction_of_budget": frac}


def bench_gait_bytes(gait_path, height: int, seed: int, step_us: int) -> tuple[bytes, dict]:
    """Image bytes (from the file, checked, or the default generated gait) and a description."""
    if gait_path is not None:
        data, image = read_checked_image(gait_path)
        source = str(gait_path)
    else:
        image, _ = bench_gait(height=height, seed=seed, step_us=step_us)
        data = image.to_bytes()
        source = f"generated: random height-{height} programs, seed {seed}"
    code = sum(len(p) for p in image.programs)
    return data, {"source": source, "body": image.body_name, "joints": image.n_joints,
                  "neurons": image.n_neurons, "terminals": image.n_terminals,
                  "image_bytes": len(data), "program_bytes": code, "step_us": image.step_us}


def run_bench(*, target: str = "cortex-m4", gait=None, height: int = 10, seed: int = 0,
              ticks: int = 200, rate_hz: float = DEFAULT_RATE_HZ, board: str = DEFAULT_BOARD,
              clock_hz: float | None = None, opt: str = "O2", build_dir=None) -> dict:
    if not BENCH_SRC.is_file():
        raise BenchError(f"{BENCH_SRC} not found: nervo bench firmware runs from a source checkout")
    if target not in TARGETS:
        raise BenchError(f"unknown target {target!r}: choose one of {', '.join(TARGETS)}")
    if board not in BOARDS:
        raise BenchError(f"unknown board {board!r}: choose one of {', '.join(BOARDS)}")
    step_us = int(round(1e6 / rate_hz))
    data, gait_info = bench_gait_bytes(gait, height, seed, step_us)
    clock = float(clock_hz) if clock_hz else float(BOARDS[board][0])
    with tempfile.TemporaryDirectory(prefix="nervo-bench-") as tmp:
        work = Path(build_dir) if build_dir else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        header = work / "bench_gait.h"
        write_atomic(header, header_text(data, source=gait_info["source"],
                                         body_name=gait_info["body"],
                                         n_joints=gait_info["joints"],
                                         n_terminals=gait_info["terminals"],
                                         step_us=gait_info["step_us"]))
        elf = build_image(target, header, work / f"bench_{target}.elf", ticks=ticks, opt=opt)
        size = image_size(elf)
        report = {"target": target, "board": board, "gait": gait_info, "image_size": size,
                  "opt": opt}
        if target in MEASURED_TARGETS:
            mach = MACHINES[target]
            fields = run_qemu(elf, machine=mach.qemu)
            m = instructions(fields, mach.timer_hz)
            if not m["known_loop"]["ok"]:
                raise BenchError("the known-loop check failed: QEMU counted "
                                 f"{m['known_loop']['measured_instructions']} instructions for a "
                                 f"loop of {m['known_loop']['expected_instructions']}; is this "
                                 "QEMU honouring -icount shift=0?")
            report.update(instructions_per_tick=m["instructions_per_tick"], ticks=ticks,
                          # CRC-32 of the CPG state and the targets after the timed ticks: the
                          # same on every target, since the arithmetic is bit-exact
                          state_crc=fields["state_crc"],
                          measured=True, machine=mach.qemu, method={
                              "how": f"qemu-system-arm -M {mach.qemu} ({mach.what}) -icount "
                                     "shift=0 (1 ns of virtual time per instruction), "
                                     f"{mach.timer} = {m['instructions_per_count']:g} "
                                     "instructions per count; N ticks minus N calls of an "
                                     "empty function",
                              **{k: v for k, v in m.items() if k != "instructions_per_tick"}})
        else:
            report.update(instructions_per_tick=None, ticks=0, measured=False,
                          method={"how": f"built only: no QEMU machine here runs the {target} "
                                         "image (mps2-an500 has another memory map); image_size "
                                         "is the whole bench image"})
        report.update(budget(report["instructions_per_tick"], clock, rate_hz))
        report["budgets"] = {name: budget(report["instructions_per_tick"], hz, rate_hz)
                             for name, (hz, _) in BOARDS.items()}
    return report
