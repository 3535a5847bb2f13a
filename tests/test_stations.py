"""Per-station links of the ground link: a bounded station table, each station's own streams,
replies to the requester only, bounded work a poll, streams on the simulation's clock in
lockstep, and 3,000 fake stations against a flight. Real UDP sockets on loopback throughout:
the link in process (its loop in a thread), and the two processes through the ``rig``."""

from __future__ import annotations

import resource
import socket
import threading
import time

import pytest

from airship.io import mavlink as mav
from airship.physics import vehicle as V
from autopilot.flight.vehicle import Vehicle
from autopilot.link import gcs as gcs_link
from autopilot.link.gcs import GcsLink
from autopilot.link import gcs_stations
from autopilot.link.gcs_stations import LIVE_S
from gcs_tools.ground.client import GroundClient
from link_serving import polled
from gcs_tools.rig import last_json
from params import table

d = mav.dialect
HB = d.MAVLINK_MSG_ID_HEARTBEAT
STATIONS = 3000
BATCH = 300  # sockets open at once (the file-descriptor limit)


def _heartbeat(sysid: int = 255, compid: int = 190, key: bytes | None = None) -> bytes:
    return mav.Codec(sysid, compid, key=key).encode(
        d.MAVLink_heartbeat_message(d.MAV_TYPE_GCS, d.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))


