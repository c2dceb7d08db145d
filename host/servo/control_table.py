"""The DYNAMIXEL control tables nervo knows, as Item/Model objects built from the one data
table host/servo/data/dxl_models.json (nervo.host.servo.dxl_data): what the host tools (`nervo
servo`, `nervo servo-map`) and the simulated servos (sim/bus/dxl_control_table.py,
sim/bus/dxl_servo.py) both read. Full tables for XL330-M288-T, XL430-W250-T (Protocol 2.0) and
AX-12A (Protocol 1.0); the other models the firmware drives (XM430-W350, XM430-W210, XL330-M077)
with their position geometry only (KNOWN_MODELS).

Addresses, sizes, access, area, initial values, ranges and units follow the ROBOTIS e-manual
pages of each model ("Control Table of EEPROM Area" / "Control Table of RAM Area"). Only the
items a host or the firmware uses are listed (docs/sim_bus.md lists what is left out: indirect
addresses 29..56 of the XL430, external ports, backup/restore); an address inside no item reads
as 0 and refuses writes (Access Error), as an undefined address does on the real servo.

A range bound is either a number or the name of another item, because the e-manual ties some
ranges to limits the user sets (checked against the e-manual's markdown sources, ROBOTIS-GIT/
emanual docs/en/dxl/x/xl330-m288.md, xl430-w250.md, ax/ax-12a.md): Goal Position lies in
[Min Position Limit, Max Position Limit],
Goal PWM in [-PWM Limit, PWM Limit], and so on ("-name" means the negated value of that item).

Units: an item's value in its unit is raw * scale (Return Delay Time: raw 250 = 500 us); an
item with signbit stores a magnitude in the bits below it and the direction in that bit (AX-12A
Present Speed and Present Load, bit 10 set = clockwise = negative). The firmware reads the
addresses it uses from firmware/app/nv_dxl_models.h, generated from the same data
(tools/gen_dxl_header.py, `make dxl-header`).

This module is data and never imports the simulator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from nervo.host.servo import dxl_data

EEPROM = "EEPROM"
RAM = "RAM"

Bound = "int | str"


@dataclass(frozen=True)
class Item:
    """One control-table item."""

    name: str
    addr: int
    size: int            # bytes, little endian
    access: str          # "R" or "RW"
    area: str            # EEPROM (non-volatile, locked while torque is on on X series) or RAM
    default: int = 0
    lo: int | str | None = None   # None: any value of the size (R items)
    hi: int | str | None = None
    signed: bool = False
    unit: str = ""               # the unit of raw * scale ("" : a plain number or a code)
    scale: float = 1.0
    signbit: int | None = None   # sign-magnitude: this bit set = negative (AX-12A speed, load)

    @property
    def end(self) -> int:
        return self.addr + self.size

    @property
    def writable(self) -> bool:
        return self.access == "RW"

    def decode(self, data: bytes, offset: int = 0) -> int:
        """The item's raw value out of bytes read from address `offset` on."""
        a = self.addr - offset
        return int.from_bytes(data[a:a + self.size], "little", signed=self.signed)

    def in_unit(self, raw: int) -> float | None:
        """raw in the item's unit, or None when it has none."""
        if not self.unit:
            return None
        if self.signbit is not None:
            mag = raw & ((1 << self.signbit) - 1)
            return -mag * self.scale if raw & (1 << self.signbit) else mag * self.scale
        return raw * self.scale

    def bounds(self, get) -> tuple[int, int]:
        """(lo, hi) of a write, with named bounds read through get(name) -> int."""
        def one(b, default):
            if b is None:
                return default
            if isinstance(b, int):
                return b
            return -get(b[1:]) if b.startswith("-") else get(b)
        full = 1 << (8 * self.size)
        lo_default, hi_default = ((-(full >> 1), (full >> 1) - 1) if self.signed else (0, full - 1))
        return one(self.lo, lo_default), one(self.hi, hi_default)

    def bound_items(self) -> tuple[str, ...]:
        """The items this item's range refers to (Goal Position: the position limits)."""
        return tuple(b.lstrip("-") for b in (self.lo, self.hi) if isinstance(b, str))


@dataclass(frozen=True)
class Model:
    """One servo model: its items, its protocol and how its registers map to physics."""

    name: str
    model_number: int
    protocol: int                 # 1 or 2
    firmware_version: int
    items: tuple[Item, ...]
    table_size: int               # bytes of control-table memory simulated
    baud_values: dict[int, int]   # Baud Rate register value -> bit/s
    # physics: encoder counts per revolution and the count of the joint's zero angle
    counts_per_rev: float
    center_count: int
    velocity_unit_rpm: float      # one Present Velocity count, in rev/min
    no_load_speed_rpm: float      # datasheet no-load speed at the nominal voltage
    nominal_voltage_dv: int       # Present Input Voltage at the nominal supply, in 0.1 V
    load_full_scale: int          # Present Load/Current count at the stall torque
    # Indirect Address k (2 bytes at addr_base + 2k) names the control-table byte that
    # Indirect Data k (1 byte at data_base + k) reads and writes; (addr_base, data_base, n)
    indirect: tuple[int, int, int] | None = None
    by_name: dict[str, Item] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "by_name", {it.name: it for it in self.items})

    def item(self, name: str) -> Item:
        return self.by_name[name]

    def has(self, name: str) -> bool:
        return name in self.by_name

    def baud_bps(self, value: int) -> int | None:
        return self.baud_values.get(value)

    def baud_value(self, bps: int) -> int:
        """The Baud Rate register value for a bit rate, within 3 % (the UART tolerance)."""
        for v, b in self.baud_values.items():
            if abs(b - bps) <= 0.03 * bps:
                return v
        known = ", ".join(str(b) for b in sorted(set(self.baud_values.values())))
        raise ValueError(f"{self.name} cannot run at {bps} bit/s; it knows {known}")
