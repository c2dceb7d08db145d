"""The servo map's host-side codec: ServoMap and ServoJoint, pack/unpack, derivation from a body's
manifest (docs/servo_map.md). `nervo servo-map` (host/servo/servo_map_cli.py) is the command.

The servo map tells the firmware which servo drives each joint of the gait, and how (ID,
direction, zero offset, tick limits, protocol, model, baud rate), plus the control loop's safety
numbers (max joint speed, soft-start speed, stop mode, bus fail limit, watchdog). The firmware
refuses START until one is stored. The payload is firmware/app/nv_servo_map.h's, byte for byte
(docs/firmware.md "Servo map").

from_manifest derives a map from bodies/BODY/manifest.json (servo_ids, joint limits in radians)
with the defaults below; from_dict reads the JSON that `nervo servo-map get --json` prints, or
overrides any of the derived fields (docs/servo_map.md).
"""
from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, fields, replace
from pathlib import Path

from nervo.host.servo import dxl_data
from nervo.host.servo.control_table import KNOWN_MODELS
from nervo.host.errors import InputError
from nervo.host.bodies import servo_manifest as sm
from nervo.host.bodies.manifest import load_manifest, parse_body_spec, resolve_manifest_path

FORMAT = 1
HEADER = struct.Struct("<BBBBiiHHHH")     # 20 bytes
JOINT = struct.Struct("<BbBBHhhh")        # 12 bytes
MAX_JOINTS = 16
MAX_SERVO_ID = 252

STOP_MODES = {"hold": 0, "torque-off": 1}
# The X series Baud Rate register (address 8) codes, as nv_servo_baud_bps
# (host/servo/data/dxl_models.json).
BAUDS_BPS = dxl_data.servo_map_bauds_bps()


@dataclass(frozen=True)
class Model:
    number: int
    name: str
    protocol: int
    ticks_per_rad: float     # position ticks per radian (ROBOTIS e-manual)
    center_ticks: int        # the middle of the position range: the default zero offset
    max_ticks: int           # Goal Position range 0..max_ticks in position control mode


# The models the firmware drives, from the one control table (host/servo/control_table.py)
MODELS = {k.number: Model(k.number, k.name, k.protocol, k.ticks_per_rad, k.center_count,
                          k.max_count)
          for k in KNOWN_MODELS.values()}

# Defaults of a map derived from a manifest (docs/servo_map.md says why each).
DEFAULT_MODEL = 1200                  # XL330-M288
DEFAULT_BAUD_BPS = 1_000_000
DEFAULT_MAX_SPEED_RAD_S = 4.0         # XL330-M288 no-load speed is ~10 rad/s at 5 V
DEFAULT_SOFT_START_RAD_S = 0.5
DEFAULT_BUS_FAIL_LIMIT = 5
DEFAULT_WATCHDOG_MS = 100
DEFAULT_RETURN_DELAY_US = 500         # X series factory Return Delay Time: 250 * 2 us


class ServoMapError(InputError):
    """A servo map that the firmware would refuse; the text names the field and the fix."""


@dataclass
class ServoJoint:
    servo_id: int
    direction: int = 1
    protocol: int = 2
    model: int = DEFAULT_MODEL
    baud_bps: int = DEFAULT_BAUD_BPS
    zero_ticks: int = 2048
    min_ticks: int = 0
    max_ticks: int = 4095
    name: str = ""            # the manifest's joint name; not sent (the firmware has none)


