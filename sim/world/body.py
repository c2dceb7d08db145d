"""Load a body (MJCF + manifest) into a MuJoCo model on a terrain (item 1).

The body's MJCF file holds only the body: its tree, geoms, masses, joints and PD actuators. The
loader adds what every body shares, so the five thesis bodies run under the same rules:

- solver settings: the thesis step h = 1 ms (docs/thesis.md section 1) with the settings that were
  fast and stable here (docs/field_notes.md: implicitfast, pyramidal cone, Newton with 4 iterations
  and 4 line-search steps);
- floor-only collisions: every body geom gets contype 0, conaffinity 1 and every terrain geom
  contype 1, conaffinity 0, so the body's own parts never collide (docs/thesis.md section 4);
- the terrain (sim/world/terrain.py);
- the sensors the terminal set and the fall rule read (sim/world/terminals.py, sim/world/fall.py);
- a keyframe "start": the manifest's start pose, lowered until the lowest geom is 1 mm above the
  floor.

A servo body (its manifest's sensor model "onboard": 3-D, free root, servos modelled) goes
through the same load_body; the servo-specific edits of its MJCF are this module's second half
(the onboard model's part).

The body file (bodies/<name>/body.xml) holds the mechanics only: a root body with a
<freejoint>, hinges named as the manifest's joints with the manifest's ranges, and one box geom
named servo_<joint> per joint (the servo's housing). The loader, for the manifest's servo models
(sim/world/servo_model.py; a variant switches them without touching the MJCF):

- gives each servo_<joint> geom the model's mass and W x H x D (the box keeps its centre and
  orientation; a box's longest side stays its longest), and applies the manifest's
  geom_mass_kg overrides (brackets, battery of a variant);
- sets each joint's armature (reflected rotor inertia), damping (the back-EMF slope of the
  torque-speed line) and frictionloss;
- adds one general actuator per joint, in oscillator order: force = kp (ctrl - q) - kd qdot,
  clamped to +-stall torque; ctrl is the goal angle in radians (docs/servo_model.md);
- adds what every body gets (assemble: the solver options, floor-only collisions, the terrain,
  the terminal and fall sensors), plus the onboard sensors (joint angle, velocity, actuator
  force; an IMU site with framequat and gyro when declared);
- adds the keyframe "start": the manifest's start pose, lowered until the lowest geom is 1 mm
  above the floor.

Control rate: the controller runs every physics_steps_per_tick physics steps (the board's
control period over the 1 ms physics step); the gait's CPG step equals the control period.

Every problem is a BodyError whose text names the file, the element and what is wrong.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from nervo.host.bodies.manifest import Manifest, ManifestError, load_manifest, sensor_model
from nervo.host.bodies.servo_manifest import ServoManifest, load_servo_manifest
from nervo.sim.world.servo_model import ServoActuators, servo_type
from nervo.sim.world.terrain import Terrain, add_terrain
from nervo.host.errors import InputError

TIMESTEP_S = 0.001          # thesis: RK4 and physics both at h = 1 ms (docs/thesis.md section 1)
START_CLEARANCE_M = 0.001   # the start pose's lowest point above the floor
ROOT_JOINTS = (             # the planar root: slide x, slide z, hinge y, in this order
    ("root_x", mujoco.mjtJoint.mjJNT_SLIDE, (1.0, 0.0, 0.0)),
    ("root_z", mujoco.mjtJoint.mjJNT_SLIDE, (0.0, 0.0, 1.0)),
    ("root_pitch", mujoco.mjtJoint.mjJNT_HINGE, (0.0, 1.0, 0.0)),
)
_OPTION = {"timestep": f"{TIMESTEP_S}", "integrator": "implicitfast", "cone": "pyramidal",
           "solver": "Newton", "iterations": "4", "ls_iterations": "4"}
_GEOM_TYPES = {int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE),
               int(mujoco.mjtGeom.mjGEOM_BOX)}
_LIMIT_TOL = 1e-9


class BodyError(InputError):
    """A body that cannot be loaded; the text names the file, the element and the problem."""


@dataclass(frozen=True)
class Body:
    """A compiled body on a terrain, with the indices the terminals and the evaluator need.

    Actuator k drives manifest joint k (checked), so ctrl is in oscillator order.
    """

    manifest: Manifest
    terrain: Terrain
    model: mujoco.MjModel
    xml: str                         # the MJCF that was compiled (body + terrain + sensors)
    qpos_start: np.ndarray           # (nq,) the "start" keyframe, key index 0
    joint_qpos_adr: np.ndarray       # (n_joints,) qpos index of each manifest joint
    joint_dof_adr: np.ndarray        # (n_joints,) qvel index of each manifest joint
    root_qpos_adr: np.ndarray        # (3,) qpos index of root_x, root_z, root_pitch
    body_ids: np.ndarray             # (b,) model body id of each manifest body
    sensor_adr: dict                 # sensor name -> (sensordata address, dimension)
    extent_x_m: float                # the start pose's extent along x (m)
    extent_z_m: float                # the start pose's height (m)

    @property
    def name(self) -> str:
        return self.manifest.name

    @property
    def size_m(self) -> float:
        """The larger of the start pose's length and height: the body's 'one body length'."""
        return max(self.extent_x_m, self.extent_z_m)

    def make_data(self) -> mujoco.MjData:
        """A new MjData at the start keyframe, forwarded."""
        d = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, d, 0)
        mujoco.mj_forward(self.model, d)
        return d


def _fail(path: Path, element: str, what: str) -> BodyError:
    return BodyError(f"{path}: {element}: {what}")


def _parse_xml(path: Path) -> ET.Element:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        raise BodyError(f"{path}:{line}:{col}: not well-formed XML: {exc}") from None
    except OSError as exc:
        raise BodyError(f"{path}: cannot read: {exc}") from None
    if root.tag != "mujoco":
        raise _fail(path, f"<{root.tag}>", "the root element must be <mujoco>")
    world = root.findall("worldbody")
    if len(world) != 1:
        raise _fail(path, "<mujoco>", f"needs exactly one <worldbody>, found {len(world)}")
    for child in world[0]:
        if child.tag != "body":
            raise _fail(path, f"<worldbody>/<{child.tag} name={child.get('name')!r}>",
                        "the body file holds only the body: ground and other world geoms come "
                        "from the terrain (sim/world/terrain.py); remove it")
    if len(world[0].findall("body")) != 1:
        raise _fail(path, "<worldbody>", "needs exactly one root <body> (the planar root's body), "
                    f"found {len(world[0].findall('body'))}")
    for el in root.iter():
        if el.tag == "include" or "file" in el.attrib:
            raise _fail(path, f"<{el.tag}>", "the body file must be self-contained (no included "
                        "or asset files): the loader compiles it from a string")
    for sensor in root.findall("sensor"):
        if len(sensor):
            raise _fail(path, "<sensor>", "the loader adds the sensors the terminal set reads; "
                        "remove the body file's sensors")
    return root


def _read_body_file(man) -> tuple[Path, ET.Element, mujoco.MjModel]:
    """The manifest's MJCF file: (its path, its checked XML tree, the file compiled alone)."""
    path = man.mjcf_path
    root = _parse_xml(path)
    try:
        raw = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise BodyError(f"{path}: MuJoCo rejects the file: {exc}") from None
    return path, root, raw


