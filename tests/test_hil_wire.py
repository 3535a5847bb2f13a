"""The compiled HIL framing against pymavlink: the same bytes out, the same values in.

Random samples cover the edge cases that change the bytes: zeros that MAVLink 2 trims from a
payload's end, negative and clipped HIL_STATE_QUATERNION integers, values at the float32 range,
non-finite values (the general path raises), and corrupted datagrams (the general path drops
and counts them exactly as before).
"""

import math

import numpy as np
import pytest

from airship.io import hil_wire as W
from airship.io import mavlink as mav
from airship.mission.geodesy import Home
from airship.physics import state as S
from airship.physics import vehicle as V
from airship.physics.state import Measurement

PROFILE = V.PAPER_DT
HOME = Home(30.5, 114.3, 20.0)
RNG = np.random.default_rng(20261218)


def _sample(rng, kind: int) -> np.ndarray:
    v = rng.normal(0.0, 1.0, S.N_SENSORS) * rng.choice([1e-3, 1.0, 30.0, 2e4], S.N_SENSORS)
    q = rng.normal(size=4)
    v[S.S_Q] = q / np.linalg.norm(q)
    v[S.S_AIRSPEED] = abs(v[S.S_AIRSPEED])
    if kind == 1:  # zeros at the ends of payloads: trimmed by MAVLink 2
        v[S.S_WB] = 0.0
        v[S.S_BETA] = 0.0
        v[S.S_AIRSPEED] = 0.0
    elif kind == 2:  # integers of HIL_STATE_QUATERNION clipped, angles huge
        v[S.S_PN] = [3e7, -4e7, 5e7]
        v[S.S_VB] = [1e6, -1e6, 3e5]
        v[S.S_ALPHA] = 1e30
    elif kind == 3:  # float32's largest finite
        v[S.S_PN.start] = 3.4028234663852886e38
    return v


def _reference_datagram(v, tu, seq):
    codec = mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1)
    codec.advance_seq(seq)
    m = Measurement.of(v)
    return codec.encode_datagram(mav.encode_sensors(tu, m.p_n, m.q, m.v_b, m.w_b, m.airspeed,
                                                    m.alpha, m.beta, HOME))


@pytest.mark.parametrize("kind", [0, 1, 2, 3])
def test_sensor_datagrams_are_pymavlinks_bytes(kind):
    for _ in range(200):
        v = _sample(RNG, kind)
        tu, seq = int(RNG.integers(0, 2**40)), int(RNG.integers(0, 256))
        codec = mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1)
        codec.advance_seq(seq)
        link = W.SensorLink(codec, PROFILE, HOME)
        assert link.datagram(v, tu) == _reference_datagram(v, tu, seq)
        assert codec.next_seq == (seq + 4) & 0xFF


def test_sensor_encoding_refuses_what_pymavlink_refuses():
    for bad in (math.nan, math.inf, 3.5e38):
        v = _sample(RNG, 0)
        v[S.S_VB.start] = bad
        link = W.SensorLink(mav.Codec(1, 25), PROFILE)
        with pytest.raises(ValueError):
            link.datagram(v, 10)


@pytest.mark.parametrize("kind", [0, 1, 2])
def test_sensor_decoding_equals_pymavlinks(kind):
    for _ in range(200):
        v = _sample(RNG, kind)
        tu = int(RNG.integers(0, 2**40))
        data = _reference_datagram(v, tu, int(RNG.integers(0, 256)))
        fast, slow = mav.Codec(), mav.Codec()
        got = W.ActuatorLink(fast, PROFILE).measurement(data)
        want = mav.decode_sensors(slow.decode(data))
        assert np.array_equal(got.values, want.values)
        assert fast.stats() == slow.stats()


