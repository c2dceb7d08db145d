"""`nervo virtual-robot BODY`: the real firmware drives simulated servos whose joints are in
MuJoCo (the loop: sim/robot/virtual_robot.py; docs/try_without_hardware.md).
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

from nervo.host.atomic import write_atomic
from nervo.host.cli_args import float_range, int_range, nonneg_float, output_file, plot_file
from nervo.host.errors import DeviceError, InputError, UsageError
from nervo.sim.robot.demo_gait import demo_gait
from nervo.sim.robot.robot_drive import compare_with_replay, drive, gait_step_s, plot_comparison
from nervo.sim.robot.virtual_robot import FirmwareExited, RunSummary, VirtualRobot
from nervo.host.gait.gait_image import read_checked_image
from nervo.sim.bus.sim_bus import ControlChannel
from nervo.host.bodies.manifest import is_servo_body
from nervo.host.gait.run_settings import read_run_settings
from nervo.sim.robot.virtual_robot_qemu import QemuVirtualRobot


def cmd_virtual_robot(args) -> int:

    if args.write_demo_gait:
        write_atomic(args.write_demo_gait, demo_gait(args.body))
        print(f"wrote {args.write_demo_gait}: an oscillating gait for {args.body} (not evolved)")
        return 0
    for opt, path in (("--link-file", args.link_file), ("--bus-log", args.bus_log),
                      ("--control-socket", args.control_socket), ("--storage", args.storage)):
        if path and not Path(path).resolve().parent.is_dir():
            raise InputError(f"{opt} {path}: folder {Path(path).resolve().parent} does not exist; "
                           "create it or give another path")
    try:
        log = open(args.bus_log, "w", buffering=1 << 16) if args.bus_log else None
    except OSError as exc:
        raise InputError(f"--bus-log {args.bus_log}: {exc.strerror}") from exc
    gait = None
    if args.gait:
        gait, _ = read_checked_image(args.gait)
    if args.matched_trials and (gait is None or args.seconds is None or
                                args.matched_trials < 2 or args.firmware == "qemu"):
        raise InputError("--matched-trials K needs --gait G, --seconds S, K >= 2 and the posix "
                       "firmware")
    if (args.compare or args.plot) and (gait is None or args.seconds is None):
        raise UsageError("--compare and --plot need --gait G and --seconds S: they replay G for "
                         "S seconds beside the firmware's run")
    if args.compare or args.plot:
        if not is_servo_body(args.body):
            raise UsageError(f"--compare: {args.body} is a thesis body, which nervo replay runs "
                             "at 1 ms without the firmware's loop; compare on a servo body "
                             "(bodies/quadruped_xl330, bodies/biped_xl330)")
    driven = None
    if args.firmware == "qemu":
        # the Cortex-M4 image under qemu-system-arm, its clock on the lockstep UART3

        cls, fw_kw = QemuVirtualRobot, {"elf": args.firmware_binary}
    else:
        cls, fw_kw = VirtualRobot, {"firmware": args.firmware_binary}
    vr = cls(args.body, terrain=args.terrain, storage=args.storage, bus_log=log,
             speed=args.speed, overload_after_s=args.overload_after_s,
             limp_start=args.limp_start, **fw_kw)
    stop = []

    def on_signal(signum, frame):   # noqa: ARG001
        stop.append(signum)
        vr.request_stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    wall0 = time.monotonic()
    code = None
    try:
        try:
            path = vr.start()
        except FirmwareExited as exc:
            raise DeviceError(f"the firmware did not start: {exc}") from None
        if args.control_socket:
            vr.control = ControlChannel(args.control_socket, vr.bus)
        if args.link_file:
            write_atomic(args.link_file, path + "\n")
        m = vr.servo_map
        models = sorted({s.model.name for s in vr.servos})
        print(f"virtual-robot: {vr.body.name} on {args.terrain}: {len(vr.servos)} x "
              f"{', '.join(models)} (ids {', '.join(str(j.servo_id) for j in m.joints)}) at "
              f"{m.joints[0].baud_bps} bit/s; firmware {vr.firmware}; host link on {path}",
              file=sys.stderr, flush=True)
        if gait is None:
            try:
                vr.run(seconds=args.seconds)
            except FirmwareExited as exc:
                vr.error = str(exc)
        else:
            vr.run_in_background()
            try:
                driven = drive(vr, gait, seconds=args.seconds, stop=stop,
                               sample_every_s=gait_step_s(gait) if args.plot else None)
            finally:
                vr.stop_background()
            if vr.loop_error is not None and vr.error is None:
                raise vr.loop_error
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if vr.control is not None:
            vr.control.close()
        code = vr.close()
        if log is not None:
            log.close()
        if args.link_file:
            try:
                os.unlink(args.link_file)
            except OSError:
                pass
    cmp = None
    if driven is not None and (args.compare or args.plot) and vr.error is None:
        cmp = compare_with_replay(vr, gait, driven, args.seconds)
        if args.plot:
            plot_comparison(args.plot, vr.body, cmp, driven["samples"],
                            f"{vr.body.name}, {Path(args.gait).name}, {args.seconds:g} s on "
                            f"{args.terrain}")
    matched = None
    if driven is not None and args.matched_trials and vr.error is None:
        from nervo.sim.robot.matched_trial import compare_matched_trials

        rs = read_run_settings(args.gait)       # the gait's run: its terminal set
        matched = compare_matched_trials(args.body, gait, trials=args.matched_trials,
                                         terminal_set=(rs.loads, rs.imu)
                                         if rs is not None and rs.servo else None,
                                         seconds=args.seconds, terrain=args.terrain,
                                         firmware=args.firmware_binary)
    if driven is not None:
        driven.pop("samples", None)
    c = vr.bus.counters
    summary = RunSummary(body=vr.body.name, terrain=args.terrain,
                         sim_seconds=round(vr.sim_seconds, 6),
                         distance_m=round(vr.distance_m, 6), firmware_exit=code, waits=vr.waits,
                         physics_steps=vr.world.steps, packets=c.packets, replies=c.replies,
                         bad_crc=c.bad_crc, wall_seconds=round(time.monotonic() - wall0, 3))
    if args.json:
        extra = {}
        if cmp is not None:
            extra["compare"] = {k: v for k, v in cmp.items() if k != "replay"}
        if matched is not None:
            extra["matched_trials"] = matched
        print(json.dumps({**summary.to_dict(), "error": vr.error, "gait": driven, **extra}))
    else:
        print(f"virtual-robot: {summary.body} walked {summary.distance_m:+.4f} m (root x) in "
              f"{summary.sim_seconds:.3f} s of simulated time ({summary.wall_seconds:.1f} s "
              f"wall); {summary.packets} packets, {summary.replies} replies; firmware exit "
              f"{code}")
        if driven is not None:
            print(f"virtual-robot: through the firmware: {driven['distance_since_start_m']:+.4f} "
                  f"m (centre of mass {driven['com_distance_m']:+.4f} m) in "
                  f"{driven['ran_s']:.3f} s after START (state {driven['run_state']}, "
                  f"{driven['stop_text']})")
        if cmp is not None:
            print(f"virtual-robot: centre of mass in {args.seconds:g} s: "
                  f"simulation (nervo replay) {cmp['replay_m']:+.4f} m | through the firmware "
                  f"{cmp['firmware_m']:+.4f} m | {cmp['difference_pct']:+.1f} %")
            r = cmp.get("randomized")
            if r:
                gap = r["gap_of_spread_pct"]
                print(f"virtual-robot: {r['trials']} randomized trials in simulation (the "
                      f"variation evolution trained against): {r['min_m']:+.4f} .. "
                      f"{r['max_m']:+.4f} m, median {r['median_m']:+.4f}, {r['fell']} fell; "
                      f"the firmware-replay gap is "
                      f"{'-' if gap is None else f'{gap:.0f} %'} of that spread")
            if cmp["replay_fell"]:
                print(f"virtual-robot: replay saw a fall at {cmp['replay_s']:.2f} s and ended "
                      "there, as evolution ends a trial; the firmware has no fall rule and "
                      "walked on, so the two distances do not compare")
        if matched is not None:
            m = matched
            print(f"virtual-robot: {m['trials']} matched randomized trials, median: evaluator "
                  f"{m['evaluator_median_m']:+.4f} m | firmware {m['firmware_median_m']:+.4f} m "
                  f"| {m['median_gap_pct']:+.1f} %; evaluator spread "
                  f"{m['evaluator_min_m']:+.4f} .. {m['evaluator_max_m']:+.4f} m, every firmware "
                  f"trial inside it: {'yes' if m['firmware_inside_spread'] else 'no'}")
            for k, (e, f) in enumerate(zip(m["evaluator_m"], m["firmware_m"])):
                print(f"  trial {k:2d}: evaluator {e:+.4f} m, firmware {f:+.4f} m")
    if args.plot and cmp is not None:
        print(f"virtual-robot: wrote {args.plot}", file=sys.stderr)
    if vr.error:
        raise DeviceError(vr.error)
    if driven is not None and not driven["started"]:
        raise DeviceError(f"the firmware did not arm the servos after START, so the gait never "
                          f"ran (state {driven['run_state']}: {driven['stop_text']}); check the "
                          f"fault options (--overload-after-s) and nervo robot info")
    return 0


def add_parser(subparsers) -> None:
    
    p = subparsers.add_parser(
        "virtual-robot", help="run the firmware on simulated servos in MuJoCo (no hardware)",
        description="Start the posix firmware with its servo bus connected to simulated "
                    "DYNAMIXEL servos whose joints live in MuJoCo, its clock in lockstep with "
                    "the simulation, and its host link on a pty (path in --link-file) for "
                    "nervo upload / servo-map / robot. Ends on SIGINT/SIGTERM or after "
                    "--seconds of simulated time, and prints the distance walked. "
                    "docs/try_without_hardware.md.")
    p.add_argument("body", help="body name (bodies/NAME, NAME:VARIANT) or manifest path")
    p.add_argument("--firmware", choices=("native", "qemu"), default="native",
                   help="native: the posix build (default); qemu: the Cortex-M4 image under "
                        "qemu-system-arm -M mps2-an386, in lockstep through its UART3 "
                        "(make firmware-qemu-lockstep)")
    p.add_argument("--firmware-binary", default=None,
                   help="the firmware to run (native default: build/posix/nervo-fw, built with "
                        "make firmware-posix when missing or stale, or $NERVO_FW_POSIX; qemu "
                        "default: build/mps2/nervo-fw-lockstep.elf)")
    p.add_argument("--link-file", default=None, type=output_file,
                   help="write the host link's pty path to this file (removed at exit)")
    p.add_argument("--bus-log", default=None, type=output_file,
                   help="JSON lines: every bus packet with its simulated time (docs/sim_bus.md)")
    p.add_argument("--terrain", default="flat", choices=("flat", "ramp", "rough"))
    p.add_argument("--seconds", type=float_range(0.0, 1e6, lo_open=True), default=None,
                   help="stop after this much simulated time, counted from START with --gait "
                        "(default: until SIGINT/SIGTERM)")
    p.add_argument("--speed", type=nonneg_float, default=1.0,
                   help="at most this many simulated seconds per wall-clock second (default 1: "
                        "real time; 0: as fast as the machine goes)")
    p.add_argument("--storage", default=None, type=output_file,
                   help="the board's flash as a file, kept across runs (default: a fresh one)")
    p.add_argument("--control-socket", default=None, type=output_file,
                   help="Unix socket for fault injection and servo state, as nervo sim-bus's "
                        "(docs/sim_bus.md)")
    p.add_argument("--overload-after-s", type=float_range(0.0, 3600.0), default=1.0,
                   help="saturated torque held this long is an overload error (default 1.0)")
    p.add_argument("--gait", default=None,
                   help="be the host too: set the servo map, upload and activate this gait "
                        "image, START, and count --seconds from START")
    p.add_argument("--compare", action="store_true",
                   help="with --gait and --seconds: also run nervo replay of the gait for as "
                        "long and print both distances side by side (servo bodies)")
    p.add_argument("--plot", metavar="PNG", default=None, type=plot_file,
                   help="with --gait and --seconds: draw root x and joint angles over time, "
                        "replay against the firmware (implies --compare)")
    p.add_argument("--matched-trials", type=int_range(0, 1000), default=0, metavar="K",
                   help="with --gait and --seconds: also run the evaluator's K randomized "
                        "trials and the firmware under each one's masses, friction, gains, "
                        "latency, noise and play (sim/robot/matched_trial.py), trial for trial")
    p.add_argument("--limp-start", action="store_true",
                   help="power the servos up limp on the floor: the body sags until the "
                        "firmware arms it (default: held at its start pose until then, so "
                        "every run starts from the same pose)")
    p.add_argument("--write-demo-gait", metavar="OUT", default=None, type=output_file,
                   help="write an oscillating (not evolved) gait image for BODY and exit")
    p.add_argument("--json", action="store_true", help="print the run's summary as one JSON line")
    p.set_defaults(func=cmd_virtual_robot)
