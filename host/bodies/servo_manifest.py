"""Servo-body manifests: the joint-to-servo map, the bus, the board and the onboard terminal set.

A servo body's manifest (bodies/biped_xl330/manifest.json, docs/servo_robots.md) is a thesis-body
manifest (nervo.host.bodies.manifest, docs/bodies.md) with these additions:

- per joint: `direction` (+1/-1), `zero_ticks`, `min_ticks`, `max_ticks` and optionally `model`
  (a servo model name overriding the bus's);
- `servo_bus`: `model` (a servo model name, e.g. "XL330-M288"), `protocol` (1 or 2), `baud_bps`,
  `return_delay_us`;
- `board`: `name`, `target` (the CPU, e.g. "cortex-m0plus"), `control_period_us`,
  `bus_latency_ticks` (1 or 2), `program_height`;
- `imu`: null, or {"body": ..., "part": ..., "mass_kg": ...};
- `fall`: the thesis rules plus optional `tilt_body` and `tilt_max_rad` (a fall when that body's
  up axis leans further than this from the vertical);
- `terminal_set`: "onboard", with `onboard_terminals`: {"load": true/false};
- `variants`: {"xl430": "variant_xl430.json", ...}, files that name `variant_of` (the base
  manifest) and override `servo_bus`, `board`, `joints` (by name) and `geom_mass_kg`.

The field names of a joint's servo entry are those of host/servo/servo_map.py's ServoJoint
(servo_id, direction, protocol, model, baud_bps, zero_ticks, min_ticks, max_ticks), so one map
feeds the simulator, the gait image (servo_ids) and `nervo servo-map set --from-manifest`.

The common fields are checked by nervo.host.bodies.manifest.parse_manifest (called, not copied).
This module never imports mujoco.
"""
from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

from nervo.host.servo import dxl_data
from nervo.host.bodies.manifest_base import (Manifest, ManifestError, N_CONSTANTS, MAX_TERMINALS,
                                      parse_body_spec, parse_manifest, resolve_manifest_path)

SERVO_TERMINAL_SET = "onboard"
BAUDS_BPS = dxl_data.servo_map_bauds_bps()
BOARD_TARGETS = ("cortex-m0plus", "cortex-m4", "cortex-m7")


@dataclass(frozen=True)
class ServoRegisters:
    """What the firmware knows of a model (firmware/app/nv_dxl_models.h; ROBOTIS e-manual).

    The Q0.32 constants are the firmware's integers, so conversions here are bit-exact with
    nv_servo_ticks_to_rad, nv_servo_velocity_to_rad_s and nv_servo_load_to_nm. load_unit_q32
    (ours, the firmware's load terminal): N m per register unit * 2^32.
    """

    name: str
    number: int
    protocol: int
    tick_min: int                 # the position register's range in position mode
    tick_max: int
    center_ticks: int             # the middle of the range: the default zero offset
    rad_per_tick_q32: int
    ticks_per_rad_q16: int
    rad_s_per_unit_q32: int
    velocity_sign_bit10: bool     # AX: bits 0-9 magnitude, bit 10 set = clockwise (negative)
    load_register: str            # "current_ma" (XL330), "load_permille" (XL430, AX-12A)
    load_sign_bit10: bool
    load_unit_q32: int            # N m per load register unit, * 2^32 (see sim/world/servo_model.py)

    @property
    def rad_per_tick(self) -> float:
        return self.rad_per_tick_q32 / 2.0 ** 32

    @property
    def ticks_per_rad(self) -> float:
        return 1.0 / self.rad_per_tick


def _registers(m: dxl_data.ModelSpec) -> ServoRegisters:
    """A simulated model's ServoRegisters, its constants derived in nervo.host.servo.dxl_data (the
    same derivation tools/gen_dxl_header.py writes into firmware/app/nv_dxl_models.h)."""
    fw = m.firmware_registers()
    return ServoRegisters(m.name, m.number, m.protocol, 0, m.max_count, m.center_count,
                          m.rad_per_tick_q32, m.ticks_per_rad_q16, m.rad_s_per_unit_q32,
                          fw.velocity_sign_bit10, m.load["register"], fw.load_sign_bit10,
                          m.load_unit_q32)


