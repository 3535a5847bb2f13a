"""Property-based fuzzing of the wire: ``Codec.decode``, the compiled HIL decoders of
``airship/io/hil_wire.py`` against pymavlink's path, and encode -> decode round trips against
the wire rounding of ``airship/io/mavlink.py``.

The rule of every port: any datagram may be garbage, a replay or an attack; a malformed packet
is counted and dropped, nothing raises out of a decoder, and a valid frame behind garbage
still decodes. Times are kept below 2^63 here; the xfail tests at the end show what happens
above.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from airship.io import hil_wire as W
from airship.io import mavlink as mav
from airship.mission.geodesy import Home
from airship.physics import state as S
from airship.physics import vehicle as V
from airship.physics.state import Measurement

D = mav.dialect
PROFILE = V.PAPER_DT
HOME = Home(30.5, 114.3, 20.0)
SCALES = mav.actuator_scales(PROFILE)
TU_MAX = 2**63 - 1  # times above: see the xfail tests at the end
COV = [math.nan] * 21
F32_MAX = 3.4028234663852886e38
FAST = settings(max_examples=150, deadline=None, database=None)

f32 = st.floats(width=32)  # NaN and infinities included
ids = st.integers(1, 255)
seqs = st.integers(0, 255)
times = st.one_of(st.sampled_from([0, 1, 123456, 2**32, 2**40, TU_MAX]),
                  st.integers(0, TU_MAX))
# Finite values of every size: most travel, the ones beyond float32 are refused by the encoder.
finite = st.one_of(st.floats(-1e4, 1e4), st.floats(width=32, allow_nan=False,
                                                   allow_infinity=False),
                   st.floats(allow_nan=False, allow_infinity=False),
                   st.sampled_from([0.0, -0.0, F32_MAX, -F32_MAX, mav._F32_OVERFLOW,
                                    math.nextafter(mav._F32_OVERFLOW, 0.0), 1e-45, 5e-324]))


# ---------------------------------------------------------------------------------------------
# Messages and frames.


def _f(v):
    return [float(x) for x in v]


def odometry(t, frame, child, vals):
    return D.MAVLink_odometry_message(t, frame, child, *vals[:3], vals[3:7], *vals[7:13], COV,
                                      COV, 0, D.MAV_ESTIMATOR_TYPE_UNKNOWN, 0)


@st.composite
def sensor_messages(draw, t=None):
    """One message a sensor datagram may hold (or that may get into one): the SITL's, with
    random float32 values (NaN, infinities), frames, times; or another message."""
    t = draw(times) if t is None else t
    kind = draw(st.sampled_from(["odo", "odo", "aoa", "air", "act", "hb", "text", "param",
                                 "session"]))
    if kind == "odo":
        frame = draw(st.sampled_from([mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_NED, 0, 20]))
        child = draw(st.sampled_from([mav.MAV_FRAME_BODY_FRD, mav.MAV_FRAME_BODY_FRD, 1, 8]))
        return odometry(t, frame, child, draw(st.lists(f32, min_size=13, max_size=13)))
    if kind == "aoa":
        return D.MAVLink_aoa_ssa_message(t, draw(f32), draw(f32))
    if kind == "air":
        return D.MAVLink_airspeed_message(draw(st.integers(0, 255)), draw(f32),
                                          draw(st.integers(-32768, 32767)), draw(f32),
                                          draw(st.integers(0, 255)))
    if kind == "act":
        return D.MAVLink_hil_actuator_controls_message(
            t, draw(st.lists(f32, min_size=16, max_size=16)), draw(st.integers(0, 255)),
            draw(st.integers(0, 2**64 - 1)))
    if kind == "session":
        return session_message(draw)
    if kind == "hb":
        return mav.heartbeat(draw(st.integers(0, 2**32 - 1)), draw(st.booleans()))
    if kind == "text":
        return mav.statustext(mav.MAV_SEVERITY_INFO, draw(st.text(max_size=50)))[0]
    return D.MAVLink_param_set_message(1, 1, draw(st.binary(max_size=16)), draw(f32), 9)


def session_message(draw):
    """A NAMED_VALUE_INT that may be the SITL's session: its names and others near them,
    values in and out of 1 .. SESSION_MAX."""
    name = draw(st.one_of(st.sampled_from([b"HIL_SESS", b"HIL_RESET", b"HIL_SESS\x00x",
                                           b"HIL_SES", b"HIL_RESETS", b"hil_sess"]),
                          st.binary(max_size=10)))
    value = draw(st.one_of(st.sampled_from([0, 1, -1, W.SESSION_MAX, W.SESSION_MAX + 1,
                                            2**31 - 1, -2**31]),
                           st.integers(-2**31, 2**31 - 1)))
    return D.MAVLink_named_value_int_message(draw(st.integers(0, 2**32 - 1)), name, value)


@st.composite
def sensor_sets(draw):
    """The SITL's four messages of one step (finite values), maybe edited: a message dropped,
    times that disagree, the order changed, others added."""
    t = draw(times)
    vals = draw(st.lists(st.floats(width=32, allow_nan=False, allow_infinity=False),
                         min_size=16, max_size=16))
    msgs = mav.encode_sensors(t, vals[0:3], vals[3:7], vals[7:10], vals[10:13], vals[13],
                              vals[14] * mav.DEG / 2, vals[15] * mav.DEG / 2, HOME) \
        if all(abs(v) < 1e30 for v in vals) else []
    edit = draw(st.sampled_from(["none", "none", "drop", "time", "shuffle", "extra"]))
    if edit == "drop" and msgs:
        del msgs[draw(st.integers(0, len(msgs) - 1))]
    elif edit == "time" and msgs:
        msgs[1] = D.MAVLink_aoa_ssa_message(draw(times), msgs[1].AOA, msgs[1].SSA)
    elif edit == "shuffle":
        msgs = draw(st.permutations(msgs))
    elif edit == "extra":
        msgs.insert(draw(st.integers(0, len(msgs))), draw(sensor_messages(t=t)))
    if draw(st.booleans()):  # the session, as the SITL sends it, or near it
        msgs.insert(draw(st.integers(0, len(msgs))), session_message(draw))
    return msgs


def frame(msg, sysid=1, compid=1, seq=0, how="v2") -> bytes:
    """``msg`` framed as MAVLink 2, MAVLink 1 (ids below 256) or signed MAVLink 2."""
    m = D.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    m.seq = seq
    if how == "signed":
        m.signing.secret_key = bytes(range(32))
        m.signing.sign_outgoing = True
    v1 = how == "v1" and msg.get_msgId() < 256
    return bytes(msg.pack(m, force_mavlink1=v1))


@st.composite
def frames_of(draw, msgs):
    how = draw(st.sampled_from(["v2", "v2", "v2", "v1", "signed"]))
    return frame(draw(msgs), draw(ids), draw(ids), draw(seqs), how)


@st.composite
def unknown_frames(draw):
    """A well-formed MAVLink 2 frame, CRC and all, of a message id the dialect does not have."""
    msgid = draw(st.integers(0, 2**24 - 1).filter(lambda i: i not in D.mavlink_map))
    payload = draw(st.binary(min_size=1, max_size=60))
    head = bytes([0xFD, len(payload), 0, 0, draw(seqs), draw(ids), draw(ids)]) \
        + msgid.to_bytes(3, "little")
    crc = D.x25crc(head[1:] + payload + bytes([draw(st.integers(0, 255))])).crc
    return head + payload + crc.to_bytes(2, "little")


@st.composite
def corrupted(draw, frames):
    """A valid frame with a random corruption: bits flipped, cut short, garbage inserted."""
    b = bytearray(draw(frames))
    how = draw(st.sampled_from(["flip", "flips", "cut", "insert", "header"]))
    if how in ("flip", "flips"):
        for _ in range(1 if how == "flip" else draw(st.integers(2, 8))):
            b[draw(st.integers(0, len(b) - 1))] ^= 1 << draw(st.integers(0, 7))
    elif how == "cut":
        del b[draw(st.integers(1, len(b) - 1)):]
    elif how == "insert":
        at = draw(st.integers(1, len(b) - 1))
        b[at:at] = draw(st.binary(min_size=1, max_size=8))
    else:  # the length or flags byte
        b[draw(st.integers(1, 2))] = draw(st.integers(0, 255))
    return bytes(b)


GARBAGE = st.one_of(st.binary(max_size=40),
                    st.lists(st.sampled_from([0xFD, 0xFE, 0x00, 0xFF, 0x01]),
                             max_size=12).map(bytes))


@st.composite
def datagrams(draw, frames):
    """(datagram, spans of the intact valid frames in it): frames, corrupted frames, garbage and
    frames of unknown ids, concatenated."""
    pieces = draw(st.lists(st.one_of(frames.map(lambda f: ("frame", f)),
                                     corrupted(frames).map(lambda f: ("bad", f)),
                                     GARBAGE.map(lambda f: ("bad", f)),
                                     unknown_frames().map(lambda f: ("unknown", f))),
                           max_size=8))
    buf, intact, unknown = b"", [], []
    for kind, piece in pieces:
        span = (len(buf), len(buf) + len(piece))
        (intact if kind == "frame" else unknown if kind == "unknown" else []).append(span)
        buf += piece
    return buf, intact, unknown


ANY_FRAMES = frames_of(st.one_of(sensor_messages(), st.builds(
    lambda s: D.MAVLink_mission_item_int_message(1, 1, *s), st.tuples(
        st.integers(0, 65535), st.integers(0, 255), st.integers(0, 65535), st.integers(0, 255),
        st.integers(0, 255), f32, f32, f32, f32, st.integers(-2**31, 2**31 - 1),
        st.integers(-2**31, 2**31 - 1), f32, st.integers(0, 255)))))


def spans_of(data: bytes, msgs) -> list[tuple[int, int]]:
    """Where each decoded message lies in ``data``: the leftmost place of its bytes after the
    previous one (the decoder scans left to right and takes the first frame that decodes)."""
    out, at = [], 0
    for m in msgs:
        b = bytes(m.get_msgbuf())
        i = data.find(b, at)
        assert i >= 0, (m, data)
        out.append((i, i + len(b)))
        at = i + len(b)
    return out


def check_decode(data: bytes, intact=(), unknown=()):
    """Decode ``data`` with a fresh codec and check every property of the drop counters."""
    codec = mav.Codec()
    out = codec.decode(data)
    spans = spans_of(data, out)
    assert not any(isinstance(m, D.MAVLink_unknown) for m in out)
    # Every byte is either in a decoded frame or counted as dropped, run by run.
    ends = [0] + [x for s in spans for x in s] + [len(data)]
    runs = [(ends[k], ends[k + 1]) for k in range(0, len(ends), 2)]
    assert codec.bad_bytes == sum(b - a for a, b in runs)
    assert codec.bad == sum(1 for a, b in runs if b > a)
    assert (codec.datagrams, codec.received, codec.empty) == (1, len(out), int(not data))
    # A valid frame decodes wherever it is, unless a frame that decoded before it covers its
    # start (only a CRC collision of the garbage in front can make one).
    for s, e in intact:
        assert (s, e) in spans or any(a < s < b for a, b in spans), (data, s, e, spans)
    for span in unknown:
        assert span not in spans
    return codec, out


# ---------------------------------------------------------------------------------------------
# Codec.decode.


@FAST
@given(st.binary(max_size=700), st.sampled_from([bytes, bytearray, memoryview]))
def test_decode_never_raises_on_any_bytes(data, kind):
    codec = mav.Codec()
    out = codec.decode(kind(data))
    assert codec.received == len(out) and codec.datagrams == 1
    check_decode(data)


@settings(max_examples=300, deadline=None, database=None)
@given(datagrams(ANY_FRAMES))
def test_decode_of_corrupted_and_concatenated_frames(case):
    data, intact, unknown = case
    check_decode(data, intact, unknown)


@FAST
@given(GARBAGE | st.binary(max_size=300), ANY_FRAMES)
@example(b"\xfd\x09garbage" * 5, frame(mav.heartbeat(0, False)))
@example(b"\xfe", frame(mav.heartbeat(0, False)))
@example(b"\xfd\xff\x00", frame(mav.heartbeat(0, False)))
def test_a_valid_frame_after_garbage_still_decodes(garbage, f):
    data = garbage + f
    codec, out = check_decode(data, intact=[(len(garbage), len(data))])
    if b"\xfd" not in garbage and b"\xfe" not in garbage:  # nothing there can start a frame
        assert len(out) == 1 and bytes(out[0].get_msgbuf()) == f
        assert (codec.bad, codec.bad_bytes) == (int(bool(garbage)), len(garbage))


@FAST
@given(st.lists(st.booleans(), min_size=1, max_size=300), ids, ids, seqs)
def test_lost_counts_the_packets_missing_by_sequence(kept, sysid, compid, seq0):
    """One source's packets, some never arriving: ``lost`` counts them while the gaps are below
    128 (a larger gap reads as a restart or a reordering)."""
    sender = mav.Codec(sysid, compid)
    sender.advance_seq(seq0)
    rx = mav.Codec()
    packets = [sender.encode(mav.heartbeat(k, False)) for k in range(len(kept))]
    got = [p for p, keep in zip(packets, kept, strict=True) if keep]
    for p in got:
        assert len(rx.decode(p)) == 1
    idx = [k for k, keep in enumerate(kept) if keep]
    gaps = [b - a - 1 for a, b in zip(idx, idx[1:], strict=False)]
    assert rx.lost == sum(g % 256 for g in gaps if g % 256 < 128)
    assert rx.bad == 0 and rx.received == len(got)


# ---------------------------------------------------------------------------------------------
# The compiled HIL decoders against pymavlink's path.


def general_answers(codec, data, tu, session=0, other=None):
    """What ``SensorLink.answers`` gives through pymavlink (its documented general path) for
    the ``session``; ``other`` (a one-item list) counts the answers of other sessions."""
    out, stale = (None, 0.0, False), 0
    for msg in codec.decode(data):
        if msg.get_msgId() != mav.MSG_ID_HIL_ACTUATOR_CONTROLS:
            continue
        if msg.controls[W.SESSION_CHANNEL] != session:
            if other is not None:
                other[0] += 1
            continue
        msg_tu, a = mav.decode_actuators(msg, PROFILE)
        if msg_tu == tu:
            out = (a, mav.actuator_period(msg), bool(msg.mode & mav.MAV_MODE_FLAG_SAFETY_ARMED))
            break
        stale += 1
    return (*out, stale)


def same_measurement(got, want):
    assert (got is None) == (want is None)
    if got is not None:
        assert isinstance(got, Measurement)
        assert np.array_equal(got.values, want.values)


def same_answers(got, want):
    (act, period, armed, stale), (act2, period2, armed2, stale2) = got, want
    assert (act is None) == (act2 is None)
    if act is not None:
        assert np.array_equal(act, act2, equal_nan=True)
        assert (period, armed) == (period2, armed2)
    assert stale == stale2


def _damaged(draw, data: bytes, ways: list[str]) -> bytes:
    """``data`` as it is (four to one against each of ``ways``) or damaged one way: a bit
    flipped, cut short, garbage inserted, or garbage before it."""
    what = draw(st.sampled_from(["none"] * 4 + ways))
    if what == "flip" and data:
        b = bytearray(data)
        b[draw(st.integers(0, len(b) - 1))] ^= 1 << draw(st.integers(0, 7))
        return bytes(b)
    if what == "cut" and data:
        return data[:draw(st.integers(0, len(data) - 1))]
    if what == "garbage":
        at = draw(st.integers(0, len(data)))
        return data[:at] + draw(GARBAGE) + data[at:]
    if what == "prefix":
        return draw(GARBAGE) + data
    return data


@st.composite
def sensor_datagram(draw):
    """Frames of sensor sets and stray messages, from one or several sources, maybe corrupted."""
    msgs = draw(st.one_of(sensor_sets(), st.lists(sensor_messages(), max_size=6)))
    sysid, compid, seq = draw(ids), draw(ids), draw(seqs)
    parts = []
    for k, m in enumerate(msgs):
        if draw(st.integers(0, 9)) == 0:  # another source
            parts.append(frame(m, draw(ids), draw(ids), draw(seqs)))
        else:
            how = draw(st.sampled_from(["v2"] * 8 + ["v1", "signed"]))
            parts.append(frame(m, sysid, compid, (seq + k) & 0xFF, how))
    return _damaged(draw, b"".join(parts), ["flip", "cut", "garbage", "prefix"])


@FAST
@given(st.binary(max_size=600))
def test_sensor_decoder_on_any_bytes_is_pymavlinks(data):
    fast, slow = mav.Codec(), mav.Codec()
    same_measurement(W.ActuatorLink(fast, PROFILE).measurement(data),
                     mav.decode_sensors(slow.decode(data)))
    assert fast.stats() == slow.stats()


@settings(max_examples=200, deadline=None, database=None)
@given(st.lists(sensor_datagram(), min_size=1, max_size=4))
def test_sensor_decoder_on_edited_datagrams_is_pymavlinks(datagrams):
    """Sensor datagrams with values NaN or infinite, frames and times that disagree, missing or
    extra messages, several sources, MAVLink 1 and signed frames, corruption: the compiled
    decoder gives what pymavlink's path gives, counters included, datagram after datagram."""
    fast, slow = mav.Codec(), mav.Codec()
    link = W.ActuatorLink(fast, PROFILE)
    for data in datagrams:
        msgs = slow.decode(data)
        same_measurement(link.measurement(data), mav.decode_sensors(msgs))
        assert (link.session, link.reset) == W.session_of(msgs)
        assert fast.stats() == slow.stats()


