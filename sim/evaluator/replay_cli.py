"""`nervo replay GAIT`: re-run a gait image in MuJoCo, print its distance, render or view it
(docs/evolve.md). What a replay is, for thesis and servo bodies: sim/evaluator/replay.py.

    nervo replay runs/luxo2/best.gait --json
    nervo replay runs/luxo2/best.gait --render luxo2.gif
    nervo replay docs/results/quadruped_xl330/best.gait --json          # a servo body
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from nervo.host.errors import DependencyError, InputError, UsageError, require_finite
from nervo.sim.evaluator import servo_options as sec
from nervo.sim.evaluator.replay import (CAMERAS, FIXED_MAX_LENGTHS, FPS, MAX_SECONDS, GaitRefused,
                              body_of_image, choose_gl, frame_every_ticks, gl_ready,
                              render_frames, replay, replay_servo, servo_evaluator, servo_viewer,
                              viewer)
from nervo import _nvcore
from nervo.host.bodies.manifest import ManifestError
from nervo.host.cli_args import float_range, int_range, output_file_ending, size_wxh
from nervo.host.gait import gait_build
from nervo.host.versions import mujoco_mismatch
from nervo.host.bodies.manifest import is_servo_body
from nervo.host.gait.run_settings import read_run_settings
from nervo.sim.evaluator.servo_eval import terminal_set_of
from nervo.sim.evaluator.servo_options import add_servo_model_arguments


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "replay", help="re-run a gait image in MuJoCo (numbers, GIF/MP4, viewer)",
        description="Re-run a gait image (from nervo evolve) on a body and terrain. See "
                    "docs/evolve.md.")
    p.add_argument("gait", help="gait image file (DIR/best.gait)")
    p.add_argument("--body", help="body (default: the body named in the gait)")
    p.add_argument("--terrain", default="flat", choices=("flat", "ramp", "rough"))
    p.add_argument("--slope-deg", type=float_range(-45.0, 45.0), default=None,
                   help="ramp slope in degrees (default 5, sim/world/terrain.py)")
    p.add_argument("--seconds", type=float_range(0.0, MAX_SECONDS, lo_open=True), default=10.0,
                   help=f"simulated seconds, up to {MAX_SECONDS:g} (default 10)")
    p.add_argument("--json", action="store_true",
                   help='print {"distance_m", "fell", "steps", "sim_time_s", ...} (a servo '
                        'body adds "ticks", "control_period_us")')
    p.add_argument("--render", metavar="OUT", type=output_file_ending(".gif", ".mp4"),
                   help="write frames to OUT.gif or OUT.mp4")
    p.add_argument("--size", default="320x240", type=size_wxh,
                   help="render size WxH, each side 16..4096 (default 320x240)")
    p.add_argument("--fps", type=int_range(1, 120), default=FPS,
                   help=f"render frames per second, 1..120 ({FPS})")
    p.add_argument("--camera", default="auto", choices=CAMERAS,
                   help="fixed: the whole walk in one view; track: follow the body over the "
                        f"checker floor; auto (default): fixed up to {FIXED_MAX_LENGTHS:g} "
                        "body lengths of walk, else track")
    p.add_argument("--no-overlay", action="store_true",
                   help="no time and distance drawn into the frames")
    p.add_argument("--viewer", action="store_true",
                   help="open MuJoCo's interactive viewer (a servo body: the run played back "
                        "in real time)")

    add_servo_model_arguments(p.add_argument_group(
        "servo bodies (as nervo evolve-servo evaluates them; docs/servo_evolution.md)"))
    p.set_defaults(func=cmd_replay)


def _rerun(args, gl: str) -> int:
    """Run this replay in a fresh interpreter with MUJOCO_GL=gl; its exit code."""
    import subprocess

    env = dict(os.environ, MUJOCO_GL=gl, NERVO_REPLAY_RERUN="1")
    argv = ["replay", args.gait, "--terrain", args.terrain, "--seconds",
            repr(args.seconds), "--render", args.render, "--size", "%dx%d" % args.size, "--fps",
            str(args.fps), "--camera", args.camera, "--timestep-ms", repr(args.timestep_ms),
            "--max-speed", repr(args.max_speed), "--soft-start-speed",
            repr(args.soft_start_speed)]
    if args.body:
        argv += ["--body", args.body]
    if args.slope_deg is not None:
        argv += ["--slope-deg", repr(args.slope_deg)]
    for flag in ("json", "loads", "imu", "no_overlay"):
        if getattr(args, flag):
            argv.append("--" + flag.replace("_", "-"))
    r = subprocess.run([sys.executable, "-m", "nervo", *argv], env=env,
                       capture_output=True, text=True)
    sys.stdout.write(r.stdout)
    sys.stderr.write(r.stderr)
    return r.returncode


def _refuse_servo_options(args, body: str) -> None:
    """The servo options on a thesis body: refused, not silently ignored."""
    given = [flag for flag, on in (
        ("--timestep-ms", args.timestep_ms != sec.SERVO_TIMESTEP_MS),
        ("--max-speed", args.max_speed != sec.SERVO_MAX_SPEED_RAD_S),
        ("--soft-start-speed", args.soft_start_speed != sec.SERVO_SOFT_START_RAD_S),
        ("--loads", args.loads), ("--imu", args.imu)) if on]
    if given:
        raise UsageError(f"{', '.join(given)}: only for servo bodies (bodies with a servo "
                       f"manifest, e.g. quadruped_xl330); {body} is a thesis body: drop "
                       f"{'them' if len(given) > 1 else 'it'}")


def _refused_text(exc: GaitRefused, image, ev) -> str:
    """Why the firmware refuses the image, and what to do about it."""
    why = exc.text
    if exc.code:
        short = _nvcore.gait_strerror(exc.code)
        if not why.startswith(short):
            why = f"{short}: {why}"
    if "sensor terminals" in why:
        hint = (f"the gait reads {image.n_terminals} terminals and {ev.manifest.name} is run "
                f"with {len(ev.manifest.terminal_names)}: add or drop --loads / --imu as in "
                f"the gait's run")
    elif "another body" in why:
        hint = (f"the image was built for {image.body_name!r}: replay it with --body "
                f"{image.body_name} (or its variant, NAME:VARIANT, if it was evolved on one), "
                f"or evolve a gait for this body")
    else:
        hint = ("the file is damaged or not a gait for this firmware: copy it again, or "
                "rebuild it with nervo evolve")
    return f"the firmware would refuse this gait image: {why}; {hint}"


def _run_servo(args, image, body: str, every_frames: bool, rs=None):
    """A servo body's replay: (result, frames, poses, evaluator); InputError for what is wrong.
    rs: the gait's run's RunSettings (run.json beside it): its terminal set, physics step and
    servo map speeds, where the command line leaves them at their defaults."""
    if rs is not None and rs.servo:
        if not (args.loads or args.imu):
            args.loads, args.imu = rs.loads, rs.imu
        if rs.timestep_s is not None and args.timestep_ms == sec.SERVO_TIMESTEP_MS:
            args.timestep_ms = rs.timestep_s * 1e3
        if rs.max_speed_rad_s is not None and args.max_speed == sec.SERVO_MAX_SPEED_RAD_S:
            args.max_speed = rs.max_speed_rad_s
        if rs.soft_start_speed_rad_s is not None and \
                args.soft_start_speed == sec.SERVO_SOFT_START_RAD_S:
            args.soft_start_speed = rs.soft_start_speed_rad_s
    if not args.timestep_ms > 0:
        raise InputError("--timestep-ms must be > 0")
    loads, imu = args.loads, args.imu
    if not (loads or imu):
        # the terminal set the gait was evolved on, from how many terminals it reads

        try:
            loads, imu = terminal_set_of(int(image.n_terminals), body)
        except ValueError:
            pass        # run as asked: the refusal below says what does not fit
    try:
        ev = servo_evaluator(body, args.terrain, args.seconds, timestep_ms=args.timestep_ms,
                             max_speed_rad_s=args.max_speed,
                             soft_start_speed_rad_s=args.soft_start_speed, loads=loads,
                             imu=imu, slope_deg=args.slope_deg)
    except (ManifestError, ValueError) as exc:
        raise InputError(f"cannot replay {args.gait} on {body}: {exc}") from None
    every = frame_every_ticks(args.fps, ev.control_period_us) if every_frames else 0
    try:
        res, frames, poses = replay_servo(image.to_bytes(), ev, every, keep_all=args.viewer)
    except GaitRefused as exc:
        raise InputError(f"cannot replay {args.gait} on {ev.body.name}: "
                       f"{_refused_text(exc, image, ev)}") from None
    if int(image.step_us) != ev.control_period_us:
        print(f"warning: the gait's CPG step is {image.step_us} us, {ev.body.name}'s control "
              f"period {ev.control_period_us} us: the oscillators run at another speed than "
              f"they were evolved at", file=sys.stderr)
    return res, frames, poses, ev


def _servo_camera(body) -> dict:
    """render_frames' camera for a servo body (3-D, free root, about 0.2 m): closer than the
    thesis framing (whose +0.5 m leaves a small robot tiny), a little from above so the far
    legs show, the look-at point at half the start pose's height; the housings stay dark."""
    from nervo.sim.world.servo_body import SERVO_GEOM_PREFIX

    return {"distance_m": 3.2 * body.size_m, "elevation_deg": -20.0,
            "lookat_z_m": 0.5 * body.extent_z_m, "keep_rgba_prefix": SERVO_GEOM_PREFIX}