@dataclass
class ServoMap:
    joints: list[ServoJoint]
    stop_mode: str = "hold"
    max_speed_rad_s: float = DEFAULT_MAX_SPEED_RAD_S
    soft_start_speed_rad_s: float = DEFAULT_SOFT_START_RAD_S
    bus_fail_limit: int = DEFAULT_BUS_FAIL_LIMIT
    watchdog_ms: int = DEFAULT_WATCHDOG_MS
    return_delay_us: int = DEFAULT_RETURN_DELAY_US

    # --- checks: the firmware's (nv_servo_map_decode), so a bad map never reaches the board ---
    def check(self) -> None:
        if not 1 <= len(self.joints) <= MAX_JOINTS:
            raise ServoMapError(f"a servo map has 1 to {MAX_JOINTS} joints, this one "
                                f"{len(self.joints)}")
        if self.stop_mode not in STOP_MODES:
            raise ServoMapError(f"stop_mode {self.stop_mode!r}: give one of "
                                f"{', '.join(STOP_MODES)}")
        if not 0 < self.soft_start_speed_rad_s <= self.max_speed_rad_s < 32768:
            raise ServoMapError(
                f"speeds: need 0 < soft_start_speed_rad_s ({self.soft_start_speed_rad_s}) <= "
                f"max_speed_rad_s ({self.max_speed_rad_s})")
        for name in ("bus_fail_limit", "watchdog_ms"):
            if not 1 <= getattr(self, name) <= 0xFFFF:
                raise ServoMapError(f"{name} {getattr(self, name)}: give 1 to 65535")
        if not 0 <= self.return_delay_us <= 0xFFFF:
            raise ServoMapError(f"return_delay_us {self.return_delay_us}: give 0 to 65535")
        seen = set()
        for k, j in enumerate(self.joints):
            where = f"joint {k}" + (f" ({j.name})" if j.name else "")
            if not 0 <= j.servo_id <= MAX_SERVO_ID:
                raise ServoMapError(f"{where}: servo_id {j.servo_id} is not 0..{MAX_SERVO_ID}")
            if j.servo_id in seen:
                raise ServoMapError(f"{where}: servo_id {j.servo_id} is used twice")
            seen.add(j.servo_id)
            if j.direction not in (1, -1):
                raise ServoMapError(f"{where}: direction {j.direction}: give 1 or -1")
            m = MODELS.get(j.model)
            if m is None:
                known = ", ".join(f"{n} ({x.name})" for n, x in sorted(MODELS.items()))
                raise ServoMapError(f"{where}: model {j.model} is not one the firmware knows "
                                    f"({known})")
            if j.protocol != m.protocol:
                raise ServoMapError(f"{where}: {m.name} speaks protocol {m.protocol}, not "
                                    f"{j.protocol}")
            if j.baud_bps not in BAUDS_BPS:
                raise ServoMapError(f"{where}: baud_bps {j.baud_bps}: give one of "
                                    f"{', '.join(map(str, BAUDS_BPS))}")
            for t in ("zero_ticks", "min_ticks", "max_ticks"):
                if not -32768 <= getattr(j, t) <= 32767:
                    raise ServoMapError(f"{where}: {t} {getattr(j, t)} does not fit an i16")
            if not j.min_ticks < j.max_ticks:
                raise ServoMapError(f"{where}: min_ticks {j.min_ticks} must be below max_ticks "
                                    f"{j.max_ticks}")
            if j.min_ticks < 0 or j.max_ticks > m.max_ticks:
                raise ServoMapError(f"{where}: tick limits {j.min_ticks}..{j.max_ticks} lie "
                                    f"outside the {m.name}'s range 0..{m.max_ticks}")
        j0 = self.joints[0]
        if any((j.protocol, j.baud_bps) != (j0.protocol, j0.baud_bps) for j in self.joints):
            raise ServoMapError("all joints must share one protocol and baud rate: the loop "
                                "drives them on one bus")

    # --- the SERVO_MAP_SET / GET payload (docs/firmware.md "Servo map") ---
    def pack(self) -> bytes:
        self.check()
        out = HEADER.pack(FORMAT, len(self.joints), STOP_MODES[self.stop_mode], 0,
                          round(self.max_speed_rad_s * 65536),
                          round(self.soft_start_speed_rad_s * 65536),
                          self.bus_fail_limit, self.watchdog_ms, self.return_delay_us, 0)
        for j in self.joints:
            out += JOINT.pack(j.servo_id, j.direction, j.protocol, BAUDS_BPS.index(j.baud_bps),
                              j.model, j.zero_ticks, j.min_ticks, j.max_ticks)
        return out

    @classmethod
    def unpack(cls, p: bytes) -> "ServoMap":
        if len(p) < HEADER.size:
            raise ServoMapError(f"servo map of {len(p)} bytes is shorter than its header")
        fmt, n, stop, _, vmax, vsoft, fails, wd, delay, _ = HEADER.unpack_from(p)
        if fmt != FORMAT:
            raise ServoMapError(f"servo map format {fmt}: this nervo reads {FORMAT}")
        if len(p) != HEADER.size + n * JOINT.size:
            raise ServoMapError(f"servo map of {len(p)} bytes for {n} joints")
        modes = {v: k for k, v in STOP_MODES.items()}
        joints = []
        for k in range(n):
            sid, d, proto, baud, model, zero, lo, hi = JOINT.unpack_from(
                p, HEADER.size + k * JOINT.size)
            joints.append(ServoJoint(sid, d, proto, model,
                                     BAUDS_BPS[baud] if baud < len(BAUDS_BPS) else -baud,
                                     zero, lo, hi))
        return cls(joints, modes.get(stop, f"mode {stop}"), vmax / 65536, vsoft / 65536,
                   fails, wd, delay)

    # --- JSON (what get --json prints and set --file reads) ---
    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "joints"}
        d["joints"] = []
        for j in self.joints:
            jd = {f.name: getattr(j, f.name) for f in fields(j) if f.name != "name"}
            if j.name:
                jd = {"name": j.name, **jd}
            jd["model_name"] = MODELS[j.model].name if j.model in MODELS else None
            d["joints"].append(jd)
        return d