def _compile(xml: str, path: Path, what: str) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise BodyError(f"{path}: MuJoCo rejects {what}: {exc}") from None


def _name(m: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i) or f"#{i}"


def _check_joints(m: mujoco.MjModel, man, path: Path, root_joints, *, planar: bool) -> None:
    """Every joint but the root's: a hinge (planar: about the y axis) named in the manifest;
    every manifest joint there, with the manifest's range."""
    for j in range(m.njnt):
        if j in root_joints:
            continue
        jn = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or \
                (planar and not np.allclose(np.abs(m.jnt_axis[j]), (0.0, 1.0, 0.0))):
            raise _fail(path, f"<joint name={jn!r}>", "must be a hinge about the y axis "
                        "(axis 0 1 0 or 0 -1 0): the bodies are planar (docs/thesis.md section 4)"
                        if planar else "must be a hinge (one servo per joint)")
        if jn not in man.joint_names:
            raise _fail(path, f"<joint name={jn!r}>", f"not among the manifest's joints "
                        f"({', '.join(man.joint_names)})" +
                        ("; weld the bodies instead or list it" if planar else ""))
    for k, jn in enumerate(man.joint_names):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
        if j < 0:
            raise _fail(path, "<joint>", f"no joint named {jn!r}, which the manifest lists "
                        f"as joints[{k}]")
        lo, hi = m.jnt_range[j]
        if not m.jnt_limited[j] or abs(lo - man.joint_lo_rad[k]) > _LIMIT_TOL or \
                abs(hi - man.joint_hi_rad[k]) > _LIMIT_TOL:
            have = f"range {lo:g} {hi:g}" if m.jnt_limited[j] else "no range"
            raise _fail(path, f"<joint name={jn!r}>", f"has {have}; the manifest says "
                        f"{man.joint_lo_rad[k]:g} {man.joint_hi_rad[k]:g} rad: make them agree")


