"""The one pymavlink adapter: MAVLink 2, one dialect, the HIL wire format
(docs/sitl-interface.md).

Nothing else in the project imports ``pymavlink``: the wire version and the dialect are chosen
here, once. Why one module: pymavlink's dialect choice is process-global in ``mavutil``, and
keeping every use of the dialect (the codec, the HIL messages, their float32 rounding, the
ground messages) behind one import is what keeps it from drifting.

- **MAVLink 2** by importing ``pymavlink.dialects.v20.<dialect>`` directly (no process-global
  ``mavutil`` state). Tools that need ``mavutil`` connections get it from :func:`mavutil`, which
  sets ``MAVLINK20=1`` and this dialect before importing it.
- **Dialect ``all``**: pymavlink's union of the published dialects. It holds ``ardupilotmega``
  whole (same ids, same CRC extras, tested), so MAVProxy and ``mavutil`` in their default
  dialect decode everything but the newer services, and adds ``development.xml``'s standard
  modes (AVAILABLE_MODES, CURRENT_MODE) that QGroundControl reads. ``AOA_SSA`` (11020) of
  ``ardupilotmega`` is the only message in the installed pymavlink 2.4.50 that carries angle
  of attack and sideslip as float32 with a timestamp.
- **Two messages the dialect lacks**: COMPONENT_METADATA (397) and COMPONENT_INFORMATION
  (395) of ``common.xml``, which announce the parameter metadata to QGroundControl and MAVSDK,
  are written here from their definitions (the last section), so that every message the
  vehicle sends is encoded in this module.

Wire format (SITL -> autopilot, one UDP datagram per step; autopilot -> SITL, one message):
``ODOMETRY`` + ``AOA_SSA`` + ``AIRSPEED`` (+ ``HIL_STATE_QUATERNION`` for tools) and
``HIL_ACTUATOR_CONTROLS``. All control-relevant fields are float32. The sensors arrive as the
autopilot's :class:`airship.physics.state.Measurement`.

The in-process loop applies the same rounding as the wire with
:func:`wire_round_trip_measurement` and :func:`wire_round_trip_actuators`, inside compiled code
with :func:`wire_round_sensors` and :func:`wire_round_actuators`; tests prove them equal to real
encode + decode bit for bit. Their costs are in BENCHMARKS.md.
"""

from __future__ import annotations

import math
import operator
import os
import struct
import time

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import all as dialect

from airship.io import signing
from airship.physics import frames
from airship.mission.geodesy import HOME_ORIGIN, Home, global_from_ned, round_within
from airship.physics import state as S
from airship.physics.constants import DEG
from airship.physics.state import Measurement
from airship.physics.dynamics import N_ACT
from airship.physics.vehicle import VehicleProfile

DIALECT_NAME = "all"
WIRE_PROTOCOL_VERSION = dialect.WIRE_PROTOCOL_VERSION  # "2.0"
MAVError = dialect.MAVError

# Constants the project needs, re-exported so that nobody else imports the dialect.
MAV_TYPE_AIRSHIP = dialect.MAV_TYPE_AIRSHIP
MAV_AUTOPILOT_GENERIC = dialect.MAV_AUTOPILOT_GENERIC
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED = dialect.MAV_MODE_FLAG_SAFETY_ARMED
MAV_MODE_FLAG_HIL_ENABLED = dialect.MAV_MODE_FLAG_HIL_ENABLED
MAV_STATE_STANDBY = dialect.MAV_STATE_STANDBY
MAV_STATE_ACTIVE = dialect.MAV_STATE_ACTIVE
MAV_FRAME_LOCAL_NED = dialect.MAV_FRAME_LOCAL_NED
MAV_FRAME_BODY_FRD = dialect.MAV_FRAME_BODY_FRD
HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP = dialect.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
MAV_SEVERITY_EMERGENCY = dialect.MAV_SEVERITY_EMERGENCY
MAV_SEVERITY_CRITICAL = dialect.MAV_SEVERITY_CRITICAL
MAV_SEVERITY_ERROR = dialect.MAV_SEVERITY_ERROR
MAV_SEVERITY_WARNING = dialect.MAV_SEVERITY_WARNING
MAV_SEVERITY_NOTICE = dialect.MAV_SEVERITY_NOTICE
MAV_SEVERITY_INFO = dialect.MAV_SEVERITY_INFO
MAV_SEVERITY_DEBUG = dialect.MAV_SEVERITY_DEBUG

IFLAG_SIGNED = dialect.MAVLINK_IFLAG_SIGNED  # incompat_flags bit of a signed frame
MSG_ID_HEARTBEAT = dialect.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_STATUSTEXT = dialect.MAVLINK_MSG_ID_STATUSTEXT
MSG_ID_ODOMETRY = dialect.MAVLINK_MSG_ID_ODOMETRY
MSG_ID_HIL_STATE_QUATERNION = dialect.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
MSG_ID_AOA_SSA = dialect.MAVLINK_MSG_ID_AOA_SSA
MSG_ID_AIRSPEED = dialect.MAVLINK_MSG_ID_AIRSPEED
MSG_ID_HIL_ACTUATOR_CONTROLS = dialect.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS


