"""`nervo servo ...`: the servo tools on a servo bus adapter (host/servo/servo_tools.py: scan,
table, set-id, set-baud, set-return-delay, calibrate; host/servo/servo_bench.py: read, write, jog,
monitor, reboot, factory reset).
"""
from __future__ import annotations

from nervo.host.servo import servo_bench_cli, servo_tools
from nervo.host.cli_args import add_hidden_alias, int_range, output_file, positive_int
from nervo.host.servo.servo_tools_cli import (_ids, add_baud, add_common, cmd_calibrate,
                                              cmd_latency, cmd_scan, cmd_set_baud, cmd_set_id,
                                              cmd_set_return_delay)


def add_parser(subparsers) -> None:

    servo_id = int_range(0, 253)
    p = subparsers.add_parser("servo", help="servo tools: scan, control table, jog, monitor, "
                                            "set-id, set-baud, calibrate",
                              description=servo_tools.__doc__.split("\n\n")[0])
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
    sub = p.add_subparsers(dest="servo_cmd", metavar="SERVO_COMMAND")
    common = add_common

    q = sub.add_parser("scan", help="find servos at every baud and both protocols",
                       description="Ping every ID at every standard baud of each protocol. "
                                   "Progress goes to stderr; --expect or --ids end the scan "
                                   "once those servos are found.")
    common(q, with_id=False)
    q.add_argument("--baud", type=positive_int, action="append", default=None,
                   help="only this baud (repeatable); default: every standard baud")
    q.add_argument("--ids", default=None, type=_ids,
                   help="only these IDs, e.g. 1,2,3 or 1-20 (default 0-252); the scan ends "
                        "once all of them are found")
    q.add_argument("--expect", type=positive_int, default=None,
                   help="end the scan once this many servos are found (exit 1 if fewer)")
    q.add_argument("--quiet", action="store_true", help="no progress on stderr")
    q.set_defaults(func=cmd_scan)

    servo_bench_cli.add_parsers(sub)

    q = sub.add_parser("set-id", help="change a servo's ID")
    common(q)
    q.add_argument("--new-id", type=servo_id, required=True)
    q.set_defaults(func=cmd_set_id)

    q = sub.add_parser("set-baud", help="change a servo's baud")
    common(q)
    q.add_argument("--new-baud", type=positive_int, default=None,
                   help="new baud in bit/s (required)")
    add_hidden_alias(q, "--to", dest="new_baud", type=positive_int)
    q.set_defaults(func=cmd_set_baud)

    q = sub.add_parser("set-return-delay", help="change a servo's Return Delay Time")
    common(q)
    q.add_argument("--us", type=int_range(0, 508), required=True, help="delay in us (0..508, even)")
    q.set_defaults(func=cmd_set_return_delay)

    q = sub.add_parser("calibrate", help="record zero counts and directions into a manifest copy")
    q.add_argument("body", help="body name or manifest path")
    common(q, with_id=False)
    add_baud(q, "the servos' baud in bit/s (default 1000000)")
    q.add_argument("--out", required=True, type=output_file,
                   help="calibrated manifest copy (never the shipped one)")
    q.add_argument("--pose", choices=("zero", "positive"), default=None,
                   help="record one pose non-interactively (default: ask for both)")
    q.add_argument("--min-counts", type=positive_int, default=20,
                   help="least movement between the poses that sets a direction (default 20)")
    q.set_defaults(func=cmd_calibrate)

    q = sub.add_parser("latency", help="check the USB serial latency timer (Linux)")
    q.add_argument("--port", required=True)
    q.add_argument("--json", action="store_true", help="print the result as JSON")
    q.set_defaults(func=cmd_latency)
