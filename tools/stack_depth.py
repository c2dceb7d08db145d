#!/usr/bin/env python3
"""Worst-case stack depth of a linked Cortex-M firmware, from its call graph.

    tools/stack_depth.py --elf build/boards/openrb150/nervo.elf --su build/boards/openrb150/nervo

Each function's own frame is what GCC's -fstack-usage wrote for it (the .su files under --su:
the project's sources are built with it) or, for code built without it (the vendor's core,
libgcc, newlib), what its prologue reserves: push {...} (4 bytes a register) plus sub sp, #n
(also through a literal: ldr rX, =-n; add sp, rX). The call graph comes from the disassembly
of the linked ELF: bl, and b to another function (a tail call). An indirect call (blx rN) is
charged the deepest function it can reach, from INDIRECT_RULES below (read from the sources);
a caller no rule names is charged the deepest address-taken function and reported.

The figure is the deepest path from the reset handler (the main program) plus every distinct
interrupt handler of the vector table once, each with its 32-byte exception frame: handlers of
different priorities nest, and none preempts itself. A cycle in the graph (recursion not in
KNOWN_RECURSION), a frame whose size is not static or an unresolved indirect call is reported;
the figure is then no bound and the tool exits with 2. docs/boards/openrb150.md.
"""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

FUNC_RE = re.compile(r"^([0-9a-f]+) <(.+)>:$")
INSN_RE = re.compile(r"^\s*([0-9a-f]+):\s+((?:[0-9a-f]{4} ?){1,2})\s+(\S+)\s*(.*)$")
WORD_RE = re.compile(r"^\s*([0-9a-f]+):\s+([0-9a-f]{8})\s+\.word\s+0x([0-9a-f]+)")
TARGET_RE = re.compile(r"^([0-9a-f]+) <([^>+]+)(?:\+0x[0-9a-f]+)?>")
EXC_FRAME = 32   # r0-r3, r12, lr, pc, xpsr pushed on exception entry (no FPU context on M0+)

# What each indirect call can reach, by caller (regular expressions over symbol names, C++
# names mangled). Read from the sources: the link server calls the app's callbacks
# (nv_link_server_ops_t in nv_app.c), nv_slots its storage ops and nv_dxl its port ops (both
# set in nv_app.c); the Arduino core's Print/Stream/HardwareSerial virtuals reach the methods
# of the stream classes the image has (Uart, Serial_, TwoWire); PluggableUSB reaches the CDC
# module (Serial_), USBDeviceClass the endpoint handler objects, USB_Handler the device
# handler, __libc_init_array the static constructors. EIC_Handler calls the pin-interrupt
# callbacks of attachInterrupt, which this firmware never attaches; the TM-clone helpers call
# nothing here. A caller with an indirect call that no rule names is charged the deepest
# address-taken function and reported.
VIRTUALS = r"\d+(write|read|peek|available|availableForWrite|flush)E"
CONCRETE = ("4Uart", "7Serial_", "7arduino7TwoWire")
INDIRECT_RULES = [
    (r"^nv_link_server\.c:", r"^(cb_\w+|nv_app_command)$"),
    (r"^nv_slots\.c:", r"^(st_read|st_write)$"),
    (r"^nv_dxl\.c:", r"^port_(read|write|time)$"),
    (r"^_ZN7arduino13PluggableUSB_",
     r"^_ZN7Serial_(12getInterface|12getShortName|5setup|13getDescriptor)"),
    (r"^_ZN14USBDeviceClass", r"^_ZN26DoubleBufferedEPOutHandler"),
    (r"^USB_Handler$", r"^UDD_Handler$"),
    (r"^__libc_init_array$", r"^_GLOBAL__sub_I_"),
    (r"^(EIC_Handler|register_tm_clones|deregister_tm_clones)$", r"(?!)"),
    # a base-class method (Print, Stream) may reach any stream class's virtuals; a method of
    # a concrete class calls virtuals on its own object
    (r"^_ZN(7arduino6Stream|7arduino5Print)", "^_ZN(" + "|".join(CONCRETE) + ")" + VIRTUALS),
    (r"^_ZN7Serial_4peekEv$", r"^_ZN7Serial_4readEv$"),   # peek() { ... read(); }
    # a method of a concrete stream class calls its own other overloads virtually
    # (write(c) -> write(&c, 1), begin(baud) -> begin(baud, SERIAL_8N1), requestFrom(a, n) ->
    # requestFrom(a, n, true), endTransmission() -> endTransmission(true)); TwoWire's
    # onReceive/onRequest callbacks are never set here
] + [("^_ZN" + c + r"(\d+)", "OVERLOAD") for c in CONCRETE]
# Recursion the sources bound: reported as a note, not a failure.
KNOWN_RECURSION = {
    "_ZN6SERCOM21startTransmissionWIREEh23SercomWireReadWriteFlag":
        "SERCOM::startTransmissionWIRE restarts itself on I2C arbitration loss, which the "
        "board's single-master bus never has",
}


