"""``make bench``'s parts: the cost of the blocks the loops are built from, called from Python.

- ``allocation``: one WLS and one SLS solve, cold (:func:`solve_wls`, :func:`solve_sls`) and
  warm-started (:class:`ActiveSetAllocator`), on the allocation problems of a DO-BSMC2 flight
  through Scenario III (paper-dt, s = 0.0127; the problems the control tick solved, from its
  logs), with the weights the tick uses; and the mean active-set iterations;
- ``wire``: the MAVLink HIL paths, full (encode, frame, decode) and fast (the float32 rounding
  the in-process loop applies), for sensors and actuators;
- ``reference``: one ``sample(t)`` of the analytic helix and of the mission reference of the
  same helix as 36 waypoints per turn;
- ``hil_protection``: what the HIL link's default protection costs per exchange (the sanity
  check of a sensor datagram, the count of strangers' datagrams amortised, the session), and
  what signing the link adds (``--hil-key-file``).

Medians of repeated runs; timings are noisy on a shared machine, so compare figures of one run.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from airship.io import mavlink as mav
from airship.mission import geodesy as geo
from airship.mission.trajectory import Helix
from airship.mission.wpl import helix_mission
from airship.physics import vehicle as V
from autopilot.control.allocation import ActiveSetAllocator, solve_sls, solve_wls
from autopilot.control.core import AutopilotCore
from autopilot.control.reference import MissionReference
from gcs_tools.sim import measure
from gcs_tools.studies.bench import median_us
from params import table
from sitl.plant import Plant
from sitl.scenarios import get_scenario


def _per_call_us(calls, repeats: int = 5) -> float:
    """Median over ``repeats`` of the mean cost of the zero-argument ``calls``, us."""
    def run(_n):
        for c in calls:
            c()
    return median_us(run, len(calls), repeats)


def _flight_problems(ticks: int = 3000):
    """The allocation problems (B, v, lo, hi, u_p) of ``ticks`` ticks of a DO-BSMC2 flight,
    and the core's weights and settings."""
    prof = V.PAPER_DT
    sc = get_scenario("III", disturbance_scale=0.0127, gust_start=10.0)
    plant = Plant(prof, sc.env, sc.x0)
    core = AutopilotCore(prof, table.load_set("do-bsmc2"), sc.reference)
    problems = []
    for _ in range(ticks):
        plant.step(core.step(measure(plant)))
        log = core.last
        problems.append(tuple(np.array(a) for a in (log.B, log.v, log.lo, log.hi, log.u_p)))
    return problems, core


def allocation_bench(ticks: int = 3000) -> dict:
    problems, core = _flight_problems(ticks)
    w_u, w_v = core.allocation_weights
    gamma, iters = core.params["ALLOC_GAMMA"], core.params["ALLOC_ITER"]
    out = {"settings": {"problems": ticks, "scenario": "III", "disturbance_scale": 0.0127,
                        "controller": "do-bsmc2", "n_inputs": len(w_u)}}
    for mode, cold in (("wls", lambda p: solve_wls(*p, w_u, w_v, gamma=gamma, max_iter=iters)),
                       ("sls", lambda p: solve_sls(*p, w_u, w_v, max_iter=iters))):
        sample = problems if mode == "wls" else problems[::10]
        out[f"{mode}_cold_us"] = _per_call_us([lambda p=p, f=cold: f(p) for p in sample])
        out[f"{mode}_cold_iterations"] = float(np.mean([cold(p).iterations for p in sample]))
        runs, its = [], []
        for _ in range(3):
            alloc = ActiveSetAllocator(mode=mode, gamma=gamma, max_iter=iters, W_u=w_u, W_v=w_v)
            t0 = time.perf_counter()
            for p in sample:
                its.append(alloc.solve(*p).iterations)
            runs.append((time.perf_counter() - t0) / len(sample))
        out[f"{mode}_warm_us"] = statistics.median(runs) * 1e6
        out[f"{mode}_warm_iterations"] = float(np.mean(its))
    return out


def wire_bench() -> dict:
    rng = np.random.default_rng(11)
    q = rng.normal(size=4)
    s = dict(time_usec=123456, p_n=rng.normal(size=3) * 100, q=q / np.linalg.norm(q),
             v_b=rng.normal(size=3), w_b=rng.normal(size=3) * 0.1, airspeed=18.0, alpha=0.02,
             beta=-0.01)
    act = np.array([3e4, -2e4, 0.1, 0.2, -0.2, 0.1, 0.05])
    prof = V.PAPER_DT
    scales = mav.actuator_scales(prof)
    tx, rx = mav.Codec(1, 2), mav.Codec(1, 1)
    sample = np.array([0.1, *s["p_n"], *s["q"], *s["v_b"], *s["w_b"], 18.0, 0.02, -0.01])

    def full_sensors():
        return mav.decode_sensors(rx.decode(tx.encode_datagram(mav.encode_sensors(**s))))

    def full_actuators():
        return mav.decode_actuators(rx.decode(tx.encode(mav.encode_actuators(1, act, prof)))[0],
                                    prof)

    n = 2000
    return {"sensors_full_us": _per_call_us([full_sensors] * n),
            "sensors_round_trip_us": _per_call_us(
                [lambda: mav.wire_round_trip_measurement(**s)] * n),
            "sensors_compiled_us": _per_call_us([lambda: mav.wire_round_sensors(sample.copy())]
                                                * n),
            "actuators_full_us": _per_call_us([full_actuators] * n),
            "actuators_round_trip_us": _per_call_us(
                [lambda: mav.wire_round_trip_actuators(1, act, prof)] * n),
            "actuators_compiled_us": _per_call_us([lambda: mav.wire_round_actuators(act, scales)]
                                                  * n)}