def test_corrupted_sensor_datagrams_take_the_general_path():
    """Flipped bytes, truncation, garbage around frames, a missing message, a frame of another
    message: the fast decoder gives what the general one gives, counters included."""
    fast, slow = mav.Codec(), mav.Codec()
    link = W.ActuatorLink(fast, PROFILE)
    good = _reference_datagram(_sample(RNG, 0), 123456, 7)
    act = mav.Codec().encode(mav.encode_actuators(5, np.zeros(7), PROFILE))
    cases = [good[:-1], good[:50], b"\x00" + good, good + b"\xfd\x01", act, good + act,
             good[:good.index(b"\xfd", 1)], bytes(10), b""]
    for _ in range(300):
        b = bytearray(good)
        b[int(RNG.integers(0, len(b)))] ^= 1 << int(RNG.integers(0, 8))
        cases.append(bytes(b))
    for data in cases:
        got = link.measurement(data)
        want = mav.decode_sensors(slow.decode(data))
        assert (got is None) == (want is None)
        if got is not None:
            assert np.array_equal(got.values, want.values)
        assert fast.stats() == slow.stats(), data


def _commands(rng):
    for _ in range(300):
        a = rng.normal(0.0, 1.0, 7) * np.array([1e6, 1e6, 1.0, 0.3, 0.3, 0.3, 0.3]) \
            * rng.choice([0.0, 1e-3, 1.0, 10.0], 7)
        yield a


def test_actuator_answers_are_pymavlinks_bytes_and_values():
    for a in _commands(RNG):
        tu, seq = int(RNG.integers(0, 2**40)), int(RNG.integers(0, 256))
        armed, lockstep = bool(RNG.integers(2)), bool(RNG.integers(2))
        period = int(RNG.choice([0, 10000, 50000]))
        ref = mav.Codec(1, 1)
        ref.advance_seq(seq)
        want = ref.encode(mav.encode_actuators(tu, a, PROFILE, lockstep=lockstep, armed=armed,
                                               period_us=period))
        codec = mav.Codec(1, 1)
        codec.advance_seq(seq)
        got = W.ActuatorLink(codec, PROFILE).answer(tu, a, lockstep, armed, period)
        assert got == want
        fast, slow = mav.Codec(), mav.Codec()
        act, per, is_armed, stale = W.SensorLink(fast, PROFILE).answers(got, tu)
        msg = slow.decode(got)[0]
        msg_tu, act_ref = mav.decode_actuators(msg, PROFILE)
        assert msg_tu == tu and np.array_equal(act, act_ref, equal_nan=True)
        assert per == mav.actuator_period(msg) and is_armed == armed and stale == 0
        assert fast.stats() == slow.stats()


def test_actuator_answers_refuse_and_match_like_pymavlink():
    link = W.ActuatorLink(mav.Codec(), PROFILE)
    with pytest.raises(ValueError):
        link.answer(1, [math.nan] * 7, True, True, 0)
    with pytest.raises(ValueError):
        link.answer(1, np.zeros(7), True, True, -5)
    old = link.answer(1, np.ones(7), True, True, 10000)
    new = link.answer(2, np.full(7, 0.5), True, True, 10000)
    end = W.SensorLink(mav.Codec(), PROFILE)
    act, _, _, stale = end.answers(old + new, 2)  # an old answer first: stale, then the match
    assert stale == 1 and act[2] == pytest.approx(0.5)
    act, _, _, stale = end.answers(old, 2)
    assert act is None and stale == 1
    b = bytearray(new)
    b[20] ^= 0xFF
    assert end.answers(bytes(b), 2)[0] is None
    assert end.codec.bad == 1


# -- sessions and signing ---------------------------------------------------------------------

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(2, 34))


def _session_reference(v, tu, seq, session, name):
    msgs = mav.encode_sensors(tu, *_fields(v), HOME)
    msgs.append(mav.dialect.MAVLink_named_value_int_message((tu // 1000) & 0xFFFFFFFF,
                                                            name.encode(), session))
    codec = mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1)
    codec.advance_seq(seq)
    return codec.encode_datagram(msgs)


def _fields(v):
    m = Measurement.of(v)
    return m.p_n, m.q, m.v_b, m.w_b, m.airspeed, m.alpha, m.beta


