"""Two vehicles side by side: instances 0 and 1 (SITL and autopilot each), one Zenoh router,
one ground station for both.

Each vehicle has its own system id (SYSID_THISMAV, 1 + instance by default; the SITL's
``--sysid``, the same default): its HEARTBEATs carry it, it acts on commands for it alone, and
its telemetry and its SITL's truth are under ``airship/<sysid>/``. The first test's station is
one UDP socket speaking pymavlink through the project's codec to both vehicles' ports and
telling them apart by system id; the second's is one real MAVProxy, on one port both vehicles
send to or on one ``--master`` for each, which sets a parameter, the mode and arms each
vehicle in turn with ``vehicle N``.
"""

from __future__ import annotations

import json
import re
import socket
import time
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor

import pytest
from mavproxy_driver import MavProxy

from airship.io import mavlink as mav
from airship.io import zenoh_link as Z
from gcs_tools.rig import _warm_kernels_once, free_instance, free_udp_ports, last_json
from params import table

d = mav.dialect
DURATION = 30.0


def _zenoh_free(instance: int) -> bool:
    for port in (7447 + 10 * instance, 7448 + 10 * instance):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def _instances() -> tuple[int, int]:
    """Instances 0 and 1 when their Zenoh ports are free on this machine, else the first free
    pair (other flights may hold 7447/7448)."""
    first = 0
    while not (_zenoh_free(first) and _zenoh_free(first + 1)):
        first = free_instance() if first == 0 else first + 2
    return first, first + 1


def _router(tmp_path):
    """A Zenoh router on a free loopback port, multicast scouting off, and the config file
    that makes each process a peer connected to it."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    router = Z.open_session(listen=[ep], mode="router")
    cfg = tmp_path / "peer.json5"
    cfg.write_text(json.dumps({"mode": "peer", "connect": {"endpoints": [ep]},
                               "scouting": {"multicast": {"enabled": False}}}))
    return router, cfg


class Station:
    """One ground station on one socket, for every vehicle it heartbeats to."""

    def __init__(self, ports):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.codec = mav.Codec(255, 190)
        self.ports = list(ports)
        self.by_sysid: dict[int, list] = defaultdict(list)
        self.from_port: dict[int, set] = defaultdict(set)
        self._beat = 0.0

    def send(self, msg, port: int) -> None:
        self.sock.sendto(self.codec.encode(msg), ("127.0.0.1", port))

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if time.monotonic() - self._beat > 1.0:
                self._beat = time.monotonic()
                for p in self.ports:
                    self.send(d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS,
                                                          d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                              p)
            try:
                data, addr = self.sock.recvfrom(65536)
            except (TimeoutError, socket.timeout):
                continue
            for m in self.codec.decode(data):
                self.by_sysid[m.get_srcSystem()].append(m)
                self.from_port[addr[1]].add(m.get_srcSystem())

    def acks(self, sysid: int, cmd: int) -> list:
        return [m for m in self.by_sysid[sysid]
                if m.get_type() == "COMMAND_ACK" and m.command == cmd]

    def close(self) -> None:
        self.sock.close()


def test_two_vehicles_have_their_own_ids_keys_and_commands(rig, tmp_path):
    a, b = _instances()
    ids = {a: 1 + a, b: 1 + b}
    router, cfg = _router(tmp_path)
    keys: dict[str, list] = defaultdict(list)
    sub = router.declare_subscriber(
        "airship/**", lambda s: keys[str(s.key_expr)].append(Z.decode(s.payload.to_bytes())))
    rigs, station = [], None
    try:
        for inst in (a, b):
            zen = ["--instance", str(inst), "--telemetry", "on", "--zenoh-config", str(cfg)]
            rigs.append(rig(scenario="I", disturbance_scale=0.0127, duration=DURATION,
                            reference="helix",
                            autopilot_args=[*zen, "--mode", "AUTO", "--arm"], sitl_args=zen))
        station = Station([r.listen_port for r in rigs])
        station.pump(1.5)
        # A command for vehicle A's id is answered by A alone; one for B's by B alone.
        for inst in (a, b):
            for port in (r.listen_port for r in rigs):
                station.send(d.MAVLink_command_long_message(
                    ids[inst], 1, d.MAV_CMD_REQUEST_MESSAGE, 0,
                    d.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0), port)
        while any(r.sitl.poll() is None for r in rigs):
            station.pump(0.2)
        station.pump(0.5)
    finally:
        codes = [r.stop() for r in rigs]
        sub.undeclare()
        router.close()
        if station is not None:
            station.close()
    assert all(c["sitl"] == 0 for c in codes), codes
    for inst, r in zip((a, b), rigs, strict=True):
        sysid = ids[inst]
        assert last_json(r.log_text("autopilot"))["sysid"] == sysid
        beats = [m for m in station.by_sysid[sysid] if m.get_type() == "HEARTBEAT"]
        assert beats and all(m.type == mav.MAV_TYPE_AIRSHIP for m in beats)
        assert station.from_port[r.listen_port] == {sysid}  # each port speaks for one id
        assert len(station.acks(sysid, d.MAV_CMD_REQUEST_MESSAGE)) == 1
        for topic in ("state", "status", "sitl/state"):
            key = (f"airship/{sysid}/sitl/v1/state" if topic == "sitl/state"
                   else f"airship/{sysid}/v1/{topic}")
            got = keys.get(key, [])
            assert got, (key, sorted(keys))
            seqs = [p["seq"] for p in got]
            assert seqs == sorted(set(seqs)), key  # one publisher per key: no collision
    assert {k.split("/")[1] for k in keys} == {str(ids[a]), str(ids[b])}, sorted(keys)


# -- one MAVProxy for both vehicles -----------------------------------------------------------

MP_DURATION = 1200.0
"""The SITLs' bound, s: the flights are stopped once both have advanced :data:`ADVANCE`."""
ADVANCE = 5.0
"""Simulated seconds both vehicles fly side by side, armed, after the second has armed."""
PARAM = "VEL_K3"


