"""Zenoh telemetry: real sessions on loopback only (multicast scouting off, explicit endpoints).

Each test uses its own instance number (ports 7447/7448 + 10 N, N >= 37). Rates are in
simulated time; the flights here run faster than wall time where that does not matter.
"""

from __future__ import annotations

import json
import math
import time
import types

import numpy as np
import pytest

from airship import topics
from airship.physics import vehicle as V
from airship.io import zenoh_link as Z
from autopilot.link.telemetry import Telemetry
from sitl import truth as TR
from sitl.plant import Plant
from sitl.scenarios import get_scenario
from sitl.truth import SitlTruth

from telemetry_rig import (STATUS, pace, stop_all, subscriber, tick, wait_ready,
                           wait_until)


def test_encode_decode_numpy_nan_and_inf():
    obj = {"t": 1.5, "seq": np.int64(3), "v": np.array([1.0, np.nan, -np.inf]),
           "ok": np.bool_(True), "x": float("nan"), "s": "AUTO"}
    data = Z.encode(obj)
    assert b" " not in data and b"NaN" not in data and b"Infinity" not in data
    back = Z.decode(data)
    assert back["seq"] == 3 and back["ok"] is True and back["s"] == "AUTO"
    assert back["v"][0] == 1.0 and math.isnan(back["v"][1]) and math.isnan(back["v"][2])
    assert math.isnan(back["x"])
    assert Z.decode(data, null=None)["x"] is None
    with pytest.raises(ValueError, match="JSON object"):
        Z.decode(b"[1, 2]")
    with pytest.raises(ValueError, match="not JSON"):
        Z.decode(b"{nope")


def test_keys_and_endpoints():
    assert Z.endpoints(0) == {"autopilot": "tcp/127.0.0.1:7447", "sitl": "tcp/127.0.0.1:7448"}
    assert Z.endpoints(3)["sitl"] == "tcp/127.0.0.1:7478"
    assert Z.autopilot_key(7, "state") == "airship/7/v1/state"
    assert Z.sitl_key(7, "wind") == "airship/7/sitl/v1/wind"
    assert Z.topic_of("airship/7/v1/state") == "state"
    assert Z.topic_of("airship/7/sitl/v1/wind") == "sitl/wind"
    with pytest.raises(ValueError, match="instance"):
        Z.endpoints(-1)
    with pytest.raises(ValueError, match="sysid"):
        Z.autopilot_key(0, "state")