def _check_model(m: mujoco.MjModel, man: Manifest, path: Path) -> None:
    """Semantic checks of the body file against the manifest and the planar-body rules."""
    # bodies
    names = [_name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, m.nbody)]
    missing = [b for b in man.bodies if b not in names]
    extra = [b for b in names if b not in man.bodies]
    if missing:
        raise _fail(path, "<body>", f"no body named {', '.join(missing)}, which the manifest "
                    f"{man.path} lists; the file's bodies are {', '.join(names)}")
    if extra:
        raise _fail(path, f"<body name={extra[0]!r}>", f"not in the manifest's bodies "
                    f"({man.path}); every body is a terminal-set body: add it there")
    root_id = 1
    # planar root
    jnts = [j for j in range(m.njnt) if m.jnt_bodyid[j] == root_id]
    if len(jnts) < 3:
        raise _fail(path, f"<body name={names[0]!r}>", "the root body needs the planar root "
                    "joints root_x (slide 1 0 0), root_z (slide 0 0 1), root_pitch (hinge 0 1 0)")
    for j, (jname, jtype, axis) in zip(jnts[:3], ROOT_JOINTS):
        got = _name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        if got != jname or m.jnt_type[j] != jtype or not np.allclose(m.jnt_axis[j], axis):
            kind = "slide" if jtype == mujoco.mjtJoint.mjJNT_SLIDE else "hinge"
            raise _fail(path, f"<joint name={got!r}>", f"expected the planar root joint "
                        f"{jname!r}, a {kind} with axis {' '.join(f'{a:g}' for a in axis)}")
    # every other joint: an actuated sagittal hinge named in the manifest
    _check_joints(m, man, path, jnts[:3], planar=True)
    # actuators: one PD position servo per manifest joint, in oscillator order
    if m.nu != man.n_joints:
        raise _fail(path, "<actuator>", f"has {m.nu} actuators; the manifest has "
                    f"{man.n_joints} joints and needs one <position> each, in its order")
    for k, jn in enumerate(man.joint_names):
        an = _name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, k)
        el = f"<actuator>/<position name={an!r}>"
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, jn)
        if m.actuator_trntype[k] != mujoco.mjtTrn.mjTRN_JOINT or m.actuator_trnid[k, 0] != j:
            target = _name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[k, 0])
            raise _fail(path, el, f"is actuator {k} and drives {target!r}; actuator {k} must "
                        f"drive joints[{k}] = {jn!r} (oscillator order)")
        kp = m.actuator_gainprm[k, 0]
        if not (kp > 0 and m.actuator_biasprm[k, 1] == -kp and m.actuator_biasprm[k, 2] <= 0
                and m.actuator_gaintype[k] == mujoco.mjtGain.mjGAIN_FIXED
                and m.actuator_biastype[k] == mujoco.mjtBias.mjBIAS_AFFINE
                and m.actuator_dyntype[k] == mujoco.mjtDyn.mjDYN_NONE):
            raise _fail(path, el, "must be a <position> actuator with kp > 0 and kv >= 0 "
                        "(the thesis's PD muscle, eq. 1.1)")
        lo, hi = m.actuator_ctrlrange[k]
        if not m.actuator_ctrllimited[k] or abs(lo - man.joint_lo_rad[k]) > _LIMIT_TOL or \
                abs(hi - man.joint_hi_rad[k]) > _LIMIT_TOL:
            raise _fail(path, el, f"ctrlrange must equal the joint's limits "
                        f"{man.joint_lo_rad[k]:g} {man.joint_hi_rad[k]:g}")
    for g in range(m.ngeom):
        if int(m.geom_type[g]) not in _GEOM_TYPES:
            gn = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
            raise _fail(path, f"<geom name={gn!r}>", "only capsule, sphere and box geoms are "
                        "supported (the loader places the start pose on the floor from them)")


