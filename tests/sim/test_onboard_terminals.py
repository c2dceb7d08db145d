"""sim/world/onboard_terminals.py: quantization, latency, and equality with the firmware's
conversion.

The firmware's side is the real C code: firmware/app/nv_servo_map.c compiled here into a small
shared library (it needs only nv_link.h's inline byte readers and libc) and called through
ctypes, with present blocks built byte for byte as the servos send them; and the same file as
compiled into nervo._nvcore (servo_load_to_q16, firmware/bindings/python/bind_dxl.c).
"""
import ctypes
import math
import shutil
import subprocess
from pathlib import Path

import mujoco
import numpy as np
import pytest

from nervo.host.bodies.servo_manifest import SERVO_REGISTERS
from nervo.sim.world.onboard_terminals import BusDelay, OnboardTerminals, ServoRegisterValues
from nervo.sim.world.servo_body import load_servo_body

ROOT = Path(__file__).resolve().parents[2]


class Joint(ctypes.Structure):
    """nv_servo_joint_t (firmware/app/nv_servo_map.h)."""
    _fields_ = [("servo_id", ctypes.c_uint8), ("direction", ctypes.c_int8),
                ("proto", ctypes.c_uint8), ("baud_code", ctypes.c_uint8),
                ("model", ctypes.c_uint16), ("zero_ticks", ctypes.c_int16),
                ("min_ticks", ctypes.c_int16), ("max_ticks", ctypes.c_int16)]


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler to build firmware/app/nv_servo_map.c")
    so = tmp_path_factory.mktemp("fw") / "servo_map.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O1", "-std=c11", "-Wall", "-Werror",
                    f"-I{ROOT / 'firmware/core'}", f"-I{ROOT / 'firmware/hal'}",
                    str(ROOT / "firmware/app/nv_servo_map.c"), "-o", str(so)], check=True)
    lib = ctypes.CDLL(str(so))
    lib.nv_servo_ticks_to_rad.restype = ctypes.c_int32
    lib.nv_servo_ticks_to_rad.argtypes = [ctypes.POINTER(Joint), ctypes.c_int32]
    lib.nv_servo_velocity_to_rad_s.restype = ctypes.c_int32
    lib.nv_servo_velocity_to_rad_s.argtypes = [ctypes.POINTER(Joint), ctypes.c_int32]
    lib.nv_servo_rad_to_ticks.restype = ctypes.c_int32
    lib.nv_servo_rad_to_ticks.argtypes = [ctypes.POINTER(Joint), ctypes.c_int32]
    lib.nv_servo_load_to_nm.restype = ctypes.c_int32
    lib.nv_servo_load_to_nm.argtypes = [ctypes.POINTER(Joint), ctypes.c_int32]
    lib.nv_imu_deg16_to_q16.restype = ctypes.c_int32
    lib.nv_imu_deg16_to_q16.argtypes = [ctypes.c_int32]
    lib.nv_servo_decode_present.restype = None
    lib.nv_servo_decode_present.argtypes = [
        ctypes.POINTER(Joint), ctypes.c_char_p, ctypes.POINTER(ctypes.c_int32),
        ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_int16)]
    return lib


def _present_block(reg, ticks: int, vel: int, load: int) -> bytes:
    """The present block as on the wire: X 126..135 (load 2, velocity 4, position 4);
    AX 36..41 (position 2, speed 2, load 2), little-endian (e-manual control tables)."""
    if reg.protocol == 2:
        return (load & 0xFFFF).to_bytes(2, "little") + (vel & 0xFFFFFFFF).to_bytes(4, "little") \
            + (ticks & 0xFFFFFFFF).to_bytes(4, "little")
    return (ticks & 0xFFFF).to_bytes(2, "little") + (vel & 0xFFFF).to_bytes(2, "little") \
        + (load & 0xFFFF).to_bytes(2, "little")