# The load units (host/servo/data/dxl_models.json): XL330-M288 Present Current, 1 mA, 0.52 N m at
# the 1.47 A stall (5 V); XL430-W250 Present Load, 0.1 % of 1.4 N m; AX-12A Present Load, 1023 =
# 100 % of 1.5 N m (e-manual). The sim and the firmware share them.
SERVO_REGISTERS = {m.name: _registers(m) for m in dxl_data.simulated_models()}


@dataclass(frozen=True)
class ServoJointMap:
    """One joint's servo, with host/servo/servo_map.py ServoJoint's field names."""

    name: str
    servo_id: int
    direction: int
    protocol: int
    model: str                    # a SERVO_REGISTERS name
    baud_bps: int
    zero_ticks: int
    min_ticks: int
    max_ticks: int

    @property
    def registers(self) -> ServoRegisters:
        return SERVO_REGISTERS[self.model]

    @property
    def model_number(self) -> int:
        return self.registers.number

    def rad_to_ticks_float(self, angle_rad: float) -> float:
        return self.zero_ticks + self.direction * angle_rad * self.registers.ticks_per_rad


@dataclass(frozen=True)
class Board:
    name: str
    target: str
    control_period_us: int
    bus_latency_ticks: int
    program_height: int

    @property
    def control_period_s(self) -> float:
        return self.control_period_us * 1e-6


@dataclass(frozen=True)
class Imu:
    body: str
    part: str
    mass_kg: float


@dataclass(frozen=True)
class ServoManifest:
    """A servo body's manifest: H5's Manifest (common fields) plus the servo sections."""

    base: Manifest                # terminal_set "onboard", terminal_names the onboard set
    variant: str                  # "" for the base manifest, else the variant's key
    servos: tuple[ServoJointMap, ...]
    return_delay_us: int
    board: Board
    imu: Imu | None
    onboard_load: bool
    tilt_body: str | None
    tilt_max_rad: float | None
    geom_mass_kg: dict            # geom name -> mass override (variants)
    variants: dict                # variant key -> file path

    # the common fields, so callers can use a ServoManifest where a Manifest is read
    def __getattr__(self, item):
        if item.startswith("__") or item == "base":
            raise AttributeError(item)
        return getattr(self.base, item)

    @property
    def servo_models(self) -> tuple[str, ...]:
        return tuple(s.model for s in self.servos)

    @property
    def n_terminals_gp(self) -> int:
        return len(self.base.terminal_names) + N_CONSTANTS

    def servo_map_dict(self) -> dict:
        """The map in the JSON of `nervo servo-map get --json` (host/servo/servo_map.py)."""
        return {
            "return_delay_us": self.return_delay_us,
            "joints": [{"name": s.name, "servo_id": s.servo_id, "direction": s.direction,
                        "protocol": s.protocol, "model": s.model_number,
                        "baud_bps": s.baud_bps, "zero_ticks": s.zero_ticks,
                        "min_ticks": s.min_ticks, "max_ticks": s.max_ticks}
                       for s in self.servos],
        }


def onboard_terminal_names(joints, *, load: bool, imu: bool) -> tuple[str, ...]:
    """The onboard set, in the firmware's order (firmware/app/nv_app_loop.c control_tick):
    angles 0..J-1, velocities J..2J-1, loads 2J..3J-1 (ours), then the IMU's pitch, roll,
    pitch rate, roll rate (the firmware reads them with hal_imu_read, and refuses such a gait
    at START on a board without an IMU). The 4 random constants follow (GP leaves)."""
    names = [f"{j}.angle" for j in joints] + [f"{j}.velocity" for j in joints]
    if load:
        names += [f"{j}.load" for j in joints]
    if imu:
        names += ["imu.pitch", "imu.roll", "imu.pitch_rate", "imu.roll_rate"]
    return tuple(names)


