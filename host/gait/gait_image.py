"""The gait image: one versioned, CRC-32-protected, little-endian file holding a whole controller.

This is the writer and reader on the PC; firmware/core/nv_gait.c is the reader on the robot and
in the simulator. The layout is in docs/gait_image.md. `GaitImage.from_bytes` makes checks 1-10
of nv_gait.h in the same order as nv_gait_load and refuses with the same code and the same text
(`nv_gait_describe`); the remaining checks (body, parameters, programs) need the controller and
are done by the C core (`nervo._nvcore.gait_verify`, `GaitImage.verify`).

Reals are stored in Q16.16 (nervo.host.fixed.to_q16). A GaitImage snaps every real field to
the Q16.16 grid when it is made, so the floats it holds are exactly the values the controller
runs with, and `GaitImage.from_bytes(img.to_bytes()) == img` holds exactly.
"""
from __future__ import annotations

import enum
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from nervo.host import fixed
from nervo.host.errors import InputError
from nervo import _nvcore
from nervo.host.atomic import write_atomic

MAGIC = b"NVGI"
MAGIC_U32 = 0x4947564E     # NV_GAIT_MAGIC: "NVGI" as a little-endian u32
VERSION = 1                # NV_GAIT_VERSION
HEADER_BYTES = 64          # NV_GAIT_HEADER_BYTES
MIN_BYTES = HEADER_BYTES + 4
MAX_JOINTS = 16            # NV_MAX_JOINTS
MAX_TERMINALS = 128        # NV_MAX_TERMINALS
MAX_SERVO_ID = 252         # DYNAMIXEL Protocol 2.0: 253-255 are reserved / broadcast
N_CONSTS = 4               # NV_VM_N_CONSTS
MAX_NAME_BYTES = 255
INT32_MIN = -(1 << 31)

# header: magic, version, header_bytes, total_bytes, body_hash, n_joints, n_terminals,
# name_bytes, reserved, step_us, 6 section offsets, 16 reserved bytes
_HEADER = struct.Struct("<4sHHIIBBBxI6I16x")
assert _HEADER.size == HEADER_BYTES

SECTION_NAMES = ("header", "name", "servo_ids", "cpg", "joints", "consts", "program table",
                 "program code")


class GaitError(enum.IntEnum):
    """nv_gait_err_t, value for value."""

    OK = 0
    SHORT = 1
    MAGIC = 2
    VERSION = 3
    LENGTH = 4
    CRC = 5
    LIMITS = 6
    LAYOUT = 7
    NAME = 8
    SERVO_ID = 9
    Q16 = 10
    BODY = 11
    PARAMS = 12
    PROGRAM = 13


class GaitImageError(InputError):
    """A gait image refused: `code` (GaitError) and `text` (the same text as the C core's)."""

    def __init__(self, code: int, text: str):
        super().__init__(text)
        self.code = GaitError(code)
        self.text = text


def body_hash(body_name: str) -> int:
    """The 32-bit body-name hash of the body signature: CRC-32 of the UTF-8 name."""
    return zlib.crc32(body_name.encode("utf-8"))


def _pad4(n: int) -> int:
    return (n + 3) & ~3


def _snap(values) -> list[float]:
    """Reals onto the Q16.16 grid (floats that are exactly k / 65536)."""
    return [fixed.from_q16(int(fixed.to_q16(float(v)))) for v in values]


def _q16(values) -> list[int]:
    return [int(fixed.to_q16(float(v))) for v in values]