def _firmware_terminals(fw, servos, regs: ServoRegisterValues) -> np.ndarray:
    """nv_app_loop.c control_tick's terminals: angles 0..J-1, velocities J..2J-1, then loads
    2J..3J-1."""
    n, j = regs.position.shape
    out = np.zeros((n, 3 * j), dtype=np.int32)
    for k, s in enumerate(servos):
        reg = SERVO_REGISTERS[s.model]
        cj = Joint(s.servo_id, s.direction, s.protocol, 3, reg.number, s.zero_ticks,
                   s.min_ticks, s.max_ticks)
        for i in range(n):
            block = _present_block(reg, int(regs.position[i, k]), int(regs.velocity[i, k]),
                                   int(regs.load[i, k]))
            t, v, ld = ctypes.c_int32(), ctypes.c_int32(), ctypes.c_int16()
            fw.nv_servo_decode_present(ctypes.byref(cj), block, ctypes.byref(t), ctypes.byref(v),
                                       ctypes.byref(ld))
            out[i, k] = fw.nv_servo_ticks_to_rad(ctypes.byref(cj), t.value)
            out[i, j + k] = fw.nv_servo_velocity_to_rad_s(ctypes.byref(cj), v.value)
            out[i, 2 * j + k] = fw.nv_servo_load_to_nm(ctypes.byref(cj), ld.value)
    return out


def _random_states(body, n, rng):
    """Sensordata of n random poses and velocities across the joint ranges, forwarded."""
    m = body.model
    d = mujoco.MjData(m)
    lo = np.array(body.manifest.joint_lo_rad)
    hi = np.array(body.manifest.joint_hi_rad)
    rows = []
    for _ in range(n):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.qpos[body.joint_qpos_adr] = rng.uniform(lo, hi)
        d.qvel[body.joint_dof_adr] = rng.uniform(-12.0, 12.0, size=len(lo))
        d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_forward(m, d)
        rows.append(d.sensordata.copy())
    return np.array(rows)


@pytest.mark.parametrize("name", ["quadruped_xl330", "biped_xl330:ax12a"])
def test_terminals_equal_the_firmwares_conversion_bit_for_bit(fw, name):
    body = load_servo_body(name)
    t = OnboardTerminals(body)
    regs = t.registers(_random_states(body, 40, np.random.default_rng(1)))
    ours = t.q16(regs)
    j = body.manifest.n_joints
    theirs = _firmware_terminals(fw, body.manifest.servos, regs)
    assert t.load    # both bodies declare the loads: terminals 2J..3J-1 are compared too
    np.testing.assert_array_equal(ours[:, :3 * j], theirs)
    assert np.any(theirs[:, 2 * j:] != 0)
    # mirrored servos (direction -1) are among them, so the sign handling is exercised
    assert -1 in [s.direction for s in body.manifest.servos]