def evolved_manifest(man: "ServoManifest", *, loads: bool, imu: bool) -> "ServoManifest":
    """The manifest as a gait sees it: declaring only the onboard terminals it was evolved on
    (angles and velocities, + loads, + IMU), so the genome (spec_for_body) and the gait image
    read exactly those. ManifestError when the manifest has no loads or IMU to give."""
    from dataclasses import replace

    if loads and not man.onboard_load:
        raise ManifestError(f"{man.name}: loads asked for, but the manifest's "
                            f"onboard_terminals.load is false")
    if imu and man.imu is None:
        raise ManifestError(f"{man.name}: IMU terminals asked for, but the manifest declares "
                            f"no imu")
    names = onboard_terminal_names(man.joint_names, load=loads, imu=imu)
    return replace(man, onboard_load=loads, imu=man.imu if imu else None,
                   base=replace(man.base, terminal_names=names))


def _fail(path, where, what) -> ManifestError:
    return ManifestError(f"{path}: {where}: {what}")


def _int(obj, key, where, path, *, default=None):
    if key not in obj:
        if default is None:
            raise _fail(path, f"{where}.{key}" if where else key,
                        "missing (see docs/servo_robots.md for the servo manifest fields)")
        return default
    v = obj[key]
    if isinstance(v, bool) or not isinstance(v, int):
        raise _fail(path, f"{where}.{key}" if where else key, f"must be an integer, got {v!r}")
    return v


def _model(v, where, path) -> str:
    if isinstance(v, str):
        for name in SERVO_REGISTERS:
            if name.lower() == v.lower():
                return name
    elif isinstance(v, int) and not isinstance(v, bool):
        for r in SERVO_REGISTERS.values():
            if r.number == v:
                return r.name
    raise _fail(path, where, f"servo model {v!r} is not one nervo models: give one of "
                             f"{', '.join(SERVO_REGISTERS)} (or its model number)")


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def derive_ticks(model: str, direction: int, lo_rad: float, hi_rad: float,
                 zero_ticks: int | None = None) -> tuple[int, int, int]:
    """Zero, min and max ticks for a joint range: zero at the model's centre unless given, the
    limits rounded outward so the joint's range is inside them (as host/servo/servo_map.py's
    from_manifest)."""
    r = SERVO_REGISTERS[model]
    zero = r.center_ticks if zero_ticks is None else zero_ticks
    a = zero + direction * lo_rad * r.ticks_per_rad
    b = zero + direction * hi_rad * r.ticks_per_rad
    return zero, math.floor(min(a, b)), math.ceil(max(a, b))


def _resolve_variant(raw: dict, path: Path, variant: str | None) -> tuple[dict, Path, str]:
    """Apply a variant: by key (raw's `variants`) or raw itself is a variant file."""
    if "variant_of" in raw:
        if variant:
            raise _fail(path, "variant_of", "this file is already a variant; load its base "
                                            "manifest to pick another variant")
        base_path = (path.parent / str(raw["variant_of"])).resolve()
        base_raw = _read_json(base_path)
        if "variant_of" in base_raw:
            raise _fail(base_path, "variant_of", "a variant's base must be a base manifest")
        key = next((k for k, f in base_raw.get("variants", {}).items()
                    if (base_path.parent / f).resolve() == path.resolve()), path.stem)
        return _apply_variant(base_raw, raw, path), base_path, key
    if variant:
        files = raw.get("variants", {})
        if variant not in files:
            known = ", ".join(files) or "none"
            raise _fail(path, "variants", f"no variant {variant!r}; this body has {known}")
        vpath = (path.parent / files[variant]).resolve()
        vraw = _read_json(vpath)
        return _apply_variant(raw, vraw, vpath), path, variant
    return raw, path, ""


