"""`nervo export GAIT --header gait.h`: the header compiles, and nv_gait_load accepts the array."""
import shutil
import subprocess
from pathlib import Path

import pytest

from nervo.host.gait.bench_gait import bench_gait
from nervo.cli import main

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "firmware" / "core"

LOADER_C = r"""
#include <stdio.h>
#include <string.h>
#include "nv_gait.h"
#include "nv_crc.h"
#include "gait.h"

int main(void)
{
    static nv_ctrl_t ctrl;
    nv_gait_detail_t detail;
    nv_gait_err_t e = nv_gait_load_ex(nv_baked_gait, NV_BAKED_GAIT_LEN, NULL, &ctrl, &detail, NULL);
    char text[160];
    if (e != NV_GAIT_OK) {
        printf("refused %d %s\n", (int)e, nv_gait_describe(e, &detail, text, sizeof text));
        return 1;
    }
    uint32_t stored = (uint32_t)nv_baked_gait[NV_BAKED_GAIT_LEN - 4]
                    | (uint32_t)nv_baked_gait[NV_BAKED_GAIT_LEN - 3] << 8
                    | (uint32_t)nv_baked_gait[NV_BAKED_GAIT_LEN - 2] << 16
                    | (uint32_t)nv_baked_gait[NV_BAKED_GAIT_LEN - 1] << 24;
    printf("ok joints %u len %u crc_macro %s\n", (unsigned)ctrl.n_joints,
           (unsigned)NV_BAKED_GAIT_LEN, stored == NV_BAKED_GAIT_CRC32 ? "match" : "differs");
    return 0;
}
"""


@pytest.fixture(scope="module")
def gait_file(tmp_path_factory):
    image, _ = bench_gait(height=4, seed=3)
    p = tmp_path_factory.mktemp("gait") / "bench.nvg"
    image.save(p)
    return p, image


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not installed")
def test_exported_header_compiles_and_the_core_loads_it(gait_file, tmp_path, capsys):
    path, image = gait_file
    header = tmp_path / "gait.h"
    assert main(["export", str(path), "--header", str(header)]) == 0
    assert "wrote" in capsys.readouterr().out
    (tmp_path / "load.c").write_text(LOADER_C)
    exe = tmp_path / "load"
    srcs = [str(p) for p in sorted(CORE.glob("*.c"))]
    subprocess.run(["gcc", "-std=c11", "-Wall", "-Wextra", "-Werror", "-Wno-missing-field-initializers",
                    f"-I{CORE}", f"-I{ROOT / 'firmware' / 'hal'}", f"-I{tmp_path}",
                    "-o", str(exe), str(tmp_path / "load.c"), *srcs], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout
    assert out.stdout.split() == ["ok", "joints", str(image.n_joints), "len",
                                  str(len(path.read_bytes())), "crc_macro", "match"]


def test_header_holds_the_file_bytes_exactly(gait_file, tmp_path, capsys):
    path, _ = gait_file
    header = tmp_path / "g.h"
    assert main(["export", str(path), "--header", str(header), "--symbol", "walk", "--json"]) == 0
    text = header.read_text()
    body = text.split("walk[WALK_LEN] = {", 1)[1].split("};", 1)[0]
    data = bytes(int(tok.rstrip(","), 16) for tok in body.split())
    assert data == path.read_bytes()
    assert f"#define WALK_LEN {len(data)}u" in text


def test_a_corrupt_gait_is_refused_and_no_header_is_written(gait_file, tmp_path, capsys):
    path, _ = gait_file
    bad = bytearray(path.read_bytes())
    bad[70] ^= 0x01
    (tmp_path / "bad.nvg").write_bytes(bad)
    header = tmp_path / "bad.h"
    assert main(["export", str(tmp_path / "bad.nvg"), "--header", str(header)]) == 1
    err = capsys.readouterr().err
    assert "CRC" in err and "bad.nvg" in err
    assert not header.exists()


def test_a_bad_symbol_or_missing_file_is_a_user_error(gait_file, tmp_path, capsys):
    path, _ = gait_file
    assert main(["export", str(path), "--header", str(tmp_path / "x.h"), "--symbol", "9x"]) == 1
    assert "C identifier" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "none.nvg"), "--header", str(tmp_path / "x.h")]) == 1
    assert "no such gait image" in capsys.readouterr().err