def _item(d: dict) -> Item:
    unit = dxl_data.unit_scale(d["unit"]) if "unit" in d else ("", 1.0)
    return Item(d["name"], d["addr"], d["size"], d["access"], d["area"], d["default"],
                d.get("lo"), d.get("hi"), d.get("signed", False), unit[0], unit[1],
                d.get("signbit"))


def _model(spec: dxl_data.ModelSpec) -> Model:
    """The control table of a model of host/servo/data/dxl_models.json, as Item/Model objects."""
    t = spec.raw_table
    items = [_item(d) for d in t["items"]]
    indirect = None
    if t["indirect"] is not None:
        # Indirect addresses (e-manual "Indirect Address"): Address k at addr_base + 2k, Data k
        # right after the last address; each address defaults to its own data byte.
        base, n = t["indirect"]["addr_base"], t["indirect"]["count"]
        data_base = base + 2 * n
        for k in range(n):
            items.append(Item(f"indirect_address_{k + 1}", base + 2 * k, 2, "RW", RAM,
                              data_base + k, 64, t["size"] - 1))
            items.append(Item(f"indirect_data_{k + 1}", data_base + k, 1, "RW", RAM, 0, 0, 255))
        indirect = (base, data_base, n)
    items.sort(key=lambda it: it.addr)
    return Model(name=spec.emanual_name, model_number=spec.number, protocol=spec.protocol,
                 firmware_version=t["firmware_version"], items=tuple(items), table_size=t["size"],
                 baud_values=spec.baud_values(), counts_per_rev=spec.counts_per_rev,
                 center_count=spec.center_count, velocity_unit_rpm=spec.velocity_unit_rpm,
                 no_load_speed_rpm=float(spec.no_load_speed_rpm),
                 nominal_voltage_dv=spec.nominal_voltage_dv,
                 load_full_scale=spec.load["full_scale"], indirect=indirect)


# The fully tabled (and simulated) models: XL330-M288-T, XL430-W250-T, AX-12A
MODELS: dict[str, Model] = {m.name: m for m in map(_model, dxl_data.simulated_models())}
XL330_M288 = MODELS["XL330-M288-T"]
XL430_W250 = MODELS["XL430-W250-T"]
AX_12A = MODELS["AX-12A"]
MODEL_ALIASES = {a: MODELS[s.emanual_name] for s in dxl_data.simulated_models()
                 for a in (s.name, *s.aliases)}
BY_MODEL_NUMBER: dict[int, Model] = {m.model_number: m for m in MODELS.values()}

# Hardware Error Status bits (X series, address 70) and the Shutdown mask use the same layout.
_HW = dxl_data.table()["hardware_error_bits"]
HW_INPUT_VOLTAGE = _HW["input_voltage"]
HW_OVERHEATING = _HW["overheating"]
HW_MOTOR_ENCODER = _HW["motor_encoder"]
HW_ELECTRICAL_SHOCK = _HW["electrical_shock"]
HW_OVERLOAD = _HW["overload"]


def find_model(name: str) -> Model:
    """A model by its e-manual name (XL330-M288-T), short name (XL330-M288) or model number."""
    key = name.strip()
    if key in MODELS:
        return MODELS[key]
    up = key.upper()
    for alias, m in (*MODELS.items(), *MODEL_ALIASES.items()):
        if alias.upper() == up:
            return m
    if key.isdigit() and int(key) in BY_MODEL_NUMBER:
        return BY_MODEL_NUMBER[int(key)]
    raise KeyError(f"unknown servo model {name!r}; the simulator knows "
                   + ", ".join(sorted(MODELS)))


@dataclass(frozen=True)
class KnownModel:
    """A model nervo can name and drive: the firmware's list (firmware/app/nv_dxl_models.h,
    generated from the same table; `nervo servo-map`). `table` is its full control table, or
    None when nervo has only its position geometry (it is then not simulated and `nervo servo
    table` cannot show it)."""

    number: int
    name: str                   # the short name the servo map and the firmware use
    protocol: int
    counts_per_rev: float
    center_count: int
    max_count: int = 4095       # Goal Position range 0..max_count in position control mode
    table: Model | None = None

    @property
    def ticks_per_rad(self) -> float:
        return self.counts_per_rev / (2.0 * math.pi)


KNOWN_MODELS: dict[int, KnownModel] = {s.number: KnownModel(
    s.number, s.name, s.protocol, s.counts_per_rev, s.center_count, s.max_count,
    BY_MODEL_NUMBER.get(s.number)) for s in dxl_data.models()}

# Model Number -> name, for what a scan finds (e-manual "Model Number" of each model)
MODEL_NAMES: dict[int, str] = {
    **{m.model_number: m.name for m in MODELS.values()},
    **{s.number: s.emanual_name for s in dxl_data.models() if s.number not in BY_MODEL_NUMBER},
    **{int(n): name for n, name in dxl_data.table()["other_model_names"].items()}}

# The items every model of a protocol has at the same address (X series for 2.0, AX/MX for
# 1.0): what a tool may read before it knows the model.
COMMON = {int(p): {n: MODEL_ALIASES[c["model"]].item(n) for n in c["items"]}
          for p, c in dxl_data.table()["common_items"].items()}
for _p, _models in ((2, (XL330_M288, XL430_W250)), (1, (AX_12A,))):
    for _m in _models:
        for _n, _it in COMMON[_p].items():
            _o = _m.item(_n)   # a table edit that breaks this is wrong
            assert (_o.addr, _o.size, _o.access) == (_it.addr, _it.size, _it.access), _m.name
