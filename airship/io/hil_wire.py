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

Sessions and signing (docs/sitl-interface.md, "Sessions" and "Signing the HIL link"):

- the SITL's datagram carries its session, a random id of 24 bits, in a fifth frame,
  NAMED_VALUE_INT ``HIL_SESS`` (``HIL_RESET`` while it announces a new session), and the
  answer echoes it in channel 14 of HIL_ACTUATOR_CONTROLS; session 0 is no session: the four
  plain frames and channel 14 at 0, pymavlink's bytes as before;
- with a key on the codec every frame is signed by the MAVLink 2 rules (the kernels leave room
  for the 13 bytes, :func:`airship.io.signing.signature` fills them with the codec's
  :class:`~airship.io.signing.Verifier` timestamps) and only signed frames are taken, each
  checked by that same verifier; a datagram with one frame that fails is taken whole by
  neither path.

Why one module: the kernels, the buffers they fill and the Python that signs, checks and
counts around them share the frame layouts and positions; split, the two would have to be kept
in step by hand.
"""

from __future__ import annotations

import math
import re
import secrets

import numpy as np
from numba import njit

from airship.io import mavlink as mav
from airship.io import signing
from airship.io.mavlink import state_fields
from airship.mission.geodesy import Home, HOME_ORIGIN
from airship.physics import state as S
from airship.physics.constants import DEG
from airship.physics.dynamics import N_ACT
from airship.physics.state import Measurement

_D = mav.dialect
_MAX_FRAMES = 16  # frames one datagram may hold on the fast path
_I64 = 2**63  # times from here on take the general path (the kernels count in int64)
_SIZES = {"s": 1, "B": 1, "b": 1, "h": 2, "H": 2, "i": 4, "I": 4, "f": 4, "Q": 8, "q": 8, "d": 8}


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
    (ACT_ID, ACT_CRC, ACT_LEN, _ACT), (NVI_ID, NVI_CRC, NVI_LEN, _NVI) = (
        _layout(c) for c in (_D.MAVLink_odometry_message, _D.MAVLink_aoa_ssa_message,
                             _D.MAVLink_airspeed_message,
                             _D.MAVLink_hil_state_quaternion_message,
                             _D.MAVLink_hil_actuator_controls_message,
                             _D.MAVLink_named_value_int_message))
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
NVI_T, NVI_VALUE, NVI_NAME = _NVI["time_boot_ms"], _NVI["value"], _NVI["name"]
MAX_PAYLOAD = max(ODO_LEN, AOA_LEN, AIR_LEN, HSQ_LEN, ACT_LEN, NVI_LEN)

FRAME_LOCAL_NED, FRAME_BODY_FRD = mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD
ESTIMATOR_UNKNOWN = _D.MAV_ESTIMATOR_TYPE_UNKNOWN
AIRSPEED_USING = _D.AIRSPEED_SENSOR_USING
NEXT_CHANNEL = mav.NEXT_CHANNEL
F32_OVERFLOW = 2.0**128 - 2.0**103  # the smallest magnitude that rounds to float32 infinity
MARKER_V2 = mav._V2
IFLAG_SIGNED = mav.IFLAG_SIGNED
SIGNATURE_LEN = signing.SIGNATURE_LEN
SENSOR_DATAGRAM_MAX = 5 * (12 + SIGNATURE_LEN) + ODO_LEN + AOA_LEN + AIR_LEN + HSQ_LEN + NVI_LEN
ACTUATOR_DATAGRAM_MAX = 12 + SIGNATURE_LEN + ACT_LEN

SESSION_NAME, RESET_NAME = "HIL_SESS", "HIL_RESET"
"""NAMED_VALUE_INT names of the SITL's session: in the session; announcing a new one."""
SESSION_MAX = 2**24 - 1
"""Session ids are 1 .. 2^24 - 1: whole numbers, exact in a float32 channel."""
SESSION_CHANNEL = 14
"""The HIL_ACTUATOR_CONTROLS channel that echoes the session (not normalised)."""
_SESSION_BYTES = np.frombuffer(SESSION_NAME.encode().ljust(10, b"\0"), np.uint8).copy()
_RESET_BYTES = np.frombuffer(RESET_NAME.encode().ljust(10, b"\0"), np.uint8).copy()


