"""Bad input never costs the airship its state and never ends in a traceback: damaged stores
fall back to their last good version, and bad command lines exit 2 naming what is wrong."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import pytest

from airship.io import mavlink as mav
from airship.mission import wpl
from airship.mission.items import MissionItem
from autopilot.link import store
from gcs_tools.ground.client import GroundClient
from gcs_tools.rig import free_udp_ports, stop_process
from params import table

CLI = [sys.executable, "-m", "gcs_tools.cli"]
WAYPOINT = MissionItem(16, 6, 0.0, 0.0, 0.0, 0.0, 3593, -4492, 19960.0, 1)


def mission(n: int) -> list[MissionItem]:
    return [MissionItem(16, 6, 0.0, 0.0, 0.0, 0.0, 3593 + k, -4492, 19960.0, 1)
            for k in range(n)]


def save_mission(path, items) -> None:
    store.save(path, store.MISSION_FORMAT, store.mission_data(items, 0))


def run(*args, timeout=120):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


# ---------------------------------------------------------------------------------------------
# 1. Stores fall back to their last good version, then to the defaults, and say so.

@pytest.mark.parametrize("data", [["VEL_K3", 2.5], "VEL_K3=2.5", {"VEL_K3": [2.5]}])
def test_a_params_store_of_the_wrong_layout_falls_back_to_the_last_good(tmp_path, data):
    path = tmp_path / "params.json"
    store.save(path, "params", {"VEL_K3": 2.5})
    store.save(path, "params", {"VEL_K3": 3.0})
    raw = json.loads(path.read_text())  # a valid checksum over data of the wrong shape
    raw["data"], raw["sha256"] = data, store._digest(data)
    path.write_text(json.dumps(raw))
    params = store.ParamStore(path, table.defaults())
    assert params.values()["VEL_K3"] == 2.5
    assert str(path) in params.note and "last good" in params.note
    assert "params.json.prev" in params.note
    store.previous(path).unlink()
    params = store.ParamStore(path, table.defaults())
    assert params.values() == table.defaults() and "using the defaults" in params.note


def test_a_damaged_mission_store_falls_back_to_the_last_good(tmp_path):
    path = tmp_path / "mission.json"
    save_mission(path, mission(2))
    save_mission(path, mission(3))
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    items, current, note = store.load_mission(path)
    assert items == mission(2) and current == 0
    assert "truncated" in note and "mission.json.prev" in note
    store.previous(path).write_text("{}")
    items, _, note = store.load_mission(path)
    assert items == [] and note.count("mission.json") == 2 and "empty mission" in note


def test_a_stored_mission_the_vehicle_refuses_falls_back_too(tmp_path):
    path = tmp_path / "mission.json"
    save_mission(path, mission(1))
    save_mission(path, [MissionItem(22)])  # NAV_TAKEOFF: not flown by an airship
    items, _, note = store.load_mission(path, names=mav.enum_name)
    assert items == mission(1) and "NAV_TAKEOFF" in note


def test_saving_over_a_damaged_store_keeps_the_last_good_version(tmp_path):
    path = tmp_path / "params.json"
    store.save(path, "params", {"VEL_K3": 2.5})
    store.save(path, "params", {"VEL_K3": 3.0})
    path.write_text("{")  # damaged: the good one is the .prev
    store.save(path, "params", {"VEL_K3": 3.5})
    assert store.load(store.previous(path), "params") == {"VEL_K3": 2.5}
    assert store.load(path, "params") == {"VEL_K3": 3.5}


def lone_autopilot(state) -> tuple[subprocess.Popen, int]:
    """An autopilot process alone on free ports (no SITL), its stores in ``state``, its output
    piped: the process and the port its ground link listens on."""
    sitl, hil, gcs, listen = free_udp_ports(4)
    proc = subprocess.Popen(
        [sys.executable, "-m", "autopilot", "--sitl-port", str(sitl), "--hil-port", str(hil),
         "--gcs-port", str(gcs), "--gcs-listen-port", str(listen), "--telemetry", "off",
         "--state-dir", str(state)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, listen


@pytest.fixture
def autopilot(tmp_path):
    """``start(state_dir)`` -> (process, ground client): an autopilot alone on free ports."""
    procs, grounds = [], []

    def start(state):
        proc, listen = lone_autopilot(state)
        procs.append(proc)
        g = GroundClient(port=listen)
        grounds.append(g)
        try:
            g.wait_heartbeat(30)
        except Exception:
            stop_process(proc)
            raise AssertionError(f"no autopilot: {proc.communicate()[1][-2000:]}") from None
        return proc, g

    yield start
    for g in grounds:
        g.close()
    for p in procs:
        stop_process(p)


def test_the_autopilot_boots_on_the_last_good_stores_and_says_so(tmp_path, autopilot):
    state = tmp_path / "state"
    params, missions = state / "params.json", state / "mission.json"
    store.save(params, "params", {"VEL_K3": 2.5})
    store.save(params, "params", ["VEL_K3", 3.0])  # a valid checksum over a list
    save_mission(missions, mission(2))
    save_mission(missions, mission(3))
    missions.write_bytes(missions.read_bytes()[:40])
    proc, g = autopilot(state)
    assert g.param_get("VEL_K3") == 2.5
    assert len(g.mission_download()) == 2
    g.pump(0.5)
    said = " | ".join(g.texts)
    assert "Params:" in said and "params.json.prev" in said
    assert "Mission:" in said and "mission.json.prev" in said
    stop_process(proc)
    err = proc.stderr.read()
    assert "last good version params.json.prev" in err
    assert "last good version mission.json.prev" in err


# ---------------------------------------------------------------------------------------------
# 2. A mission file without items is an error unless --allow-empty.

def test_a_mission_file_without_items_is_refused_unless_allowed(tmp_path, autopilot):
    _, g = autopilot(tmp_path / "state")
    port = ["--port", str(g.vehicle[1])]
    src = tmp_path / "one.waypoints"
    wpl.save_wpl(src, mission(1))
    assert run("mission", "upload", str(src), *port).returncode == 0
    empty = tmp_path / "empty.waypoints"
    empty.write_text("QGC WPL 110\n")
    out = run("mission", "upload", str(empty), *port)
    assert out.returncode == 2 and str(empty) in out.stderr and "--allow-empty" in out.stderr
    assert len(g.mission_download()) == 1  # not cleared
    out = run("mission", "upload", str(empty), "--allow-empty", *port)
    assert out.returncode == 0, out.stderr
    assert g.mission_download() == []


# ---------------------------------------------------------------------------------------------
# 3. Numbers out of range exit 2 naming the option and its range.

@pytest.mark.parametrize("args, words", [
    (["sitl", "--duration", "inf"], "--duration: duration must be in (0, "),
    (["sitl", "--duration", "1e308"], "--duration: duration must be in (0, "),
    (["sitl", "--seed", "-1"], "--seed: seed must be >= 0"),
    (["sitl", "--sitl-port", "70000"], "--sitl-port: port must be in 1..65535"),
    (["sitl", "--autopilot-port", "0"], "--autopilot-port: port must be in 1..65535"),
    (["sitl", "--instance", "7000"], "--instance: instance must be in 0.."),
    (["sitl", "--give-up-after", "nan"], "--give-up-after: give-up time must be in (0, "),
    (["sitl", "--speedup", "1e5"], "--speedup: speedup must be in (0, 10000)"),
    (["autopilot", "--instance", "7000"], "--instance: instance must be in 0..5098"),
    (["autopilot", "--gcs-listen-port", "70000"], "--gcs-listen-port: port must be in 0..65535"),
    (["autopilot", "--gcs-port", "-5"], "--gcs-port: port must be in 1..65535"),
    (["autopilot", "--hil-port", "x"], "--hil-port: port must be an integer"),
    (["autopilot", "--sitl-port", "65536"], "--sitl-port: port must be in 1..65535"),
    (["autopilot", "--idle-timeout", "inf"], "--idle-timeout: idle timeout must be in (0, "),
    (["autopilot", "--speedup", "nan"], "--speedup: speedup must be in (0, 10000)"),
    (["arm", "--timeout", "-1"], "--timeout: timeout must be > 0"),
    (["arm", "--timeout", "0"], "--timeout: timeout must be > 0"),
    (["arm", "--instance", "6000"], "--instance: instance must be in 0..5098"),
    (["mode", "HOLD", "--port", "70000"], "--port: port must be in 1..65535"),
])
def test_numbers_out_of_range_exit_2_naming_the_option(args, words):
    out = run(*args, "--telemetry", "off") if args[0] in ("sitl", "autopilot") else run(*args)
    assert out.returncode == 2, out.stderr
    assert words in out.stderr and "Traceback" not in out.stderr


class Listener:
    """A UDP port where a vehicle would be: what the tools send there."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]

    def heard(self, seconds: float = 0.3) -> bool:
        self.sock.settimeout(seconds)
        try:
            self.sock.recvfrom(65536)
            return True
        except socket.timeout:
            return False

    def close(self):
        self.sock.close()