def test_imu_terminals_equal_the_firmwares_conversion_bit_for_bit(fw):
    """The IMU's 4 terminals (pitch, roll, pitch rate, roll rate after the velocities, or the
    loads) against nv_imu_deg16_to_q16 (firmware/app/nv_servo_map.c, which nv_app_loop.c's
    tick applies to hal_imu_read's values): every value of the BNO055's 16-bit registers, and
    the registers of random biped_xl330 states, whose IMU is on the torso."""
    from nervo.sim.world.onboard_terminals import DEG16_Q32

    body = load_servo_body("biped_xl330")
    t = OnboardTerminals(body)
    j = body.manifest.n_joints
    assert t.has_imu and t.load
    assert DEG16_Q32 == 4685083   # NV_IMU_DEG16_Q32 in nv_servo_map.h
    raw = np.arange(-32768, 32768, dtype=np.int64)
    zero = np.zeros((raw.size, j), dtype=np.int64)
    imu = np.stack([raw, raw[::-1], np.roll(raw, 7), np.roll(raw, -1000)], axis=1)
    ours = t.q16(ServoRegisterValues(zero + 2048, zero, zero, imu))[:, 3 * j:]
    theirs = np.array([fw.nv_imu_deg16_to_q16(int(v)) for v in raw], dtype=np.int32)
    np.testing.assert_array_equal(ours[:, 0], theirs)
    np.testing.assert_array_equal(ours[:, 1], theirs[::-1])
    np.testing.assert_array_equal(ours[:, 3], np.roll(theirs, -1000))
    # from the simulation: the torso's tilt and rates as the evaluator reads them
    m = body.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(4)
    rows = []
    for _ in range(40):
        # the biped's free joint: a random tilt (up to ~40 degrees) and body rates
        mujoco.mj_resetDataKeyframe(m, d, 0)
        axis = rng.normal(size=3)
        half = rng.uniform(0, 0.35)
        d.qpos[3:7] = [math.cos(half), *(math.sin(half) * axis / np.linalg.norm(axis))]
        d.qvel[3:6] = rng.uniform(-6.0, 6.0, size=3)
        mujoco.mj_forward(m, d)
        rows.append(d.sensordata.copy())
    regs = t.registers(np.array(rows))
    ours = t.q16(regs)
    theirs = np.array([[fw.nv_imu_deg16_to_q16(int(v)) for v in row] for row in regs.imu],
                      dtype=np.int32)
    np.testing.assert_array_equal(ours[:, 3 * j:3 * j + 4], theirs)
    assert np.all(regs.imu != 0, axis=0).all() and np.abs(regs.imu[:, :2]).max() > 16 * 20
    # one LSB is 1/16 degree
    assert fw.nv_imu_deg16_to_q16(16 * 90) / 65536 == pytest.approx(math.pi / 2, abs=1e-4)


def test_every_tick_of_the_range_converts_as_the_firmware_does(fw):
    body = load_servo_body("quadruped_xl330")
    t = OnboardTerminals(body)
    j = body.manifest.n_joints
    ticks = np.arange(0, 4096, dtype=np.int64)
    pos = np.repeat(ticks[:, None], j, axis=1)
    vel = np.repeat(np.arange(-2048, 2048, dtype=np.int64)[:, None], j, axis=1)
    regs = ServoRegisterValues(pos, vel, np.zeros_like(pos), None)
    ours = t.q16(regs)
    sub = ServoRegisterValues(pos[::37], vel[::37], np.zeros_like(pos[::37]), None)
    np.testing.assert_array_equal(ours[::37, :2 * j], _firmware_terminals(
        fw, body.manifest.servos, sub)[:, :2 * j])


@pytest.mark.parametrize("name,model", [("quadruped_xl330", "XL330-M288"),
                                        ("quadruped_xl330:xl430", "XL430-W250"),
                                        ("quadruped_xl330:ax12a", "AX-12A")])
def test_load_terminals_equal_the_firmwares_for_random_register_values(name, model):
    """Terminals 2J..3J-1 (the loads) against the firmware's nv_servo_load_to_nm as built into
    nervo._nvcore, for random Present Current/Load values over the whole 16-bit register (AX:
    bit 10 the clockwise sign, bits 11-15 ignored by both), on mirrored servos too."""
    from nervo import _nvcore

    body = load_servo_body(name)
    t = OnboardTerminals(body)
    j = body.manifest.n_joints
    reg = SERVO_REGISTERS[model]
    assert t.load and {s.model for s in body.manifest.servos} == {model}
    rng = np.random.default_rng(5)
    n = 300
    if reg.load_sign_bit10:
        raw = rng.integers(0, 0x10000, size=(n, j))
        raw[:20] = rng.integers(0, 0x800, size=(20, j))          # what an AX-12A sends
    else:
        raw = rng.integers(-32768, 32768, size=(n, j))
        raw[:20] = rng.integers(-1750, 1751, size=(20, j))       # within the stall current
    raw[20, :] = 0x400 if reg.load_sign_bit10 else -32768
    zero = np.zeros((n, j), dtype=np.int64)
    ours = t.q16(ServoRegisterValues(zero + reg.center_ticks, zero, raw.astype(np.int64), None))
    theirs = np.array([[_nvcore.servo_load_to_q16(reg.number, int(raw[i, k]),
                                                  body.manifest.servos[k].direction)
                        for k in range(j)] for i in range(n)], dtype=np.int32)
    np.testing.assert_array_equal(ours[:, 2 * j:3 * j], theirs)
    assert -1 in t.direction and len(np.unique(theirs)) > n
    # the unit: the stall torque over the register's count at the stall (datasheet)
    full = {"XL330-M288": 1470, "XL430-W250": 1000, "AX-12A": 1023}[model]
    stall = {"XL330-M288": 0.52, "XL430-W250": 1.4, "AX-12A": 1.5}[model]
    assert _nvcore.servo_load_to_q16(reg.number, full) / 65536 == pytest.approx(stall, abs=2e-5)
    with pytest.raises(ValueError, match="model number"):
        _nvcore.servo_load_to_q16(4242, 1)


