"""A ground client over UDP: what a pymavlink script does, for the ``airship`` tools and tests.

It speaks to the autopilot's listening port (127.0.0.1:14555 plus 10 per instance) from a port
of its own, so it runs beside MAVProxy or QGroundControl on 14550. Every wait can be counted
in simulated time: :attr:`sim_time` follows the ``time_boot_ms`` of the vehicle's messages.

It signs its traffic (MAVLink 2 signing, docs/signing.md) when a key is configured for the
vehicle it speaks to: the file named by ``AIRSHIP_SIGNING_KEY_FILE`` (``airship
--signing-key-file``), else the key ``airship signing setup`` stored for the vehicle's address
(:func:`ground_key_path`), as MAVProxy keeps a key per ``host:port`` in its signing.keys.

It can keep a telemetry log of its link, both directions, on the vehicle's clock (:class:`Tlog`,
:meth:`GroundClient.open_tlog`).
"""

from __future__ import annotations

import os
import socket
import struct
import sys
import time
from pathlib import Path

from airship.argtypes import MAX_PORT
from airship.io import mavlink as mav
from airship.mission.items import MissionItem

d = mav.dialect
GCS_LISTEN_PORT = 14555
MAX_INSTANCE = (MAX_PORT - GCS_LISTEN_PORT) // 10
"""The largest instance whose listening port (14555 + 10 N) is a UDP port."""
MAX_MISSION_ITEMS = 65535
"""The most items a MISSION_COUNT can announce (its count is a uint16)."""
KEY_FILE_ENV = "AIRSHIP_SIGNING_KEY_FILE"
CONFIGURED = "configured"
"""``signing_key`` of :class:`GroundClient`: the key configured for the vehicle, if any."""