def new_session() -> int:
    """A fresh session id, drawn at random from 1 .. SESSION_MAX."""
    return secrets.randbelow(SESSION_MAX) + 1


def session_name(session: int | None) -> str:
    """A session id as the reports write it: six hexadecimal digits, or "none"."""
    return f"{session:06x}" if session else "none"


def refusals_text(refused: dict[str, int]) -> str:
    """What :meth:`_Link.refused` counts, as the reports write it ("bad signature 3, ...")."""
    return ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in refused.items() if v)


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
def _finish(buf, start, maxlen, seq, sysid, compid, msgid, crc_extra, iflags):
    """Header, trimmed payload length and CRC of the frame whose payload (``maxlen`` bytes)
    is at ``buf[start + 10:]``, with the incompatibility flags ``iflags`` (signed: room left
    after the CRC for the signature); the position after the frame."""
    n = maxlen
    while n > 1 and buf[start + 10 + n - 1] == 0:
        n -= 1  # MAVLink 2: trailing zero bytes are not sent
    buf[start] = MARKER_V2
    buf[start + 1] = n
    buf[start + 2] = iflags
    buf[start + 3] = 0
    buf[start + 4] = seq & 0xFF
    buf[start + 5] = sysid
    buf[start + 6] = compid
    _put_uint(buf, start + 7, msgid, 3)
    crc = _crc_byte(crc_accumulate(buf, start + 1, start + 10 + n, 0xFFFF), crc_extra)
    _put_uint(buf, start + 10 + n, crc, 2)
    return start + 12 + n + (SIGNATURE_LEN if iflags else 0)


# ---------------------------------------------------------------------------------------------
# SITL -> autopilot.