SITL_PORT = 5501
"""UDP port the SITL listens on (plus 10 per instance)."""
AUTOPILOT_PORT = 5502
"""UDP port the autopilot's HIL link listens on (plus 10 per instance)."""


def hil_ports(instance: int) -> tuple[int, int]:
    """(SITL port, autopilot HIL port) of instance N, on 127.0.0.1."""
    if instance < 0:
        raise ValueError(f"instance must be >= 0, got {instance}")
    return SITL_PORT + 10 * instance, AUTOPILOT_PORT + 10 * instance


def default_sysid(instance: int) -> int:
    """The MAVLink system id of instance N when nothing else sets it (SYSID_THISMAV): 1 + N,
    wrapping within 1..255. The autopilot takes it and the SITL publishes its truth under it."""
    return 1 + instance % 255


STATUSTEXT_LEN = 50
"""Characters in one STATUSTEXT chunk (char[50])."""

N_CONTROLS = 16
"""Channels of HIL_ACTUATOR_CONTROLS; channels N_ACT.. are sent as 0 and ignored."""

_V1 = dialect.PROTOCOL_MARKER_V1
_V2 = dialect.PROTOCOL_MARKER_V2
_IFLAG_SIGNED = dialect.MAVLINK_IFLAG_SIGNED
_SIGNATURE_LEN = dialect.MAVLINK_SIGNATURE_BLOCK_LEN
_F_SENSORS = struct.Struct("<16f")  # the float32 fields of ODOMETRY, AIRSPEED and AOA_SSA
_F_ACT = struct.Struct(f"<{N_ACT}f")
_NO_COVARIANCE = [math.nan] * 21  # ODOMETRY: NaN marks an unknown covariance
_INT16_MAX = 32767
_UINT16_MAX = 65535
TIME_USEC_MAX = 2**64 - 1  # time_usec is uint64
_F32_OVERFLOW = 2.0**128 - 2.0**103  # the smallest magnitude that rounds to float32 infinity


def mavutil():
    """``pymavlink.mavutil`` set to MAVLink 2 and this module's dialect.

    For tools that need ``mavutil`` connections (UDP endpoints, log readers). Importing
    ``mavutil`` anywhere else would let its process-global dialect drift.
    """
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil as mu

    mu.set_dialect(DIALECT_NAME)
    return mu


def enum_name(enum: str, value: int) -> str | None:
    """The name of ``value`` in the dialect's enum ``enum`` without its prefix
    (``enum_name("MAV_CMD", 22)`` is ``"NAV_TAKEOFF"``), or None when there is none."""
    entry = dialect.enums.get(enum, {}).get(value)
    if entry is None or entry.name.endswith("_ENUM_END"):
        return None
    return entry.name.removeprefix(enum + "_")


# ---------------------------------------------------------------------------------------------
# Codec: one MAVLink instance per link.


