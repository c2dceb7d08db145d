"""Body manifests' common part: the fields every manifest has, parsed and checked
(host/bodies/manifest.py reads a manifest file; host/bodies/servo_manifest.py adds a servo body's
fields).

What the controller needs to know about a body, without the simulator.

A manifest (bodies/<name>/manifest.json, docs/bodies.md) names the body's MJCF file, its joints in
oscillator order (joint j owns neurons 2j and 2j+1, firmware/core/nv_ctrl.h) with their limits,
servo ids and joint-map gains, the bodies and feet that the thesis terminal set reads
(docs/thesis.md section 2), the fall rule (thesis 5.1) and the start pose. This module never
imports mujoco: `nervo genome-info` and the firmware tools read manifests on machines without the
simulator.

Every problem in a manifest is a ManifestError whose text names the file, the field and what is
wrong, e.g. "bodies/frog/manifest.json: joints[2].lo_rad: must be below hi_rad (1.3), got 1.5".
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from nervo.host.errors import InputError

MANIFEST_FORMAT = 1
MANIFEST_FILE = "manifest.json"
# The random constants of the thesis terminal set (docs/thesis.md section 2): the VM pushes them
# itself (PUSH_CONST), so they are not sensor terminals, but a GP terminal index can name them.
N_CONSTANTS = 4
TERMINAL_SETS = ("thesis", "onboard")  # onboard: servo bodies, host/bodies/servo_manifest.py
FALL_RULES = ("touch_except", "touch_any", "never")
# nv_ctrl.h limits: NV_MAX_JOINTS joints, NV_MAX_TERMINALS sensor terminals.
MAX_JOINTS = 16
MAX_TERMINALS = 128

BODIES_DIR = Path(__file__).resolve().parents[2] / "bodies"


class ManifestError(InputError):
    """A manifest that cannot be used; the text names the file, the field and the problem."""


@dataclass(frozen=True)
class Manifest:
    """One body's manifest, validated. Lists of joints are in oscillator order."""

    name: str
    path: Path                      # the manifest file
    mjcf_path: Path                 # the MJCF file, resolved against the manifest's folder
    description: str
    joint_names: tuple[str, ...]
    servo_ids: tuple[int, ...]
    joint_lo_rad: tuple[float, ...]
    joint_hi_rad: tuple[float, ...]
    joint_gain: tuple[float, ...]   # joint map gain per unit of (y_ext - y_flex), nv_ctrl.h
    bodies: tuple[str, ...]         # the b bodies of the terminal set, in terminal order
    feet: tuple[str, ...]           # the q feet, in terminal order; a subset of bodies
    fall_rule: str                  # one of FALL_RULES
    fall_rule_bodies: tuple[str, ...]  # the bodies the rule names, as written
    fall_bodies: tuple[str, ...]    # resolved: a ground contact of any of these is a fall
    terminal_set: str               # "thesis"
    start_root_pitch_rad: float
    start_joints_rad: tuple[float, ...]
    terminal_names: tuple[str, ...] = field(default=())

    @property
    def body_name(self) -> str:
        """The name a gait image's body signature carries (nv_gait.h; CtrlBatch expect_body)."""
        return self.name

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def n_neurons(self) -> int:
        """One oscillator unit (extensor, flexor) per joint: docs/thesis.md section 1."""
        return 2 * len(self.joint_names)

    @property
    def n_terminals(self) -> int:
        """Sensor terminals (the constants excluded)."""
        return len(self.terminal_names)

    @property
    def n_terminals_gp(self) -> int:
        """Terminals a GP leaf may name: the sensor terminals then the 4 random constants."""
        return len(self.terminal_names) + N_CONSTANTS

    def to_dict(self) -> dict:
        """A JSON-ready summary (used by `nervo bodies --json`)."""
        return {
            "name": self.name,
            "manifest": str(self.path),
            "mjcf": str(self.mjcf_path),
            "description": self.description,
            "joints": [
                {"name": n, "servo_id": s, "lo_rad": lo, "hi_rad": hi, "gain": g}
                for n, s, lo, hi, g in zip(self.joint_names, self.servo_ids, self.joint_lo_rad,
                                           self.joint_hi_rad, self.joint_gain)
            ],
            "bodies": list(self.bodies),
            "feet": list(self.feet),
            "fall": {"rule": self.fall_rule, "bodies": list(self.fall_rule_bodies),
                     "fall_bodies": list(self.fall_bodies)},
            "terminal_set": self.terminal_set,
            "n_joints": self.n_joints,
            "n_neurons": self.n_neurons,
            "n_terminals": self.n_terminals,
            "n_terminals_gp": self.n_terminals_gp,
            "terminal_names": list(self.terminal_names),
        }


