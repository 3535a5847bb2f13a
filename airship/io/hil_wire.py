"""The HIL messages framed in compiled code: the lockstep exchange's hot path.

Each exchange encodes and decodes one sensor datagram (ODOMETRY, AOA_SSA, AIRSPEED,
HIL_STATE_QUATERNION) and one HIL_ACTUATOR_CONTROLS. Through pymavlink's message objects that
costs about 300 us (BENCHMARKS.md), more than the plant, the tick and the round trip together.
The kernels here write and read the same bytes in preallocated buffers by the MAVLink 2 rules
(trailing zero bytes trimmed on encode and zero-extended on decode; CRC-16/MCRF4XX over header,
payload and CRC extra). An accelerator, not a second protocol:

- the layouts (offsets, lengths, CRC extras) are read from the dialect's message classes;
- an encoder gives up (returns 0) where :func:`~airship.io.mavlink.encode_sensors` or
  :func:`~airship.io.mavlink.encode_actuators` raises, and the caller takes that path;
- a decoder takes only a datagram made entirely of well-formed, unsigned frames it knows;
  anything else goes to :meth:`~airship.io.mavlink.Codec.decode`, which drops and counts what
  is malformed.

``tests/test_hil_wire.py`` proves both directions equal to pymavlink's, byte for byte and bit
for bit. :class:`SensorLink` and :class:`ActuatorLink` are the two ends; each keeps a
:class:`~airship.io.mavlink.Codec` for the sequence numbers, the counters and the general path.
"""

from __future__ import annotations

import math
import re

import numpy as np
from numba import njit

from airship.io import mavlink as mav
from airship.io.mavlink import state_fields
from airship.mission.geodesy import Home, HOME_ORIGIN
from airship.physics import state as S
from airship.physics.constants import DEG
from airship.physics.dynamics import N_ACT
from airship.physics.state import Measurement

_D = mav.dialect
_MAX_FRAMES = 16  # frames one datagram may hold on the fast path
_I64 = 2**63  # times from here on take the general path (the kernels count in int64)
_SIZES = {"B": 1, "b": 1, "h": 2, "H": 2, "i": 4, "I": 4, "f": 4, "Q": 8, "q": 8, "d": 8}


def _layout(cls) -> tuple[int, int, int, dict[str, int]]:
    """(message id, CRC extra, payload length, byte offset of each field in the untrimmed
    payload) of a dialect message class."""
    tokens = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format.lstrip("<"))
    offsets, at = {}, 0
    for name, (count, kind) in zip(cls.ordered_fieldnames, tokens, strict=True):
        offsets[name] = at
        at += _SIZES[kind] * int(count or 1)
    assert at == cls.unpacker.size, cls.msgname
    return cls.id, cls.crc_extra, at, offsets


(ODO_ID, ODO_CRC, ODO_LEN, _ODO), (AOA_ID, AOA_CRC, AOA_LEN, _AOA), \
    (AIR_ID, AIR_CRC, AIR_LEN, _AIR), (HSQ_ID, HSQ_CRC, HSQ_LEN, _HSQ), \
    (ACT_ID, ACT_CRC, ACT_LEN, _ACT) = (
        _layout(c) for c in (_D.MAVLink_odometry_message, _D.MAVLink_aoa_ssa_message,
                             _D.MAVLink_airspeed_message,
                             _D.MAVLink_hil_state_quaternion_message,
                             _D.MAVLink_hil_actuator_controls_message))
ODO_T, ODO_X, ODO_POSE_COV = _ODO["time_usec"], _ODO["x"], _ODO["pose_covariance"]
ODO_FRAME, ODO_CHILD = _ODO["frame_id"], _ODO["child_frame_id"]
ODO_ESTIMATOR = _ODO["estimator_type"]
AOA_T, AOA_AOA, AOA_SSA = _AOA["time_usec"], _AOA["AOA"], _AOA["SSA"]
AIR_SPEED, AIR_PRESS = _AIR["airspeed"], _AIR["raw_press"]
AIR_TEMP, AIR_FLAGS = _AIR["temperature"], _AIR["flags"]
HSQ_T, HSQ_Q, HSQ_P = _HSQ["time_usec"], _HSQ["attitude_quaternion"], _HSQ["rollspeed"]
HSQ_LAT, HSQ_VX, HSQ_IAS = _HSQ["lat"], _HSQ["vx"], _HSQ["ind_airspeed"]
ACT_T, ACT_FLAGS, ACT_CONTROLS, ACT_MODE = (_ACT[k] for k in ("time_usec", "flags",
                                                              "controls", "mode"))