def actuator_controls(tu, session=0):
    """HIL_ACTUATOR_CONTROLS answering ``tu`` or another time, random channels (NaN, inf,
    beyond +-1), mode and flags; the period channel integral (fractions: see the xfail); the
    session channel ``session`` or another value."""
    period = st.one_of(st.integers(-10, 2**24 + 10).map(float),
                       st.sampled_from([math.nan, math.inf, -math.inf, 2.0**30]))
    echo = st.one_of(st.just(float(session)), st.just(float(session)), f32,
                     st.integers(0, W.SESSION_MAX).map(float))
    return st.builds(
        lambda t, c, e, p, mode, flags: D.MAVLink_hil_actuator_controls_message(
            t, c[:W.SESSION_CHANNEL] + [e, p], mode, flags),
        st.one_of(st.just(tu), times), st.lists(f32, min_size=16, max_size=16), echo, period,
        st.integers(0, 255), st.integers(0, 2**64 - 1))


@st.composite
def actuator_datagram(draw, tu, session=0):
    msgs = draw(st.lists(st.one_of(actuator_controls(tu, session), sensor_messages()),
                         max_size=5))
    sysid, compid = draw(ids), draw(ids)
    parts = [frame(m, sysid, compid, k, draw(st.sampled_from(["v2"] * 6 + ["v1", "signed"])))
             for k, m in enumerate(msgs)]
    return _damaged(draw, b"".join(parts), ["flip", "cut", "garbage"])


