"""`nervo cpg`: run one two-neuron Matsuoka unit through the C core (host/gait/cpg.py) and show
what it does.

Both neurons share tau, T, b and u0 and inhibit each other with w; the state starts at the
documented x1 = 0.1 with feed 0 (docs/cpg.md). Writes t, y1, y2, out = y1 - y2 as CSV, draws
them, and reports the period and amplitude of `out`, or that the unit does not oscillate.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from nervo.host.errors import InputError
from nervo.host.atomic import atomic_path
from nervo.host.cli_args import finite_float, nonneg_float, output_file, plot_file, positive_float
from nervo.host.gait.cpg import (matsuoka_condition, matsuoka_period_estimate, measure_oscillation,
                                 run_unit)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "cpg",
        help="run one Matsuoka oscillator unit through the fixed-point C core",
        description="Run one two-neuron Matsuoka unit (thesis 3.3.2) through the fixed-point C "
        "core, from x1 = 0.1 with feed 0. It oscillates only for 1 + tau/T < w < 1 + b.",
    )
    p.add_argument("--tau", type=positive_float, default=1.0,
                   help="membrane time constant tau, s (default 1)")
    p.add_argument("--T", type=positive_float, default=12.0,
                   help="adaptation time constant T, s (default 12)")
    p.add_argument("--b", type=finite_float, default=2.5, help="adaptation gain b (default 2.5)")
    p.add_argument("--u0", type=finite_float, default=1.0, help="tonic input u0 (default 1)")
    p.add_argument("--w", type=nonneg_float, default=2.0, help="mutual inhibition w (default 2)")
    p.add_argument("--h", type=positive_float, default=0.01, help="RK4 step, s (default 0.01)")
    p.add_argument("--seconds", type=positive_float, default=400.0,
                   help="simulated time, s (default 400)")
    p.add_argument("--csv", metavar="PATH", type=output_file,
                   help="write t,y1,y2,out to PATH ('-' for stdout)")
    p.add_argument("--plot", metavar="PNG", type=plot_file,
                   help="draw y1, y2 and out to a PNG file")
    p.add_argument("--json", action="store_true",
                   help="print the summary as one JSON object (kind, period_s, amplitude, ...)")
    p.set_defaults(func=run)


def _check(args) -> None:

    for name in ("tau", "T", "h", "seconds"):
        if not getattr(args, name) > 0:
            raise InputError(f"--{name} must be > 0, got {getattr(args, name)}")
    if args.w < 0:
        raise InputError(f"--w must be >= 0 (the weights are inhibitory), got {args.w}")
    if args.h * 1e6 < 1 or args.h > 1.0:
        raise InputError(f"--h must be between 1e-6 and 1 s, got {args.h}")
    if args.h >= 2 * args.tau:
        raise InputError(f"--h {args.h} must be below 2 * tau = {2 * args.tau} (h/tau < 2); "
                       "a stable RK4 step is also below 2.78 tau / (1 + w)")
    steps = args.seconds / args.h
    if steps < 10:
        raise InputError(f"--seconds {args.seconds} at --h {args.h} is only {steps:.0f} steps: "
                       "run at least 10")
    if steps > 5e7:
        raise InputError(f"{steps:.0f} steps is more than the 5e7 this tool keeps in memory: "
                       "raise --h or lower --seconds")


def _describe(args, osc) -> list[str]:
    lo, hi = matsuoka_condition(tau=args.tau, T=args.T, b=args.b, w=args.w)
    inside = lo < args.w < hi
    lines = [
        f"unit: tau={args.tau:g} s  T={args.T:g} s  b={args.b:g}  u0={args.u0:g}  w={args.w:g}  "
        f"h={args.h:g} s  {args.seconds:g} s from x1=0.1 (Q16.16 fixed point, RK4)",
        f"Matsuoka's condition 1 + tau/T < w < 1 + b: {lo:.4g} < {args.w:g} < {hi:.4g} is "
        + ("met" if inside else "NOT met"),
    ]
    t0, t1 = osc.window_s
    where = f"over t = {t0:.4g}..{t1:.4g} s"
    if osc.kind == "oscillates":
        est = matsuoka_period_estimate(tau=args.tau, T=args.T, b=args.b, w=args.w)
        lines.append(f"out = y1 - y2 oscillates {where}: period {osc.period_s:.4f} s, "
                     f"amplitude {osc.amplitude:.4f} (peak-to-peak {2 * osc.amplitude:.4f})")
        if est is not None:
            lines.append(f"  Matsuoka (2011) estimates {est:.2f} s: good to ~1 % at tau/T = "
                         f"0.4-0.5, short at small tau/T (here {args.tau / args.T:.3g})")
    elif osc.kind == "locked":
        lines.append(f"out = y1 - y2 does not oscillate {where}: it locks at {osc.mean:+.4f} "
                     "(one neuron wins and stays on; w is above 1 + b)")
    elif osc.kind == "decays":
        rest = "decays to rest" if osc.period_s is None else (
            f"decays (amplitude {osc.amplitude:.4f}, shrinking by {1 - osc.decay_ratio:.1%} "
            "across the window)")
        lines.append(f"out = y1 - y2 does not oscillate {where}: it {rest}"
                     + ("; w is below 1 + tau/T" if args.w <= lo else ""))
    else:
        lines.append(f"out swings by {osc.amplitude:.4f} {where} but crosses its mean fewer than "
                     "3 times: run longer (--seconds) to measure a period")
    return lines


def _write_csv(path: str, t, y, out) -> None:
    data = np.column_stack([t, y[:, 0], y[:, 1], out])
    header = "t,y1,y2,out"
    if path == "-":
        np.savetxt(sys.stdout, data, delimiter=",", header=header, comments="", fmt="%.6f")
        return

    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=header, comments="", fmt="%.6f")


def _plot(path: str, args, t, y, out, osc) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True, constrained_layout=True)
    axes[0].plot(t, y[:, 0], lw=1.0, label="y1 (extensor)")
    axes[0].plot(t, y[:, 1], lw=1.0, label="y2 (flexor)")
    axes[0].set_ylabel("firing rate y = max(0, x)")
    axes[0].legend(loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    axes[1].plot(t, out, lw=1.0, color="k", label="out = y1 - y2")
    axes[1].axhline(0, color="0.7", lw=0.5)
    axes[1].set_ylabel("unit output")
    axes[1].set_xlabel("t (s)")
    axes[1].legend(loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    if osc.kind == "oscillates":
        axes[1].axvspan(*osc.window_s, color="0.93", zorder=0, label="measured window")
        axes[1].legend(loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
        status = f"period {osc.period_s:.3f} s, amplitude {osc.amplitude:.3f}"
    else:
        status = {"locked": "locked: one neuron wins", "decays": "decays: no oscillation"}.get(
            osc.kind, "too short to measure")
    fig.suptitle(f"Matsuoka unit, tau={args.tau:g} T={args.T:g} b={args.b:g} u0={args.u0:g} "
                 f"w={args.w:g}, h={args.h:g} s (fixed-point C core): {status}")

    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=path.rsplit(".", 1)[-1].lower())
    finally:
        plt.close(fig)


def run(args: argparse.Namespace) -> int:
    _check(args)
    try:
        t, y, out = run_unit(tau=args.tau, T=args.T, b=args.b, u0=args.u0, w=args.w, h=args.h,
                             seconds=args.seconds)
    except ValueError as exc:
        raise InputError(str(exc)) from exc
    osc = measure_oscillation(t, out)
    # the summary goes to stderr when the CSV takes stdout
    report = sys.stderr if args.csv == "-" else sys.stdout
    if args.csv:
        _write_csv(args.csv, t, y, out)
    if args.plot:
        _plot(args.plot, args, t, y, out, osc)
    if args.json:
        print(json.dumps(_summary(args, osc)), file=report)
        return 0
    for line in _describe(args, osc):
        print(line, file=report)
    for what, path in (("csv", args.csv), ("plot", args.plot)):
        if path and path != "-":
            print(f"wrote {path}", file=report)
    return 0


def _summary(args, osc) -> dict:
    """The --json object: the unit's parameters, Matsuoka's bounds and what `out` does."""
    lo, hi = matsuoka_condition(tau=args.tau, T=args.T, b=args.b, w=args.w)
    return {"tau_s": args.tau, "T_s": args.T, "b": args.b, "u0": args.u0, "w": args.w,
            "h_s": args.h, "seconds": args.seconds, "condition": [lo, hi],
            "condition_met": bool(lo < args.w < hi), "kind": osc.kind,
            "period_s": osc.period_s, "amplitude": float(osc.amplitude),
            "window_s": [float(v) for v in osc.window_s],
            "csv": args.csv, "plot": args.plot}