MAX_PAYLOAD = max(ODO_LEN, AOA_LEN, AIR_LEN, HSQ_LEN, ACT_LEN)

FRAME_LOCAL_NED, FRAME_BODY_FRD = mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD
ESTIMATOR_UNKNOWN = _D.MAV_ESTIMATOR_TYPE_UNKNOWN
AIRSPEED_USING = _D.AIRSPEED_SENSOR_USING
NEXT_CHANNEL = mav.NEXT_CHANNEL
F32_OVERFLOW = 2.0**128 - 2.0**103  # the smallest magnitude that rounds to float32 infinity
MARKER_V2 = mav._V2
SENSOR_DATAGRAM_MAX = 4 * 12 + ODO_LEN + AOA_LEN + AIR_LEN + HSQ_LEN


# ---------------------------------------------------------------------------------------------
# Bytes.


@njit(cache=True)
def crc_accumulate(buf, start, end, crc):
    """CRC-16/MCRF4XX (MAVLink's X.25) of ``buf[start:end]``, continuing from ``crc``."""
    for i in range(start, end):
        crc = _crc_byte(crc, int(buf[i]))
    return crc


@njit(cache=True)
def _crc_byte(crc, b):
    """The CRC ``crc`` continued by the byte ``b``."""
    tmp = (b ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@njit(cache=True)
def _put_uint(buf, at, value, nbytes):
    for k in range(nbytes):
        buf[at + k] = (value >> (8 * k)) & 0xFF


@njit(cache=True)
def _get_uint(buf, at, nbytes):
    v = 0
    for k in range(nbytes):
        v |= int(buf[at + k]) << (8 * k)
    return v


@njit(cache=True)
def _put_f32(buf, at, x, f4, b4):
    f4[0] = x
    for k in range(4):
        buf[at + k] = b4[k]


@njit(cache=True)
def _get_f32(buf, at, f4, b4):
    for k in range(4):
        b4[k] = buf[at + k]
    return np.float64(f4[0])


@njit(cache=True)
def _finish(buf, start, maxlen, seq, sysid, compid, msgid, crc_extra):
    """Header, trimmed payload length and CRC of the frame whose payload (``maxlen`` bytes)
    is at ``buf[start + 10:]``; the position after the frame."""
    n = maxlen
    while n > 1 and buf[start + 10 + n - 1] == 0:
        n -= 1  # MAVLink 2: trailing zero bytes are not sent
    buf[start] = MARKER_V2
    buf[start + 1] = n
    buf[start + 2] = 0
    buf[start + 3] = 0
    buf[start + 4] = seq & 0xFF
    buf[start + 5] = sysid
    buf[start + 6] = compid
    _put_uint(buf, start + 7, msgid, 3)
    crc = _crc_byte(crc_accumulate(buf, start + 1, start + 10 + n, 0xFFFF), crc_extra)
    _put_uint(buf, start + 10 + n, crc, 2)
    return start + 12 + n


# ---------------------------------------------------------------------------------------------
# SITL -> autopilot.


@njit(cache=True)
def encode_sensor_frames(buf, v, tu, seq, sysid, compid, lat0, lon0, alt0):
    """The sensor datagram of the sample ``v`` (the ``S_*`` layout, time ``tu`` us) into
    ``buf``: its length, or 0 where :func:`airship.io.mavlink.encode_sensors` raises (a value
    non-finite or beyond the float32 range). Frames get sequence numbers ``seq`` .. ``seq+3``."""
    w = np.empty(16)  # the wire values: ODOMETRY order, airspeed, AOA deg, SSA deg
    for i in range(14):
        w[i] = v[S.S_PN.start + i]
    w[13] = v[S.S_AIRSPEED]
    w[14] = v[S.S_ALPHA] / DEG
    w[15] = v[S.S_BETA] / DEG
    for i in range(16):
        if not math.isfinite(w[i]) or abs(w[i]) >= F32_OVERFLOW:
            return 0
    f4 = np.empty(1, np.float32)
    b4 = f4.view(np.uint8)
    buf[:SENSOR_DATAGRAM_MAX] = 0
    at = 0
    # ODOMETRY
    p = at + 10
    _put_uint(buf, p + ODO_T, tu, 8)
    for i in range(13):  # x, y, z, q[4], vx, vy, vz, rollspeed, pitchspeed, yawspeed
        _put_f32(buf, p + ODO_X + 4 * i, w[i], f4, b4)
    for i in range(42):
        _put_f32(buf, p + ODO_POSE_COV + 4 * i, math.nan, f4, b4)
    buf[p + ODO_FRAME] = FRAME_LOCAL_NED
    buf[p + ODO_CHILD] = FRAME_BODY_FRD
    buf[p + ODO_ESTIMATOR] = ESTIMATOR_UNKNOWN
    at = _finish(buf, at, ODO_LEN, seq, sysid, compid, ODO_ID, ODO_CRC)
    # AOA_SSA
    p = at + 10
    _put_uint(buf, p + AOA_T, tu, 8)
    _put_f32(buf, p + AOA_AOA, w[14], f4, b4)
    _put_f32(buf, p + AOA_SSA, w[15], f4, b4)
    at = _finish(buf, at, AOA_LEN, seq + 1, sysid, compid, AOA_ID, AOA_CRC)
    # AIRSPEED
    p = at + 10
    _put_f32(buf, p + AIR_SPEED, w[13], f4, b4)
    _put_f32(buf, p + AIR_PRESS, math.nan, f4, b4)
    _put_uint(buf, p + AIR_TEMP, 32767, 2)  # INT16_MAX: no temperature
    buf[p + AIR_FLAGS] = AIRSPEED_USING
    at = _finish(buf, at, AIR_LEN, seq + 2, sysid, compid, AIR_ID, AIR_CRC)
    # HIL_STATE_QUATERNION (for tools)
    p = at + 10
    lat, lon, alt, vx, vy, vz, tas = state_fields(w[0], w[1], w[2], w[3:7], w[7], w[8], w[9],
                                                  w[13], lat0, lon0, alt0)
    _put_uint(buf, p + HSQ_T, tu, 8)
    for i in range(4):
        _put_f32(buf, p + HSQ_Q + 4 * i, w[3 + i], f4, b4)
    for i in range(3):
        _put_f32(buf, p + HSQ_P + 4 * i, w[10 + i], f4, b4)
    _put_uint(buf, p + HSQ_LAT, lat & 0xFFFFFFFF, 4)
    _put_uint(buf, p + HSQ_LAT + 4, lon & 0xFFFFFFFF, 4)
    _put_uint(buf, p + HSQ_LAT + 8, alt & 0xFFFFFFFF, 4)
    _put_uint(buf, p + HSQ_VX, vx & 0xFFFF, 2)
    _put_uint(buf, p + HSQ_VX + 2, vy & 0xFFFF, 2)
    _put_uint(buf, p + HSQ_VX + 4, vz & 0xFFFF, 2)
    _put_uint(buf, p + HSQ_IAS, tas, 2)
    _put_uint(buf, p + HSQ_IAS + 2, tas, 2)
    return _finish(buf, at, HSQ_LEN, seq + 3, sysid, compid, HSQ_ID, HSQ_CRC)


@njit(cache=True)
def _frame_at(buf, at, n, pl, hdr, k):
    """Check the frame at ``buf[at]`` and copy its payload, zero-extended, into ``pl``; its
    message id (and ``hdr[k]`` = system, component, sequence), or -1 when it is not a
    well-formed unsigned frame of a message known here."""
    if at + 12 > n or buf[at] != MARKER_V2 or buf[at + 2] != 0 or k + 1 >= hdr.shape[0]:
        return -1
    plen = int(buf[at + 1])
    end = at + 12 + plen
    if end > n:
        return -1
    msgid = _get_uint(buf, at + 7, 3)
    if msgid == ODO_ID:
        maxlen, extra = ODO_LEN, ODO_CRC
    elif msgid == AOA_ID:
        maxlen, extra = AOA_LEN, AOA_CRC
    elif msgid == AIR_ID:
        maxlen, extra = AIR_LEN, AIR_CRC
    elif msgid == HSQ_ID:
        maxlen, extra = HSQ_LEN, HSQ_CRC
    elif msgid == ACT_ID:
        maxlen, extra = ACT_LEN, ACT_CRC
    else:
        return -1
    if plen > maxlen:
        return -1
    crc = _crc_byte(crc_accumulate(buf, at + 1, at + 10 + plen, 0xFFFF), extra)
    if crc != _get_uint(buf, at + 10 + plen, 2):
        return -1
    pl[:maxlen] = 0
    pl[:plen] = buf[at + 10:at + 10 + plen]
    hdr[k, 0], hdr[k, 1], hdr[k, 2] = buf[at + 5], buf[at + 6], buf[at + 4]
    return msgid


@njit(cache=True)
def _sources(hdr, k):
    """``hdr[k]`` = (system, component, first seq, last seq, packets missing between them)
    when the ``k`` frames of a datagram come from one source, else system -1."""
    lost = 0
    for i in range(1, k):
        if hdr[i, 0] != hdr[0, 0] or hdr[i, 1] != hdr[0, 1]:
            hdr[k, 0] = -1
            return
        gap = (hdr[i, 2] - hdr[i - 1, 2] - 1) & 0xFF
        if gap < 128:
            lost += gap
    hdr[k, 0], hdr[k, 1], hdr[k, 2], hdr[k, 3], hdr[k, 4] = \
        hdr[0, 0], hdr[0, 1], hdr[0, 2], hdr[k - 1, 2], lost


@njit(cache=True)
def decode_sensor_frames(buf, n, out, hdr):
    """The measurement of a sensor datagram ``buf[:n]`` into ``out`` (the ``S_*`` layout), as
    :func:`~airship.io.mavlink.decode_sensors` of :meth:`~airship.io.mavlink.Codec.decode`
    gives it. Returns the number of frames (their ids in ``hdr``) when there is a measurement,
    ``-(frames) - 2`` when the frames are good but hold none, and -1 when the datagram is not
    made of well-formed frames known here (the general path must decode it)."""
    pl = np.empty(MAX_PAYLOAD, np.uint8)
    f4 = np.empty(1, np.float32)
    b4 = f4.view(np.uint8)
    w = np.empty(16)
    at, k, t_odo, t_aoa, have = 0, 0, -1, -2, 0
    if n == 0:
        return -1  # counted as empty by the general path
    while at < n:
        msgid = _frame_at(buf, at, n, pl, hdr, k)
        if msgid < 0:
            return -1
        at += 12 + int(buf[at + 1])
        k += 1
        if msgid == ODO_ID:
            if pl[ODO_FRAME] == FRAME_LOCAL_NED and pl[ODO_CHILD] == FRAME_BODY_FRD:
                t_odo = _get_uint(pl, ODO_T, 8)
                if t_odo < 0:
                    return -1  # beyond int64: the general path decodes it
                for i in range(13):
                    w[i] = _get_f32(pl, ODO_X + 4 * i, f4, b4)
                have |= 1
        elif msgid == AOA_ID:
            t_aoa = _get_uint(pl, AOA_T, 8)
            w[14] = _get_f32(pl, AOA_AOA, f4, b4)
            w[15] = _get_f32(pl, AOA_SSA, f4, b4)
            have |= 2
        elif msgid == AIR_ID:
            w[13] = _get_f32(pl, AIR_SPEED, f4, b4)
            have |= 4
        elif msgid == ACT_ID:
            return -1  # not a sensor datagram: the general path decides
    _sources(hdr, k)
    if have != 7 or t_odo != t_aoa:
        return -k - 2
    for i in range(16):
        if not math.isfinite(w[i]):
            return -k - 2
    out[S.S_T] = t_odo / 1e6
    for i in range(14):
        out[S.S_PN.start + i] = w[i]
    out[S.S_ALPHA] = w[14] * DEG
    out[S.S_BETA] = w[15] * DEG
    return k


# ---------------------------------------------------------------------------------------------
# Autopilot -> SITL.


@njit(cache=True)
def encode_actuator_frame(buf, act, scales, tu, mode, flags, period_us, seq, sysid, compid):
    """HIL_ACTUATOR_CONTROLS of the physical command ``act`` (7,) into ``buf``: its length,
    or 0 for a non-finite command (where :func:`~airship.io.mavlink.encode_actuators` raises).
    """
    for i in range(N_ACT):
        if not math.isfinite(act[i]):
            return 0
    f4 = np.empty(1, np.float32)
    b4 = f4.view(np.uint8)
    buf[:12 + ACT_LEN] = 0
    p = 10
    _put_uint(buf, p + ACT_T, tu, 8)
    _put_uint(buf, p + ACT_FLAGS, flags, 8)
    for i in range(N_ACT):
        r = act[i] / scales[i]
        _put_f32(buf, p + ACT_CONTROLS + 4 * i, 1.0 if r > 1.0 else (-1.0 if r < -1.0 else r),
                 f4, b4)
    _put_f32(buf, p + ACT_CONTROLS + 4 * NEXT_CHANNEL, float(period_us), f4, b4)
    buf[p + ACT_MODE] = mode
    return _finish(buf, 0, ACT_LEN, seq, sysid, compid, ACT_ID, ACT_CRC)


@njit(cache=True)
def decode_actuator_frames(buf, n, act, info, scales, hdr):
    """The HIL_ACTUATOR_CONTROLS frames of ``buf[:n]``, as
    :func:`~airship.io.mavlink.decode_actuators` gives them, for the first one that answers
    ``info[0]`` (time_usec): ``act`` (7,) physical, ``info[1]`` its period (us, channel 15, 0
    for none), ``info[2]`` its mode bits. Returns the number of frames (ids in ``hdr``) and
    sets ``info[3]`` to the answers to other times before it (stale), or -1 when the datagram
    is not made of well-formed frames known here."""
    pl = np.empty(MAX_PAYLOAD, np.uint8)
    f4 = np.empty(1, np.float32)
    b4 = f4.view(np.uint8)
    at, k, stale, found = 0, 0, 0, False
    if n == 0:
        return -1
    want = info[0]
    while at < n:
        msgid = _frame_at(buf, at, n, pl, hdr, k)
        if msgid < 0:
            return -1
        at += 12 + int(buf[at + 1])
        k += 1
        if msgid != ACT_ID:
            continue
        if found:
            continue  # the first answer counts, as on the general path
        if _get_uint(pl, ACT_T, 8) != want:
            stale += 1
            continue
        for i in range(N_ACT):
            c = _get_f32(pl, ACT_CONTROLS + 4 * i, f4, b4)
            if not -math.inf < c < math.inf:
                act[i] = math.nan  # the plant holds this actuator
            else:
                act[i] = (1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)) * scales[i]
        v = _get_f32(pl, ACT_CONTROLS + 4 * NEXT_CHANNEL, f4, b4)
        info[1] = f4.view(np.int32)[0] if 0.0 < v < 2.0**24 else 0  # the float32's bits
        info[2] = int(pl[ACT_MODE])
        found = True
    info[3] = stale
    _sources(hdr, k)
    return k if found else -k - 2