@dataclass
class GaitImage:
    """A whole controller as stored in a gait image.

    n = 2 * len(servo_ids) neurons; joint j owns neurons 2j (extensor) and 2j+1 (flexor).

    Attributes:
        body_name: the body's name (bodies/NAME); its hash is part of the body signature.
        servo_ids: DYNAMIXEL ID of each joint's servo, (n_joints,).
        n_terminals: sensor terminals the programs read (without the 4 constants).
        step_us: integration step h = control period, microseconds.
        tau_s, T_s: time constants per neuron, seconds, (n,).
        w: inhibition weights w[i][j] of neuron i by y_j, (n, n).
        b, u0: adaptation gain and tonic input.
        joint_lo_rad, joint_hi_rad, joint_gain: the joint map per joint, (n_joints,).
        consts: the run's 4 GP constants.
        programs: feed_i() bytecode per neuron (nv_vm.h), b"" for feed = 0, (n,).
    """

    body_name: str
    servo_ids: list[int]
    n_terminals: int
    step_us: int
    tau_s: list[float]
    T_s: list[float]
    w: list[list[float]]
    b: float
    u0: float
    joint_lo_rad: list[float]
    joint_hi_rad: list[float]
    joint_gain: list[float]
    consts: list[float]
    programs: list[bytes] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.servo_ids = [int(s) for s in self.servo_ids]
        self.n_terminals = int(self.n_terminals)
        self.step_us = int(self.step_us)
        n_joints = len(self.servo_ids)
        n = 2 * n_joints
        if not self.programs:
            self.programs = [b""] * n
        self.programs = [bytes(p) for p in self.programs]
        self._check_shape("tau_s", self.tau_s, n)
        self._check_shape("T_s", self.T_s, n)
        self._check_shape("w", self.w, n)
        for i, row in enumerate(self.w):
            self._check_shape(f"w[{i}]", row, n)
        for name in ("joint_lo_rad", "joint_hi_rad", "joint_gain"):
            self._check_shape(name, getattr(self, name), n_joints)
        self._check_shape("consts", self.consts, N_CONSTS)
        self._check_shape("programs", self.programs, n)
        self.tau_s = _snap(self.tau_s)
        self.T_s = _snap(self.T_s)
        self.w = [_snap(row) for row in self.w]
        self.b = _snap([self.b])[0]
        self.u0 = _snap([self.u0])[0]
        self.joint_lo_rad = _snap(self.joint_lo_rad)
        self.joint_hi_rad = _snap(self.joint_hi_rad)
        self.joint_gain = _snap(self.joint_gain)
        self.consts = _snap(self.consts)

    @staticmethod
    def _check_shape(name: str, values, n: int) -> None:
        if len(values) != n:
            raise ValueError(f"GaitImage.{name} has {len(values)} entries, expected {n} "
                             "(n_joints = len(servo_ids), two neurons per joint)")

    @property
    def n_joints(self) -> int:
        return len(self.servo_ids)

    @property
    def n_neurons(self) -> int:
        return 2 * len(self.servo_ids)

    @property
    def body_hash(self) -> int:
        return body_hash(self.body_name)

    def _check_encodable(self) -> None:
        name = self.body_name.encode("utf-8")
        if not 1 <= len(name) <= MAX_NAME_BYTES:
            raise ValueError(f"body name must be 1 to {MAX_NAME_BYTES} UTF-8 bytes, got {len(name)}")
        if not 1 <= self.n_joints <= MAX_JOINTS:
            raise ValueError(f"a gait has 1 to {MAX_JOINTS} joints, got {self.n_joints}")
        if not 0 <= self.n_terminals <= MAX_TERMINALS:
            raise ValueError(f"n_terminals must be 0 to {MAX_TERMINALS}, got {self.n_terminals}")
        if not 0 <= self.step_us <= 0xFFFFFFFF:
            raise ValueError(f"step_us must fit in 32 bits, got {self.step_us}")
        for j, sid in enumerate(self.servo_ids):
            if not 0 <= sid <= MAX_SERVO_ID or sid in self.servo_ids[:j]:
                raise ValueError(f"joint {j}: servo ID {sid} is above {MAX_SERVO_ID}, negative or "
                                 "already used by another joint")
        for i, p in enumerate(self.programs):
            if len(p) > 0xFFFF:
                raise ValueError(f"program of neuron {i} is {len(p)} bytes; the image stores at "
                                 "most 65535 (and the VM runs at most 4096)")

    def to_bytes(self) -> bytes:
        """The image (docs/gait_image.md). Raises ValueError on what the format cannot hold;
        parameters and programs are written as they are (the C core judges them)."""
        self._check_encodable()
        name = self.body_name.encode("utf-8")
        nj, n = self.n_joints, self.n_neurons
        cpg = _q16(self.tau_s) + _q16(self.T_s) + [v for row in self.w for v in _q16(row)]
        cpg += _q16([self.b, self.u0])
        joints = []
        for lo, hi, gain in zip(self.joint_lo_rad, self.joint_hi_rad, self.joint_gain):
            joints += _q16([lo, hi, gain])
        sections = [
            name,
            bytes(self.servo_ids),
            struct.pack(f"<{len(cpg)}i", *cpg),
            struct.pack(f"<{len(joints)}i", *joints),
            struct.pack("<4i", *_q16(self.consts)),
            struct.pack(f"<{n}H", *(len(p) for p in self.programs)) + b"".join(self.programs),
        ]
        offsets, at = [], HEADER_BYTES
        for s in sections:
            offsets.append(at)
            at = _pad4(at + len(s))
        total = at + 4
        header = _HEADER.pack(MAGIC, VERSION, HEADER_BYTES, total, body_hash(self.body_name), nj,
                              self.n_terminals, len(name), self.step_us, *offsets)
        body = bytearray(header)
        for off, s in zip(offsets, sections):
            body.extend(bytes(off - len(body)))
            body.extend(s)
        body.extend(bytes(total - 4 - len(body)))
        body.extend(struct.pack("<I", zlib.crc32(body)))
        return bytes(body)

    @classmethod
    def from_bytes(cls, data: bytes) -> "GaitImage":
        """Parse an image; GaitImageError (code, text as nv_gait_load) if it is refused."""
        data = bytes(data)
        v = _parse(data)
        nj, n = v["n_joints"], 2 * v["n_joints"]
        off = v["off"]
        cpg = struct.unpack_from(f"<{2 * n + n * n + 2}i", data, off[2])
        joints = struct.unpack_from(f"<{3 * nj}i", data, off[3])
        consts = struct.unpack_from("<4i", data, off[4])
        lens = struct.unpack_from(f"<{n}H", data, off[5])
        programs, at = [], off[5] + 2 * n
        for length in lens:
            programs.append(data[at:at + length])
            at += length
        q = fixed.from_q16
        return cls(
            body_name=data[off[0]:off[0] + v["name_bytes"]].decode("utf-8", errors="replace"),
            servo_ids=list(data[off[1]:off[1] + nj]),
            n_terminals=v["n_terminals"],
            step_us=v["step_us"],
            tau_s=[q(x) for x in cpg[:n]],
            T_s=[q(x) for x in cpg[n:2 * n]],
            w=[[q(x) for x in cpg[2 * n + i * n:2 * n + (i + 1) * n]] for i in range(n)],
            b=q(cpg[-2]),
            u0=q(cpg[-1]),
            joint_lo_rad=[q(x) for x in joints[0::3]],
            joint_hi_rad=[q(x) for x in joints[1::3]],
            joint_gain=[q(x) for x in joints[2::3]],
            consts=[q(x) for x in consts],
            programs=programs,
        )

    def save(self, path: str | os.PathLike) -> None:
        """Write the image atomically (a reader never sees half a file)."""
        write_atomic(path, self.to_bytes())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "GaitImage":
        return cls.from_bytes(Path(path).read_bytes())

    def verify(self) -> None:
        """All checks of nv_gait_load in the C core (body-independent): raises GaitImageError
        for bad parameters or a program the VM verifier refuses, naming the neuron."""
        code, text = _nvcore.gait_verify(self.to_bytes())
        if code != GaitError.OK:
            raise GaitImageError(code, text)


