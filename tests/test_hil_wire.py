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