_HEADER_KEYS = {f.name: f.type for f in fields(ServoMap) if f.name != "joints"}
_JOINT_KEYS = {f.name for f in fields(ServoJoint)} | {"model_name"}


def _model_number(v, where: str) -> int:
    if isinstance(v, str):
        for m in MODELS.values():
            if m.name.lower() == v.lower():
                return m.number
        raise ServoMapError(f"{where}: model {v!r} is not known: give one of "
                            f"{', '.join(m.name for m in MODELS.values())} or its number")
    if isinstance(v, bool) or not isinstance(v, int):
        raise ServoMapError(f"{where}: model must be a number or a name, got {v!r}")
    return v


def _apply_joint(j: ServoJoint, over: dict, where: str) -> ServoJoint:
    if not isinstance(over, dict):
        raise ServoMapError(f"{where}: must be a JSON object, got {type(over).__name__}")
    unknown = set(over) - _JOINT_KEYS
    if unknown:
        raise ServoMapError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}; a joint "
                            f"has {', '.join(sorted(_JOINT_KEYS - {'model_name'}))}")
    changes = {}
    for k, v in over.items():
        if k == "model_name":
            continue   # printed by get for people; the number is what counts
        if k == "model":
            changes[k] = _model_number(v, where)
        elif k == "name":
            changes[k] = str(v)
        elif isinstance(v, bool) or not isinstance(v, int):
            raise ServoMapError(f"{where}: {k} must be an integer, got {v!r}")
        else:
            changes[k] = v
    j = replace(j, **changes)
    # a model given without its protocol takes the model's
    if "model" in changes and "protocol" not in changes and j.model in MODELS:
        j = replace(j, protocol=MODELS[j.model].protocol)
    return j


def _apply_header(m: ServoMap, over: dict, where: str) -> ServoMap:
    unknown = set(over) - set(_HEADER_KEYS) - {"joints"}
    if unknown:
        raise ServoMapError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}; the map "
                            f"has {', '.join(sorted(_HEADER_KEYS))} and joints")
    changes = {}
    for k, v in over.items():
        if k == "joints":
            continue
        if k == "stop_mode":
            if v not in STOP_MODES:
                raise ServoMapError(f"{where}: stop_mode {v!r}: give one of "
                                    f"{', '.join(STOP_MODES)}")
        elif k.endswith("_rad_s"):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ServoMapError(f"{where}: {k} must be a number, got {v!r}")
            v = float(v)
        elif isinstance(v, bool) or not isinstance(v, int):
            raise ServoMapError(f"{where}: {k} must be an integer, got {v!r}")
        changes[k] = v
    return replace(m, **changes)


def from_dict(d: dict, base: ServoMap | None = None, where: str = "servo map") -> ServoMap:
    """A map from its JSON; with base, d overrides base's fields. d["joints"] is a list (one
    object per joint, in the gait's joint order; with base, the same length, each overriding
    its joint) or, with base, an object keyed by the manifest's joint names."""
    if not isinstance(d, dict):
        raise ServoMapError(f"{where}: must be a JSON object, got {type(d).__name__}")
    joints_in = d.get("joints")
    if base is None:
        if not isinstance(joints_in, list) or not joints_in:
            raise ServoMapError(f"{where}: joints must be a non-empty list (or use "
                                "--from-manifest BODY to derive them)")
        joints = []
        for k, jd in enumerate(joints_in):
            w = f"{where}: joints[{k}]"
            if not isinstance(jd, dict) or "servo_id" not in jd:
                raise ServoMapError(f"{w}: needs at least servo_id")
            model = _model_number(jd.get("model", DEFAULT_MODEL), w)
            mdl = MODELS.get(model)
            start = ServoJoint(servo_id=0, model=model,
                               protocol=mdl.protocol if mdl else 2,
                               zero_ticks=mdl.center_ticks if mdl else 2048)
            joints.append(_apply_joint(start, jd, w))
        m = ServoMap(joints)
    else:
        joints = list(base.joints)
        if isinstance(joints_in, list):
            if len(joints_in) != len(joints):
                raise ServoMapError(f"{where}: joints lists {len(joints_in)} entries, the body "
                                    f"has {len(joints)} joints (or key them by joint name)")
            joints = [_apply_joint(j, o, f"{where}: joints[{k}]")
                      for k, (j, o) in enumerate(zip(joints, joints_in))]
        elif isinstance(joints_in, dict):
            names = [j.name for j in joints]
            for name, o in joints_in.items():
                if name not in names:
                    raise ServoMapError(f"{where}: joints.{name}: no such joint (the body has "
                                        f"{', '.join(names)})")
                k = names.index(name)
                joints[k] = _apply_joint(joints[k], o, f"{where}: joints.{name}")
        elif joints_in is not None:
            raise ServoMapError(f"{where}: joints must be a list or an object by joint name")
        m = replace(base, joints=joints)
    return _apply_header(m, d, where)