@FAST
@given(st.binary(max_size=400), times)
def test_actuator_decoder_on_any_bytes_is_pymavlinks(data, tu):
    fast, slow = mav.Codec(), mav.Codec()
    same_answers(W.SensorLink(fast, PROFILE).answers(data, tu), general_answers(slow, data, tu))
    assert fast.stats() == slow.stats()


@settings(max_examples=200, deadline=None, database=None)
@given(st.data())
def test_actuator_decoder_on_edited_datagrams_is_pymavlinks(data):
    """Answers of the link's session (none, or one drawn) and of others: the compiled decoder
    takes and counts what pymavlink's path does."""
    tu = data.draw(times)
    session = data.draw(st.one_of(st.just(0), st.integers(1, W.SESSION_MAX)))
    fast, slow = mav.Codec(), mav.Codec()
    link, other = W.SensorLink(fast, PROFILE, session=session), [0]
    for _ in range(data.draw(st.integers(1, 3))):
        d = data.draw(actuator_datagram(tu, session))
        same_answers(link.answers(d, tu), general_answers(slow, d, tu, session, other))
        assert fast.stats() == slow.stats()
        assert link.other_session == other[0]


# ---------------------------------------------------------------------------------------------
# Round trips: encode -> decode equals the wire rounding.


def reference_datagram(v, tu, seq):
    """The sensor datagram through pymavlink (tests/test_hil_wire.py's oracle)."""
    codec = mav.Codec(1, D.MAV_COMP_ID_USER1)
    codec.advance_seq(seq)
    m = Measurement.of(v)
    return codec.encode_datagram(mav.encode_sensors(tu, m.p_n, m.q, m.v_b, m.w_b, m.airspeed,
                                                    m.alpha, m.beta, HOME))


