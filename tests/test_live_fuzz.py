"""A bounded live fuzz of a lockstep flight: every port of the SITL and the autopilot under
tens of thousands of hostile datagrams while the airship flies the helix in AUTO.

The flight: scenario I (s = 0.0127) with a seeded turbulence field, DO-BSMC2, the paper's
helix (``--reference helix``), 40 s of simulated time, both processes through
:class:`gcs_tools.rig.SitlRig`, flown once for the whole module (:func:`fuzzed`). The
owner's ground station signs with the key the autopilot was started with
(``--signing-key-file``), sets SIGN_REQUIRE 1 and the ground-station failsafe, uploads a
mission, switches modes and arms: its telemetry log of that set-up is what the replays replay.

Why signing is required: without it a stranger's well-formed, unsigned PARAM_SET, arming
command or mission upload is a ground station's, and the vehicle is right to take it
(docs/signing.md), so "nothing changed" would not be a property of the vehicle. With
SIGN_REQUIRE 1 and the key installed from the command line (no first SETUP_SIGNING window),
nothing a stranger sends may change anything, and so it is all asserted: the parameter table,
the mission, the key, the mode and arming, and the flight itself. The frames signed with the
vehicle's key (``insider``) are the ones a key holder could get wrong: PARAM_SETs of names the
table has not and of values no parameter takes, MAVFTP and mission requests with garbage
fields; they must be refused on their values, so they change nothing either. Commands a key
holder may legitimately give are not fuzzed.

From loopback sockets of their own ports (``tests/live_fuzz_support.py`` has the corpus, all
from one seed), paced on simulated time over the flight:

==========  ======================================================  ====  ====  ====
category    what                                                    gcs   hil   sitl
==========  ======================================================  ====  ====  ====
random      random bytes of 0..600, behind 0xFE / 0xFD, damaged      3000  2000  2000
            frames
mavlink     ground protocols' frames with random fields, and valid   9000   500   500
            harmful commands; unsigned, another key's, forged
insider     signed with the vehicle's key, refused on their values   1000
hil         spoofed sensor datagrams (copies of the quiet flight's,        3500   250
            time 0, +1000 s, 3e38 m, zero quaternion, NaN)
hil         HIL_ACTUATOR_CONTROLS for every time of the flight              250  3500
replay      the owner's captured set-up frames, both ways            3500   500   500
==========  ======================================================  ====  ====  ====

30,000 datagrams, and a reflector: a stranger that sends the vehicle's own live frames back.
Asserted: both processes alive to the end and the flight flown to its planned duration; no
traceback in either log; every actuator sample the plant took was the autopilot's (the SITL's
final state is the quiet in-process flight's to the bit, as in ``tests/test_hil_security.py``),
and so the tracking error is within the quiet flight's; the parameter table, the mission, the
mode, arming and the signing key unchanged (read back over the signed link, and watched on it
throughout); the counters of what was dropped; the autopilot's resident memory. No wall-clock
time is asserted (the lockstep goes at the pace the machine allows).
"""

from __future__ import annotations

import math
import socket
import time
from dataclasses import astuple
from types import SimpleNamespace

import numpy as np
import pytest

from airship.io import mavlink as mav
from airship.mission.wpl import helix_mission
from airship.physics import vehicle as V
from autopilot.control.modes import home_of
from autopilot.flight.vehicle import AUTO, HOLD
from autopilot.link import store
from gcs_tools.cli.signing import passphrase_key
from gcs_tools.ground.client import KEY_FILE_ENV
from gcs_tools.rig import SitlRig, last_json
from gcs_tools.sim import fly
from live_fuzz_support import (ARMED, Corpus, Fuzzer, Plan, Reflector, listening_ports,
                               tlog_frames, vm_rss_kib)
from params import table
from sitl.scenarios import get_scenario

pytestmark = pytest.mark.slow

d = mav.dialect
SEED = 20_240_611
TURBULENCE_SEED = 7
DURATION = 40.0  # s of simulated flight
KEY = passphrase_key("owner-of-the-airship")
OTHER = passphrase_key("someone-else")
PLAN = Plan(random={"gcs": 3000, "hil": 2000, "sitl": 2000},
            mavlink={"gcs": 9000, "hil": 500, "sitl": 500},
            insider=1000, hil_sensors=3500, hil_actuators=3500, crossed=250,
            replay={"gcs": 3500, "hil": 500, "sitl": 500})
