"""The gait image: Python writer/reader (nervo.host.gait.gait_image) against the C loader
(nervo._nvcore.gait_verify / gait_decode / CtrlBatch, i.e. firmware/core/nv_gait.c)."""
from __future__ import annotations

import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from nervo import _nvcore
from nervo.host import fixed
from nervo.host.gait.gait_image import GaitError, GaitImage, GaitImageError

DOC = Path(__file__).resolve().parents[2] / "docs" / "gait_image.md"

# Header field offsets (docs/gait_image.md)
OFF_VERSION, OFF_HEADER_BYTES, OFF_TOTAL, OFF_HASH = 4, 6, 8, 12
OFF_N_JOINTS, OFF_N_TERMS, OFF_NAME_BYTES, OFF_SECTIONS = 16, 17, 18, 24


def example_gait() -> GaitImage:
    """The example of docs/gait_image.md: one joint, the extensor fed t0 * c0, the flexor 0."""
    return GaitImage(
        body_name="pendulum", servo_ids=[1], n_terminals=2, step_us=10000,
        tau_s=[0.25, 0.25], T_s=[3.0, 3.0], w=[[0.0, 2.5], [2.5, 0.0]], b=2.5, u0=1.0,
        joint_lo_rad=[-0.5], joint_hi_rad=[0.5], joint_gain=[1.0],
        consts=[0.5, -1.0, 2.0, 0.125],
        programs=[bytes([0x01, 0x00, 0x02, 0x00, 0x12]), b""],
    )


def random_program(rng: np.random.Generator, n_terms: int, depth: int) -> bytes:
    """A valid post-order program over terminals, constants and literals."""
    def emit(d: int) -> bytes:
        if d == 0 or rng.integers(3) == 0:
            kind = rng.integers(3)
            if kind == 0 and n_terms > 0:
                return bytes([0x01, int(rng.integers(n_terms))])
            if kind == 1:
                return bytes([0x02, int(rng.integers(4))])
            return b"\x03" + struct.pack("<i", int(rng.integers(-(1 << 20), 1 << 20)))
        op = int(rng.choice([0x10, 0x11, 0x12, 0x13, 0x14]))
        if op >= 0x13:
            return emit(d - 1) + bytes([op])
        return emit(d - 1) + emit(d - 1) + bytes([op])
    return b"" if rng.integers(4) == 0 else emit(depth)


def random_gait(rng: np.random.Generator, n_joints: int | None = None,
                n_terms: int | None = None, body: str = "frog") -> GaitImage:
    """An oscillating-ish random controller inside every nv_ctrl_init rule."""
    nj = int(rng.integers(1, 7)) if n_joints is None else n_joints
    n = 2 * nj
    nt = int(rng.integers(0, 40)) if n_terms is None else n_terms
    w = rng.uniform(0.5, 3.0, size=(n, n))
    np.fill_diagonal(w, 0.0)
    lo = rng.uniform(-1.5, -0.1, size=nj)
    return GaitImage(
        body_name=body, servo_ids=list(rng.permutation(253)[:nj]), n_terminals=nt,
        step_us=int(rng.choice([1000, 2000, 10000])),
        tau_s=list(rng.uniform(0.05, 1.0, n)), T_s=list(rng.uniform(0.5, 12.0, n)),
        w=w.tolist(), b=float(rng.uniform(1.5, 4.0)), u0=float(rng.uniform(0.5, 2.0)),
        joint_lo_rad=list(lo), joint_hi_rad=list(lo + rng.uniform(0.2, 2.0, size=nj)),
        joint_gain=list(rng.uniform(0.2, 3.0, size=nj)),
        consts=list(rng.uniform(-2, 2, size=4)),
        programs=[random_program(rng, nt, int(rng.integers(0, 5))) for _ in range(n)],
    )


def with_crc(data: bytes | bytearray) -> bytes:
    """Re-seal an edited image, so the check after the CRC is the one exercised."""
    body = bytes(data[:-4])
    return body + struct.pack("<I", zlib.crc32(body))


