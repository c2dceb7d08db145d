"""Replay a gait image in MuJoCo (`nervo replay`, sim/evaluator/replay_cli.py; docs/evolve.md).

    nervo replay runs/luxo2/best.gait --json
    nervo replay runs/luxo2/best.gait --terrain ramp --json
    nervo replay runs/luxo2/best.gait --render luxo2.gif
    nervo replay runs/luxo2/best.gait --viewer
    nervo replay docs/results/quadruped_xl330/best.gait --json          # a servo body
    nervo replay runs/quad/best.gait --body quadruped_xl330:xl430 --render quad.gif

Thesis bodies: the run is the evaluation evolution made (sim/evaluator/batch_eval.py, a batch of
one): same start pose, same controller ticks, same fall rule, same stop. So on the terrain it
evolved on, for the thesis's 10 s, `distance_m` equals the gait's fitness bit for bit. With
--seconds beyond 10 the gait simply runs longer.

Servo bodies (nervo.host.bodies.manifest.is_servo_body; docs/servo_evolution.md): the run is one nominal
trial of sim/evaluator/servo_eval.py's ServoPopulationEvaluator (randomization off: the nominal
model, the manifest's bus latency, no noise, no play), i.e. the controller at the board's rate on
the onboard terminals through the firmware's goal clamps, with nervo evolve's servo options --timestep-ms,
--max-speed, --loads and --imu (shared from sim/evaluator/servo_options.py). `distance_m` is that
evaluator's distance bit for bit, the same figure as `nervo evaluate --no-randomize
--trials 1`. The count is in control ticks ("ticks"; "steps" = ticks x physics steps per tick).
The image already holds its CPG time constants as evolved (nervo evolve's --time-scale is
applied when the image is built), so replay has no --time-scale. An image the firmware would
refuse (another body, another terminal set, corrupt) is refused with nv_gait's reason.

--render draws offscreen, headless: MUJOCO_GL=osmesa when the OSMesa library is found, else EGL
(an MUJOCO_GL already set is respected). A tracking camera follows the body from the side
over a checker floor, which is drawn only (render_model: the physics model is never changed),
and each frame shows the time and the distance so far (PIL). GIF through imageio; MP4 through
imageio-ffmpeg.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np

from nervo.sim.evaluator import servo_options as sec   # the servo options' defaults
from nervo.host.errors import DependencyError, InputError
from nervo import _nvcore
from nervo.host.atomic import atomic_path
from nervo.host.bodies.manifest import BODIES_DIR, MANIFEST_FILE, available_bodies
from nervo.host.fixed import ONE
from nervo.sim.evaluator.servo_eval import ServoPopulationEvaluator

FPS = 25
MAX_SECONDS = 3600.0     # simulated seconds of one replay


def choose_gl() -> str:
    """Pick a headless GL backend before mujoco is imported: osmesa if present, else egl."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    import ctypes.util

    gl = "osmesa" if ctypes.util.find_library("OSMesa") else "egl"
    os.environ["MUJOCO_GL"] = gl
    if gl == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    return gl


def gl_ready(gl: str) -> bool:
    """True if mujoco is not imported yet, or was imported with MUJOCO_GL = gl."""
    if "mujoco" not in sys.modules:
        return True
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:
        return True
    return getattr(gl_context, "_MUJOCO_GL", gl) == gl


def replay(gait_bytes: bytes, body: str, terrain: str = "flat", seconds: float = 10.0,
           frame_every: int = 0, terrain_options: dict | None = None):
    """Run one gait; returns (result dict, list of qpos frames, the evaluator)."""
    from nervo.sim.evaluator.batch_eval import PopulationEvaluator

    steps = max(1, int(round(seconds * 1000)))
    ev = PopulationEvaluator(body, terrain, steps=steps, nthread=1,
                             terrain_options=terrain_options)
    frames: list[np.ndarray] = []
    rec = None
    if frame_every:
        frames.append(ev.body.qpos_start.copy())

        def rec(k, qpos, active):
            if (k + 1) % frame_every == 0 and active[0]:
                frames.append(qpos[0].copy())
    ep = ev.run_images([gait_bytes], record=rec)
    h = float(ev.body.model.opt.timestep)
    out = {"distance_m": float(ep.distance_m[0]), "fell": bool(ep.fell[0]),
           "steps": int(ep.steps[0]), "sim_time_s": round(int(ep.steps[0]) * h, 9)}
    return out, frames, ev


class GaitRefused(InputError):
    """The firmware's loader (nv_gait) refuses the image for this body: code and text."""

    def __init__(self, code: int, text: str):
        super().__init__(text)
        self.code = int(code)
        self.text = text


