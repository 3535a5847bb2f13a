"""The autopilot's ground-station link: what MAVProxy, QGroundControl, MAVSDK and pymavlink
scripts expect of a vehicle (docs/ground-stations.md).

- **Addressing.** One UDP socket, bound to 127.0.0.1:14555 (plus 10 per instance: where
  ``airship param``, ``mavproxy.py --master=udpout:127.0.0.1:14555`` or a second station can
  reach it). It sends to 127.0.0.1:14550 (plus 10 per instance) and to every station that has
  spoken to it, and answers each request to the address it came from, so ``mavproxy.py
  --master=udpin:127.0.0.1:14550`` and QGroundControl connect with no flags. System 1,
  component 1, MAVLink 2.
- **Streams** on the wall clock, stamped with the simulation's time (``time_boot_ms``):
  HEARTBEAT and SYS_STATUS at 1 Hz, ATTITUDE, LOCAL_POSITION_NED, GLOBAL_POSITION_INT (geodetic
  from the HOME_* parameters), VFR_HUD, NAV_CONTROLLER_OUTPUT and SERVO_OUTPUT_RAW at
  SCHED_GCS_HZ, MISSION_CURRENT at 1 Hz. MAV_CMD_SET_MESSAGE_INTERVAL changes any of them
  (-1 stops it, 0 restores the default); MAV_CMD_GET_MESSAGE_INTERVAL reads it back.
- **Commands** (COMMAND_LONG and COMMAND_INT), each answered by a COMMAND_ACK to the sender:
  COMPONENT_ARM_DISARM, DO_SET_MODE (and the SET_MODE message), REQUEST_MESSAGE,
  REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION (MAVProxy still asks),
  SET/GET_MESSAGE_INTERVAL, DO_SET_MISSION_CURRENT. A refusal is DENIED (or
  TEMPORARILY_REJECTED) with a STATUSTEXT saying why; an unknown command is UNSUPPORTED.
- **Parameters** from the one table of ``params/table.py``: PARAM_REQUEST_LIST,
  PARAM_REQUEST_READ (by name and by index) and PARAM_SET, each answered with PARAM_VALUE
  (param_count, unique param_index). A refused set is answered with the unchanged value and a
  STATUSTEXT that says why; an accepted one takes effect at the next control tick and is saved
  (``on_param_change``). Integer parameters travel as MAV_PARAM_TYPE_INT32 with the value cast
  to float (PARAM_ENCODE_C_CAST).
- **Missions** through :class:`autopilot.link.missions.MissionServer` when one is given.
- **MAVFTP** is not offered: every FILE_TRANSFER_PROTOCOL request gets a NAK FileNotFound at
  once, so MAVProxy falls back to the parameter protocol instead of waiting 11 s.
"""

from __future__ import annotations

import math
import socket
import struct
import time

from airship.physics import frames
from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from autopilot.control.modes import home_of
from autopilot.flight.vehicle import AUTO, MODE_NUMBERS, MODES, Say, Vehicle
from params import table

GCS_PORT = 14550
GCS_LISTEN_PORT = 14555  # where the link also listens: tools can speak to it with udpout
HEARTBEAT_PERIOD = 1.0  # s, wall clock
PEER_TIMEOUT = 10.0  # s: a station not heard from this long gets no more streams
HOUSEKEEPING_S = 0.01  # s (wall) between checks of streams and timeouts when nothing arrives
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0  # 0.1.0, FIRMWARE_VERSION_TYPE_DEV

