"""The compiled fast paths of the plant, the wire and the in-process loop equal their
step-by-step references to the bit (tests/test_lockstep.py relies on it: SITL and in-process
loop must agree)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from airship.io import mavlink as M
from airship.physics import dynamics as D
from airship.physics import frames
from airship.physics import state as S
from airship.physics import vehicle as V
from airship.physics.state import Measurement
from gcs_tools import sim
from sitl import environment as E
from sitl.plant import Plant, actuator_step, gust_started, rk4_step
from sitl.scenarios import get_scenario


def trim_command():
    # Roughly trimmed thrust so the flight stays near 18-20 m/s.
    return np.array([1.8e3, 1.8e3, -0.7, 0.0, 0.0, 0.0, 0.0])


def _bits(a) -> bytes:
    return np.asarray(a, dtype=np.float64).tobytes()


def _reference_sensors(plant):
    """Plant.sensors() and Plant.wind() as they were written before the compiled sense."""
    x, t = plant.x, plant.t
    vw, _, _ = E.wind(x[S.X_AIR], plant.E, plant.turb, t, gust_started(t, plant.E))
    vwb = frames.to_body(frames.rotation(x[3:7]), np.array(vw))
    va, _, alpha, beta = D.air_data(x[7] - vwb[0], x[8] - vwb[1], x[9] - vwb[2], plant.P)
    return (x[S.PN].copy(), x[S.QUAT].copy(), x[S.VB].copy(), x[S.WB].copy(), va, alpha,
            beta), np.array(vw)


def _fast_path_flight(n=700):
    sc = get_scenario("III", disturbance_scale=0.2, gust_start=1.0, turbulence_seed=5)
    rng = np.random.default_rng(21)
    cmds = trim_command() + rng.normal(size=(n, D.N_ACT)) * [300, 300, 0.3, 0.2, 0.2, 0.2, 0.2]
    cmds[::37, 3] = math.nan  # a non-finite channel holds that actuator
    return sc, cmds


def test_step_and_sense_equal_the_step_by_step_reference_bit_for_bit():
    sc, cmds = _fast_path_flight()
    a = Plant(V.PAPER_DT, sc.env, sc.x0, act0=trim_command())  # Plant.step_sense
    b = Plant(V.PAPER_DT, sc.env, sc.x0, act0=trim_command())  # Plant.step
    x, act = sc.x0.copy(), trim_command()                      # reference arithmetic
    out, wind = np.empty(S.N_SENSORS), np.empty(3)
    assert a.sense(out, wind)
    for k, c in enumerate(cmds):
        x_prev = b.x
        act = actuator_step(act, c, a.dt, a.P)
        x = rk4_step(k * a.dt, x, act, a.dt, a.P, a.Minv, a.E, a.turb)
        assert a.step_sense(c, out, wind)
        b.step(c)
        assert x_prev is not b.x  # a new state array every step
        for p in (a, b):
            assert _bits(p.x) == _bits(x) and _bits(p.act) == _bits(act)
        assert a.steps == b.steps == k + 1 and a.t == b.t == out[S.S_T]
        ref, vw = _reference_sensors(a)
        for name, want in zip(("p_n", "q", "v_b", "w_b"), ref[:4], strict=True):
            assert _bits(out[S.SENSOR_FIELDS[name]]) == _bits(want)
        assert _bits([out[S.S_AIRSPEED], out[S.S_ALPHA], out[S.S_BETA]]) == _bits(ref[4:])
        assert _bits(wind) == _bits(vw)
        if k % 50 == 0:
            got = a.sensors()
            assert all(_bits(g) == _bits(r) for g, r in zip(got, ref, strict=True))
            assert all(type(g) is float for g in got[4:])
            assert _bits(a.air_data()) == _bits(ref[4:]) and _bits(a.wind()) == _bits(vw)
    assert a.x[S.X_AIR] > 0.0  # the gust ran
    nan_state = sc.x0.copy()
    nan_state[5] = math.nan
    assert not Plant(V.PAPER_DT, sc.env, nan_state).sense(out, wind)


def test_the_loops_measure_equals_the_reference_measurement_bit_for_bit():
    sc, cmds = _fast_path_flight(300)
    plant = Plant(V.PAPER_DT, sc.env, sc.x0, act0=trim_command())
    for c in cmds:
        plant.step(c)
        for wire in (False, True):
            got = sim.measure(plant, wire)
            ref = plant.sensors()
            if wire:
                want = M.wire_round_trip_measurement(M.usec(plant.t), *ref)
            else:
                want = Measurement(plant.t, *ref)
            assert type(got) is Measurement
            for f in S.SENSOR_FIELDS:
                g, w = getattr(got, f), getattr(want, f)
                assert type(g) is type(w) and _bits(g) == _bits(w), (wire, f)
    with pytest.raises(AttributeError):
        got.t = 0.0


def _wire_reference(v):
    """wire_round_trip_measurement of the sample ``v``, or None where it raises."""
    try:
        m = M.wire_round_trip_measurement(1, v[S.S_PN], v[S.S_Q], v[S.S_VB], v[S.S_WB],
                                          v[S.S_AIRSPEED], v[S.S_ALPHA], v[S.S_BETA])
    except ValueError:
        return None
    out = m.values.copy()
    out[S.S_T] = v[S.S_T]
    return out


def test_compiled_sensor_rounding_equals_the_wire_bit_for_bit():
    rng = np.random.default_rng(9)
    big = 2.0**128 - 2.0**103  # rounds to float32 infinity; the next double below does not
    n = S.N_SENSORS
    cases = [rng.normal(size=n) * scale for scale in (1e-42, 1e-6, 1.0, 1e6, 1e30) * 100]
    for special in (-0.0, 1e-45, 3.4e38, big, np.nextafter(big, 0.0), -big, math.nan,
                    math.inf, -math.inf, 1e39):
        for i in (S.S_PN.start, S.S_Q.start + 2, S.S_WB.stop - 1, S.S_AIRSPEED, S.S_ALPHA,
                  S.S_BETA):
            v = rng.normal(size=n)
            v[i] = special
            cases.append(v)
    refused = 0
    for v in cases:
        want = _wire_reference(v)
        got = v.copy()
        ok = M.wire_round_sensors(got)
        assert ok == (want is not None), v
        if ok:
            assert _bits(got) == _bits(want)
        else:
            refused += 1
    assert refused >= 25


def test_compiled_actuator_rounding_equals_the_wire_bit_for_bit():
    tx, rx = M.Codec(1, 1), M.Codec(1, 2)
    for profile in (V.PAPER, V.PAPER_DT, V.PHYSICAL):
        scales = M.actuator_scales(profile)
        rng = np.random.default_rng(10)
        for k in range(300):
            act = rng.normal(size=D.N_ACT) * scales * (10.0 ** rng.uniform(-42, 0.5))
            (msg,) = rx.decode(tx.encode(M.encode_actuators(k, act, profile)))
            _, want = M.decode_actuators(msg, profile)
            assert _bits(M.wire_round_actuators(act, scales)) == _bits(want)
            assert _bits(M.wire_round_trip_actuators(k, act, profile)[1]) == _bits(want)
    for bad in (np.array([0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0]), np.zeros(6)):
        with pytest.raises(ValueError):
            M.wire_round_actuators(bad, scales)
