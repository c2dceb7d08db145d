"""`nervo upload GAIT --port PORT [--json] [--baud B]`: the command around host/robot/upload.py
(the upload itself, and the order that loses nothing on a failure; docs/upload.md)."""
from __future__ import annotations

import json
import sys
import zlib

from nervo.host.cli_args import add_link_arguments, int_range
from nervo.host.errors import InputError
from nervo.host.gait.gait_image import read_checked_image
from nervo.host.robot import robot_port
from nervo.host.robot.upload import check_body, upload


def cmd_upload(args) -> int:
    try:
        data, image = read_checked_image(args.gait)
    except InputError as exc:
        raise InputError(f"{exc}. Nothing was sent to the robot") from None
    robot = robot_port.connect(args.port, args.baud, timeout_s=args.timeout,
                               retries=args.retries)
    try:
        note = check_body(image, robot.info, args.port)
        if note and not args.json:
            robot_port.warn(note)
        bar = None
        if not args.json:
            from tqdm import tqdm

            bar = tqdm(total=len(data), unit="B", unit_scale=True, desc="upload",
                       file=sys.stderr, leave=False)
        try:
            result = upload(robot, data, progress=bar.update if bar else None)
        finally:
            if bar:
                bar.close()
        board = robot.info.board
        fw = f"{robot.info.fw_major}.{robot.info.fw_minor}.{robot.info.fw_patch}"
    finally:
        robot.close()
    rep = {"gait": str(args.gait), "body": image.body_name, "bytes": len(data),
           "crc32": f"0x{zlib.crc32(data[:-4]):08X}", "port": args.port, "board": board,
           "firmware": fw, **result}
    if note:
        rep["warning"] = note
    if args.json:
        print(json.dumps(rep))
    else:
        active = ("active now" if rep["active_slot"] == rep["slot"]
                  else f"active slot is {rep['active_slot']}")
        print(f"uploaded {rep['gait']} ({rep['bytes']} bytes, CRC-32 {rep['crc32']}, body "
              f"{rep['body']!r}) to {board} on {args.port}: slot {rep['slot']}, sequence "
              f"{rep['sequence']}, {active}")
    return 0


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "upload", help="check a gait image, send it to the robot, verify and activate it",
        description="Check GAIT locally, ask the robot its body (INFO), upload the image into "
                    "the idle slot, verify, commit and activate it. A failure at any step "
                    "leaves the previous gait active. docs/upload.md.")
    p.add_argument("gait", metavar="GAIT", help="gait image file")
    add_link_arguments(p)
    p.add_argument("--retries", type=int_range(0, 100), default=3,
                   help="times a frame is sent again when its reply is lost (default 3)")
    p.add_argument("--json", action="store_true", help="print one JSON object, no progress bar")
    p.set_defaults(func=cmd_upload)