@njit(cache=True)
def encode_sensor_frames(buf, v, tu, seq, sysid, compid, lat0, lon0, alt0, session, reset,
                         iflags):
    """The sensor datagram of the sample ``v`` (the ``S_*`` layout, time ``tu`` us) into
    ``buf``: its length, or 0 where :func:`airship.io.mavlink.encode_sensors` raises (a value
    non-finite or beyond the float32 range). Frames get sequence numbers ``seq`` .. ``seq+3``,
    and ``seq+4`` the session's NAMED_VALUE_INT when ``session`` > 0 (``HIL_RESET`` when
    ``reset`` is 1). ``iflags`` IFLAG_SIGNED leaves room for each frame's signature."""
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
    at = _finish(buf, at, ODO_LEN, seq, sysid, compid, ODO_ID, ODO_CRC, iflags)
    # AOA_SSA
    p = at + 10
    _put_uint(buf, p + AOA_T, tu, 8)
    _put_f32(buf, p + AOA_AOA, w[14], f4, b4)
    _put_f32(buf, p + AOA_SSA, w[15], f4, b4)
    at = _finish(buf, at, AOA_LEN, seq + 1, sysid, compid, AOA_ID, AOA_CRC, iflags)
    # AIRSPEED
    p = at + 10
    _put_f32(buf, p + AIR_SPEED, w[13], f4, b4)
    _put_f32(buf, p + AIR_PRESS, math.nan, f4, b4)
    _put_uint(buf, p + AIR_TEMP, 32767, 2)  # INT16_MAX: no temperature
    buf[p + AIR_FLAGS] = AIRSPEED_USING
    at = _finish(buf, at, AIR_LEN, seq + 2, sysid, compid, AIR_ID, AIR_CRC, iflags)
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
    at = _finish(buf, at, HSQ_LEN, seq + 3, sysid, compid, HSQ_ID, HSQ_CRC, iflags)
    if session <= 0:
        return at
    # NAMED_VALUE_INT: the SITL's session
    p = at + 10
    _put_uint(buf, p + NVI_T, (tu // 1000) & 0xFFFFFFFF, 4)
    _put_uint(buf, p + NVI_VALUE, session, 4)
    name = _RESET_BYTES if reset else _SESSION_BYTES
    for i in range(10):
        buf[p + NVI_NAME + i] = name[i]
    return _finish(buf, at, NVI_LEN, seq + 4, sysid, compid, NVI_ID, NVI_CRC, iflags)


@njit(cache=True)
def _frame_at(buf, at, n, pl, hdr, k, iflags):
    """Check the frame at ``buf[at]`` and copy its payload, zero-extended, into ``pl``; its
    message id (and ``hdr[k]`` = system, component, sequence, the frame's start and end), or
    -1 when it is not a well-formed frame of a message known here with the incompatibility
    flags ``iflags`` (0: unsigned; IFLAG_SIGNED: signed, the signature not checked here)."""
    if at + 12 > n or buf[at] != MARKER_V2 or buf[at + 2] != iflags or \
            k + 1 >= hdr.shape[0]:
        return -1
    plen = int(buf[at + 1])
    end = at + 12 + plen + (SIGNATURE_LEN if iflags else 0)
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
    elif msgid == NVI_ID:
        maxlen, extra = NVI_LEN, NVI_CRC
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
    hdr[k, 3], hdr[k, 4] = at, end
    return msgid


@njit(cache=True)
def _session_name(pl):
    """2 when the NAMED_VALUE_INT payload ``pl`` is named HIL_RESET, 1 HIL_SESS, else 0
    (the name ends at its first zero byte, as pymavlink reads it)."""
    reset, sess = True, True
    for i in range(10):
        c = pl[NVI_NAME + i]
        if c != _RESET_BYTES[i]:
            reset = False
        if c != _SESSION_BYTES[i]:
            sess = False
        if c == 0:
            break
    return 2 if reset else (1 if sess else 0)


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
def decode_sensor_frames(buf, n, out, hdr, sess, iflags):
    """The measurement of a sensor datagram ``buf[:n]`` into ``out`` (the ``S_*`` layout), as
    :func:`~airship.io.mavlink.decode_sensors` of :meth:`~airship.io.mavlink.Codec.decode`
    gives it, and its session into ``sess`` (id, 1 for HIL_RESET; 0, 0 when none: the first
    HIL_SESS or HIL_RESET NAMED_VALUE_INT of a value in 1 .. SESSION_MAX counts). Returns the
    number of frames (their ids in ``hdr``) when there is a measurement, ``-(frames) - 2``
    when the frames are good but hold none, and -1 when the datagram is not made of
    well-formed frames known here with the flags ``iflags`` (the general path must decode
    it)."""
    pl = np.empty(MAX_PAYLOAD, np.uint8)
    f4 = np.empty(1, np.float32)
    b4 = f4.view(np.uint8)
    w = np.empty(16)
    at, k, t_odo, t_aoa, have = 0, 0, -1, -2, 0
    sess[0], sess[1] = 0, 0
    if n == 0:
        return -1  # counted as empty by the general path
    while at < n:
        msgid = _frame_at(buf, at, n, pl, hdr, k, iflags)
        if msgid < 0:
            return -1
        at = hdr[k, 4]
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
        elif msgid == NVI_ID and sess[0] == 0:
            named = _session_name(pl)
            value = _get_uint(pl, NVI_VALUE, 4)  # int32: above 2^31 is negative
            if named and 0 < value <= SESSION_MAX:
                sess[0], sess[1] = value, named == 2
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
def encode_actuator_frame(buf, act, scales, tu, mode, flags, period_us, seq, sysid, compid,
                          session, iflags):
    """HIL_ACTUATOR_CONTROLS of the physical command ``act`` (7,) into ``buf``, the
    ``session`` in channel 14: its length, or 0 for a non-finite command (where
    :func:`~airship.io.mavlink.encode_actuators` raises). ``iflags`` IFLAG_SIGNED leaves room
    for the signature."""
    for i in range(N_ACT):
        if not math.isfinite(act[i]):
            return 0
    f4 = np.empty(1, np.float32)
    b4 = f4.view(np.uint8)
    buf[:ACTUATOR_DATAGRAM_MAX] = 0
    p = 10
    _put_uint(buf, p + ACT_T, tu, 8)
    _put_uint(buf, p + ACT_FLAGS, flags, 8)
    for i in range(N_ACT):
        r = act[i] / scales[i]
        _put_f32(buf, p + ACT_CONTROLS + 4 * i, 1.0 if r > 1.0 else (-1.0 if r < -1.0 else r),
                 f4, b4)
    _put_f32(buf, p + ACT_CONTROLS + 4 * SESSION_CHANNEL, float(session), f4, b4)
    _put_f32(buf, p + ACT_CONTROLS + 4 * NEXT_CHANNEL, float(period_us), f4, b4)
    buf[p + ACT_MODE] = mode
    return _finish(buf, 0, ACT_LEN, seq, sysid, compid, ACT_ID, ACT_CRC, iflags)


@njit(cache=True)
def decode_actuator_frames(buf, n, act, info, scales, hdr, iflags):
    """The HIL_ACTUATOR_CONTROLS frames of ``buf[:n]``, as
    :func:`~airship.io.mavlink.decode_actuators` gives them, for the first one of the session
    ``info[4]`` (channel 14) that answers ``info[0]`` (time_usec): ``act`` (7,) physical,
    ``info[1]`` its period (us, channel 15, 0 for none), ``info[2]`` its mode bits. Returns
    the number of frames (ids in ``hdr``) and sets ``info[3]`` to the answers of the session
    to other times before it (stale) and ``info[5]`` to those of another session, or -1 when
    the datagram is not made of well-formed frames known here with the flags ``iflags``."""
    pl = np.empty(MAX_PAYLOAD, np.uint8)
    f4 = np.empty(1, np.float32)
    b4 = f4.view(np.uint8)
    at, k, stale, other, found = 0, 0, 0, 0, False
    if n == 0:
        return -1
    want, session = info[0], info[4]
    while at < n:
        msgid = _frame_at(buf, at, n, pl, hdr, k, iflags)
        if msgid < 0:
            return -1
        at = hdr[k, 4]
        k += 1
        if msgid != ACT_ID:
            continue
        if found:
            continue  # the first answer counts, as on the general path
        if _get_f32(pl, ACT_CONTROLS + 4 * SESSION_CHANNEL, f4, b4) != session:
            other += 1
            continue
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
    info[3], info[5] = stale, other
    _sources(hdr, k)
    return k if found else -k - 2


# ---------------------------------------------------------------------------------------------
# The two ends.


class _Link:
    """A codec's ids, sequence and counters, fed by the compiled path; with a key on the codec,
    the signing of what is sent and the check of what is received (its verifier)."""

    def __init__(self, codec: mav.Codec):
        self.codec = codec
        self.buf = np.zeros(max(SENSOR_DATAGRAM_MAX, ACTUATOR_DATAGRAM_MAX) + 16, np.uint8)
        self.hdr = np.zeros((_MAX_FRAMES + 1, 5), np.int64)
        self.iflags = IFLAG_SIGNED if codec.key is not None else 0
        # The codec's own signing state: one timestamp and one table of streams for both
        # paths, so that a frame taken on one is a replay on the other.
        self._verifier = codec._verifier
        self.link_id = codec._mav.signing.link_id
        self.ignored = 0  # datagrams of the peer's port taken by neither path (see users)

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

    def _sign(self, data: bytearray) -> bytes:
        """Every frame of ``data`` (signed frames, their signatures to fill) signed: the link
        id, the next timestamp and the signature (:func:`airship.io.signing.signature`)."""
        frames, at, n = [], 0, len(data)
        while at < n:
            end = at + 12 + data[at + 1]
            frames.append((at, end))
            at = end + SIGNATURE_LEN
        v, link = self._verifier, self.link_id
        key, stamp = v.key, v.reserve(len(frames))
        for at, end in frames:
            data[end] = link
            data[end + 1:end + 7] = stamp.to_bytes(6, "little")
            data[end + 7:end + 13] = signing.signature(key, data[at:end + 7])
            stamp += 1
        return bytes(data)

    def _framed(self, n: int) -> bytes:
        return self._sign(bytearray(self.buf[:n])) if self.iflags else self.buf[:n].tobytes()

    def fresh(self, datagram: bytes) -> bytes:
        """``datagram`` (made by this end) to send again: the same bytes, or with a key signed
        anew, since its old timestamps would make it a replay to the receiver."""
        return self._sign(bytearray(datagram)) if self.iflags else datagram

    def _authentic(self, data: bytes, frames: int) -> bool:
        """With a key: whether every one of the ``frames`` the kernel framed in ``data`` (their
        positions in ``hdr``) is genuine and new, by the codec's verifier, in order; a frame
        that fails is counted on the codec by reason and the datagram is taken by no path."""
        v, c, ok = self._verifier, self.codec, True
        for sysid, compid, _, start, end in self.hdr[:frames].tolist():
            reason = v.check(data[start:end], sysid, compid)
            if reason is not None:
                setattr(c, reason, getattr(c, reason) + 1)
                ok = False
        if ok:
            c.signed += frames
        else:
            c.datagrams += 1
            self.ignored += 1
        return ok

    def _decoded(self, data: bytes) -> tuple[list, bool]:
        """The general path: the codec's messages, with a key only the signed ones (the codec
        has checked them, dropping and counting those that fail, and counted the unsigned
        ones, which the HIL link refuses); and whether signing refused any frame."""
        if not self.iflags:
            return self.codec.decode(data), False
        c = self.codec
        before = sum(getattr(c, r) for r in signing.REASONS)
        msgs = c.decode(data)
        taken = [m for m in msgs if m.get_signed()]
        refused = len(taken) < len(msgs) or sum(getattr(c, r) for r in signing.REASONS) > before
        return taken, refused

    def refused(self) -> dict[str, int]:
        """Frames refused by signing, by reason (empty without a key): ``unsigned`` and
        :data:`airship.io.signing.REASONS`."""
        if not self.iflags:
            return {}
        c = self.codec
        return {k: getattr(c, k) for k in ("unsigned", *signing.REASONS)}


def session_of(msgs) -> tuple[int, bool]:
    """(session, announced as new) of a decoded sensor datagram, as the compiled decoder reads
    it: the first NAMED_VALUE_INT named HIL_SESS or HIL_RESET with a value in 1 ..
    SESSION_MAX; (0, False) when there is none."""
    for m in msgs:
        if m.get_msgId() == NVI_ID and m.name in (SESSION_NAME, RESET_NAME) and \
                0 < m.value <= SESSION_MAX:
            return m.value, m.name == RESET_NAME
    return 0, False


class SensorLink(_Link):
    """The SITL's end: sensor datagrams out, actuator answers in.

    ``session`` (0: none, the plain HIL messages) goes out in every datagram, announced as
    new (HIL_RESET) until an answer of the session comes; only answers that echo it are taken,
    the others counted in ``other_session``."""

    def __init__(self, codec: mav.Codec, profile, home: Home = HOME_ORIGIN, session: int = 0):
        super().__init__(codec)
        if not (isinstance(session, int) and 0 <= session <= SESSION_MAX):
            raise ValueError(f"a session is an integer in 0..{SESSION_MAX}, got {session!r}")
        self.profile = profile
        self.home = home
        self.scales = mav.actuator_scales(profile)
        self.info = np.zeros(6, np.int64)
        self.session = session
        self.reset = 1 if session else 0
        self.other_session = 0

    def datagram(self, v: np.ndarray, tu: int) -> bytes:
        """The sensor datagram of the sample ``v`` (``S_*`` layout) at ``tu`` us."""
        c, h = self.codec, self.home
        n = encode_sensor_frames(self.buf, v, tu, c.next_seq, c.src_system, c.src_component,
                                 h.lat_deg, h.lon_deg, h.alt_m, self.session, self.reset,
                                 self.iflags) if 0 <= tu < _I64 else 0
        if n == 0:  # the general path raises with the reason
            m = Measurement.of(v)
            msgs = mav.encode_sensors(tu, m.p_n, m.q, m.v_b, m.w_b, m.airspeed, m.alpha,
                                      m.beta, h)
            if self.session:
                msgs.append(_D.MAVLink_named_value_int_message(
                    (tu // 1000) & 0xFFFFFFFF, (RESET_NAME if self.reset else
                                                SESSION_NAME).encode(), self.session))
            return c.encode_datagram(msgs)
        c.advance_seq(5 if self.session else 4)
        return self._framed(n)

    def answers(self, data: bytes, tu: int) -> tuple[np.ndarray | None, float, bool, int]:
        """(act, period s, armed, stale) from the HIL_ACTUATOR_CONTROLS of the session in
        ``data`` that answer ``tu``; act is None when none does. A datagram that holds no
        answer for ``tu`` only because its answers are stale, of another session or refused
        by signing counts in ``ignored``."""
        b = np.frombuffer(data, np.uint8)
        info = self.info
        info[0] = tu if 0 <= tu < _I64 else -1
        info[4] = self.session
        act = np.empty(N_ACT)
        k = decode_actuator_frames(b, b.size, act, info, self.scales, self.hdr,
                                   self.iflags) if info[0] >= 0 else -1
        if k != -1:
            frames = k if k >= 0 else -k - 2
            if self.iflags and not self._authentic(data, frames):
                return None, 0.0, False, 0
            self._received(frames)
            self.other_session += int(info[5])
            if k < 0:
                if info[3] or info[5]:
                    self.ignored += 1
                return None, 0.0, False, int(info[3])
            self.reset = 0
            period = float(np.int32(info[1]).view(np.float32)) * 1e-6
            return act, period, bool(info[2] & mav.MAV_MODE_FLAG_SAFETY_ARMED), int(info[3])
        out, stale, other = (None, 0.0, False), 0, 0
        msgs, refused = self._decoded(data)
        for msg in msgs:  # the general path: the first answer counts
            if msg.get_msgId() != mav.MSG_ID_HIL_ACTUATOR_CONTROLS:
                continue
            if msg.controls[SESSION_CHANNEL] != self.session:
                other += 1
                continue
            msg_tu, a = mav.decode_actuators(msg, self.profile)
            if msg_tu == tu:
                out = (a, mav.actuator_period(msg), bool(msg.mode & mav.MAV_MODE_FLAG_SAFETY_ARMED))
                self.reset = 0
                break
            stale += 1
        self.other_session += other
        if out[0] is None and (stale or other or refused):
            self.ignored += 1
        return (*out, stale)

    def latest(self, data: bytes) -> np.ndarray | None:
        """Real time: the command of the last HIL_ACTUATOR_CONTROLS of the session in
        ``data``, whatever time it answers (None: none)."""
        act = None
        for msg in self._decoded(data)[0]:
            if msg.get_msgId() != mav.MSG_ID_HIL_ACTUATOR_CONTROLS:
                continue
            if msg.controls[SESSION_CHANNEL] != self.session:
                self.other_session += 1
                continue
            act = mav.decode_actuators(msg, self.profile)[1]
            self.reset = 0
        return act


class ActuatorLink(_Link):
    """The autopilot's end: sensor datagrams in, actuator answers out. After
    :meth:`measurement`, ``session`` and ``reset`` are those of the datagram decoded (0 and
    False: it carried none)."""

    def __init__(self, codec: mav.Codec, profile):
        super().__init__(codec)
        self.profile = profile
        self.scales = mav.actuator_scales(profile)
        self.sess = np.zeros(2, np.int64)
        self.session, self.reset = 0, False

    def measurement(self, data: bytes) -> Measurement | None:
        """The measurement of a sensor datagram, or None (see
        :func:`~airship.io.mavlink.decode_sensors`)."""
        b = np.frombuffer(data, np.uint8)
        v = np.empty(S.N_SENSORS)
        k = decode_sensor_frames(b, b.size, v, self.hdr, self.sess, self.iflags)
        if k == -1:
            msgs = self._decoded(data)[0]
            self.session, self.reset = session_of(msgs)
            return mav.decode_sensors(msgs)
        frames = k if k >= 0 else -k - 2
        if self.iflags and not self._authentic(data, frames):
            self.session, self.reset = 0, False
            return None
        self._received(frames)
        session, reset = self.sess.tolist()
        self.session, self.reset = session, reset == 1
        return Measurement.of(v) if k >= 0 else None

    def answer(self, tu: int, cmd, lockstep: bool, armed: bool, period_us: int,
               session: int = 0) -> bytes:
        """HIL_ACTUATOR_CONTROLS answering ``tu`` in ``session`` (see
        :func:`~airship.io.mavlink.encode_actuators`, whose errors it raises)."""
        mode, flags = mav.actuator_mode_flags(lockstep, armed)
        c = self.codec
        a = np.asarray(cmd, dtype=np.float64)
        n = 0
        if a.shape == (N_ACT,) and 0 <= tu < _I64 and \
                isinstance(period_us, int) and 0 <= period_us < 2**24:
            n = encode_actuator_frame(self.buf, a, self.scales, tu, mode, flags, period_us,
                                      c.next_seq, c.src_system, c.src_component, session,
                                      self.iflags)
        if n == 0:  # the general path raises with the reason
            msg = mav.encode_actuators(tu, a, self.profile, lockstep=lockstep, armed=armed,
                                       period_us=period_us)
            msg.controls[SESSION_CHANNEL] = float(session)
            return c.encode(msg)
        c.advance_seq(1)
        return self._framed(n)