def cmd_replay(args) -> int:
    image = gait_build.load_gait(args.gait)
    rs = read_run_settings(args.gait)       # the gait's run (run.json beside it), if any
    body = args.body or (rs.body if rs is not None else body_of_image(image.body_name))
    warning = mujoco_mismatch(args.gait)
    if warning:
        print(warning, file=sys.stderr)
    w, h = args.size
    out_path = Path(args.render) if args.render else None
    if out_path is not None and out_path.suffix.lower() not in (".gif", ".mp4"):
        raise InputError(f"--render {out_path}: the file must end in .gif or .mp4")
    servo = is_servo_body(body)          # reads the manifest only: mujoco is not imported
    if not servo:
        _refuse_servo_options(args, body)
    user_gl = bool(os.environ.get("MUJOCO_GL"))
    if args.render:
        gl = choose_gl()  # before mujoco is imported anywhere below
        if not gl_ready(gl):
            # mujoco was imported earlier in this process (a test, a notebook) with another GL
            # backend, which it fixes at import: render in a fresh interpreter instead
            return _rerun(args, gl)
    poses: list = []
    view: dict = {}
    if servo:
        res, frames, poses, ev = _run_servo(args, image, body, out_path is not None, rs)
        view = _servo_camera(ev.body)
        view["frame_dt_s"] = frame_every_ticks(args.fps, ev.control_period_us) * \
            ev.control_period_us * 1e-6
    else:
        every = max(1, int(round(1000 / max(args.fps, 1)))) if out_path else 0
        opts = {"slope_deg": args.slope_deg} if args.slope_deg is not None else None
        try:
            res, frames, ev = replay(image.to_bytes(), body, args.terrain, args.seconds, every,
                                     opts)
        except (ManifestError, ValueError) as exc:
            raise InputError(f"cannot replay {args.gait} on {body}: {exc}") from None
        view["frame_dt_s"] = every * float(ev.body.model.opt.timestep)
    require_finite(res["distance_m"], f"the distance of {args.gait} on {ev.body.name}",
                   "the simulation diverged or the controller refused the gait; check that the "
                   "gait is for this body")
    res["body"] = ev.body.name
    res["terrain"] = args.terrain
    res["body_length_m"] = round(ev.body.size_m, 6)
    if out_path is not None:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        try:
            res["frames"] = render_frames(ev.body, frames, out_path, (w, h), args.fps,
                                          camera=args.camera, overlay=not args.no_overlay,
                                          **view)
        except (mujoco_errors() or ()) as exc:
            if not user_gl and os.environ.get("MUJOCO_GL") == "osmesa" and \
                    not os.environ.get("NERVO_REPLAY_RERUN"):
                return _rerun(args, "egl")   # no OSMesa context here: try EGL
            raise DependencyError(f"offscreen rendering failed with MUJOCO_GL="
                           f"{os.environ.get('MUJOCO_GL')}: {exc}; try MUJOCO_GL=egl or "
                           f"install libosmesa6") from None
        res["render"] = str(out_path)
    if args.json:
        print(json.dumps(res))
    else:
        count = (f"{res['ticks']} control ticks of {res['control_period_us'] / 1000:g} ms"
                 if servo else f"{res['steps']} steps")
        print(f"{res['body']} on {res['terrain']}: {res['distance_m']:+.3f} m in "
              f"{res['sim_time_s']:.3f} s ({count}), "
              f"{'fell' if res['fell'] else 'did not fall'}; body length "
              f"{res['body_length_m']:.3f} m" +
              (f"; {res['frames']} frames -> {res['render']}" if out_path else ""))
    if args.viewer:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise DependencyError("--viewer needs a display (DISPLAY is not set); use --render OUT.gif")
        if servo:
            servo_viewer(ev.body, poses, ev.control_period_us * 1e-6)
        else:
            viewer(ev, image.to_bytes(), args.seconds)
    return 0


def mujoco_errors():
    """Exception types offscreen rendering raises when no GL context can be made."""
    types = [RuntimeError]
    try:
        import mujoco

        types.append(mujoco.FatalError)
    except (ImportError, AttributeError):
        pass
    try:
        from OpenGL.error import Error as GLError

        types.append(GLError)
    except ImportError:
        pass
    return tuple(types)


if __name__ == "__main__":
    from nervo.cli import main

    sys.exit(main(["replay", *sys.argv[1:]]))
