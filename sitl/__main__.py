"""``python -m sitl``: the SITL HIL server in lockstep (docs/sitl-interface.md)."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from airship import mavlink as mav
from airship import vehicle as V
from sitl.scenarios import NAMES, get_scenario
from sitl.server import LinkLost, serve_lockstep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl", description=__doc__)
    ap.add_argument("--vehicle", choices=list(V.PROFILES), default="paper-dt")
    ap.add_argument("--scenario", choices=NAMES, default="nominal")
    ap.add_argument("--disturbance-scale", type=float, default=1.0)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--instance", type=int, default=0, help="moves every port by 10 N")
    ap.add_argument("--sitl-port", type=int, default=None)
    ap.add_argument("--autopilot-port", type=int, default=None)
    ap.add_argument("--log", default=None, help="write times and states (npz) here")
    ap.add_argument("--give-up-after", type=float, default=30.0,
                    help="seconds without an answer before the SITL stops (default 30)")
    args = ap.parse_args(argv)
    if not (args.duration > 0.0):
        ap.error(f"duration must be > 0, got {args.duration}")
    if args.instance < 0:
        ap.error(f"instance must be >= 0, got {args.instance}")
    if not (args.give_up_after > 0.0):
        ap.error(f"give-up time must be > 0, got {args.give_up_after}")
    try:
        sc = get_scenario(args.scenario, disturbance_scale=args.disturbance_scale)
    except ValueError as exc:
        ap.error(str(exc))
    sitl_port, ap_port = mav.hil_ports(args.instance)
    sitl_port = args.sitl_port or sitl_port
    ap_port = args.autopilot_port or ap_port
    try:
        times, states, stats = serve_lockstep(V.get_profile(args.vehicle), sc, args.duration,
                                              sitl_port, ap_port,
                                              give_up_after=args.give_up_after)
    except LinkLost as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 1
    if args.log:
        np.savez(args.log, times=times, states=states)
    print(json.dumps({"steps": stats.steps, "resends": stats.resends, "stale": stats.stale,
                      "wall_s": stats.wall_s, "speedup": args.duration / stats.wall_s,
                      "link": stats.link}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