@pytest.fixture
def listener():
    lst = Listener()
    yield lst
    lst.close()


def test_a_mission_of_more_items_than_mavlink_counts_is_refused_before_sending(tmp_path,
                                                                              listener):
    big = tmp_path / "big.waypoints"
    big.write_text(wpl.write_wpl([WAYPOINT] * 70_000))
    out = run("mission", "upload", str(big), "--port", str(listener.port), "--timeout", "2")
    assert out.returncode == 2 and str(big) in out.stderr and "65535" in out.stderr
    assert "Traceback" not in out.stderr and not listener.heard()
    with GroundClient(port=listener.port) as g, pytest.raises(ValueError, match="65535"):
        g.mission_upload([WAYPOINT] * 65_536)
    assert not listener.heard()


# ---------------------------------------------------------------------------------------------
# 4. Unknown parameter names fail at once, names are taken exactly, files are named.

@pytest.mark.parametrize("args, words", [
    (["param", "get", "NOPE"], "unknown parameter 'NOPE'"),
    (["param", "get", " VEL_K3"], "' VEL_K3' has spaces around it"),
    (["param", "get", "VEL_K3 "], "'VEL_K3 ' has spaces around it"),
    (["param", "set", "VEL_K3\t", "2"], "'VEL_K3\\t' has spaces around it"),
])
def test_bad_parameter_names_fail_at_once(args, words, listener):
    t0 = time.monotonic()
    out = run(*args, "--port", str(listener.port), "--timeout", "10")
    assert out.returncode == 2 and words in out.stderr
    assert time.monotonic() - t0 < 8.0 and not listener.heard()


