"""Load a servo body (3-D, free root) with its servos modelled (2, 6).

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
- adds what H5's loader adds to every body (sim/world/body.py, called: the solver options,
floor-only
  collisions, the terrain, the terminal and fall sensors), plus the onboard sensors (joint
  angle, velocity, actuator force; an IMU site with framequat and gyro when declared);
- adds the keyframe "start": the manifest's start pose, lowered until the lowest geom is 1 mm
  above the floor.

Control rate: the controller runs every physics_steps_per_tick physics steps (the board's
control period over the 1 ms physics step); the gait's CPG step equals the control period.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from nervo.host.bodies.servo_manifest import ServoManifest, load_servo_manifest
from nervo.sim.world import body as thesis_body
from nervo.sim.world.body import BodyError, TIMESTEP_S
from nervo.sim.world.fall import ServoFallRule  # noqa: F401  (the older name, one rule)
from nervo.sim.world.servo_model import ServoActuators, servo_type
from nervo.sim.world.terrain import Terrain

SERVO_GEOM_PREFIX = "servo_"
IMU_SITE = "imu"


@dataclass(frozen=True)
class ServoBody(thesis_body.Body):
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


def _fail(path, element, what) -> BodyError:
    return BodyError(f"{path}: {element}: {what}")


def _check(raw: mujoco.MjModel, man: ServoManifest, path: Path) -> None:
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
    for j in range(raw.njnt):
        if j == root_j[0]:
            continue
        jn = mujoco.mj_id2name(raw, mujoco.mjtObj.mjOBJ_JOINT, j)
        if raw.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            raise _fail(path, f"<joint name={jn!r}>", "must be a hinge (one servo per joint)")
        if jn not in man.joint_names:
            raise _fail(path, f"<joint name={jn!r}>", f"not among the manifest's joints "
                        f"({', '.join(man.joint_names)})")
    for k, jn in enumerate(man.joint_names):
        j = mujoco.mj_name2id(raw, mujoco.mjtObj.mjOBJ_JOINT, jn)
        if j < 0:
            raise _fail(path, "<joint>", f"no joint named {jn!r} (manifest joints[{k}])")
        lo, hi = raw.jnt_range[j]
        if not raw.jnt_limited[j] or abs(lo - man.joint_lo_rad[k]) > 1e-9 or \
                abs(hi - man.joint_hi_rad[k]) > 1e-9:
            raise _fail(path, f"<joint name={jn!r}>", f"range must be the manifest's "
                        f"{man.joint_lo_rad[k]:g} {man.joint_hi_rad[k]:g}")
        g = mujoco.mj_name2id(raw, mujoco.mjtObj.mjOBJ_GEOM, SERVO_GEOM_PREFIX + jn)
        if g < 0 or raw.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            raise _fail(path, "<geom>", f"needs a box geom named {SERVO_GEOM_PREFIX}{jn}: the "
                        "housing of the joint's servo (the loader sizes it per servo model)")
    if raw.nu:
        raise _fail(path, "<actuator>", "the loader adds the servo actuators from the "
                    "manifest's servo models; remove the body file's actuators")
    for g in range(raw.ngeom):
        if int(raw.geom_type[g]) not in thesis_body._GEOM_TYPES:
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
    path = man.mjcf_path
    root = thesis_body._parse_xml(path)
    try:
        raw = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise BodyError(f"{path}: MuJoCo rejects the file: {exc}") from None
    _check(raw, man, path)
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
    terrain, extent_x, extent_z = thesis_body.place_start(mid, qpos, radr + 2, terrain,
                                                          terrain_options)

    sensor, root_body = thesis_body.prepare_world(root, terrain, nuserdata=nuserdata,
                                                  timestep_s=timestep_s)
    sensor.extend(thesis_body._sensors(man.base, root_body))
    sensor.extend(_onboard_sensors(root, man))
    keyframe = root.find("keyframe")
    if keyframe is None:
        keyframe = ET.SubElement(root, "keyframe")
    keyframe.insert(0, ET.Element("key", {
        "name": "start", "qpos": " ".join(repr(float(v)) for v in qpos),
        "ctrl": " ".join(repr(float(v)) for v in man.start_joints_rad)}))
    xml = ET.tostring(root, encoding="unicode")
    try:
        model = mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        raise BodyError(f"{path}: MuJoCo rejects the body with servos, terrain and sensors: "
                        f"{exc}") from None

    sensor_adr = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, s):
                  (int(model.sensor_adr[s]), int(model.sensor_dim[s]))
                  for s in range(model.nsensor)}
    jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in man.joint_names]
    return ServoBody(
        manifest=man, terrain=terrain, model=model, xml=xml, actuators=act,
        qpos_start=model.key_qpos[0].copy(),
        joint_qpos_adr=model.jnt_qposadr[jid].astype(np.int64),
        joint_dof_adr=model.jnt_dofadr[jid].astype(np.int64),
        root_qpos_adr=np.arange(int(model.jnt_qposadr[0]), int(model.jnt_qposadr[0]) + 7),
        body_ids=np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b)
                           for b in man.bodies], dtype=np.int64),
        sensor_adr=sensor_adr, extent_x_m=extent_x, extent_z_m=extent_z,
        total_mass_kg=float(model.body_subtreemass[1]),
    )


__all__ = ["ServoBody", "ServoFallRule", "load_servo_body"]