def put(data: bytes, offset: int, fmt: str, value) -> bytearray:
    out = bytearray(data)
    struct.pack_into(fmt, out, offset, value)
    return out


def refused(data: bytes) -> tuple[int, str]:
    """Python's verdict on checks 1-10, as (code, text); (0, 'ok') if accepted."""
    try:
        GaitImage.from_bytes(data)
    except GaitImageError as e:
        return int(e.code), e.text
    return 0, "ok"


def assert_both_refuse(data: bytes, code: GaitError, text: str | None = None) -> None:
    c_code, c_text = _nvcore.gait_verify(data)
    p_code, p_text = refused(data)
    assert (c_code, p_code) == (code, code), (c_text, p_text)
    assert c_text == p_text
    if text is not None:
        assert c_text == text


# ---- round trips -------------------------------------------------------------------------

def test_round_trip_python_exact_and_c_reads_what_python_wrote():
    rng = np.random.default_rng(1)
    for _ in range(60):
        g = random_gait(rng)
        data = g.to_bytes()
        assert GaitImage.from_bytes(data) == g
        assert GaitImage.from_bytes(data).to_bytes() == data
        assert _nvcore.gait_verify(data) == (0, "ok")
        d = _nvcore.gait_decode(data)
        assert d["body_name"] == g.body_name and d["name_hash"] == g.body_hash
        assert list(d["servo_ids"]) == g.servo_ids
        assert (d["n_terminals"], d["step_us"]) == (g.n_terminals, g.step_us)
        q = lambda v: [int(x) for x in fixed.to_q16(np.asarray(v, dtype=float))]  # noqa: E731
        assert d["tau_s"] == q(g.tau_s) and d["T_s"] == q(g.T_s)
        assert d["w"] == [q(row) for row in g.w]
        assert (d["b"], d["u0"]) == (fixed.to_q16(g.b), fixed.to_q16(g.u0))
        assert d["joint_lo_rad"] == q(g.joint_lo_rad) and d["joint_hi_rad"] == q(g.joint_hi_rad)
        assert d["joint_gain"] == q(g.joint_gain) and d["consts"] == q(g.consts)
        assert d["programs"] == g.programs


def test_fields_snap_to_q16_grid():
    g = example_gait()
    g2 = GaitImage(**{**g.__dict__, "tau_s": [0.1, 0.3]})
    assert g2.tau_s == [fixed.from_q16(fixed.to_q16(0.1)), fixed.from_q16(fixed.to_q16(0.3))]
    assert GaitImage.from_bytes(g2.to_bytes()) == g2


def test_save_and_load(tmp_path):
    g = random_gait(np.random.default_rng(2))
    path = tmp_path / "frog.gait"
    g.save(path)
    assert GaitImage.load(path) == g


def _doc_hex() -> bytes:
    text = DOC.read_text()
    block = re.search(r"<!-- example-hex -->\s*```\n(.*?)```", text, re.S).group(1)
    # each line: "0000: 4E 56 ..." ; the offset column is dropped
    return bytes.fromhex("".join(line.split(":", 1)[1] for line in block.strip().splitlines()))


def test_documented_example_is_the_bytes_the_writer_produces():
    data = example_gait().to_bytes()
    assert _doc_hex() == data
    assert _nvcore.gait_verify(data) == (0, "ok")
    assert data[:4] == b"NVGI" and len(data) == struct.unpack_from("<I", data, OFF_TOTAL)[0]


# ---- refusals ----------------------------------------------------------------------------

def test_every_flipped_bit_is_refused():
    data = example_gait().to_bytes()
    for i in range(len(data)):
        for bit in range(8):
            bad = bytearray(data)
            bad[i] ^= 1 << bit
            bad = bytes(bad)
            c_code, c_text = _nvcore.gait_verify(bad)
            assert c_code != 0 and (c_code, c_text) == refused(bad)
            if i >= 12:  # past magic, version, header size and total length: only the CRC sees it
                assert c_code == GaitError.CRC, (i, bit, c_text)