@settings(max_examples=200, deadline=None, database=None)
@given(st.lists(finite, min_size=S.N_SENSORS - 1, max_size=S.N_SENSORS - 1), times, seqs)
def test_sensor_round_trip_is_the_wire_rounding(vals, tu, seq):
    v = np.array([tu / 1e6, *vals])
    m = Measurement.of(v)
    args = (m.p_n, m.q, m.v_b, m.w_b, m.airspeed, m.alpha, m.beta)
    rounded = v.copy()
    codec = mav.Codec(1, D.MAV_COMP_ID_USER1)
    codec.advance_seq(seq)
    link = W.SensorLink(codec, PROFILE, HOME)
    if not mav.wire_round_sensors(rounded):  # beyond float32: every encoder refuses
        for encode in (lambda: link.datagram(v, tu), lambda: reference_datagram(v, tu, seq),
                       lambda: mav.wire_round_trip_measurement(tu, *args)):
            with pytest.raises(ValueError):
                encode()
        return
    data = link.datagram(v, tu)
    assert data == reference_datagram(v, tu, seq)
    fast, slow = mav.Codec(), mav.Codec()
    got = W.ActuatorLink(fast, PROFILE).measurement(data)
    want = mav.decode_sensors(slow.decode(data))
    assert np.array_equal(got.values, want.values) and fast.stats() == slow.stats()
    assert np.array_equal(got.values, mav.wire_round_trip_measurement(tu, *args).values)
    assert got.t == tu / 1e6 and np.array_equal(got.values[1:], rounded[1:])