def geom_bounds(m: mujoco.MjModel, d: mujoco.MjData, geoms=None) -> np.ndarray:
    """(ngeom, 3) lowest z, lowest x, highest x of each capsule/sphere/box geom (world, m)."""
    ids = range(m.ngeom) if geoms is None else geoms
    out = []
    for g in ids:
        c = d.geom_xpos[g]
        r = d.geom_xmat[g].reshape(3, 3)
        s = m.geom_size[g]
        t = m.geom_type[g]
        if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            ez = abs(r[2, 2]) * s[1] + s[0]
            ex = abs(r[0, 2]) * s[1] + s[0]
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            ez = ex = s[0]
        else:  # box
            ez = float(np.abs(r[2]) @ s)
            ex = float(np.abs(r[0]) @ s)
        out.append((c[2] - ez, c[0] - ex, c[0] + ex))
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def _sensors(man: Manifest, root_body: str) -> list[ET.Element]:
    """Sensors for the terminal set and the fall rule; names are what Body.sensor_adr holds."""
    els = []
    for f in man.feet:
        # a foot's position and velocity: its centre of mass (objtype body = inertial frame)
        els.append(ET.Element("framepos", {"name": f"{f}.pos", "objtype": "body", "objname": f}))
        els.append(ET.Element("framelinvel", {"name": f"{f}.vel", "objtype": "body",
                                              "objname": f}))
    for b in man.bodies:
        # the body frame (xbody), whose rest orientation the MJCF file defines
        els.append(ET.Element("framequat", {"name": f"{b}.quat", "objtype": "xbody",
                                            "objname": b}))
        els.append(ET.Element("frameangvel", {"name": f"{b}.angvel", "objtype": "xbody",
                                              "objname": b}))
    els.append(ET.Element("subtreecom", {"name": "cog.pos", "body": root_body}))
    els.append(ET.Element("subtreelinvel", {"name": "cog.vel", "body": root_body}))
    for b in man.bodies:
        # ground contact of the body: only world geoms can touch it (floor-only collisions).
        # data="found" keeps the sensor at the position stage (MuJoCo XML reference, contact).
        els.append(ET.Element("contact", {"name": f"{b}.touch", "body1": b, "data": "found",
                                          "num": "1"}))
    return els