def test_a_session_is_a_fifth_frame_announced_until_answered_and_echoed_in_channel_14():
    """The SITL's session travels in NAMED_VALUE_INT (pymavlink's bytes), HIL_RESET until an
    answer of the session comes, then HIL_SESS; the answer echoes it in channel 14; answers
    of another session or of none are not taken, and counted."""
    session = W.new_session()
    assert 1 <= session <= W.SESSION_MAX
    codec = mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1)
    sitl = W.SensorLink(codec, PROFILE, HOME, session=session)
    ap = W.ActuatorLink(mav.Codec(), PROFILE)
    v = _sample(RNG, 0)
    first = sitl.datagram(v, 1_500_000)
    assert first == _session_reference(v, 1_500_000, 0, session, W.RESET_NAME)
    assert codec.next_seq == 5
    assert ap.measurement(first) is not None and (ap.session, ap.reset) == (session, True)
    theirs = ap.answer(1_500_000, np.ones(7), True, True, 10000, session=7)
    act, _, _, stale = sitl.answers(theirs, 1_500_000)
    assert act is None and stale == 0 and sitl.other_session == 1 and sitl.reset == 1
    plain = ap.answer(1_500_000, np.ones(7), True, True, 10000)  # no session: channel 14 at 0
    assert sitl.answers(plain, 1_500_000)[0] is None and sitl.other_session == 2
    ours = ap.answer(1_500_000, np.ones(7), True, True, 10000, session=session)
    (msg,) = mav.Codec().decode(ours)
    assert msg.controls[W.SESSION_CHANNEL] == session
    ref = mav.encode_actuators(1_500_000, np.ones(7), PROFILE, period_us=10000)
    ref.controls[W.SESSION_CHANNEL] = float(session)
    codec_ref = mav.Codec(1, 1)
    codec_ref.advance_seq(2)
    assert ours == codec_ref.encode(ref)
    assert sitl.answers(ours, 1_500_000)[0] is not None and sitl.reset == 0
    second = sitl.datagram(v, 1_600_000)
    assert second == _session_reference(v, 1_600_000, 5, session, W.SESSION_NAME)
    assert ap.measurement(second) is not None and (ap.session, ap.reset) == (session, False)
    # The general path reads it too (a byte of garbage in front sends the datagram there).
    slow = W.ActuatorLink(mav.Codec(), PROFILE)
    assert slow.measurement(b"\x00" + second) is not None and slow.session == session
    # No session: the four plain frames, pymavlink's bytes as before.
    assert W.SensorLink(mav.Codec(1, 25), PROFILE, HOME).datagram(v, 5) == \
        _reference_datagram(v, 5, 0)
    with pytest.raises(ValueError):
        W.SensorLink(mav.Codec(), PROFILE, session=W.SESSION_MAX + 1)


def _signed_pair(key=KEY, ap_key=KEY):
    sitl = W.SensorLink(mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1, key=key), PROFILE, HOME,
                        session=4242)
    ap = W.ActuatorLink(mav.Codec(1, 1, key=ap_key), PROFILE)
    return sitl, ap


def test_signed_frames_are_mavlink_2_signing_and_checked_by_the_codecs_verifier():
    """With a key every frame is signed (pymavlink's own check agrees), the fast path takes
    signed datagrams and gives what the general path gives, and a resent datagram is signed
    anew."""
    sitl, ap = _signed_pair()
    v = _sample(RNG, 0)
    data = sitl.datagram(v, 10_000)
    theirs = mav.dialect.MAVLink(None)
    theirs.signing.secret_key = KEY
    at, frames = 0, 0
    while at < len(data):  # pymavlink checks each frame's signature
        n = 12 + data[at + 1] + 13
        assert data[at + 2] == mav.IFLAG_SIGNED
        assert theirs.decode(bytearray(data[at:at + n])).get_signed()
        at, frames = at + n, frames + 1
    assert frames == 5
    got = ap.measurement(data)
    slow_codec = mav.Codec(1, 1, key=KEY)
    want = mav.decode_sensors(slow_codec.decode(data))
    assert np.array_equal(got.values, want.values) and ap.session == 4242
    assert ap.codec.signed == 5 == slow_codec.signed
    assert ap.measurement(data) is None and ap.codec.replayed == 5  # the same frames again
    again = sitl.fresh(data)
    assert again != data and ap.measurement(again) is not None
    reply = ap.answer(10_000, np.ones(7), True, True, 10000, session=4242)
    assert reply[2] == mav.IFLAG_SIGNED and sitl.answers(reply, 10_000)[0] is not None
    assert sitl.answers(reply, 10_000)[0] is None and sitl.codec.replayed == 1
    assert sitl.ignored == 1
    assert sitl.answers(ap.fresh(reply), 10_000)[0] is not None
    # The general path signs too (a time beyond the kernels' int64), and checks the same.
    big = sitl.datagram(v, 2**63)
    assert ap.measurement(big) is not None and ap.codec.signed == 15