def ground_key_path(port: int, host: str = "127.0.0.1") -> Path:
    """Where ``airship signing setup`` keeps the key of the vehicle listening at host:port
    (``$XDG_CONFIG_HOME/airship/signing/``, default ``~/.config``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.expanduser("~/.config")
    return Path(base) / "airship" / "signing" / f"{host}-{port}.json"


def configured_key(port: int) -> tuple[bytes | None, str]:
    """(key or None, what to say about it): the file of ``AIRSHIP_SIGNING_KEY_FILE`` if set,
    else the stored key of the vehicle at 127.0.0.1:``port`` (its last good version). A file
    that cannot be used gives no key and says why, never an exception."""
    from autopilot.link import store

    named = os.environ.get(KEY_FILE_ENV)
    if named:
        try:
            return store.read_key_file(named), ""
        except store.StoreError as exc:
            return None, f"{exc}; not signing"
    path = ground_key_path(port)
    if not path.exists() and not store.previous(path).exists():
        return None, ""
    key, _, note = store.load_key(path)
    return key, note


TLOG_LINK_RECEIVED = 0
"""Low two bits of a tlog timestamp: a packet the vehicle sent (MAVProxy's first link)."""
TLOG_LINK_SENT = 3
"""Low two bits of a tlog timestamp: a packet this station sent (MAVProxy's mark for them)."""
_TLOG_WITHHELD = frozenset({d.MAVLINK_MSG_ID_SETUP_SIGNING})


class Tlog:
    """A telemetry log (``.tlog``) of one link, both directions, on the vehicle's clock.

    The format MAVProxy writes and pymavlink's ``mavutil.mavlogfile`` reads: every packet as it
    went over the wire, in order, each preceded by its time as a big-endian uint64 of
    microseconds since the Unix epoch. As in MAVProxy (``LinkModule.master_send_callback`` and
    ``handle_msec_timestamp`` of ``mavproxy_link.py``), the low two bits of that time name the
    link: :data:`TLOG_LINK_RECEIVED` for what the vehicle sent, :data:`TLOG_LINK_SENT` for
    what the station sent; ``mavlogfile`` gives them back as a message's ``_link``.

    The time is ``epoch_us`` plus the simulated time the station knows (the vehicle's last
    ``time_boot_ms``), not the wall clock: a lockstep flight of 600 s flown in 10 s logs 600 s,
    and rates read from the log are per simulated second. ``epoch_us`` defaults to the wall
    clock when the log opens, in whole seconds, so that tools show the date of the flight and
    the simulation's t = 0 at that second. The time never goes back: a packet stamped with the
    time of the one before it that would read earlier through its link bits goes 4 us later.

    SETUP_SIGNING is never written: it carries the secret key, which the MAVLink signing guide
    says must not be exposed in log files (it is counted in :attr:`withheld`). Signed frames are
    kept as they were: a signature is no secret, pymavlink reads signed frames without a key,
    and MAVProxy's logs keep them too.
    """

    def __init__(self, path, epoch_us: int | None = None):
        self.epoch_us = int(time.time()) * 1_000_000 if epoch_us is None else int(epoch_us)
        self.file = open(path, "wb")
        self.written = 0
        self.withheld = 0
        self._last = 0

    def stamp(self, sim_time: float, link: int) -> int:
        """The timestamp of a packet at ``sim_time`` s on ``link``: never before the last."""
        base = max(self.epoch_us + int(round(sim_time * 1e6)), self._last) & ~3
        t = base | link
        if t < self._last:
            t += 4
        self._last = t
        return t

    def write(self, frame: bytes, msg_id: int, sim_time: float, link: int) -> None:
        if msg_id in _TLOG_WITHHELD:
            self.withheld += 1
            return
        self.file.write(struct.pack(">Q", self.stamp(sim_time, link)) + bytes(frame))
        self.written += 1

    def close(self) -> None:
        self.file.close()


class Timeout(RuntimeError):
    """The vehicle did not answer in time."""


class GroundClient:
    """One ground station (system 255, component 190 by default).

    ``signing_key``: 32 bytes to sign with, None not to sign, or :data:`CONFIGURED` (the
    default): the key :func:`configured_key` finds for the vehicle, if any (what it says about
    a damaged key file goes to stderr). The link id of its signatures is its port's low byte,
    so that two clients of one system and component are two streams to the vehicle.

    ``target_system``: the vehicle's system id (its SYSID_THISMAV); None (the default) takes
    it from the vehicle's HEARTBEAT (component 1, not a ground station), 1 until one arrives.
    Requests go to it and :attr:`sim_time` follows its messages.
    """

    def __init__(self, instance: int = 0, port: int | None = None, sysid: int = 255,
                 compid: int = 190, bind_port: int = 0, signing_key=CONFIGURED,
                 target_system: int | None = None):
        vehicle_port = port or GCS_LISTEN_PORT + 10 * instance
        if instance < 0 or not 1 <= vehicle_port <= MAX_PORT:
            raise ValueError(f"instance {instance}, port {vehicle_port}: not a vehicle's UDP "
                             f"port (1..{MAX_PORT})")
        self.signing_note = ""
        if isinstance(signing_key, str) and signing_key == CONFIGURED:
            signing_key, self.signing_note = configured_key(vehicle_port)
            if self.signing_note:
                print(f"airship: signing key: {self.signing_note}", file=sys.stderr)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # Room for what a fast lockstep flight sends between two takes (:meth:`drain`).
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", bind_port))
        self.codec = mav.Codec(src_system=sysid, src_component=compid, key=signing_key,
                               link_id=self.sock.getsockname()[1] & 0xFF)
        self.vehicle = ("127.0.0.1", vehicle_port)
        self.sim_time = 0.0
        self.target_system = 1 if target_system is None else target_system
        self._learn_target = target_system is None
        self.heartbeat = None
        self.texts: list[str] = []
        self._chunks: dict[int, dict[int, str]] = {}
        self.received: list = []   # everything, when :attr:`keep` is on
        self.keep = False
        self.reached: list[int] = []  # MISSION_ITEM_REACHED seqs, in arrival order
        self._last_beat = -1e9
        self.tlog: Tlog | None = None  # both directions, when open (:meth:`open_tlog`)
        self.last_datagram = b""  # as it came, for a second look (another key's check)

    def close(self) -> None:
        self.sock.close()
        self.close_tlog()

    def open_tlog(self, path, epoch_us: int | None = None) -> Tlog:
        """Log every packet sent and received from now on to ``path`` (:class:`Tlog`)."""
        self.close_tlog()
        self.tlog = Tlog(path, epoch_us)
        return self.tlog

    def close_tlog(self) -> None:
        if self.tlog is not None:
            self.tlog.close()
            self.tlog = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- wire --------------------------------------------------------------------------------
    def send(self, msg) -> None:
        frame = self.codec.encode(msg)
        self.sock.sendto(frame, self.vehicle)
        if self.tlog is not None:
            self.tlog.write(frame, msg.get_msgId(), self.sim_time, TLOG_LINK_SENT)

    def _beat(self) -> None:
        """A ground station's HEARTBEAT, at most once a second: the vehicle keeps streaming
        to stations it hears from (as MAVProxy and QGroundControl do)."""
        now = time.monotonic()
        if now - self._last_beat >= 1.0:
            self._last_beat = now
            try:
                self.send(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID,
                                                      0, 0, 0, 3))
            except OSError:
                pass

    def pump(self, timeout: float) -> list:
        """Heartbeat when due, then read one datagram (waiting at most ``timeout`` s): the
        messages in it, after this client has taken note of them."""
        self._beat()
        self.sock.settimeout(max(1e-3, timeout))
        try:
            data, _ = self.sock.recvfrom(65536)
        except (socket.timeout, BlockingIOError):
            return []
        except OSError:  # ICMP: nobody at the vehicle's port yet
            time.sleep(min(timeout, 0.05))
            return []
        return self._take(data)

    def drain(self, period: float, most: int = 10000) -> int:
        """Heartbeat when due, sleep ``period`` s, then take every datagram that came meanwhile
        (at most ``most``): how many. For following a fast flight: the vehicle's datagrams
        wait in the socket instead of waking this process one by one (on a machine whose
        cores the lockstep pair keeps busy, each wake-up takes a core from the pair)."""
        self._beat()
        time.sleep(period)
        self.sock.setblocking(False)
        n = 0
        while n < most:
            try:
                data, _ = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ICMP: nobody at the vehicle's port
                break
            self._take(data)
            n += 1
        return n

    def _take(self, data: bytes) -> list:
        """The messages of one datagram, after this client has taken note of them."""
        self.last_datagram = data
        msgs = self.codec.decode(data)
        for m in msgs:
            tb, kind = getattr(m, "time_boot_ms", None), m.get_type()
            if kind == "HEARTBEAT" and self._learn_target and m.get_srcComponent() == 1 \
                    and m.type != d.MAV_TYPE_GCS:
                self.target_system = m.get_srcSystem()
            if tb is not None and m.get_srcSystem() == self.target_system:
                self.sim_time = max(self.sim_time, tb * 1e-3)
            if self.tlog is not None:
                self.tlog.write(m.get_msgbuf(), m.get_msgId(), self.sim_time,
                                TLOG_LINK_RECEIVED)
            if kind == "HEARTBEAT" and m.get_srcComponent() == 1 and \
                    m.get_srcSystem() == self.target_system:
                self.heartbeat = m
            elif kind == "STATUSTEXT":
                self._text(m)
            elif kind == "MISSION_ITEM_REACHED":
                self.reached.append(m.seq)
        if self.keep:
            self.received.extend(msgs)
        return msgs

    def wait(self, kind: str, cond=None, timeout: float = 5.0, sim_timeout: float | None = None,
             poke=None):
        """The first message of type ``kind`` (satisfying ``cond``) within ``timeout`` wall s
        (or ``sim_timeout`` simulated s); ``poke`` is called every 0.5 s until then (a request
        to resend). Raises :class:`Timeout`."""
        end = time.monotonic() + timeout
        sim_end = None if sim_timeout is None else self.sim_time + sim_timeout
        next_poke = 0.0
        while True:
            now = time.monotonic()
            if poke is not None and now >= next_poke:
                poke()
                next_poke = now + 0.5
            for m in self.pump(min(0.1, max(0.0, end - now))):
                if m.get_type() == kind and (cond is None or cond(m)):
                    return m
            if sim_end is not None:
                if self.sim_time >= sim_end:
                    raise Timeout(f"no {kind} within {sim_timeout:g} s of simulated time")
                if time.monotonic() > end:
                    raise Timeout(f"no {kind} within {timeout:g} s (simulated "
                                  f"{self.sim_time:.1f} s)")
            elif time.monotonic() > end:
                raise Timeout(f"no {kind} from the vehicle within {timeout:g} s")

    def wait_heartbeat(self, timeout: float = 20.0):
        """Connect: poke the vehicle until its heartbeat arrives."""
        return self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                         and m.get_srcSystem() == self.target_system, timeout,
                         poke=lambda: self.send(d.MAVLink_heartbeat_message(
                             d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)))

    def wait_sim_time(self, t: float, timeout: float = 120.0) -> float:
        """Until the vehicle's clock reads ``t`` s (the flight goes on meanwhile)."""
        end = time.monotonic() + timeout
        while self.sim_time < t:
            if time.monotonic() > end:
                raise Timeout(f"simulated time stuck at {self.sim_time:.2f} s (< {t:g} s)")
            self.pump(0.1)
        return self.sim_time

    def _text(self, m) -> None:
        """Reassemble MAVLink 2 chunked STATUSTEXT (same id; a short chunk ends it)."""
        text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
        text = text.split("\x00", 1)[0]
        if not m.id:
            self.texts.append(text)
            return
        self._chunks.setdefault(m.id, {})[m.chunk_seq] = text
        if len(text) < mav.STATUSTEXT_LEN:
            parts = self._chunks.pop(m.id)
            self.texts.append("".join(parts[k] for k in sorted(parts)))

    # -- parameters --------------------------------------------------------------------------
    def param_list(self, timeout: float = 10.0) -> dict[str, float]:
        """Every parameter (name -> value), re-asking for missing indices."""
        got: dict[int, object] = {}
        count = None
        self.send(d.MAVLink_param_request_list_message(self.target_system, 1))
        end = time.monotonic() + timeout
        last = time.monotonic()
        while time.monotonic() < end:
            for m in self.pump(0.1):
                if m.get_type() == "PARAM_VALUE":
                    got[m.param_index] = m
                    count = m.param_count
                    last = time.monotonic()
            if count is not None and len(got) >= count:
                break
            if count is not None and time.monotonic() - last > 0.5:
                for i in sorted(set(range(count)) - set(got))[:20]:
                    self.send(d.MAVLink_param_request_read_message(self.target_system, 1, b"", i))
                last = time.monotonic()
        if count is None or len(got) < count:
            raise Timeout(f"parameter list incomplete: {len(got)} of {count}")
        return {m.param_id: m.param_value for _, m in sorted(got.items())}

    def param_get(self, name: str, timeout: float = 3.0) -> float:
        m = self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout,
                      poke=lambda: self.send(d.MAVLink_param_request_read_message(
                          self.target_system, 1, name.encode(), -1)))
        return m.param_value

    def param_set(self, name: str, value: float, timeout: float = 3.0) -> tuple[float, str]:
        """``(value in force, refusal text or '')``; the vehicle echoes every set.

        As fast as the vehicle answers: the echo ends the wait, and a refusal's STATUSTEXT
        has arrived by then (the vehicle sends it first, on the same socket).
        """
        n_texts = len(self.texts)
        m = self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout,
                      poke=lambda: self.send(d.MAVLink_param_set_message(
                          self.target_system, 1, name.encode(), float(value),
                          d.MAV_PARAM_TYPE_REAL32)))
        refusals = [t for t in self.texts[n_texts:] if "refused" in t and name in t]
        want = struct.unpack("<f", struct.pack("<f", float(value)))[0]  # PARAM_VALUE: float32
        ok = m.param_value == want
        return m.param_value, ("" if ok and not refusals else
                               (refusals[-1] if refusals else "value not taken"))

    # -- commands ----------------------------------------------------------------------------
    def command(self, cmd: int, *params: float, timeout: float = 3.0):
        """COMMAND_LONG, retried until its COMMAND_ACK; returns the ack."""
        p = list(params) + [0.0] * (7 - len(params))
        tries = [0]

        def send():
            self.send(d.MAVLink_command_long_message(self.target_system, 1, cmd,
                                                     min(tries[0], 255), *p))
            tries[0] += 1

        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout, poke=send)

    def arm(self, on: bool = True):
        return self.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if on else 0.0)

    def set_mode(self, mode: int):
        return self.command(d.MAV_CMD_DO_SET_MODE, float(d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                            float(mode))

    def message_rate(self, msg_id: int, hz: float, timeout: float = 3.0):
        """MAV_CMD_SET_MESSAGE_INTERVAL: the vehicle sends ``msg_id`` at ``hz`` (0 restores its
        default, a negative rate stops it); the COMMAND_ACK."""
        interval_us = 0.0 if hz == 0 else (-1.0 if hz < 0 else 1e6 / hz)
        return self.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), interval_us,
                            timeout=timeout)

    # -- missions ----------------------------------------------------------------------------
    def mission_upload(self, items: list[MissionItem], timeout: float = 10.0) -> int:
        """Upload ``items``; the MISSION_ACK type (MAV_MISSION_ACCEPTED = 0 on success).
        ValueError, before anything is sent, for more than :data:`MAX_MISSION_ITEMS`."""
        if len(items) > MAX_MISSION_ITEMS:
            raise ValueError(f"a mission of {len(items)} items: MAVLink counts at most "
                             f"{MAX_MISSION_ITEMS}")
        self.send(d.MAVLink_mission_count_message(self.target_system, 1, len(items), 0))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in self.pump(0.2):
                kind = m.get_type()
                if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and \
                        0 <= m.seq < len(items):
                    it = items[m.seq]
                    self.send(d.MAVLink_mission_item_int_message(
                        self.target_system, 1, m.seq, it.frame, it.command, 1 if m.seq == 0 else 0,
                        it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y,
                        it.z, 0))
                elif kind == "MISSION_ACK" and m.target_system in (0, self.codec.src_system):
                    return m.type
        raise Timeout("mission upload: no MISSION_ACK")

    def mission_download(self, timeout: float = 10.0) -> list[MissionItem]:
        count = self.wait("MISSION_COUNT", None, timeout,
                          poke=lambda: self.send(d.MAVLink_mission_request_list_message(
                              self.target_system, 1, 0))).count
        items = []
        for seq in range(count):
            m = self.wait("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, timeout,
                          poke=lambda s=seq: self.send(d.MAVLink_mission_request_int_message(
                              self.target_system, 1, s, 0)))
            items.append(MissionItem(m.command, m.frame, m.param1, m.param2, m.param3,
                                     m.param4, m.x, m.y, m.z, m.autocontinue))
        self.send(d.MAVLink_mission_ack_message(self.target_system, 1, d.MAV_MISSION_ACCEPTED, 0))
        return items

    def mission_clear(self, timeout: float = 5.0) -> int:
        return self.wait("MISSION_ACK", None, timeout,
                         poke=lambda: self.send(d.MAVLink_mission_clear_all_message(
                             self.target_system, 1, 0))).type
