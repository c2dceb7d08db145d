#!/usr/bin/env python3
"""Write firmware/app/nv_dxl_models.h from host/servo/data/dxl_models.json (docs/servo_map.md "The
DYNAMIXEL table").

The header is committed, so the firmware builds without Python (PlatformIO, arduino-cli);
`make dxl-header` rewrites it after a change of the table, and `make dxl-header-check` (part of
`make test`) regenerates it into build/ and fails when the committed one differs.

  gen_dxl_header.py --out firmware/app/nv_dxl_models.h
  gen_dxl_header.py --out build/dxl/nv_dxl_models.h --check firmware/app/nv_dxl_models.h

The constants come from nervo.host.servo.dxl_data, the derivation the host and the simulator use,
so the firmware's conversions equal theirs bit for bit.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nervo.host.servo import dxl_data

HEADER_PATH = "firmware/app/nv_dxl_models.h"


def _c_bool(b: bool) -> str:
    return "true" if b else "false"


def render() -> str:
    """The header's text."""
    lines = [
        "/* nv_dxl_models.h - GENERATED from host/servo/data/dxl_models.json by tools/gen_dxl_header.py:",
        " * do not edit. Change the table and run `make dxl-header` (docs/servo_map.md \"The DYNAMIXEL",
        " * table\"); `make test` fails while this file and the table disagree.",
        " *",
        " * NV_DXL_MODELS initialises nv_servo_model_t (nv_servo_map.h), one model a line: model number,",
        " * protocol, name, Torque Enable, Goal Position and its bytes, the present block read each tick",
        " * and its bytes, the offsets of load, velocity and position in it, velocity and position",
        " * bytes, sign bit 10 of velocity and of load, rad per tick (Q0.32), ticks per rad (Q16.16),",
        " * rad/s per velocity unit (Q0.32), N m per load unit (Q0.32; 0: no datasheet figure, a gait",
        " * that reads loads is refused), Goal Position range. */",
        "#ifndef NV_DXL_MODELS_H",
        "#define NV_DXL_MODELS_H",
        "",
        "#define NV_DXL_MODELS \\",
    ]
    for m in dxl_data.models():
        r = m.firmware_registers()
        fields = [m.number, m.protocol, f'"{m.name}"', r.addr_torque_enable, r.addr_goal_position,
                  r.goal_bytes, r.addr_present, r.present_bytes, r.off_load, r.off_velocity,
                  r.off_position, r.velocity_bytes, r.position_bytes,
                  _c_bool(r.velocity_sign_bit10), _c_bool(r.load_sign_bit10),
                  m.rad_per_tick_q32, m.ticks_per_rad_q16, m.rad_s_per_unit_q32, m.load_unit_q32,
                  0, m.max_count]
        lines.append(f"    /* {m.name}: {m.position_counts} counts over {m.position_over_deg} deg, "
                     f"{m.velocity_unit_rpm:g} rev/min a unit */ \\")
        lines.append("    {" + ", ".join(map(str, fields)) + "}, \\")
    lines.append("")
    numbers = ", ".join(str(n) for n in sorted(m.number for m in dxl_data.models()))
    bauds = dxl_data.servo_map_bauds_bps()
    lines += [
        "/* The model numbers above, for error texts. */",
        f'#define NV_DXL_MODEL_NUMBERS_TEXT "{numbers}"',
        "",
        "/* The servo map's baud codes: the X series Baud Rate register values, bit/s by code. */",
        "#define NV_DXL_BAUD_BPS {" + ", ".join(f"{b}u" for b in bauds) + "}",
        "",
        "#endif /* NV_DXL_MODELS_H */",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="where to write the header")
    ap.add_argument("--check", metavar="COMMITTED", default=None,
                    help="then compare with this header and fail if it differs")
    args = ap.parse_args(argv)
    text = render()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    if args.check is not None:
        committed = Path(args.check)
        old = committed.read_text(encoding="utf-8") if committed.is_file() else None
        if old != text:
            what = "is missing" if old is None else "differs from host/servo/data/dxl_models.json"
            print(f"error: {committed} {what} (regenerated: {out}); run make dxl-header and "
                  f"commit the header", file=sys.stderr)
            return 1
        print(f"{committed}: matches host/servo/data/dxl_models.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
