"""``python -m autopilot``: the autopilot's HIL link in lockstep (docs/sitl-interface.md).

Flies the paper's helix with a ready parameter set until the SITL goes quiet.
"""

from __future__ import annotations

import argparse
import json
import sys

from airship import mavlink as mav
from airship import vehicle as V
from airship.trajectory import Helix
from autopilot.core import AutopilotCore
from autopilot.gcs import GCS_PORT, GcsLink
from autopilot.hil import serve_hil
from params import table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m autopilot", description=__doc__)
    ap.add_argument("--vehicle", choices=list(V.PROFILES), default="paper-dt")
    ap.add_argument("--controller", default="do-bsmc2", help="ready parameter set")
    ap.add_argument("--instance", type=int, default=0, help="moves every port by 10 N")
    ap.add_argument("--sitl-port", type=int, default=None)
    ap.add_argument("--hil-port", type=int, default=None)
    ap.add_argument("--idle-timeout", type=float, default=5.0)
    ap.add_argument("--gcs-port", type=int, default=None,
                    help="where the ground-station link sends (default 14550 + 10 N)")
    args = ap.parse_args(argv)
    if args.instance < 0:
        ap.error(f"instance must be >= 0, got {args.instance}")
    try:
        values = table.load_set(args.controller)
    except ValueError as exc:
        ap.error(str(exc))
    core = AutopilotCore(V.get_profile(args.vehicle), values, Helix())
    sitl_port, hil_port = mav.hil_ports(args.instance)
    sitl_port = args.sitl_port or sitl_port
    hil_port = args.hil_port or hil_port
    gcs = GcsLink(core, args.gcs_port or GCS_PORT + 10 * args.instance)
    try:
        stats = serve_hil(core, hil_port, sitl_port, args.idle_timeout, gcs=gcs)
    finally:
        gcs.close()
    print(json.dumps({**stats, "param_sets_refused": gcs.refused}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
