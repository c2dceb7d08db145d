"""`nervo bench firmware`: the instruction-counting method on a known loop, and the report's
fields. Never asserts on speed."""
import json
import shutil

import pytest

from nervo.host.gait import bench_firmware as bf
from nervo.host.gait.bench_gait import bench_gait
from nervo.cli import main

needs_arm = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                               reason="arm-none-eabi-gcc not installed")
needs_qemu = pytest.mark.skipif(shutil.which("qemu-system-arm") is None,
                                reason="qemu-system-arm not installed")

FIELDS = ("target", "instructions_per_tick", "board_clock_hz", "rate_hz",
          "budget_instructions_per_tick", "fraction_of_budget")


def _fields(k2_counts, full=1000, empty=10, ticks=10):
    return {"ticks": ticks, "full_counts": full, "empty_counts": empty, "loop_k1": 1000,
            "loop_k1_counts": 50, "loop_k2": 101000, "loop_k2_counts": k2_counts}


def test_counts_become_instructions_and_a_wrong_scale_fails_the_check():
    good = bf.instructions(_fields(5050))
    assert good["known_loop"]["ok"] and good["known_loop"]["expected_instructions"] == 200000
    assert good["instructions_per_tick"] == (1000 - 10) * 40 / 10
    # the scale QEMU gives without -icount shift=0 (e.g. shift=1: 2 ns per instruction)
    assert not bf.instructions(_fields(10100))["known_loop"]["ok"]


def test_budget_is_clock_over_rate():
    b = bf.budget(24000.0, 48e6, 200.0)
    assert b["budget_instructions_per_tick"] == 240000 and b["fraction_of_budget"] == 0.1
    assert bf.budget(None, 48e6, 200.0)["fraction_of_budget"] is None


@needs_arm
@needs_qemu
def test_known_loop_is_counted_exactly_under_icount(tmp_path):
    """The method itself: QEMU -icount shift=0 with the MPS2 timer counts the 2-instruction loop
    exactly, and at shift=1 (2 ns per instruction) the check would catch the wrong scale."""
    data, info = bf.bench_gait_bytes(None, 3, 1, 5000)
    from nervo.host.gait.gait_header import header_text

    header = tmp_path / "bench_gait.h"
    header.write_text(header_text(data))
    elf = bf.build_image("cortex-m4", header, tmp_path / "b.elf", ticks=5)
    m = bf.instructions(bf.run_qemu(elf, icount_shift=0))
    kl = m["known_loop"]
    assert kl["ok"] and abs(kl["measured_instructions"] - kl["expected_instructions"]) <= 40
    assert m["instructions_per_tick"] > 0
    assert not bf.instructions(bf.run_qemu(elf, icount_shift=1))["known_loop"]["ok"]


@needs_arm
@needs_qemu
def test_bench_json_has_the_fields(tmp_path, capsys):
    assert main(["bench", "firmware", "--target", "cortex-m4", "--height", "4", "--ticks", "20",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    for k in FIELDS:
        assert k in rep
    assert rep["target"] == "cortex-m4" and rep["measured"] is True
    assert rep["board_clock_hz"] == 48_000_000 and rep["rate_hz"] == 200.0
    assert rep["budget_instructions_per_tick"] == 240000
    assert rep["fraction_of_budget"] == pytest.approx(rep["instructions_per_tick"] / 240000, abs=1e-4)
    assert rep["method"]["known_loop"]["ok"]
    assert rep["gait"]["joints"] == 8 and rep["gait"]["neurons"] == 16
    assert set(rep["budgets"]) >= {"openrb150", "teensy41", "esp32"}


@needs_arm
@needs_qemu
def test_cortex_m0plus_is_measured_on_the_microbit_bit_exact_with_the_m4(tmp_path, capsys):
    """ARMv6-M (QEMU's microbit) runs the same ticks as ARMv7E-M to the same state: the split
    products of nv_fixed.h are bit-exact in the whole controller, not only in test_fixed.c."""
    gait = tmp_path / "g.nvg"
    image, _ = bench_gait(height=3, seed=2)
    image.save(gait)
    reps = {}
    for target in ("cortex-m0plus", "cortex-m4"):
        assert main(["bench", "firmware", "--target", target, "--gait", str(gait), "--ticks", "20",
                     "--json"]) == 0
        reps[target] = json.loads(capsys.readouterr().out)
    m0 = reps["cortex-m0plus"]
    assert m0["measured"] is True and m0["machine"] == "microbit"
    assert m0["method"]["known_loop"]["ok"] and m0["method"]["instructions_per_count"] == 62.5
    assert m0["instructions_per_tick"] > 0 and m0["gait"]["image_bytes"] == gait.stat().st_size
    assert m0["state_crc"] == reps["cortex-m4"]["state_crc"]


@needs_arm
def test_cortex_m7_is_built_and_sized_only(tmp_path, capsys):
    gait = tmp_path / "g.nvg"
    image, _ = bench_gait(height=3, seed=2)
    image.save(gait)
    assert main(["bench", "firmware", "--target", "cortex-m7", "--gait", str(gait), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["measured"] is False and rep["instructions_per_tick"] is None
    assert rep["image_size"]["text"] > 0


def test_counts_at_16_mhz_are_62_5_instructions():
    f = {"ticks": 10, "full_counts": 1010, "empty_counts": 10, "loop_k1": 1000,
         "loop_k1_counts": 0, "loop_k2": 101000, "loop_k2_counts": 3200}
    m = bf.instructions(f, timer_hz=16_000_000)
    assert m["known_loop"]["ok"] and m["instructions_per_tick"] == 1000 * 62.5 / 10


def test_a_corrupt_gait_is_refused_before_building(tmp_path, capsys):
    bad = tmp_path / "bad.nvg"
    bad.write_bytes(b"NVGI" + bytes(80))
    assert main(["bench", "firmware", "--gait", str(bad), "--json"]) == 1
    assert "refused" in capsys.readouterr().err