def test_wrong_version_has_its_own_error():
    data = example_gait().to_bytes()
    for version in (0, 2, 0xFFFF):
        bad = with_crc(put(data, OFF_VERSION, "<H", version))
        assert_both_refuse(bad, GaitError.VERSION,
                           f"gait format version {version}, this firmware reads 1")


def test_bad_magic_and_every_truncation():
    data = example_gait().to_bytes()
    assert_both_refuse(b"NVGX" + data[4:], GaitError.MAGIC)
    for n in range(len(data)):
        cut = data[:n]
        want = GaitError.SHORT if n < 68 else GaitError.LENGTH
        assert_both_refuse(cut, want)
    assert_both_refuse(data + b"\0", GaitError.LENGTH,
                       f"gait image is {len(data) + 1} bytes but its header says {len(data)} "
                       "(truncated or padded)")
    assert_both_refuse(b"", GaitError.SHORT,
                       "gait image is 0 bytes, shorter than the smallest image (68 bytes)")


def test_structural_errors_after_the_crc_match_between_python_and_c():
    g = example_gait()
    data = g.to_bytes()
    sec = struct.unpack_from("<6I", data, OFF_SECTIONS)
    assert_both_refuse(with_crc(put(data, OFF_N_JOINTS, "<B", 0)), GaitError.LIMITS)
    assert_both_refuse(with_crc(put(data, OFF_N_JOINTS, "<B", 17)), GaitError.LIMITS,
                       "gait image has 17 joints, this firmware takes 1 to 16")
    assert_both_refuse(with_crc(put(data, OFF_N_TERMS, "<B", 129)), GaitError.LIMITS)
    assert_both_refuse(with_crc(put(data, OFF_HEADER_BYTES, "<H", 60)), GaitError.LAYOUT)
    assert_both_refuse(with_crc(put(data, OFF_NAME_BYTES, "<B", 0)), GaitError.LAYOUT)
    # cpg section moved 2 bytes: misaligned; moved onto servo_ids: out of order
    assert_both_refuse(with_crc(put(data, OFF_SECTIONS + 8, "<I", sec[2] + 2)), GaitError.LAYOUT)
    assert_both_refuse(with_crc(put(data, OFF_SECTIONS + 8, "<I", sec[1])), GaitError.LAYOUT)
    # a program length running past the CRC
    assert_both_refuse(with_crc(put(data, sec[5], "<H", 0xFFFF)), GaitError.LAYOUT)
    assert_both_refuse(with_crc(put(data, OFF_HASH, "<I", 1234)), GaitError.NAME)
    assert_both_refuse(with_crc(put(data, sec[1], "<B", 253)), GaitError.SERVO_ID,
                       "gait image joint 0: servo ID 253 is above 252 or already used by another joint")
    two = random_gait(np.random.default_rng(3), n_joints=2).to_bytes()
    sec2 = struct.unpack_from("<6I", two, OFF_SECTIONS)
    dup = put(two, sec2[1] + 1, "<B", two[sec2[1]])
    assert_both_refuse(with_crc(dup), GaitError.SERVO_ID)
    assert_both_refuse(with_crc(put(data, sec[4] + 8, "<i", -(1 << 31))), GaitError.Q16,
                       "gait image consts section: value 2 is INT32_MIN, outside the Q16.16 range")


def test_wrong_body_refused_field_by_field():
    g = example_gait()
    data = g.to_bytes()
    assert _nvcore.gait_verify(data, g) == (0, "ok")
    assert _nvcore.gait_verify(data, ("pendulum", [1], 2)) == (0, "ok")
    code, text = _nvcore.gait_verify(data, ("frog", [1], 2))
    assert code == GaitError.BODY and text.startswith("gait is for another body: body name hash")
    assert _nvcore.gait_verify(data, ("pendulum", [1, 2], 2)) == (
        GaitError.BODY, "gait is for another body: 1 joints, this body has 2")
    assert _nvcore.gait_verify(data, ("pendulum", [7], 2)) == (
        GaitError.BODY, "gait is for another body: joint 0 is servo ID 1, on this body servo ID 7")
    assert _nvcore.gait_verify(data, ("pendulum", [1], 3)) == (
        GaitError.BODY, "gait is for another body: 2 sensor terminals, this body has 3")
    with pytest.raises(ValueError) as info:
        _nvcore.CtrlBatch([data, data], expect_body=("frog", [1], 2))
    assert (info.value.index, info.value.code) == (0, GaitError.BODY)