def place_start(model: mujoco.MjModel, qpos: np.ndarray, z_index: int,
                terrain: Terrain | str, terrain_options: dict) -> tuple[Terrain, float, float]:
    """Lower the start pose (qpos, changed in place at z_index) until its lowest geom is
    START_CLEARANCE_M above the floor, and make the terrain: a terrain named by kind starts a
    quarter of the body's size ahead of its front, unless terrain_options say where.

    Returns (terrain, extent_x_m, extent_z_m) of the start pose."""
    d = mujoco.MjData(model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(model, d)
    qpos[z_index] = START_CLEARANCE_M - geom_bounds(model, d)[:, 0].min()
    d.qpos[:] = qpos
    mujoco.mj_kinematics(model, d)
    bounds = geom_bounds(model, d)
    extent_x = float(bounds[:, 2].max() - bounds[:, 1].min())
    # a geom's top is as far above its centre as its bottom is below (symmetric shapes)
    extent_z = float(np.max(2.0 * d.geom_xpos[:, 2] - bounds[:, 0]))
    front_x = float(bounds[:, 2].max())
    if isinstance(terrain, str):
        opts = dict(terrain_options)
        opts.setdefault("start_m", front_x + 0.25 * max(extent_x, extent_z))
        try:
            terrain = Terrain(kind=terrain, **opts)
        except TypeError as exc:
            raise ValueError(f"bad terrain option: {exc}") from None
    elif terrain_options:
        terrain = replace(terrain, **terrain_options)
    return terrain, extent_x, extent_z


def prepare_world(root: ET.Element, terrain: Terrain, *, nuserdata: int = 0,
                  timestep_s: float | None = None) -> tuple[ET.Element, str | None]:
    """What every loader adds to a body's MJCF before compiling: the solver options
    (docs/field_notes.md), per-simulation userdata, floor-only collisions (self-collision off, each
    geom collides with the terrain only), the terrain, and a <sensor> element.

    Returns the <sensor> element to fill and the root body's name (None if it has none).
    """
    option = root.find("option")
    if option is None:
        option = ET.Element("option")
        root.insert(0, option)
    option.attrib.update(_OPTION)
    if timestep_s is not None:
        option.set("timestep", repr(float(timestep_s)))
    if nuserdata:
        size = root.find("size")
        if size is None:
            size = ET.SubElement(root, "size")
        size.set("nuserdata", str(int(nuserdata)))
    world = root.find("worldbody")
    for g in world.iter("geom"):
        g.set("contype", "0")
        g.set("conaffinity", "1")
    add_terrain(root, terrain)
    sensor = root.find("sensor")
    if sensor is None:
        sensor = ET.SubElement(root, "sensor")
    return sensor, world.find("body").get("name")


def load_body(name_or_path, terrain: Terrain | str = "flat", *, nuserdata: int = 0,
              timestep_s: float | None = None, variant: str | None = None,
              **terrain_options) -> Body:
    """Load bodies/<name> (or a manifest path) on a terrain: every body, thesis or servo.

    Args:
      name_or_path: a body name ("name:variant" for a servo body's variant) or the path of a
        manifest.json (or its folder, or a variant file).
      terrain: a Terrain, or a terrain kind ("flat", "ramp", "rough") built with
        terrain_options (Terrain's fields). If start_m is not given, the ramp or rough patch
        starts 0.25 body sizes ahead of the body's front.
      nuserdata: mjData.userdata size, for per-simulation controller state.
      timestep_s: the physics step (None: TIMESTEP_S, the thesis's 1 ms).
      variant: a servo body's variant (as "name:variant").

    Returns:
      The Body; for a servo body (the manifest's sensor model "onboard",
      nervo.host.bodies.manifest.sensor_model) a ServoBody, its servos, onboard sensors and
      free root added by sim/world/servo_body.py. Raises BodyError (bad MJCF) or ManifestError
      (bad manifest).
    """
    if variant is not None or sensor_model(name_or_path) == "onboard":
        return load_servo_body(name_or_path, terrain, variant=variant,
                               timestep_s=TIMESTEP_S if timestep_s is None else timestep_s,
                               nuserdata=nuserdata, **terrain_options)
    man = load_manifest(name_or_path)
    path, root, raw = _read_body_file(man)
    _check_model(raw, man, path)

    # start pose: joints from the manifest, root lowered onto the floor
    qpos = raw.qpos0.copy()
    rq = [raw.jnt_qposadr[mujoco.mj_name2id(raw, mujoco.mjtObj.mjOBJ_JOINT, n)]
          for n, _, _ in ROOT_JOINTS]
    jq = [raw.jnt_qposadr[mujoco.mj_name2id(raw, mujoco.mjtObj.mjOBJ_JOINT, n)]
          for n in man.joint_names]
    qpos[rq] = 0.0
    qpos[rq[2]] = man.start_root_pitch_rad
    qpos[jq] = man.start_joints_rad
    fields = assemble(root, man, man, path, raw, qpos, rq[1], terrain, terrain_options,
                      nuserdata=nuserdata, timestep_s=timestep_s,
                      what="the body with terrain and sensors")
    rid = [mujoco.mj_name2id(fields["model"], mujoco.mjtObj.mjOBJ_JOINT, n)
           for n, _, _ in ROOT_JOINTS]
    return Body(root_qpos_adr=fields["model"].jnt_qposadr[rid].astype(np.int64), **fields)


def assemble(root: ET.Element, man, sensor_man: Manifest, path: Path, start_model, qpos,
             z_index: int, terrain, terrain_options: dict, *, nuserdata: int = 0,
             timestep_s: float | None = None, extra_sensors=None, what: str) -> dict:
    """What every loader does once the body file is checked and its start pose set: lower the
    start pose onto the floor and make the terrain (place_start), add the world (prepare_world),
    the terminal and fall sensors (of sensor_man, then extra_sensors(root)'s), the keyframe
    "start"; compile; the indices. Returns Body's fields but root_qpos_adr."""
    terrain, extent_x, extent_z = place_start(start_model, qpos, z_index, terrain,
                                              terrain_options)
    # the compiled model: loader's options, floor-only collisions, terrain, sensors, keyframe
    sensor, root_body = prepare_world(root, terrain, nuserdata=nuserdata, timestep_s=timestep_s)
    if not root_body:
        raise _fail(path, "<worldbody>/<body>", "the root body needs a name")
    sensor.extend(_sensors(sensor_man, root_body))
    if extra_sensors is not None:
        sensor.extend(extra_sensors(root))
    keyframe = root.find("keyframe")
    if keyframe is None:
        keyframe = ET.SubElement(root, "keyframe")
    keyframe.insert(0, ET.Element("key", {
        "name": "start", "qpos": " ".join(repr(float(v)) for v in qpos),
        "ctrl": " ".join(repr(float(v)) for v in man.start_joints_rad)}))
    xml = ET.tostring(root, encoding="unicode")
    model = _compile(xml, path, what)

    sensor_adr = {}
    for s in range(model.nsensor):
        sensor_adr[_name(model, mujoco.mjtObj.mjOBJ_SENSOR, s)] = (
            int(model.sensor_adr[s]), int(model.sensor_dim[s]))
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in man.joint_names]
    return dict(
        manifest=man, terrain=terrain, model=model, xml=xml,
        qpos_start=model.key_qpos[0].copy(),
        joint_qpos_adr=model.jnt_qposadr[jid].astype(np.int64),
        joint_dof_adr=model.jnt_dofadr[jid].astype(np.int64),
        body_ids=np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
                           for b in man.bodies], dtype=np.int64),
        sensor_adr=sensor_adr, extent_x_m=extent_x, extent_z_m=extent_z,
    )


