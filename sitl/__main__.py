"""``airship sitl`` / ``python -m sitl``: the SITL HIL server (docs/sitl-interface.md).

Lockstep by default (waits for the autopilot: any speed flies the same); ``--realtime
--speedup X`` paces the plant on the wall clock instead. The plant holds its initial state
until the autopilot arms (``--no-wait-armed`` starts at once). Truth (the disturbance the
plant applies, the wind, the state) goes out over Zenoh (docs/telemetry.md).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys

import numpy as np

from airship.io import mavlink as mav
from airship.physics import vehicle as V
from sitl.scenarios import NAMES, get_scenario
from sitl.server import LinkLost, Server


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sitl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicle", choices=list(V.PROFILES), default="paper-dt")
    ap.add_argument("--scenario", choices=NAMES, default="nominal")
    ap.add_argument("--disturbance-scale", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=None,
                    help="adds the seeded turbulence field (none by default)")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--instance", type=int, default=0, help="moves every port by 10 N")
    ap.add_argument("--sitl-port", type=int, default=None)
    ap.add_argument("--autopilot-port", type=int, default=None)
    ap.add_argument("--log", default=None, help="write times and states (npz) here")
    ap.add_argument("--give-up-after", type=float, default=30.0,
                    help="seconds without an answer before the SITL stops (default 30)")
    clock = ap.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="wait for the autopilot (default)")
    clock.add_argument("--realtime", action="store_true", help="pace on the wall clock")
    ap.add_argument("--speedup", type=float, default=None,
                    help="real time: the pace (default 1); lockstep: the largest pace "
                         "(default: as fast as the autopilot answers)")
    ap.add_argument("--no-wait-armed", action="store_true",
                    help="start the scenario at once instead of when the vehicle arms")
    ap.add_argument("--telemetry", choices=("on", "off"), default="on",
                    help="truth over Zenoh")
    ap.add_argument("--zenoh-config", default=None, help="a Zenoh json5 config file")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not (args.duration > 0.0):
        ap.error(f"duration must be > 0, got {args.duration}")
    if args.instance < 0:
        ap.error(f"instance must be >= 0, got {args.instance}")
    if not (args.give_up_after > 0.0):
        ap.error(f"give-up time must be > 0, got {args.give_up_after}")
    if args.speedup is not None and not (0.0 < args.speedup < 1e4):
        ap.error(f"speedup must be in (0, 10000), got {args.speedup}")
    try:
        sc = get_scenario(args.scenario, disturbance_scale=args.disturbance_scale,
                          turbulence_seed=args.seed)
    except ValueError as exc:
        ap.error(str(exc))
    sitl_port, ap_port = mav.hil_ports(args.instance)
    try:
        truth = _truth(args) if args.telemetry == "on" else None
    except (RuntimeError, ValueError) as exc:  # zenoh_link.ZenohLinkError and bad configs
        print(f"sitl: telemetry: {exc}", file=sys.stderr)
        return 2
    try:
        server = Server(V.get_profile(args.vehicle), sc, args.sitl_port or sitl_port,
                        args.autopilot_port or ap_port, truth=truth)
    except OSError as exc:
        print(f"sitl: cannot bind UDP port {args.sitl_port or sitl_port}: {exc.strerror}",
              file=sys.stderr)
        return 2

    def _stop(signum, frame):
        server.stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    try:
        if args.realtime:
            times, states = server.realtime(args.duration, args.speedup or 1.0,
                                            args.give_up_after,
                                            wait_armed=not args.no_wait_armed)
        else:
            times, states = server.lockstep(args.duration, give_up_after=args.give_up_after,
                                            wait_armed=not args.no_wait_armed,
                                            speedup=args.speedup)
    except LinkLost as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 1
    finally:
        server.close()
        if truth is not None:
            truth.close()
    if args.log:
        np.savez(args.log, times=times, states=states)
    st = server.stats
    flown = st.steps * server.plant.dt
    print(json.dumps({"steps": st.steps, "resends": st.resends, "stale": st.stale,
                      "wall_s": st.wall_s, "wait_armed_s": st.wait_s,
                      "speedup": flown / st.wall_s if st.wall_s > 0 else 0.0,
                      "late_p99_ms": st.late_p99_ms, "link": st.link}))
    return 0


def _truth(args):
    from airship.io import zenoh_link
    from sitl.truth import SitlTruth

    ep = zenoh_link.endpoints(args.instance)
    session = zenoh_link.open_session(listen=[ep["sitl"]], config_file=args.zenoh_config)
    return SitlTruth(sysid=1, session=session)


if __name__ == "__main__":
    sys.exit(main())
