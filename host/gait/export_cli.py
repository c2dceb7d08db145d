"""`nervo export GAIT --header gait.h`: a gait image as a C header, to bake into a firmware build.

The header holds the image bytes, unchanged, as a `static const uint8_t` array, its length and
its CRC-32 (the image's own last four bytes, docs/gait_image.md), so a firmware without storage
(or a benchmark image) can call `nv_gait_load(NAME, NAME_LEN, ...)` on it. The image is checked
first with every check of nv_gait_load (host/gait/gait_image.py read_checked_image), so a header
(host/gait/gait_header.py) is only ever written for a gait the firmware will accept.
"""
from __future__ import annotations

import json
import re
import struct
from pathlib import Path

from nervo.host.atomic import write_atomic
from nervo.host.cli_args import output_file
from nervo.host.errors import InputError
from nervo.host.gait.gait_header import DEFAULT_SYMBOL, header_text
from nervo.host.gait.gait_image import read_checked_image


def export_header(gait_path, header_path, *, symbol: str = DEFAULT_SYMBOL) -> dict:
    """Check the gait file, write the header; returns what was written."""
    data, image = read_checked_image(gait_path)
    text = header_text(data, symbol=symbol, source=Path(gait_path).name,
                       body_name=image.body_name, n_joints=image.n_joints,
                       n_terminals=image.n_terminals, step_us=image.step_us)
    write_atomic(header_path, text)
    return {"gait": str(gait_path), "header": str(header_path), "symbol": symbol,
            "bytes": len(data), "crc32": f"0x{struct.unpack_from('<I', data, len(data) - 4)[0]:08X}",
            "body": image.body_name}


def cmd_export(args) -> int:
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