def servo_evaluator(body: str, terrain: str = "flat", seconds: float = 10.0, *,
                    timestep_ms: float = sec.SERVO_TIMESTEP_MS,
                    max_speed_rad_s: float = sec.SERVO_MAX_SPEED_RAD_S,
                    soft_start_speed_rad_s: float = sec.SERVO_SOFT_START_RAD_S,
                    loads: bool = False, imu: bool = False, slope_deg: float | None = None):
    """The ServoPopulationEvaluator of a replay: one nominal trial, one thread, `seconds` long.

    slope_deg: the terrain built as load_body builds it by name (the ramp starting a
    quarter body length ahead of the body's front), with that slope; the evaluator gets the
    Terrain itself, since it takes no terrain options. Raises ManifestError, BodyError or
    ValueError for a bad body or option."""
    timestep_s = timestep_ms * 1e-3
    terr = terrain
    if slope_deg is not None:
        from nervo.sim.world.body import load_body

        terr = load_body(body, terrain, timestep_s=timestep_s, slope_deg=slope_deg).terrain
    ev = ServoPopulationEvaluator(body, terr, randomization=None, nthread=1, duration_s=seconds,
                                  trials=1, timestep_s=timestep_s, max_speed_rad_s=max_speed_rad_s,
                                  soft_start_speed_rad_s=soft_start_speed_rad_s,
                                  loads=loads, imu=imu)
    ev.body  # load now: a bad body or option fails here, before anything runs
    return ev


def replay_servo(gait_bytes: bytes, ev, frame_every: int = 0, keep_all: bool = False):
    """Run one gait on a servo body: one nominal trial of ev (servo_evaluator).

    frame_every: keep the start pose and then the pose every frame_every control ticks (0:
    none); keep_all: also return every tick's pose (the viewer's playback).
    Returns (result dict, frames, all poses). Raises GaitRefused with nv_gait's reason when the
    evaluator does not run the image (its NaN distance: the firmware would refuse it)."""
    frames: list[np.ndarray] = []
    poses: list[np.ndarray] = []
    start = ev.body.qpos_start.copy()
    if frame_every:
        frames.append(start)
    if keep_all:
        poses.append(start)

    def rec(k, qpos, active):
        # called after every control tick (ServoPopulationEvaluator.run_images)
        if not active[0]:
            return
        if frame_every and (k + 1) % frame_every == 0:
            frames.append(qpos[0].copy())
        if keep_all:
            poses.append(qpos[0].copy())

    params = ev.draw_trials(0, 1)
    ep = ev.run_images([gait_bytes], params, [0],
                       record=rec if (frame_every or keep_all) else None)
    dist = float(ep.distance_m[0])
    if not np.isfinite(dist):
        code, text = _nvcore.gait_verify(bytes(gait_bytes), ev.manifest)
        if code == 0:
            raise GaitRefused(0, "the servo evaluator ran no distance for this image, though "
                                 "nv_gait accepts it")
        raise GaitRefused(code, text)
    ticks = int(ep.ticks[0])
    period_us = ev.control_period_us
    out = {"distance_m": dist, "fell": bool(ep.fell[0]), "ticks": ticks,
           "steps": ticks * int(ev.body.physics_steps_per_tick),
           "sim_time_s": round(ticks * period_us * 1e-6, 9), "control_period_us": period_us}
    return out, frames, poses


def frame_every_ticks(fps: int, period_us: int) -> int:
    """Control ticks between two frames at fps: round(1 / (fps x period)), at least 1."""
    return max(1, int(round(1e6 / (max(fps, 1) * period_us))))


CHECKER_RGB = ((0.86, 0.87, 0.84), (0.52, 0.56, 0.52))   # the floor's two squares, for drawing
CAMERAS = ("auto", "fixed", "track")
FIXED_MAX_LENGTHS = 8.0      # camera auto: fixed for a walk up to this many body lengths


def checker_square_m(size_m: float) -> float:
    """The floor's checker square for a body of size_m: about a third of a body length, on a
    1-2-5 step (a quadruped of 0.18 m: 0.05 m; a thesis body of 1 m: 0.5 m)."""
    target = max(size_m, 1e-3) / 3.0
    best = 1.0
    for decade in (0.001, 0.01, 0.1, 1.0, 10.0):
        for step in (1.0, 2.0, 5.0):
            v = step * decade
            if abs(np.log(v / target)) < abs(np.log(best / target)):
                best = v
    return best


