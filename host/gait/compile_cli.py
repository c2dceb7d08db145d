"""`nervo compile GAIT --target T [--json]`: sizes and costs of a gait image's programs.

GAIT is a gait image file, or an evolution run directory (its best individual is compiled, built
with the run's settings from its run.json; a run of an earlier release without one needs --body;
--out writes the image).
"""
from __future__ import annotations

import json
from pathlib import Path
from nervo.host.errors import InputError
from nervo import _nvcore
from nervo.host.bodies.manifest import ManifestError, load_manifest
from nervo.host.cli_args import int_range, output_file
from nervo.host.gait import gait_build
from nervo.host.gait.gait_image import check_image_bytes

# The bytecode is the same on every target: the target only names where it will run, and is
# checked so a typo is caught. The image's limits are nv_vm.h's, the same everywhere.
TARGETS = ("native", "cortex-m0plus", "cortex-m4", "cortex-m7")
MAX_STEP_US = 1_000_000   # NV_MAX_STEP_US of firmware/core: the CPG refuses a longer step


def compile_report(image, target: str) -> dict:
    """image bytes, per-program ops and bytes (from the C verifier), worst-case ops per tick."""
    progs = []
    for k, code in enumerate(image.programs):
        code = bytes(code)
        if not code:
            progs.append({"neuron": k, "bytes": 0, "ops": 0, "max_depth": 0})
            continue
        err, text, n_ops, depth, offset = _nvcore.vm_verify(code, image.n_terminals)
        if err:
            raise ValueError(f"program {k} is refused by the VM verifier: {text} at byte {offset}")
        progs.append({"neuron": k, "bytes": len(code), "ops": int(n_ops), "max_depth": int(depth)})
    return {
        "target": target,
        "body": image.body_name,
        "image_bytes": len(image.to_bytes()),
        "program_bytes": sum(p["bytes"] for p in progs),
        "ops_per_program": [p["ops"] for p in progs],
        # no branches in the VM: every op of every program runs on every tick
        "worst_case_ops_per_tick": sum(p["ops"] for p in progs),
        "programs": progs,
    }


def _save_checked(image, path) -> None:
    """Write `image` to `path` only if the firmware's loader accepts it."""
    check_image_bytes(image.to_bytes(), str(path))
    image.save(path)


def cmd_compile(args) -> int:
    if args.target not in TARGETS:
        raise InputError(f"unknown --target {args.target!r}: choose one of {', '.join(TARGETS)}")
    src = Path(args.gait)
    sizes = None
    if src.is_dir() and (src / gait_build.RUN_FILE).is_file():
        # a run with its settings (run.json, any body): built as its evaluator builds it;
        # --body, --step-us would only contradict the run
        try:
            image = gait_build.run_gait(src)
        except (ManifestError, ValueError) as exc:
            raise InputError(str(exc)) from None
        if args.out:
            _save_checked(image, args.out)
    elif src.is_dir():
        if not args.body:
            raise InputError(f"{src} is a run directory: give --body BODY to build its gait image")

        try:
            manifest = load_manifest(args.body)
            image, sizes = gait_build.gait_from_run(src, manifest, step_us=args.step_us)
        except (ManifestError, ValueError) as exc:
            raise InputError(str(exc)) from None
        if args.out:
            _save_checked(image, args.out)
    else:
        image = gait_build.load_gait(src)
    try:
        report = compile_report(image, args.target)
    except ValueError as exc:
        raise InputError(f"{src}: {exc}") from None
    if sizes is not None:
        report["before"] = {"full_tree_bytes": sum(s.full_bytes for s in sizes),
                            "full_tree_ops": sum(s.full_ops for s in sizes),
                            "dead_code_removed_bytes": sum(s.naive_bytes for s in sizes),
                            "dead_code_removed_ops": sum(s.naive_ops for s in sizes)}
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{report['body']} for {report['target']}: image {report['image_bytes']} bytes, "
              f"programs {report['program_bytes']} bytes")
        print(f"  ops per program: {report['ops_per_program']}")
        print(f"  worst-case ops per tick: {report['worst_case_ops_per_tick']}")
        if sizes is not None:
            b = report["before"]
            print(f"  before: full trees {b['full_tree_bytes']} bytes / {b['full_tree_ops']} ops, "
                  f"dead code removed {b['dead_code_removed_bytes']} bytes / "
                  f"{b['dead_code_removed_ops']} ops")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("compile", help="program sizes and ops per tick of a gait image")
    p.add_argument("gait", metavar="GAIT", help="gait image file, or an evolution run directory")
    p.add_argument("--target", default="cortex-m0plus", choices=TARGETS)
    p.add_argument("--body", help="body of a run directory without run.json (name or manifest path)")
    p.add_argument("--step-us", type=int_range(1, MAX_STEP_US), default=1000,
                   help=f"control period for the image of a run without run.json, 1..{MAX_STEP_US} us "
                        f"(default 1000)")
    p.add_argument("--out", type=output_file, help="write the run's gait image here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_compile)