def test_position_is_quantized_to_the_servos_ticks():
    body = load_servo_body("quadruped_xl330")
    t = OnboardTerminals(body)
    sd = _random_states(body, 20, np.random.default_rng(2))
    regs = t.registers(sd)
    q = sd[:, t._q]
    val = t.values(regs)[:, :body.manifest.n_joints]
    step = 2 * math.pi / 4096
    err = np.abs(val - q)
    # rounding to the nearest tick: within half a tick (plus Q16's half LSB), never exact in
    # general, and the reported angles sit on the 4096-a-turn grid
    assert err.max() <= step / 2 + 1.0 / 65536
    assert err.max() > step / 10
    grid = (val - 0.0) / step
    assert np.all(np.abs(grid - np.rint(grid)) < 0.01)
    # velocity: 0.229 rpm units
    unit = 0.229 * 2 * math.pi / 60
    v = t.values(regs)[:, body.manifest.n_joints:2 * body.manifest.n_joints]
    assert np.abs(v - sd[:, t._qd]).max() <= unit / 2 + 2e-4


def test_ax12a_reports_1024_ticks_over_300_degrees_and_sign_in_bit_10():
    body = load_servo_body("quadruped_xl330:ax12a")
    t = OnboardTerminals(body)
    sd = _random_states(body, 20, np.random.default_rng(3))
    regs = t.registers(sd)
    assert regs.position.max() <= 1023
    neg = sd[:, t._qd] * t.direction < -0.05
    assert np.all(regs.velocity[neg] & 0x400)          # clockwise: bit 10 set
    assert np.all((regs.velocity[~neg & (sd[:, t._qd] * t.direction > 0.05)] & 0x400) == 0)
    step = math.radians(300) / 1024
    val = t.values(regs)[:, :body.manifest.n_joints]
    assert np.abs(val - sd[:, t._q]).max() <= step / 2 + 1.0 / 65536


def test_load_follows_the_servo_torque_and_imu_reads_pitch():
    body = load_servo_body("biped_xl330")
    t = OnboardTerminals(body)
    m, d = body.model, body.make_data()
    j = body.manifest.n_joints
    # a goal 0.2 rad above hip_l's start: the servo pushes positive, so load > 0 on a +1 servo
    d.ctrl[0] += 0.2
    mujoco.mj_forward(m, d)
    regs = t.registers(d.sensordata)
    tau = d.actuator_force[0]
    assert tau > 0.1
    load_nm = t.values(regs)[0, 2 * j]
    assert load_nm == pytest.approx(tau, abs=0.52 / 1470 + 1e-4)
    # the mirrored right hip (direction -1) reports the same push with the opposite sign
    d.ctrl[:] = body.manifest.start_joints_rad
    d.ctrl[3] += 0.2
    mujoco.mj_forward(m, d)
    regs = t.registers(d.sensordata)
    assert regs.load[0, 3] < 0
    assert t.values(regs)[0, 2 * j + 3] == pytest.approx(d.actuator_force[3], abs=1e-3)
    # IMU: pitch the torso by 0.3 rad about y, roll by 0
    d.qpos[3:7] = [math.cos(0.15), 0.0, math.sin(0.15), 0.0]
    mujoco.mj_forward(m, d)
    v = t.values(t.registers(d.sensordata))[0]
    names = list(t.names)
    assert v[names.index("imu.pitch")] == pytest.approx(0.3, abs=math.radians(1 / 16))
    assert v[names.index("imu.roll")] == pytest.approx(0.0, abs=math.radians(1 / 16))
    assert len(names) == 3 * j + 4


