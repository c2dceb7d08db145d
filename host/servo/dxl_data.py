"""The DYNAMIXEL facts nervo uses, as data: host/servo/data/dxl_models.json, read once (cached).

The file holds every model nervo names (model number, names, protocol), its control table
(addresses, sizes, access, defaults, ranges, units), its position geometry (counts over an
angle, centre, range), velocity and load units, baud codes per family, and the datasheet figures
the simulator's servo model uses. Everything else is derived here, in one place:

- the Q0.32 / Q16.16 unit constants of the firmware (rad per tick, ticks per rad, rad/s per
  velocity unit, N m per load unit), q32(x) = round(x * 2^32);
- the register layout the firmware reads each tick (the present block and its offsets);
- bit rates of baud codes.

Readers: host/servo/control_table.py (the control tables as Item/Model objects),
host/servo/servo_map_cli.py, host/bodies/servo_manifest.py, host/servo/servo_tools.py,
sim/world/servo_model.py, and tools/gen_dxl_header.py, which writes firmware/app/nv_dxl_models.h
from the same derivations (docs/servo_map.md "The DYNAMIXEL table"). This module is data and never
imports the simulator.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cache
from importlib import resources

DATA_FILE = "data/dxl_models.json"


def q32(x: float) -> int:
    """x in Q0.32: round(x * 2^32)."""
    return int(round(x * 2.0 ** 32))


def q16(x: float) -> int:
    """x in Q16.16: round(x * 2^16)."""
    return int(round(x * 2.0 ** 16))


@cache
def table() -> dict:
    """The parsed host/servo/data/dxl_models.json (read once; treat it as read-only)."""
    text = resources.files("nervo.host.servo").joinpath(DATA_FILE).read_text(encoding="utf-8")
    return json.loads(text)


def unit_scale(key: str) -> tuple[str, float]:
    """(unit, scale) of a unit key of the table: raw * scale is the value in the unit."""
    u = table()["units"][key]
    s = u["scale"]
    return u["unit"], (s[0] / s[1] if isinstance(s, list) else float(s))


@dataclass(frozen=True)
class FirmwareRegisters:
    """What the firmware's control loop reads and writes (nv_servo_model_t)."""

    addr_torque_enable: int
    addr_goal_position: int
    goal_bytes: int
    addr_present: int             # first byte of the block read each tick
    present_bytes: int
    off_load: int
    off_velocity: int
    off_position: int
    velocity_bytes: int
    position_bytes: int
    velocity_sign_bit10: bool
    load_sign_bit10: bool


@dataclass(frozen=True)
class ModelSpec:
    """One model of the table, with its derived constants."""

    number: int
    name: str                     # the short name the servo map and the firmware use
    emanual_name: str
    aliases: tuple[str, ...]
    protocol: int
    position_counts: int          # position_counts over position_over_deg degrees
    position_over_deg: int
    center_count: int
    max_count: int                # Goal Position range 0..max_count in position control mode
    velocity_unit_rpm: float      # one Present Velocity (AX: Present Speed) count
    baud_family: str              # a key of baud_codes
    max_baud_code: int | None     # X series: the highest Baud Rate value the model takes
    registers_as: str | None      # no table of its own: the layout of this model's
    load: dict | None             # item, register, counts_at_stall, full_scale
    physics: dict | None
    no_load_speed_rpm: float | None
    nominal_voltage_dv: int | None
    raw_table: dict | None        # firmware_version, size, indirect, items

    @property
    def counts_per_rev(self) -> float:
        return self.position_counts * 360 / self.position_over_deg

    @property
    def ticks_per_rad(self) -> float:
        return self.counts_per_rev / (2.0 * math.pi)

    @property
    def rad_per_tick_q32(self) -> int:
        return q32(2.0 * math.pi / self.counts_per_rev)

    @property
    def ticks_per_rad_q16(self) -> int:
        return q16(self.ticks_per_rad)

    @property
    def rad_s_per_unit_q32(self) -> int:
        return q32(self.velocity_unit_rpm * 2.0 * math.pi / 60.0)

    @property
    def load_unit_q32(self) -> int:
        """N m per load register unit * 2^32: the stall torque over the register's count at
        the stall (ours; 0 for a model without datasheet figures here)."""
        if self.load is None or self.physics is None:
            return 0
        return q32(self.physics["stall_torque_nm"] / self.load["counts_at_stall"])

    def baud_values(self) -> dict[int, int]:
        """Baud Rate register value -> bit/s, the values the model takes."""
        if self.baud_family == "ax":
            ax = table()["baud_codes"]["ax"]
            return {v: ax_baud_bps(v) for v in ax["tabulated_values"]}
        return {v: b for v, b in x_baud_codes().items() if v <= self.max_baud_code}

    def items(self) -> list[dict]:
        """The control-table items (dicts as in the file) of the model or of registers_as."""
        if self.raw_table is not None:
            return self.raw_table["items"]
        return model(self.registers_as).items()

    def item(self, name: str) -> dict:
        for it in self.items():
            if it["name"] == name:
                return it
        raise KeyError(f"{self.name} has no control-table item {name!r}")

    def has(self, name: str) -> bool:
        return any(it["name"] == name for it in self.items())

    def firmware_registers(self) -> FirmwareRegisters:
        load = self.item("present_current" if self.has("present_current") else "present_load")
        vel = self.item("present_velocity" if self.has("present_velocity") else "present_speed")
        pos = self.item("present_position")
        goal = self.item("goal_position")
        start = min(it["addr"] for it in (load, vel, pos))
        end = max(it["addr"] + it["size"] for it in (load, vel, pos))
        return FirmwareRegisters(
            self.item("torque_enable")["addr"], goal["addr"], goal["size"], start, end - start,
            load["addr"] - start, vel["addr"] - start, pos["addr"] - start, vel["size"],
            pos["size"], vel.get("signbit") == 10, load.get("signbit") == 10)


