"""The HIL framing at the edges of its integer fields: times of 2^63 us and beyond (the
kernels count in int64, so those take the general path) and fractional control periods,
decoded and encoded as pymavlink does."""

from __future__ import annotations


import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from test_fuzz_wire import D, HOME, PROFILE, general_answers, reference_datagram, same_answers

from airship.io import hil_wire as W
from airship.io import mavlink as mav
from airship.physics.state import Measurement

def _sensor_datagram_at(tu):
    return mav.Codec().encode_datagram(mav.encode_sensors(
        tu, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0], [4.0, 5.0, 6.0], [0.1, 0.2, 0.3], 10.0, 0.01,
        0.02))


@settings(max_examples=20, deadline=None, database=None)
@given(st.integers(2**63, 2**64 - 1))
@example(2**64 - 1)
def test_sensor_time_beyond_int64_decodes_like_pymavlink(tu):
    data = _sensor_datagram_at(tu)
    got = W.ActuatorLink(mav.Codec(), PROFILE).measurement(data)
    want = mav.decode_sensors(mav.Codec().decode(data))
    assert got.t == want.t == tu / 1e6


@pytest.mark.parametrize("period", [1234.5, 0.5])
def test_fractional_period_decodes_like_pymavlink(period):
    controls = [0.0] * 16
    controls[mav.NEXT_CHANNEL] = period
    data = mav.Codec().encode(D.MAVLink_hil_actuator_controls_message(5, controls, 128, 1))
    same_answers(W.SensorLink(mav.Codec(), PROFILE).answers(data, 5),
                 general_answers(mav.Codec(), data, 5))


@pytest.mark.parametrize("call", ["datagram", "answer", "answers"])
def test_times_beyond_int64_are_encoded_like_pymavlink(call):
    tu = 2**63
    if call == "datagram":
        v = Measurement.of(np.array([0.0, 1, 2, 3, 1, 0, 0, 0, 4, 5, 6, 0, 0, 0, 10, 0, 0])).values
        assert W.SensorLink(mav.Codec(1, D.MAV_COMP_ID_USER1), PROFILE, HOME).datagram(v, tu) \
            == reference_datagram(v, tu, 0)
    elif call == "answer":
        assert W.ActuatorLink(mav.Codec(), PROFILE).answer(tu, np.zeros(7), True, True, 0) \
            == mav.Codec().encode(mav.encode_actuators(tu, np.zeros(7), PROFILE))
    else:
        data = mav.Codec().encode(mav.encode_actuators(tu, np.zeros(7), PROFILE))
        same_answers(W.SensorLink(mav.Codec(), PROFILE).answers(data, tu),
                     general_answers(mav.Codec(), data, tu))