# ---------------------------------------------------------------------------------------------
# The two ends.


class _Link:
    """A codec's ids, sequence and counters, fed by the compiled path."""

    def __init__(self, codec: mav.Codec):
        self.codec = codec
        self.buf = np.zeros(max(SENSOR_DATAGRAM_MAX, 12 + ACT_LEN) + 16, np.uint8)
        self.hdr = np.zeros((_MAX_FRAMES + 1, 5), np.int64)

    def _received(self, frames: int) -> None:
        c = self.codec
        c.datagrams += 1
        c.received += frames
        if frames == 0:
            return
        sysid, compid, first, last, lost = self.hdr[frames].tolist()
        if sysid < 0:  # several sources in one datagram
            for sysid, compid, seq, _, _ in self.hdr[:frames].tolist():
                c.count_sequence(sysid, compid, seq)
            return
        c.count_sequence(sysid, compid, first, last, lost)


class SensorLink(_Link):
    """The SITL's end: sensor datagrams out, actuator answers in."""

    def __init__(self, codec: mav.Codec, profile, home: Home = HOME_ORIGIN):
        super().__init__(codec)
        self.profile = profile
        self.home = home
        self.scales = mav.actuator_scales(profile)
        self.info = np.zeros(4, np.int64)

    def datagram(self, v: np.ndarray, tu: int) -> bytes:
        """The sensor datagram of the sample ``v`` (``S_*`` layout) at ``tu`` us."""
        c, h = self.codec, self.home
        n = encode_sensor_frames(self.buf, v, tu, c.next_seq, c.src_system, c.src_component,
                                 h.lat_deg, h.lon_deg, h.alt_m) if 0 <= tu < _I64 else 0
        if n == 0:  # the general path raises with the reason
            m = Measurement.of(v)
            return c.encode_datagram(mav.encode_sensors(tu, m.p_n, m.q, m.v_b, m.w_b,
                                                        m.airspeed, m.alpha, m.beta, h))
        c.advance_seq(4)
        return self.buf[:n].tobytes()

    def answers(self, data: bytes, tu: int) -> tuple[np.ndarray | None, float, bool, int]:
        """(act, period s, armed, stale) from the HIL_ACTUATOR_CONTROLS in ``data`` that
        answer ``tu``; act is None when none does."""
        b = np.frombuffer(data, np.uint8)
        info = self.info
        info[0] = tu if 0 <= tu < _I64 else -1
        act = np.empty(N_ACT)
        k = decode_actuator_frames(b, b.size, act, info, self.scales, self.hdr) if \
            info[0] >= 0 else -1
        if k != -1:
            self._received(k if k >= 0 else -k - 2)
            if k < 0:
                return None, 0.0, False, int(info[3])
            period = float(np.int32(info[1]).view(np.float32)) * 1e-6
            return act, period, bool(info[2] & mav.MAV_MODE_FLAG_SAFETY_ARMED), int(info[3])
        out, stale = (None, 0.0, False), 0
        for msg in self.codec.decode(data):  # the general path: the first answer counts
            if msg.get_msgId() != mav.MSG_ID_HIL_ACTUATOR_CONTROLS:
                continue
            msg_tu, a = mav.decode_actuators(msg, self.profile)
            if msg_tu == tu:
                out = (a, mav.actuator_period(msg), bool(msg.mode & mav.MAV_MODE_FLAG_SAFETY_ARMED))
                break
            stale += 1
        return (*out, stale)