def render_model(body, square_m: float, start_x_m: float | None = None):
    """The body's world compiled again for drawing only: the MJCF the physics model was
    compiled from (body.xml) with a checker texture and material added to the floor, nothing
    else changed. The replay's physics never runs on it (frames are qpos recorded from the
    evaluator's own model), so the floor's look cannot change a distance; its qpos layout is
    checked against the physics model, so a frame means the same pose in both. start_x_m: also
    a red line across the floor there (drawn only, it touches nothing)."""
    import mujoco

    spec = mujoco.MjSpec.from_string(body.xml)
    spec.add_texture(name="nervo_checker", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, rgb1=list(CHECKER_RGB[0]),
                     rgb2=list(CHECKER_RGB[1]), width=256, height=256)
    mat = spec.add_material(name="nervo_checker")
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "nervo_checker"
    mat.texuniform = True
    mat.texrepeat = [1.0 / (2.0 * square_m)] * 2      # the texture holds 2 x 2 squares
    floor = spec.geom("floor")
    floor.material = "nervo_checker"
    floor.rgba = [1.0, 1.0, 1.0, 1.0]
    if start_x_m is not None:
        # a red start line on the floor, touching nothing (contype = conaffinity = 0)
        spec.worldbody.add_geom(name="nervo_start_line", type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=[0.02 * square_m + 0.002, 2.0 * body.size_m, 0.0005],
                                pos=[start_x_m, 0.0, 0.0005], rgba=[0.85, 0.1, 0.1, 1.0],
                                contype=0, conaffinity=0)
    m = spec.compile()
    ref = body.model
    if (m.nq, m.nbody, m.njnt) != (ref.nq, ref.nbody, ref.njnt) or \
            not np.array_equal(m.jnt_qposadr, ref.jnt_qposadr):
        raise RuntimeError("the render model's layout differs from the physics model's")
    return m


def _overlay(image: np.ndarray, lines: list[str]) -> np.ndarray:
    """Text drawn into the top-left corner of an RGB frame (PIL, on a light box)."""
    from PIL import Image, ImageDraw, ImageFont

    h = image.shape[0]
    size = max(8, int(round(h / 16)))
    font = ImageFont.load_default(size=size)
    im = Image.fromarray(image)
    draw = ImageDraw.Draw(im, "RGBA")
    text = "\n".join(lines)
    x0, y0, x1, y1 = draw.multiline_textbbox((6, 4), text, font=font, spacing=2)
    draw.rectangle((x0 - 3, y0 - 2, x1 + 3, y1 + 3), fill=(255, 255, 255, 190))
    draw.multiline_text((6, 4), text, font=font, fill=(20, 20, 20, 255), spacing=2)
    return np.asarray(im)


def render_frames(body, frames, path: Path, size=(320, 240), fps: int = FPS, *,
                  distance_m: float | None = None, elevation_deg: float = -12.0,
                  azimuth_deg: float = 90.0, lookat_z_m: float | None = None,
                  track_body: int = 1, keep_rgba_prefix: str | None = None,
                  frame_dt_s: float | None = None, overlay: bool = True,
                  camera: str = "auto") -> int:
    """Render qpos frames with a side tracking camera into a GIF or MP4; returns frame count.

    The floor is a checker (render_model: drawing only, square checker_square_m), so the
    ground visibly passes under the tracked body. The camera tracks body track_body (the
    root), looks along +y at azimuth 90 (the sagittal plane, x to the right) from distance_m
    (default 2.2 body lengths + 0.5 m, the thesis bodies' framing), its initial look-at point
    at height lookat_z_m (default 0.4 x the start pose's height). Geoms of the world keep their
    colours, the body's become light orange, except geoms whose name starts with
    keep_rgba_prefix (a servo body's housings). overlay: each frame shows its time (frame k at
    k x frame_dt_s) and the distance so far, the centre of mass's x against the first frame's,
    as the evaluators measure it.

    camera: "fixed" frames the whole walk (the root's x range over all frames and a body length
    either side) from no closer than distance_m, so the body crosses the picture; "track"
    follows the root; "auto" (default) is fixed for a walk of up to FIXED_MAX_LENGTHS body
    lengths and tracking beyond (the body would be too small to see). A red line marks the
    start on the floor either way."""
    choose_gl()
    import imageio.v2 as imageio
    import mujoco

    if camera not in CAMERAS:
        raise ValueError(f"camera must be one of {', '.join(CAMERAS)}, got {camera!r}")
    square = checker_square_m(body.size_m)
    xs = [float(q[body.root_qpos_adr[0]]) for q in frames] or [0.0]
    x_start = float(body.qpos_start[body.root_qpos_adr[0]])
    span = max(xs) - min(xs)
    if camera == "auto":
        camera = "fixed" if span <= FIXED_MAX_LENGTHS * body.size_m else "track"
    m = render_model(body, square, x_start)  # colours, lights and the floor's look on a copy
    d = mujoco.MjData(m)
    w, h = size
    # the body in a light orange, the terrain left as it is; a brighter headlight
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0:
            continue
        if keep_rgba_prefix and (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or
                                 "").startswith(keep_rgba_prefix):
            continue
        m.geom_rgba[g] = (0.95, 0.55, 0.15, 1.0)
    m.vis.headlight.ambient[:] = (0.45, 0.45, 0.45)
    m.vis.headlight.diffuse[:] = (0.7, 0.7, 0.7)
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, w)
    m.vis.global_.offheight = max(m.vis.global_.offheight, h)
    cam = mujoco.MjvCamera()
    cam.distance = 2.2 * body.size_m + 0.5 if distance_m is None else distance_m
    cam.azimuth = azimuth_deg                # 90: look along +y, the sagittal plane
    cam.elevation = elevation_deg
    z = 0.4 * body.extent_z_m if lookat_z_m is None else lookat_z_m
    if camera == "track":
        cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        cam.trackbodyid = track_body         # the root body (planar or free root)
        cam.lookat[:] = (x_start, 0.0, z)
    else:
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        half_w = 0.5 * span + body.size_m    # the walk and a body length either side
        tan_h = np.tan(np.radians(m.vis.global_.fovy) / 2.0) * w / h
        cam.distance = max(cam.distance, half_w / tan_h)
        cam.lookat[:] = (0.5 * (min(xs) + max(xs)), 0.0, z)
    images = []
    com0 = None
    renderer = mujoco.Renderer(m, height=h, width=w)
    try:
        for k, q in enumerate(frames):
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            renderer.update_scene(d, camera=cam)
            img = renderer.render().copy()
            if overlay:
                com = float(d.subtree_com[track_body][0])
                com0 = com if com0 is None else com0
                lines = [f"distance {com - com0:+.2f} m"]
                if frame_dt_s:
                    lines.insert(0, f"t {k * frame_dt_s:5.2f} s")
                if h >= 200:
                    lines.append(f"squares {square * 100:g} cm")
                img = _overlay(img, lines)
            images.append(img)
    finally:
        renderer.close()

    suffix = path.suffix.lower()
    if suffix == ".gif":
        with atomic_path(path) as tmp:
            imageio.mimsave(tmp, images, duration=1000.0 / fps, loop=0)
    elif suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise DependencyError("MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg); or render "
                           "a .gif") from None
        with atomic_path(path) as tmp:
            imageio.mimsave(tmp, images, fps=fps, macro_block_size=1)
    return len(images)