FS_GCS_TIMEOUT = 3.0  # s: the owner's setting; the last check keeps it quiet this long
T = 30.0  # s of wall time the owner waits for an answer (the machine may be busy)
MODE_FLAG = float(mav.dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
RSS_GROWTH_KIB = 16 * 1024
"""The autopilot's resident memory may grow by this much from just after arming to the end.
Measured: well under 1 MiB over a quiet or a fuzzed flight of this length (the loop's bounded
timing deques, pymavlink's caches, the allocator's arenas). Everything the ground link keeps
per sender is bounded (GCS_STATIONS_MAX stations, 4 routes a place, 64 signing streams, 64
parameter encodings, 4 MAVFTP sessions): a leak of 1 KiB for every one of the 16,500
datagrams sent to the ground port would exceed the bound."""


def _quiet_flight():
    return fly("do-bsmc2", get_scenario("I", disturbance_scale=0.0127,
                                        turbulence_seed=TURBULENCE_SEED),
               V.PAPER_DT, duration=DURATION, wire=True)


def _items(items) -> list[str]:
    """Mission items as the wire carries them (float32), comparable with their NaN fields (an
    unused param4 travels as NaN)."""
    return [repr(tuple(np.float32(v) if isinstance(v, float) else v for v in astuple(it)))
            for it in items]


def _tracking_error(flight, last_s: float = 1.0) -> float:
    """The quiet flight's largest tracking error over its last ``last_s`` s."""
    a = flight.arrays()
    tail = a["t"] >= a["t"][-1] - last_s
    return float(np.linalg.norm(a["p"][tail] - a["p_r"][tail], axis=1).max())


def _command(client, cmd: int, *params: float) -> int:
    """COMMAND_LONG from ``client``, retried until its COMMAND_ACK: the result."""
    return client.command(cmd, *params, timeout=T).result


def _listen(client, seconds: float) -> list[str]:
    """The STATUSTEXTs the vehicle sends ``client`` over ``seconds`` of wall time while the
    client sends nothing (not even its heartbeat)."""
    texts, end = [], time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        client.sock.settimeout(min(0.1, left))
        try:
            data = client.sock.recv(65536)
        except (socket.timeout, BlockingIOError):
            continue
        except OSError:
            continue
        texts += [str(m.text) for m in client.codec.decode(data)
                  if m.get_type() == "STATUSTEXT"]
    return texts


def _set_up(owner, tmp_path):
    """The owner's set-up, signed, captured in its telemetry log (the replays' material): the
    VEL_K3 set, the decoy mission and the mode HOLD and disarm commands it holds would each
    change the vehicle if a replay of them were taken. The mission in force and the frames."""
    home = home_of(table.defaults())
    decoy = helix_mission(home, turns=0.5, form="loiter")
    mission = helix_mission(home, turns=0.25)
    k3 = table.load_set("do-bsmc2")["VEL_K3"]
    path = tmp_path / "setup.tlog"
    owner.open_tlog(path)
    for name, value in (("SIGN_REQUIRE", 1), ("FS_GCS_ENABLE", 2),
                        ("FS_GCS_TIMEOUT", FS_GCS_TIMEOUT), ("VEL_K3", 2.5), ("VEL_K3", k3)):
        assert owner.param_set(name, value, timeout=T)[1] == "", name
    assert owner.mission_upload(decoy, timeout=T) == d.MAV_MISSION_ACCEPTED
    assert owner.mission_upload(mission, timeout=T) == d.MAV_MISSION_ACCEPTED
    assert _command(owner, d.MAV_CMD_DO_SET_MODE, MODE_FLAG, HOLD) == d.MAV_RESULT_ACCEPTED
    _command(owner, d.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)  # disarmed: a frame to replay in flight
    assert _command(owner, d.MAV_CMD_DO_SET_MODE, MODE_FLAG, AUTO) == d.MAV_RESULT_ACCEPTED
    owner.close_tlog()
    captured = tlog_frames(path)
    assert len(captured) >= 30 and any(f[5] == 1 for f in captured)  # both directions
    return mission, captured


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):
    """The fuzzed flight, once: what the owner, the fuzzer and both processes saw."""
    tmp_path = tmp_path_factory.mktemp("live-fuzz")
    key_file = tmp_path / "owner.key"
    key_file.write_text(KEY.hex() + "\n")
    quiet = _quiet_flight()
    assert quiet.lost_control_at is None
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(KEY_FILE_ENV, str(key_file))
        mp.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
        r = SitlRig(tmp_path / "rig", scenario="I", disturbance_scale=0.0127,
                    duration=DURATION, reference="helix",
                    autopilot_args=["--signing-key-file", str(key_file)],
                    sitl_args=["--seed", str(TURBULENCE_SEED)])
        try:
            yield _fly(r, quiet, tmp_path)
        finally:
            r.stop()
            print(f"\nlive fuzz: logs in {r.dir}")