def from_manifest(manifest, overrides: dict | None = None) -> ServoMap:
    """The map derived from a manifest (servo_ids, lo_rad/hi_rad): XL330-M288 on protocol 2
    at 1 Mbps, direction +1, zero at 2048 ticks, tick limits = the joint limits at 4096 ticks a
    turn (rounded outward, so the gait's range is always inside them), stop mode hold. A model
    or direction override re-derives zero and limits in that model's units unless they are
    given too."""
    joints = [ServoJoint(servo_id=sid, name=name)
              for name, sid in zip(manifest.joint_names, manifest.servo_ids)]
    base = ServoMap(joints)
    m = from_dict(overrides, base, "override file") if overrides else base
    # tick fields not given explicitly follow the (maybe overridden) model, direction, zero
    given = _given_tick_fields(overrides or {}, manifest.joint_names)
    out = []
    for k, j in enumerate(m.joints):
        mdl = MODELS.get(j.model)
        if mdl is None:
            out.append(j)
            continue
        g = given[k]
        zero = j.zero_ticks if "zero_ticks" in g else mdl.center_ticks
        a = zero + j.direction * manifest.joint_lo_rad[k] * mdl.ticks_per_rad
        b = zero + j.direction * manifest.joint_hi_rad[k] * mdl.ticks_per_rad
        lo, hi = math.floor(min(a, b)), math.ceil(max(a, b))
        out.append(replace(j, zero_ticks=zero,
                           min_ticks=j.min_ticks if "min_ticks" in g else lo,
                           max_ticks=j.max_ticks if "max_ticks" in g else hi))
    m = replace(m, joints=out)
    m.check()
    return m


def check_within_manifest(m: ServoMap, manifest) -> None:
    """ServoMapError unless every joint's tick limits lie inside the manifest's joint limits
    (lo_rad..hi_rad in the joint's own model, zero and direction, rounded outward as
    from_manifest derives them): the firmware clamps every goal to the map's ticks, so a map
    wider than the manifest would let a gait drive a joint past what the body allows."""
    for k, j in enumerate(m.joints):
        mdl = MODELS.get(j.model)
        if mdl is None or k >= len(manifest.joint_lo_rad):
            continue
        lo_rad, hi_rad = manifest.joint_lo_rad[k], manifest.joint_hi_rad[k]
        a = j.zero_ticks + j.direction * lo_rad * mdl.ticks_per_rad
        b = j.zero_ticks + j.direction * hi_rad * mdl.ticks_per_rad
        lo, hi = math.floor(min(a, b)), math.ceil(max(a, b))
        if j.min_ticks < lo or j.max_ticks > hi:
            name = j.name or manifest.joint_names[k]
            raise ServoMapError(
                f"joint {k} ({name}): tick limits {j.min_ticks}..{j.max_ticks} are wider than "
                f"the manifest's joint limits {lo_rad:g}..{hi_rad:g} rad, {lo}..{hi} ticks: "
                "give limits inside them, or widen the joint in the manifest (and evolve the "
                "gait for it)")


def _given_tick_fields(over: dict, names) -> list[set]:
    given = [set() for _ in names]
    joints = over.get("joints") if isinstance(over, dict) else None
    if isinstance(joints, list):
        for k, o in enumerate(joints[:len(names)]):
            given[k] = set(o) if isinstance(o, dict) else set()
    elif isinstance(joints, dict):
        for name, o in joints.items():
            if name in names and isinstance(o, dict):
                given[list(names).index(name)] = set(o)
    return given


def read_json(path: str) -> dict:
    """The JSON object in `path`; InputError naming the file when it cannot be read."""
    try:
        return json.loads(Path(path).read_text())
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path} is not valid JSON: {exc}") from None


def load_body(name: str):
    """(manifest, servo fields or None) for --from-manifest. A servo body's manifest
    (nervo.host.bodies.servo_manifest: per-joint direction, zero and tick limits, the bus's model,
    protocol and baud) gives its servo fields in this module's JSON; a thesis body's manifest
    has none, and the map is derived with the defaults."""
    base_name, _ = parse_body_spec(name)
    try:
        raw = json.loads(resolve_manifest_path(base_name).read_text())
    except (OSError, ValueError):
        raw = None
    if isinstance(raw, dict) and sm.is_servo_manifest(raw):
        servo = sm.load_servo_manifest(name)
        return servo.base, servo.servo_map_dict()
    return load_manifest(name), None