def test_undecodable_files_are_named(tmp_path, listener):
    binary = tmp_path / "binary.waypoints"
    binary.write_bytes(b"QGC WPL 110\n\x89PNG\r\n\x1a\n\xff\x00")
    out = run("mission", "upload", str(binary), "--port", str(listener.port))
    assert out.returncode == 2 and str(binary) in out.stderr and "not a text file" in out.stderr
    with pytest.raises(ValueError, match="binary.waypoints: not a text file"):
        wpl.load_wpl(binary)
    defaults = tmp_path / "binary.parm"
    defaults.write_bytes(b"VEL_K3 2\n\xff\xfe\n")
    out = run("autopilot", "--defaults", str(defaults), "--telemetry", "off")
    assert out.returncode == 2 and str(defaults) in out.stderr
    assert "Traceback" not in out.stderr
    out = run("param", "load", str(defaults), "--port", str(listener.port))
    assert out.returncode == 2 and str(defaults) in out.stderr


# ---------------------------------------------------------------------------------------------
# 5. A SITL stopped after its autopilot has gone says so.

def test_a_sitl_stopped_while_its_autopilot_is_gone_says_so(listener, tmp_path):
    (sitl_port,) = free_udp_ports(1)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl", "--duration", "60", "--sitl-port", str(sitl_port),
         "--autopilot-port", str(listener.port), "--no-wait-armed", "--telemetry", "off",
         "--log", str(tmp_path / "log.npz")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert listener.heard(60), "no sensor datagram from the SITL"  # in its loop
        time.sleep(1.0)  # the autopilot (nobody) has not answered for a second
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    # a requested stop: the flight so far stands, its log is written, and it says why
    assert proc.returncode == 0, err
    assert "stopped while waiting for an answer from the autopilot after 0 s" in err
    assert "for 30 s" not in err and "Traceback" not in err
    assert (tmp_path / "log.npz").exists()