def reference_bench(n: int = 20000) -> dict:
    home = geo.Home(47.0, 8.0, 500.0)
    helix = Helix()
    items = helix_mission(home, form="waypoints", points_per_turn=36)
    p0, v0, _ = helix.sample(0.0)
    ref = MissionReference(items, home, 0.0, p0, v0)
    ts = np.linspace(0.0, ref.t_end, n).tolist()
    return {"helix_sample_us": _per_call_us([lambda t=t: helix.sample(t) for t in ts], 3),
            "mission_sample_us": _per_call_us([lambda t=t: ref.sample(t) for t in ts], 3),
            "mission_items": len(items), "mission_segments": len(ref.segments())}


def exchange_bench(n: int = 2000, repeats: int = 7) -> dict:
    """One lockstep exchange's framing, both ends in this process (the sensor datagram built
    and decoded, the answer built and decoded), without a session, with one (the fifth frame,
    channel 14 and the autopilot's check of the session, :class:`autopilot.link.sanity.
    SessionGate`) and signed as well (MAVLink 2 signing of every frame and its check); us per
    exchange, medians of interleaved runs."""
    from airship.io import hil_wire
    from autopilot.link import sanity

    prof = V.PAPER_DT
    v = measure(Plant(prof, get_scenario("I").env, get_scenario("I").x0)).values
    cmd = np.array([3e4, -2e4, 0.1, 0.2, -0.2, 0.1, 0.05])
    key = bytes(range(1, 33))

    def ends(session: int, signed: bool):
        k = key if signed else None
        sitl = hil_wire.SensorLink(mav.Codec(1, mav.dialect.MAV_COMP_ID_USER1, key=k), prof,
                                   session=session)
        ap = hil_wire.ActuatorLink(mav.Codec(1, 1, key=k), prof)
        gate = sanity.SessionGate()
        tu = [0]

        def exchange():
            tu[0] += 10_000
            t = tu[0]
            ap.measurement(sitl.datagram(v, t))
            if ap.session != gate.session and \
                    gate.check(ap.session, ap.reset) == sanity.NEW_SESSION:
                gate.join(ap.session)
            if sitl.answers(ap.answer(t, cmd, True, True, 10_000, gate.session), t)[0] is None:
                raise RuntimeError("the exchange failed")
        exchange()
        return exchange

    cases = {"plain": ends(0, False), "session": ends(hil_wire.new_session(), False),
             "signed": ends(hil_wire.new_session(), True)}
    runs: dict[str, list] = {name: [] for name in cases}
    for _ in range(repeats):  # interleaved: the machine's load falls on all alike
        for name, call in cases.items():
            t0 = time.perf_counter()
            for _ in range(n):
                call()
            runs[name].append((time.perf_counter() - t0) / n * 1e6)
    us = {name: statistics.median(r) for name, r in runs.items()}
    return {"exchange_plain_us": round(us["plain"], 3),
            "exchange_session_us": round(us["session"], 3),
            "exchange_signed_us": round(us["signed"], 3),
            "session_added_us": round(max(0.0, us["session"] - us["plain"]), 3),
            "signing_added_us": round(max(0.0, us["signed"] - us["session"]), 3)}


def protection_bench() -> dict:
    """What the HIL link's default protection costs per exchange: the sanity check of a sensor
    datagram (:func:`autopilot.link.sanity.sensor_fault`), one count of strangers'
    datagrams with none waiting (:meth:`airship.io.udp.PeerSocket.drain`, done every 0.2 s of
    wall time by the autopilot and every 100 plant steps by the SITL; the connected socket
    itself costs nothing: the kernel filters) and the session (:func:`exchange_bench`); and
    the signed link's cost per exchange, the default's and signing's."""
    from airship.io.udp import PeerSocket
    from autopilot.link import sanity
    from gcs_tools.rig import free_udp_ports

    v = measure(Plant(V.PAPER_DT, get_scenario("I").env, get_scenario("I").x0)).values
    sanity.sensor_fault(v, 0.0)
    a, b = free_udp_ports(2)
    link = PeerSocket(a, b)
    try:
        n = 2000
        check = _per_call_us([lambda: sanity.sensor_fault(v, 0.0)] * n)
        drain = _per_call_us([link.drain] * n)
    finally:
        link.close()
    ex = exchange_bench()
    default = check + drain / 100.0 + ex["session_added_us"]
    return {"sanity_check_us": round(check, 3), "drain_empty_us": round(drain, 3), **ex,
            "per_exchange_us": round(default, 3), "target_per_exchange_us": 10.0,
            "signed_per_exchange_us": round(default + ex["signing_added_us"], 3)}


def parts_bench() -> dict:
    return {"allocation": allocation_bench(), "wire": wire_bench(),
            "reference": reference_bench(), "hil_protection": protection_bench()}