class Codec:
    """Encoder and decoder of one MAVLink 2 link, signed when it has a key.

    Parameters
    ----------
    src_system, src_component : int
        Ids written into every encoded packet (1..255).
    key : bytes or None
        The 32-byte secret key of MAVLink 2 signing (:mod:`airship.io.signing`); None or all
        zeros: no signing. With a key every packet sent is signed and every signed packet
        received is checked (signature, then its stream's timestamp): one that fails is
        counted by reason and dropped, the others come back with ``get_signed()`` true.
        Unsigned packets still come back (``get_signed()`` false): what to take unsigned is
        the link's decision. Without a key a signed packet is taken as an unsigned one (its
        signature cannot be checked), as the C library does.
    link_id : int
        The link id written into the signatures (0..255).
    timestamp : int
        A signing timestamp to start from (stored, or SETUP_SIGNING's); the clock's when later.
    clock : the Unix clock (s) of the signing timestamps; replaceable for tests.

    Attributes
    ----------
    Counters, never reset:

    datagrams : datagrams given to :meth:`decode`.
    empty : empty datagrams among them.
    received : messages decoded and returned.
    bad : runs of bytes dropped (garbage, bad CRC, truncated or unknown-id frames); one run is
        the bytes between two accepted frames or a datagram's ends.
    bad_bytes : bytes in those runs.
    lost : packets missing by sequence number (gaps of 1..127 per source system/component).
    signed : packets taken with a good signature (with a key).
    unsigned : packets taken without one while the link has a key.
    bad_signature, replayed, stale, too_many_streams : signed packets dropped, by reason
        (:data:`airship.io.signing.REASONS`); not in ``bad``: they were well-formed frames.
    """

    def __init__(self, src_system: int = 1, src_component: int = 1, key: bytes | None = None,
                 link_id: int = 0, timestamp: int = 0, clock=time.time):
        for name, v in (("src_system", src_system), ("src_component", src_component)):
            if not isinstance(v, int) or not 1 <= v <= 255:
                raise ValueError(f"{name} must be an integer in 1..255, got {v!r}")
        if not isinstance(link_id, int) or not 0 <= link_id <= 255:
            raise ValueError(f"link_id must be an integer in 0..255, got {link_id!r}")
        self._mav = dialect.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        # Decoding has its own instance, never given the key: pymavlink's own signature check
        # is not used (see airship.io.signing for why), nor its refusal of unsigned packets.
        self._rx = dialect.MAVLink(None)
        self._mav.signing.link_id = link_id
        self._clock = clock
        self._verifier: signing.Verifier | None = None
        self._last_seq: dict[tuple[int, int], int] = {}
        self._text_id = 0
        self.datagrams = 0
        self.empty = 0
        self.received = 0
        self.bad = 0
        self.bad_bytes = 0
        self.lost = 0
        self.signed = 0
        self.unsigned = 0
        for reason in signing.REASONS:
            setattr(self, reason, 0)
        self.set_key(key, timestamp)

    @property
    def src_system(self) -> int:
        return self._mav.srcSystem

    @property
    def src_component(self) -> int:
        return self._mav.srcComponent

    @property
    def next_seq(self) -> int:
        """The sequence number of the next packet encoded."""
        return self._mav.seq

    def advance_seq(self, packets: int) -> None:
        """Count ``packets`` framed elsewhere (:mod:`airship.io.hil_wire`) from ``next_seq``."""
        self._mav.seq = (self._mav.seq + packets) & 0xFF

    def stats(self) -> dict[str, int]:
        """The counters, for logs and link health."""
        return {k: getattr(self, k) for k in
                ("datagrams", "empty", "received", "bad", "bad_bytes", "lost", "signed",
                 "unsigned", *signing.REASONS)}

    # -- signing ----------------------------------------------------------------------------
    def set_key(self, key: bytes | None, timestamp: int = 0) -> None:
        """Sign with ``key`` from now on (None or all zeros: stop signing); ValueError for a
        key that is not 32 bytes. The timestamp never goes back: it starts at the largest of
        ``timestamp``, the clock and the one in use. Streams heard under the old key are
        forgotten."""
        key = signing.check_key(key)
        sig = self._mav.signing
        if key is None:
            self._verifier = None
            sig.secret_key, sig.sign_outgoing = None, False
            return
        old = self._verifier
        if old is not None and old.key == key:  # the same key again: keep its streams
            old.timestamp = min(signing.TIMESTAMP_MAX, max(old.timestamp, int(timestamp)))
            return
        start = max(int(timestamp), 0 if old is None else old.timestamp)
        self._verifier = signing.Verifier(key, start, self._clock)
        sig.secret_key, sig.sign_outgoing = key, True

    @property
    def key(self) -> bytes | None:
        """The signing key in use, or None."""
        return None if self._verifier is None else self._verifier.key

    @property
    def signing_timestamp(self) -> int:
        """This end's signing timestamp (0 without a key), for a store to keep."""
        return 0 if self._verifier is None else self._verifier.now()

    # -- encoding ---------------------------------------------------------------------------
    def encode(self, msg) -> bytes:
        """One MAVLink 2 packet (starts with 0xFD) with this link's ids and next sequence,
        signed when the link has a key."""
        if self._verifier is not None:
            self._mav.signing.timestamp = self._verifier.next_timestamp()
        buf = bytes(msg.pack(self._mav))
        self._mav.seq = (self._mav.seq + 1) & 0xFF
        return buf

    def encode_datagram(self, msgs) -> bytes:
        """Several messages in one datagram (the sensor set of one step)."""
        return b"".join(self.encode(m) for m in msgs)

    def statustext(self, severity: int, text: str) -> list:
        """STATUSTEXT messages for ``text``, with a fresh chunk id when it needs chunks."""
        if len(text.encode("ascii", errors="replace")) > STATUSTEXT_LEN:
            self._text_id = self._text_id % 65535 + 1
            return statustext(severity, text, self._text_id)
        return statustext(severity, text)

    # -- decoding ---------------------------------------------------------------------------
    def decode(self, datagram: bytes) -> list:
        """Every valid message in one datagram; malformed input is counted and dropped.

        Never raises on a byte string. Each datagram is framed on its own: a partial frame at
        the end is dropped, not carried into the next datagram (UDP keeps datagrams whole).
        After a frame fails (bad CRC, bad length, unknown id, truncated), scanning resumes one
        byte after its start marker, so a valid packet behind a corrupted one still decodes.
        (``MAVLink.parse_buffer`` in robust mode would instead consume the corrupted frame's
        claimed length, swallowing the packets behind it, and keep partial frames across
        datagrams; each candidate frame goes to ``MAVLink.decode``, the function
        ``parse_buffer`` itself calls, which checks the CRC and unpacks.)
        """
        self.datagrams += 1
        buf = bytes(memoryview(datagram))  # bytes-like only: bytes(5) would be 5 zeros
        n = len(buf)
        if n == 0:
            self.empty += 1
            return []
        out = []
        i = 0
        run = 0
        while i < n:
            b = buf[i]
            if b != _V2 and b != _V1:
                j = _next_marker(buf, i, n)
                run += j - i
                i = j
                continue
            length = _frame_length(buf, i, n)
            m = None
            if length and i + length <= n:
                m = self._decode_frame(buf[i:i + length])
            if m is None:
                run += 1
                i += 1
                continue
            if run:
                self.bad += 1
                self.bad_bytes += run
                run = 0
            i += length
            if self._verifier is not None and not self._authentic(m, buf[i - length:i]):
                continue  # a well-formed frame, dropped whole: counted by reason
            self._count_seq(m)
            out.append(m)
        if run:
            self.bad += 1
            self.bad_bytes += run
        self.received += len(out)
        return out

    def _decode_frame(self, frame: bytes):
        try:
            m = self._rx.decode(bytearray(frame))
        except Exception:  # the network edge: any failure of any kind is a bad frame
            return None
        if isinstance(m, dialect.MAVLink_unknown):
            return None  # unknown id: pymavlink returns it without checking the CRC
        return m

    def _authentic(self, m, frame: bytes) -> bool:
        """With a key: False (counted by reason) for a signed frame that fails the check; a
        genuine one is marked signed, an unsigned one counted and taken."""
        if frame[0] != _V2 or not frame[2] & _IFLAG_SIGNED:
            self.unsigned += 1
            return True
        h = m.get_header()
        reason = self._verifier.check(frame, h.srcSystem, h.srcComponent)
        if reason is not None:
            setattr(self, reason, getattr(self, reason) + 1)
            return False
        m._signed = True  # pymavlink's own flag: get_signed()
        m._link_id = frame[-signing.SIGNATURE_LEN]
        self.signed += 1
        return True

    def _count_seq(self, m) -> None:
        h = m.get_header()
        self.count_sequence(h.srcSystem, h.srcComponent, h.seq)

    def count_sequence(self, src_system: int, src_component: int, seq: int,
                       last: int | None = None, lost_between: int = 0) -> None:
        """Take note of a packet's sequence number (the ``lost`` counter), or of a run of
        packets from one source, ``seq`` to ``last`` with ``lost_between`` missing inside; for
        decoders that frame packets themselves (:mod:`airship.io.hil_wire`)."""
        key = (src_system, src_component)
        prev = self._last_seq.get(key)
        if prev is not None:
            gap = (seq - prev - 1) & 0xFF
            if gap < 128:  # larger: a duplicate, a reordering or a restarted peer
                self.lost += gap
        self.lost += lost_between
        self._last_seq[key] = seq if last is None else last