def _each(mp: MavProxy, patterns: list[str], timeout: float) -> dict[str, re.Match]:
    """Every regex in ``patterns`` matched by a console line from now on, in any order."""
    left = [re.compile(p) for p in patterns]
    got: dict[str, re.Match] = {}
    end = time.monotonic() + timeout
    while left:
        line = mp.expect(lambda s: any(rx.search(s) for rx in left),
                         max(0.1, end - time.monotonic()))
        for rx in list(left):
            if (m := rx.search(line)) is not None:
                got[rx.pattern] = m
                left.remove(rx)
    return got


def _select(mp: MavProxy, sysid: int) -> int:
    """``vehicle SYSID``: MAVProxy's target system; the link it was last heard on, counted
    from 0 (``cmd_vehicle`` prints it from 1, "Detected vehicle" from 0)."""
    mp.send(f"vehicle {sysid}")
    line = mp.expect(re.compile(rf"Set vehicle {sysid} \(link (\d+)\)").search)
    return int(re.search(r"link (\d+)", line).group(1)) - 1


def _shown(mp: MavProxy, name: str, value: float) -> None:
    """Until MAVProxy's cache for the selected vehicle holds ``value`` for ``name`` (`param
    show` prints the cache; the vehicle's echo of a set updates it)."""
    row = re.compile(rf"\b{name}\s+(-?[0-9][0-9.e+-]*)\s*$")
    line = ""
    for _ in range(30):
        mp.send(f"param show {name}")
        line = mp.expect(row.search)
        if abs(float(row.search(line).group(1)) - value) < 1e-6:
            return
        time.sleep(0.2)
    raise AssertionError(f"{name} never became {value} in MAVProxy's cache: {line!r}")


def _table(mp: MavProxy, count: int, timeout: float = 60.0) -> None:
    """Until MAVProxy holds every parameter of the selected vehicle (`param status`)."""
    end = time.monotonic() + timeout
    line = ""
    while time.monotonic() < end:
        mp.send("param status")
        line = mp.expect(re.compile(r"Have \d+/\d+ params").search)
        if f"Have {count}/{count} params" in line:
            return
        time.sleep(0.5)
    raise AssertionError(f"MAVProxy's parameter table of the selected vehicle: {line!r}")


def _beating(mp: MavProxy, pred) -> dict:
    """Until the selected vehicle's last HEARTBEAT in MAVProxy (`status HEARTBEAT`, which
    shows the target system's messages) satisfies ``pred``: its fields."""
    hb: dict = {}
    for _ in range(30):
        mp.send("status HEARTBEAT")
        line = mp.expect(re.compile(r"HEARTBEAT \{").search)
        hb = {k: int(v) for k, v in re.findall(r"(\w+) : (\d+)", line)}
        if pred(hb):
            return hb
        time.sleep(0.2)
    raise AssertionError(f"MAVProxy's HEARTBEAT of the selected vehicle: {hb}")