class ActuatorLink(_Link):
    """The autopilot's end: sensor datagrams in, actuator answers out."""

    def __init__(self, codec: mav.Codec, profile):
        super().__init__(codec)
        self.profile = profile
        self.scales = mav.actuator_scales(profile)

    def measurement(self, data: bytes) -> Measurement | None:
        """The measurement of a sensor datagram, or None (see
        :func:`~airship.io.mavlink.decode_sensors`)."""
        b = np.frombuffer(data, np.uint8)
        v = np.empty(S.N_SENSORS)
        k = decode_sensor_frames(b, b.size, v, self.hdr)
        if k == -1:
            return mav.decode_sensors(self.codec.decode(data))
        self._received(k if k >= 0 else -k - 2)
        return Measurement.of(v) if k >= 0 else None

    def answer(self, tu: int, cmd, lockstep: bool, armed: bool, period_us: int) -> bytes:
        """HIL_ACTUATOR_CONTROLS answering ``tu`` (see
        :func:`~airship.io.mavlink.encode_actuators`, whose errors it raises)."""
        mode, flags = mav.actuator_mode_flags(lockstep, armed)
        c = self.codec
        a = np.asarray(cmd, dtype=np.float64)
        n = 0
        if a.shape == (N_ACT,) and 0 <= tu < _I64 and \
                isinstance(period_us, int) and 0 <= period_us < 2**24:
            n = encode_actuator_frame(self.buf, a, self.scales, tu, mode, flags, period_us,
                                      c.next_seq, c.src_system, c.src_component)
        if n == 0:  # the general path raises with the reason
            return c.encode(mav.encode_actuators(tu, a, self.profile, lockstep=lockstep,
                                                 armed=armed, period_us=period_us))
        c.advance_seq(1)
        return self.buf[:n].tobytes()
