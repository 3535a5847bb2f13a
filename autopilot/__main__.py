"""``airship autopilot`` / ``python -m autopilot``: the autopilot process.

Talks HIL to the SITL (docs/sitl-interface.md), MAVLink to ground stations on UDP 14550 (plus
10 per instance) and publishes telemetry over Zenoh (docs/telemetry.md). Parameters start at
the table's defaults, overlaid by the ready set ``--controller`` (or ``--defaults FILE``), then
by the values stored by earlier PARAM_SETs in ``--state-dir`` (as ArduPilot's defaults file
and EEPROM); ``--wipe`` forgets the stored values and the mission. A stored file that is damaged
or of the wrong layout is never used: the previous version is, else the defaults (no
mission), and the autopilot says which and why on stderr and to the ground stations. It boots
disarmed in HOLD, unless the SITL is flying the flight it was flying when it stopped: armed,
mode and mission item are stored on every change (``flight.json``), and a first sensor
datagram past the start, not older than that state, resumes them, saying so (a restart in
flight, as ArduPilot's after a watchdog reset).

Saves: the parameters at every accepted PARAM_SET, the mission at every upload, clear and
jump, the flight state and the signing timestamp are queued to one writer thread
(:class:`autopilot.link.store.Writer`), off the control task, as ArduPilot's storage thread
writes what AP_Param queues: the answer (PARAM_VALUE, MISSION_ACK) goes out at once and the
file follows within milliseconds, the latest queued for a file winning. A clean stop (SIGTERM,
SIGINT, ``--idle-timeout``) writes everything queued before the process exits; a ``kill -9``
loses at most a save queued in those last milliseconds (each file is then its previous
version, whole). A write that fails is said (STATUSTEXT ERROR and stderr: the store, its file,
why) and the flight goes on, the value in force but not kept.

Identity: the MAVLink system id is the parameter SYSID_THISMAV, which starts at 1 + N for
``--instance N`` (1 for instance 0; a ``--defaults`` file or a stored PARAM_SET may set
another) and takes effect at the next start, as ArduPilot's: the ground link's frames, the
commands and mission messages it takes (target system 0 or this id) and the Zenoh keys
``airship/<id>/...`` all use it. Give the SITL of that instance the same ``--sysid`` (its
default is 1 + N too).

MAVLink 2 signing (docs/signing.md): the key a ground station set with SETUP_SIGNING is kept in
``signing.json`` beside the parameters (owner only, atomic, the previous version kept; a damaged
one falls back to that, then to no key, saying which); ``--signing-key-file`` installs a key
from this machine, so that the link is never open to a first SETUP_SIGNING. ``--wipe`` keeps
the key: removing it is deleting ``signing.json`` and ``signing.json.prev``. The signing
timestamp is kept there every minute and at the end, so that it never goes back.

The HIL link: the autopilot flies in the session of the SITL it first hears and takes no other
session's datagrams (docs/sitl-interface.md); ``--hil-key-file`` signs it with MAVLink 2
signing (the SITL's ``--hil-key-file`` names the same key) and takes only signed frames.

Before its loop starts it loads the compiled kernels of the control tick and of the HIL link
from numba's on-disk cache. The first start after an install or an upgrade compiles them
instead (20-60 s): it says so on stderr and to every ground station, and the ground link
answers and sends its HEARTBEAT meanwhile. ``airship warm`` (run by ``make install``) compiles
them ahead.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from pathlib import Path

from airship.argtypes import MAX_PORT, bounded
from airship.io import mavlink as mav
from airship.physics import vehicle as V
from autopilot.link import store
from autopilot.link.gcs import GCS_LISTEN_PORT, GCS_PORT, GcsLink, mode_number
from autopilot.link.hil import Autopilot
from autopilot.flight.vehicle import REFERENCES, Say, Severity, Vehicle
from params import table

PARAMS_FILE = "params.json"
MISSION_FILE = "mission.json"
FLIGHT_FILE = "flight.json"  # armed, mode and mission item, for a restart in flight
SIGNING_FILE = "signing.json"  # the MAVLink 2 signing key and timestamp
COMPILE_NOTICE = ("compiling flight-control kernels (first start after install or upgrade; "
                  "20-60 s; run 'airship warm' ahead)")


def default_state_dir(instance: int) -> Path:
    base = os.environ.get("XDG_STATE_HOME") or os.path.expanduser("~/.local/state")
    return Path(base) / "airship" / f"instance-{instance}"


MAX_INSTANCE = (MAX_PORT - max(mav.SITL_PORT, mav.AUTOPILOT_PORT, GCS_PORT, GCS_LISTEN_PORT)) // 10
"""The largest --instance whose every port (base + 10 N) stays a port; the ground link's are
the highest (Zenoh's, 7447 and 7448 plus 10 N, are below them)."""


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m autopilot", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    port = bounded("port", 1, MAX_PORT, integer=True)
    ap.add_argument("--vehicle", choices=list(V.PROFILES), default="paper-dt",
                    help="vehicle profile (default paper-dt)")
    ap.add_argument("--controller", default="do-bsmc2", help="ready parameter set (defaults)")
    ap.add_argument("--defaults", default=None, help="a NAME VALUE file of defaults instead")
    ap.add_argument("--reference", choices=REFERENCES, default="mission",
                    help="what AUTO flies: the uploaded mission, or the paper's helix (eq. 66)")
    ap.add_argument("--instance", type=bounded("instance", 0, MAX_INSTANCE, integer=True),
                    default=0, help=f"moves every port by 10 N (N in 0..{MAX_INSTANCE})")
    ap.add_argument("--sitl-port", type=port, default=None,
                    help=f"the SITL's UDP port (default {mav.SITL_PORT} + 10 N)")
    ap.add_argument("--hil-port", type=port, default=None,
                    help=f"UDP port the autopilot's HIL link listens on (default "
                         f"{mav.AUTOPILOT_PORT} + 10 N)")
    ap.add_argument("--gcs-port", type=port, default=None,
                    help="where the ground-station link sends (default 14550 + 10 N)")
    ap.add_argument("--gcs-listen-port", type=bounded("port", 0, MAX_PORT, integer=True),
                    default=None, help="where it listens for stations (default 14555 + 10 N; "
                                       "0: a free port)")
    ap.add_argument("--idle-timeout", type=bounded("idle timeout", 0.0, 1e6, open_low=True),
                    default=None, help="exit when the SITL has been quiet this long, s "
                                       "(default: never)")
    ap.add_argument("--state-dir", default=None,
                    help="stored parameters and mission (default ~/.local/state/airship/...)")
    ap.add_argument("--wipe", action="store_true",
                    help="forget stored parameters, mission and flight state (not the "
                         "signing key)")
    ap.add_argument("--signing-key-file", default=None, metavar="FILE",
                    help="install this MAVLink 2 signing key (64 hexadecimal digits, or a "
                         "key store of airship signing; all zeros: signing off) and keep it")
    ap.add_argument("--hil-key-file", default=None, metavar="FILE",
                    help="sign the HIL link with MAVLink 2 signing and take only frames "
                         "signed with this 32-byte key (64 hexadecimal digits, or the 32 "
                         "bytes; the SITL's --hil-key-file must name the same key)")
    ap.add_argument("--arm", action="store_true", help="arm at the first sensor data")
    ap.add_argument("--mode", default=None, help="start in this mode (MANUAL, HOLD, AUTO)")
    ap.add_argument("--realtime", action="store_true",
                    help="run the control task on the monotonic clock, not the SITL's packets")
    ap.add_argument("--speedup", type=bounded("speedup", 0.0, 1e4, open_low=True,
                                               open_high=True),
                    default=1.0, help="real-time mode's speed-up")
    ap.add_argument("--telemetry", choices=("on", "off"), default="on", help="Zenoh fan-out")
    ap.add_argument("--telemetry-log", metavar="PATH", default=None,
                    help="also write every telemetry sample to PATH, on board (JSON lines, the "
                         "format of airship record; appended)")
    ap.add_argument("--zenoh-config", default=None, help="a Zenoh json5 config file")
    return ap


def _start_params(ap, args) -> dict:
    """The defaults with the instance's system id and the ready set (or the --defaults file,
    which may set SYSID_THISMAV; the ready sets hold controllers, not identities); bad ones
    exit 2 via ``ap``."""
    sysid = {"SYSID_THISMAV": mav.default_sysid(args.instance)}
    if not args.defaults:
        try:
            return {**table.load_set(args.controller), **sysid}
        except ValueError as exc:
            ap.error(str(exc))
    try:
        with open(args.defaults, encoding="utf-8") as f:
            return table.validated({**sysid, **table.parse_parm(f.read())})
    except OSError as exc:
        ap.error(f"cannot read defaults file {args.defaults}: {exc.strerror}")
    except UnicodeDecodeError as exc:
        ap.error(f"defaults file {args.defaults}: not a text file (byte {exc.start} is not "
                 "UTF-8)")
    except ValueError as exc:
        ap.error(f"defaults file {args.defaults}: {exc}")


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.telemetry_log is not None and args.telemetry == "off":
        ap.error("--telemetry-log needs --telemetry on")
    start = _start_params(ap, args)
    mode = None
    if args.mode is not None:
        try:
            mode = mode_number(args.mode)
        except ValueError as exc:
            ap.error(str(exc))

    state_dir = Path(args.state_dir) if args.state_dir else default_state_dir(args.instance)
    if args.wipe:
        for name in (PARAMS_FILE, MISSION_FILE, FLIGHT_FILE):
            for p in (state_dir / name, store.previous(state_dir / name)):
                p.unlink(missing_ok=True)
    # SIGTERM and SIGINT stop the process cleanly from here on, the loop's work done or not.
    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    writer = store.Writer()  # every store of the process, off the control task
    try:
        return _fly(ap, args, start, mode, state_dir, writer, stop)
    finally:
        # Closed after the last save was queued (the loop's, the ground link's at its close).
        if not writer.close():
            print("autopilot: stores still being written at exit", file=sys.stderr)
        for text in writer.take_texts():
            print(f"autopilot: {text}", file=sys.stderr)


def _fly(ap, args, start: dict, mode: int | None, state_dir: Path, writer, stop) -> int:
    """Everything after the command line: the stores, the links, the loop until it stops."""
    params = store.ParamStore(state_dir / PARAMS_FILE, start, writer)
    key, stamp, key_note = _signing_key(ap, args, state_dir / SIGNING_FILE)
    hil_key, hil_key_note = _hil_key(ap, args)
    vehicle = Vehicle(V.get_profile(args.vehicle), params.values(), reference=args.reference,
                      arm_at_first_data=args.arm)
    say = _Announcer()
    for text in ([params.note] if params.note else []) + params.refused:
        say(Severity.WARNING, f"Params: {text}")
        print(f"autopilot: {text}", file=sys.stderr)
    if key_note:
        say(Severity.WARNING, f"Signing: {key_note}")
        print(f"autopilot: signing: {key_note}", file=sys.stderr)
    if hil_key_note:
        say(Severity.WARNING, f"HIL signing: {hil_key_note}")
        print(f"autopilot: --hil-key-file: {hil_key_note}", file=sys.stderr)
    sysid = int(vehicle.params["SYSID_THISMAV"])
    missions = _mission_server(state_dir / MISSION_FILE, vehicle, say, sysid, writer)
    resume, note = store.load_last_good(state_dir / FLIGHT_FILE, store.FLIGHT_FORMAT,
                                        empty="no flight to resume")
    if note:
        say(Severity.WARNING, f"Flight state: {note}")
        print(f"autopilot: {note}", file=sys.stderr)
    if cache_is_cold(flight_kernels()):
        say(Severity.NOTICE, COMPILE_NOTICE)
        print(f"autopilot: {COMPILE_NOTICE}", file=sys.stderr, flush=True)
    notes = tuple(say.said)  # what the stores said at boot, for every station to hear
    if mode is not None:
        out = vehicle.set_mode(mode)
        if not out.ok:
            print(f"autopilot: --mode {args.mode}: {out.text}", file=sys.stderr)
            return 2
        say.said += out.said
    sitl_port, hil_port = mav.hil_ports(args.instance)
    sitl_port = sitl_port if args.sitl_port is None else args.sitl_port
    hil_port = hil_port if args.hil_port is None else args.hil_port
    listen = (GCS_LISTEN_PORT + 10 * args.instance if args.gcs_listen_port is None
              else args.gcs_listen_port)
    send = GCS_PORT + 10 * args.instance if args.gcs_port is None else args.gcs_port
    try:
        gcs = GcsLink(vehicle, send, listen, on_param_change=params.save, missions=missions,
                      notes=notes, signing_key=key, signing_timestamp=stamp,
                      key_path=state_dir / SIGNING_FILE, writer=writer)
    except OSError as exc:
        print(f"autopilot: cannot bind UDP port {listen}: {exc.strerror}", file=sys.stderr)
        return 2
    try:
        return _serve(args, vehicle, gcs, say, stop, hil_port=hil_port, sitl_port=sitl_port,
                      flight_store=state_dir / FLIGHT_FILE, resume=resume, hil_key=hil_key,
                      writer=writer, sysid=sysid)
    finally:
        gcs.close()  # the signing timestamp's last save queued and written


def _serve(args, vehicle: Vehicle, gcs: GcsLink, say, stop, *, hil_port: int,
           sitl_port: int, flight_store: Path, resume, hil_key, writer, sysid: int) -> int:
    """The telemetry and the loop, served until the SITL stays away or ``stop`` (a signal)."""
    try:
        telemetry = (_telemetry(args, vehicle.params, sysid) if args.telemetry == "on"
                     else None)
    except (RuntimeError, ValueError) as exc:  # zenoh_link.ZenohLinkError and bad configs
        print(f"autopilot: telemetry: {exc}", file=sys.stderr)
        return 2
    try:
        loop = Autopilot(vehicle, gcs, hil_port, sitl_port, telemetry=telemetry,
                         realtime=args.realtime, speedup=args.speedup,
                         flight_store=flight_store, resume=resume, hil_key=hil_key,
                         writer=writer)
    except OSError as exc:
        print(f"autopilot: cannot bind UDP port {hil_port}: {exc.strerror}", file=sys.stderr)
        if telemetry is not None:
            telemetry.close()
        return 2
    try:
        gcs.poll()  # the first HEARTBEAT, before what the vehicle has to say
        say.to(gcs)
        _serving(gcs, lambda: warm_up(vehicle), lambda: stop.requested)
        stop.loop = loop  # from here a signal ends the loop, which then returns
        if stop.requested:
            loop.stop = True
        stats = loop.run(args.idle_timeout)
    finally:
        loop.close()
        if telemetry is not None:
            telemetry.close()
    if telemetry is not None and telemetry.log is not None:
        stats["telemetry_log"] = telemetry.log.stats()
    print(json.dumps({**stats, "sysid": sysid, "param_sets_refused": gcs.refused,
                      "gcs_messages_ignored": gcs.ignored, "signing": gcs.signing_stats(),
                      "gcs": gcs.link_stats()}))
    return 0


def _signing_key(ap, args, path: Path) -> tuple[bytes | None, int, str]:
    """The signing key in force at boot: ``--signing-key-file``'s, kept at ``path`` (a bad
    file exits 2 via ``ap``), else the stored one (:func:`store.load_key`: its last good
    version, else none) with what to say about it."""
    if args.signing_key_file is not None:
        from airship.io.signing import clock_timestamp

        try:
            key = store.read_key_file(args.signing_key_file)
            store.save_key(path, key, max(clock_timestamp(), store.load_key(path)[1]))
        except store.StoreError as exc:
            ap.error(f"--signing-key-file: {exc}")
        except OSError as exc:
            ap.error(f"--signing-key-file: cannot keep the key in {path}: {exc.strerror}")
    return store.load_key(path)


def _hil_key(ap, args) -> tuple[bytes | None, str]:
    """The HIL link's signing key of ``--hil-key-file`` (None: unsigned) and what to say about
    its file; a file that is no key exits 2 via ``ap``."""
    if args.hil_key_file is None:
        return None, ""
    from airship.io.signing import load_key_file

    try:
        return load_key_file(args.hil_key_file)
    except ValueError as exc:
        ap.error(f"--hil-key-file: {exc}")


def flight_kernels() -> tuple:
    """The kernels of :func:`warm_up` whose cache says whether a start compiles: the control
    tick (every block of the core, nearly all of the compiling) and the autopilot's end of
    the HIL framing."""
    from airship.io import hil_wire
    from autopilot.control.core import tick
    from autopilot.link import sanity

    return (tick, hil_wire.decode_sensor_frames, hil_wire.encode_actuator_frame,
            sanity.sensor_fault)


def cache_is_cold(kernels) -> bool:
    """True when numba's on-disk cache holds no version of one of ``kernels`` (numba
    dispatchers with ``cache=True``) compiled from the present source for this machine, so
    that calling it compiles; False when all are there, and also when the cache cannot be read
    (then nothing is worth saying)."""
    try:
        for kernel in kernels:
            cache = kernel._cache
            codegen = kernel.targetctx.codegen()
            index = cache._cache_file._load_index()
            if not any(cache._index_key(key[0], codegen) == key for key in index):
                return True
    except Exception:  # numba's internals moved or the cache is unreadable: say nothing
        return False
    return False


def warm_up(vehicle: Vehicle) -> None:
    """Load the compiled kernels and the controller's imports before the loop starts: one
    sensor datagram through the HIL link's decoder, one control tick, one answer encoded and
    the telemetry's tracking error, and a mission reference sampled, so that neither the
    first exchange with the SITL nor the first tick in AUTO pays for them (0.3-0.9 s from the
    cache, 20-60 s to compile on a first start)."""
    from airship.io import hil_wire
    from airship.mission import geodesy, wpl
    from airship.physics import frames
    from airship.physics import state as S
    from airship.mission.trajectory import Helix
    from autopilot.control.core import AutopilotCore
    from autopilot.control.reference import MissionReference
    from autopilot.link import sanity

    x = S.State(p_n=(0.0, 0.0, -20000.0), euler=(0.0, 0.0, 0.0), v_b=(18.0, 0.0, 0.0),
                w_b=(0.0, 0.0, 0.0)).pack()
    sensors = mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1).encode_datagram(
        mav.encode_sensors(0, x[S.PN], x[S.QUAT], x[S.VB], x[S.WB], 18.0, 0.0, 0.0))
    wire = hil_wire.ActuatorLink(mav.Codec(1, 1), vehicle.profile)
    core = AutopilotCore(vehicle.profile, vehicle.params, Helix())
    m = wire.measurement(sensors)
    sanity.sensor_fault(m.values, -1.0)
    wire.answer(0, core.step(m), True, False, 10000)
    frames.wrap_angles(core.last.eta - core.last.eta_d)
    home = geodesy.Home()
    MissionReference(wpl.helix_mission(home, turns=0.25), home, 0.0, x[S.PN]).sample(1.0)