def _apply_variant(base: dict, var: dict, vpath: Path) -> dict:
    allowed = {"format", "variant_of", "name", "description", "servo_bus", "board", "joints",
               "geom_mass_kg", "imu"}
    unknown = sorted(set(var) - allowed)
    if unknown:
        raise _fail(vpath, "top level", f"a variant may not set {', '.join(unknown)}; it may set "
                                        f"{', '.join(sorted(allowed - {'format', 'variant_of'}))}")
    out = copy.deepcopy(base)
    out.pop("variants", None)
    for k in ("name", "description", "imu"):
        if k in var:
            out[k] = copy.deepcopy(var[k])
    for k in ("servo_bus", "board", "geom_mass_kg"):
        if k in var:
            out[k] = _merge(out.get(k, {}), var[k])
    model_changed = "servo_bus" in var and "model" in var["servo_bus"]
    jover = var.get("joints", {})
    if not isinstance(jover, dict):
        raise _fail(vpath, "joints", "must be an object keyed by joint name")
    names = [j.get("name") for j in out["joints"]]
    for n in jover:
        if n not in names:
            raise _fail(vpath, f"joints.{n}", f"no such joint (the body has {', '.join(names)})")
    for j in out["joints"]:
        o = jover.get(j["name"], {})
        if model_changed and "model" not in o:
            # the tick fields of the base are in the base model's units: re-derive them
            for t in ("model", "zero_ticks", "min_ticks", "max_ticks"):
                j.pop(t, None)
        j.update(copy.deepcopy(o))
    return out


def _read_json(path: Path) -> dict:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise ManifestError(f"{path}: not valid JSON: {exc.msg} at line {exc.lineno} "
                            f"column {exc.colno}") from None
    if not isinstance(raw, dict):
        raise ManifestError(f"{path}: top level: must be a JSON object")
    return raw


def _calibration(raw: dict, path: Path, names) -> dict:
    """servo_calibration.joints (host/servo/servo_tools.py calibrate): name -> zero_ticks,
    direction."""
    cal = raw.get("servo_calibration")
    if cal is None:
        return {}
    joints = cal.get("joints") if isinstance(cal, dict) else None
    if not isinstance(joints, dict):
        raise _fail(path, "servo_calibration.joints", "must be an object keyed by joint name")
    out = {}
    for name, j in joints.items():
        where = f"servo_calibration.joints.{name}"
        if name not in names:
            raise _fail(path, where, f"no such joint (the body has {', '.join(names)})")
        if not isinstance(j, dict):
            raise _fail(path, where, "must be an object")
        o = {}
        if "zero_count" in j:
            o["zero_ticks"] = _int(j, "zero_count", where, path)
        if "direction" in j:
            o["direction"] = _int(j, "direction", where, path)
        out[name] = o
    return out


def is_servo_manifest(raw: dict) -> bool:
    return raw.get("terminal_set") == SERVO_TERMINAL_SET or "variant_of" in raw


def load_servo_manifest(name_or_path, variant: str | None = None) -> ServoManifest:
    """Read a servo body's manifest (by body name, folder or file; a variant by key or by its
    file) and validate it; raises ManifestError naming the file and the field."""
    text = str(name_or_path)
    if variant is None:
        text, variant = parse_body_spec(text)      # "biped_xl330:xl430"
    path = resolve_manifest_path(text)
    raw = _read_json(path)
    return parse_servo_manifest(raw, path, variant)