def symbols(elf: Path, nm: str) -> dict[int, str]:
    out = subprocess.run([nm, "--defined-only", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    funcs = {}
    for ln in out.splitlines():
        parts = ln.split()
        if len(parts) == 3 and parts[1] in "Tt":
            funcs[int(parts[0], 16) & ~1] = parts[2]
    return funcs


def read_su(su_root: Path | None) -> dict[str, tuple[int, str]]:
    """function name -> (bytes, qualifier) from GCC's .su files (C names only)."""
    out: dict[str, tuple[int, str]] = {}
    if su_root is None:
        return out
    for f in su_root.rglob("*.su"):
        for ln in f.read_text().splitlines():
            loc, size, qual = ln.rsplit("\t", 2)
            name = loc.rsplit(":", 1)[1]
            if re.fullmatch(r"[A-Za-z_]\w*", name):
                old = out.get(name, (0, ""))
                out[name] = max(old, (int(size), qual))
    return out


def parse(dis: str):
    """Functions: addr -> {name, frame, calls (addrs), indirect (bool)}; words: addr -> value."""
    funcs: dict[int, dict] = {}
    words: dict[int, int] = {}
    cur = None
    for ln in dis.splitlines():
        m = FUNC_RE.match(ln)
        if m:
            cur = {"name": m.group(2), "push": 0, "sub": 0, "calls": set(), "indirect": False,
                   "pending_lit": {}, "lit_sub": [], "dynamic": False}
            funcs[int(m.group(1), 16)] = cur
            continue
        m = WORD_RE.match(ln)
        if m:
            words[int(m.group(1), 16)] = int(m.group(3), 16)
            continue
        m = INSN_RE.match(ln)
        if not m or cur is None:
            continue
        op, args = m.group(3), m.group(4)
        if op == "push":
            regs = args.strip("{} ").split(",")
            n = 0
            for r in regs:
                r = r.strip()
                if "-" in r:
                    a, b = r.split("-")
                    n += int(b[1:]) - int(a[1:]) + 1
                elif r:
                    n += 1
            cur["push"] += 4 * n
        elif op in ("sub", "sub.w", "subw") and args.startswith("sp,") and "#" in args:
            cur["sub"] += int(args.split("#")[1].split()[0].rstrip(";"), 0)
        elif op == "ldr" and "[pc" in args:
            reg = args.split(",")[0].strip()
            lit = re.search(r"[;@]\s*\(([0-9a-f]+)", args)
            if lit:
                cur["pending_lit"][reg] = int(lit.group(1), 16)
        elif op == "add" and args.startswith("sp,") and "#" not in args:
            reg = args.split(",")[1].strip()
            if reg in cur["pending_lit"]:
                cur["lit_sub"].append(cur["pending_lit"][reg])
            else:
                cur["dynamic"] = True
        elif op in ("mov", "movs") and args.replace(" ", "").startswith("sp,"):
            pass   # restoring sp from the frame pointer in the epilogue
        elif op in ("bl", "blx", "b", "b.n", "b.w", "bcc", "bcs"):
            t = TARGET_RE.match(args)
            if t:
                if op.startswith("b") and op not in ("bl", "blx"):
                    # a branch inside the function is not a call; one to another symbol is a
                    # tail call, resolved below against the function table
                    cur["calls"].add(("tail", int(t.group(1), 16)))
                else:
                    cur["calls"].add(("call", int(t.group(1), 16)))
            elif op == "blx":
                cur["indirect"] = True
    return funcs, words


def frames(funcs: dict, words: dict) -> None:
    for f in funcs.values():
        extra = 0
        for lit in f["lit_sub"]:
            v = words.get(lit)
            if v is None:
                f["dynamic"] = True
                continue
            v = v - (1 << 32) if v & 0x80000000 else v
            if v < 0:
                extra += -v
        f["frame"] = f["push"] + f["sub"] + extra


def analyse(elf: Path, su_root: Path | None, prefix: str = "arm-none-eabi-") -> dict:
    dis = subprocess.run([prefix + "objdump", "-d", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    funcs, words = parse(dis)
    frames(funcs, words)
    su = read_su(su_root)
    for f in funcs.values():
        s = su.get(f["name"])
        f["su"] = s[0] if s else None
        if s:
            # GCC's own figure for the function it compiled: it knows frames the prologue
            # scan cannot read (a literal it did not decode)
            f["frame"] = s[0]
            f["dynamic"] = "dynamic" in s[1] and "bounded" not in s[1]
    starts = sorted(funcs)
    srcfile = source_files(elf, prefix)

    def owner(addr: int):
        # the function whose range holds addr (targets are function starts or inside one)
        import bisect
        i = bisect.bisect_right(starts, addr) - 1
        return starts[i] if i >= 0 else None

    for a, f in funcs.items():
        calls = set()
        for kind, t in f["calls"]:
            o = owner(t)
            if o is None or (kind == "tail" and o == a):
                continue
            if kind == "tail" and t != o:
                continue   # a branch into the middle of another function: not a tail call
            calls.add(o)
        f["callees"] = calls
    # functions whose address the image stores: the candidates of every indirect call
    taken = {v & ~1 for v in words.values() if v & 1 and (v & ~1) in funcs}
    vec = vectors(elf, prefix)
    taken -= set(vec.values())
    memo: dict[int, tuple[int, list]] = {}
    problems: list[str] = []
    notes: set[str] = set()
    onpath: set[int] = set()

    def depth(a: int) -> tuple[int, list]:
        if a in memo:
            return memo[a]
        if a in onpath:
            n = funcs[a]["name"]
            if n in KNOWN_RECURSION:
                notes.add(KNOWN_RECURSION[n])
            else:
                problems.append(f"recursion through {n}")
            return 0, []
        onpath.add(a)
        f = funcs[a]
        if f["dynamic"]:
            problems.append(f"{f['name']}: frame size not static")
        best, path = 0, []
        targets = set(f["callees"])
        if f["indirect"]:
            key = f"{srcfile.get(a, '')}:{f['name']}"
            rule = next((c for r, c in INDIRECT_RULES if re.search(r, f["name"]) or
                         re.search(r, key)), None)
            if rule == "OVERLOAD":
                m = re.match(r"^(_ZN(?:" + "|".join(CONCRETE) + r"))(\d+)", f["name"])
                cls, ln = m.group(1), int(m.group(2))
                meth = f["name"][len(cls):len(cls) + len(m.group(2)) + ln]
                rule = "^" + re.escape(cls + meth) + "E"
            if rule is None:
                problems.append(f"{f['name']}: indirect call with no rule, charged the deepest "
                                "address-taken function")
                targets |= taken - {a}
            else:
                targets |= {b for b, g in funcs.items() if b != a and re.search(rule, g["name"])}
        for c in targets:
            d, p = depth(c)
            if d > best:
                best, path = d, p
        onpath.discard(a)
        memo[a] = (f["frame"] + best, [f["name"]] + path)
        return memo[a]

    reset = vec.get("Reset_Handler") or next(a for a, f in funcs.items()
                                             if f["name"] == "Reset_Handler")
    main_d, main_p = depth(reset)
    # Interrupts nest when their priorities differ (the SAMD21 core sets USB and EIC to 0,
    # SysTick to 2, the SERCOMs to 3), and a handler never preempts itself: a chain of nested
    # handlers holds each at most once. The bound charges every distinct handler once, each
    # with its 32-byte exception frame.
    handlers = {a: n for n, a in vec.items() if n != "Reset_Handler" and a in funcs}
    isr = sorted(((depth(a)[0] + EXC_FRAME, n) for a, n in handlers.items()), reverse=True)
    isr_bytes = sum(d for d, _ in isr)
    return {"main_bytes": main_d, "main_path": main_p, "isr_bytes": isr_bytes,
            "isr_deepest": isr[:4], "handlers": len(isr), "exception_frame_bytes": EXC_FRAME,
            "worst_case_bytes": main_d + isr_bytes,
            "indirect_candidates": len(taken), "problems": sorted(set(problems)),
            "notes": sorted(notes)}


def source_files(elf: Path, prefix: str) -> dict[int, str]:
    """Function address -> the base name of its source file (from the debug line info)."""
    out = subprocess.run([prefix + "nm", "-l", "--defined-only", str(elf)], capture_output=True,
                         text=True).stdout
    res = {}
    for ln in out.splitlines():
        m = re.match(r"^([0-9a-f]+) [tT] \S+\t(.+):\d+$", ln)
        if m:
            res[int(m.group(1), 16) & ~1] = Path(m.group(2)).name
    return res


def vectors(elf: Path, prefix: str) -> dict[str, int]:
    """Name -> address of each handler in the vector table at the start of .text."""
    out = subprocess.run([prefix + "objdump", "-s", "-j", ".text", str(elf)], capture_output=True,
                         text=True).stdout
    syms = symbols(elf, prefix + "nm")
    # the vector table opens .text (the SAMD21's linker script puts it first): its first
    # 16 system + 64 interrupt words
    data = bytearray()
    for ln in out.splitlines()[4:]:
        parts = ln.split()
        if len(parts) < 2 or not re.fullmatch(r"[0-9a-f]+", parts[0]):
            continue
        for w in parts[1:5]:
            if re.fullmatch(r"[0-9a-f]{2,8}", w):
                data += bytes.fromhex(w)
        if len(data) >= 4 * 80:
            break
    res: dict[str, int] = {}
    for k in range(1, min(80, len(data) // 4)):
        v = int.from_bytes(data[4 * k:4 * k + 4], "little")
        a = v & ~1
        if v & 1 and a in syms:
            res.setdefault(syms[a], a)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--elf", required=True, type=Path)
    ap.add_argument("--su", type=Path, default=None, help="folder with the .su files")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    r = analyse(a.elf, a.su)
    if a.json:
        print(json.dumps(r))
    else:
        print(f"worst-case stack: {r['worst_case_bytes']} bytes = main {r['main_bytes']} + "
              f"{r['handlers']} interrupt handlers nested {r['isr_bytes']} (with their "
              f"{r['exception_frame_bytes']}-byte frames)")
        print("  main path: " + " > ".join(r["main_path"]))
        print("  deepest handlers: " + ", ".join(f"{n} {d}" for d, n in r["isr_deepest"]))
        for n in r["notes"]:
            print(f"  note: {n}")
        for p in r["problems"]:
            print(f"  warning: {p}")
    return 2 if r["problems"] else 0


if __name__ == "__main__":
    sys.exit(main())