def _serving(gcs: GcsLink, work, stopped=lambda: False) -> None:
    """Run ``work`` while the ground link answers stations and sends its streams, so that a
    station connecting while the kernels compile sees the vehicle and hears why it waits
    (the notes it gets on first contact); ``work``'s exception is raised here. Returns at
    once when ``stopped()`` (a clean stop asked for: ``work``, a daemon thread, is left)."""
    failed: list[BaseException] = []

    def run():
        try:
            work()
        except BaseException as exc:  # handed to the main thread
            failed.append(exc)

    worker = threading.Thread(target=run, name="warm-up", daemon=True)
    worker.start()
    while worker.is_alive() and not stopped():
        gcs.poll()
        worker.join(0.05)
    if failed:
        raise failed[0]


class _Stop:
    """SIGTERM and SIGINT: a clean stop, the stores' queued saves written before the exit.
    Before the loop exists it is :attr:`requested`; then it ends :attr:`loop`."""

    def __init__(self):
        self.requested = False
        self.loop = None

    def __call__(self, signum, frame) -> None:
        self.requested = True
        if self.loop is not None:
            self.loop.stop = True


class _Announcer:
    """What the process says: kept until the ground link exists, then said through it."""

    def __init__(self):
        self.said: list[Say] = []
        self._link = None

    def __call__(self, severity: int, text: str) -> None:
        if self._link is None:
            self.said.append(Say(Severity(severity), text))
        else:
            self._link.statustext(severity, text)

    def to(self, link) -> None:
        """From now on through ``link``, which first hears what was said so far."""
        link.say(self.said)
        self._link = link