def viewer(ev, gait_bytes: bytes, seconds: float) -> None:
    import time

    import mujoco
    import mujoco.viewer

    body = ev.body
    m = body.model
    d = body.make_data()
    terms, fall = ev._setup()["terminals"], ev._setup()["fall"]
    ctrl = _nvcore.CtrlBatch([gait_bytes], expect_body=body.manifest)
    with mujoco.viewer.launch_passive(m, d) as v:
        t0 = time.perf_counter()
        for k in range(int(round(seconds * 1000))):
            if not v.is_running() or fall.fell(d.sensordata):
                break
            tg = ctrl.tick(terms.q16(d.sensordata[None, :]))
            d.ctrl[:] = tg[0] / ONE
            mujoco.mj_step(m, d)
            mujoco.mj_forward(m, d)
            if k % 16 == 0:
                _show_at(v, d.time, t0)
        _until_closed(v)


def _show_at(v, sim_time_s: float, t0: float) -> None:
    """Draw the viewer's scene, then wait until sim_time_s of wall time since t0 (real time)."""
    import time

    v.sync()
    lag = sim_time_s - (time.perf_counter() - t0)
    if lag > 0:
        time.sleep(lag)


def _until_closed(v) -> None:
    import time

    while v.is_running():
        time.sleep(0.05)


def servo_viewer(body, poses, period_s: float) -> None:
    """Play a servo replay's recorded poses (one per control tick) in MuJoCo's viewer, in real
    time. A playback, not a second simulation: what is shown is the evaluator's run exactly."""
    import time

    import mujoco
    import mujoco.viewer

    m = body.model
    d = body.make_data()
    with mujoco.viewer.launch_passive(m, d) as v:
        t0 = time.perf_counter()
        for k, q in enumerate(poses):
            if not v.is_running():
                break
            d.qpos[:] = q
            d.time = k * period_s
            mujoco.mj_forward(m, d)
            _show_at(v, d.time, t0)
        _until_closed(v)


def body_of_image(name: str) -> str:
    """The body to replay an image on when --body is not given: the image's body name, or
    BASE:VARIANT when that name is a shipped servo body's variant (a gait evolved on
    "quadruped_xl330:ax12a" names the variant's manifest, "quadruped_ax12a")."""
    if name in available_bodies() or not name or "/" in name:
        return name
    for base in available_bodies():
        try:
            variants = json.loads((BODIES_DIR / base / MANIFEST_FILE).read_text()).get(
                "variants") or {}
            for key, file in variants.items():
                if json.loads((BODIES_DIR / base / file).read_text()).get("name") == name:
                    return f"{base}:{key}"
        except (OSError, ValueError, AttributeError, TypeError):
            continue        # a broken manifest elsewhere is not this replay's concern
    return name