def test_bad_parameters_refused_with_the_controller_reason():
    g = example_gait()
    g.tau_s = [0.0, 0.25]
    code, text = _nvcore.gait_verify(g.to_bytes())
    assert code == GaitError.PARAMS and text.startswith("gait parameters refused: every tau")
    g = example_gait()
    g.joint_lo_rad, g.joint_hi_rad = [0.5], [0.5]
    assert _nvcore.gait_verify(g.to_bytes())[0] == GaitError.PARAMS


def test_invalid_program_refused_with_its_neuron_index():
    rng = np.random.default_rng(4)
    g = random_gait(rng, n_joints=3, n_terms=5)
    g.programs[4] = bytes([0x01, 0x05])  # terminal 5 of 5
    data = g.to_bytes()
    assert GaitImage.from_bytes(data) == g  # structurally fine: only the VM refuses it
    code, text = _nvcore.gait_verify(data)
    assert code == GaitError.PROGRAM
    assert text == ("program of neuron 4 refused: PUSH_TERM index not below the body's terminal "
                    "count (at byte 0)")
    with pytest.raises(GaitImageError) as info:
        g.verify()
    assert info.value.code == GaitError.PROGRAM and "neuron 4" in info.value.text
    good = random_gait(rng, n_joints=3, n_terms=5).to_bytes()
    with pytest.raises(ValueError) as info:
        _nvcore.CtrlBatch([good, good, data])
    assert (info.value.index, info.value.code) == (2, GaitError.PROGRAM)
    assert "gait image 2: program of neuron 4" in str(info.value)


def test_mutated_images_never_crash_and_python_agrees_with_c():
    """Random edits, re-sealed with a valid CRC so the deeper checks are reached."""
    rng = np.random.default_rng(5)
    base = [random_gait(rng).to_bytes() for _ in range(8)]
    deep = {GaitError.PARAMS, GaitError.PROGRAM}
    seen = set()
    for _ in range(3000):
        data = bytearray(base[int(rng.integers(len(base)))])
        for _ in range(int(rng.integers(1, 4))):
            at = int(rng.integers(len(data) - 4))
            if rng.integers(2):
                data[at] = int(rng.integers(256))
            else:
                data[at] ^= 1 << int(rng.integers(8))
        data = with_crc(data) if rng.integers(4) else bytes(data)
        c_code, c_text = _nvcore.gait_verify(data)
        p_code, p_text = refused(data)
        seen.add(c_code)
        if c_code in deep or c_code == 0:
            assert p_code == 0
        else:
            assert (p_code, p_text) == (c_code, c_text)
    assert {GaitError.CRC, GaitError.LAYOUT, GaitError.PROGRAM} <= seen


# ---- the batch ---------------------------------------------------------------------------

def test_batch_tick_equals_each_controller_alone_bit_exact():
    rng = np.random.default_rng(6)
    nj, nt, N = 3, 9, 12
    gaits = [random_gait(rng, n_joints=nj, n_terms=nt).to_bytes() for _ in range(N)]
    batch = _nvcore.CtrlBatch(gaits)
    alone = [_nvcore.CtrlBatch([g]) for g in gaits]
    assert (batch.n, batch.n_joints, batch.n_neurons, batch.n_terminals) == (N, nj, 2 * nj, nt)
    moved = np.zeros(N, dtype=bool)
    first = None
    for step in range(300):
        terms = rng.integers(-3 * fixed.ONE, 3 * fixed.ONE, size=(N, nt), dtype=np.int32)
        y = batch.tick(terms)
        assert y.shape == (N, nj) and y.dtype == np.int32
        for k in range(N):
            assert np.array_equal(alone[k].tick(terms[k:k + 1].copy())[0], y[k])
        assert np.array_equal(batch.feeds(), np.vstack([a.feeds() for a in alone]))
        assert np.array_equal(batch.unit_outputs(), np.vstack([a.unit_outputs() for a in alone]))
        first = y if first is None else first
        moved |= (y != first).any(axis=1)
    assert moved.all()  # every controller actually changes its targets
    batch.reset()
    for a in alone:
        a.reset()
    terms = np.zeros((N, nt), dtype=np.int32)
    assert np.array_equal(batch.tick(terms), np.vstack([a.tick(terms[:1]) for a in alone]))