d = mav.dialect
CAPABILITIES = (d.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | d.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | d.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | d.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | d.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
SENSORS = (d.MAV_SYS_STATUS_SENSOR_3D_GYRO | d.MAV_SYS_STATUS_SENSOR_GPS
           | d.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
           | d.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | d.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | d.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
           | d.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | d.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
MAVFTP_NAK, MAVFTP_FILE_NOT_FOUND = 129, 10

# Streams: message id -> default period in s (None: SCHED_GCS_HZ).
DEFAULT_STREAMS = {
    d.MAVLINK_MSG_ID_HEARTBEAT: HEARTBEAT_PERIOD,
    d.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    d.MAVLINK_MSG_ID_ATTITUDE: None,
    d.MAVLINK_MSG_ID_LOCAL_POSITION_NED: None,
    d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: None,
    d.MAVLINK_MSG_ID_VFR_HUD: None,
    d.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: None,
    d.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: None,
    d.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}
OFFERED = set(DEFAULT_STREAMS) | {d.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                  d.MAVLINK_MSG_ID_HOME_POSITION}
"""Messages the link sends on request (REQUEST_MESSAGE) and at a set interval."""


def _param_type(p: table.Param) -> int:
    return d.MAV_PARAM_TYPE_INT32 if p.kind is int else d.MAV_PARAM_TYPE_REAL32


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0].strip()


def _for_us(msg) -> bool:
    """Addressed to this vehicle (system 1, component 1) or broadcast."""
    return msg.target_system in (0, 1) and getattr(msg, "target_component", 0) in (0, 1)


def _int16(x: float) -> int:
    return geo.clip_int(round(x), -32768, 32767)


class GcsLink:
    """The ground-station side of the autopilot; :meth:`poll` once per tick and when idle.

    Parameters
    ----------
    vehicle : Vehicle
    gcs_port : where the link sends unasked (127.0.0.1).
    on_param_change : called with the full parameter dict after every accepted PARAM_SET.
    missions : a :class:`autopilot.link.missions.MissionServer`, or None.
    notes : what the vehicle said at boot (:class:`Say`), told again to every new station.
    clock : the wall clock (s); replaceable for tests.
    """

    def __init__(self, vehicle: Vehicle, gcs_port: int = GCS_PORT, bind_port: int = 0,
                 on_param_change=None, missions=None, notes=(), clock=time.monotonic):
        self.vehicle = vehicle
        self.codec = mav.Codec(src_system=1, src_component=1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", bind_port))
        self.sock.setblocking(False)
        self.default_peer = ("127.0.0.1", gcs_port)
        self.peers = {self.default_peer}
        self.routes: dict[tuple[int, int], tuple] = {}
        self.on_param_change = on_param_change
        self.missions = missions
        self.clock = clock
        self.intervals: dict[int, float | None] = dict(DEFAULT_STREAMS)
        self.next_due: dict[int, float] = {}
        self.refused = 0   # PARAM_SETs refused
        self.ignored = 0   # messages dropped for values nothing here can use
        self.heard: dict[tuple, float] = {}
        self.load, self._wake = 0.0, 0.0  # cycle time / period (SYS_STATUS); next housekeeping
        self.time_boot_ms = 0
        self.notes: tuple[Say, ...] = tuple(notes)

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    # -- sending -----------------------------------------------------------------------------
    def _send(self, msgs, to=None) -> None:
        if not msgs:
            return
        data = self.codec.encode_datagram(msgs)
        for peer in ([to] if to is not None else list(self.peers)):
            try:
                self.sock.sendto(data, peer)
            except OSError:
                pass  # nobody listening there: UDP, keep flying

    def statustext(self, severity: int, text: str) -> None:
        self._send(self.codec.statustext(severity, text))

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
        """Answer what arrived and send the streams that are due.

        ``t_sim`` (s) stamps the streams; None keeps the last stamp (no tick since).
        """
        if t_sim is not None:
            self.time_boot_ms = int(t_sim * 1000.0) & 0xFFFFFFFF
        datagrams = self.codec.datagrams
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # ICMP port unreachable from a peer that went away
            msgs = self.codec.decode(data)
            if not msgs:
                continue  # garbage: counted by the codec, and not a station
            now = self.clock()
            if addr not in self.peers:
                for severity, text in self.notes:  # what it said at boot, again
                    self._send(self.codec.statustext(int(severity), text), to=addr)
            self.peers.add(addr)
            self.heard[addr] = now
            for msg in msgs:
                h = msg.get_header()
                self.routes[(h.srcSystem, h.srcComponent)] = addr
                try:
                    self._handle(msg, addr, (h.srcSystem, h.srcComponent))
                except (ValueError, TypeError, OverflowError, struct.error) as exc:
                    # A well-formed packet with values nothing here can use: say so, fly on.
                    self.ignored += 1
                    self._send(self.codec.statustext(
                        d.MAV_SEVERITY_WARNING, f"{msg.get_type()} ignored: {exc}"), to=addr)
        now = self.clock()
        if self.codec.datagrams == datagrams and now < self._wake:
            return  # nothing arrived and nothing is due: the control loop's common case
        self._wake = now + HOUSEKEEPING_S
        for addr, last in list(self.heard.items()):  # stations gone quiet stop getting streams
            if now - last > PEER_TIMEOUT:
                del self.heard[addr]
                if addr != self.default_peer:
                    self.peers.discard(addr)
        if self.missions is not None:
            self._route(self.missions.poll(now))
        v = self.vehicle
        if self.missions is not None and self.missions.current != v.mission_current:
            self.missions.current = v.mission_current  # progress, not a jump: no callback
        for mid, period in self.intervals.items():
            if period is None:
                period = 1.0 / v.params["SCHED_GCS_HZ"]
            if period < 0:
                continue
            due = self.next_due.get(mid, 0.0)
            if now >= due:
                self.next_due[mid] = due = max(due + period, now) if due else now + period
                try:
                    msg = self._build(mid)
                except (ValueError, OverflowError, struct.error):
                    msg = None  # a state no field can carry (a diverged plant): skip it
                if msg is not None:
                    self._send([msg])
            self._wake = min(self._wake, due)

    def _route(self, replies) -> None:
        for msg, dest in replies:
            self._send([msg], to=None if dest is None else self.routes.get(tuple(dest)))

    # -- incoming ----------------------------------------------------------------------------
    def _handle(self, msg, addr, src) -> None:
        mid = msg.get_type()
        if mid in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "FILE_TRANSFER_PROTOCOL") and \
                not _for_us(msg):
            return
        if mid == "PARAM_REQUEST_LIST":
            self._send([self._value(i) for i in range(len(table.TABLE))], to=addr)
        elif mid == "PARAM_REQUEST_READ":
            index = msg.param_index
            if index < 0:
                index = table.INDEX.get(_name(msg.param_id), -1)
            if 0 <= index < len(table.TABLE):
                self._send([self._value(index)], to=addr)
            else:
                self._send(self.codec.statustext(
                    d.MAV_SEVERITY_WARNING,
                    f"PARAM_REQUEST_READ: no parameter {_name(msg.param_id)!r} / {index}"),
                    to=addr)
        elif mid == "PARAM_SET":
            if _for_us(msg):
                self._set(_name(msg.param_id), msg.param_value)
        elif mid in ("COMMAND_LONG", "COMMAND_INT"):
            if _for_us(msg):
                self._command(msg, addr)
        elif mid == "SET_MODE":
            if msg.target_system in (0, 1):
                out = self.vehicle.set_mode(int(msg.custom_mode))
                if not out.ok:
                    self.statustext(d.MAV_SEVERITY_WARNING, out.text)
                self._send([self._build(d.MAVLINK_MSG_ID_HEARTBEAT)])
                self.say(out.said)
        elif mid == "MANUAL_CONTROL":
            if msg.target in (0, 1):
                self.vehicle.set_manual(msg.x, msg.z, msg.r)
        elif mid == "PING" and msg.target_system == 0:
            # A ping request (common.xml): answer with its time and seq, to the sender.
            self._send([d.MAVLink_ping_message(msg.time_usec, msg.seq, src[0], src[1])],
                       to=addr)
        elif mid == "TIMESYNC" and msg.tc1 == 0:
            self._send([d.MAVLink_timesync_message(self.time_boot_ms * 1_000_000, msg.ts1)],
                       to=addr)
        elif mid == "FILE_TRANSFER_PROTOCOL":
            self._ftp_nak(msg, addr, src)
        elif mid.startswith("MISSION_") and self.missions is not None:
            self._route(self.missions.handle(msg, src, self.clock()))

    # -- parameters --------------------------------------------------------------------------
    def _value(self, index: int):
        p = table.TABLE[index]
        return d.MAVLink_param_value_message(
            p.name.encode(), float(self.vehicle.params[p.name]), _param_type(p),
            len(table.TABLE), index)

    def _set(self, name: str, value: float) -> None:
        index = table.INDEX.get(name)
        if index is None:
            self.refused += 1
            self.statustext(d.MAV_SEVERITY_WARNING, f"PARAM_SET refused: no parameter {name!r}")
            return
        try:
            self.vehicle.set_params({**self.vehicle.params, name: value})
        except ValueError as exc:
            self.refused += 1
            self.statustext(d.MAV_SEVERITY_WARNING, f"PARAM_SET refused: {exc}")
        else:
            if self.on_param_change is not None:
                try:
                    self.on_param_change(self.vehicle.params)
                except OSError as exc:  # in force, but not kept: say so
                    self.statustext(d.MAV_SEVERITY_ERROR,
                                    f"PARAM_SET {name} in force but not saved: {exc.strerror}")
        # Accepted or not, every station hears the value in force (the protocol's rule).
        self._send([self._value(index)])

    # -- commands ----------------------------------------------------------------------------
    def _command(self, msg, addr) -> None:
        cmd = msg.command
        v = self.vehicle
        result, why, said = d.MAV_RESULT_ACCEPTED, "", ()
        if cmd == d.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1.0:
                ok, why, said = v.arm()
            elif msg.param1 == 0.0:
                ok, why, said = v.disarm()
            else:
                ok, why = False, f"ARM_DISARM: param1 must be 0 or 1, got {msg.param1:g}"
            result = d.MAV_RESULT_ACCEPTED if ok else (
                d.MAV_RESULT_TEMPORARILY_REJECTED if why.startswith("PreArm")
                else d.MAV_RESULT_DENIED)
        elif cmd == d.MAV_CMD_DO_SET_MODE:
            base = int(msg.param1) if math.isfinite(msg.param1) else 0
            custom = msg.param2 if math.isfinite(msg.param2) else -1.0
            if not base & d.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result, why = d.MAV_RESULT_DENIED, "DO_SET_MODE: only custom modes are used"
            elif custom != int(custom):
                result, why = d.MAV_RESULT_DENIED, f"DO_SET_MODE: mode {custom:g} not a number"
            else:
                ok, why, said = v.set_mode(int(custom))
                result = d.MAV_RESULT_ACCEPTED if ok else d.MAV_RESULT_DENIED
        elif cmd in (d.MAV_CMD_REQUEST_MESSAGE, d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                     d.MAV_CMD_GET_HOME_POSITION):
            mid = {d.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: d.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                   d.MAV_CMD_GET_HOME_POSITION: d.MAVLINK_MSG_ID_HOME_POSITION}.get(
                       cmd, int(msg.param1) if math.isfinite(msg.param1) else -1)
            reply = self._build(mid)
            if mid not in OFFERED:
                result, why = d.MAV_RESULT_DENIED, f"REQUEST_MESSAGE: message {mid} not offered"
            elif reply is None:
                result, why = (d.MAV_RESULT_TEMPORARILY_REJECTED,
                               f"REQUEST_MESSAGE: no data for message {mid} yet")
            else:
                self._ack(cmd, result, addr, msg)
                self._send([reply], to=addr)
                return
        elif cmd == d.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = int(msg.param1) if math.isfinite(msg.param1) else -1
            result, why = self._set_interval(mid, msg.param2)
        elif cmd == d.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(msg.param1) if math.isfinite(msg.param1) else -1
            if mid not in OFFERED:
                result, why = d.MAV_RESULT_DENIED, f"GET_MESSAGE_INTERVAL: {mid} not offered"
            else:
                self._ack(cmd, result, addr, msg)
                period = self.intervals.get(mid, -1.0)
                if period is None:
                    period = 1.0 / v.params["SCHED_GCS_HZ"]
                us = -1 if period < 0 else int(round(period * 1e6))
                self._send([d.MAVLink_message_interval_message(mid, us)], to=addr)
                return
        elif cmd == d.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(msg.param1) if math.isfinite(msg.param1) else -1
            ok = self.missions.set_current(seq) if self.missions is not None else True
            # The vehicle flies from that item afresh, also when it is the one being flown
            # (the server tells it only of a change).
            ok = ok and v.set_current(seq)
            if not ok:
                result, why = d.MAV_RESULT_DENIED, f"DO_SET_MISSION_CURRENT: no item {seq}"
            else:
                self._send([self._build(d.MAVLINK_MSG_ID_MISSION_CURRENT)])
        else:
            result, why = d.MAV_RESULT_UNSUPPORTED, ""  # stations probe: no text for each
        if result != d.MAV_RESULT_ACCEPTED and why:
            self._send(self.codec.statustext(d.MAV_SEVERITY_WARNING, why), to=addr)
        self._ack(cmd, result, addr, msg)
        if cmd in (d.MAV_CMD_COMPONENT_ARM_DISARM, d.MAV_CMD_DO_SET_MODE):
            self._send([self._build(d.MAVLINK_MSG_ID_HEARTBEAT)])  # the new state at once
        self.say(said)  # what the vehicle says about it, after the answer

    def _ack(self, cmd, result, addr, msg) -> None:
        h = msg.get_header()
        self._send([d.MAVLink_command_ack_message(cmd, result, 0, 0, h.srcSystem,
                                                  h.srcComponent)], to=addr)

    def _set_interval(self, mid: int, interval_us: float) -> tuple[int, str]:
        if mid not in OFFERED:
            return d.MAV_RESULT_DENIED, f"SET_MESSAGE_INTERVAL: message {mid} not offered"
        if interval_us == 0:
            self.intervals[mid] = DEFAULT_STREAMS.get(mid, -1.0)
        elif interval_us < 0:
            self.intervals[mid] = -1.0
        elif not math.isfinite(interval_us) or interval_us < 1e4:
            return d.MAV_RESULT_DENIED, "SET_MESSAGE_INTERVAL: at most 100 Hz"
        else:
            self.intervals[mid] = interval_us * 1e-6
        self.next_due.pop(mid, None)
        return d.MAV_RESULT_ACCEPTED, ""

    def _ftp_nak(self, msg, addr, src) -> None:
        req = bytes(msg.payload)
        seq = (req[0] | req[1] << 8) if len(req) >= 2 else 0
        payload = bytearray(251)
        payload[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        payload[2] = req[2] if len(req) > 2 else 0            # session
        payload[3] = MAVFTP_NAK                                # opcode
        payload[4] = 1                                         # size of the error data
        payload[5] = req[3] if len(req) > 3 else 0            # the refused opcode
        payload[12] = MAVFTP_FILE_NOT_FOUND
        self._send([d.MAVLink_file_transfer_protocol_message(0, src[0], src[1],
                                                             list(payload))], to=addr)

    # -- stream messages ---------------------------------------------------------------------
    def _build(self, mid: int):
        """The message ``mid`` describing the vehicle now, or None when it is not offered."""
        v = self.vehicle
        m, log = v.measurement, v.log
        if mid == d.MAVLINK_MSG_ID_HEARTBEAT:
            status = (d.MAV_STATE_CRITICAL if v.failsafe or v.gcs_lost else
                      d.MAV_STATE_ACTIVE if v.armed else d.MAV_STATE_STANDBY)
            return mav.heartbeat(v.mode, v.armed, status)
        if mid == d.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return d.MAVLink_autopilot_version_message(
                CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1)
        if mid == d.MAVLINK_MSG_ID_SYS_STATUS:
            health = 0 if (v.failsafe or m is None) else SENSORS
            return d.MAVLink_sys_status_message(
                SENSORS, SENSORS, health, min(1000, int(self.load * 1000)), 65535, -1, -1,
                0, 0, 0, 0, 0, 0)
        if mid == d.MAVLINK_MSG_ID_MISSION_CURRENT:
            if self.missions is not None:
                if not self.missions.items:
                    return self.missions.mission_current_msg()
                active = v.armed and v.mode == AUTO
                return self.missions.mission_current_msg(
                    mission_state=(d.MISSION_STATE_ACTIVE if active
                                   else d.MISSION_STATE_NOT_STARTED),
                    mission_mode=1 if active else 0)
            return d.MAVLink_mission_current_message(v.mission_current, len(v.mission), 0, 0)
        if mid == d.MAVLINK_MSG_ID_HOME_POSITION:
            home = home_of(v.params)
            return d.MAVLink_home_position_message(
                int(round(home.lat_deg * 1e7)), int(round(home.lon_deg * 1e7)),
                int(round(home.alt_m * 1e3)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0, 0)
        streams = (d.MAVLINK_MSG_ID_ATTITUDE, d.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, d.MAVLINK_MSG_ID_VFR_HUD,
                   d.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, d.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW)
        if mid not in streams:
            return None
        if m is None:
            return None  # nothing measured yet: offered, but nothing to say
        tb = int(m.t * 1000.0) & 0xFFFFFFFF  # uint32 ms: wraps after 49.7 days
        roll, pitch, yaw = frames.euler_from_quat(m.q)
        v_n = frames.ned_from_body(m.q, m.v_b)
        if mid == d.MAVLINK_MSG_ID_ATTITUDE:
            return d.MAVLink_attitude_message(tb, roll, pitch, yaw, *map(float, m.w_b))
        if mid == d.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return d.MAVLink_local_position_ned_message(tb, *map(float, m.p_n),
                                                        *map(float, v_n))
        hdg = math.degrees(yaw) % 360.0
        home = home_of(v.params)
        if mid == d.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            lat, lon, alt = geo.global_from_local(m.p_n, home)
            rel = geo.clip_int(round(-m.p_n[2] * 1e3), geo.INT32_MIN, geo.INT32_MAX)
            return d.MAVLink_global_position_int_message(
                tb, lat, lon, alt, rel, _int16(v_n[0] * 100), _int16(v_n[1] * 100),
                _int16(v_n[2] * 100), int(round(hdg * 100)) % 36000)
        if mid == d.MAVLINK_MSG_ID_VFR_HUD:
            cmd = v.cmd
            throttle = 100.0 * max(abs(cmd[0]), abs(cmd[1])) / max(abs(v.profile.thrust_max),
                                                                    1e-9)
            return d.MAVLink_vfr_hud_message(
                float(m.airspeed), float(math.hypot(v_n[0], v_n[1])), int(round(hdg)) % 360,
                int(min(100, round(throttle))), float(home.alt_m - m.p_n[2]), float(-v_n[2]))
        if mid == d.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT:
            if log is None:
                return d.MAVLink_nav_controller_output_message(0, 0, 0, 0, 0, 0, 0, 0)
            err = log.p_r - m.p_n
            bearing = math.degrees(math.atan2(err[1], err[0])) % 360.0
            return d.MAVLink_nav_controller_output_message(
                math.degrees(log.eta_d[0]), math.degrees(log.eta_d[1]),
                _int16(math.degrees(log.eta_d[2]) % 360.0), _int16(bearing),
                int(min(65535, math.hypot(err[0], err[1]))), float(-err[2]), 0.0,
                float(math.hypot(err[0], err[1])))
        # SERVO_OUTPUT_RAW: the normalised actuator commands as 1000..2000 us.
        norm, _ = mav.normalise_actuators(v.cmd, v.profile)
        pwm = [int(round(1500 + 500 * max(-1.0, min(1.0, float(u))))) for u in norm[:8]]
        pwm += [0] * (16 - len(pwm))
        return d.MAVLink_servo_output_raw_message(int(m.t * 1e6) & 0xFFFFFFFF, 0, *pwm)


def mode_number(name: str) -> int:
    """The custom mode number of a mode name (MANUAL, HOLD, AUTO, ...); ValueError if none."""
    try:
        return MODE_NUMBERS[name.upper()]
    except KeyError:
        raise ValueError(f"unknown mode {name!r}: one of {', '.join(MODES.values())}") from None