def _ramp_regs(t, n, k):
    """Register sets whose positions all equal k (a tick counter), for n simulations."""
    j = t.n_joints
    pos = np.full((n, j), k, dtype=np.int64)
    return ServoRegisterValues(pos, pos.copy(), pos.copy(), None)


def test_bus_delay_returns_readings_as_old_as_each_simulations_latency():
    body = load_servo_body("quadruped_xl330")
    t = OnboardTerminals(body)
    lat = np.array([0, 1, 2, 1, 2])
    delay = BusDelay(t, lat)
    delay.reset(_ramp_regs(t, 5, 0))
    for k in range(1, 8):
        seen = delay.push(_ramp_regs(t, 5, k)).position[:, 0]
        np.testing.assert_array_equal(seen, np.maximum(k - lat, 0))
    with pytest.raises(ValueError, match="latency_ticks"):
        BusDelay(t, [4])


def test_a_moving_joint_is_seen_late_by_the_manifests_latency():
    """Closed loop on one simulation: the board's reading lags the servo by L ticks."""
    body = load_servo_body("quadruped_xl330")
    t = OnboardTerminals(body)
    m, d = body.model, body.make_data()
    latency = body.manifest.board.bus_latency_ticks
    assert latency in (1, 2)
    delay = BusDelay(t, [latency])
    truth, seen, rows, manual = [], [], [d.sensordata.copy()], []
    delay.reset(t.registers(d.sensordata))
    for tick in range(30):
        d.ctrl[0] = 0.5 + 0.4 * math.sin(tick * 0.3)
        for _ in range(body.physics_steps_per_tick):
            mujoco.mj_step(m, d)
        rows.append(d.sensordata.copy())
        regs = t.registers(d.sensordata)
        truth.append(regs.position[0, 0])
        late = delay.push(regs)
        seen.append(late.position[0, 0])
        manual.append(t.q16(late))
    np.testing.assert_array_equal(seen[latency:], truth[:-latency])
    assert truth[latency:] != truth[:-latency]
    # the one-call form (BusDelay.q16 on sensordata) gives the same terminals
    one = BusDelay(t, [latency])
    one.reset(t.registers(rows[0]))
    for row, want in zip(rows[1:], manual):
        np.testing.assert_array_equal(one.q16(row), want)


@pytest.mark.parametrize("name", ["quadruped_xl330", "quadruped_xl330:ax12a"])
def test_goal_ticks_equal_the_firmwares_rad_to_ticks_and_clamp(fw, name):
    body = load_servo_body(name)
    t = OnboardTerminals(body)
    rng = np.random.default_rng(4)
    j = body.manifest.n_joints
    # targets across and beyond the joint ranges, in Q16
    target = rng.integers(-3 * 65536, 3 * 65536, size=(60, j)).astype(np.int32)
    ours = t.goal_ticks(target)
    for k, s in enumerate(body.manifest.servos):
        reg = SERVO_REGISTERS[s.model]
        cj = Joint(s.servo_id, s.direction, s.protocol, 3, reg.number, s.zero_ticks,
                   s.min_ticks, s.max_ticks)
        for i in range(target.shape[0]):
            raw = fw.nv_servo_rad_to_ticks(ctypes.byref(cj), int(target[i, k]))
            assert ours[i, k] == min(max(raw, s.min_ticks), s.max_ticks)
    # the servo then tracks that tick's angle: inside the tick limits' angles
    ctrl = t.goal_ctrl(ours)
    half_tick = 0.5 / t.ticks_per_rad
    assert np.all(ctrl >= np.array(body.manifest.joint_lo_rad) - 2 * half_tick - 1e-12)
    assert np.all(ctrl <= np.array(body.manifest.joint_hi_rad) + 2 * half_tick + 1e-12)
