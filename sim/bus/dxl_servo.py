"""One simulated DYNAMIXEL servo: control-table memory, the per-servo meaning of each instruction,
hardware errors, and a pluggable plant that turns Goal Position into motion.

The bus (sim/bus/dxl_bus.py) frames packets, fans group instructions out to servos and times the
replies; this module answers "what does this servo do with this read or write, and what error
byte does it return" (ROBOTIS e-manual: Protocol 2.0 / 1.0 "Status Packet", and each model's
control table, sim/bus/dxl_control_table.py).

Hardware errors (e-manual "Hardware Error Status", "Shutdown"): a fault whose bit is in Shutdown
turns the torque off and sets Hardware Error Status; in Protocol 2.0 every status packet then
carries the Alert bit (0x80) until a Reboot clears the register; in Protocol 1.0 the fault bits
(overload 0x20, overheating 0x04, input voltage 0x01) appear in every status error byte.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Protocol

from nervo.sim.bus.dxl_control_table import (
    EEPROM, HW_INPUT_VOLTAGE, HW_OVERHEATING, HW_OVERLOAD, Item, Model)

# Protocol 2.0 status error numbers (e-manual, Protocol 2.0 "Error").
ERR_NONE = 0
ERR_RESULT_FAIL = 1
ERR_INSTRUCTION = 2
ERR_CRC = 3
ERR_DATA_RANGE = 4
ERR_DATA_LENGTH = 5
ERR_DATA_LIMIT = 6
ERR_ACCESS = 7
ERR_ALERT = 0x80

# Protocol 1.0 status error bits (e-manual, Protocol 1.0 "Status Packet").
ERR1_VOLTAGE = 0x01
ERR1_ANGLE = 0x02
ERR1_OVERHEAT = 0x04
ERR1_RANGE = 0x08
ERR1_CHECKSUM = 0x10
ERR1_OVERLOAD = 0x20
ERR1_INSTRUCTION = 0x40

# X-series Hardware Error Status bit -> Protocol 1.0 error bit
_HW_TO_ERR1 = {HW_INPUT_VOLTAGE: ERR1_VOLTAGE, HW_OVERHEATING: ERR1_OVERHEAT,
               HW_OVERLOAD: ERR1_OVERLOAD}

# Factory Reset options (e-manual, Protocol 2.0 "Factory Reset")
RESET_ALL = 0xFF
RESET_KEEP_ID = 0x01
RESET_KEEP_ID_BAUD = 0x02

TWO_PI = 2.0 * math.pi

# X series 120..135: Realtime Tick (u16), Moving, Moving Status, Present PWM (i16),
# Present Current/Load (i16), Present Velocity (i32), Present Position (i32)
_X_PRESENT = struct.Struct("<HBBhhii")


def _clamp16(v: int) -> int:
    return max(-32768, min(32767, v))


def _clamp32(v: int) -> int:
    return max(-(1 << 31), min((1 << 31) - 1, v))


@dataclass
class PlantState:
    """What a plant reports back to its servo after a step."""

    position_rad: float       # joint angle, 0 = the servo's centre count
    velocity_rad_s: float
    load: float               # signed fraction of the stall torque; |load| >= 1 is saturated


class ServoPlant(Protocol):
    """What moves the servo's horn. A MuJoCo joint implements this later (the virtual robot);
    FirstOrderPlant below keeps the bus testable without a simulator."""

    def step(self, dt_s: float, goal_rad: float, torque_on: bool,
             max_speed_rad_s: float) -> PlantState: ...


class FirstOrderPlant:
    """The horn moves toward the goal at a limited speed, slowing near it (time constant tau_s).

    Fault knobs for tests: `external_load` (a steady fraction of stall torque the horn must hold)
    and `blocked` (the horn cannot move; the effort grows with the position error and saturates
    once the error passes `stall_error_rad`, like a stalled position loop).
    """

    def __init__(self, position_rad: float = 0.0, *, tau_s: float = 0.02,
                 stall_error_rad: float = 0.2) -> None:
        self.position_rad = position_rad
        self.velocity_rad_s = 0.0
        self.tau_s = tau_s
        self.stall_error_rad = stall_error_rad
        self.external_load = 0.0
        self.blocked = False

    def step(self, dt_s: float, goal_rad: float, torque_on: bool,
             max_speed_rad_s: float) -> PlantState:
        if dt_s <= 0.0:
            return PlantState(self.position_rad, self.velocity_rad_s,
                              self._load(goal_rad, torque_on))
        if not torque_on or self.blocked:
            self.velocity_rad_s = 0.0
        else:
            err = goal_rad - self.position_rad
            v = max(-max_speed_rad_s, min(max_speed_rad_s, err / self.tau_s))
            step = v * dt_s
            if abs(step) > abs(err):
                step = err
            self.position_rad += step
            self.velocity_rad_s = step / dt_s
        return PlantState(self.position_rad, self.velocity_rad_s, self._load(goal_rad, torque_on))

    def _load(self, goal_rad: float, torque_on: bool) -> float:
        if not torque_on:
            return 0.0
        effort = self.external_load
        if self.blocked:
            effort += (goal_rad - self.position_rad) / self.stall_error_rad
        return max(-1.0, min(1.0, effort))


@dataclass
class ThermalModel:
    """First-order motor temperature: heating grows with load squared (copper loss), cooling is
    Newtonian toward ambient. At a held stall it settles at ambient + heat_c_per_s * tau_s."""

    ambient_c: float = 25.0
    tau_s: float = 300.0
    heat_c_per_s: float = 0.5

    def step(self, temp_c: float, load: float, dt_s: float) -> float:
        dtemp = self.heat_c_per_s * load * load - (temp_c - self.ambient_c) / self.tau_s
        return temp_c + dtemp * dt_s


class DxlServo:
    """One servo: memory, write/read rules, registered instruction, hardware errors, physics."""

    def __init__(self, model: Model, servo_id: int = 1, *, baud_bps: int | None = None,
                 plant: ServoPlant | None = None, thermal: ThermalModel | None = None,
                 overload_after_s: float = 1.0) -> None:
        self.model = model
        self.protocol = model.protocol
        self.plant: ServoPlant = plant if plant is not None else FirstOrderPlant()
        self.thermal = thermal if thermal is not None else ThermalModel()
        # Saturated torque held this long is an overload (X series e-manual: "persistent load
        # that exceeds the maximum output"; the time is ours, the e-manual gives none).
        self.overload_after_s = overload_after_s
        self.mem = bytearray(model.table_size)
        # name -> (addr, end, signed): get/set run thousands of times a simulated second
        self._ix = {it.name: (it.addr, it.addr + it.size, it.signed) for it in model.items}
        self._cfg: tuple | None = None
        self._id_addr = self._ix["id"][0]
        self._owner = self._build_owner_map()
        self._load_defaults(eeprom=True)
        self.set("id", servo_id)
        if baud_bps is not None:
            self.set("baud_rate", model.baud_value(baud_bps))
        self.temperature_c = self.thermal.ambient_c
        self.hw_error = 0
        self._saturated_s = 0.0
        self._time_ms = 0.0
        self.registered: tuple[int, bytes] | None = None
        self._sync_present()

    # ---- memory -----------------------------------------------------------------------------
    def _build_owner_map(self) -> list[Item | None]:
        owner: list[Item | None] = [None] * self.model.table_size
        for it in self.model.items:
            for a in range(it.addr, it.end):
                owner[a] = it
        return owner

    def _load_defaults(self, *, eeprom: bool, keep: tuple[str, ...] = ()) -> None:
        kept = {k: self.get(k) for k in keep}
        for it in self.model.items:
            if it.area == EEPROM and not eeprom:
                continue
            self.set(it.name, it.default)
        for k, v in kept.items():
            self.set(k, v)

    def get(self, name: str) -> int:
        a, e, signed = self._ix[name]
        return int.from_bytes(self.mem[a:e], "little", signed=signed)

    def set(self, name: str, value: int) -> None:
        """Set a register without any check (the servo's own firmware writing it); a value
        too wide for the item keeps its low bytes, as a C store would."""
        a, e, _ = self._ix[name]
        n = e - a
        self.mem[a:e] = (int(value) & ((1 << (8 * n)) - 1)).to_bytes(n, "little")
        self._cfg = None

    def _bound(self, b: int | str | None, default: int) -> int:
        if b is None:
            return default
        if isinstance(b, int):
            return b
        return -self.get(b[1:]) if b.startswith("-") else self.get(b)

    # ---- the registers the bus needs --------------------------------------------------------
    @property
    def id(self) -> int:
        return self.mem[self._id_addr]

    @property
    def baud_bps(self) -> int | None:
        return self.model.baud_bps(self.get("baud_rate"))

    @property
    def return_delay_s(self) -> float:
        return self.get("return_delay_time") * 2e-6   # unit 2 us (e-manual "Return Delay Time")

    @property
    def status_return_level(self) -> int:
        return self.get("status_return_level")

    @property
    def torque_on(self) -> bool:
        return self.get("torque_enable") == 1

    def replies_to(self, kind: str) -> bool:
        """Status Return Level (e-manual): 0 answers only PING, 1 also READ, 2 everything."""
        level = self.status_return_level
        if kind == "ping":
            return True
        if kind == "read":
            return level >= 1
        return level >= 2

    def status_error(self, err: int) -> int:
        """The error byte of a status packet carrying instruction error `err`."""
        if self.protocol == 2:
            return err | (ERR_ALERT if self.hw_error else 0)
        for hw, bit in _HW_TO_ERR1.items():
            if self.hw_error & hw:
                err |= bit
        return err

    def ping_params(self) -> bytes:
        """2.0: model number (2 bytes) and firmware version; 1.0: nothing."""
        if self.protocol == 2:
            return (self.model.model_number.to_bytes(2, "little")
                    + bytes([self.model.firmware_version]))
        return b""

    # ---- instructions -----------------------------------------------------------------------
    def _indirect_target(self, a: int) -> int | None:
        """The byte Indirect Data at address a stands for, or None if a is not indirect data."""
        ind = self.model.indirect
        if ind is None:
            return None
        abase, dbase, n = ind
        k = a - dbase
        if not 0 <= k < n:
            return None
        return self.mem[abase + 2 * k] | (self.mem[abase + 2 * k + 1] << 8)

    def _touches_indirect(self, addr: int, n: int) -> bool:
        ind = self.model.indirect
        return ind is not None and addr < ind[1] + ind[2] and addr + n > ind[1]

    def read(self, addr: int, length: int) -> tuple[int, bytes]:
        """(error, data). Reading may span several items; bytes inside no item read as 0; past
        the end of the table is an Access Error (e-manual: an undefined address)."""
        if length <= 0:
            return (ERR_DATA_LENGTH if self.protocol == 2 else ERR1_RANGE), b""
        if addr < 0 or addr + length > self.model.table_size:
            return (ERR_ACCESS if self.protocol == 2 else ERR1_RANGE), b""
        out = bytearray(self.mem[addr:addr + length])
        if self._touches_indirect(addr, length):
            for i in range(length):
                t = self._indirect_target(addr + i)
                if t is not None:
                    out[i] = self.mem[t] if t < self.model.table_size else 0
        return ERR_NONE, bytes(out)

    def check_write(self, addr: int, data: bytes) -> int:
        """The error a write would get; 0 if the servo accepts it. Nothing is changed."""
        p2 = self.protocol == 2
        n = len(data)
        if n == 0:
            return ERR_DATA_LENGTH if p2 else ERR1_RANGE
        if addr < 0 or addr + n > self.model.table_size:
            return ERR_DATA_RANGE if p2 else ERR1_RANGE
        a = addr
        end = addr + n
        while a < end:
            it = self._owner[a]
            if it is None:
                return ERR_ACCESS if p2 else ERR1_RANGE
            t = self._indirect_target(a)
            if t is not None:
                # Indirect Data: the rules of the byte it stands for (RW, EEPROM lock); a
                # multi-byte target is written byte by byte, so its range is not checked
                target = self._owner[t] if t < self.model.table_size else None
                if target is None or target.access != "RW" or self._indirect_target(t) is not None:
                    return ERR_ACCESS
                if target.area == EEPROM and self.torque_on:
                    return ERR_ACCESS
                a += 1
                continue
            if it.addr < addr or it.end > end:
                # only part of a multi-byte item: e-manual "Data Length Error"
                return ERR_DATA_LENGTH if p2 else ERR1_RANGE
            if it.access != "RW":
                return ERR_ACCESS if p2 else ERR1_RANGE
            if it.area == EEPROM:
                # X series: EEPROM is locked while Torque Enable is 1 (e-manual "Control Table").
                # AX-12A: EEPROM stays writable with torque on; only Lock (47) = 1 locks it.
                if p2 and self.torque_on:
                    return ERR_ACCESS
                if not p2 and self.get("lock") == 1:
                    return ERR1_RANGE
            if not p2 and it.name == "lock" and self.get("lock") == 1 and data[it.addr - addr] == 0:
                return ERR1_RANGE   # AX-12A: only a power cycle unlocks (e-manual "Lock")
            value = int.from_bytes(data[it.addr - addr:it.end - addr], "little", signed=it.signed)
            lo = self._bound(it.lo, -(1 << 31))
            hi = self._bound(it.hi, (1 << 32) - 1)
            if not lo <= value <= hi:
                if not p2:
                    return ERR1_RANGE
                # a bound set by another register (a limit the user chose) is a Data Limit
                # Error; a fixed range is a Data Range Error (e-manual, Protocol 2.0 "Error")
                if isinstance(it.lo, str) or isinstance(it.hi, str):
                    return ERR_DATA_LIMIT
                return ERR_DATA_RANGE
            if not p2 and it.name == "goal_position":
                cw, ccw = self.get("cw_angle_limit"), self.get("ccw_angle_limit")
                if (cw or ccw) and not cw <= value <= ccw:
                    return ERR1_ANGLE
            if it.name == "torque_enable" and value == 1 and self.hw_error and p2:
                # X series: torque stays off until a reboot clears the hardware error
                return ERR_RESULT_FAIL
            a = it.end
        return ERR_NONE

    def write(self, addr: int, data: bytes) -> int:
        """Write if allowed; returns the error (0 = done). All or nothing."""
        err = self.check_write(addr, data)
        if err:
            return err
        torque_was = self.torque_on
        self._cfg = None
        if self._touches_indirect(addr, len(data)):
            for i, b in enumerate(data):
                t = self._indirect_target(addr + i)
                self.mem[addr + i if t is None else t] = b
        else:
            self.mem[addr:addr + len(data)] = data
        if self.protocol == 1 and not torque_was and self.torque_on and self.hw_error & HW_OVERLOAD:
            # AX-12A has no reboot: turning the torque back on is how the host clears an
            # overload shutdown here (a simplification, docs/sim_bus.md)
            self.hw_error &= ~HW_OVERLOAD
        if not torque_was and self.torque_on:
            self._saturated_s = 0.0
        return ERR_NONE

    def reg_write(self, addr: int, data: bytes) -> int:
        err = self.check_write(addr, data)
        if err:
            return err
        self.registered = (addr, bytes(data))
        self.set("registered_instruction" if self.protocol == 2 else "registered", 1)
        return ERR_NONE

    def action(self) -> int:
        """Run the registered write; Instruction Error when nothing is registered."""
        if self.registered is None:
            return ERR_INSTRUCTION if self.protocol == 2 else ERR1_INSTRUCTION
        addr, data = self.registered
        self.registered = None
        self.set("registered_instruction" if self.protocol == 2 else "registered", 0)
        return self.write(addr, data)

    def reboot(self) -> None:
        """Power-on again: RAM back to its initial values, EEPROM kept, hardware error cleared.
        A cause still present (a hot motor) sets it again at the next step."""
        self._load_defaults(eeprom=False)
        self.hw_error = 0
        self.registered = None
        self._saturated_s = 0.0
        self._time_ms = 0.0
        self._sync_present()
        self.set("goal_position", self.get("present_position"))

    def factory_reset(self, option: int = RESET_ALL) -> int:
        if self.protocol == 2:
            if option == RESET_ALL:
                keep: tuple[str, ...] = ()
            elif option == RESET_KEEP_ID:
                keep = ("id",)
            elif option == RESET_KEEP_ID_BAUD:
                keep = ("id", "baud_rate")
            else:
                return ERR_DATA_RANGE
        else:
            keep = ()
        self._load_defaults(eeprom=True, keep=keep)
        self.reboot()
        return ERR_NONE

    def power_cycle(self) -> None:
        """A brown-out: the same as a reboot (EEPROM survives, RAM does not)."""
        self.reboot()

    # ---- physics ----------------------------------------------------------------------------
    def count_to_rad(self, count: int) -> float:
        return (count - self.model.center_count) * TWO_PI / self.model.counts_per_rev

    def rad_to_count(self, angle_rad: float) -> int:
        return int(round(angle_rad * self.model.counts_per_rev / TWO_PI)) + self.model.center_count

    def _direction(self) -> int:
        # Drive Mode bit 0 (X series) reverses the direction of rotation
        if self.protocol == 2 and self.get("drive_mode") & 1:
            return -1
        return 1

    def _offset(self) -> int:
        return self.get("homing_offset") if self.protocol == 2 else 0

    def max_speed_rad_s(self) -> float:
        rpm = self.model.no_load_speed_rpm
        if self.protocol == 2:
            pv = self.get("profile_velocity")
            if pv:
                rpm = min(rpm, pv * self.model.velocity_unit_rpm)
        else:
            ms = self.get("moving_speed") & 0x3FF
            if ms:
                rpm = min(rpm, ms * self.model.velocity_unit_rpm)
        return rpm * TWO_PI / 60.0

    def goal_rad(self) -> float:
        return self._direction() * self.count_to_rad(self.get("goal_position") - self._offset())

    def _config(self) -> tuple:
        """What step() reads from the control table, cached until the memory changes:
        (goal_rad, torque_on, max_speed_rad_s, temperature_limit, moving_threshold,
        direction, offset)."""
        cfg = self._cfg
        if cfg is None:
            cfg = self._cfg = (
                self.goal_rad(), self.torque_on, self.max_speed_rad_s(),
                self.get("temperature_limit"),
                self.get("moving_threshold") if self.protocol == 2 else 0,
                self._direction(), self._offset())
        return cfg

    def step(self, dt_s: float) -> PlantState:
        """Advance the plant, the thermal model and the fault checks by dt_s of simulated time."""
        goal, torque_on, vmax, limit, _, _, _ = self._config()
        state = self.plant.step(dt_s, goal, torque_on, vmax)
        self._time_ms += dt_s * 1000.0
        self.temperature_c = self.thermal.step(self.temperature_c, state.load, dt_s)
        if torque_on and abs(state.load) >= 0.999:
            self._saturated_s += dt_s
        else:
            self._saturated_s = 0.0
        if self._saturated_s >= self.overload_after_s:
            self._raise_hw(HW_OVERLOAD)
        if self.temperature_c > limit:
            self._raise_hw(HW_OVERHEATING)
        elif self.protocol == 1:
            self.hw_error &= ~HW_OVERHEATING   # AX-12A: the bit follows the temperature
        self._state = state
        self._sync_present(state)
        return state

    def _shutdown_mask(self) -> int:
        mask = self.get("shutdown")
        if self.protocol == 1:   # 1.0 layout -> X layout
            return sum(hw for hw, bit in _HW_TO_ERR1.items() if mask & bit)
        return mask

    def _raise_hw(self, bit: int) -> None:
        if self.hw_error & bit:
            return
        self.hw_error |= bit
        if self._shutdown_mask() & bit:
            self.set("torque_enable", 0)

    def _sync_present(self, state: PlantState | None = None) -> None:
        m = self.model
        if state is None:
            state = getattr(self, "_state", None) or PlantState(
                getattr(self.plant, "position_rad", 0.0), 0.0, 0.0)
        _, _, _, _, moving_threshold, d, offset = self._config()
        pos = self.rad_to_count(d * state.position_rad) + offset
        vel_counts = d * state.velocity_rad_s * 60.0 / TWO_PI / m.velocity_unit_rpm
        load = d * state.load * m.load_full_scale
        if self.protocol == 2:
            # X series layout (e-manual RAM area), packed at once: this runs every step
            moving = int(abs(vel_counts) > moving_threshold)
            mem = self.mem
            mem[70] = self.hw_error
            _X_PRESENT.pack_into(mem, 120, int(self._time_ms) % 32768, moving, moving << 1,
                                 0, _clamp16(round(load)), _clamp32(round(vel_counts)),
                                 _clamp32(pos))
            mem[146] = max(0, min(255, int(round(self.temperature_c))))
        else:
            # AX-12A: speed and load are magnitude in bits 0..9, direction in bit 10 (CW = 1)
            self.set("present_position", max(0, min(1023, pos)))
            v = min(1023, int(round(abs(vel_counts))))
            self.set("present_speed", v | (0x400 if vel_counts < 0 else 0))
            ld = min(1023, int(round(abs(load))))
            self.set("present_load", ld | (0x400 if load < 0 else 0))
            self.set("present_temperature", int(round(self.temperature_c)))
            self.set("moving", int(v > 0))