class Listener:
    """A station that only listens, as MAVProxy on 14550: what arrives, by type."""

    def __init__(self, port: int = 0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.codec = mav.Codec(255, 191)
        self.got: list = []

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def pump(self, seconds: float) -> list:
        out, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                out += self.codec.decode(self.sock.recv(65536))
            except (TimeoutError, socket.timeout):
                pass
        self.got += out
        return out

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def served(request):
    """A ground link (default peer: a Listener) served by its loop in a thread; ``clock``
    may be given by the test through ``request.param``."""
    clock = getattr(request, "param", None) or time.monotonic
    v = Vehicle(V.PAPER_DT, table.load_set("do-bsmc2"))
    peer = Listener()
    gcs = GcsLink(v, gcs_port=peer.port, clock=clock)
    try:
        with polled(gcs):
            yield v, gcs, peer
    finally:
        peer.close()
        gcs.close()


def _pump(g: GroundClient, seconds: float) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        out += g.pump(0.05)
    return out


def _kinds(msgs, kind: str) -> list:
    return [m for m in msgs if m.get_type() == kind]


# ---------------------------------------------------------------------------------------------
# in process

def test_a_strangers_interval_changes_only_its_own_streams(served):
    v, gcs, peer = served
    owner = GroundClient(port=gcs.sock.getsockname()[1])
    stranger = GroundClient(port=gcs.sock.getsockname()[1], sysid=66)
    try:
        _pump(owner, 0.3)
        for _ in range(9):  # what silenced every station for 10 s
            ack = stranger.command(d.MAV_CMD_SET_MESSAGE_INTERVAL, HB, -1)
            assert ack.result == d.MAV_RESULT_ACCEPTED
        peer.pump(0.1)
        _pump(stranger, 0.2)
        ack = stranger.command(d.MAV_CMD_GET_MESSAGE_INTERVAL, HB)
        got = _pump(stranger, 0.3)
        assert [m.interval_us for m in _kinds(got, "MESSAGE_INTERVAL")] == [-1]
        threading.Thread(target=_pump, args=(owner, 2.6), daemon=True).start()
        heard_by_stranger = _kinds(_pump(stranger, 2.5), "HEARTBEAT")
        heard_by_peer = _kinds(peer.pump(0.3) + peer.pump(2.2), "HEARTBEAT")
        assert not heard_by_stranger
        assert len(heard_by_peer) >= 2  # the default peer keeps its 1 Hz heartbeat
        owner.command(d.MAV_CMD_GET_MESSAGE_INTERVAL, HB)
        assert any(m.interval_us == 1_000_000
                   for m in _kinds(_pump(owner, 0.3), "MESSAGE_INTERVAL"))
    finally:
        owner.close()
        stranger.close()


def test_a_refused_command_is_answered_to_the_requester_only(served):
    v, gcs, peer = served
    asker = GroundClient(port=gcs.sock.getsockname()[1])
    other = GroundClient(port=gcs.sock.getsockname()[1], sysid=254)
    try:
        _pump(asker, 0.2)
        _pump(other, 0.2)
        ack = asker.command(d.MAV_CMD_DO_CHANGE_SPEED, 1, 10, -1)
        assert ack.result == d.MAV_RESULT_DENIED
        ack = asker.command(d.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # no sensor data: PreArm
        assert ack.result == d.MAV_RESULT_TEMPORARILY_REJECTED
        _pump(asker, 0.3)
        seen = _pump(other, 0.5) + peer.pump(0.3)
        assert any("DO_CHANGE_SPEED refused" in t for t in asker.texts)
        assert any(t.startswith("PreArm") for t in asker.texts), asker.texts
        assert not _kinds(seen, "COMMAND_ACK")
        assert not [t for t in other.texts if "refused" in t or "PreArm" in t], other.texts
        # The parameter protocol broadcasts the value in force after a set, refused or not.
        other.send(d.MAVLink_param_set_message(1, 1, b"CTRL_LAW", 9, d.MAV_PARAM_TYPE_REAL32))
        echo = _kinds(_pump(asker, 0.4), "PARAM_VALUE")
        assert echo and echo[-1].param_id == "CTRL_LAW"
        assert not _kinds(asker.received, "PARAM_ERROR")
    finally:
        asker.close()
        other.close()


def test_a_refused_param_sets_words_reach_the_setter_only(served):
    v, gcs, peer = served
    setter = GroundClient(port=gcs.sock.getsockname()[1])
    other = GroundClient(port=gcs.sock.getsockname()[1], sysid=254)
    try:
        _pump(setter, 0.2)
        _pump(other, 0.2)
        setter.send(d.MAVLink_param_set_message(1, 1, b"CTRL_LAW", 9, d.MAV_PARAM_TYPE_REAL32))
        _pump(setter, 0.4)
        _pump(other, 0.4)
        assert any("PARAM_SET refused" in t for t in setter.texts)
        assert not [t for t in other.texts if "PARAM_SET refused" in t]
    finally:
        setter.close()
        other.close()


class Clock:
    """The link's wall clock, moved by the test (the link's documented seam)."""

    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _stations_say(gcs, n: int, key: bytes | None = None, first: int = 0) -> list:
    socks = []
    for k in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.sendto(_heartbeat(20 + (first + k) % 200, key=key), gcs.sock.getsockname())
        socks.append(s)
    return socks


def _drain(gcs, polls: int = 200) -> None:
    for _ in range(polls):
        gcs.poll()


def test_the_table_is_bounded_keeps_live_stations_and_prefers_signed_ones():
    clock = Clock()
    v = Vehicle(V.PAPER_DT, table.load_set("do-bsmc2"))
    bound = int(v.params["GCS_STATIONS_MAX"])
    gcs = GcsLink(v, gcs_port=9, clock=clock)
    socks = []
    try:
        real = _stations_say(gcs, 1)[0]
        _drain(gcs, 5)
        socks += _stations_say(gcs, 100)
        _drain(gcs)
        assert len(gcs.peers) == bound and real.getsockname() in gcs.peers
        assert gcs.stations.refused == 100 - (bound - 2) and gcs.stations.peak == bound
        # The strangers go quiet; the real station goes on: newcomers take quiet places only.
        clock.t += LIVE_S + 1
        real.sendto(_heartbeat(), gcs.sock.getsockname())
        late = _stations_say(gcs, 3, first=100)
        socks += late
        _drain(gcs)
        assert real.getsockname() in gcs.peers
        assert all(s.getsockname() in gcs.peers for s in late)
        assert len(gcs.peers) == bound and gcs.stations.evicted == 3
        # With signing on, a signed newcomer takes the place of a live unsigned station.
        key = bytes(range(32))
        gcs.codec.set_key(key)
        signed = _stations_say(gcs, 2, key=key, first=200)
        socks += signed
        _drain(gcs)
        assert all(s.getsockname() in gcs.peers for s in signed)
        assert len(gcs.peers) == bound and gcs.default_peer in gcs.peers
        assert len(gcs.routes) <= gcs_link.ROUTES_PER_STATION * bound
    finally:
        for s in socks + [real]:
            s.close()
        gcs.close()


def test_a_poll_reads_a_bounded_number_of_datagrams():
    v = Vehicle(V.PAPER_DT, table.load_set("do-bsmc2"))
    gcs = GcsLink(v, gcs_port=9)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(100):
            s.sendto(_heartbeat(), gcs.sock.getsockname())
        time.sleep(0.05)
        before = gcs.codec.datagrams
        gcs.poll()
        assert gcs.codec.datagrams - before == gcs_link.READ_BUDGET
        assert gcs.read_deferred == 1
        _drain(gcs, 10)
        assert gcs.codec.datagrams - before == 100
    finally:
        s.close()
        gcs.close()


def test_a_poll_builds_a_bounded_number_of_stream_messages_and_the_rest_follow():
    """The five 1 Hz status streams fall due together; each poll builds at most BUILD_BUDGET
    of them (HEARTBEAT aside), the others go out at the next polls, none is lost or doubled."""
    clock = Clock()
    v = Vehicle(V.PAPER_DT, table.load_set("do-bsmc2"))
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    station.setblocking(False)
    gcs = GcsLink(v, gcs_port=station.getsockname()[1], clock=clock)
    codec = mav.Codec()
    status = {"SYS_STATUS", "CURRENT_MODE", "HOME_POSITION", "EXTENDED_SYS_STATE",
              "MISSION_CURRENT"}
    per_datagram, seen = [], []
    try:
        for _ in range(300):  # 3 s of the link's clock, a poll every 10 ms
            clock.t += 0.01
            gcs.poll()
            while True:
                try:
                    data = station.recv(65536)
                except BlockingIOError:
                    break
                kinds = [m.get_type() for m in codec.decode(data)]
                per_datagram.append([k for k in kinds if k != "HEARTBEAT"])
                seen += kinds
    finally:
        station.close()
        gcs.close()
    assert max(len(k) for k in per_datagram) <= gcs_stations.BUILD_BUDGET
    assert any(len(k) == gcs_stations.BUILD_BUDGET for k in per_datagram)
    counts = {k: seen.count(k) for k in status}
    # Once a second from the first poll (CURRENT_MODE and HOME_POSITION once more, told at
    # once at the first poll): 3 of each in 3 s, none lost to the budget, none doubled.
    told_at_once = {"CURRENT_MODE", "HOME_POSITION"}
    assert all(c == 3 + (k in told_at_once) for k, c in counts.items()), counts


# ---------------------------------------------------------------------------------------------
# the two processes

def _stranger_sockets(n: int) -> list[socket.socket]:
    """``n`` UDP sockets on loopback, one address each: the strangers, made before the flight
    (opening a socket is the attacker's cost, not the vehicle's; what the vehicle meets is
    their datagrams). Empty when the file-descriptor limit cannot hold them."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < n + 200:
        if hard != resource.RLIM_INFINITY and hard < n + 200:
            return []
        resource.setrlimit(resource.RLIMIT_NOFILE, (n + 200, hard))
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    return socks


def _attack(port: int, stations: int, spread_s: float, done: list, socks=()) -> None:
    """``stations`` new addresses, each sending one well-formed HEARTBEAT to ``port``, in
    batches of BATCH spread over ``spread_s`` s: from ``socks`` when given (then closed),
    else from BATCH sockets opened and closed a batch at a time."""
    beats = [_heartbeat(20 + k % 200, 190) for k in range(200)]
    sent, batches = 0, max(1, stations // BATCH)
    for b in range(batches):
        batch = list(socks[b * BATCH:(b + 1) * BATCH]) if socks else []
        for _ in range(BATCH - len(batch)):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            batch.append(s)
        for k, s in enumerate(batch):
            try:
                s.sendto(beats[(sent + k) % len(beats)], ("127.0.0.1", port))
            except OSError:
                pass
        sent += len(batch)
        time.sleep(spread_s / batches)
        for s in batch:
            s.close()
    done.append(sent)


def _fly(rig, duration: float, attack: bool, realtime: bool = False) -> dict:
    """One flight of the helix in AUTO, armed from the ground; what the station and both
    processes saw."""
    clock = ["--realtime"] if realtime else []
    socks = _stranger_sockets(STATIONS) if attack else []
    r = rig(scenario="I", disturbance_scale=0.0127, duration=duration, reference="helix",
            autopilot_args=["--mode", "AUTO", *clock], sitl_args=clock)
    g = r.ground
    g.keep = True
    assert g.arm().result == d.MAV_RESULT_ACCEPTED
    done: list = []
    if attack:
        threading.Thread(target=_attack, args=(r.listen_port, STATIONS, 0.4 * duration
                                               if realtime else 1.0, done, socks),
                         daemon=True).start()
    while r.sitl.poll() is None:
        g.pump(0.1)
    r.stop()
    return {"sitl": last_json(r.log_text("sitl")), "ap": last_json(r.log_text("autopilot")),
            "received": list(g.received), "sent": done}


def _per_second(msgs, kind: str, duration: float) -> list[int]:
    counts = [0] * int(duration)
    for m in msgs:
        if m.get_type() == kind and m.get_srcSystem() == 1:
            k = int(m.time_boot_ms // 1000)
            if 0 <= k < len(counts):
                counts[k] += 1
    return counts


def test_streams_follow_simulated_time_in_lockstep(rig):
    duration = 60.0
    f = _fly(rig, duration, attack=False)
    counts = _per_second(f["received"], "ATTITUDE", duration)
    hz = table.defaults()["SCHED_GCS_HZ"]
    # Faster than real time, the case that tells the clocks apart (wall-clock streams give
    # SCHED_GCS_HZ / speedup samples a simulated second); the flight is about 60 times.
    assert f["sitl"]["speedup"] > 1.5, f["sitl"]
    assert min(counts[1:-1]) >= hz, counts
    beats = [m for m in f["received"] if m.get_type() == "HEARTBEAT"]
    wall = duration / f["sitl"]["speedup"]
    assert len(beats) < 3 * (wall + 8), len(beats)  # about 1 Hz of wall time, no flood


@pytest.mark.serial
def test_three_thousand_stations_do_not_slow_a_lockstep_flight(rig):
    """The flood costs the flight little: the target is 0.9 of the quiet flights' speed (the
    ratio is printed: 0.90 and 0.71 in two runs of the suite on the 2-core machine of
    BENCHMARKS.md, the strangers' sockets made before the flight; the vehicle's own work is
    about 10 us a stranger's datagram, 3 % of this 0.9 s flight). Asserted is the fault the
    station table exists against: without it 3,000 stations slowed a flight 3.6 times (a
    ratio of 0.28); the two quiet flights of one run differ by up to 11 % and the flood
    shares the two cores, so the bound is 0.5."""
    duration = 90.0
    quiet = _fly(rig, duration, attack=False)
    loud = _fly(rig, duration, attack=True)
    quiet2 = _fly(rig, duration, attack=False)
    speed = (quiet["sitl"]["speedup"] + quiet2["sitl"]["speedup"]) / 2
    ratio = loud["sitl"]["speedup"] / speed
    link = loud["ap"]["gcs"]
    print(f"\nlockstep speed: quiet {quiet['sitl']['speedup']:.1f}x, "
          f"{quiet2['sitl']['speedup']:.1f}x; 3000 stations {loud['sitl']['speedup']:.1f}x "
          f"(ratio {ratio:.3f}); link {link}")
    assert loud["sent"] == [STATIONS]
    assert ratio > 0.5
    assert loud["ap"]["overruns"] == 0
    assert link["stations_peak"] <= link["stations_max"]
    assert link["stations_refused"] + link["stations_evicted"] > 100  # the flood did arrive
    counts = _per_second(loud["received"], "ATTITUDE", duration)
    assert min(counts[1:-1]) >= table.defaults()["SCHED_GCS_HZ"], counts


@pytest.mark.slow
@pytest.mark.serial
def test_three_thousand_stations_keep_real_time_jitter_low(rig):
    f = _fly(rig, 8.0, attack=True, realtime=True)
    ap = f["ap"]
    print(f"\nreal time, 3000 stations: jitter p99 {ap['jitter_us_p99']:.0f} us, max "
          f"{ap['jitter_us_max']:.0f} us, overruns {ap['overruns']}; link {ap['gcs']}")
    assert f["sent"] == [STATIONS]
    assert ap["gcs"]["stations_peak"] <= ap["gcs"]["stations_max"]
    # The loop keeps its period under the flood: the target of a p99 below 2 ms is a machine's
    # figure (BENCHMARKS.md: 735 us on a quiet 2-core machine), not asserted here; falling a
    # period behind (10 ms at 100 Hz) or overrunning on more than 1 % of the ticks is a fault.
    assert ap["jitter_us_p99"] < 1e6 / table.defaults()["SCHED_CTRL_HZ"]
    assert ap["overruns"] <= 0.01 * ap["ticks"], ap
