"""The autopilot's ground-station link: what MAVProxy, QGroundControl, MAVSDK and pymavlink
scripts expect of a vehicle (docs/ground-stations.md).

- **Addressing.** One UDP socket, bound to 127.0.0.1:14555 (plus 10 per instance: where
  ``airship param``, ``mavproxy.py --master=udpout:127.0.0.1:14555`` or a second station can
  reach it). It streams to 127.0.0.1:14550 (plus 10 per instance) and to the stations that
  have spoken to it, at most ``GCS_STATIONS_MAX`` of them, each with its own rates
  (:mod:`autopilot.link.gcs_stations`), and answers each request to the address it came
  from only: COMMAND_ACK, a refusal's STATUSTEXT, PARAM_VALUE to a read, the mission
  protocol's replies. What the protocols broadcast stays broadcast: the new state after a
  command, what the vehicle says, PARAM_VALUE after a PARAM_SET (the parameter protocol: every
  station learns the change), MISSION_CURRENT. System ``SYSID_THISMAV`` (read at start),
  component 1, MAVLink 2.
- **Streams** (:mod:`autopilot.link.gcs_messages`), stamped with the simulation's time.
  MAV_CMD_SET_MESSAGE_INTERVAL changes one for the station that asks (-1 stops it, 0 restores
  the default); MAV_CMD_GET_MESSAGE_INTERVAL reads it back. In real time they run on the wall
  clock. In lockstep (:attr:`GcsLink.sim_clock`) a stream is due when its period has passed
  on the simulation's clock (the ``t_sim`` of :meth:`GcsLink.poll`) or on the wall clock,
  whichever comes first: a 4 Hz stream gives at least 4 samples a simulated second at any
  pace, and still 4 a wall second while simulated time stands (before arming, the SITL gone).
  HEARTBEAT alone keeps to the wall clock in lockstep too, at 1 Hz and at once on a change:
  it tells a station the link is alive (MAVLink's heartbeat protocol counts it in wall time),
  carries no sample of the flight, and at 100 times real time one a simulated second would be
  100 a second at the station.
- **Bounded work a poll.** A poll reads at most :data:`READ_BUDGET` datagrams (the rest wait
  for the next poll; ``read_deferred`` counts the polls that left some) and sends at most
  :data:`SEND_BUDGET` stream datagrams (a station's due streams in one), built of at most
  :data:`autopilot.link.gcs_stations.BUILD_BUDGET` messages (the most overdue first);
  stations whose streams do not fit come first at the next poll (round robin), a due
  HEARTBEAT is sent regardless. The control task's poll never waits on the ground.
- **Commands** (:mod:`autopilot.link.gcs_commands`), **MAVFTP** (:mod:`autopilot.link.gcs_ftp`),
  **parameters** (:mod:`autopilot.link.gcs_params`) and **missions**
  (:class:`autopilot.link.missions.MissionServer`, when one is given).
- **Signing** (MAVLink 2 message signing, docs/signing.md). With a key every frame sent is
  signed and the codec drops signed frames that fail the check. SETUP_SIGNING sets the key (all
  zeros: off) when it is signed with the key in force, or when there is no key yet (as
  ArduPilot takes it: before a key exists nothing on the link is authenticated, and this port
  is bound to loopback); the key is kept in ``key_path``. With ``SIGN_REQUIRE`` 1 only signed
  frames are acted on: unsigned, the signing specification's and ArduPilot's list
  (:data:`UNSIGNED_ALLOWED`: HEARTBEAT, RADIO_STATUS, RADIO) is taken, every other message is
  refused, counted and told to its sender (at most once a second), reads included (ArduPilot
  refuses them too; an unsigned PARAM_REQUEST_LIST would make the vehicle send its whole table
  to anyone, an unsigned MISSION_REQUEST_LIST would break into a signed upload). Only
  trusted traffic (signed, or anything while signing is not required) keeps a station heard
  for the ground-station failsafe and names where replies to a system go; the streams still
  go to every station in the table (telemetry is not secret, as ArduPilot's downlink), and a
  signed station outranks an unsigned one for a place in it. The signing timestamp is kept in
  ``key_path`` every :data:`SIGNING_KEEP_S` of wall time, off the control task, and when the
  link closes (:class:`autopilot.link.store.TimestampKeeper`).

This module holds the socket, the stations and the loop; the protocols are mixins of
:class:`GcsLink`, one module each.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from pathlib import Path

from airship.io import mavlink as mav
from airship.io import signing
from autopilot.flight.vehicle import MODE_NUMBERS, MODES, Say, Vehicle
from autopilot.link.gcs_commands import CommandProtocol
from autopilot.link.gcs_ftp import FtpProtocol
from autopilot.link.gcs_messages import VehicleMessages
from autopilot.link.gcs_params import ParamProtocol
from autopilot.link.gcs_stations import HEARTBEAT, PEER_TIMEOUT, StationTable, to_build
from autopilot.link import store

__all__ = ["GCS_PORT", "GCS_LISTEN_PORT", "PEER_TIMEOUT", "GcsLink", "mode_number"]

GCS_PORT = 14550
GCS_LISTEN_PORT = 14555  # where the link also listens: tools can speak to it with udpout
HOUSEKEEPING_S = 0.01  # s (wall) between checks of streams and timeouts when nothing arrives
REFUSAL_TEXT_PERIOD = 1.0  # s (wall): at most one STATUSTEXT a station about refused frames
SIGNING_KEEP_S = 60.0  # s (wall) between saves of the signing timestamp
READ_BUDGET = 16
"""Datagrams a poll reads at most (about 0.2 ms of decoding); the rest wait for the next."""
SEND_BUDGET = 8
"""Stream datagrams a poll sends at most, one a station (a due HEARTBEAT is always sent)."""
ROUTES_PER_STATION = 4
"""(system, component) routes kept per place in the table: the table bounds the routes."""

d = mav.dialect
_ADDRESSED = frozenset(("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "COMMAND_LONG",
                        "COMMAND_INT", "FILE_TRANSFER_PROTOCOL", "SETUP_SIGNING"))
"""Messages with a target system and component, acted on only when they name this vehicle."""
UNSIGNED_ALLOWED = frozenset(("HEARTBEAT", "RADIO_STATUS", "RADIO"))
"""Taken unsigned when SIGN_REQUIRE is 1: a station's presence and its radio's link quality
(the signing specification's example, ArduPilot's ``accept_unsigned_callback`` list)."""


class GcsLink(ParamProtocol, CommandProtocol, FtpProtocol, VehicleMessages):
    """The ground-station side of the autopilot; :meth:`poll` once per tick and when idle.

    Parameters
    ----------
    vehicle : Vehicle
    gcs_port : where the link sends unasked (127.0.0.1): the default peer.
    on_param_change : called with the full parameter dict after every accepted PARAM_SET.
    missions : a :class:`autopilot.link.missions.MissionServer`, or None; its words to one
        requester (refusals) go to that station only.
    notes : what the vehicle said at boot (:class:`Say`), told again to every new station.
    clock : the wall clock (s); replaceable for tests.
    signing_key, signing_timestamp : the MAVLink 2 signing key in force (None: none) and the
        signing timestamp to start from (:func:`autopilot.link.store.load_key`).
    key_path : where SETUP_SIGNING's key is kept (:func:`autopilot.link.store.save_key`);
        None: in memory only.
    writer : the process's :class:`autopilot.link.store.Writer`, for the signing timestamp
        (None: the link's own, :class:`autopilot.link.store.TimestampKeeper`).

    ``sim_clock``: set by the loop in lockstep; the streams then follow ``t_sim`` too (module
    doc). The system id is the vehicle's ``SYSID_THISMAV`` when the link is made (a change
    takes effect at the next start, as ArduPilot's).
    """

    def __init__(self, vehicle: Vehicle, gcs_port: int = GCS_PORT, bind_port: int = 0,
                 on_param_change=None, missions=None, notes=(), clock=time.monotonic,
                 signing_key: bytes | None = None, signing_timestamp: int = 0,
                 key_path: str | Path | None = None, writer=None):
        self.vehicle = vehicle
        self.sysid = int(vehicle.params["SYSID_THISMAV"])
        self.codec = mav.Codec(src_system=self.sysid, src_component=1, key=signing_key,
                               timestamp=signing_timestamp)
        self.key_path = key_path
        self._stamps = store.TimestampKeeper(key_path, SIGNING_KEEP_S, clock(), writer)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", bind_port))
        self.sock.setblocking(False)
        self.default_peer = ("127.0.0.1", gcs_port)
        self.stations = StationTable(self.default_peer)
        self.routes: dict[tuple[int, int], tuple] = {}
        self.on_param_change = on_param_change
        self.missions = missions
        if missions is not None:
            missions.reply_text = self._text_to_system
        self.clock = clock
        self.sim_clock = False
        self.refused = 0   # PARAM_SETs refused
        self.ignored = 0   # messages dropped for values nothing here can use
        self.own_frames = 0  # frames from this vehicle's own id, dropped (a loop, a reflector)
        self.read_deferred = 0     # polls that left datagrams waiting for the next one
        self.streams_deferred = 0  # station stream datagrams put off to a later poll
        self.refusals: dict[str, int] = {}   # frames refused for want of a signature, by type
        self._told_outsiders = -math.inf  # refusal texts to addresses outside the table
        self._asking: tuple | None = None  # ((system, component), address) being answered
        self.load, self._wake, self._wake_sim = 0.0, 0.0, math.inf
        self._turn = 0  # the station whose streams go first at the next poll
        self._t_sim: float | None = None
        self.time_boot_ms = 0
        self.notes: tuple[Say, ...] = tuple(notes)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()
        self._stamps.close(self.codec.key, self.codec.signing_timestamp)  # the last one kept

    # -- stations ----------------------------------------------------------------------------
    @property
    def peers(self) -> StationTable:
        """The stations' addresses (iterable, ``in``, ``len``): who gets the streams."""
        return self.stations

    @property
    def heard(self) -> dict:
        """Station address -> when trusted traffic last came from it (wall clock): the
        ground-station failsafe's stations."""
        return {s.addr: s.heard for s in self.stations.values() if s.heard is not None}

    @property
    def seen(self) -> dict:
        """Station address -> when any well-formed traffic last came from it."""
        return {s.addr: s.seen for s in self.stations.values() if s.seen is not None}

    def _bound(self) -> int:
        return int(self.vehicle.params["GCS_STATIONS_MAX"])

    def link_stats(self) -> dict:
        """The station table's and the budgets' counters (the autopilot's exit statistics)."""
        return {**self.stations.stats(), "stations_max": self._bound(),
                "read_deferred": self.read_deferred,
                "streams_deferred": self.streams_deferred, "routes": len(self.routes),
                "own_frames": self.own_frames}

    def _learn_route(self, src: tuple[int, int], addr) -> None:
        self.routes.pop(src, None)
        self.routes[src] = addr
        while len(self.routes) > ROUTES_PER_STATION * self._bound():
            del self.routes[next(iter(self.routes))]

    def _expire(self, now: float) -> None:
        gone = set(self.stations.expire(now, self._bound()))
        for src in [k for k, a in self.routes.items() if a in gone]:
            del self.routes[src]

    # -- sending -----------------------------------------------------------------------------
    def _send(self, msgs, to=None) -> None:
        """``msgs`` in one datagram to the address ``to``, or to every station (None)."""
        if msgs:
            self._send_data(self.codec.encode_datagram(msgs),
                            list(self.stations) if to is None else (to,))

    def _send_data(self, data: bytes, addrs) -> None:
        for addr in addrs:
            try:
                self.sock.sendto(data, addr)
            except OSError:
                pass  # nobody listening there: UDP, keep flying

    def statustext(self, severity: int, text: str, to=None) -> None:
        """A STATUSTEXT to the station at address ``to``, or to every station (None)."""
        self._send(self.codec.statustext(severity, text), to=to)

    def say(self, said) -> None:
        """What the vehicle says (:class:`Say`), to every station."""
        for severity, text in said:
            self.statustext(int(severity), text)

    def items_reached(self, seqs) -> None:
        """MISSION_ITEM_REACHED for each item reached, in order, to every station."""
        for seq in seqs:
            self._send([d.MAVLink_mission_item_reached_message(seq)])

    # -- the loop ----------------------------------------------------------------------------
    def poll(self, t_sim: float | None = None) -> None:
        """Answer what arrived (at most READ_BUDGET datagrams) and send the streams that are
        due (at most SEND_BUDGET datagrams).

        ``t_sim`` (s) stamps the streams and, with :attr:`sim_clock`, schedules them; None
        keeps the last one (no tick since).
        """
        if t_sim is not None:
            self.time_boot_ms = int(t_sim * 1000.0) & 0xFFFFFFFF
            self._t_sim = t_sim
        got = self._read()
        now = self.clock()
        sim = self._t_sim if self.sim_clock else None
        if not got and now < self._wake and (sim is None or sim < self._wake_sim):
            return  # nothing arrived and nothing is due: the control loop's common case
        self._wake = now + HOUSEKEEPING_S
        self._expire(now)
        if self._stamps.due(now):
            self._keep_timestamp(now)
        self._send(self._changes())  # a new mode, state or home: told at once
        if self.missions is not None:
            self._route(self.missions.poll(now))
        v = self.vehicle
        if self.missions is not None and self.missions.current != v.mission_current:
            self.missions.current = v.mission_current  # progress, not a jump: no callback
        self._streams(now, sim)

    def _read(self) -> bool:
        """Take at most READ_BUDGET datagrams; True when any came."""
        for k in range(READ_BUDGET):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return k > 0
            except OSError:
                return k > 0  # ICMP port unreachable from a peer that went away
            self._datagram(data, addr)
        if select.select([self.sock], [], [], 0)[0]:
            self.read_deferred += 1
        return True

    def _datagram(self, data: bytes, addr) -> None:
        msgs = self.codec.decode(data)
        if not msgs:
            return  # garbage: counted by the codec, and not a station
        own = (self.sysid, 1)
        theirs = [m for m in msgs
                  if (m.get_header().srcSystem, m.get_header().srcComponent) != own]
        if len(theirs) < len(msgs):
            # The vehicle's own frames coming back (a routing loop, or a stranger reflecting
            # its signed telemetry, which passes the signature check): never a station's word.
            self.own_frames += len(msgs) - len(theirs)
            msgs = theirs
            if not msgs:
                return
        now = self.clock()
        signing = self.codec.key is not None
        signed = signing and any(m.get_signed() for m in msgs)
        st, new = self.stations.admit(addr, now, self._bound(), signed, signing)
        if st is not None:
            st.seen = now
            st.signed = st.signed or signed
        if new:
            for severity, text in self.notes:  # what it said at boot, again
                self.statustext(int(severity), text, to=addr)
        for msg in msgs:
            if not self._admitted(msg, addr, now):
                continue
            h = msg.get_header()
            src = (h.srcSystem, h.srcComponent)
            if st is not None and (msg.get_signed() or not self.vehicle.params["SIGN_REQUIRE"]):
                st.heard = now
                self._learn_route(src, addr)
            try:
                self._handle(msg, addr, src)
            except (ValueError, TypeError, OverflowError, struct.error) as exc:
                # A well-formed packet with values nothing here can use: say so, fly on.
                self.ignored += 1
                self.statustext(d.MAV_SEVERITY_WARNING, f"{msg.get_type()} ignored: {exc}",
                                to=addr)

    def _streams(self, now: float, t_sim: float | None) -> None:
        """Each station's due streams, one datagram a station, at most SEND_BUDGET of them,
        from the station whose turn it is; a due HEARTBEAT goes out in any case. Stations
        due the same streams share one encoded datagram."""
        period = 1.0 / self.vehicle.params["SCHED_GCS_HZ"]
        stations = self.stations.values()
        n, budget, put_off = len(stations), SEND_BUDGET, None
        groups: dict[tuple, list] = {}
        start = self._turn % n
        turn = [stations[(start + k) % n] for k in range(n)]
        dues = [st.due(now, t_sim, period) for st in turn]
        allowed = to_build(turn, dues, now, t_sim)
        for k, st in enumerate(turn):
            due = [mid for mid in dues[k] if mid in allowed]
            if due and budget <= 0:
                self.streams_deferred += 1
                put_off = (start + k) % n if put_off is None else put_off
                due = [HEARTBEAT] if HEARTBEAT in due else []  # never starved
            elif due:
                budget -= 1
            if due:
                groups.setdefault(tuple(due), []).append(st)
        built: dict = {}
        for due, members in groups.items():
            msgs = [m for m in (self._sample(mid, built) for mid in due) if m is not None]
            if msgs:
                self._send_data(self.codec.encode_datagram(msgs), [s.addr for s in members])
            for st in members:
                st.sent(due, now, t_sim, period)
        wakes = [st.wake(t_sim) for st in stations]
        self._turn = put_off if put_off is not None else start + 1
        self._wake = min(self._wake, *(w for w, _ in wakes))
        self._wake_sim = min(s for _, s in wakes)

    def _sample(self, mid: int, built: dict):
        """The message ``mid`` describing the vehicle now, built once a poll for every
        station (None: nothing to say yet, or a state no field can carry: a diverged
        plant)."""
        if mid not in built:
            try:
                built[mid] = self._build(mid)
            except (ValueError, OverflowError, struct.error):
                built[mid] = None
        return built[mid]

    def _route(self, replies) -> None:
        """The mission server's messages: broadcast (no destination), or to the station of
        the (system, component) named, which is the sender while its request is answered; a
        destination with no known station is dropped, never broadcast."""
        for msg, dest in replies:
            if dest is None:
                self._send([msg])
                continue
            addr = self._address_of(tuple(dest))
            if addr is not None:
                self._send([msg], to=addr)

    def _address_of(self, src: tuple[int, int]):
        if self._asking is not None and self._asking[0] == src:
            return self._asking[1]
        return self.routes.get(src)

    def _text_to_system(self, severity: int, text: str, dest) -> None:
        """The mission server's words for one (system, component): to its station only."""
        addr = self._address_of(tuple(dest))
        if addr is not None:
            self.statustext(int(severity), text, to=addr)

    # -- signing -----------------------------------------------------------------------------
    def _admitted(self, msg, addr, now: float) -> bool:
        """Whether ``msg`` may be acted on: signed, or signing not required, or of
        :data:`UNSIGNED_ALLOWED` (SETUP_SIGNING decides for itself). A refusal is counted
        and told to the sender, at most once every :data:`REFUSAL_TEXT_PERIOD`."""
        mid = msg.get_type()
        if msg.get_signed() or not self.vehicle.params["SIGN_REQUIRE"] or \
                mid in UNSIGNED_ALLOWED or mid == "SETUP_SIGNING":
            return True
        why = "unsigned" if self.codec.key is not None else "no signing key set"
        self._refuse(mid, addr, now, f"{why}, SIGN_REQUIRE is 1")
        return False

    def _refuse(self, mid: str, addr, now: float, why: str) -> None:
        """Count a refused frame and tell its sender, at most once every
        REFUSAL_TEXT_PERIOD a station (and as often for all the addresses outside the table
        together: a flood of new addresses gets one text a second in all)."""
        self.refusals[mid] = self.refusals.get(mid, 0) + 1
        st = self.stations.get(addr)
        last = st.told if st is not None else self._told_outsiders
        if now - last < REFUSAL_TEXT_PERIOD:
            return
        if st is not None:
            st.told = now
        else:
            self._told_outsiders = now
        self.statustext(d.MAV_SEVERITY_WARNING,
                        f"{mid} refused: {why} ({sum(self.refusals.values())} refused)", to=addr)

    def _setup_signing(self, msg, addr) -> None:
        """SETUP_SIGNING: the new key (all zeros: signing off), kept before it is used, when
        the message is signed with the key in force or no key is set; said to every station
        in the new key's frames, so that the sender can see it took."""
        if self.codec.key is not None and not msg.get_signed():
            self._refuse("SETUP_SIGNING", addr, self.clock(),
                         "not signed with the vehicle's key")
            return
        key = signing.check_key(bytes(msg.secret_key))
        stamp = min(signing.TIMESTAMP_MAX, max(int(msg.initial_timestamp),
                                               self.codec.signing_timestamp,
                                               signing.clock_timestamp()))
        if self.key_path is not None:
            self._stamps.flush()  # a queued timestamp of the old key lands first
            try:
                store.save_key(self.key_path, key, stamp)
            except (OSError, ValueError) as exc:  # not kept: not used (ArduPilot's rule)
                self.statustext(d.MAV_SEVERITY_ERROR,
                                f"SETUP_SIGNING refused: key not saved: {exc}", to=addr)
                return
        self.codec.set_key(key, stamp)
        self.statustext(d.MAV_SEVERITY_NOTICE,
                        "Signing: key set, the link is signed" if key is not None
                        else "Signing: off")

    def _keep_timestamp(self, now: float) -> None:
        """The signing timestamp queued for ``key_path``, written off the poll; what could not
        be written since the last time said."""
        for path, why in self._stamps.keep(self.codec.key, self.codec.signing_timestamp, now):
            self.statustext(d.MAV_SEVERITY_ERROR, f"Signing timestamp not saved ({path}): {why}")

    def _link_errors(self) -> tuple[int, int]:
        """SYS_STATUS's ``errors_comm`` and ``errors_count1``: the frames the codec dropped
        (damaged, or signed and failing the check) with the vehicle's own frames coming back,
        and those refused for want of a signature."""
        c = self.codec
        dropped = c.bad + sum(getattr(c, r) for r in signing.REASONS) + self.own_frames
        return min(65535, dropped), min(65535, sum(self.refusals.values()))

    def signing_stats(self) -> dict:
        """What signing took and dropped (the codec's counters) and the refusals, by type."""
        c = self.codec.stats()
        return {"key": self.codec.key is not None,
                **{k: c[k] for k in ("signed", "unsigned", *signing.REASONS)},
                "refused_unsigned": dict(self.refusals)}

    # -- incoming ----------------------------------------------------------------------------
    def _for_us(self, msg) -> bool:
        """Addressed to this vehicle (SYSID_THISMAV, component 1) or broadcast."""
        return (msg.target_system in (0, self.sysid)
                and getattr(msg, "target_component", 0) in (0, 1))

    def _handle(self, msg, addr, src) -> None:
        mid = msg.get_type()
        if mid in _ADDRESSED and not self._for_us(msg):
            return
        if mid == "SETUP_SIGNING":
            self._setup_signing(msg, addr)
            return
        if mid in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            self._param_message(mid, msg, addr)
        elif mid in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(msg, addr)
        elif mid == "SET_MODE":
            if msg.target_system in (0, self.sysid):
                self._set_mode_message(msg, addr)
        elif mid == "MANUAL_CONTROL":
            if msg.target in (0, self.sysid):
                self.vehicle.set_manual(msg.x, msg.z, msg.r)
        elif mid == "PING" and msg.target_system == 0:
            # A ping request (common.xml): answer with its time and seq, to the sender.
            self._send([d.MAVLink_ping_message(msg.time_usec, msg.seq, src[0], src[1])],
                       to=addr)
        elif mid == "TIMESYNC" and msg.tc1 == 0:
            self._send([d.MAVLink_timesync_message(self.time_boot_ms * 1_000_000, msg.ts1)],
                       to=addr)
        elif mid == "FILE_TRANSFER_PROTOCOL":
            self._ftp_request(msg, addr, src)
        elif mid.startswith("MISSION_") and self.missions is not None:
            self._asking = (src, addr)
            try:
                self._route(self.missions.handle(msg, src, self.clock()))
            finally:
                self._asking = None


def mode_number(name: str) -> int:
    """The custom mode number of a mode name (MANUAL, HOLD, AUTO, ...); ValueError if none."""
    try:
        return MODE_NUMBERS[name.upper()]
    except KeyError:
        raise ValueError(f"unknown mode {name!r}: one of {', '.join(MODES.values())}") from None
