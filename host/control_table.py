"""The DYNAMIXEL control tables nervo knows: one table that the host tools (`nervo servo`,
`nervo servo-map`) and the simulated servos (sim/dxl_control_table.py, sim/dxl_servo.py) both
read. Full tables for XL330-M288-T, XL430-W250-T (Protocol 2.0) and AX-12A (Protocol 1.0); the
other models the firmware drives (XM430-W350, XM430-W210, XL330-M077) with their position
geometry only (KNOWN_MODELS).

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
Present Speed and Present Load, bit 10 set = clockwise = negative). The firmware's copy of the
addresses it uses (firmware/app/nv_servo_map.c) is C, and tests/host/test_control_table.py holds
it to this table.

This module is data and never imports the simulator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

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


# Units (Item.unit, Item.scale), e-manual: X series position 4096 counts a turn, velocity
# 0.229 rev/min a count, PWM 885 = 100 %; AX-12A position 1024 counts over 300 degrees, speed
# 0.111 rev/min a count, torque and load in 0.1 % of the maximum.
US2 = {"unit": "us", "scale": 2.0}
DEG = {"unit": "deg", "scale": 360.0 / 4096}
RPM = {"unit": "rev/min", "scale": 0.229}
ACC = {"unit": "rev/min^2", "scale": 214.577}
PWM = {"unit": "%", "scale": 100.0 / 885}
MA = {"unit": "mA", "scale": 1.0}
DEGC = {"unit": "degC", "scale": 1.0}
V01 = {"unit": "V", "scale": 0.1}
MS = {"unit": "ms", "scale": 1.0}
WD = {"unit": "ms", "scale": 20.0}
SLOPE = {"unit": "mV/ms", "scale": 1.977}
PCT01 = {"unit": "%", "scale": 0.1}
PCT01_S = {**PCT01, "signbit": 10}
AXDEG = {"unit": "deg", "scale": 300.0 / 1024}
AXRPM = {"unit": "rev/min", "scale": 0.111}
AXRPM_S = {**AXRPM, "signbit": 10}

# Protocol 2.0 X series: Baud Rate register (address 8), e-manual "Baud Rate".
_X_BAUD = {0: 9600, 1: 57600, 2: 115200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000}


def _x_series(*, name: str, model_number: int, fw: int, temperature_limit: int, max_voltage: int,
              min_voltage: int, voltage_range: tuple[int, int], velocity_limit: int,
              velocity_limit_max: int, has_current: bool, shutdown: int, vel_i: int, vel_p: int,
              pos_d: int, pos_p: int, baud: dict[int, int], no_load_rpm: float, nominal_dv: int,
              protocol_type: tuple[int, int], n_indirect: int, table_size: int) -> Model:
    vlo, vhi = voltage_range
    items = [
        Item("model_number", 0, 2, "R", EEPROM, model_number),
        Item("model_information", 2, 4, "R", EEPROM, 0),
        Item("firmware_version", 6, 1, "R", EEPROM, fw),
        Item("id", 7, 1, "RW", EEPROM, 1, 0, 252),
        Item("baud_rate", 8, 1, "RW", EEPROM, 1, 0, max(baud)),
        Item("return_delay_time", 9, 1, "RW", EEPROM, 250, 0, 254, **US2),
        Item("drive_mode", 10, 1, "RW", EEPROM, 0, 0, 13),
        Item("operating_mode", 11, 1, "RW", EEPROM, 3, 0, 16),
        Item("secondary_id", 12, 1, "RW", EEPROM, 255, 0, 255),
        Item("protocol_type", 13, 1, "RW", EEPROM, 2, *protocol_type),
        Item("homing_offset", 20, 4, "RW", EEPROM, 0, -1044479, 1044479, signed=True, **DEG),
        Item("moving_threshold", 24, 4, "RW", EEPROM, 10, 0, 1023, **RPM),
        Item("temperature_limit", 31, 1, "RW", EEPROM, temperature_limit, 0, 100, **DEGC),
        Item("max_voltage_limit", 32, 2, "RW", EEPROM, max_voltage, vlo, vhi, **V01),
        Item("min_voltage_limit", 34, 2, "RW", EEPROM, min_voltage, vlo, vhi, **V01),
        Item("pwm_limit", 36, 2, "RW", EEPROM, 885, 0, 885, **PWM),
        Item("velocity_limit", 44, 4, "RW", EEPROM, velocity_limit, 0, velocity_limit_max, **RPM),
        Item("max_position_limit", 48, 4, "RW", EEPROM, 4095, 0, 4095, **DEG),
        Item("min_position_limit", 52, 4, "RW", EEPROM, 0, 0, 4095, **DEG),
        Item("startup_configuration", 60, 1, "RW", EEPROM, 0, 0, 3),
        Item("shutdown", 63, 1, "RW", EEPROM, shutdown, 0, 255),
        Item("torque_enable", 64, 1, "RW", RAM, 0, 0, 1),
        Item("led", 65, 1, "RW", RAM, 0, 0, 1),
        Item("status_return_level", 68, 1, "RW", RAM, 2, 0, 2),
        Item("registered_instruction", 69, 1, "R", RAM, 0),
        Item("hardware_error_status", 70, 1, "R", RAM, 0),
        Item("velocity_i_gain", 76, 2, "RW", RAM, vel_i, 0, 16383),
        Item("velocity_p_gain", 78, 2, "RW", RAM, vel_p, 0, 16383),
        Item("position_d_gain", 80, 2, "RW", RAM, pos_d, 0, 16383),
        Item("position_i_gain", 82, 2, "RW", RAM, 0, 0, 16383),
        Item("position_p_gain", 84, 2, "RW", RAM, pos_p, 0, 16383),
        Item("feedforward_2nd_gain", 88, 2, "RW", RAM, 0, 0, 16383),
        Item("feedforward_1st_gain", 90, 2, "RW", RAM, 0, 0, 16383),
        Item("bus_watchdog", 98, 1, "RW", RAM, 0, 0, 127, **WD),
        Item("goal_pwm", 100, 2, "RW", RAM, 885, "-pwm_limit", "pwm_limit", signed=True, **PWM),
        Item("goal_velocity", 104, 4, "RW", RAM, 0, "-velocity_limit", "velocity_limit",
             signed=True, **RPM),
        Item("profile_acceleration", 108, 4, "RW", RAM, 0, 0, 32767, **ACC),
        Item("profile_velocity", 112, 4, "RW", RAM, 0, 0, 32767, **RPM),
        Item("goal_position", 116, 4, "RW", RAM, 2048, "min_position_limit", "max_position_limit",
             signed=True, **DEG),
        Item("realtime_tick", 120, 2, "R", RAM, 0, **MS),
        Item("moving", 122, 1, "R", RAM, 0),
        Item("moving_status", 123, 1, "R", RAM, 0),
        Item("present_pwm", 124, 2, "R", RAM, 0, signed=True, **PWM),
        # XL330 reports current (mA units of 1 mA); XL430 reports load (0.1 % of stall torque)
        Item("present_current" if has_current else "present_load", 126, 2, "R", RAM, 0,
             signed=True, **(MA if has_current else PCT01)),
        Item("present_velocity", 128, 4, "R", RAM, 0, signed=True, **RPM),
        Item("present_position", 132, 4, "R", RAM, 2048, signed=True, **DEG),
        Item("velocity_trajectory", 136, 4, "R", RAM, 0, signed=True, **RPM),
        Item("position_trajectory", 140, 4, "R", RAM, 0, signed=True, **DEG),
        Item("present_input_voltage", 144, 2, "R", RAM, nominal_dv, **V01),
        Item("present_temperature", 146, 1, "R", RAM, 25, **DEGC),
        Item("backup_ready", 147, 1, "R", RAM, 0),
    ]
    # Indirect addresses (e-manual "Indirect Address"): Address k at 168 + 2k, Data k right
    # after the last address; each address defaults to its own data byte.
    data_base = 168 + 2 * n_indirect
    for k in range(n_indirect):
        items.append(Item(f"indirect_address_{k + 1}", 168 + 2 * k, 2, "RW", RAM, data_base + k,
                          64, table_size - 1))
        items.append(Item(f"indirect_data_{k + 1}", data_base + k, 1, "RW", RAM, 0, 0, 255))
    if has_current:
        items.append(Item("current_limit", 38, 2, "RW", EEPROM, 1750, 0, 1750, **MA))
        items.append(Item("goal_current", 102, 2, "RW", RAM, 1750, "-current_limit",
                          "current_limit", signed=True, **MA))
        items.append(Item("pwm_slope", 62, 1, "RW", EEPROM, 140, 1, 255, **SLOPE))
    items.sort(key=lambda it: it.addr)
    return Model(name=name, model_number=model_number, protocol=2, firmware_version=fw,
                 items=tuple(items), table_size=table_size, baud_values=baud,
                 counts_per_rev=4096.0, center_count=2048, velocity_unit_rpm=0.229,
                 no_load_speed_rpm=no_load_rpm, nominal_voltage_dv=nominal_dv,
                 load_full_scale=1750 if has_current else 1000,
                 indirect=(168, data_base, n_indirect))


# XL330-M288-T: 5.0 V nominal, 103 rev/min no load; e-manual XL330-M288-T control table.
XL330_M288 = _x_series(
    name="XL330-M288-T", model_number=1200, fw=0x26, temperature_limit=70, max_voltage=70,
    min_voltage=35, voltage_range=(31, 70), velocity_limit=445, velocity_limit_max=2047,
    has_current=True, shutdown=53, vel_i=1600, vel_p=180, pos_d=0, pos_p=400, baud=_X_BAUD,
    no_load_rpm=103.0, nominal_dv=50, protocol_type=(2, 22), n_indirect=20, table_size=228)

# XL430-W250-T: 11.1 V nominal, 57 rev/min no load; it also runs at 4.5 Mbps (value 7).
XL430_W250 = _x_series(
    name="XL430-W250-T", model_number=1060, fw=0x2E, temperature_limit=72, max_voltage=140,
    min_voltage=60, voltage_range=(60, 140), velocity_limit=265, velocity_limit_max=1023,
    has_current=False, shutdown=52, vel_i=1000, vel_p=100, pos_d=4000, pos_p=640,
    baud={**_X_BAUD, 7: 4_500_000}, no_load_rpm=57.0, nominal_dv=111, protocol_type=(1, 2),
    # Indirect 1..28 only; 29..56 (addresses 578..661) are not simulated
    n_indirect=28, table_size=252)


def _ax_baud() -> dict[int, int]:
    # AX-12A: bit/s = 2,000,000 / (value + 1) (e-manual "Baud Rate"); the values the e-manual
    # tabulates, which are also the ones a PC serial port can be set to within 3 %.
    return {v: round(2_000_000 / (v + 1)) for v in (1, 3, 4, 7, 9, 16, 34, 103, 207)}


# AX-12A (Protocol 1.0): 12 V nominal, 59 rev/min no load, 1024 counts over 300 degrees.
AX_12A = Model(
    name="AX-12A", model_number=12, protocol=1, firmware_version=0x18,
    items=(
        Item("model_number", 0, 2, "R", EEPROM, 12),
        Item("firmware_version", 2, 1, "R", EEPROM, 0x18),
        Item("id", 3, 1, "RW", EEPROM, 1, 0, 253),
        Item("baud_rate", 4, 1, "RW", EEPROM, 1, 0, 254),
        Item("return_delay_time", 5, 1, "RW", EEPROM, 250, 0, 254, **US2),
        Item("cw_angle_limit", 6, 2, "RW", EEPROM, 0, 0, 1023, **AXDEG),
        Item("ccw_angle_limit", 8, 2, "RW", EEPROM, 1023, 0, 1023, **AXDEG),
        Item("temperature_limit", 11, 1, "RW", EEPROM, 70, 0, 99, **DEGC),
        Item("min_voltage_limit", 12, 1, "RW", EEPROM, 60, 50, 160, **V01),
        Item("max_voltage_limit", 13, 1, "RW", EEPROM, 140, 50, 160, **V01),
        Item("max_torque", 14, 2, "RW", EEPROM, 1023, 0, 1023, **PCT01),
        Item("status_return_level", 16, 1, "RW", EEPROM, 2, 0, 2),
        Item("alarm_led", 17, 1, "RW", EEPROM, 36, 0, 127),
        Item("shutdown", 18, 1, "RW", EEPROM, 36, 0, 127),
        Item("torque_enable", 24, 1, "RW", RAM, 0, 0, 1),
        Item("led", 25, 1, "RW", RAM, 0, 0, 1),
        Item("cw_compliance_margin", 26, 1, "RW", RAM, 1, 0, 255),
        Item("ccw_compliance_margin", 27, 1, "RW", RAM, 1, 0, 255),
        Item("cw_compliance_slope", 28, 1, "RW", RAM, 32, 0, 254),
        Item("ccw_compliance_slope", 29, 1, "RW", RAM, 32, 0, 254),
        Item("goal_position", 30, 2, "RW", RAM, 512, 0, 1023, **AXDEG),
        Item("moving_speed", 32, 2, "RW", RAM, 0, 0, 2047, **AXRPM),
        Item("torque_limit", 34, 2, "RW", RAM, 1023, 0, 1023, **PCT01),
        Item("present_position", 36, 2, "R", RAM, 512, **AXDEG),
        Item("present_speed", 38, 2, "R", RAM, 0, **AXRPM_S),
        Item("present_load", 40, 2, "R", RAM, 0, **PCT01_S),
        Item("present_voltage", 42, 1, "R", RAM, 120, **V01),
        Item("present_temperature", 43, 1, "R", RAM, 25, **DEGC),
        Item("registered", 44, 1, "R", RAM, 0),
        Item("moving", 46, 1, "R", RAM, 0),
        Item("lock", 47, 1, "RW", RAM, 0, 0, 1),
        Item("punch", 48, 2, "RW", RAM, 32, 0, 1023, **PCT01),
    ),
    table_size=50, baud_values=_ax_baud(), counts_per_rev=1024 * 360 / 300, center_count=512,
    velocity_unit_rpm=0.111, no_load_speed_rpm=59.0, nominal_voltage_dv=120, load_full_scale=1023)

MODELS: dict[str, Model] = {m.name: m for m in (XL330_M288, XL430_W250, AX_12A)}
MODEL_ALIASES = {"XL330-M288": XL330_M288, "XL330": XL330_M288, "XL430-W250": XL430_W250,
                 "XL430": XL430_W250, "AX-12": AX_12A, "AX12A": AX_12A, "AX-12A": AX_12A}
BY_MODEL_NUMBER: dict[int, Model] = {m.model_number: m for m in MODELS.values()}

# Hardware Error Status bits (X series, address 70) and the Shutdown mask use the same layout.
HW_INPUT_VOLTAGE = 0x01
HW_OVERHEATING = 0x04
HW_MOTOR_ENCODER = 0x08
HW_ELECTRICAL_SHOCK = 0x10
HW_OVERLOAD = 0x20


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
    """A model nervo can name and drive: the firmware's list (firmware/app/nv_servo_map.c
    MODELS, `nervo servo-map`). `table` is its full control table, or None when nervo has only
    its position geometry (it is then not simulated and `nervo servo table` cannot show it)."""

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


def _known(m: Model, short: str, max_count: int = 4095) -> KnownModel:
    return KnownModel(m.model_number, short, m.protocol, m.counts_per_rev, m.center_count,
                      max_count, m)


KNOWN_MODELS: dict[int, KnownModel] = {k.number: k for k in (
    KnownModel(1020, "XM430-W350", 2, 4096.0, 2048),
    KnownModel(1030, "XM430-W210", 2, 4096.0, 2048),
    _known(XL430_W250, "XL430-W250"),
    KnownModel(1190, "XL330-M077", 2, 4096.0, 2048),
    _known(XL330_M288, "XL330-M288"),
    _known(AX_12A, "AX-12A", 1023),       # 1024 counts over 300 degrees
)}

# Model Number -> name, for what a scan finds (e-manual "Model Number" of each model)
MODEL_NAMES: dict[int, str] = {
    **{m.model_number: m.name for m in MODELS.values()},
    1020: "XM430-W350", 1030: "XM430-W210", 1190: "XL330-M077-T", 1090: "2XL430-W250",
    18: "AX-18A", 300: "AX-12W", 29: "MX-28"}

# The items every model of a protocol has at the same address (X series for 2.0, AX/MX for
# 1.0): what a tool may read before it knows the model.
COMMON = {
    2: {n: XL330_M288.item(n) for n in ("model_number", "firmware_version", "id", "baud_rate",
                                         "return_delay_time", "drive_mode", "torque_enable",
                                         "led", "present_position")},
    1: {n: AX_12A.item(n) for n in ("model_number", "firmware_version", "id", "baud_rate",
                                     "return_delay_time", "torque_enable", "led",
                                     "present_position")},
}
for _p, _models in ((2, (XL330_M288, XL430_W250)), (1, (AX_12A,))):
    for _m in _models:
        for _n, _it in COMMON[_p].items():
            _o = _m.item(_n)   # a table edit that breaks this is wrong
            assert (_o.addr, _o.size, _o.access) == (_it.addr, _it.size, _it.access), _m.name