@cache
def models() -> tuple[ModelSpec, ...]:
    """Every model nervo drives, in the table's order."""
    out = []
    for m in table()["models"]:
        p = m["position"]
        out.append(ModelSpec(
            m["number"], m["name"], m["emanual_name"], tuple(m.get("aliases", ())),
            m["protocol"], p["counts"], p["over_deg"], p["center_count"], p["max_count"],
            float(m["velocity_unit_rpm"]), m["baud"]["family"], m["baud"].get("max_code"),
            m.get("registers_as"), m.get("load"), m.get("physics"), m.get("no_load_speed_rpm"),
            m.get("nominal_voltage_dv"), m.get("table")))
    return tuple(out)


def model(key: str | int) -> ModelSpec:
    """A model by number, short name (XL330-M288), e-manual name (XL330-M288-T) or alias,
    case-insensitive; KeyError naming the known ones otherwise."""
    for m in models():
        if isinstance(key, int) and not isinstance(key, bool):
            if m.number == key:
                return m
        elif str(key).strip().upper() in {n.upper() for n in (m.name, m.emanual_name,
                                                               *m.aliases)}:
            return m
    raise KeyError(f"unknown servo model {key!r}; nervo knows "
                   + ", ".join(f"{m.name} ({m.number})" for m in models()))


def simulated_models() -> tuple[ModelSpec, ...]:
    """The models with a full control table and datasheet figures (simulated)."""
    return tuple(m for m in models() if m.raw_table is not None)


def x_baud_codes() -> dict[int, int]:
    """X series Baud Rate register value -> bit/s; also the servo map's baud codes."""
    return {int(v): b for v, b in table()["baud_codes"]["x_series"]["bps"].items()}


def servo_map_bauds_bps() -> tuple[int, ...]:
    """The servo map's bit rates, indexed by baud code (nv_servo_baud_bps)."""
    codes = x_baud_codes()
    assert sorted(codes) == list(range(len(codes)))
    return tuple(codes[k] for k in range(len(codes)))


def ax_baud_bps(value: int) -> int:
    """An AX-12A Baud Rate register value's bit rate: numerator / (value + 1), rounded."""
    return round(table()["baud_codes"]["ax"]["numerator_bps"] / (value + 1))


def ax_baud_value(bps: int) -> int | None:
    """The AX-12A Baud Rate value for a bit rate within the UART tolerance, or None."""
    ax = table()["baud_codes"]["ax"]
    value = round(ax["numerator_bps"] / bps) - 1
    if not 0 <= value <= ax["max_value"]:
        return None
    if abs(ax["numerator_bps"] / (value + 1) - bps) > baud_tolerance() * bps:
        return None
    return value


def baud_tolerance() -> float:
    return float(table()["baud_tolerance"])


__all__ = ["FirmwareRegisters", "ModelSpec", "ax_baud_bps", "ax_baud_value", "baud_tolerance",
           "model", "models", "q16", "q32", "servo_map_bauds_bps", "simulated_models", "table",
           "unit_scale", "x_baud_codes"]
