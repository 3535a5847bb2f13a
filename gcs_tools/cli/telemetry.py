"""``airship monitor`` and ``airship record``: the command lines of the telemetry tools.

``python -m gcs_tools.cli monitor|record ...`` runs them as ``airship`` does. Bad arguments
exit with code 2 and a message that names the problem.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from airship.io.zenoh_link import ZenohLinkError
from gcs_tools.ground.monitor import monitor
from airship.argtypes import integer, number
from gcs_tools.ground.record import record


def _endpoint(text: str) -> str:
    proto, sep, addr = text.partition("/")
    if not sep or not proto or ":" not in addr:
        raise argparse.ArgumentTypeError(
            f"endpoint must look like tcp/127.0.0.1:7447, got {text!r}")
    return text


def _config(text: str) -> str:
    if not os.path.isfile(text):
        raise argparse.ArgumentTypeError(f"zenoh config file not found: {text!r}")
    return text


def _common(p) -> None:
    p.add_argument("--instance", type=integer("instance", 0), default=0,
                   help="connect to the endpoints of instance N (ports 7447/7448 + 10 N)")
    p.add_argument("--sysid", type=integer("sysid", 1, 255), default=1,
                   help="MAVLink system id of the vehicle (default 1)")
    p.add_argument("--connect", type=_endpoint, action="append", default=None,
                   metavar="ENDPOINT", help="zenoh endpoint to connect to instead (repeatable)")
    p.add_argument("--config", type=_config, default=None, metavar="FILE",
                   help="json5 zenoh configuration (client/router deployments)")


def cmd_monitor(args) -> int:
    try:
        return monitor(args.instance, args.sysid, args.connect, once=args.once,
                       config_file=args.config, timeout=args.timeout)
    except ZenohLinkError as exc:
        print(f"monitor: {exc}", file=sys.stderr)
        return 1


def cmd_record(args) -> int:
    try:
        res = record(args.out, args.instance, args.sysid, args.duration, args.connect,
                     config_file=args.config, quiet=False)
    except ZenohLinkError as exc:
        print(f"record: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"record: cannot write {args.out}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(res))
    return 0


def add_parsers(subparsers) -> None:
    """Register ``monitor`` and ``record`` on an argparse subparsers object."""
    p = subparsers.add_parser("monitor", help="live terminal view of a vehicle's telemetry")
    _common(p)
    p.add_argument("--once", action="store_true",
                   help="print one snapshot once every topic has arrived, then exit")
    p.add_argument("--timeout", type=number("duration", 0.0, strict=True), default=30.0,
                   help="with --once: seconds to wait before giving up (exit 1; default 30)")
    p.set_defaults(func=cmd_monitor)

    p = subparsers.add_parser("record", help="record a vehicle's telemetry to JSON lines")
    p.add_argument("out", metavar="OUT", help="output file (JSON lines)")
    _common(p)
    p.add_argument("--duration", type=number("duration", 0.0, strict=True), default=None,
                   help="wall seconds to record (default: until Ctrl-C or SIGTERM)")
    p.set_defaults(func=cmd_record)
