"""`nervo results`: the held-out table of docs/results.md, written from the shipped gaits'
records (`make results`).

    nervo results --evaluate     # re-run 20 held-out trials per gait and terrain, then write
    nervo results                # write the table from docs/results/<body>/heldout_*.json
    nervo results --check        # exit 1 if docs/results.md's table is not what the records say

Every shipped gait lives in docs/results/<body>/best.gait. `--evaluate` runs `nervo evaluate`'s
trials (sim/evaluator/evaluate_cli.py) on flat ground and on the 5° ramp and writes each result to
docs/results/<body>/heldout_<terrain>.json; the table between the two marker lines of
docs/results.md is then rewritten from those files alone, so the page says what the records
say. tests/sim/test_results.py re-runs the first trials of every record and checks them bit for
bit, so the records say what the code does.

The bars a shipped gait must clear (a gait is robust or it is not shipped):
- a thesis body: no fall and worst >= 1 body length on flat; on the ramp no fall and worst >=
  half the flat median;
- a servo body: no fall and worst >= 2 body lengths, on flat and on the ramp.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from nervo.host.errors import InputError
from nervo.host.atomic import write_atomic
from nervo.host.versions import versions
from nervo.host.cli_args import int_range, seed_int
from nervo.sim.evaluator import evaluate_cli
from nervo.sim.evaluator.held_out import HELD_OUT_SEED, TRIALS
from nervo.sim.evaluator.servo_eval import is_servo_body

RESULTS_DIR = Path(__file__).resolve().parents[2] / "docs" / "results"
RESULTS_MD = RESULTS_DIR.parent / "results.md"
TERRAINS = ("flat", "ramp")
START = "<!-- nervo results: held-out table, written by `make results`; do not edit -->"
END = "<!-- end of the held-out table -->"


def shipped_bodies(results_dir: Path = RESULTS_DIR) -> list[str]:
    return sorted(p.parent.name for p in results_dir.glob("*/best.gait"))


def record_path(body: str, terrain: str, results_dir: Path = RESULTS_DIR) -> Path:
    return results_dir / body / f"heldout_{terrain}.json"


def passes(servo: bool, flat: dict, ramp: dict) -> bool:
    """The shipping bar (module doc) for one gait's flat and ramp records."""
    if servo:
        return all(r["falls"] == 0 and r["worst_m"] >= 2 * r["body_length_m"]
                   for r in (flat, ramp))
    return (flat["falls"] == 0 and flat["worst_m"] >= flat["body_length_m"] and
            ramp["falls"] == 0 and ramp["worst_m"] >= 0.5 * flat["median_m"])


def render_table(results_dir: Path = RESULTS_DIR) -> str:
    """The markdown table of every shipped gait's held-out records."""
    rows = ["| body | body length (m) | trials, seed | flat: falls, worst / median (m) | "
            "ramp 5°: falls, worst / median (m) | bar | passes |",
            "|---|---|---|---|---|---|---|"]
    for body in shipped_bodies(results_dir):
        rec = {}
        for t in TERRAINS:
            p = record_path(body, t, results_dir)
            rec[t] = json.loads(p.read_text()) if p.is_file() else None
            if rec[t] is not None and "falls" not in rec[t]:      # a record from before
                rec[t]["falls"] = int(sum(rec[t]["fell"]))
        if rec["flat"] is None or rec["ramp"] is None:
            rows.append(f"| {body} | | | not evaluated | not evaluated | | |")
            continue
        servo = is_servo_body(rec["flat"]["body"])
        bar = "no fall, worst >= 2 lengths" if servo else \
            "no fall; flat worst >= 1 length, ramp worst >= flat median / 2"

        def cell(r):
            bl = r["body_length_m"]
            return (f"{r['falls']} of {r['trials']}, {r['worst_m']:.3f} / {r['median_m']:.3f} "
                    f"({r['worst_m'] / bl:.2f} / {r['median_m'] / bl:.2f} lengths)")
        f = rec["flat"]
        rows.append(f"| {body} | {f['body_length_m']:.3f} | {f['trials']}, {f['seed']} | "
                    f"{cell(f)} | {cell(rec['ramp'])} | {bar} | "
                    f"{'yes' if passes(servo, f, rec['ramp']) else '**no**'} |")
    return "\n".join(rows) + "\n"


def write_page(md: Path = RESULTS_MD, results_dir: Path = RESULTS_DIR) -> str:
    """docs/results.md with the table between the markers rewritten; returns the new text."""
    text = md.read_text()
    if START not in text or END not in text:
        raise ValueError(f"{md} has no held-out table markers ({START!r} ... {END!r})")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return head + START + "\n" + render_table(results_dir) + END + tail


def evaluate_all(trials: int, seed: int, bodies=None, results_dir: Path = RESULTS_DIR,
                 progress=None) -> None:
    """Re-run the held-out trials of every shipped gait and write its records."""
    import argparse

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    evaluate_cli.add_parser(sub)
    for body in bodies or shipped_bodies(results_dir):
        gait = results_dir / body / "best.gait"
        for t in TERRAINS:
            args = parser.parse_args(["evaluate", str(gait), "--trials", str(trials), "--seed",
                                      str(seed), "--terrain", t])
            out = evaluate_cli.evaluate_gait(args)
            out["gait"] = f"docs/results/{body}/best.gait"
            out["versions"] = versions()    # a record replays bit for bit on this MuJoCo only
            write_atomic(record_path(body, t, results_dir), json.dumps(out) + "\n")
            if progress is not None:
                progress(body, t, out)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "results", help="write docs/results.md's held-out table from the shipped gaits' records",
        description="Rewrite the held-out table of docs/results.md from "
                    "docs/results/<body>/heldout_<terrain>.json; --evaluate re-runs the trials "
                    "first (make results).")
    p.add_argument("--evaluate", action="store_true",
                   help=f"re-run the held-out trials of every shipped gait first (flat, ramp)")
    p.add_argument("--body", action="append", help="only this body (with --evaluate; repeat)")
    p.add_argument("--trials", type=int_range(2, 1000), default=TRIALS,
                   help=f"trials per gait and terrain (default {TRIALS})")
    p.add_argument("--seed", type=seed_int, default=HELD_OUT_SEED,
                   help=f"trial seed (default {HELD_OUT_SEED}, never a training seed)")
    p.add_argument("--json", action="store_true",
                   help="print what was written (or, with --check, whether it is current) as JSON")
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 if the page's table differs from the records")
    p.set_defaults(func=cmd_results)


def cmd_results(args) -> int:

    if args.trials < 2:
        raise InputError("--trials must be >= 2 (one trial is the nominal run, not held out)")
    if args.evaluate and not args.check:
        evaluate_all(args.trials, args.seed, args.body,
                     progress=lambda b, t, o: print(
                         f"{b} {t}: {o['falls']} of {o['trials']} fell, worst {o['worst_m']:.3f}"
                         f" m, median {o['median_m']:.3f} m ({o['wall_s']} s)", file=sys.stderr))
    try:
        new = write_page()
    except (OSError, ValueError) as exc:
        raise InputError(str(exc)) from None
    if args.check:
        current = new == RESULTS_MD.read_text()
        if args.json:
            print(json.dumps({"page": str(RESULTS_MD), "current": current}))
        if not current:
            print(f"{RESULTS_MD} differs from the records: run make results", file=sys.stderr)
            return 1
        return 0

    write_atomic(RESULTS_MD, new)
    print(json.dumps({"wrote": str(RESULTS_MD)}) if args.json else f"wrote {RESULTS_MD}")
    return 0