def test_a_signed_link_refuses_unsigned_forged_and_replayed_frames_counting_each():
    sitl, ap = _signed_pair()
    v = _sample(RNG, 0)
    good = sitl.datagram(v, 20_000)
    unsigned = W.SensorLink(mav.Codec(1, 25), PROFILE, HOME, session=4242).datagram(v, 30_000)
    assert ap.measurement(unsigned) is None and ap.codec.unsigned == 5
    wrong, _ = _signed_pair(key=OTHER_KEY)
    assert ap.measurement(wrong.datagram(v, 40_000)) is None and ap.codec.bad_signature == 5
    assert ap.measurement(good) is not None
    assert ap.measurement(good) is None and ap.codec.replayed == 5
    # One frame edited in a genuine datagram (its CRC made good again): the whole datagram is
    # dropped, the edited frame counted, the others taken by no path.
    data = bytearray(sitl.datagram(v, 50_000))
    plen = data[1]
    data[10 + 12] ^= 0x01  # a byte of ODOMETRY's x
    crc = W.crc_accumulate(np.frombuffer(bytes(data), np.uint8), 1, 10 + plen, 0xFFFF)
    crc = W._crc_byte(crc, W.ODO_CRC)
    data[10 + plen:12 + plen] = crc.to_bytes(2, "little")
    assert ap.measurement(bytes(data)) is None and ap.codec.bad_signature == 6
    assert ap.refused() == {"unsigned": 5, "bad_signature": 6, "replayed": 5, "stale": 0,
                            "too_many_streams": 0}
    # The other way: the SITL refuses answers unsigned, with another key, replayed.
    tu = 60_000
    assert sitl.answers(W.ActuatorLink(mav.Codec(1, 1), PROFILE).answer(
        tu, np.ones(7), True, True, 10000, session=4242), tu)[0] is None
    assert sitl.answers(W.ActuatorLink(mav.Codec(1, 1, key=OTHER_KEY), PROFILE).answer(
        tu, np.ones(7), True, True, 10000, session=4242), tu)[0] is None
    reply = ap.answer(tu, np.ones(7), True, True, 10000, session=4242)
    assert sitl.answers(reply, tu)[0] is not None and sitl.answers(reply, tu)[0] is None
    assert sitl.refused() == {"unsigned": 1, "bad_signature": 1, "replayed": 1, "stale": 0,
                              "too_many_streams": 0}
    assert W.SensorLink(mav.Codec(), PROFILE).refused() == {}  # no key: nothing refused


def test_an_answer_of_another_session_before_the_one_taken_is_counted_on_both_paths():
    """Found by the fuzzing of tests/test_fuzz_wire.py: a datagram with an answer of another
    session ahead of the one that is taken counts it, on the compiled path as on pymavlink's."""
    theirs = W.ActuatorLink(mav.Codec(1, 1), PROFILE).answer(7, np.ones(7), True, True, 0,
                                                             session=99)
    ours = W.ActuatorLink(mav.Codec(1, 1), PROFILE).answer(7, np.zeros(7), True, True, 0,
                                                           session=5)
    for data in (theirs + ours, b"\x00" + theirs + ours):  # the second: the general path
        link = W.SensorLink(mav.Codec(), PROFILE, session=5)
        act, _, _, stale = link.answers(data, 7)
        assert act is not None and not act.any() and stale == 0
        assert link.other_session == 1