def test_batch_targets_stay_in_the_joint_limits_and_match_the_controller_binding():
    g = example_gait()
    batch = _nvcore.CtrlBatch([g.to_bytes()], expect_body=g)
    if not hasattr(_nvcore, "Controller"):
        pytest.skip("nervo._nvcore.Controller (bind_cpg.c) not built")
    q = lambda v: [int(x) for x in fixed.to_q16(np.asarray(v, dtype=float))]  # noqa: E731
    ctl = _nvcore.Controller(g.step_us, q(g.tau_s), q(g.T_s), [q(r) for r in g.w],
                             fixed.to_q16(g.b), fixed.to_q16(g.u0), q(g.joint_lo_rad),
                             q(g.joint_hi_rad), q(g.joint_gain), q(g.consts),
                             [p or None for p in g.programs], g.n_terminals)
    lo, hi = fixed.to_q16(-0.5), fixed.to_q16(0.5)
    rng = np.random.default_rng(8)
    for _ in range(500):
        terms = rng.integers(-fixed.ONE, fixed.ONE, size=(1, 2), dtype=np.int32)
        y = batch.tick(terms)
        assert lo <= y[0, 0] <= hi
        assert list(ctl.tick(terms[0].tolist())) == y[0].tolist()


def test_batch_refuses_bad_input():
    rng = np.random.default_rng(9)
    a = random_gait(rng, n_joints=2, n_terms=3).to_bytes()
    b = random_gait(rng, n_joints=3, n_terms=3).to_bytes()
    with pytest.raises(ValueError):
        _nvcore.CtrlBatch([a, b])  # two shapes
    with pytest.raises(ValueError):
        _nvcore.CtrlBatch([])
    with pytest.raises(ValueError) as info:
        _nvcore.CtrlBatch([a, a[:-1]])
    assert (info.value.index, info.value.code) == (1, GaitError.LENGTH)
    batch = _nvcore.CtrlBatch([a, a])
    with pytest.raises(ValueError):
        batch.tick(np.zeros((2, 4), dtype=np.int32))
    with pytest.raises(TypeError):
        batch.tick(np.zeros((2, 3), dtype=np.float32))


def test_batch_tick_on_threads_and_with_an_active_mask_equals_the_plain_tick():
    rng = np.random.default_rng(11)
    nj, nt, N = 2, 5, 9
    gaits = [random_gait(rng, n_joints=nj, n_terms=nt).to_bytes() for _ in range(N)]
    plain, threaded, masked = (_nvcore.CtrlBatch(gaits) for _ in range(3))
    active = np.ones(N, dtype=bool)
    active[[1, 4]] = False
    frozen_before = masked.unit_outputs()[[1, 4]]
    for step in range(200):
        terms = rng.integers(-2 * fixed.ONE, 2 * fixed.ONE, size=(N, nt), dtype=np.int32)
        y = plain.tick(terms)
        assert np.array_equal(threaded.tick(terms, nthread=4), y)
        ym = masked.tick(terms, active=active)
        assert np.array_equal(ym[active], y[active])
    # the inactive controllers did not move, and report the targets of their unchanged state
    assert np.array_equal(masked.unit_outputs()[[1, 4]], frozen_before)
    assert not np.array_equal(plain.unit_outputs()[[1, 4]], frozen_before)
    with pytest.raises(ValueError, match="active"):
        masked.tick(terms, active=np.ones(N + 1, dtype=bool))
    with pytest.raises(ValueError, match="nthread"):
        masked.tick(terms, nthread=0)
