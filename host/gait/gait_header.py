"""A checked gait image as a C header, to bake into a firmware build (`nervo export`).

The header holds the image bytes, unchanged, as a `static const uint8_t` array, its length and
its CRC-32 (the image's own last four bytes, docs/gait_image.md), so a firmware without storage
(or a benchmark image) can call `nv_gait_load(NAME, NAME_LEN, ...)` on it.
"""
from __future__ import annotations

import re
import struct

DEFAULT_SYMBOL = "nv_baked_gait"
_BYTES_PER_LINE = 12


def header_text(data: bytes, *, symbol: str = DEFAULT_SYMBOL, source: str = "",
                body_name: str = "", n_joints: int = 0, n_terminals: int = 0,
                step_us: int = 0) -> str:
    """The C header for image bytes `data` (already checked)."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", symbol):
        raise ValueError(f"symbol {symbol!r} is not a C identifier")
    (crc_stored,) = struct.unpack_from("<I", data, len(data) - 4)
    guard = f"NV_GAIT_HEADER_{symbol.upper()}_H"
    upper = symbol.upper()
    lines = [
        f"/* {symbol}: a gait image baked into a firmware build, written by `nervo export`",
        f" * from {source or 'a gait image'}; do not edit, export it again instead.",
        f" * body \"{body_name}\", {n_joints} joints, {n_terminals} sensor terminals, "
        f"step {step_us} us.",
        f" * {len(data)} bytes; image CRC-32 0x{crc_stored:08X} (stored in its last 4 bytes, over",
        " * every byte before them, docs/gait_image.md).",
        f" * Load it with nv_gait_load({symbol}, {upper}_LEN, &expected_body, &ctrl). */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        "#include <stdint.h>",
        "",
        f"#define {upper}_LEN {len(data)}u",
        f"#define {upper}_CRC32 0x{crc_stored:08X}u",
        "",
        "/* 4-aligned like a storage slot, so the image is read the same way from both; C11 and",
        " * C++ (Arduino sketches) spell the alignment differently */",
        "#ifndef NV_GAIT_ALIGN4",
        "#ifdef __cplusplus",
        "#define NV_GAIT_ALIGN4 alignas(4)",
        "#else",
        "#define NV_GAIT_ALIGN4 _Alignas(4)",
        "#endif",
        "#endif",
        f"NV_GAIT_ALIGN4 static const uint8_t {symbol}[{upper}_LEN] = {{",
    ]
    for k in range(0, len(data), _BYTES_PER_LINE):
        row = data[k:k + _BYTES_PER_LINE]
        lines.append("    " + " ".join(f"0x{b:02X}," for b in row))
    lines += ["};", "", f"#endif /* {guard} */", ""]
    return "\n".join(lines)