def _next_marker(buf: bytes, i: int, n: int) -> int:
    j2 = buf.find(b"\xfd", i)
    j1 = buf.find(b"\xfe", i)
    if j1 < 0:
        return n if j2 < 0 else j2
    return j1 if j2 < 0 else min(j1, j2)


def _frame_length(buf: bytes, i: int, n: int) -> int:
    """Length of the frame starting at ``buf[i]`` from its header, 0 if it cannot be one."""
    if buf[i] == _V2:
        if i + 3 > n:
            return 0
        flags = buf[i + 2]
        if flags & ~_IFLAG_SIGNED:
            return 0  # unknown incompatibility flag: cannot be parsed (MAVLink 2 rule)
        return 10 + buf[i + 1] + 2 + (_SIGNATURE_LEN if flags & _IFLAG_SIGNED else 0)
    if i + 2 > n:
        return 0
    return 6 + buf[i + 1] + 2


# ---------------------------------------------------------------------------------------------
# Time and position conversions at the edge.


def usec(t: float) -> int:
    """Simulated time, s -> time_usec (us, rounded to the nearest microsecond)."""
    if not math.isfinite(t) or t < 0.0:
        raise ValueError(f"time must be finite and >= 0, got {t!r}")
    return int(round(t * 1e6))


def _check_usec(time_usec) -> int:
    tu = operator.index(time_usec)
    if not 0 <= tu <= TIME_USEC_MAX:
        raise ValueError(f"time_usec must be in 0..2^64-1, got {tu}")
    return tu


def _vec(a, n: int, name: str) -> list:
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    return a.tolist()


# ---------------------------------------------------------------------------------------------
# SITL -> autopilot: sensors.


def _sensor_values(p_n, q, v_b, w_b, airspeed, alpha, beta) -> tuple[list, bytes]:
    """The 16 float32 wire values (angles in deg) as float64, validated, and their packing."""
    vals = [*_vec(p_n, 3, "p_n"), *_vec(q, 4, "q"), *_vec(v_b, 3, "v_b"), *_vec(w_b, 3, "w_b"),
            float(airspeed), float(alpha) / DEG, float(beta) / DEG]
    if not all(map(math.isfinite, vals)):
        raise ValueError(f"sensor values must be finite, got {vals}")
    try:
        packed = _F_SENSORS.pack(*vals)
    except OverflowError:
        raise ValueError(f"sensor values exceed the float32 range: {vals}") from None
    return vals, packed


def _measurement(time_usec: int, v) -> Measurement:
    """The measurement of the 16 wire values (ODOMETRY order, airspeed, AOA deg, SSA deg):
    float64 holding float32 values, the quaternion as sent (not renormalised)."""
    return Measurement.of(np.array([time_usec / 1e6, *v[0:14], v[14] * DEG, v[15] * DEG]))


@njit(cache=True)
def state_fields(north, east, down, q, vx_b, vy_b, vz_b, airspeed, lat0, lon0, alt0):
    """HIL_STATE_QUATERNION's integer fields of a sensor sample (float64 values): (lat, lon,
    alt, vx, vy, vz, airspeed) in degE7, mm and cm/s, each clipped to its type."""
    lat, lon, alt = global_from_ned(north, east, down, lat0, lon0, alt0)
    v = frames.to_ned(frames.rotation(q), (vx_b, vy_b, vz_b))
    lo, hi = -_INT16_MAX - 1.0, float(_INT16_MAX)
    return (lat, lon, alt, round_within(v[0] * 100.0, lo, hi),
            round_within(v[1] * 100.0, lo, hi), round_within(v[2] * 100.0, lo, hi),
            round_within(airspeed * 100.0, 0.0, float(_UINT16_MAX)))