def _mission_server(path: Path, vehicle: Vehicle, say, sysid: int, writer=None):
    """The mission protocol, with the stored mission in force from the start (else its last
    good version, else none, saying which and why); it speaks through ``say(severity, text)``
    and saves through ``writer`` (:class:`autopilot.link.store.Writer`).
    """
    from autopilot.link.missions import MissionServer

    server = MissionServer(None, sysid=sysid, on_change=vehicle.set_mission, statustext=say,
                           on_current=vehicle.set_current, writer=writer)
    items, current, note = store.load_mission(path, server.max_items, mav.enum_name)
    if note:
        say(Severity.WARNING, f"Mission: {note}")
        print(f"autopilot: {note}", file=sys.stderr)
    # Loaded here rather than by the server, which would start empty on a damaged file.
    server.store_path = str(path)
    server.items, server.current = items, current
    vehicle.set_mission(server.items, server.current)
    return server


def _telemetry(args, params: dict, sysid: int):
    from airship.io import zenoh_link
    from autopilot.link.telemetry import Telemetry

    session, log = zenoh_link.publisher_session(zenoh_link.endpoints(args.instance)["autopilot"],
                                                args.zenoh_config, args.telemetry_log)
    fast = {name: params["SCHED_TELEM_HZ"] for name in Telemetry.TOPICS
            if name not in ("timing", "status")}
    return Telemetry(sysid=sysid, session=session, rates=fast, log=log)


if __name__ == "__main__":
    sys.exit(main())