def _fly(r: SitlRig, quiet, tmp_path) -> SimpleNamespace:
    owner = r.start(connect_timeout=60.0)
    assert owner.codec.key == KEY and owner.heartbeat.get_signed()
    mission, captured = _set_up(owner, tmp_path)
    ports = {"gcs": r.listen_port, "hil": r.hil_port, "sitl": r.sitl_port}
    out = SimpleNamespace(rig=r, quiet=quiet, owner=owner, ports=ports, mission=mission,
                          before=owner.param_list(T), mission_before=owner.mission_download(T),
                          listening={"autopilot": listening_ports(r.autopilot.pid),
                                     "sitl": listening_ports(r.sitl.pid)})
    owner_link = (owner.sock.getsockname()[1] & 0xFF, 255, 190)
    out.corpus = Corpus(SEED, PLAN, quiet, captured, V.PAPER_DT, owner_link, KEY, OTHER,
                        len(mission))
    print("\nlive fuzz corpus:", dict(sorted(out.corpus.counts.items())))

    assert _command(owner, d.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == d.MAV_RESULT_ACCEPTED
    owner.wait_sim_time(1.0, timeout=120)
    out.rss_start = vm_rss_kib(r.autopilot.pid)
    out.fuzzer = Fuzzer(out.corpus.shots, ports, lambda: owner.sim_time,
                        lambda: r.sitl.poll() is None, 2.0, 0.85 * DURATION)
    out.reflector = Reflector(r.listen_port)
    out.fuzzer.start()
    out.reflector.start()
    try:
        _watch(out)
    finally:
        out.fuzzer.stop.set()
        out.reflector.stop.set()
        out.fuzzer.join(30)
        out.reflector.join(5)
    out.codes = r.stop()
    out.sitl_log, out.autopilot_log = r.log_text("sitl"), r.log_text("autopilot")
    out.sitl, out.ap = last_json(out.sitl_log), last_json(out.autopilot_log)
    out.states = np.load(r.dir / "sitl.npz")
    print(f"live fuzz: {out.fuzzer.sent} sent ({out.fuzzer.failed} failed, the last at "
          f"t = {out.fuzzer.last_sim or 0.0:.2f} s), {out.reflector.reflected} reflected; "
          f"autopilot RSS {out.rss} KiB; SYS_STATUS errors_comm {out.status.errors_comm}, "
          f"errors_count1 {out.status.errors_count1}\nsitl {out.sitl}\nautopilot {out.ap}")
    return out


def _watch(out: SimpleNamespace) -> None:
    """Through the flight, the owner's link watched; after it, the vehicle read back over it,
    then the owner quiet while the reflector goes on."""
    r, owner = out.rig, out.owner
    out.beats, out.echoes, texts_from = [], [], len(owner.texts)
    while r.sitl.poll() is None:
        for m in owner.pump(0.1):
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                out.beats.append((m.get_srcSystem(), m.custom_mode,
                                  bool(m.base_mode & ARMED)))
            elif kind == "PARAM_VALUE":
                out.echoes.append((m.param_id, m.param_value))
    out.fuzzer.join(30)
    out.flown_texts = owner.texts[texts_from:]
    out.autopilot_alive = r.autopilot.poll() is None
    out.rss = (out.rss_start, vm_rss_kib(r.autopilot.pid) if out.autopilot_alive else None)
    out.status = owner.wait("SYS_STATUS", None, T)
    out.status = owner.wait("SYS_STATUS", None, T)  # one sent after the last datagram
    out.after = owner.param_list(T)
    out.mission_after = owner.mission_download(T)
    out.heartbeat = owner.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, T)
    # The owner goes quiet, the reflector does not: the ground-station failsafe's turn.
    out.quiet_texts = _listen(owner, FS_GCS_TIMEOUT + 2.5)