def encode_sensors(time_usec: int, p_n, q, v_b, w_b, airspeed: float, alpha: float,
                   beta: float, home: Home = HOME_ORIGIN) -> list:
    """The sensor messages of one step: ODOMETRY, AOA_SSA, AIRSPEED, HIL_STATE_QUATERNION.

    Parameters
    ----------
    time_usec : int
        Simulated time, us (see :func:`usec`); ODOMETRY, AOA_SSA and HIL_STATE_QUATERNION carry
        it, AIRSPEED has no time field and belongs to the datagram it travels in.
    p_n : (3,) m, NED.  q : (4,) body to NED, scalar first.  v_b : (3,) m/s, body axes.
    w_b : (3,) rad/s.  airspeed : m/s (true).  alpha, beta : rad.
    home : Home
        Origin of the flat-earth lat/lon/alt of HIL_STATE_QUATERNION (tools only).

    Raises ValueError for non-finite values, values beyond float32 range, or bad shapes.
    Send them as one datagram (:meth:`Codec.encode_datagram`).
    """
    tu = _check_usec(time_usec)
    v, _ = _sensor_values(p_n, q, v_b, w_b, airspeed, alpha, beta)
    odometry = dialect.MAVLink_odometry_message(
        tu, MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD, v[0], v[1], v[2], v[3:7],
        v[7], v[8], v[9], v[10], v[11], v[12], _NO_COVARIANCE, _NO_COVARIANCE,
        0, dialect.MAV_ESTIMATOR_TYPE_UNKNOWN, 0,
    )
    aoa_ssa = dialect.MAVLink_aoa_ssa_message(tu, v[14], v[15])
    air = dialect.MAVLink_airspeed_message(0, v[13], _INT16_MAX, math.nan,
                                           dialect.AIRSPEED_SENSOR_USING)
    lat, lon, alt, vx, vy, vz, tas = state_fields(v[0], v[1], v[2], np.array(v[3:7]), v[7],
                                                  v[8], v[9], v[13], home.lat_deg,
                                                  home.lon_deg, home.alt_m)
    state = dialect.MAVLink_hil_state_quaternion_message(
        tu, v[3:7], v[10], v[11], v[12], lat, lon, alt, vx, vy, vz, tas, tas, 0, 0, 0,
    )
    return [odometry, aoa_ssa, air, state]


def decode_sensors(messages) -> Measurement | None:
    """The measurement in ``messages`` (one datagram's decode), or None.

    Uses the last ODOMETRY with frame LOCAL_NED / child BODY_FRD, the last AOA_SSA (which must
    carry the same time_usec) and the last AIRSPEED. None when one is missing, the times
    disagree or a value is not finite. HIL_STATE_QUATERNION is for tools and is ignored.
    """
    odometry = aoa_ssa = air = None
    for m in messages:
        mid = m.get_msgId()
        if mid == MSG_ID_ODOMETRY:
            if m.frame_id == MAV_FRAME_LOCAL_NED and m.child_frame_id == MAV_FRAME_BODY_FRD:
                odometry = m
        elif mid == MSG_ID_AOA_SSA:
            aoa_ssa = m
        elif mid == MSG_ID_AIRSPEED:
            air = m
    if odometry is None or aoa_ssa is None or air is None:
        return None
    if aoa_ssa.time_usec != odometry.time_usec:
        return None
    o = odometry
    v = [o.x, o.y, o.z, *o.q, o.vx, o.vy, o.vz, o.rollspeed, o.pitchspeed, o.yawspeed,
         air.airspeed, aoa_ssa.AOA, aoa_ssa.SSA]
    if not all(map(math.isfinite, v)):
        return None
    return _measurement(o.time_usec, v)


def wire_round_trip_measurement(time_usec: int, p_n, q, v_b, w_b, airspeed: float,
                                alpha: float, beta: float) -> Measurement:
    """What the autopilot sees after encode_sensors -> Codec -> decode_sensors, fast.

    Same arguments and errors as :func:`encode_sensors` (no home: position travels in
    ODOMETRY). Equal bit for bit to the real path (tested).
    """
    tu = _check_usec(time_usec)
    _, packed = _sensor_values(p_n, q, v_b, w_b, airspeed, alpha, beta)
    return _measurement(tu, _F_SENSORS.unpack(packed))


@njit(cache=True)
def wire_round_sensors(v) -> bool:
    """In place, compiled: the sensor sample ``v`` (the ``S_*`` layout) as
    :func:`wire_round_trip_measurement` gives it, its time left alone.

    Every value after the time becomes its float32 wire value (angles through degrees), as
    float64. Returns False, leaving ``v`` unspecified, where :func:`encode_sensors` raises (a
    non-finite value or one beyond the float32 range).
    """
    v[S.S_ALPHA] = v[S.S_ALPHA] / DEG
    v[S.S_BETA] = v[S.S_BETA] / DEG
    for i in range(S.S_PN.start, S.N_SENSORS):
        x = v[i]
        if not math.isfinite(x) or abs(x) >= _F32_OVERFLOW:
            return False
        v[i] = np.float64(np.float32(x))
    v[S.S_ALPHA] = v[S.S_ALPHA] * DEG
    v[S.S_BETA] = v[S.S_BETA] * DEG
    return True