def _tlog(path) -> list:
    """MAVProxy's tlog in order: (link, message); link 3 is what MAVProxy sent."""
    mu = mav.mavutil()
    log = mu.mavlogfile(str(path), robust_parsing=True)
    out = []
    try:
        while (m := log.recv_msg()) is not None:
            if m.get_type() != "BAD_DATA":
                out.append((m._link, m))
    finally:
        log.close()
    return out


@pytest.mark.slow
@pytest.mark.parametrize("links", [1, 2], ids=["one-port", "two-links"])
def test_one_mavproxy_sets_switches_and_arms_two_vehicles(rig, tmp_path, links):
    """One MAVProxy process, two vehicles flying in lockstep side by side, one Zenoh router.

    ``one-port``: both autopilots send to one port, MAVProxy's one ``--master=udpin``. That
    link keeps every address it has heard from and writes each frame to all of them (pymavlink
    2.4.50, ``mavudp.recv`` and ``mavudp.write``, ``clients``), so each vehicle receives what
    is meant for the other too and must act on its own system id alone. ``two-links``: each
    vehicle sends to its own port (instance N's default is 14550 + 10 N), one ``--master`` for
    each.

    What MAVProxy 1.8.75 does with several vehicles (``MAVProxy/``, read for this test):

    - It tells them apart by system id. ``LinkModule.master_callback``
      (``modules/mavproxy_link.py``) prints "Detected vehicle S:C on link L" at the first
      HEARTBEAT of each system and component and keeps ``vehicle_link_map``; pymavlink keeps
      each system's messages, mode and arming apart (``mavfile.sysid_state``).
    - ``vehicle S`` (``LinkModule.cmd_vehicle``) makes S the target system of MAVProxy and of
      every link's ``mavfile`` (pymavlink's ``target_system`` setter also switches the link's
      ``messages``, ``flightmode`` and ``motors_armed`` to S) and selects the link that heard
      S's HEARTBEAT last; ``MPState.master`` (``mavproxy.py``) is that link. ``param``, ``mode``
      and ``arm`` then address S: parameters are cached per system and component
      (``ParamModule.pstate``, ``modules/mavproxy_param.py``; ``mavlink_packet`` files every
      vehicle's PARAM_VALUE under its sender, ``idle_task`` fetches the selected vehicle's
      table), ``mode`` sends DO_SET_MODE to the link's target (``ModeModule.cmd_mode``,
      ``mavfile.set_mode``), ``arm throttle`` names ``self.target_system``
      (``ArmModule.cmd_arm``, ``modules/mavproxy_arm.py``). ``status TYPE`` prints the selected
      system's last message (``MPStatus.show``); ``alllinks CMD`` runs CMD once per vehicle
      heard (``cmd_alllinks``; a ``param set`` through it reaches only the vehicle selected
      after it, by limit (1)).
    - Limits, worked around here: (1) a ``param set`` is queued and (re)sent by ``idle_task``
      through the link's target at the time of sending (``ParamState.ParamSet.send_set``,
      ``mavfile.param_set_send``): selecting another vehicle before the set's echo has come
      would send it, and its retries, to that vehicle, so the test waits for each echo.
      (2) The console's "ARMED"/"DISARMED" and "Mode X" compare the selected vehicle's
      HEARTBEAT with one state for all vehicles (``master_msg_handling``, ``MPStatus.armed``
      and ``flightmode``): selecting a vehicle in another state announces a change that did not
      happen, and arming a second vehicle after an armed one announces nothing, so the test
      reads ``status HEARTBEAT`` instead. (3) The first vehicle heard becomes the target of
      every link (``master_msg_handling``, "online system S") while the selected link stays the
      first: with several links its requests (the parameter download) go out on the wrong link
      until ``vehicle S`` is given, so the test selects each vehicle before using it.

    Asserted: MAVProxy detects both system ids (each on its own link with ``two-links``) and
    its tlog holds HEARTBEATs of exactly these two airships, each from its own link; a
    parameter set on vehicle 2 is in force there and not on vehicle 1 (vehicle 1's own ground
    client, MAVProxy's cache of 1, and no PARAM_VALUE of 1 carries it), and vehicle 1's own
    value does not reach 2; every PARAM_SET, DO_SET_MODE and arm MAVProxy sent named one
    vehicle, each was acknowledged once and by that vehicle alone, and each vehicle entered AUTO
    and armed only after the command for it (the tlog's order); both then fly at once (both
    SITLs still running when both have advanced ADVANCE simulated seconds), and each one's
    telemetry and SITL truth are under its own ``airship/<sysid>/`` keys, one publisher a key.
    """
    a, b = _instances()
    s1, s2 = 1 + a, 1 + b
    router, cfg = _router(tmp_path)
    keys: dict[str, list] = defaultdict(list)
    sub = router.declare_subscriber(
        "airship/**", lambda s: keys[str(s.key_expr)].append(Z.decode(s.payload.to_bytes())))
    (shared,) = free_udp_ports(1)
    rigs, mp = [], None
    try:
        for inst in (a, b):
            zen = ["--instance", str(inst), "--telemetry", "on", "--zenoh-config", str(cfg)]
            gcs = ["--gcs-port", str(shared)] if links == 1 else []
            rigs.append(rig(start=False, scenario="I", disturbance_scale=0.0127,
                            duration=MP_DURATION, reference="helix",
                            autopilot_args=[*zen, *gcs], sitl_args=zen))
        _warm_kernels_once()
        with ThreadPoolExecutor(2) as pool:  # both pairs start at once
            for started in [pool.submit(r.start) for r in rigs]:
                started.result()
        r1, r2 = rigs
        default = r1.ground.param_get(PARAM)
        assert r2.ground.param_get(PARAM) == default and default not in (2.5, 3.5)
        mp = MavProxy([shared] if links == 1 else [r.gcs_port for r in rigs],
                      tmp_path / "mavproxy")
        mp.send("set flushlogs True")  # the tlog on disk as it goes
        found = _each(mp, [rf"Detected vehicle {s}:1 on link (\d+)" for s in (s1, s2)], 45)
        on_link = {s: int(found[rf"Detected vehicle {s}:1 on link (\d+)"].group(1))
                   for s in (s1, s2)}
        assert on_link == ({s1: 0, s2: 0} if links == 1 else {s1: 0, s2: 1}), on_link
        # Each vehicle's table, fetched by MAVProxy once that vehicle is selected.
        for s in (s1, s2):
            assert _select(mp, s) == on_link[s]
            _table(mp, len(table.TABLE))

        # A parameter on vehicle 2, then on vehicle 1; each keeps its own.
        _select(mp, s2)
        mp.send(f"param set {PARAM} 3.5")
        _shown(mp, PARAM, 3.5)
        assert r2.ground.param_get(PARAM) == 3.5
        assert r1.ground.param_get(PARAM) == default  # not changed on vehicle 1
        _select(mp, s1)
        _shown(mp, PARAM, default)  # MAVProxy's cache of vehicle 1 kept it apart too
        mp.send(f"param set {PARAM} 2.5")
        _shown(mp, PARAM, 2.5)
        assert r1.ground.param_get(PARAM) == 2.5
        _select(mp, s2)
        _shown(mp, PARAM, 3.5)
        mp.send(f"param fetch {PARAM}")  # read again from vehicle 2 itself
        mp.expect(f"{PARAM} = 3.5000000")

        # Modes first, then arming, one vehicle after the other.
        for s in (s1, s2):
            _select(mp, s)
            mp.send("mode AUTO")
            mp.expect("DO_SET_MODE: ACCEPTED")
        for s, r in ((s1, r1), (s2, r2)):
            _select(mp, s)
            mp.send("arm throttle")
            mp.expect("COMPONENT_ARM_DISARM: ACCEPTED")
            r.ground.wait("HEARTBEAT", lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
                          and m.custom_mode == 5, 20)
        # MAVProxy's view of each vehicle, by its system id: AUTO and armed.
        for s in (s1, s2):
            _select(mp, s)
            _beating(mp, lambda hb: hb["type"] == mav.MAV_TYPE_AIRSHIP and hb["custom_mode"] == 5
                     and hb["base_mode"] & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        # Both fly at once: from now on each advances while the other is still flying.
        assert r1.sitl.poll() is None, "vehicle 1's flight ended before vehicle 2 armed"
        now = {}
        for r in rigs:
            while r.ground.pump(0.001):  # what waited on its socket: its clock up to date
                pass
            now[r] = r.ground.sim_time
        for r in rigs:
            r.ground.wait_sim_time(now[r] + ADVANCE, 120)
        assert all(r.sitl.poll() is None for r in rigs)
    finally:
        with ThreadPoolExecutor(3) as pool:  # every process stops at once
            stops = [pool.submit(r.stop) for r in rigs]
            if mp is not None:
                pool.submit(mp.close)
            codes = [f.result() for f in stops]
        sub.undeclare()
        router.close()
    assert all(c["autopilot"] == 0 for c in codes), codes
    for r, s in ((r1, s1), (r2, s2)):
        assert last_json(r.log_text("autopilot"))["sysid"] == s

    # MAVProxy's own record: who it heard, on which link, and what it sent to whom.
    log = _tlog(mp.tlog)
    beats = [(lk, m) for lk, m in log if lk != 3 and m.get_type() == "HEARTBEAT"
             and m.type != mav.dialect.MAV_TYPE_GCS]
    assert {m.get_srcSystem() for _, m in beats} == {s1, s2}
    assert all(m.type == mav.MAV_TYPE_AIRSHIP and m.get_srcComponent() == 1 for _, m in beats)
    for s in (s1, s2):
        assert {lk for lk, m in beats if m.get_srcSystem() == s} == {on_link[s]}
    sets = [m for lk, m in log if lk == 3 and m.get_type() == "PARAM_SET"
            and m.param_id == PARAM]
    assert sets and {(m.target_system, round(m.param_value, 6)) for m in sets} \
        == {(s2, 3.5), (s1, 2.5)}
    echoes = defaultdict(set)
    for lk, m in log:
        if lk != 3 and m.get_type() == "PARAM_VALUE" and m.param_id == PARAM:
            echoes[m.get_srcSystem()].add(round(m.param_value, 6))
    assert 3.5 in echoes[s2] and 3.5 not in echoes[s1], echoes
    assert 2.5 in echoes[s1] and 2.5 not in echoes[s2], echoes
    d = mav.dialect
    cmds = (d.MAV_CMD_DO_SET_MODE, d.MAV_CMD_COMPONENT_ARM_DISARM)
    sent = [(i, m) for i, (lk, m) in enumerate(log)
            if lk == 3 and m.get_type() == "COMMAND_LONG" and m.command in cmds]
    assert sorted((m.target_system, m.command) for _, m in sent) \
        == sorted((s, c) for s in (s1, s2) for c in cmds)  # one each, never broadcast
    acks = sorted((m.get_srcSystem(), m.command) for lk, m in log
                  if lk != 3 and m.get_type() == "COMMAND_ACK" and m.command in cmds)
    assert acks == sorted((s, c) for s in (s1, s2) for c in cmds)  # each answered its own
    for s in (s1, s2):
        at = {m.command: i for i, m in sent if m.target_system == s}
        own = [(i, m) for i, (lk, m) in enumerate(log) if lk != 3
               and m.get_type() == "HEARTBEAT" and m.get_srcSystem() == s]
        auto = next(i for i, m in own if m.custom_mode == 5)
        armed = next(i for i, m in own if m.base_mode & d.MAV_MODE_FLAG_SAFETY_ARMED)
        assert at[d.MAV_CMD_DO_SET_MODE] < auto and at[d.MAV_CMD_COMPONENT_ARM_DISARM] < armed

    # Zenoh: each vehicle under its own id, one publisher per key; both flew.
    assert {k.split("/")[1] for k in keys} == {str(s1), str(s2)}, sorted(keys)
    for s in (s1, s2):
        for key in (f"airship/{s}/v1/state", f"airship/{s}/v1/status",
                    f"airship/{s}/sitl/v1/state"):
            got = keys.get(key, [])
            assert got, (key, sorted(keys))
            seqs = [p["seq"] for p in got]
            assert seqs == sorted(set(seqs)), key
        ts = [p["t"] for p in keys[f"airship/{s}/sitl/v1/state"]]
        assert max(ts) - min(ts) >= ADVANCE / 2, (s, min(ts), max(ts))  # it flew
        assert any(p.get("armed") and p.get("mode") == "AUTO"
                   for p in keys[f"airship/{s}/v1/status"]), s