# --- servo bodies: the onboard model's edits of the MJCF ------------------------
SERVO_GEOM_PREFIX = "servo_"
IMU_SITE = "imu"


@dataclass(frozen=True)
class ServoBody(Body):
    """A compiled servo body on a terrain (sim/world/body.py's Body: name, size_m, make_data).
    Actuator k drives manifest joint k. root_qpos_adr is the free joint's 7 qpos indices, x y z qw
    qx qy qz ([0] is x, as in Body); manifest is a ServoManifest."""

    actuators: ServoActuators
    total_mass_kg: float

    @property
    def control_period_s(self) -> float:
        return self.manifest.board.control_period_s

    @property
    def physics_steps_per_tick(self) -> int:
        return int(round(self.control_period_s / self.model.opt.timestep))


def _check_servo_model(raw: mujoco.MjModel, man: ServoManifest, path: Path) -> None:
    names = [mujoco.mj_id2name(raw, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(1, raw.nbody)]
    missing = [b for b in man.bodies if b not in names]
    extra = [b for b in names if b not in man.bodies]
    if missing or extra:
        raise _fail(path, "<body>", f"bodies differ from the manifest's: missing "
                    f"{', '.join(missing) or 'none'}, not listed {', '.join(extra) or 'none'}")
    root_j = [j for j in range(raw.njnt) if raw.jnt_bodyid[j] == 1]
    if len(root_j) != 1 or raw.jnt_type[root_j[0]] != mujoco.mjtJoint.mjJNT_FREE:
        raise _fail(path, f"<body name={names[0]!r}>", "a servo body's root needs exactly one "
                    "<freejoint/> (3-D, free root)")
    _check_joints(raw, man, path, root_j, planar=False)
    for jn in man.joint_names:
        g = mujoco.mj_name2id(raw, mujoco.mjtObj.mjOBJ_GEOM, SERVO_GEOM_PREFIX + jn)
        if g < 0 or raw.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            raise _fail(path, "<geom>", f"needs a box geom named {SERVO_GEOM_PREFIX}{jn}: the "
                        "housing of the joint's servo (the loader sizes it per servo model)")
    if raw.nu:
        raise _fail(path, "<actuator>", "the loader adds the servo actuators from the "
                    "manifest's servo models; remove the body file's actuators")
    for g in range(raw.ngeom):
        if int(raw.geom_type[g]) not in _GEOM_TYPES:
            gn = mujoco.mj_id2name(raw, mujoco.mjtObj.mjOBJ_GEOM, g)
            raise _fail(path, f"<geom name={gn!r}>", "only capsule, sphere and box geoms")


def _servo_geoms(root: ET.Element, man: ServoManifest, path: Path) -> None:
    """Mass and size of every servo housing from its model; geom_mass_kg overrides."""
    geoms = {g.get("name"): g for g in root.iter("geom") if g.get("name")}
    for jn, model in zip(man.joint_names, man.servo_models):
        st = servo_type(model)
        g = geoms[SERVO_GEOM_PREFIX + jn]
        # keep the file's orientation: its sides sorted by length get the model's sides
        # sorted by length (W x H x D), so a housing laid on its side stays so
        old = [float(v) for v in _geom_size(root, g).split()]
        g.attrib.pop("class", None)
        g.set("type", "box")
        order = np.argsort(old)
        new = np.empty(3)
        new[order] = np.sort(np.array(st.size_m) / 2.0)
        g.set("size", " ".join(repr(float(v)) for v in new))
        g.set("mass", repr(float(st.mass_kg)))
        if "rgba" not in g.attrib:
            g.set("rgba", "0.15 0.15 0.15 1")
    for name, mass in man.geom_mass_kg.items():
        if name not in geoms:
            raise _fail(man.path, f"geom_mass_kg.{name}", f"no geom named {name!r} in {path}")
        geoms[name].set("mass", repr(float(mass)))


def _geom_size(root: ET.Element, g: ET.Element) -> str:
    """A geom's size, its own or its class default's."""
    if g.get("size"):
        return g.get("size")
    cls = g.get("class")
    for d in root.iter("default"):
        if d.get("class") == cls:
            dg = d.find("geom")
            if dg is not None and dg.get("size"):
                return dg.get("size")
    raise _fail("", f"<geom name={g.get('name')!r}>", "a servo housing needs a size")


def _joint_params(root: ET.Element, man: ServoManifest, act: ServoActuators) -> None:
    joints = {j.get("name"): j for j in root.iter("joint")}
    for k, jn in enumerate(man.joint_names):
        j = joints[jn]
        j.set("armature", repr(float(act.armature_kg_m2[k])))
        j.set("damping", repr(float(act.damping_nm_s[k])))
        j.set("frictionloss", repr(float(act.frictionloss_nm[k])))


def _actuators(root: ET.Element, man: ServoManifest, act: ServoActuators) -> None:
    el = root.find("actuator")
    if el is None:
        el = ET.SubElement(root, "actuator")
    for k, jn in enumerate(man.joint_names):
        kp, kd, tau = act.kp_nm_per_rad[k], act.kd_nm_s_per_rad[k], act.stall_torque_nm[k]
        el.append(ET.Element("general", {
            "name": jn, "joint": jn, "gaintype": "fixed", "biastype": "affine",
            "gainprm": repr(float(kp)), "biasprm": f"0 {-float(kp)!r} {-float(kd)!r}",
            "ctrllimited": "true",
            "ctrlrange": f"{man.joint_lo_rad[k]!r} {man.joint_hi_rad[k]!r}",
            "forcelimited": "true", "forcerange": f"{-float(tau)!r} {float(tau)!r}"}))


def _onboard_sensors(root: ET.Element, man: ServoManifest) -> list[ET.Element]:
    els = []
    for jn in man.joint_names:
        els.append(ET.Element("jointpos", {"name": f"{jn}.q", "joint": jn}))
        els.append(ET.Element("jointvel", {"name": f"{jn}.qdot", "joint": jn}))
        els.append(ET.Element("actuatorfrc", {"name": f"{jn}.force", "actuator": jn}))
    if man.imu is not None:
        body = next(b for b in root.iter("body") if b.get("name") == man.imu.body)
        body.append(ET.Element("site", {"name": IMU_SITE, "pos": "0 0 0", "size": "0.004"}))
        els.append(ET.Element("framequat", {"name": "imu.quat", "objtype": "site",
                                            "objname": IMU_SITE}))
        els.append(ET.Element("gyro", {"name": "imu.gyro", "site": IMU_SITE}))
    if man.tilt_body is not None and man.tilt_body != (man.imu.body if man.imu else None):
        els.append(ET.Element("framequat", {"name": f"{man.tilt_body}.tilt_quat",
                                            "objtype": "xbody", "objname": man.tilt_body}))
    return els


def _quat_pitch(pitch: float) -> np.ndarray:
    return np.array([math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0])


def load_servo_body(name_or_path, terrain: Terrain | str = "flat", *, variant: str | None = None,
                    timestep_s: float = TIMESTEP_S, nuserdata: int = 0,
                    **terrain_options) -> ServoBody:
    """Load a servo body ("quadruped_xl330", "biped_xl330:xl430", a manifest path, a variant
    file) on a terrain. Raises BodyError (MJCF) or ManifestError (manifest)."""
    man = load_servo_manifest(name_or_path, variant)
    path, root, raw = _read_body_file(man)
    _check_servo_model(raw, man, path)
    act = ServoActuators.of(man.servo_models)
    _servo_geoms(root, man, path)
    _joint_params(root, man, act)
    _actuators(root, man, act)
    period_steps = man.board.control_period_us * 1e-6 / timestep_s
    if abs(period_steps - round(period_steps)) > 1e-9:
        raise _fail(man.path, "board.control_period_us", f"must be a whole number of "
                    f"{timestep_s * 1e3:g} ms physics steps")

    # start pose: joints from the manifest, root pitched and lowered onto the floor
    mid = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    qpos = mid.qpos0.copy()
    radr = int(mid.jnt_qposadr[0])
    jq = [mid.jnt_qposadr[mujoco.mj_name2id(mid, mujoco.mjtObj.mjOBJ_JOINT, n)]
          for n in man.joint_names]
    qpos[radr:radr + 3] = 0.0
    qpos[radr + 3:radr + 7] = _quat_pitch(man.start_root_pitch_rad)
    qpos[jq] = man.start_joints_rad
    fields = assemble(
        root, man, man.base, path, mid, qpos, radr + 2, terrain, terrain_options,
        nuserdata=nuserdata, timestep_s=timestep_s,
        extra_sensors=lambda r: _onboard_sensors(r, man),
        what="the body with servos, terrain and sensors")
    model = fields["model"]
    return ServoBody(
        actuators=act,
        root_qpos_adr=np.arange(int(model.jnt_qposadr[0]), int(model.jnt_qposadr[0]) + 7),
        total_mass_kg=float(model.body_subtreemass[1]), **fields)


__all__ = ["Body", "BodyError", "IMU_SITE", "ManifestError", "SERVO_GEOM_PREFIX", "ServoBody",
           "TIMESTEP_S", "assemble", "geom_bounds", "load_body", "load_servo_body"]