# ---------------------------------------------------------------------------------------------
# Autopilot -> SITL: actuators. Channel map: 0 T_p, 1 T_s (N, / thrust scale), 2 mu (rad,
# / tilt_max), 3 d_eL, 4 d_eR, 5 d_rU, 6 d_rB (rad, / surf_max); 7..15 zero, ignored.


def _scales(profile: VehicleProfile) -> tuple:
    thrust = max(abs(profile.thrust_min), abs(profile.thrust_max))
    tilt, surf = profile.tilt_max, profile.surf_max
    # Chained comparisons: false for NaN, so this also refuses non-finite scales.
    if not (0.0 < thrust < math.inf and 0.0 < tilt < math.inf and 0.0 < surf < math.inf):
        raise ValueError(f"profile {profile.name!r} gives actuator scales {thrust}, {tilt}, "
                         f"{surf}: each must be positive and finite")
    return (thrust, thrust, tilt, surf, surf, surf, surf)


def actuator_scales(profile: VehicleProfile) -> np.ndarray:
    """Physical value of +1.0 per channel (7,): thrust scale N x2, tilt_max rad, surf_max x4.

    thrust scale = max(|thrust_min|, |thrust_max|), the same for both propellers.
    """
    return np.array(_scales(profile))


def _normalised(act, scales) -> list:
    a = _vec(act, N_ACT, "act")
    if not all(map(math.isfinite, a)):
        raise ValueError(f"actuator command must be finite, got {a}")
    u = [x / s for x, s in zip(a, scales, strict=True)]
    return [1.0 if r > 1.0 else (-1.0 if r < -1.0 else r) for r in u]


def _physical(controls, scales) -> np.ndarray:
    # A non-finite channel becomes NaN: the plant holds that actuator.
    return np.array([
        math.nan if not -math.inf < c < math.inf
        else (1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)) * s
        for c, s in zip(controls, scales, strict=True)
    ])


def normalise_actuators(act, profile: VehicleProfile) -> tuple[np.ndarray, np.ndarray]:
    """Channels 0..6 as encoded (float64, clipped to [-1, 1]) and which ones were clipped.

    Raises ValueError for a non-finite component or a shape other than (7,).
    """
    scales = _scales(profile)
    a = np.asarray(act, dtype=np.float64)
    u = np.array(_normalised(a, scales))
    raw = a / np.array(scales)
    return u, raw != u


NEXT_CHANNEL = 15
"""HIL_ACTUATOR_CONTROLS channel carrying the autopilot's control period in microseconds: in
lockstep the SITL integrates that long, holding the command, before it sends the next sensors
(0: every plant step)."""


def actuator_mode_flags(lockstep: bool, armed: bool) -> tuple[int, int]:
    """HIL_ACTUATOR_CONTROLS' ``mode`` (CUSTOM_MODE_ENABLED | HIL_ENABLED, | SAFETY_ARMED when
    ``armed``) and ``flags`` (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP when ``lockstep``)."""
    mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV_MODE_FLAG_HIL_ENABLED
    if armed:
        mode |= MAV_MODE_FLAG_SAFETY_ARMED
    return mode, (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP if lockstep else 0)


def encode_actuators(time_usec: int, act, profile: VehicleProfile, lockstep: bool = True,
                     armed: bool = True, period_us: int = 0):
    """HIL_ACTUATOR_CONTROLS for the physical command ``act`` (7,) answering ``time_usec``.

    Values beyond [-1, 1] after scaling are clipped (see :func:`normalise_actuators` to know
    which); a non-finite command raises ValueError. ``mode`` is CUSTOM_MODE_ENABLED |
    HIL_ENABLED (| SAFETY_ARMED), ``flags`` has HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP (1) when
    ``lockstep``.
    """
    tu = _check_usec(time_usec)
    u = _normalised(act, _scales(profile))
    mode, flags = actuator_mode_flags(lockstep, armed)
    if not (isinstance(period_us, int) and 0 <= period_us < 2**24):
        raise ValueError(f"period_us must be an integer in [0, 2^24), got {period_us!r}")
    controls = u + [0.0] * (N_CONTROLS - N_ACT)
    controls[NEXT_CHANNEL] = float(period_us)  # exact in float32 below 2^24
    return dialect.MAVLink_hil_actuator_controls_message(tu, controls, mode, flags)


def actuator_period(msg) -> float:
    """The control period (s) an autopilot's HIL_ACTUATOR_CONTROLS announces (0: none)."""
    v = msg.controls[NEXT_CHANNEL]
    return v * 1e-6 if 0.0 < v < 2**24 else 0.0