def test_config_keeps_multicast_off_unless_the_file_enables_it(tmp_path):
    on = json.loads
    cfg = Z.make_config(listen=["tcp/127.0.0.1:7817"])
    assert on(cfg.get_json("scouting/multicast/enabled")) is False
    assert on(cfg.get_json("mode")) == "peer"
    assert on(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7817"]
    assert on(Z.make_config().get_json("listen/endpoints")) == []
    client = tmp_path / "client.json5"
    client.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7999"] } }')
    cfg = Z.make_config(config_file=str(client))
    assert on(cfg.get_json("scouting/multicast/enabled")) is False
    assert on(cfg.get_json("mode")) == "client"
    loud = tmp_path / "loud.json5"
    loud.write_text('{ mode: "router", scouting: { multicast: { enabled: true } } }')
    assert on(Z.make_config(config_file=str(loud)).get_json("scouting/multicast/enabled"))
    with pytest.raises(Z.ZenohLinkError, match="missing.json5"):
        Z.make_config(config_file=str(tmp_path / "missing.json5"))
    # A client with nothing to connect to fails at once, naming the endpoint.
    with pytest.raises(Z.ZenohLinkError, match="7999"):
        Z.open_session(config_file=str(client))


def test_listen_endpoint_in_use_names_it():
    ep = Z.endpoints(41)["autopilot"]
    s = Z.open_session(listen=[ep])
    try:
        with pytest.raises(Z.ZenohLinkError, match=f"cannot listen on {ep}: address already"):
            Z.open_session(listen=[ep])
    finally:
        s.close()


# ---------------------------------------------------------------------------------------------
# decimation (no subscriber needed)

def test_decimation_in_simulated_time_and_the_cost_of_a_tick_with_nothing_due():
    session = Z.open_session()  # listens on nothing, connects to nothing
    tel = Telemetry(9, session, rates={"observer": 5.0, "wind_estimate": 0.0})
    try:
        tel.publish(0.0, None, None, None, None)  # before the first tick: no state yet
        assert tel.stats["published"]["state"] == 0
        assert tel.stats["published"]["status"] == 1 and tel.stats["published"]["timing"] == 1
        status = dict(STATUS)
        for k in range(1, 1001):  # 10 s at 100 Hz
            t = k * 0.01
            if k == 453:
                status["mode"] = "LOITER"
            m, log = tick(t)
            tel.publish(t, m, log, status, {"ticks": k})
        pub = tel.stats["published"]
        assert pub["state"] == 100 and pub["actuators"] == 100  # t = 0.1 ... 10.0
        assert pub["observer"] == 50 and pub["wind_estimate"] == 0
        # status: t = 0 (empty), the first real status at 0.01 s, 1 Hz and the change at 4.53 s
        assert pub["timing"] == 11 and pub["status"] == 13
        # Simulated time going back (a new flight) starts the schedule again.
        m, log = tick(0.0)
        tel.publish(0.0, m, log, status, {})
        assert tel.stats["published"]["state"] == 101
        # A bad input is counted, never raised into the control loop; other topics go on.
        bad = types.SimpleNamespace(t=10.5, p_n=np.zeros(2), q=np.array([1.0, 0, 0, 0]),
                                    v_b=np.zeros(3), w_b=np.zeros(3), airspeed=18.0, alpha=0.0,
                                    beta=0.0)  # a position of the wrong shape
        tel.publish(10.5, bad, log, status, {})
        assert tel.stats["errors"] == 1 and "tracking_error" in tel.stats["last_error"]
        assert tel.stats["published"]["reference"] == 102
        tel.stats["errors"] = 0
        with pytest.raises(ValueError, match="unknown topic 'bogus'"):
            Telemetry(9, session, rates={"bogus": 1.0})
        # Nothing due: the call is a couple of comparisons.
        m, log = tick(0.05)
        n = 100_000
        t0 = time.perf_counter()
        for _ in range(n):
            tel.publish(0.05, m, log, status, None)
        idle_ns = (time.perf_counter() - t0) / n * 1e9
        print(f"\npublish with nothing due: {idle_ns:.0f} ns; due publish (no subscriber): "
              f"mean {tel.stats['cost_us_mean']:.1f} us, max {tel.stats['cost_us_max']:.1f} us")
        assert idle_ns < 20_000  # generous: a few hundred ns measured
        assert tel.stats["errors"] == 0
    finally:
        tel.close()
        session.close()


# ---------------------------------------------------------------------------------------------
# five subscriber processes: the control loop's cost

def _loop(tel, seconds, hz=100.0):
    """A 100 Hz loop paced in real time; publish cost of every call and tick lateness."""
    costs, due, late = [], [], []
    n = int(seconds * hz)
    t0 = time.perf_counter()
    k0 = tel.stats["due_calls"]
    for k in range(n):
        t = k / hz
        m, log = tick(t)
        c0 = time.perf_counter()
        tel.publish(t, m, log, STATUS, {"ticks": k})
        c = time.perf_counter() - c0
        costs.append(c)
        if tel.stats["due_calls"] > k0:
            k0 = tel.stats["due_calls"]
            due.append(c)
        late.append(time.perf_counter() - t0 - t)
        pace((k + 1) / hz, t0, 1.0)
    due_us = np.array(due) * 1e6
    return {"due_p50_us": float(np.median(due_us)), "due_mean_us": float(due_us.mean()),
            "due_max_us": float(due_us.max()), "max_us": float(np.max(costs) * 1e6),
            "late_p99_ms": float(np.percentile(late, 99) * 1e3), "due_calls": len(due)}


@pytest.mark.serial
def test_five_subscriber_processes_do_not_degrade_the_loop():
    ep = Z.endpoints(38)["autopilot"]
    session = Z.open_session(listen=[ep])
    tel = Telemetry(1, session)
    procs = []
    try:
        _loop(tel, 0.3)  # warm up
        alone = _loop(tel, 2.0)
        before = dict(tel.stats["published"])
        procs = [subscriber(ep, "airship/1/**") for _ in range(5)]
        wait_ready(procs)
        Z.wait_for_peers(session, 5, 20.0)
        wait_until(lambda: all(tel.matching().values()), what="matching subscribers")
        time.sleep(0.3)
        before = dict(tel.stats["published"])
        crowd = _loop(tel, 2.0)
        sent = sum(tel.stats["published"].values()) - sum(before.values())
        time.sleep(0.3)
    finally:
        counts = stop_all(procs)
        tel.close()
        session.close()
    print(f"\n0 subscribers: {alone}\n5 subscribers: {crowd}\nsent {sent}, received {counts}")
    assert len(counts) == 5 and all(c.get("n", 0) >= sent for c in counts)
    # Honest, generous bounds (2 cores shared with five subscriber processes).
    assert crowd["due_p50_us"] < alone["due_p50_us"] + 2000.0
    assert crowd["max_us"] < 50_000.0
    assert crowd["late_p99_ms"] < 50.0


# ---------------------------------------------------------------------------------------------
# absent and stalled subscribers never block publish

def _flood(tel, seconds, t_start):
    """Publish as fast as possible, simulated time 10 ms per call; (max call s, calls, t)."""
    worst, calls, t = 0.0, 0, t_start
    end = time.perf_counter() + seconds
    status = dict(STATUS)
    while time.perf_counter() < end:
        t += 0.01
        m, log = tick(t)
        status["mission_seq"] = calls // 50
        c0 = time.perf_counter()
        tel.publish(t, m, log, status, {"ticks": calls})
        worst = max(worst, time.perf_counter() - c0)
        calls += 1
    return worst, calls, t


def test_absent_and_stalled_subscribers_never_block_publish():
    ep = Z.endpoints(39)["autopilot"]
    session = Z.open_session(listen=[ep], connect=[Z.endpoints(39)["sitl"]])  # nobody there
    tel = Telemetry(1, session, rates=dict.fromkeys(Telemetry.TOPICS, 100.0))
    procs = []
    try:
        worst_absent, calls_absent, t = _flood(tel, 0.5, 0.0)
        procs = [subscriber(ep, "airship/1/**", nap=0.2)]
        wait_ready(procs)
        wait_until(lambda: all(tel.matching().values()), what="the stalled subscriber")
        sent0 = sum(tel.stats["published"].values())
        worst_stalled, calls_stalled, t = _flood(tel, 2.0, t)
        sent = sum(tel.stats["published"].values()) - sent0
    finally:
        counts = stop_all(procs)
        tel.close()
        session.close()
    print(f"\nabsent subscriber: {calls_absent} calls, max {worst_absent * 1e3:.2f} ms; "
          f"stalled subscriber: {calls_stalled} calls ({sent} samples), max "
          f"{worst_stalled * 1e3:.2f} ms; it received {counts}")
    assert worst_absent < 0.05 and worst_stalled < 0.05
    assert counts[0].get("n", 0) < sent / 100  # it really was stalled
    assert calls_stalled > 1000


def test_sitl_truth_is_what_the_plant_applies():
    inst = 42
    sc = get_scenario("II", disturbance_scale=0.0127)
    plant = Plant(V.get_profile("paper-dt"), sc.env, sc.x0)
    for _ in range(30):
        plant.step(np.array([500.0, 500.0, 0.1, 0.0, 0.0, 0.0, 0.0]))
    ep = Z.endpoints(inst)["sitl"]
    pub_s, sub_s = Z.open_session(listen=[ep]), Z.open_session(connect=[ep])
    got = {}
    sub = sub_s.declare_subscriber("airship/4/sitl/**",
                                   lambda s: got.__setitem__(Z.topic_of(str(s.key_expr)),
                                                             Z.decode(s.payload)))
    truth = SitlTruth(4, pub_s)
    try:
        wait_until(lambda: all(truth.matching().values()), what="the subscriber")
        truth.publish(plant.t, plant)
        truth.flush()  # one step's truth, now rather than with its burst
        wait_until(lambda: len(got) == len(topics.SITL), 10.0, "the truth samples")
    finally:
        sub.undeclare()
        truth.close()
        sub_s.close()
        pub_s.close()
    d = got["sitl/disturbance"]
    assert np.allclose(d["f"], sc.env.scaled_disturbance)
    assert np.allclose(d["force"], plant.M @ sc.env.scaled_disturbance)
    assert np.allclose(got["sitl/wind"]["v_w"], plant.wind())
    assert np.allclose(got["sitl/state"]["p_n"], plant.x[:3])
    assert np.allclose([got["sitl/actuators"][n] for n in TR.D.ACT_NAMES], plant.act)
    # The lumped disturbance is the plant's nu_dot less the model's (same wind, same act).
    from airship.physics import dynamics as D
    from sitl import environment as E
    from sitl.plant import gust_started

    on = gust_started(plant.t, plant.E)
    vw, dvdx, dvdt = E.wind(plant.x[13], plant.E, plant.turb, plant.t, on)
    model = np.array(D.body_forces(plant.x, plant.act, vw, (0.0, 0.0, 0.0), plant.P)[0])
    nu_dot = plant.derivatives()[7:13]
    assert np.allclose(nu_dot - plant.Minv @ model, d["f_lumped"], rtol=1e-9, atol=1e-12)
    assert np.abs(d["uncertainty"]).max() > 1.0


def test_samples_go_out_in_bursts_in_order_and_the_status_at_once():
    """Samples wait for their burst (FLUSH_N of them, or FLUSH_S), keep their order, and the
    express status topic takes what waits with it; closing sends the rest."""
    inst = 43
    ep = Z.endpoints(inst)["sitl"]
    pub_s, sub_s = Z.open_session(listen=[ep]), Z.open_session(connect=[ep])
    got = []
    sub = sub_s.declare_subscriber("airship/5/sitl/**",
                                   lambda s: got.append(Z.decode(s.payload)["seq"]))
    sc = get_scenario("I")
    plant = Plant(V.get_profile("paper-dt"), sc.env, sc.x0)
    truth = SitlTruth(5, pub_s, rates={"state": 100.0, "wind": 0.0, "disturbance": 0.0,
                                       "actuators": 0.0})
    try:
        wait_until(lambda: truth.matching()["state"], what="the subscriber")
        n = SitlTruth.FLUSH_N
        for k in range(n - 1):
            truth.publish(k * 0.01, plant)
        assert len(truth._pending) == n - 1  # not yet handed to zenoh
        truth.publish((n - 1) * 0.01, plant)
        assert truth._pending == []          # a full burst went out
        for k in range(n, n + 5):
            truth.publish(k * 0.01, plant)
        assert len(truth._pending) == 5
        tel = Telemetry(sysid=5, session=pub_s)
        tel.publish(0.0, None, None, {"mode": "HOLD"}, None)
        assert tel._pending == [] and tel.stats["published"]["status"] == 1
        tel.close()
    finally:
        truth.close()                        # sends what waits
    wait_until(lambda: len(got) == n + 5, 10.0, "every sample")
    sub.undeclare()
    sub_s.close()
    pub_s.close()
    assert got == list(range(n + 5))
