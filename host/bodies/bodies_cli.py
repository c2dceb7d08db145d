"""`nervo bodies [--json]`: the bodies shipped in bodies/, from their manifests (no simulator)."""
from __future__ import annotations

import json
from nervo.host.errors import InputError
from nervo.host.bodies.manifest import ManifestError, available_bodies, load_manifest


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "bodies", help="list the bodies: joints, neurons, terminals",
        description="List the bodies in bodies/ with their joints (oscillator order), neurons, "
                    "feet, fall rule and terminal counts, read from each manifest.json.")
    p.add_argument("--json", action="store_true", help="print the manifests as JSON")
    p.add_argument("--terminals", action="store_true",
                   help="also list each body's terminal names, in order")
    p.set_defaults(func=run)


def run(args) -> int:
    names = available_bodies()
    if not names:
        raise InputError("no bodies found: bodies/<name>/manifest.json is missing from the "
                       "checkout")
    try:
        manifests = [load_manifest(n) for n in names]
    except ManifestError as exc:
        raise InputError(str(exc)) from None
    if args.json:
        print(json.dumps([m.to_dict() for m in manifests], indent=2))
        return 0
    width = max(9, *(len(m.name) for m in manifests))
    print(f"{'body':{width}s} {'joints':>6s} {'neurons':>7s} {'terminals':>9s} {'set':8s} "
          f"{'feet':14s} {'falls when touching':22s} joints (oscillator order)")
    for m in manifests:
        falls = ", ".join(m.fall_bodies) if m.fall_bodies else "never falls"
        print(f"{m.name:{width}s} {m.n_joints:6d} {m.n_neurons:7d} {m.n_terminals_gp:9d} "
              f"{m.terminal_set:8s} {', '.join(m.feet):14s} {falls:22s} "
              f"{', '.join(m.joint_names)}")
        if args.terminals:
            for k, t in enumerate(m.terminal_names):
                print(f"    {k:3d} {t}")
            print(f"    {len(m.terminal_names)}..{m.n_terminals_gp - 1} random constants c0..c3")
    print("terminals = sensor terminals + 4 random constants (docs/thesis.md section 2)")
    return 0