def parse_servo_manifest(raw: dict, path, variant: str | None = None) -> ServoManifest:
    path = Path(path)
    raw, base_path, key = _resolve_variant(raw, path, variant)
    where_path = path
    if raw.get("terminal_set") != SERVO_TERMINAL_SET:
        raise _fail(where_path, "terminal_set", f"a servo body's terminal set is "
                                                f"{SERVO_TERMINAL_SET!r}, got "
                                                f"{raw.get('terminal_set')!r}")
    # H5's checks of the common fields, with the thesis set standing in for ours
    common = dict(raw)
    common["terminal_set"] = "thesis"
    base = parse_manifest(common, base_path)

    bus = raw.get("servo_bus")
    if not isinstance(bus, dict):
        raise _fail(where_path, "servo_bus", "missing or not an object (model, protocol, "
                                             "baud_bps, return_delay_us)")
    bus_model = _model(bus.get("model"), "servo_bus.model", where_path)
    baud = _int(bus, "baud_bps", "servo_bus", where_path, default=1_000_000)
    if baud not in BAUDS_BPS:
        raise _fail(where_path, "servo_bus.baud_bps", f"{baud}: give one of "
                                                      f"{', '.join(map(str, BAUDS_BPS))}")
    delay = _int(bus, "return_delay_us", "servo_bus", where_path, default=500)
    if not 0 <= delay <= 508:
        raise _fail(where_path, "servo_bus.return_delay_us", f"{delay}: the register holds "
                                                             "0..254 units of 2 us")
    cal = _calibration(raw, where_path, base.joint_names)
    servos = []
    for k, j in enumerate(raw["joints"]):
        w = f"joints[{k}]"
        if base.joint_names[k] in cal:
            # `nervo servo calibrate` measured this joint: its zero and direction win, and the
            # tick limits follow them (host/servo/servo_tools.py writes servo_calibration)
            j = {key: v for key, v in j.items() if key not in ("min_ticks", "max_ticks")}
            j.update(cal[base.joint_names[k]])
        model = _model(j["model"], f"{w}.model", where_path) if "model" in j else bus_model
        reg = SERVO_REGISTERS[model]
        proto = _int(j, "protocol", w, where_path, default=_int(
            bus, "protocol", "servo_bus", where_path, default=reg.protocol))
        if proto != reg.protocol:
            raise _fail(where_path, f"{w}.protocol", f"{model} speaks protocol {reg.protocol}, "
                                                     f"not {proto}")
        direction = _int(j, "direction", w, where_path, default=1)
        if direction not in (1, -1):
            raise _fail(where_path, f"{w}.direction", f"must be +1 or -1, got {direction}")
        lo, hi = base.joint_lo_rad[k], base.joint_hi_rad[k]
        zero, dmin, dmax = derive_ticks(model, direction, lo, hi,
                                        j.get("zero_ticks") if "zero_ticks" in j else None)
        zero = _int(j, "zero_ticks", w, where_path, default=zero)
        tmin = _int(j, "min_ticks", w, where_path, default=dmin)
        tmax = _int(j, "max_ticks", w, where_path, default=dmax)
        for name, t in (("zero_ticks", zero), ("min_ticks", tmin), ("max_ticks", tmax)):
            if not reg.tick_min <= t <= reg.tick_max:
                raise _fail(where_path, f"{w}.{name}", f"{t} is outside {model}'s position range "
                                                       f"{reg.tick_min}..{reg.tick_max}")
        if not tmin < tmax:
            raise _fail(where_path, f"{w}.min_ticks", f"must be below max_ticks ({tmax})")
        if tmin > dmin or tmax < dmax:
            raise _fail(where_path, w, f"tick limits {tmin}..{tmax} cut the joint's range "
                        f"{lo:g}..{hi:g} rad (needs {dmin}..{dmax} at zero {zero}, direction "
                        f"{direction}): widen them or narrow lo_rad/hi_rad")
        servos.append(ServoJointMap(base.joint_names[k], base.servo_ids[k], direction, proto,
                                    model, baud, zero, tmin, tmax))
    if len({(s.protocol, s.baud_bps) for s in servos}) != 1:
        raise _fail(where_path, "joints", "all servos must share one protocol and baud rate "
                                          "(one bus: nv_servo_map_decode refuses a mix)")

    b = raw.get("board")
    if not isinstance(b, dict):
        raise _fail(where_path, "board", "missing or not an object (name, target, "
                                         "control_period_us, bus_latency_ticks, program_height)")
    bname = b.get("name")
    if not isinstance(bname, str) or not bname:
        raise _fail(where_path, "board.name", "must be a non-empty string")
    target = b.get("target")
    if target not in BOARD_TARGETS:
        raise _fail(where_path, "board.target", f"must be one of {', '.join(BOARD_TARGETS)}, "
                                                f"got {target!r}")
    period = _int(b, "control_period_us", "board", where_path)
    if not 1000 <= period <= 100_000:
        raise _fail(where_path, "board.control_period_us", f"{period}: give 1000..100000 "
                                                           "(1 kHz .. 10 Hz)")
    latency = _int(b, "bus_latency_ticks", "board", where_path)
    if latency not in (0, 1, 2, 3):
        raise _fail(where_path, "board.bus_latency_ticks", f"{latency}: give 0..3 (a real bus "
                                                           "is 1 or 2 ticks late)")
    height = _int(b, "program_height", "board", where_path)
    if not 1 <= height <= 10:
        raise _fail(where_path, "board.program_height", f"{height}: give 1..10")
    board = Board(bname, target, period, latency, height)

    imu = None
    if raw.get("imu") is not None:
        i = raw["imu"]
        if not isinstance(i, dict) or i.get("body") not in base.bodies:
            raise _fail(where_path, "imu", f"must be null or an object whose body is one of "
                                           f"{', '.join(base.bodies)}")
        m = i.get("mass_kg", 0.0)
        if isinstance(m, bool) or not isinstance(m, (int, float)) or m < 0:
            raise _fail(where_path, "imu.mass_kg", f"must be a number >= 0, got {m!r}")
        imu = Imu(i["body"], str(i.get("part", "")), float(m))

    ot = raw.get("onboard_terminals", {})
    if not isinstance(ot, dict) or not isinstance(ot.get("load", True), bool):
        raise _fail(where_path, "onboard_terminals", "must be an object like {\"load\": true}")
    load = ot.get("load", True)

    fall = raw["fall"]
    tilt_body = fall.get("tilt_body")
    tilt_max = fall.get("tilt_max_rad")
    if (tilt_body is None) != (tilt_max is None):
        raise _fail(where_path, "fall", "give both tilt_body and tilt_max_rad, or neither")
    if tilt_body is not None:
        if tilt_body not in base.bodies:
            raise _fail(where_path, "fall.tilt_body", f"{tilt_body!r} is not one of bodies")
        if isinstance(tilt_max, bool) or not isinstance(tilt_max, (int, float)) or \
                not 0 < tilt_max < math.pi:
            raise _fail(where_path, "fall.tilt_max_rad", f"must be in (0, pi), got {tilt_max!r}")
        tilt_max = float(tilt_max)

    gm = raw.get("geom_mass_kg", {})
    if not isinstance(gm, dict) or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                       or v < 0 for v in gm.values()):
        raise _fail(where_path, "geom_mass_kg", "must map geom names to masses >= 0 (kg)")

    variants = {}
    for k, f in raw.get("variants", {}).items():
        vp = (base_path.parent / f).resolve()
        if not vp.is_file():
            raise _fail(where_path, f"variants.{k}", f"file {vp} does not exist")
        variants[k] = vp

    names = onboard_terminal_names(base.joint_names, load=load, imu=imu is not None)
    if len(names) > MAX_TERMINALS:
        raise _fail(where_path, "joints", f"{len(names)} onboard terminals; the controller "
                                          f"reads at most {MAX_TERMINALS}")
    base = replace(base, terminal_set=SERVO_TERMINAL_SET, terminal_names=names)
    return ServoManifest(base=base, variant=key, servos=tuple(servos), return_delay_us=delay,
                         board=board, imu=imu, onboard_load=load, tilt_body=tilt_body,
                         tilt_max_rad=tilt_max, geom_mass_kg=dict(gm), variants=variants)


__all__ = ["Board", "Imu", "SERVO_REGISTERS", "SERVO_TERMINAL_SET", "ServoJointMap",
           "ServoManifest", "ServoRegisters", "derive_ticks", "is_servo_manifest",
           "load_servo_manifest", "onboard_terminal_names", "parse_servo_manifest"]
