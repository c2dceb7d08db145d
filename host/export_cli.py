"""`nervo export GAIT --header gait.h`: a gait image as a C header, to bake into a firmware build.

The header holds the image bytes, unchanged, as a `static const uint8_t` array, its length and
its CRC-32 (the image's own last four bytes, docs/gait_image.md), so a firmware without storage
(or a benchmark image) can call `nv_gait_load(NAME, NAME_LEN, ...)` on it. The image is checked
first with every check of nv_gait_load (GaitImage.from_bytes, then GaitImage.verify through the
C core), so a header is only ever written for a gait the firmware will accept.
"""
from __future__ import annotations

import re
import struct
from pathlib import Path
from nervo.host.errors import InputError

DEFAULT_SYMBOL = "nv_baked_gait"
_BYTES_PER_LINE = 12


def check_image_bytes(data: bytes, source: str):
    """The GaitImage of `data` after every check of nv_gait_load; InputError naming `source` and
    the reason when it is refused."""
    from nervo.host.gait_image import GaitImage, GaitImageError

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


def export_header(gait_path, header_path, *, symbol: str = DEFAULT_SYMBOL) -> dict:
    """Check the gait file, write the header; returns what was written."""
    data, image = read_checked_image(gait_path)
    text = header_text(data, symbol=symbol, source=Path(gait_path).name,
                       body_name=image.body_name, n_joints=image.n_joints,
                       n_terminals=image.n_terminals, step_us=image.step_us)
    from nervo.host.atomic import write_atomic

    write_atomic(header_path, text)
    return {"gait": str(gait_path), "header": str(header_path), "symbol": symbol,
            "bytes": len(data), "crc32": f"0x{struct.unpack_from('<I', data, len(data) - 4)[0]:08X}",
            "body": image.body_name}


def cmd_export(args) -> int:
    import json


    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", args.symbol):
        raise InputError(f"--symbol {args.symbol!r} is not a C identifier (letters, digits, _; "
                       "not starting with a digit)")
    out = Path(args.header)
    if not out.parent.is_dir():
        raise InputError(f"{out.parent}: no such directory for --header; create it first")
    rep = export_header(args.gait, out, symbol=args.symbol)
    if args.json:
        print(json.dumps(rep))
    else:
        print(f"wrote {rep['header']}: {rep['symbol']}[{rep['bytes']}] for body "
              f"{rep['body']!r}, CRC-32 {rep['crc32']}")
    return 0


def add_parser(subparsers) -> None:
    from nervo.host.cli_args import output_file

    p = subparsers.add_parser(
        "export", help="write a gait image as a C header to bake into a firmware build",
        description="Check a gait image (every check the firmware makes) and write it as a C "
                    "header: a const uint8_t array, its length and its CRC-32.")
    p.add_argument("gait", metavar="GAIT", help="gait image file")
    p.add_argument("--header", required=True, metavar="FILE", type=output_file,
                   help="C header to write")
    p.add_argument("--symbol", default=DEFAULT_SYMBOL,
                   help=f"name of the array (default {DEFAULT_SYMBOL}; also NAME_LEN, NAME_CRC32)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_export)