def decode_actuators(msg, profile: VehicleProfile) -> tuple[int, np.ndarray]:
    """(time_usec, act (7,)) from a HIL_ACTUATOR_CONTROLS, physical units.

    Channels are clipped to [-1, 1] (a no-op for what :func:`encode_actuators` sends); a
    non-finite channel comes back as NaN, which the plant treats as "hold this actuator".
    ``msg.flags``, ``msg.mode`` and the period of :func:`actuator_period` are left for the
    caller. ValueError for another message.
    """
    if msg.get_msgId() != MSG_ID_HIL_ACTUATOR_CONTROLS:
        raise ValueError(f"expected HIL_ACTUATOR_CONTROLS, got {msg.get_type()}")
    return msg.time_usec, _physical(msg.controls[:N_ACT], _scales(profile))


@njit(cache=True)
def _round_actuators_into(out, a, scales) -> bool:
    """:func:`_normalised`, float32, :func:`_physical`, compiled; False for a non-finite ``a``."""
    for i in range(N_ACT):
        if not math.isfinite(a[i]):
            return False
    for i in range(N_ACT):
        r = a[i] / scales[i]
        r = 1.0 if r > 1.0 else (-1.0 if r < -1.0 else r)
        c = np.float64(np.float32(r))
        if not -math.inf < c < math.inf:
            out[i] = math.nan
        else:
            out[i] = (1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)) * scales[i]
    return True


def wire_round_actuators(act, scales: np.ndarray) -> np.ndarray:
    """The physical command ``act`` (7,) as the SITL decodes it from the wire (float32).

    ``scales`` is :func:`actuator_scales` of the profile (computed once by the caller). The
    arithmetic of :func:`wire_round_trip_actuators`, whose errors it raises.
    """
    a = np.asarray(act, dtype=np.float64)
    if a.shape == (N_ACT,):
        out = np.empty(N_ACT)
        if _round_actuators_into(out, a, scales):
            return out
    s = tuple(scales.tolist())
    return _physical(_F_ACT.unpack(_F_ACT.pack(*_normalised(a, s))), s)  # raises


def wire_round_trip_actuators(time_usec: int, act, profile: VehicleProfile
                              ) -> tuple[int, np.ndarray]:
    """What the SITL sees after encode_actuators -> Codec -> decode_actuators, fast.

    Same errors as :func:`encode_actuators`; equal bit for bit to the real path (tested).
    """
    tu = _check_usec(time_usec)
    return tu, wire_round_actuators(act, np.array(_scales(profile)))


# ---------------------------------------------------------------------------------------------
# GCS helpers.


def heartbeat(custom_mode: int, armed: bool, system_status: int | None = None):
    """HEARTBEAT of the vehicle: MAV_TYPE_AIRSHIP, MAV_AUTOPILOT_GENERIC, custom mode.

    Send it from component 1 (docs/ground-stations.md). ``system_status`` defaults to ACTIVE
    when armed, STANDBY otherwise.
    """
    if not isinstance(custom_mode, int) or not 0 <= custom_mode <= 2**32 - 1:
        raise ValueError(f"custom_mode must be a uint32, got {custom_mode!r}")
    base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    if system_status is None:
        system_status = MAV_STATE_ACTIVE if armed else MAV_STATE_STANDBY
    return dialect.MAVLink_heartbeat_message(
        MAV_TYPE_AIRSHIP, MAV_AUTOPILOT_GENERIC, base, custom_mode, system_status, 3)


def statustext(severity: int, text: str, text_id: int = 0) -> list:
    """STATUSTEXT messages for ``text`` (ASCII; other characters become '?').

    Up to 50 characters: one message with id 0. Longer (MAVLink 2 chunking): chunks of 50 with
    id ``text_id`` (1..65535) and chunk_seq 0, 1, ...; when the length is a multiple of 50 an
    empty last chunk carries the terminating null. At most 256 chunks.
    """
    if not 0 <= severity <= MAV_SEVERITY_DEBUG:
        raise ValueError(f"severity must be in 0..7, got {severity}")
    raw = text.encode("ascii", errors="replace")
    if len(raw) <= STATUSTEXT_LEN:
        return [dialect.MAVLink_statustext_message(severity, raw, 0, 0)]
    if not 1 <= text_id <= 65535:
        raise ValueError("a text longer than 50 characters needs a chunk id in 1..65535")
    chunks = [raw[k:k + STATUSTEXT_LEN] for k in range(0, len(raw), STATUSTEXT_LEN)]
    if len(raw) % STATUSTEXT_LEN == 0:
        chunks.append(b"")
    if len(chunks) > 256:
        raise ValueError(f"text of {len(raw)} characters needs more than 256 chunks")
    return [dialect.MAVLink_statustext_message(severity, c, text_id, k)
            for k, c in enumerate(chunks)]