def test_both_processes_fly_the_quiet_flight_to_its_end(fuzzed):
    f = fuzzed
    assert f.fuzzer.error is None and f.reflector.error is None, (f.fuzzer.error,
                                                                  f.reflector.error)
    assert f.autopilot_alive, "the autopilot died during the flight"
    assert f.codes == {"sitl": 0, "autopilot": 0}, f.codes
    assert "Traceback" not in f.sitl_log and "Traceback" not in f.autopilot_log
    # Every port the two processes listen on was fuzzed, from ports of the fuzzer's own.
    assert f.listening == {"autopilot": {("udp", f.ports["gcs"]), ("udp", f.ports["hil"])},
                           "sitl": {("udp", f.ports["sitl"])}}
    assert not f.fuzzer.source_ports & set(f.ports.values())
    assert len(f.corpus.shots) == PLAN.total == 30_000
    assert f.fuzzer.sent == PLAN.total and f.fuzzer.failed == 0
    assert f.fuzzer.in_flight  # every datagram went out while the airship flew
    # The reflector had the vehicle's frames to send: since its own frames are dropped the
    # stranger is never heard, gets only what a station seen but unheard gets (56 to a few
    # hundred a run, with the pace), and the failsafe test below needs some of them.
    assert f.reflector.reflected > 20
    # The flight went on to its planned end, one tick for each exchange.
    steps = int(round(DURATION * 100))
    assert f.states["times"][-1] == pytest.approx(DURATION, abs=1e-9)
    assert f.sitl["steps"] == steps and f.sitl["link"]["bad"] == 0
    assert f.sitl["stale"] <= f.sitl["resends"]  # only the answers to resent datagrams
    assert f.ap["ticks"] == steps + 1 and f.ap["armed"] and f.ap["mode"] == "AUTO"
    # No spoof reached either exchange: none refused, malformed or of another session.
    assert f.ap["refused"] == {} and f.ap["bad"] == 0
    assert f.ap.get("other_session", 0) == 0 and f.sitl["link"].get("other_session", 0) == 0
    # Every actuator sample the plant took was the autopilot's: the quiet flight to the bit,
    # and so its tracking error.
    np.testing.assert_array_equal(f.states["states"][-1], f.quiet.final_state)
    err, bound = f.ap["tracking_error_m"], _tracking_error(f.quiet)
    assert math.isfinite(err) and err <= bound + 1e-6, (err, bound)


def test_nothing_a_stranger_sent_changed_the_vehicle(fuzzed):
    f = fuzzed
    assert f.before["SIGN_REQUIRE"] == 1 and f.before["FS_GCS_ENABLE"] == 2
    assert _items(f.mission_before) == _items(f.mission)
    # Armed in AUTO throughout, as every HEARTBEAT said; no other value heard for any
    # parameter; nothing said of a refusal or of signing to the owner.
    assert f.beats and set(f.beats) == {(1, AUTO, True)}, set(f.beats)
    changed = {(n, v) for n, v in f.echoes if v != f.before[n]}
    assert not changed, changed
    told = [t for t in f.flown_texts if "refused" in t or "Signing" in t]
    assert not told, told
    assert f.heartbeat.get_signed() and f.heartbeat.custom_mode == AUTO
    assert f.heartbeat.base_mode & ARMED
    # The parameter table, the mission and the key as they were.
    assert f.after == f.before, {k: (v, f.after.get(k)) for k, v in f.before.items()
                                 if f.after.get(k) != v}
    assert _items(f.mission_after) == _items(f.mission_before)
    assert store.load_key(f.rig.dir / "state" / "signing.json")[0] == KEY
    assert f.ap["mission_current"] == 0


def test_what_was_dropped_is_counted(fuzzed):
    f = fuzzed
    # HIL: strangers' datagrams, counted by both ends (final JSON, stderr, STATUSTEXT).
    assert f.sitl["link"]["strangers"] > 1000 and "datagrams from strangers" in f.sitl_log
    assert f.ap["strangers"] > 1000
    assert any("datagrams from strangers dropped" in t for t in f.flown_texts), f.flown_texts
    # The ground link: SYS_STATUS's counters and the exit statistics.
    assert f.status.errors_comm > 100 and f.status.errors_count1 > 100
    signing = f.ap["signing"]
    assert signing["bad_signature"] > 100 and signing["replayed"] > 100, signing
    refused = signing["refused_unsigned"]
    for mid in ("PARAM_SET", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "MANUAL_CONTROL",
                "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_CLEAR_ALL",
                "MISSION_SET_CURRENT", "SETUP_SIGNING", "FILE_TRANSFER_PROTOCOL",
                "PARAM_REQUEST_LIST"):
        assert refused.get(mid, 0) > 0, (mid, refused)
    assert f.ap["param_sets_refused"] > 100  # the insider's, refused on their values
    gcs = f.ap["gcs"]
    assert gcs["stations_peak"] <= gcs["stations_max"]


def test_resident_memory_stays_bounded(fuzzed):
    start, end = fuzzed.rss
    assert end is not None and end - start < RSS_GROWTH_KIB, (start, end)


def test_reflected_frames_do_not_hold_the_ground_failsafe_off(fuzzed):
    """The owner quiet for FS_GCS_TIMEOUT + 2.5 s after the flight, the vehicle still armed: the
    failsafe is due, whatever the reflector sends back."""
    f = fuzzed
    assert any("Failsafe: no ground station" in t for t in f.quiet_texts), f.quiet_texts