def _refuse(code: GaitError, text: str):
    raise GaitImageError(code, text)


def _parse(data: bytes) -> dict:
    """Checks 1-10 of nv_gait.h, in order, with nv_gait_describe's texts."""
    if len(data) < MIN_BYTES:
        _refuse(GaitError.SHORT, f"gait image is {len(data)} bytes, shorter than the smallest "
                f"image ({MIN_BYTES} bytes)")
    (magic_u32,) = struct.unpack_from("<I", data, 0)
    if magic_u32 != MAGIC_U32:
        _refuse(GaitError.MAGIC, f"not a gait image: magic 0x{magic_u32:08X}, expected "
                f"0x{MAGIC_U32:08X} (\"NVGI\")")
    (_, version, header_bytes, total, name_hash, nj, n_terms, name_bytes, step_us,
     *offsets) = _HEADER.unpack_from(data, 0)
    if version != VERSION:
        _refuse(GaitError.VERSION, f"gait format version {version}, this firmware reads {VERSION}")
    if total != len(data):
        _refuse(GaitError.LENGTH, f"gait image is {min(len(data), 0xFFFFFFFF)} bytes but its "
                f"header says {total} (truncated or padded)")
    crc_off = total - 4
    crc = zlib.crc32(data[:crc_off])
    (stored,) = struct.unpack_from("<I", data, crc_off)
    if crc != stored:
        _refuse(GaitError.CRC, f"gait image CRC-32 mismatch: computed 0x{crc:08X}, stored "
                f"0x{stored:08X} (the image is corrupted)")
    if not 1 <= nj <= MAX_JOINTS:
        _refuse(GaitError.LIMITS, f"gait image has {nj} joints, this firmware takes 1 to {MAX_JOINTS}")
    if n_terms > MAX_TERMINALS:
        _refuse(GaitError.LIMITS, f"gait image reads {n_terms} sensor terminals, this firmware "
                f"takes at most {MAX_TERMINALS}")

    def layout(section: int, off: int, size: int):
        _refuse(GaitError.LAYOUT, f"gait image layout: the {SECTION_NAMES[section]} section "
                f"(offset {off}, {size} bytes) does not fit: sections must be 4-aligned, in order, "
                "inside the image, and the name non-empty")

    if header_bytes < HEADER_BYTES or header_bytes % 4 or header_bytes > crc_off:
        layout(0, 0, header_bytes)
    n = 2 * nj
    sizes = (name_bytes, nj, 4 * (2 * n + n * n + 2), 12 * nj, 4 * N_CONSTS, 2 * n)
    end = header_bytes
    for s, (off, size) in enumerate(zip(offsets, sizes)):
        if size == 0 or off % 4 or off < end or off + size > crc_off:
            layout(1 + s, off, size)
        end = off + size
    code_bytes = sum(struct.unpack_from(f"<{n}H", data, offsets[5]))
    if end + code_bytes > crc_off:
        layout(7, end, code_bytes)
    real_hash = zlib.crc32(data[offsets[0]:offsets[0] + name_bytes])
    if real_hash != name_hash:
        _refuse(GaitError.NAME, f"gait image body name hashes to 0x{real_hash:08X} but the header "
                f"says 0x{name_hash:08X}")
    ids = data[offsets[1]:offsets[1] + nj]
    for j, sid in enumerate(ids):
        if sid > MAX_SERVO_ID or sid in ids[:j]:
            _refuse(GaitError.SERVO_ID, f"gait image joint {j}: servo ID {sid} is above 252 or "
                    "already used by another joint")
    for section in (3, 4, 5):
        values = struct.unpack_from(f"<{sizes[section - 1] // 4}i", data, offsets[section - 1])
        if INT32_MIN in values:
            _refuse(GaitError.Q16, f"gait image {SECTION_NAMES[section]} section: value "
                    f"{values.index(INT32_MIN)} is INT32_MIN, outside the Q16.16 range")
    return {"n_joints": nj, "n_terminals": n_terms, "name_bytes": name_bytes, "step_us": step_us,
            "off": offsets}


def check_image_bytes(data: bytes, source: str):
    """The GaitImage of `data` after every check of nv_gait_load; InputError naming `source` and
    the reason when it is refused."""
    try:
        image = GaitImage.from_bytes(data)
        image.verify()
    except GaitImageError as exc:
        raise InputError(f"{source}: gait image refused ({exc.code.name}): {exc.text}. Rebuild it "
                       "with nervo compile RUN_DIR --body BODY --out FILE") from None
    return image


def read_checked_image(path) -> tuple[bytes, object]:
    """The bytes of a gait image file and its GaitImage, checked; InputError if missing or bad."""

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such gait image file (build one with nervo evolve, or nervo "
                       "compile RUN_DIR --body BODY --out FILE)")
    data = p.read_bytes()
    return data, check_image_bytes(data, str(p))