# ---------------------------------------------------------------------------------------------
# Component metadata: COMPONENT_METADATA (397) and COMPONENT_INFORMATION (395) of common.xml,
# which pymavlink 2.4.50's dialects do not hold.
#
# QGroundControl asks for COMPONENT_METADATA with MAV_CMD_REQUEST_MESSAGE and falls back to the
# deprecated COMPONENT_INFORMATION when that brings no valid CRC
# (``RequestMetaDataTypeStateMachine::_requestCompInfo`` and ``_requestCompInfoDeprecated``);
# MAVSDK asks for COMPONENT_METADATA only (``MavlinkComponentMetadata::request_component``).
# Both carry the ``mftp://`` URI and the CRC32 of the general metadata file.
#
# Each message is written from its definition in mavlink/mavlink's ``common.xml``, encoded by
# pymavlink's generic framing (``MAVLink_message._pack``: header, truncated payload, X.25 CRC
# with the message's CRC extra), so a :class:`Codec` sends them like any other message:
#
# - COMPONENT_METADATA: time_boot_ms u32, file_crc u32, uri char[100]; 108 bytes; CRC extra 182.
# - COMPONENT_INFORMATION: time_boot_ms u32, general_metadata_file_crc u32,
#   peripherals_metadata_file_crc u32, general_metadata_uri char[100],
#   peripherals_metadata_uri char[100] (wire order: by type size, then as declared); 212 bytes;
#   CRC extra 0.
#
# The CRC extras are what pymavlink's own generator (``pymavlink.generator.mavparse``) computes
# from those definitions; tests/test_component_metadata.py recomputes them that way and MAVSDK,
# whose MAVLink library carries common.xml, decodes COMPONENT_METADATA from the vehicle. The
# decoder (:func:`decode_component_metadata`) is for tests and tools: the codec's decoder, as
# pymavlink's, drops both ids as unknown.

MSG_ID_COMPONENT_INFORMATION = 395
MSG_ID_COMPONENT_METADATA = 397
METADATA_URI_LEN = 100
"""char[100] of the URI fields, the terminating NUL included."""


def _metadata_uri(text: str) -> bytes:
    raw = text.encode("ascii")
    if len(raw) >= METADATA_URI_LEN:  # "The string needs to be zero terminated."
        raise ValueError(f"URI {text!r} is longer than {METADATA_URI_LEN - 1} characters")
    return raw


class ComponentMetadataMessage(dialect.MAVLink_message):
    """COMPONENT_METADATA: the URI and CRC32 of the general metadata file."""

    id = MSG_ID_COMPONENT_METADATA
    msgname = "COMPONENT_METADATA"
    fieldnames = ["time_boot_ms", "file_crc", "uri"]
    ordered_fieldnames = ["time_boot_ms", "file_crc", "uri"]
    fieldtypes = ["uint32_t", "uint32_t", "char"]
    crc_extra = 182
    unpacker = struct.Struct("<II100s")

    def __init__(self, time_boot_ms: int, file_crc: int, uri: str):
        dialect.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self.time_boot_ms, self.file_crc, self.uri = time_boot_ms, file_crc, uri
        self._uri_raw = _metadata_uri(uri)

    def pack(self, mav_, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav_, self.crc_extra, self.unpacker.pack(
            self.time_boot_ms, self.file_crc, self._uri_raw), force_mavlink1=force_mavlink1)


class ComponentInformationMessage(dialect.MAVLink_message):
    """COMPONENT_INFORMATION (deprecated since 2022-04 for COMPONENT_METADATA): the same URI
    and CRC as ``general_metadata_*``; no peripherals."""

    id = MSG_ID_COMPONENT_INFORMATION
    msgname = "COMPONENT_INFORMATION"
    fieldnames = ["time_boot_ms", "general_metadata_file_crc", "general_metadata_uri",
                  "peripherals_metadata_file_crc", "peripherals_metadata_uri"]
    ordered_fieldnames = ["time_boot_ms", "general_metadata_file_crc",
                          "peripherals_metadata_file_crc", "general_metadata_uri",
                          "peripherals_metadata_uri"]
    fieldtypes = ["uint32_t", "uint32_t", "char", "uint32_t", "char"]
    crc_extra = 0
    unpacker = struct.Struct("<III100s100s")

    def __init__(self, time_boot_ms: int, general_metadata_file_crc: int,
                 general_metadata_uri: str):
        dialect.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self.time_boot_ms = time_boot_ms
        self.general_metadata_file_crc = general_metadata_file_crc
        self.general_metadata_uri = general_metadata_uri
        self.peripherals_metadata_file_crc, self.peripherals_metadata_uri = 0, ""
        self._uri_raw = _metadata_uri(general_metadata_uri)

    def pack(self, mav_, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav_, self.crc_extra, self.unpacker.pack(
            self.time_boot_ms, self.general_metadata_file_crc, 0, self._uri_raw, b""),
            force_mavlink1=force_mavlink1)


COMPONENT_METADATA_MESSAGES = {MSG_ID_COMPONENT_METADATA: ComponentMetadataMessage,
                               MSG_ID_COMPONENT_INFORMATION: ComponentInformationMessage}
"""The component-metadata messages by id."""


def decode_component_metadata(msg_id: int, payload: bytes) -> dict:
    """The fields of a 395 or 397 payload (MAVLink 2 truncated trailing zeros restored)."""
    cls = COMPONENT_METADATA_MESSAGES[msg_id]
    raw = bytes(payload[:cls.unpacker.size]).ljust(cls.unpacker.size, b"\0")
    values = cls.unpacker.unpack(raw)
    return {name: (v.split(b"\0", 1)[0].decode("ascii", "replace") if isinstance(v, bytes)
                   else v) for name, v in zip(cls.ordered_fieldnames, values, strict=True)}
