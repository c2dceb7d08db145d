#!/usr/bin/env python3
"""RAM of a linked board image, and the check `make boards` runs on it.

    tools/board_ram.py --elf build/boards/openrb150/nervo.elf --ram-start 0x20000000 \\
        --stack-top __StackTop --ram-end end --min-stack 4096 --su build/boards/openrb150/nervo

The stack is what the static data leaves: from the end of .bss (--ram-end, a linker symbol) to
the top of the stack (--stack-top). That gap must be at least --min-stack bytes. With --su the
worst-case stack depth is worked out too (tools/stack_depth.py: -fstack-usage over the call
graph), and it must fit in the gap with --heap-reserve bytes left for the heap the vendor's core
takes (its USB stack allocates at enumeration). Writes the figures to --out as JSON; exits 1
with a one-line reason when the image does not fit. docs/boards/<board>.md quote these figures.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import stack_depth  # noqa: E402


def sym(elf: Path, name: str, nm: str = "arm-none-eabi-nm") -> int:
    out = subprocess.run([nm, str(elf)], capture_output=True, text=True, check=True).stdout
    for ln in out.splitlines():
        parts = ln.split()
        if len(parts) == 3 and parts[2] == name:
            return int(parts[0], 16)
    raise SystemExit(f"error: {elf} has no symbol {name}: is it the right linker script?")


def sections(elf: Path) -> dict[str, int]:
    out = subprocess.run(["arm-none-eabi-size", str(elf)], capture_output=True, text=True,
                         check=True).stdout.splitlines()[1].split()
    return {"text": int(out[0]), "data": int(out[1]), "bss": int(out[2])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--elf", required=True, type=Path)
    ap.add_argument("--name", required=True)
    ap.add_argument("--ram-start", type=lambda v: int(v, 0), required=True)
    ap.add_argument("--stack-top", required=True, help="linker symbol of the stack's top")
    ap.add_argument("--ram-end", required=True, help="linker symbol of the end of .bss")
    ap.add_argument("--min-stack", type=int, default=0)
    ap.add_argument("--heap-reserve", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="write the figures here as JSON")
    ap.add_argument("--su", type=Path, default=None,
                    help="folder of .su files: also work out the worst-case stack depth")
    a = ap.parse_args(argv)
    top, end = sym(a.elf, a.stack_top), sym(a.elf, a.ram_end)
    rep = {"board": a.name, **sections(a.elf), "static_ram_bytes": end - a.ram_start,
           "stack_room_bytes": top - end, "min_stack_bytes": a.min_stack,
           "heap_reserve_bytes": a.heap_reserve}
    if a.su is not None:
        st = stack_depth.analyse(a.elf, a.su)
        rep["stack_worst_case_bytes"] = st["worst_case_bytes"]
        rep["stack_analysis"] = st
    if a.out is not None:
        a.out.write_text(json.dumps(rep, indent=1) + "\n")
    line = (f"{a.name}: text {rep['text']}  data {rep['data']}  bss {rep['bss']}  "
            f"stack room {rep['stack_room_bytes']} B")
    if "stack_worst_case_bytes" in rep:
        line += (f", worst-case stack {rep['stack_worst_case_bytes']} B "
                 f"(+ {a.heap_reserve} B heap)")
    print(line)
    if rep["stack_room_bytes"] < a.min_stack:
        print(f"error: {a.name} leaves {rep['stack_room_bytes']} bytes of RAM for the stack, "
              f"below {a.min_stack}: cut static RAM (nv_app.h buffers, NV_MAX_JOINTS)")
        return 1
    if "stack_worst_case_bytes" in rep:
        st = rep["stack_analysis"]
        if st["problems"]:
            print(f"error: {a.name} stack analysis is not a bound: " + "; ".join(st["problems"]))
            return 1
        need = rep["stack_worst_case_bytes"] + a.heap_reserve
        if need > rep["stack_room_bytes"]:
            print(f"error: {a.name} needs {need} bytes of stack and heap, has "
                  f"{rep['stack_room_bytes']}: path " + " > ".join(st["main_path"]))
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
