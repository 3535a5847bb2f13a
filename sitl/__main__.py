"""``airship sitl`` / ``python -m sitl``: the SITL HIL server (docs/sitl-interface.md).

Lockstep by default (waits for the autopilot: any speed flies the same); ``--realtime
--speedup X`` paces the plant on the wall clock instead. The plant holds its initial state
until the autopilot arms (``--no-wait-armed`` starts at once). Each start is a new HIL session,
a random id every datagram carries and the autopilot echoes (docs/sitl-interface.md);
``--hil-key-file`` signs the HIL link (MAVLink 2 signing) and takes only signed answers.
Truth (the disturbance the plant applies, the wind, the state) goes out over Zenoh
(docs/telemetry.md), under ``airship/<sysid>/sitl/``: ``--sysid`` is the system id of the
vehicle it simulates, 1 + N for ``--instance N`` by default, the default of that autopilot's
SYSID_THISMAV (the SITL does not read the autopilot's parameters: give both the same id when
SYSID_THISMAV is set).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys

import numpy as np

from airship.argtypes import MAX_PORT, bounded
from airship.io import mavlink as mav
from airship.physics import vehicle as V
from sitl.scenarios import NAMES, get_scenario
from sitl.server import LinkLost, Server

MAX_DURATION = 1e7
"""Longest flight, s (116 days)."""


MAX_INSTANCE = (MAX_PORT - max(mav.SITL_PORT, mav.AUTOPILOT_PORT)) // 10
"""The largest --instance whose HIL ports (base + 10 N) stay ports (Zenoh's own check refuses
the instances that put the telemetry's beyond them)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sitl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    port = bounded("port", 1, MAX_PORT, integer=True)
    ap.add_argument("--vehicle", choices=list(V.PROFILES), default="paper-dt",
                    help="vehicle profile (default paper-dt)")
    ap.add_argument("--scenario", choices=NAMES, default="nominal",
                    help="the paper's scenario (default nominal)")
    ap.add_argument("--disturbance-scale", type=float, default=1.0,
                    help="scale s of the disturbance, a number >= 0 (default 1)")
    ap.add_argument("--seed", type=bounded("seed", 0, integer=True), default=None,
                    help="adds the seeded turbulence field (none by default)")
    ap.add_argument("--duration", type=bounded("duration", 0.0, MAX_DURATION, open_low=True),
                    default=600.0, help="simulated seconds (default 600)")
    ap.add_argument("--instance", type=bounded("instance", 0, MAX_INSTANCE, integer=True),
                    default=0, help=f"moves every port by 10 N (N in 0..{MAX_INSTANCE})")
    ap.add_argument("--sysid", type=bounded("sysid", 1, 255, integer=True), default=None,
                    help="system id of the simulated vehicle, whose truth is published under "
                         "airship/ID/sitl/ (default 1 + N, the autopilot's default)")
    ap.add_argument("--sitl-port", type=port, default=None,
                    help=f"UDP port the SITL listens on (default {mav.SITL_PORT} + 10 N)")
    ap.add_argument("--autopilot-port", type=port, default=None,
                    help=f"the autopilot's HIL port (default {mav.AUTOPILOT_PORT} + 10 N)")
    ap.add_argument("--log", default=None, help="write times and states (npz) here")
    ap.add_argument("--give-up-after", type=bounded("give-up time", 0.0, 1e6, open_low=True),
                    default=30.0,
                    help="seconds without an answer before the SITL stops (default 30)")
    clock = ap.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="wait for the autopilot (default)")
    clock.add_argument("--realtime", action="store_true", help="pace on the wall clock")
    ap.add_argument("--speedup", type=bounded("speedup", 0.0, 1e4, open_low=True,
                                               open_high=True), default=None,
                    help="real time: the pace (default 1); lockstep: the largest pace "
                         "(default: as fast as the autopilot answers)")
    ap.add_argument("--no-wait-armed", action="store_true",
                    help="start the scenario at once instead of when the vehicle arms")
    ap.add_argument("--hil-key-file", default=None, metavar="FILE",
                    help="sign the HIL link with MAVLink 2 signing and take only frames "
                         "signed with this 32-byte key (64 hexadecimal digits, or the 32 "
                         "bytes; the autopilot's --hil-key-file must name the same key)")
    ap.add_argument("--telemetry", choices=("on", "off"), default="on",
                    help="truth over Zenoh")
    ap.add_argument("--telemetry-log", metavar="PATH", default=None,
                    help="also write every truth sample to PATH (JSON lines, the format of "
                         "airship record; appended)")
    ap.add_argument("--zenoh-config", default=None, help="a Zenoh json5 config file")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.telemetry_log is not None and args.telemetry == "off":
        ap.error("--telemetry-log needs --telemetry on")
    try:
        sc = get_scenario(args.scenario, disturbance_scale=args.disturbance_scale,
                          turbulence_seed=args.seed)
    except ValueError as exc:
        ap.error(str(exc))
    hil_key = None
    if args.hil_key_file is not None:
        from airship.io.signing import load_key_file

        try:
            hil_key, note = load_key_file(args.hil_key_file)
        except ValueError as exc:
            ap.error(f"--hil-key-file: {exc}")
        if note:
            print(f"sitl: --hil-key-file: {note}", file=sys.stderr)
    sitl_port, ap_port = mav.hil_ports(args.instance)
    sitl_port = sitl_port if args.sitl_port is None else args.sitl_port
    ap_port = ap_port if args.autopilot_port is None else args.autopilot_port
    try:
        truth = _truth(args) if args.telemetry == "on" else None
    except (RuntimeError, ValueError) as exc:  # zenoh_link.ZenohLinkError and bad configs
        print(f"sitl: telemetry: {exc}", file=sys.stderr)
        return 2
    try:
        server = Server(V.get_profile(args.vehicle), sc, sitl_port, ap_port, truth=truth,
                        hil_key=hil_key)
    except OSError as exc:
        print(f"sitl: cannot bind UDP port {sitl_port}: {exc.strerror}", file=sys.stderr)
        if truth is not None:
            truth.close()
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
    if server.stop:
        waiting = (" while waiting for an answer from the autopilot"
                   if server.stopped_waiting else "")
        print(f"sitl: stopped{waiting} after {flown:g} s of flight", file=sys.stderr)
    print(json.dumps({"steps": st.steps, "resends": st.resends, "stale": st.stale,
                      "wall_s": st.wall_s, "wait_armed_s": st.wait_s,
                      "speedup": flown / st.wall_s if st.wall_s > 0 else 0.0,
                      "late_p99_ms": st.late_p99_ms, "link": st.link,
                      **({"telemetry_log": truth.log.stats()}
                         if truth is not None and truth.log is not None else {})}))
    return 0


def _truth(args):
    from airship.io import zenoh_link
    from sitl.truth import SitlTruth

    session, log = zenoh_link.publisher_session(zenoh_link.endpoints(args.instance)["sitl"],
                                                args.zenoh_config, args.telemetry_log)
    sysid = mav.default_sysid(args.instance) if args.sysid is None else args.sysid
    return SitlTruth(sysid=sysid, session=session, log=log)


if __name__ == "__main__":
    sys.exit(main())