@settings(max_examples=200, deadline=None, database=None)
@given(st.lists(finite | st.sampled_from([math.nan, math.inf, -math.inf]), min_size=7,
                max_size=7), times, st.booleans(), st.booleans(), st.integers(0, 2**24 - 1),
       seqs)
def test_actuator_round_trip_is_the_wire_rounding(act, tu, lockstep, armed, period, seq):
    act = np.array(act)
    codec = mav.Codec(1, 1)
    codec.advance_seq(seq)
    link = W.ActuatorLink(codec, PROFILE)
    if not np.all(np.isfinite(act)):
        for encode in (lambda: link.answer(tu, act, lockstep, armed, period),
                       lambda: mav.wire_round_actuators(act, SCALES),
                       lambda: mav.wire_round_trip_actuators(tu, act, PROFILE)):
            with pytest.raises(ValueError):
                encode()
        return
    data = link.answer(tu, act, lockstep, armed, period)
    ref = mav.Codec(1, 1)
    ref.advance_seq(seq)
    assert data == ref.encode(mav.encode_actuators(tu, act, PROFILE, lockstep=lockstep,
                                                   armed=armed, period_us=period))
    fast, slow = mav.Codec(), mav.Codec()
    got = W.SensorLink(fast, PROFILE).answers(data, tu)
    same_answers(got, general_answers(slow, data, tu))
    a, per, is_armed, stale = got
    assert np.array_equal(a, mav.wire_round_actuators(act, SCALES))
    assert np.array_equal(a, mav.wire_round_trip_actuators(tu, act, PROFILE)[1])
    assert (per, is_armed, stale) == (period * 1e-6, armed, 0)
    assert fast.stats() == slow.stats()