def thesis_terminal_names(feet: tuple[str, ...] | list[str],
                          bodies: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The sensor terminals of docs/thesis.md section 2 (table 3.2), in the documented order.

    Order (docs/bodies.md): every foot's position x, y, z; every foot's velocity x, y, z; every
    foot's ground contact; every body's sagittal angle; every body's angular velocity; the centre
    of gravity's position x, y, z; its velocity x, y, z. That is 7q + 2b + 6 values; the thesis's
    t = 7q + 2b + 10 adds the 4 random constants.
    """
    names: list[str] = []
    names += [f"{f}.pos_{a}" for f in feet for a in "xyz"]
    names += [f"{f}.vel_{a}" for f in feet for a in "xyz"]
    names += [f"{f}.contact" for f in feet]
    names += [f"{b}.angle" for b in bodies]
    names += [f"{b}.angvel" for b in bodies]
    names += [f"cog.pos_{a}" for a in "xyz"]
    names += [f"cog.vel_{a}" for a in "xyz"]
    return tuple(names)


def available_bodies(bodies_dir: Path | None = None) -> list[str]:
    """Names of the bodies shipped in bodies/ (folders holding a manifest.json), sorted."""
    root = BODIES_DIR if bodies_dir is None else Path(bodies_dir)
    if not root.is_dir():
        return []
    return sorted(p.parent.name for p in root.glob(f"*/{MANIFEST_FILE}"))


def resolve_manifest_path(name_or_path: str | Path) -> Path:
    """A body name (bodies/<name>/manifest.json), a manifest file or a folder holding one."""
    text = str(name_or_path)
    p = Path(text)
    if p.is_file():
        return p
    if p.is_dir():
        if (p / MANIFEST_FILE).is_file():
            return p / MANIFEST_FILE
        raise ManifestError(f"{p}: folder has no {MANIFEST_FILE}")
    if "/" not in text and not text.endswith(".json"):
        candidate = BODIES_DIR / text / MANIFEST_FILE
        if candidate.is_file():
            return candidate
        known = ", ".join(available_bodies()) or "none"
        raise ManifestError(f"unknown body {text!r}: bodies shipped are {known}; "
                            f"or give the path of a {MANIFEST_FILE}")
    raise ManifestError(f"{p}: no such manifest file or folder")


class _Checker:
    """Field access with errors that name the file and the field."""

    def __init__(self, path: Path):
        self.path = path

    def fail(self, where: str, what: str) -> ManifestError:
        return ManifestError(f"{self.path}: {where}: {what}")

    def get(self, obj: dict, key: str, where: str, kind, *, default=None, required=True):
        here = f"{where}.{key}" if where else key
        if key not in obj:
            if required:
                raise self.fail(here, "missing (see docs/bodies.md for the manifest fields)")
            return default
        value = obj[key]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise self.fail(here, f"must be a finite number, got {value!r}")
            return float(value)
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(here, f"must be an integer, got {value!r}")
            return value
        if kind is str:
            if not isinstance(value, str) or not value:
                raise self.fail(here, f"must be a non-empty string, got {value!r}")
            return value
        if kind is list:
            if not isinstance(value, list):
                raise self.fail(here, f"must be a list, got {type(value).__name__}")
            return value
        if kind is dict:
            if not isinstance(value, dict):
                raise self.fail(here, f"must be an object, got {type(value).__name__}")
            return value
        raise TypeError(kind)

    def names(self, obj: dict, key: str, where: str = "", *, allow_empty=False) -> list[str]:
        items = self.get(obj, key, where, list)
        here = f"{where}.{key}" if where else key
        if not items and not allow_empty:
            raise self.fail(here, "must not be empty")
        for k, item in enumerate(items):
            if not isinstance(item, str) or not item:
                raise self.fail(f"{here}[{k}]", f"must be a non-empty name, got {item!r}")
        dup = sorted({n for n in items if items.count(n) > 1})
        if dup:
            raise self.fail(here, f"names repeated: {', '.join(dup)}")
        return items


def parse_manifest(raw, path: Path) -> Manifest:
    """Validate a decoded manifest (a dict); path names the file in errors and anchors mjcf."""
    path = Path(path)
    c = _Checker(path)
    if not isinstance(raw, dict):
        raise c.fail("top level", f"must be a JSON object, got {type(raw).__name__}")
    fmt = c.get(raw, "format", "", int)
    if fmt != MANIFEST_FORMAT:
        raise c.fail("format", f"version {fmt} is not known; this nervo reads format "
                               f"{MANIFEST_FORMAT}")
    name = c.get(raw, "name", "", str)
    description = c.get(raw, "description", "", str, default="", required=False)
    mjcf_rel = c.get(raw, "mjcf", "", str)
    mjcf_path = (path.parent / mjcf_rel).resolve()
    if not mjcf_path.is_file():
        raise c.fail("mjcf", f"file {mjcf_path} does not exist")

    joints = c.get(raw, "joints", "", list)
    if not joints:
        raise c.fail("joints", "must list at least one joint")
    if len(joints) > MAX_JOINTS:
        raise c.fail("joints", f"{len(joints)} joints; the controller takes at most {MAX_JOINTS} "
                               "(NV_MAX_JOINTS in firmware/core/nv_ctrl.h)")
    names, servo_ids, lo, hi, gain = [], [], [], [], []
    for k, j in enumerate(joints):
        where = f"joints[{k}]"
        if not isinstance(j, dict):
            raise c.fail(where, f"must be an object, got {type(j).__name__}")
        jn = c.get(j, "name", where, str)
        sid = c.get(j, "servo_id", where, int)
        if not 0 <= sid <= 252:
            # Dynamixel protocol 2.0: ids 0..252; 253-255 are reserved (0xFD, 0xFE broadcast)
            raise c.fail(f"{where}.servo_id", f"must be in 0..252 (Dynamixel ids), got {sid}")
        jlo = c.get(j, "lo_rad", where, float)
        jhi = c.get(j, "hi_rad", where, float)
        if not jlo < jhi:
            raise c.fail(f"{where}.lo_rad", f"must be below hi_rad ({jhi}), got {jlo}")
        if max(abs(jlo), abs(jhi)) > math.pi:
            raise c.fail(where, f"limits {jlo}..{jhi} rad leave -pi..pi")
        g = c.get(j, "gain", where, float, default=1.0, required=False)
        if not g > 0:
            raise c.fail(f"{where}.gain", f"must be > 0, got {g}")
        names.append(jn)
        servo_ids.append(sid)
        lo.append(jlo)
        hi.append(jhi)
        gain.append(g)
    for label, seq in (("name", names), ("servo_id", servo_ids)):
        dup = sorted({str(v) for v in seq if seq.count(v) > 1})
        if dup:
            raise c.fail("joints", f"joint {label}s repeated: {', '.join(dup)}")

    bodies = c.names(raw, "bodies")
    feet = c.names(raw, "feet")
    for k, f in enumerate(feet):
        if f not in bodies:
            raise c.fail(f"feet[{k}]", f"{f!r} is not one of bodies ({', '.join(bodies)})")

    fall = c.get(raw, "fall", "", dict)
    rule = c.get(fall, "rule", "fall", str)
    if rule not in FALL_RULES:
        raise c.fail("fall.rule", f"must be one of {', '.join(FALL_RULES)}, got {rule!r}")
    if rule == "never":
        rule_bodies = c.names(fall, "bodies", "fall", allow_empty=True) if "bodies" in fall \
            else []
        if rule_bodies:
            raise c.fail("fall.bodies", "must be empty for rule 'never'")
        fall_bodies: list[str] = []
    else:
        rule_bodies = c.names(fall, "bodies", "fall")
        for k, b in enumerate(rule_bodies):
            if b not in bodies:
                raise c.fail(f"fall.bodies[{k}]", f"{b!r} is not one of bodies "
                                                  f"({', '.join(bodies)})")
        if rule == "touch_any":
            fall_bodies = list(rule_bodies)
        else:
            fall_bodies = [b for b in bodies if b not in rule_bodies]

    terminal_set = c.get(raw, "terminal_set", "", str)
    if terminal_set not in TERMINAL_SETS:
        raise c.fail("terminal_set", f"must be one of {', '.join(TERMINAL_SETS)}, "
                                     f"got {terminal_set!r}")
    terminal_names = thesis_terminal_names(feet, bodies)
    if len(terminal_names) > MAX_TERMINALS:
        raise c.fail("bodies", f"{len(terminal_names)} sensor terminals; the controller reads at "
                               f"most {MAX_TERMINALS} (NV_MAX_TERMINALS)")

    start = c.get(raw, "start_pose", "", dict)
    pitch = c.get(start, "root_pitch_rad", "start_pose", float)
    sj = c.get(start, "joints_rad", "start_pose", dict)
    unknown = sorted(set(sj) - set(names))
    if unknown:
        raise c.fail("start_pose.joints_rad", f"unknown joints {', '.join(unknown)} "
                                              f"(joints are {', '.join(names)})")
    start_q = []
    for k, jn in enumerate(names):
        q = c.get(sj, jn, "start_pose.joints_rad", float)
        if not lo[k] <= q <= hi[k]:
            raise c.fail(f"start_pose.joints_rad.{jn}", f"{q} is outside the joint's limits "
                                                        f"{lo[k]}..{hi[k]}")
        start_q.append(q)

    return Manifest(
        name=name, path=path, mjcf_path=mjcf_path, description=description,
        joint_names=tuple(names), servo_ids=tuple(servo_ids), joint_lo_rad=tuple(lo),
        joint_hi_rad=tuple(hi), joint_gain=tuple(gain), bodies=tuple(bodies), feet=tuple(feet),
        fall_rule=rule, fall_rule_bodies=tuple(rule_bodies), fall_bodies=tuple(fall_bodies),
        terminal_set=terminal_set, start_root_pitch_rad=pitch, start_joints_rad=tuple(start_q),
        terminal_names=terminal_names,
    )


def parse_body_spec(spec: str | Path) -> tuple[str, str | None]:
    """A body spec `name[:variant]` ("quadruped_xl330", "quadruped_xl330:xl430") as (name,
    variant or None). A path that exists is returned whole, even with a ':' in it. The one
    parser of the form (docs/servo_robots.md); ManifestError for a malformed spec, naming the
    accepted form and, when the body is known, its variants. Whether the variant exists is the
    manifest's to say (nervo.host.bodies.servo_manifest)."""
    text = str(spec)
    if ":" not in text or Path(text).exists():
        return text, None
    name, _, variant = text.partition(":")
    if name and variant and ":" not in variant:
        return name, variant
    raise ManifestError(f"body {text!r}: give NAME or NAME:VARIANT (e.g. quadruped_xl330:xl430)"
                        f"{_variants_hint(name)}")


def _variants_hint(name: str) -> str:
    """'; NAME's variants are a, b' for a shipped body with variants, else ''."""
    try:
        raw = json.loads((BODIES_DIR / name / MANIFEST_FILE).read_text(encoding="utf-8"))
        keys = list(raw.get("variants") or {})
    except (OSError, ValueError, AttributeError):
        return ""
    return f"; {name}'s variants are {', '.join(keys)}" if keys else f"; {name} has no variants"
